"""`blimp-gs`: the ground station's command line (issue 5).
  blimp-gs fly --swarm FILE       fly the swarm a TOML file describes (groundstation/config.py)
  blimp-gs fly --sitl N           fly a local `blimp-sitl run --blimps N` (no file)
  blimp-gs calibrate ...          focal length from frames of a blimp at a known distance (eq 1)
  blimp-gs demo                   a keyed blimp-sitl run + the ground station with the operator UI
  blimp-gs keys new FILE          a fresh 32-byte swarm key (mode 0600; groundstation/keys.py)
  blimp-gs keys install FILE --port URL   SETUP_SIGNING over a trusted (wired) link, verified
  blimp-gs keys clear --port URL          drop a blimp's key over its wired link, verified
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import sys
import time
from pathlib import Path

from groundstation.config import (
    ConfigError,
    Identity,
    load_swarm,
    sitl_config,
    with_calibration,
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="blimp-gs", description="Blimp swarm ground station")
    sub = p.add_subparsers(dest="command", required=True)
    fly = sub.add_parser("fly", help="fly a swarm")
    src = fly.add_mutually_exclusive_group(required=True)
    src.add_argument("--swarm", metavar="FILE", help="swarm file (TOML)")
    src.add_argument("--sitl", metavar="N", type=int, help="local simulator with N blimps")
    fly.add_argument("--livery", choices=("tinted", "band"), default="tinted",
                     help="with --sitl: what the simulator paints (as its --livery): tinted "
                          "(whole envelope in colour, the default) or band (colour band only, "
                          "hidden from a follower straight behind its leader)")
    fly.add_argument("--tinted", dest="livery", action="store_const", const="tinted",
                     help=argparse.SUPPRESS)   # the default now; kept for old command lines
    fly.add_argument("--duration", type=float, default=None, metavar="S",
                     help="stop after S seconds (default: until Ctrl-C)")
    fly.add_argument("--log-dir", default="logs", metavar="DIR",
                     help="session logs go to DIR/<date-time>/ (default: logs)")
    fly.add_argument("--arm", action="store_true", help="arm every blimp at start")
    fly.add_argument("--calibration", metavar="FILE", default=None,
                     help="with --sitl: every camera's calibration from FILE (blimp-gs "
                          "calibrate --chessboard --out FILE), e.g. for blimp-sitl run --lens "
                          "wide120")
    fly.add_argument("--key", metavar="FILE", default=None,
                     help="sign with the swarm key in FILE (blimp-gs keys new; for --sitl, or "
                     "instead of the swarm file's signing_key_hex)")
    _port_args(fly, "with --sitl: ")
    _ui_args(fly)
    _video_args(fly)
    demo = sub.add_parser("demo", help="a simulated swarm (blimp-sitl run) with the operator UI")
    demo.add_argument("--blimps", type=int, default=3)
    demo.add_argument("--duration", type=float, default=None, metavar="S")
    demo.add_argument("--log-dir", default="logs", metavar="DIR")
    demo.add_argument("--key", default=str(DEMO_DIR / "swarm.key"), metavar="FILE",
                      help="the swarm key, created there once (mode 0600) when missing "
                      "(default: %(default)s)")
    demo.add_argument("--storage", default=str(DEMO_DIR / "storage"), metavar="DIR",
                      help="the blimps' storage: key, signing clock, parameters "
                      "(blimp-sitl run --storage; default: %(default)s)")
    demo.add_argument("--wired-pty", default=str(DEMO_DIR / "wired"), metavar="DIR",
                      help="the blimps' wired ports, where the key is installed "
                      "(default: %(default)s)")
    _port_args(demo)
    _ui_args(demo, default_on=True)
    _video_args(demo)
    cal = sub.add_parser("calibrate", help="focal length from a blimp at a known distance; "
                         "or, with --chessboard, the lens (focal length, principal point, "
                         "distortion) from a printed chessboard")
    cal.add_argument("--camera", required=True, help="camera: device index, URL or file")
    cal.add_argument("--distance", type=float, metavar="D0",
                     help="distance from the camera to the blimp's centre [m]")
    cal.add_argument("--chessboard", metavar="COLSxROWS",
                     help="calibrate the lens on a chessboard of this many inner corners "
                          "(e.g. 9x6; blimp-sitl chessboard makes a simulated one)")
    cal.add_argument("--square", type=float, default=0.04, metavar="M",
                     help="with --chessboard: the squares' side [m] (default 0.04)")
    cal.add_argument("--every", type=float, default=0.0, metavar="S",
                     help="with --chessboard: take a frame at most every S seconds (a live "
                          "camera: move the board between them; default: every frame)")
    cal.add_argument("--out", metavar="FILE",
                     help="with --chessboard: also write the calibration to FILE, a "
                          "[calibration] table (for blimp-gs fly --sitl N --calibration FILE)")
    cal.add_argument("--write", action="store_true",
                     help="with --chessboard, --swarm and --target: write the calibration "
                          "into that blimp's [blimp.calibration] (the old file kept as .bak)")
    cal.add_argument("--swarm", metavar="FILE", help="take the blimp's identity and L0 from "
                     "this swarm file (with --target)")
    cal.add_argument("--target", type=int, metavar="SYSID", help="the blimp at d0 (--swarm)")
    cal.add_argument("--hue", metavar="LO,HI", help="band hue range (OpenCV, 0..179)")
    cal.add_argument("--aruco", type=int, metavar="ID", help="ArUco id (DICT_4X4_50)")
    cal.add_argument("--aruco-size", type=float, default=0.1, metavar="M")
    cal.add_argument("--l0", type=float, default=0.4, metavar="M",
                     help="L0: the real size behind l_f (band: envelope diameter)")
    cal.add_argument("--frames", type=int, default=30, help="frames to use")
    cal.add_argument("--timeout", type=float, default=20.0, metavar="S")
    keys = sub.add_parser("keys", help="swarm signing key: create, install on a blimp, clear")
    ksub = keys.add_subparsers(dest="keys_command", required=True)
    knew = ksub.add_parser("new", help="write a fresh 32-byte key to FILE (mode 0600)")
    knew.add_argument("file", metavar="FILE")
    kins = ksub.add_parser("install", help="install FILE's key on a blimp over a trusted link")
    kins.add_argument("file", metavar="FILE")
    kins.add_argument("--port", required=True, metavar="URL",
                      help="the blimp's wired port: /dev/ttyUSB0[,BAUD] (or any link URL while "
                      "the blimp has no key yet)")
    kins.add_argument("--sysid", type=int, default=None,
                      help="the blimp's system id (default: from its heartbeat)")
    kins.add_argument("--timeout", type=float, default=5.0, metavar="S")
    kclr = ksub.add_parser("clear", help="drop a blimp's key over its wired port: it obeys "
                           "unsigned traffic again")
    kclr.add_argument("--port", required=True, metavar="URL", help="the blimp's wired port")
    kclr.add_argument("--sysid", type=int, default=None,
                      help="the blimp's system id (default: from its heartbeat)")
    kclr.add_argument("--timeout", type=float, default=5.0, metavar="S")
    return p


def _keys(args) -> int:
    from groundstation import keys

    if args.keys_command == "new":
        try:
            keys.new_key_file(args.file)
        except FileExistsError:
            print(f"blimp-gs keys new: {args.file} exists; not overwritten", file=sys.stderr)
            return 1
        print(f"wrote a new swarm key to {args.file} (mode 0600)")
        return 0
    from groundstation.link import open_transport

    try:
        key = keys.read_key_file(args.file) if args.keys_command == "install" else None
        transport = open_transport(args.port)
    except (OSError, ValueError) as exc:
        print(f"blimp-gs keys {args.keys_command}: {exc}", file=sys.stderr)
        return 2
    tries = max(1, int(args.timeout / 0.1))
    try:
        if key is None:
            ok, text = keys.clear_key(transport, args.sysid, tries=tries)
        else:
            ok, text = keys.install_key(transport, key, args.sysid, tries=tries)
    finally:
        transport.close()
    print(text, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


def _port_args(p: argparse.ArgumentParser, when: str = "") -> None:
    """The simulator's endpoints (as blimp-sitl run's options)."""
    p.add_argument("--mavlink-port-base", type=int, default=14560,
                   help=f"{when}blimp k at UDP base+k (as blimp-sitl run)")
    p.add_argument("--video-port-base", type=int, default=8600,
                   help=f"{when}blimp k's camera at http://127.0.0.1:base+k/stream.mjpg")


def _video_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--detect-workers", type=int, default=2, metavar="N",
                   help="threads that run the cameras' detectors outside the event loop "
                        "(0: in the loop; default %(default)s)")
    p.add_argument("--no-video", action="store_true",
                   help="do not record the cameras' video beside the session's tlog")
    p.add_argument("--video-max-mb", type=float, default=1024.0, metavar="MB",
                   help="keep at most this much video per session: the oldest segments go "
                        "first (default %(default)g)")


def _ui_args(p: argparse.ArgumentParser, default_on: bool = False) -> None:
    if not default_on:
        p.add_argument("--ui", action="store_true", help="serve the operator UI")
    p.add_argument("--ui-host", default="127.0.0.1", help="UI address (default 127.0.0.1)")
    p.add_argument("--ui-port", type=int, default=8080, help="UI port (default 8080)")
    p.add_argument("--token", default=None, help="UI command token (made up off loopback)")
    p.add_argument("--truth", metavar="CSV", default=None,
                   help="simulation: `blimp-sitl run --log CSV` for the UI's top view")


def _fly(args) -> int:
    try:
        cfg = load_swarm(args.swarm) if args.swarm else sitl_config(
            args.sitl, tinted=args.livery == "tinted", mavlink_port_base=args.mavlink_port_base,
            video_port_base=args.video_port_base)
        if args.calibration:
            if args.swarm:
                raise ValueError("--calibration is for --sitl (a swarm file holds each "
                                 "blimp's calibration)")
            cfg = with_calibration(cfg, args.calibration)
        if args.key:
            from dataclasses import replace

            from groundstation.keys import read_key_file

            cfg = replace(cfg, signing_key=read_key_file(args.key))
    except (ConfigError, ValueError, OSError) as exc:
        print(f"blimp-gs: {exc}", file=sys.stderr)
        return 2
    info = ({"swarm": str(Path(args.swarm).resolve())} if args.swarm
            else {"sitl": args.sitl, "livery": args.livery})
    if args.calibration:
        info["calibration"] = str(Path(args.calibration).resolve())
    return _run(cfg, args, ui=args.ui, arm=args.arm, info=info)


def _run(cfg, args, ui: bool, arm: bool, info: dict | None = None) -> int:
    from groundstation.app import GroundStation

    if not 0 <= args.detect_workers <= 64:
        print(f"blimp-gs: --detect-workers must be in 0..64, got {args.detect_workers}",
              file=sys.stderr)
        return 2
    if not args.video_max_mb > 0:
        print(f"blimp-gs: --video-max-mb must be above 0, got {args.video_max_mb:g}",
              file=sys.stderr)
        return 2
    folder = Path(args.log_dir) / time.strftime("%Y%m%d-%H%M%S")
    gs = GroundStation(cfg, log_dir=folder, arm=arm, video=not args.no_video,
                       video_max_bytes=int(args.video_max_mb * (1 << 20)), session_info=info,
                       detect_workers=args.detect_workers)
    print(f"blimp-gs: flying {len(cfg.blimps)} blimps from {cfg.source}; leader "
          f"{cfg.initial_leader}; logs in {folder}", flush=True)
    for b in cfg.blimps:
        print(f"  blimp {b.sysid}: mavlink {b.mavlink_url}  camera {b.camera}", flush=True)
    flight = gs.run(args.duration)
    if ui:
        try:
            from groundstation.ui.server import UiOptions, run_with_ui
        except ImportError:
            print("blimp-gs: the operator UI (groundstation.ui) is not built", file=sys.stderr)
            return 2
        opts = UiOptions(host=args.ui_host, port=args.ui_port, token=args.token,
                         truth_csv=args.truth)
        flight.close()
        flight = run_with_ui(gs, opts, args.duration, announce=lambda s: print(s, flush=True))
    try:
        stats = asyncio.run(flight)
    except KeyboardInterrupt:
        stats = gs.stats
    print(f"blimp-gs: {stats.frames} frames, {stats.messages} messages, "
          f"{stats.control_steps} control steps, {stats.errors} errors")
    if gs.video is not None:
        v, minutes = gs.video, max(gs.now(), 1e-9) / 60.0
        print(f"blimp-gs: video {v.frames} frames, {v.bytes_written / 1e6:.1f} MB "
              f"({v.bytes_written / 1e6 / minutes:.1f} MB per minute), "
              f"{v.deleted_segments} old segments deleted for the cap, in {v.folder}")
        for sysid, cam in gs.cameras.items():
            if getattr(cam, "record_error", None):
                print(f"blimp-gs: blimp {sysid}: {cam.record_error}", file=sys.stderr)
    return 0


DEMO_DIR = Path("build") / "demo"        # make demo's key, blimp storage and wired ports


def demo_key(path: str | Path) -> tuple[bytes, bool]:
    """The demo swarm's key: read from `path`, or created there once (mode 0600) when it does
    not exist. Returns (key, created)."""
    from groundstation import keys

    path = Path(path)
    if path.exists():
        return keys.read_key_file(path), False
    path.parent.mkdir(parents=True, exist_ok=True)
    return keys.new_key_file(path), True


class DemoSim:
    """`blimp-sitl run` as a child process, each blimp's wired port a pseudo-terminal in
    `wired` and its storage (key, signing clock, parameters) kept in `storage`. Its output
    goes on to ours (a thread); `wired_ports` are known once its banner is complete."""

    def __init__(self, blimps: int, wired: Path, storage: Path, extra: list[str],
                 start_timeout_s: float = 30.0, echo: bool = True):
        import subprocess
        import threading

        self.lines: list[str] = []
        self.ready = threading.Event()
        self.echo = echo
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl", "run", "--blimps", str(blimps), "--wired-pty",
             str(wired), "--storage", str(storage), *extra],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()
        if not self.ready.wait(start_timeout_s) or self.proc.poll() is not None:
            self.stop()
            raise RuntimeError("blimp-sitl run did not start:\n" + "".join(self.lines[-20:]))
        self.wired_ports = [line.split("wired serial ", 1)[1].strip() for line in self.lines
                            if "wired serial " in line]

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            if self.echo:
                print(line, end="", flush=True)
            if "Ctrl-C to stop" in line:
                self.ready.set()

    def stop(self) -> None:
        import subprocess

        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.thread.join(timeout=5)


def key_swarm(ports: list[str], key: bytes, timeout_s: float = 10.0) -> list[tuple[bool, str]]:
    """`blimp-gs keys install` of `key` over each blimp's wired port (blimp k at ports[k-1]):
    (ok, what happened) per blimp."""
    from groundstation import keys
    from groundstation.link import open_transport

    out = []
    for k, port in enumerate(ports, start=1):
        try:
            transport = open_transport(f"{port},115200")
        except (OSError, ValueError) as exc:
            out.append((False, f"blimp {k}: cannot open its wired port {port}: {exc}"))
            continue
        try:
            out.append(keys.install_key(transport, key, k, tries=max(1, int(timeout_s / 0.1))))
        finally:
            transport.close()
    return out


def _demo(args) -> int:
    """`make demo`: a keyed swarm. `blimp-sitl run --blimps N --livery tinted` in a child
    process, with its blimps' storage kept in build/demo/storage and their wired ports as
    pseudo-terminals; the swarm key (build/demo/swarm.key, created once, mode 0600) installed
    over each wired port as `blimp-gs keys install` does; then the ground station, signing with
    that key, with the UI (tinted: docs/groundstation.md, "Liveries"). Unsigned traffic, an ARM
    from anyone on the radio included, is refused by every blimp."""
    Path(args.log_dir).mkdir(parents=True, exist_ok=True)
    truth = args.truth or str(Path(args.log_dir) / f"truth-{time.strftime('%Y%m%d-%H%M%S')}.csv")
    try:
        key, created = demo_key(args.key)
    except (OSError, ValueError) as exc:
        print(f"blimp-gs demo: {exc}", file=sys.stderr)
        return 2
    print(f"blimp-gs demo: swarm key {args.key} ({'created, mode 0600' if created else 'kept'})",
          flush=True)
    try:
        sim = DemoSim(args.blimps, Path(args.wired_pty), Path(args.storage),
                      ["--scenario", "triangle", "--livery", "tinted", "--log", truth,
                       "--mavlink-port-base", str(args.mavlink_port_base),
                       "--video-port-base", str(args.video_port_base)])
    except RuntimeError as exc:
        print(f"blimp-gs demo: {exc}", file=sys.stderr)
        return 2
    try:
        results = key_swarm(sim.wired_ports, key)
        for ok, text in results:
            print(f"  {text}", flush=True, file=sys.stdout if ok else sys.stderr)
        if len(results) != args.blimps or not all(ok for ok, _ in results):
            print("blimp-gs demo: not every blimp took the swarm key; not flying",
                  file=sys.stderr)
            return 2
        args.truth = truth
        cfg = sitl_config(args.blimps, tinted=True, signing_key=key,
                          mavlink_port_base=args.mavlink_port_base,
                          video_port_base=args.video_port_base)
        return _run(cfg, args, ui=True, arm=True,
                    info={"sitl": args.blimps, "livery": "tinted"})
    finally:
        sim.stop()


def _frames_from(camera: str, count: int, timeout_s: float, every_s: float = 0.0):
    """Up to `count` distinct frames of a camera (device, URL or file), at most one every
    every_s seconds, within timeout_s."""
    from groundstation.app import CameraReader

    reader = CameraReader(camera)
    reader.start()
    out, last, taken = [], 0, -math.inf
    deadline = time.monotonic() + timeout_s
    try:
        while len(out) < count and time.monotonic() < deadline:
            got = reader.latest()
            if got is None or got[0] == last:
                if not reader.is_alive():
                    break
                time.sleep(0.01)
                continue
            last, _, frame = got
            if time.monotonic() - taken >= every_s:
                taken = time.monotonic()
                out.append(frame)
    finally:
        reader.stop()
    return out


def _calibrate_chessboard(args) -> int:
    from groundstation.lens import calibrate_chessboard, calibration_toml, write_calibration

    try:
        cols, rows = (int(v) for v in args.chessboard.lower().split("x"))
    except ValueError:
        print(f"blimp-gs calibrate: --chessboard takes COLSxROWS inner corners (e.g. 9x6), "
              f"got {args.chessboard!r}", file=sys.stderr)
        return 2
    if args.write and not (args.swarm and args.target):
        print("blimp-gs calibrate: --write needs --swarm FILE and --target SYSID",
              file=sys.stderr)
        return 2
    frames = _frames_from(args.camera, args.frames, args.timeout, args.every)
    if not frames:
        print(f"blimp-gs calibrate: no frames from {args.camera}", file=sys.stderr)
        return 1
    try:
        result = calibrate_chessboard(frames, (cols, rows), args.square)
    except ValueError as exc:
        print(f"blimp-gs calibrate: {exc}", file=sys.stderr)
        return 1
    c = result.calibration
    print(f"lens: {result.frames_used} of {result.frames_seen} frames with the whole board; "
          f"reprojection RMS {result.rms_px:.3f} px; f = {c.focal_px:.2f} px, principal point "
          f"({c.principal_point_px[0]:.2f}, {c.principal_point_px[1]:.2f}), distortion "
          f"{', '.join(f'{k:.5g}' for k in c.distortion)}")
    if args.out:
        try:
            Path(args.out).write_text(calibration_toml(c, "calibration"), encoding="utf-8")
        except OSError as exc:
            print(f"blimp-gs calibrate: cannot write {args.out}: {exc}", file=sys.stderr)
            return 1
        print(f"written to {args.out}")
    if args.write:
        try:
            write_calibration(args.swarm, args.target, c)
        except (ValueError, ConfigError, OSError) as exc:
            print(f"blimp-gs calibrate: {exc}", file=sys.stderr)
            return 1
        print(f"written into blimp {args.target}'s calibration in {args.swarm} (the old file "
              f"is {args.swarm}.bak)")
    else:
        print(calibration_toml(c), end="")
    return 0


def _calibrate(args) -> int:
    from groundstation.estimate import calibrate
    from groundstation.vision import BlimpDetector, Target

    if args.chessboard:
        return _calibrate_chessboard(args)
    if args.distance is None:
        print("blimp-gs calibrate: give --distance D0 (a blimp at a known distance) or "
              "--chessboard COLSxROWS (the lens)", file=sys.stderr)
        return 2

    hue = None
    if args.hue:
        lo, hi = (int(v) for v in args.hue.split(","))
        hue = (lo, hi)
    if args.swarm:
        try:
            blimp = load_swarm(args.swarm).blimp(args.target)
        except (ConfigError, KeyError) as exc:
            print(f"blimp-gs calibrate: {exc if args.target else 'give --target SYSID'}",
                  file=sys.stderr)
            return 2
        identity, args.l0 = blimp.identity, blimp.l0_m
    elif hue is None and args.aruco is None:
        print("blimp-gs calibrate: give --hue and/or --aruco, or --swarm and --target",
              file=sys.stderr)
        return 2
    else:
        identity = Identity(hue_range=hue, aruco_id=args.aruco, aruco_size_m=args.aruco_size)
    detector = BlimpDetector([Target(1, identity, args.l0)])
    frames = _frames_from(args.camera, args.frames, args.timeout)
    seen = [detector.detect(frame) for frame in frames]
    size = (frames[-1].shape[1], frames[-1].shape[0]) if frames else None
    try:
        result = calibrate(seen, 1, args.distance, args.l0)
    except ValueError as exc:
        print(f"blimp-gs calibrate: {exc}", file=sys.stderr)
        return 1
    print(f"l0_f = {result.l0_f_px:.2f} px over {result.frames_used} frames "
          f"(IQR {result.l0_f_spread_px:.2f} px); f = {result.focal_px:.1f} px (eq 1)")
    print("[blimp.calibration]")
    print(f"d0_m = {args.distance}\nl0_f_px = {result.l0_f_px:.2f}")
    if size:
        print(f"image_size_px = [{size[0]}, {size[1]}]")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    commands = {"fly": _fly, "demo": _demo, "keys": _keys, "calibrate": _calibrate}
    try:
        return commands[args.command](args)
    except BrokenPipeError:        # `blimp-gs calibrate ... | head -1`: the reader has gone
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        return 0


if __name__ == "__main__":
    sys.exit(main())
