"""`blimp-gs keys` (issues 10, 19): `keys new` writes a 32-byte swarm key (mode 0600);
`install_key` (what `keys install FILE --port URL` runs) sets it with SETUP_SIGNING over the
simulated blimp's wired port (World.wired) and proves it with a signed request, also when the
blimp's signing clock is far ahead; over the radio a blimp refuses SETUP_SIGNING, keyed or not
(pymavlink as the attacker); `clear_key` opens it again over the wire. Real firmware, lockstep time.
"""

from __future__ import annotations

import stat

import pytest

import mavlink_dialect
from groundstation.cli import main
from groundstation.keys import (
    clear_key,
    install_key,
    read_key_file,
    request_answered,
    signing_timestamp,
    verify_key,
)
from sitl.lockstep import PipeTransport
from sitl.world import World

from .conftest import needs_firmware

KEY_A, KEY_B = bytes(range(32)), bytes(range(100, 132))
TS = signing_timestamp(1.8e9)          # a fixed time (2027): the test does not read the clock
d = mavlink_dialect.load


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


def open_to_unsigned(pipe, world) -> bool:
    """The blimp answers an unsigned request: it holds no key."""
    return request_answered(pipe, 1, None, stepper(world), 20, 0.1, TS)


PORTS = [
    # (case, key already set, port installing, key installed, expected ok, what the blimp says)
    ("fresh_over_wired", None, "wired", KEY_A, True, "signing: key set, signed traffic only"),
    # no key yet, but the radio is not the trusted port: whoever is in range would own it
    ("fresh_over_radio", None, "radio", KEY_A, False,
     "SETUP_SIGNING refused: key it over the wire"),
    ("keyed_rotate_over_wired", KEY_A, "wired", KEY_B, True, "signing: key set"),
    ("keyed_attacker_over_radio", KEY_A, "radio", KEY_B, False,
     "SETUP_SIGNING refused: sign with the current key"),
]


@needs_firmware
@pytest.mark.parametrize("case,before,port,key,ok,said", PORTS, ids=[p[0] for p in PORTS])
def test_install_key(case, before, port, key, ok, said):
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
        assert said in text                          # what the blimp answered is reported
        # whichever key the blimp holds now answers a signed request over the radio
        holds = key if ok else before
        radio.recv()
        if holds is None:
            assert open_to_unsigned(radio, world)
        else:
            assert verify_key(radio, holds, 1, stepper(world), timestamp=TS + 2 * 10**6)[0]
        if not ok:
            # the attacker's key gets no answer
            assert not verify_key(radio, key, 1, stepper(world), tries=20,
                                  timestamp=TS + 3 * 10**6)[0]


@needs_firmware
def test_install_over_the_wire_when_the_blimp_clock_is_ahead():
    """A blimp whose signing clock is 10 years ahead (an attacker keyed it with that
    initial_timestamp while radio keying was allowed): the owner's install over the wire takes
    the key, sets the clock back to now, and says so (it used to exit 1, "no signed answer")."""
    attacker_key = bytes(range(200, 232))
    ten_years = 10 * 365 * 24 * 3600 * 100_000
    with World(1, seed=2, scenario="line", cameras=False, radio="ideal") as world:
        world.fw[0].set_param("SIG_RADIO_SETUP", 1)     # a bench blimp, radio keying on
        wired, radio = PipeTransport(world.wired(1)), PipeTransport(world.link(1))
        world.step(0.5)
        done, text = install_key(radio, attacker_key, wait=stepper(world),
                                 timestamp=TS + ten_years)
        assert done, text                               # the attacker owns it now ...
        wired.recv()
        done, text = install_key(wired, KEY_A, wait=stepper(world), timestamp=TS)
        assert done, text                               # ... until the owner plugs in
        assert "key installed" in text and "signing: key set" in text
        # a ground station signing from today's clock (not above the blimp's) is answered
        radio.recv()
        tx = d().MAVLink(None, srcSystem=255, srcComponent=190)
        tx.signing.secret_key, tx.signing.link_id = KEY_A, 1
        tx.signing.timestamp, tx.signing.sign_outgoing = TS + 10**6, True
        radio.write(d().MAVLink_command_long_message(
            1, 1, d().MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(tx))
        world.step(0.3)
        rx = d().MAVLink(None)
        rx.robust_parsing = True
        rx.signing.secret_key = KEY_A
        acks = [m for m in rx.parse_buffer(radio.recv()) or [] if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [d().MAV_RESULT_ACCEPTED]
        # the attacker's key is gone
        assert not verify_key(radio, attacker_key, 1, stepper(world), tries=20,
                              timestamp=TS + ten_years + 10**7)[0]


@needs_firmware
def test_clear_key_over_the_wire_opens_the_blimp():
    with World(1, seed=2, scenario="line", cameras=False, radio="ideal") as world:
        wired, radio = PipeTransport(world.wired(1)), PipeTransport(world.link(1))
        world.step(0.5)
        assert install_key(wired, KEY_A, wait=stepper(world), timestamp=TS)[0]
        assert not open_to_unsigned(radio, world)        # keyed: unsigned gets no answer
        # over the radio, unsigned, a clear is refused
        done, text = clear_key(radio, 1, wait=stepper(world), timestamp=TS + 10**6)
        assert not done and "SETUP_SIGNING refused: sign with the current key" in text
        assert verify_key(radio, KEY_A, 1, stepper(world), timestamp=TS + 2 * 10**6)[0]
        wired.recv()
        done, text = clear_key(wired, wait=stepper(world), timestamp=TS + 3 * 10**6)
        assert done, text
        assert "signing: key cleared, link open" in text
        radio.recv()
        assert open_to_unsigned(radio, world)


@needs_firmware
def test_keys_cli_on_a_running_simulator(tmp_path, capsys):
    # `blimp-gs keys install` and `clear` end to end on `blimp-sitl run --wired-pty` (real time):
    # the radio (UDP) refuses a key, the wired pseudo-terminal takes it, then the radio refuses
    # a second key; `clear` over the wire opens the blimp again.
    from tests.tools.sitlflight import Sitl

    first, second = tmp_path / "a.key", tmp_path / "b.key"
    assert main(["keys", "new", str(first)]) == 0 and main(["keys", "new", str(second)]) == 0
    sitl = Sitl(tmp_path, blimps=1, duration_s=90.0, truth=False,
                extra=("--wired-pty", str(tmp_path / "wired")))
    wire = f"{tmp_path / 'wired' / 'blimp1'},57600"
    try:
        url = f"udpout:127.0.0.1:{sitl.port(1)}"
        capsys.readouterr()
        assert main(["keys", "install", str(first), "--port", url, "--timeout", "10"]) == 1
        assert "SETUP_SIGNING refused: key it over the wire" in capsys.readouterr().err
        assert main(["keys", "install", str(first), "--port", wire,   # sysid from heartbeat
                     "--timeout", "20"]) == 0
        assert "key installed" in capsys.readouterr().out
        assert main(["keys", "install", str(second), "--port", url, "--sysid", "1",
                     "--timeout", "5"]) == 1
        assert "SETUP_SIGNING refused: sign with the current key" in capsys.readouterr().err
        assert main(["keys", "clear", "--port", wire, "--timeout", "20"]) == 0
        assert "key cleared" in capsys.readouterr().out
    finally:
        sitl.stop()
    assert main(["keys", "install", str(tmp_path / "missing.key"), "--port", url]) == 2
