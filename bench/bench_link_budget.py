"""Radio link budget (issue 18): bytes per second per blimp and direction on the radio, for 3 keyed
blimps sharing one 57600-baud SiK radio net (about 5.76 kB/s of payload each way). The real host
firmware (build/firmware/host/libblimpfw.so), keyed over the wire, runs its 100 Hz loop for 60
simulated seconds while a ground station (pymavlink, our dialect, signing every frame) sends what
blimp-gs sends each blimp (groundstation/app.py GroundStation.tick): BLIMP_SETPOINT at the
formation's control rate (20 Hz), BLIMP_SWARM_ROLE every 0.5 s, HEARTBEAT and the ping (COMMAND_LONG
REQUEST_MESSAGE) every second; twice: with the default telemetry rates, and with the shared-radio
profile (SHARED_RADIO, set by PARAM_SET) that such a swarm sets. Downlink:
every byte the firmware writes to its radio port (telemetry streams, heartbeats, the ping's
answers). The three blimps are identical, so the air carries three times one blimp's bytes.
Bar: each direction's total <= 70 % of the radio's payload rate (>= 30 % headroom); the uplink is
judged twice, on what the issue names (setpoints at 20 Hz and the heartbeat) and on everything
blimp-gs sends. Prints one line (the uplink by message on stderr)."""

from __future__ import annotations

import ctypes
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

BLIMPS = 3
RADIO_B_S = 57600 / 10          # 8N1: 10 bits on the wire per byte
BAR = 0.70                      # of RADIO_B_S per direction, all blimps together
SECONDS = 60.0
WARMUP_S = 10.0                 # the wired port, used for keying, falls silent (5 s) before this
DT_US = 10_000
RADIO, WIRED = 0, 1
KEY = bytes(range(1, 33))
TS_2026 = 12 * 365 * 24 * 3600 * 100_000   # [10 us since 2015-01-01]
BUF = 8192


# What a swarm on one shared telemetry radio sets (PARAM_SET); the defaults are the SITL
# campaigns' (the experiment's recorded trials were flown with them)
SHARED_RADIO = {"TEL_STATE_HZ": 10.0, "TEL_ATT_HZ": 1.0, "TEL_DIST_HZ": 2.0}


def measure(d, lib, params: dict[str, float]) -> tuple[float, float, float, dict[str, int]]:
    """(down, setpoints + heartbeat up, all up) B/s per blimp and the uplink by message, with
    `params` set over the signed radio link before the measurement."""
    from groundstation.config import Formation

    rate_hz = Formation().control_rate_hz
    buf = ctypes.create_string_buffer(BUF)
    mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.signing.secret_key = KEY
    mav.signing.link_id = 1              # how blimp-gs signs blimp 1's link
    mav.signing.timestamp = TS_2026 + 1
    mav.signing.sign_outgoing = True

    now_us = 0
    lib.host_board_reset()
    lib.host_set_battery_v(4.0)
    lib.host_set_time_us(now_us)
    lib.fw_init(now_us)
    wire = d.MAVLink(None, srcSystem=255, srcComponent=190)
    keying = wire.setup_signing_encode(1, 1, list(KEY), TS_2026).pack(wire)
    lib.host_serial_inject(WIRED, keying, len(keying))

    up = down = 0
    sent: dict[str, int] = {}
    period_us = round(1e6 / rate_hz)
    steps = round((WARMUP_S + SECONDS) * 1e6 / DT_US)
    seq = 0
    for _ in range(steps):
        now_us += DT_US
        measuring = now_us > WARMUP_S * 1e6
        frames = []
        if now_us == 1_000_000:            # keyed by now: the profile's parameters
            frames += [d.MAVLink_param_set_message(1, 1, name.encode(), value,
                                                   d.MAV_PARAM_TYPE_REAL32)
                       for name, value in params.items()]
        if now_us % period_us == 0:
            seq = (seq + 1) & 0xFFFF
            frames.append(d.MAVLink_blimp_setpoint_message(
                now_us // 1000 & 0xFFFFFFFF, 1, 1, d.BLIMP_SETPOINT_MODE_FOLLOWER, 0.02, -0.01,
                0.001, 0.05, 1.2, seq))
        if now_us % 500_000 == 0:
            frames.append(d.MAVLink_blimp_swarm_role_message(   # 3 blimps, leader 1, a chain
                now_us // 1000 & 0xFFFFFFFF, 1, 1, BLIMPS, [1, 2, 3] + [0] * 13,
                [1, 2, 2] + [0] * 13, [0, 1, 2] + [0] * 13))
        if now_us % 1_000_000 == 0:
            frames.append(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                                      d.MAV_STATE_ACTIVE, 3))
            frames.append(d.MAVLink_command_long_message(1, 1, d.MAV_CMD_REQUEST_MESSAGE, 0,
                                                         float(d.MAVLINK_MSG_ID_HEARTBEAT),
                                                         0, 0, 0, 0, 0, 0))
        mav.signing.timestamp = max(mav.signing.timestamp, TS_2026 + now_us // 10)
        for m in frames:
            b = m.pack(mav)
            lib.host_serial_inject(RADIO, b, len(b))
            if measuring:
                up += len(b)
                sent[m.get_type()] = sent.get(m.get_type(), 0) + len(b)
        lib.host_set_time_us(now_us)
        lib.fw_step(now_us)
        for port in (RADIO, WIRED):
            while (n := lib.host_serial_take(port, buf, BUF)) > 0:
                if port == RADIO and measuring:
                    down += n
    if not lib.link_signing_active():
        raise RuntimeError("the blimp was not keyed")
    needed = (sent.get("BLIMP_SETPOINT", 0) + sent.get("HEARTBEAT", 0)) / SECONDS
    return down / SECONDS, needed, up / SECONDS, sent


def share(x: float) -> str:
    load = BLIMPS * x / RADIO_B_S
    verdict = "within" if load < BAR - 0.005 else "at" if load < BAR + 0.005 else "OVER"
    return f"{x:,.0f} B/s per blimp = {load:.1%} ({verdict} bar {BAR:.0%})"


def main() -> int:
    subprocess.run(["make", "-s", "--no-print-directory", "fw-host"], cwd=REPO, check=True,
                   stdout=sys.stderr)
    import mavlink_dialect

    d = mavlink_dialect.load()
    lib = ctypes.CDLL(str(REPO / "build" / "firmware" / "host" / "libblimpfw.so"))
    for f in ("host_set_time_us", "fw_init", "fw_step"):
        getattr(lib, f).argtypes = [ctypes.c_uint64]
    lib.host_set_battery_v.argtypes = [ctypes.c_float]
    lib.link_signing_active.restype = ctypes.c_bool
    try:
        default = measure(d, lib, {})
        shared = measure(d, lib, SHARED_RADIO)
    except RuntimeError as exc:
        print(f"link_budget: {exc}")
        return 1
    profile = ", ".join(f"{k} {v:g}" for k, v in SHARED_RADIO.items())
    print(f"link_budget: {BLIMPS} keyed blimps on one 57600-baud radio ({RADIO_B_S:,.0f} B/s each "
          f"way): down {share(shared[0])} with {profile} (default rates: {share(default[0])}); "
          f"up, setpoints at 20 Hz + heartbeat {share(shared[1])}, all that blimp-gs sends "
          f"{share(shared[2])} (firmware host build, {SECONDS:.0f} s simulated)", flush=True)
    for name, n in sorted(shared[3].items(), key=lambda kv: -kv[1]):
        print(f"  up {name}: {n / SECONDS:,.0f} B/s per blimp", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
