"""Replay speed and video size (issue 20): records a real-time session, `blimp-sitl run
--blimps 3 --scenario vee` flown by `blimp-gs fly --sitl 3 --arm` for --seconds (default 30;
the issue's figure is 60), then replays it with `blimp-log replay` (tools/blimp_log/replay.py)
in this process. Prints one line: the replay's speed against real time (bar: >= 5x), the
recording's size per minute, and how many frames replayed to the live detections. The
recording itself takes --seconds of wall time.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import groundstation.app  # noqa: E402,F401 - imported before the replay is timed
from tests.conftest import free_port_base  # noqa: E402
from tools.blimp_log.replay import replay  # noqa: E402


def record(logs: Path, seconds: float) -> Path:
    mav, vid = free_port_base(3), free_port_base(3)
    ports = ["--mavlink-port-base", str(mav), "--video-port-base", str(vid)]
    sim = subprocess.Popen([sys.executable, "-m", "sitl", "run", "--blimps", "3", "--scenario",
                            "vee", "--livery", "tinted", *ports], cwd=REPO,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for _ in range(5):                       # the banner: it serves once it is printed
            if "Ctrl-C" in sim.stdout.readline():
                break
        subprocess.run([sys.executable, "-m", "groundstation.cli", "fly", "--sitl", "3",
                        "--duration", str(seconds), "--arm", "--log-dir", str(logs), *ports],
                       cwd=REPO, check=True, capture_output=True, text=True)
    finally:
        sim.terminate()
        sim.wait(timeout=30)
    (folder,) = logs.iterdir()
    return folder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="session length (real time)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = record(Path(tmp) / "logs", args.seconds)
        t = time.perf_counter()
        r = replay(folder, Path(tmp) / "replay")
        wall = time.perf_counter() - t
    mb_min = r.video_bytes / 1e6 / (r.session_s / 60.0)
    print(f"replay: {r.session_s:.0f} s session of 3 blimps, {r.frames} frames, replayed in "
          f"{wall:.1f} s: {r.session_s / wall:.1f}x real time; video {mb_min:.1f} MB per "
          f"minute; detections identical in {r.identical} of {r.frames} frames, track "
          f"records max |diff| {max(r.max_abs.get('d', 0), r.max_abs.get('psi', 0)):.2g} "
          f"(bar: >= 5x)")


if __name__ == "__main__":
    main()
