"""Instructions per main-loop iteration of the flashed image (build/firmware/stm32f405/blimp.bin)
running in QEMU's netduinoplus2 (STM32F405) with `-icount shift=0` (one guest nanosecond per
instruction): the board counts each fw_step in SysTick core cycles at 168 MHz (board_loop in
boards/stm32f405/main.c), read through QEMU's monitor; instructions = cycles / 0.168. Measured
while a BLIMP_SETPOINT arrives every iteration, like bench_firmware_loop.py (host, callgrind),
whose figure is printed beside it; plus flash and static RAM use. One result line."""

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


def host_figure() -> str:
    proc = subprocess.run([sys.executable, str(REPO / "bench/bench_firmware_loop.py")], cwd=REPO,
                          capture_output=True, text=True)
    m = re.search(r"([\d,]+) instructions per main-loop iteration", proc.stdout)
    return f"host callgrind {m[1]}" if m else "host callgrind n/a"


def main() -> int:
    if shutil.which("qemu-system-arm") is None:
        print("bench_firmware_qemu: qemu-system-arm not installed (tools/setup.sh debs qemu)")
        return 1
    build_image()
    addr = symbol_address("board_loop")
    with QemuBlimp(icount="shift=0") as q:
        d = q.dialect
        hb = q.wait_for("HEARTBEAT", 0, timeout_s=10)
        target = hb.get_srcSystem()
        time.sleep(0.5)
        s0, _, c0 = loop_counters(q, addr)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:   # one setpoint per 10 ms iteration
            t_ms = int((time.monotonic() - end + 3.0) * 1000)
            q.send(q.mavs[0].blimp_setpoint_encode(t_ms, target, 1, d.BLIMP_SETPOINT_MODE_HOLD,
                                                   0, 0, 0, 0, 1.0), 0)
            q.poll(0)
            time.sleep(0.01)
        s1, cmax, c1 = loop_counters(q, addr)
    steps = s1 - s0
    per_iter = (c1 - c0) / max(steps, 1) / CYCLES_PER_INSN
    flash, ram = img.usage(ELF)
    print(f"firmware_qemu: {per_iter:,.0f} instructions per main-loop iteration of the flashed "
          f"image (QEMU netduinoplus2 icount, {steps} iterations with setpoints, max "
          f"{cmax / CYCLES_PER_INSN:,.0f}; {host_figure()}); flash {flash:,} B of 128 KiB, "
          f"static RAM {ram:,} B of 32 KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
