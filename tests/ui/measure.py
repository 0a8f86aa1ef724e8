"""Measures how responsive the operator page stays with N simulated blimps, for each way of
serving the camera tiles (JPEG frames over the websocket vs one MJPEG <img> stream per tile):
state messages per second, tile frames per second, websocket command round trip, the time a new
HTTP request from the page takes, and the page's frame interval. A measurement, not a test:
  .venv/bin/python -m tests.ui.measure --blimps 10 --seconds 15   (one result line per mode)
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from tests.ui.conftest import CHROMIUM, CHROMIUM_ARGS, Swarm

PAGE_PROBE = """async (seconds) => {
  const ui = window.blimpUi;
  const frames0 = Object.fromEntries(Object.entries(ui.tiles).map(([k, t]) => [k, t.frames]));
  let states = 0;
  const ws = ui.ws;
  const onMsg = (ev) => {
    if (typeof ev.data === 'string' && ev.data.startsWith('{"type": "state"')) states++;
  };
  ws.addEventListener('message', onMsg);
  const gaps = [];
  let last = performance.now(), run = true;
  const raf = (t) => { gaps.push(t - last); last = t; if (run) requestAnimationFrame(raf); };
  requestAnimationFrame(raf);
  const rtts = [], fetches = [];
  const t0 = performance.now();
  while (performance.now() - t0 < seconds * 1000) {
    const id = Math.random();
    const sent = performance.now();
    await new Promise((resolve) => {
      ui.onPong = (m) => { if (m.id === id) { rtts.push(performance.now() - sent); resolve(); } };
      ws.send(JSON.stringify({type: 'ping', id}));
      setTimeout(resolve, 3000);
    });
    const f0 = performance.now();
    const ctl = new AbortController();
    const timer = setTimeout(() => ctl.abort(), 3000);
    try {
      await fetch('/static/ui.css?' + id, {signal: ctl.signal});
      fetches.push(performance.now() - f0);
    } catch (e) { fetches.push(null); }
    clearTimeout(timer);
    await new Promise((r) => setTimeout(r, 200));
  }
  run = false;
  ws.removeEventListener('message', onMsg);
  const dt = (performance.now() - t0) / 1000;
  const tiles = {};
  for (const [k, t] of Object.entries(ui.tiles)) {
    if (t.ctx) tiles[k] = (t.frames - frames0[k]) / dt;
    else { const img = t.el.querySelector('img'); tiles[k] = img && img.naturalWidth > 0 ? -1 : 0; }
  }
  return {dt, states: states / dt, tiles, rtts, fetches, gaps};
}"""


def pct(values, q):
    vals = sorted(v for v in values if v is not None)
    if not vals:
        return float("nan")
    return vals[min(len(vals) - 1, int(q * len(vals)))]


def measure(n: int, video: str, seconds: float) -> str:
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="blimp-ui-measure-"))
    sw = Swarm(tmp, n=n, scenario=("random", 1), video=video)
    try:
        sw.start()
        profile = tempfile.mkdtemp(prefix="blimp-ui-chromium-")
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
                viewport={"width": 1500, "height": 950})
            page = ctx.new_page()
            page.goto(sw.url)
            page.wait_for_selector(f"#tile-{n}")
            time.sleep(3.0)                       # let the streams settle
            before = sw.state()["ui"]
            r = page.evaluate(PAGE_PROBE, seconds)
            after = sw.state()["ui"]
            ctx.close()
            shutil.rmtree(profile, ignore_errors=True)
        cam_fps = statistics.mean(b["camera"]["fps"] for b in sw.state()["blimps"])
    finally:
        sw.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    tiles = r["tiles"]
    if video == "ws":
        live = sum(1 for v in tiles.values() if v > 0.5)
        tile_text = (f"tile fps min {min(tiles.values()):.1f} "
                     f"mean {statistics.mean(tiles.values()):.1f}")
    else:
        live = sum(1 for v in tiles.values() if v != 0)
        parts = (after["mjpeg_parts_sent"] - before["mjpeg_parts_sent"]) / r["dt"]
        tile_text = (f"mjpeg streams open {after['mjpeg_viewers']}/{n}, "
                     f"{parts / max(after['mjpeg_viewers'], 1):.1f} parts/s each")
    lost = sum(1 for f in r["fetches"] if f is None)
    return (f"ui {video:5s} blimps={n}: tiles showing video {live}/{n}; {tile_text}; "
            f"state {r['states']:.1f} Hz; ws round trip median {pct(r['rtts'], 0.5):.0f} ms "
            f"p95 {pct(r['rtts'], 0.95):.0f} ms; new HTTP request median "
            f"{pct(r['fetches'], 0.5):.0f} ms, {lost}/{len(r['fetches'])} timed out (3 s); "
            f"page frame interval p95 {pct(r['gaps'], 0.95):.0f} ms; "
            f"ground-station camera input {cam_fps:.1f} fps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--blimps", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--video", choices=("ws", "mjpeg", "both"), default="both")
    args = ap.parse_args()
    for video in (("ws", "mjpeg") if args.video == "both" else (args.video,)):
        print(measure(args.blimps, video, args.seconds), flush=True)


if __name__ == "__main__":
    main()
