"""`blimp-gs keys` (issue 10): `keys new` writes a 32-byte swarm key (mode 0600); `install_key`
(what `keys install FILE --port URL` runs) sets it with SETUP_SIGNING over the simulated blimp's
wired port (World.wired) and proves it with a signed request; over the radio a keyed blimp
refuses SETUP_SIGNING (pymavlink as the attacker). Real firmware, lockstep time.
"""

from __future__ import annotations

import stat

import pytest

from groundstation.cli import main
from groundstation.keys import install_key, read_key_file, signing_timestamp, verify_key
from sitl.lockstep import PipeTransport
from sitl.world import World

from .conftest import needs_firmware

KEY_A, KEY_B = bytes(range(32)), bytes(range(100, 132))
TS = signing_timestamp(1.8e9)          # a fixed time (2027): the test does not read the clock


def test_keys_new_writes_an_owner_only_32_byte_key(tmp_path):
    path = tmp_path / "swarm.key"
    assert main(["keys", "new", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = read_key_file(path)
    assert len(key) == 32 and key != bytes(32)
    text = path.read_text()
    assert text == key.hex() + "\n"                 # pastes into signing_key_hex
    assert main(["keys", "new", str(path)]) != 0     # never overwrites a key
    assert path.read_text() == text
    other = tmp_path / "other.key"
    assert main(["keys", "new", str(other)]) == 0
    assert read_key_file(other) != key               # random, not a constant


def stepper(world):
    return lambda dt: world.step(dt)


PORTS = [
    # (case, key already set, port installing, key installed, expected ok)
    ("fresh_over_wired", None, "wired", KEY_A, True),
    ("fresh_over_radio", None, "radio", KEY_A, True),          # no key yet: any link may set one
    ("keyed_rotate_over_wired", KEY_A, "wired", KEY_B, True),  # the trusted port may change it
    ("keyed_attacker_over_radio", KEY_A, "radio", KEY_B, False),  # refused once a key is set
]


@needs_firmware
@pytest.mark.parametrize("case,before,port,key,ok", PORTS, ids=[p[0] for p in PORTS])
def test_install_key(case, before, port, key, ok):
    with World(1, seed=2, scenario="line", cameras=False, radio="ideal") as world:
        wired = PipeTransport(world.wired(1))
        radio = PipeTransport(world.link(1))
        world.step(0.5)
        if before is not None:
            done, text = install_key(wired, before, wait=stepper(world), timestamp=TS)
            assert done, text
        pipe = wired if port == "wired" else radio
        pipe.recv()
        done, text = install_key(pipe, key, wait=stepper(world), timestamp=TS + 10**6)
        print(f"{case}: {text}")
        assert done == ok, text
        # whichever key the blimp holds now answers a signed request over the radio
        holds = key if ok else before
        radio.recv()
        assert verify_key(radio, holds, 1, stepper(world), timestamp=TS + 2 * 10**6)[0]
        if not ok:
            # the radio refused it, said so, and the attacker's key gets no answer
            assert "(SETUP_SIGNING refused: sign with the current key)" in text
            assert not verify_key(radio, key, 1, stepper(world), tries=20,
                                  timestamp=TS + 3 * 10**6)[0]


@needs_firmware
def test_keys_install_cli_on_a_running_simulator(tmp_path, capsys):
    # `blimp-gs keys install` end to end on `blimp-sitl run` (real time, UDP). The simulator
    # serves only the radio: a fresh blimp takes a key there, then refuses a second one.
    from tests.tools.sitlflight import Sitl

    first, second = tmp_path / "a.key", tmp_path / "b.key"
    assert main(["keys", "new", str(first)]) == 0 and main(["keys", "new", str(second)]) == 0
    sitl = Sitl(tmp_path, blimps=1, duration_s=60.0, truth=False)
    try:
        url = f"udpout:127.0.0.1:{sitl.port(1)}"
        capsys.readouterr()
        assert main(["keys", "install", str(first), "--port", url,        # sysid from heartbeat
                     "--timeout", "20"]) == 0
        assert "key installed" in capsys.readouterr().out
        assert main(["keys", "install", str(second), "--port", url, "--sysid", "1",
                     "--timeout", "3"]) == 1
        assert "no signed answer" in capsys.readouterr().err
    finally:
        sitl.stop()
    assert main(["keys", "install", str(tmp_path / "missing.key"), "--port", url]) == 2
