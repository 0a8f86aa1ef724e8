"""MAVProxy, a ground station we did not write, for the interoperability test (issue 9): its own
venv under build/mavproxy-venv (MAVProxy's core with --no-deps: no OpenCV, VTK or wxPython), and
a session driven through stdin/stdout by waiting for its printed answers (no pexpect).
"""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
VENV = REPO / "build" / "mavproxy-venv"
# MAVProxy's core needs only these (tested together); the rest of its requirements are GUI
PINS = ["MAVProxy==1.8.75", "pymavlink==2.4.50", "pyserial==3.5", "lxml==6.2.1"]


class MavproxyUnavailable(RuntimeError):
    """The venv could not be made (no package index reachable)."""


def ensure_venv() -> Path:
    """build/mavproxy-venv with PINS installed (once; a stamp file records the pins)."""
    stamp = VENV / "blimp-pins.txt"
    if stamp.exists() and stamp.read_text() == "\n".join(PINS):
        return VENV
    steps = [[sys.executable, "-m", "venv", "--clear", str(VENV)],
             [str(VENV / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", *PINS]]
    for cmd in steps:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise MavproxyUnavailable(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    stamp.write_text("\n".join(PINS))
    return VENV


class Mavproxy:
    """mavproxy.py --master=udpout:... with our dialect (PYTHONPATH shim), read line by line."""

    def __init__(self, master: str, shim: Path, workdir: Path, logfile: Path):
        env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(shim),
               "PYTHONUNBUFFERED": "1", "HOME": str(workdir)}
        cmd = [str(VENV / "bin" / "python"), str(VENV / "bin" / "mavproxy.py"),
               f"--master={master}", "--dialect=blimp", f"--state-basedir={workdir}",
               f"--logfile={logfile}", "--default-modules=param,cmdlong,arm,mode"]
        self.proc = subprocess.Popen(cmd, cwd=workdir, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
        self.text = ""
        self._seen = 0
        self._q: queue.Queue[bytes] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        while True:
            data = os.read(self.proc.stdout.fileno(), 4096)
            self._q.put(data)
            if not data:
                return

    def send(self, line: str) -> None:
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 30.0) -> re.Match:
        """Wait until `pattern` appears in the output after the previous match."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            m = rx.search(self.text, self._seen)
            if m:
                self._seen = m.end()
                return m
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"MAVProxy never printed {pattern!r}; it printed:\n"
                                     f"{self.text[-3000:]}")
            try:
                data = self._q.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            if not data and self.proc.poll() is not None and not rx.search(self.text, self._seen):
                raise AssertionError(f"MAVProxy exited before printing {pattern!r}:\n"
                                     f"{self.text[-3000:]}")
            self.text += data.decode("utf-8", "replace")

    def close(self) -> str:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(timeout=10)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        return self.text
