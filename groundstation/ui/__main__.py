"""`python -m groundstation.ui --sitl N | --swarm FILE [--port 8080] [--truth CSV]`: the ground
station (groundstation.app.GroundStation, unchanged) flying a swarm with the operator UI served
beside it, until `blimp-gs fly ... --ui` exists. Bound to 127.0.0.1 unless --host says otherwise;
then commands need the token it prints.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import sys
import time
from pathlib import Path

from groundstation.config import ConfigError, load_swarm, sitl_config


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m groundstation.ui",
                                description="ground station with the operator UI")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--swarm", metavar="FILE", help="swarm file (TOML)")
    src.add_argument("--sitl", metavar="N", type=int, help="local `blimp-sitl run --blimps N`")
    p.add_argument("--livery", choices=("tinted", "band"), default="tinted",
                   help="with --sitl: what the simulator paints (as blimp-sitl run --livery)")
    p.add_argument("--tinted", dest="livery", action="store_const", const="tinted",
                   help=argparse.SUPPRESS)   # the default now; kept for old command lines
    p.add_argument("--mavlink-port-base", type=int, default=14560,
                   help="with --sitl: blimp k at UDP base+k (as blimp-sitl run)")
    p.add_argument("--video-port-base", type=int, default=8600,
                   help="with --sitl: blimp k's camera at http://127.0.0.1:base+k/stream.mjpg")
    p.add_argument("--host", default="127.0.0.1", help="UI address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="UI port (default 8080; 0: any)")
    p.add_argument("--token", default=None, help="command token (made up off loopback)")
    p.add_argument("--truth", metavar="CSV", default=None,
                   help="simulation: the ground-truth CSV of `blimp-sitl run --log CSV`")
    p.add_argument("--video", choices=("ws", "mjpeg"), default="ws",
                   help="camera tiles as JPEG over the websocket (default) or MJPEG streams")
    p.add_argument("--video-fps", type=float, default=10.0)
    p.add_argument("--state-hz", type=float, default=15.0)
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--log-dir", default="logs", metavar="DIR")
    return p


def sitl_ports(cfg, mavlink_base: int, video_base: int):
    """sitl_config with other port bases (tests run next to other simulators)."""
    blimps = tuple(dataclasses.replace(
        b, mavlink_url=f"udpout:127.0.0.1:{mavlink_base + b.sysid}",
        camera=f"http://127.0.0.1:{video_base + b.sysid}/stream.mjpg") for b in cfg.blimps)
    return dataclasses.replace(cfg, blimps=blimps)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if args.swarm:
            cfg = load_swarm(args.swarm)
        else:
            cfg = sitl_ports(sitl_config(args.sitl, tinted=args.livery == "tinted"),
                             args.mavlink_port_base, args.video_port_base)
    except (ConfigError, ValueError) as exc:
        print(f"groundstation.ui: {exc}", file=sys.stderr)
        return 2
    from groundstation.app import GroundStation
    from groundstation.ui.server import UiOptions, run_with_ui

    folder = Path(args.log_dir) / time.strftime("%Y%m%d-%H%M%S")
    gs = GroundStation(cfg, log_dir=folder)
    opts = UiOptions(host=args.host, port=args.port, token=args.token, truth_csv=args.truth,
                     video=args.video, state_hz=args.state_hz, video_fps=args.video_fps)
    print(f"groundstation.ui: {len(cfg.blimps)} blimps from {cfg.source}; logs in {folder}",
          flush=True)
    try:
        stats = asyncio.run(run_with_ui(gs, opts, args.duration,
                                        announce=lambda s: print(s, flush=True)))
    except KeyboardInterrupt:
        stats = gs.stats
    print(f"groundstation.ui: {stats.frames} frames, {stats.messages} messages, "
          f"{stats.control_steps} control steps, {stats.errors} errors", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
