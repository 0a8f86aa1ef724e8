"""Fixtures for the operator-UI tests: a real simulated swarm (`python -m sitl run`, its own ports,
ground-truth CSV), the ground station with the UI (`python -m groundstation.ui`) flying it, and
Debian's chromium driven by Playwright. Tests read the ground station through /api/state and the
simulated blimps through the simulator's ground-truth CSV; helpers are small `wait_until_*`.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from tests.conftest import free_port_base

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
# A starting formation (scenario "random", seed 339) where blimps 1 and 2 see each other and
# blimp 1 cannot see blimp 3 (79 deg off its nose): tests/ui/seeds.py finds such seeds.
SCENARIO = ("random", 339)
START_TIMEOUT_S = 90.0


def wait_until(what: str, fn, timeout_s: float = 20.0, period_s: float = 0.1):
    """fn() until it returns something truthy; fails naming `what` after timeout_s."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(period_s)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what} (last: {last!r})")


def parse_truth(path: Path) -> list[tuple[int, int, list[float]]]:
    """(time_us, sysid, values) of every `pose` row of the simulator's ground-truth CSV
    (values: x, y, z, roll, pitch, yaw, vn, ve, vd, p, q, r, rotor0..3)."""
    rows = []
    with open(path, encoding="ascii") as f:
        for line in f:
            parts = line.strip().split(",")
            if parts[0] == "pose" and len(parts) >= 19:
                rows.append((int(parts[1]), int(parts[2]), [float(v) for v in parts[3:19]]))
    return rows


class Swarm:
    """The running simulator + ground station with UI."""

    def __init__(self, tmp: Path, n: int = 3, scenario: tuple[str, int] = SCENARIO,
                 video: str = "ws"):
        self.tmp = tmp
        self.n = n
        self.truth = tmp / "truth.csv"
        self.mav_base, self.video_base = free_port_base(n), free_port_base(n)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.sim_out = open(tmp / "sim.log", "w")  # noqa: SIM115
        self.gs_out = open(tmp / "gs.log", "w")  # noqa: SIM115
        self.sim = subprocess.Popen(
            [sys.executable, "-m", "sitl", "run", "--blimps", str(n), "--scenario", scenario[0],
             "--seed", str(scenario[1]), "--log", str(self.truth),
             "--mavlink-port-base", str(self.mav_base), "--video-port-base",
             str(self.video_base)], cwd=REPO, env=env, stdout=self.sim_out,
            stderr=subprocess.STDOUT)
        self.gs = subprocess.Popen(
            [sys.executable, "-m", "groundstation.ui", "--sitl", str(n), "--mavlink-port-base",
             str(self.mav_base), "--video-port-base", str(self.video_base), "--port", "0",
             "--truth", str(self.truth), "--log-dir", str(tmp / "logs"), "--video", video],
            cwd=REPO, env=env, stdout=self.gs_out, stderr=subprocess.STDOUT)
        self.url = ""

    def logs(self) -> str:
        out = []
        for name in ("sim.log", "gs.log"):
            text = (self.tmp / name).read_text(errors="replace")
            out.append(f"--- {name} (last 3000 chars)\n{text[-3000:]}")
        return "\n".join(out)

    def start(self) -> None:
        def url():
            if self.gs.poll() is not None or self.sim.poll() is not None:
                pytest.fail("the simulator or the ground station exited:\n" + self.logs())
            m = re.search(r"operator UI at (http://\S+)", (self.tmp / "gs.log").read_text())
            return m.group(1) if m else None

        self.url = wait_until("the UI address", url, START_TIMEOUT_S)

        def ready():
            s = self.state()
            return all(b["camera"]["live"] and b["telemetry"] is not None and b["link"]["alive"]
                       for b in s["blimps"]) and self.truth_rows()

        wait_until("live cameras, telemetry and ground truth of every blimp", ready,
                   START_TIMEOUT_S, 0.5)

    def state(self) -> dict:
        with urllib.request.urlopen(self.url.rstrip("/") + "/api/state", timeout=10) as r:
            return json.loads(r.read())

    def blimp(self, state: dict, sysid: int) -> dict:
        return next(b for b in state["blimps"] if b["sysid"] == sysid)

    def truth_rows(self) -> list:
        return parse_truth(self.truth) if self.truth.exists() else []

    def truth_latest(self) -> dict[int, tuple[int, list[float]]]:
        latest = {}
        for t, s, v in self.truth_rows():
            latest[s] = (t, v)
        return latest

    def stop(self) -> None:
        for proc, sig in ((self.gs, signal.SIGINT), (self.sim, signal.SIGTERM)):
            if proc.poll() is None:
                proc.send_signal(sig)
        for proc in (self.gs, self.sim):
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        self.sim_out.close()
        self.gs_out.close()


def _need_parts() -> None:
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} not found: Debian's chromium is needed for the UI tests; "
                    "install it with `tools/setup.sh debs ui` as root (make test does)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("the playwright Python package is missing: tools/setup.sh venv")
    from sitl import firmware
    try:
        firmware.build()                  # `make fw-sitl`, as the simulator would
    except firmware.FirmwareMissing as exc:
        pytest.skip(f"the simulated firmware cannot be built, so no swarm to fly: {exc}")


@pytest.fixture(scope="module")
def swarm():
    _need_parts()
    tmp = Path(tempfile.mkdtemp(prefix="blimp-ui-"))
    sw = Swarm(tmp)
    try:
        sw.start()
        yield sw
    finally:
        sw.stop()
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture(scope="module")
def browser_page(swarm):
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="blimp-ui-chromium-")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": 1500, "height": 950})
        try:
            page = ctx.new_page()
            page.goto(swarm.url)
            page.wait_for_selector("#tile-1")
            yield page
        finally:
            ctx.close()
            shutil.rmtree(profile, ignore_errors=True)
