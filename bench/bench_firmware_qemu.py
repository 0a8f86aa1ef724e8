"""Instructions per main-loop iteration of the flashed image (build/firmware/stm32f405/blimp.bin)
running in QEMU's netduinoplus2 (STM32F405) with `-icount shift=0` (one guest nanosecond per
instruction): the board counts each fw_step in SysTick core cycles at 168 MHz (board_loop in
boards/stm32f405/main.c), read through QEMU's monitor; instructions = cycles / 0.168. Measured
while a BLIMP_SETPOINT arrives every iteration, like bench_firmware_loop.py (host, callgrind),
whose figure is printed beside it: unkeyed, then keyed over the wired port with the setpoints
signed (bar: <= 10,000 keyed, issue 18); plus flash and static RAM use. One result line."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tools.flash import image as img  # noqa: E402
from tools.flash.qemu import ELF, QemuBlimp, build_image, symbol_address  # noqa: E402

CYCLES_PER_INSN = 0.168      # SysTick at 168 MHz; icount shift=0: 1 instruction = 1 ns


def loop_counters(q: QemuBlimp, addr: int) -> tuple[int, int, int]:
    w = q.read_words(addr, 6)    # steps, last, max, (pad), sum lo, sum hi
    return w[0], w[2], w[4] | w[5] << 32


KEY = bytes(range(1, 33))
TS_2026 = 12 * 365 * 24 * 3600 * 100_000   # [10 us since 2015-01-01]
BAR = 10_000                                # keyed, instructions per iteration (issue 18)


def host_figure() -> str:
    proc = subprocess.run([sys.executable, str(REPO / "bench/bench_firmware_loop.py")], cwd=REPO,
                          capture_output=True, text=True)
    m = re.search(r"([\d,]+) instructions per main-loop iteration unkeyed.*?([\d,]+) keyed",
                  proc.stdout)
    return f"host callgrind {m[1]} unkeyed, {m[2]} keyed" if m else "host callgrind n/a"


def measure(q: QemuBlimp, addr: int, target: int, per_state: int,
            seconds: float = 3.0) -> tuple[float, int, float, float]:
    """(instructions per iteration, iterations, max, setpoints per iteration): per_state setpoints
    (signed when q.mavs[0] signs) for every BLIMP_STATE the image sends (10 Hz of its clock)."""
    d = q.dialect
    s0, _, c0 = loop_counters(q, addr)
    end = time.monotonic() + seconds
    sent = 0
    while time.monotonic() < end:
        states = sum(m.get_type() == "BLIMP_STATE" for m in q.poll(0))
        for _ in range(per_state * states):
            q.send(q.mavs[0].blimp_setpoint_encode(sent, target, 1, d.BLIMP_SETPOINT_MODE_HOLD,
                                                   0, 0, 0, 0, 1.0), 0)
            sent += 1
        time.sleep(0.002)
    s1, cmax, c1 = loop_counters(q, addr)
    steps = max(s1 - s0, 1)
    return (c1 - c0) / steps / CYCLES_PER_INSN, steps, cmax / CYCLES_PER_INSN, sent / steps


def one_per_iteration(q: QemuBlimp, addr: int, target: int) -> tuple[float, str]:
    """Instructions per iteration with one setpoint per iteration. The emulation's clock slips
    behind the wall clock under load (its loop then skips iterations, `fell behind: resync`), so
    the rate cannot be paced from outside: the cost is measured with no setpoints (a) and with
    about one per iteration (a + b s), and a + b is reported."""
    a, n0, _, _ = measure(q, addr, target, 0)
    c, n1, cmax, rate = measure(q, addr, target, 10)
    b = (c - a) / rate if rate > 0 else float("nan")
    return a + b, (f"{a:,.0f} + {b:,.0f} per setpoint, from {n0} + {n1} iterations at 0 and "
                   f"{rate:.2f} setpoints per iteration, max {cmax:,.0f}")


def main() -> int:
    if shutil.which("qemu-system-arm") is None:
        print("bench_firmware_qemu: qemu-system-arm not installed (tools/setup.sh debs qemu)")
        return 1
    build_image()
    addr = symbol_address("board_loop")
    with QemuBlimp(icount="shift=0") as q:
        hb = q.wait_for("HEARTBEAT", 0, timeout_s=10)
        target = hb.get_srcSystem()
        time.sleep(0.5)
        plain = one_per_iteration(q, addr, target)
        # keyed over the wired port (DESIGN.md contract 6), then the radio's setpoints signed
        q.send(q.dialect.MAVLink_setup_signing_message(target, 1, list(KEY), TS_2026), 1)
        # (QEMU does not program flash, so the image says "key NOT saved"; the key is in force)
        ok = q.wait_for("STATUSTEXT", 1, timeout_s=5,
                        pred=lambda m: m.text.startswith("signing: key"))
        sig = q.mavs[0].signing
        q.mavs[0].robust_parsing = True   # unsigned frames sent before the key count as bad data
        sig.secret_key, sig.link_id, sig.sign_outgoing = KEY, 0, True
        sig.timestamp = TS_2026 + 100
        time.sleep(6.0)             # the wired port falls silent: telemetry on the radio only
        keyed = one_per_iteration(q, addr, target)
    if ok is None or "cleared" in ok.text:
        print("firmware_qemu: the image did not take the key")
        return 1
    flash, ram = img.usage(ELF)
    print(f"firmware_qemu: {plain[0]:,.0f} instructions per main-loop iteration unkeyed, "
          f"{keyed[0]:,.0f} keyed ({'within' if keyed[0] <= BAR else 'OVER'} bar {BAR:,}: signed "
          f"setpoint in, signed telemetry out) of the flashed image (QEMU netduinoplus2 icount; "
          f"unkeyed {plain[1]}; keyed {keyed[1]}; {host_figure()}); flash {flash:,} B of 128 KiB, "
          f"static RAM {ram:,} B of 32 KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
