"""pymavlink's parse rate for our BLIMP_STATE telemetry (the ground station's hottest message):
messages per second through the generated Python module, one core. Prints one line."""

from __future__ import annotations

import time

import mavlink_dialect  # noqa: E402


def main() -> None:
    d = mavlink_dialect.load()
    tx = d.MAVLink(None, srcSystem=1, srcComponent=1)
    packet = b"".join(
        tx.blimp_state_encode(i, 0.01, 0.02, 0.3, 0.0, 0.0, 0.1, 1.5, 0.0, 0.0,
                              [0.1, 0.2, 0.3, 0.4], 0, 900, 0, 0, 1, 1, 3, 100).pack(tx)
        for i in range(2000))
    best = 0.0
    for _ in range(3):
        rx = d.MAVLink(None)
        t0 = time.perf_counter()
        n = len(rx.parse_buffer(packet) or [])
        best = max(best, n / (time.perf_counter() - t0))
    print(f"dialect_parse: pymavlink parses {best:,.0f} BLIMP_STATE msgs/s "
          f"({len(packet) / 2000:.0f} bytes each, best of 3)")


if __name__ == "__main__":
    main()
