"""Seed corpus for the link fuzzers (docs/fuzzing.md): valid MAVLink 2 frames of every kind the
firmware's link handles, encoded by pymavlink with our dialect, into build/fuzz/corpus/<harness>/
(generated, never committed). link_raw takes byte streams (one frame or a short session per file,
one signed); link_frames and link_keyed take records: a control byte, then one frame
(fuzz/link_frames.c: bit 0 port, bits 1-2 how the harness signs it, bits 3-5 extra iterations).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import mavlink_dialect  # noqa: E402

HARNESSES = ("link_raw", "link_frames", "link_keyed")
TS_2026 = 12 * 365 * 24 * 3600 * 100_000  # [10 us] since 2015-01-01, as the harness
KEY = bytes(range(1, 33))  # the harness's key (link_frames.c KEY)
RADIO, WIRED = 0, 1
AS_IS, SIGNED, WRONG_KEY, REPLAY = 0, 1, 2, 3


def frames(d, mav) -> dict[str, bytes]:
    """One valid frame of each kind, addressed to blimp 1."""
    t = 1  # target system
    cmd = lambda c, p1=0.0, p2=0.0: mav.command_long_encode(t, 1, c, 0, p1, p2, 0, 0, 0, 0, 0)  # noqa: E731
    msgs = {
        "heartbeat": mav.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                          d.MAV_STATE_ACTIVE),
        "arm": cmd(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0),
        "disarm": cmd(d.MAV_CMD_COMPONENT_ARM_DISARM, 0.0),
        "reboot": cmd(d.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0),
        "calibrate": cmd(d.MAV_CMD_PREFLIGHT_CALIBRATION, 1.0),
        "capabilities": cmd(d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0),
        "request_version": cmd(d.MAV_CMD_REQUEST_MESSAGE,
                               float(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION)),
        "request_state": cmd(d.MAV_CMD_REQUEST_MESSAGE, float(d.MAVLINK_MSG_ID_BLIMP_STATE)),
        "setpoint_operator": mav.blimp_setpoint_encode(1000, t, 1, d.BLIMP_SETPOINT_MODE_OPERATOR,
                                                       0.1, -0.05, 0.01, 0.0, 1.5, 1),
        "setpoint_follower": mav.blimp_setpoint_encode(1000, t, 1, d.BLIMP_SETPOINT_MODE_FOLLOWER,
                                                       0.05, 0.0, 0.0, 0.1, 1.2, 2),
        "setpoint_hold": mav.blimp_setpoint_encode(1000, t, 1, d.BLIMP_SETPOINT_MODE_HOLD,
                                                   0, 0, 0, 0, 0, 3),
        "param_set_float": mav.param_set_encode(t, 1, b"TEL_STATE_HZ", 10.0,
                                                d.MAV_PARAM_TYPE_REAL32),
        "param_set_int": mav.param_set_encode(t, 1, b"LOOP_RATE_HZ", 50.0, d.MAV_PARAM_TYPE_INT32),
        "param_set_gain": mav.param_set_encode(t, 1, b"PIT_KP", 0.5, d.MAV_PARAM_TYPE_REAL32),
        "param_set_sysid": mav.param_set_encode(t, 1, b"SYSID", 2.0, d.MAV_PARAM_TYPE_UINT8),
        "param_read_name": mav.param_request_read_encode(t, 1, b"SYSID", -1),
        "param_read_index": mav.param_request_read_encode(t, 1, b"", 3),
        "param_list": mav.param_request_list_encode(t, 1),
        "setup_signing": mav.setup_signing_encode(t, 1, list(KEY), TS_2026),
        "setup_signing_clear": mav.setup_signing_encode(t, 1, [0] * 32, TS_2026),
        "swarm_role": mav.blimp_swarm_role_encode(1, 1, 1, 2, [1, 2] + [0] * 14,
                                                  [1, 2] + [0] * 14, [0, 1] + [0] * 14, 0),
        "hil_sensor": mav.hil_sensor_encode(1000, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0, 0, 0,
                                            1013.0, 0, 0, 20.0, 0x1FFF, 0),
        "distance_sensor": mav.distance_sensor_encode(1000, 4, 400, 100,
                                                      d.MAV_DISTANCE_SENSOR_LASER, 0,
                                                      d.MAV_SENSOR_ROTATION_PITCH_270, 255),
        "timesync": mav.timesync_encode(0, 12345),
    }
    return {name: m.pack(mav) for name, m in msgs.items()}


def record(ctl: int, frame: bytes) -> bytes:
    return bytes([ctl]) + frame


def ctl(port: int = RADIO, how: int = AS_IS, extra: int = 0, jump: int = 0) -> int:
    return port | how << 1 | extra << 3 | jump << 6


def corpus(d) -> dict[str, dict[str, bytes]]:
    plain = d.MAVLink(None, srcSystem=255, srcComponent=190)
    f = frames(d, plain)
    signer = d.MAVLink(None, srcSystem=255, srcComponent=190)
    signer.signing.secret_key, signer.signing.timestamp = KEY, TS_2026 + 1000
    signer.signing.sign_outgoing, signer.signing.link_id = True, 0
    out: dict[str, dict[str, bytes]] = {h: {} for h in HARNESSES}
    session = ["setup_signing", "arm", "setpoint_operator", "param_set_float", "param_list"]
    out["link_raw"] = {name: frame for name, frame in f.items()}
    out["link_raw"]["session"] = b"".join(f[n] for n in session)
    out["link_raw"]["signed_setpoint"] = frames(d, signer)["setpoint_operator"]
    for harness, how in (("link_frames", AS_IS), ("link_keyed", SIGNED)):
        seeds = out[harness]
        for name, frame in f.items():
            seeds[name] = record(ctl(RADIO, how), frame)
            seeds[name + "_wired"] = record(ctl(WIRED, how), frame)
        seeds["session"] = b"".join(record(ctl(RADIO, how, extra=2), f[n]) for n in session[1:])
        seeds["session_timers"] = b"".join(
            record(ctl(RADIO, how, jump=j), f[n]) for n, j in
            (("arm", 0), ("setpoint_operator", 1), ("setpoint_follower", 2), ("heartbeat", 3)))
    # on the keyed link, the attacker's frames: unsigned, another key, replayed
    keyed = out["link_keyed"]
    for name in ("arm", "param_set_gain", "setup_signing_clear", "setpoint_operator"):
        keyed[name + "_unsigned"] = record(ctl(RADIO, AS_IS), f[name])
        keyed[name + "_wrong_key"] = record(ctl(RADIO, WRONG_KEY), f[name])
        keyed[name + "_replayed"] = record(ctl(RADIO, SIGNED), f[name]) + record(
            ctl(RADIO, REPLAY), f[name])
    keyed["setup_signing_unsigned_wired"] = record(ctl(WIRED, AS_IS), f["setup_signing_clear"])
    return out


def write(root: Path) -> dict[str, int]:
    counts = {}
    for harness, seeds in corpus(mavlink_dialect.load()).items():
        folder = root / harness
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in seeds.items():
            (folder / f"seed_{name}").write_bytes(data)
        counts[harness] = len(seeds)
    return counts


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=REPO / "build" / "fuzz" / "corpus")
    a = p.parse_args()
    counts = write(a.out)
    print("seed corpus: " + ", ".join(f"{h} {n}" for h, n in counts.items()) + f" in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
