"""`blimp-sitl run --blimps N [--seed S] [--scenario NAME] [--speedup X|max]`: a simulated swarm
reached exactly like real Wi-Fi blimps (DESIGN.md contract 4): blimp k (MAVLink system id k)
listens for a ground station on UDP 127.0.0.1:14560+k (any MAVLink client: send a valid frame
first; it answers every address that sent one in the last 10 s, as a radio reaches everyone in
range, and never one that sent only junk) and serves its camera as MJPEG at
http://127.0.0.1:8600+k/stream.mjpg. With
--wired-pty DIR, each blimp's wired serial port (the trusted port 1, `World.wired(k)`) is also a
pseudo-terminal reached at DIR/blimpk, as a USB-serial cable would be. With --storage DIR each
blimp's storage (parameters, signing key and clock) lives in DIR/blimpk and survives restarts.
Prints the endpoints, runs until Ctrl-C (or --duration simulated seconds) and shuts down cleanly.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import sys
import threading
import time
import tty
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np

from sitl.clock import Clock, parse_speedup
from sitl.firmware import FirmwareMissing
from sitl.params import LENS_PRESETS, RADIO_PRESETS, ROOM_PRESETS, lens_preset
from sitl.scenarios import SCENARIOS
from sitl.world import World

STEP_S = 0.01          # simulated time between socket polls
JPEG_QUALITY = 80


class FrameHub:
    """Latest camera frame of one blimp, handed from the simulation loop to HTTP clients."""

    def __init__(self):
        self.cond = threading.Condition()
        self.frame: np.ndarray | None = None
        self.seq = 0
        self.clients = 0
        self.closed = False

    def publish(self, frame: np.ndarray) -> None:
        with self.cond:
            self.frame = frame.copy()
            self.seq += 1
            self.cond.notify_all()

    def wait_next(self, seq: int, timeout_s: float = 1.0) -> tuple[np.ndarray | None, int]:
        with self.cond:
            self.cond.wait_for(lambda: self.seq != seq or self.closed, timeout_s)
            return self.frame, self.seq

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()


def _handler(hub: FrameHub):
    class MjpegHandler(BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:   # quiet: the simulator prints its own lines
            pass

        def do_GET(self) -> None:
            if self.path.split("?")[0] == "/snapshot.jpg":
                frame, _ = hub.wait_next(-1, 0.0)
                if frame is None:
                    frame, _ = hub.wait_next(0, 2.0)
                if frame is None:
                    self.send_error(503, "no frame yet")
                    return
                data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1]
                self.send_response(200)
                self.send_header("Content-Type", "image/jpeg")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data.tobytes())
                return
            if self.path.split("?")[0] != "/stream.mjpg":
                self.send_error(404, "try /stream.mjpg or /snapshot.jpg")
                return
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            with hub.cond:
                hub.clients += 1
            seq = 0
            try:
                while not hub.closed:
                    frame, seq_new = hub.wait_next(seq)
                    if frame is None or seq_new == seq:
                        continue
                    seq = seq_new
                    data = cv2.imencode(".jpg", frame,
                                        [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1].tobytes()
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n"
                                     + f"Content-Length: {len(data)}\r\n\r\n".encode()
                                     + data + b"\r\n")
            except (BrokenPipeError, ConnectionResetError):
                pass
            finally:
                with hub.cond:
                    hub.clients -= 1

    return MjpegHandler


PEER_TIMEOUT_S = 10.0  # [s, wall clock] a peer silent (no valid frame) this long is forgotten
MAX_PEERS = 8          # peers answered per blimp; more are not taken until one is forgotten


def valid_frame(dialect, data: bytes) -> bool:
    """The datagram holds at least one well-formed MAVLink frame of our dialect (pymavlink
    parses it: magic, length, CRC with the message's CRC extra). Signatures are the firmware's
    business; junk, truncated and corrupted frames are not valid."""
    mav = dialect.MAVLink(None)
    mav.robust_parsing = True
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - pymavlink raises assorted errors on garbage
        return False
    return any(m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN_")
               for m in msgs)


class Peers:
    """Where one blimp's UDP endpoint answers: like a radio, to every peer that is in range and
    speaks MAVLink. A peer is an address that sent a valid frame (`valid_frame`) within
    PEER_TIMEOUT_S; junk makes no peer, and a new peer never displaces a current one (at most
    MAX_PEERS). So a ground station keeps its telemetry whoever else sends (docs/sitl.md)."""

    def __init__(self, timeout_s: float = PEER_TIMEOUT_S, max_peers: int = MAX_PEERS):
        self.timeout_s = timeout_s
        self.max_peers = max_peers
        self.heard: dict[tuple, float] = {}      # address -> wall time of its last valid frame

    def heard_from(self, addr: tuple, valid: bool, now_s: float) -> None:
        self.expire(now_s)
        if valid and (addr in self.heard or len(self.heard) < self.max_peers):
            self.heard[addr] = now_s

    def expire(self, now_s: float) -> None:
        for addr in [a for a, t in self.heard.items() if now_s - t > self.timeout_s]:
            del self.heard[addr]

    def addresses(self, now_s: float) -> list[tuple]:
        self.expire(now_s)
        return list(self.heard)


class Endpoints:
    """UDP MAVLink sockets and MJPEG servers of every blimp. Every datagram goes to the
    blimp's radio as it came (junk too: the firmware copes); what the blimp sends goes to its
    `Peers`."""

    def __init__(self, world: World, host: str, mavlink_base: int, video_base: int,
                 clock=time.monotonic):
        import mavlink_dialect

        self.world = world
        self.dialect = mavlink_dialect.load()
        self.clock = clock
        self.socks: list[socket.socket] = []
        self.peers: list[Peers] = []
        self.hubs: list[FrameHub] = []
        self.servers: list[ThreadingHTTPServer] = []
        self.threads: list[threading.Thread] = []
        try:
            for k in world.sysids:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind((host, mavlink_base + k))
                s.setblocking(False)
                self.socks.append(s)
                self.peers.append(Peers())
                hub = FrameHub()
                self.hubs.append(hub)
                srv = ThreadingHTTPServer((host, video_base + k), _handler(hub))
                srv.daemon_threads = True
                self.servers.append(srv)
                th = threading.Thread(target=srv.serve_forever, name=f"mjpeg-{k}", daemon=True)
                th.start()
                self.threads.append(th)
        except OSError:
            self.close()
            raise
        self._frame_time_us = -1

    def pump_in(self) -> None:
        for i, s in enumerate(self.socks):
            while True:
                try:
                    data, addr = s.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                self.peers[i].heard_from(addr, valid_frame(self.dialect, data), self.clock())
                self.world.link(i + 1).write(data)

    def pump_out(self) -> None:
        for i, s in enumerate(self.socks):
            data = self.world.link(i + 1).read()
            if not data:
                continue
            for addr in self.peers[i].addresses(self.clock()):
                for start in range(0, len(data), 1400):
                    try:
                        s.sendto(data[start:start + 1400], addr)
                    except OSError:
                        break
        w = self.world
        if w.cameras is not None and w.frame_time_us != self._frame_time_us:
            self._frame_time_us = w.frame_time_us
            for i, hub in enumerate(self.hubs):
                frame, _ = w.camera_frame(i + 1)    # None: a stopped camera sends nothing
                if frame is not None and (hub.clients > 0 or hub.frame is None):
                    hub.publish(frame)

    def close(self) -> None:
        for hub in self.hubs:
            hub.close()
        for srv in self.servers:
            srv.shutdown()
            srv.server_close()
        for s in self.socks:
            s.close()


class WiredPtys:
    """Each blimp's wired serial port (port 1, trusted: SETUP_SIGNING, `blimp-gs keys install`)
    as a pseudo-terminal: DIR/blimpk is a symlink to its /dev/pts/N, which any serial client opens
    (pymavlink `mavlink_connection("DIR/blimp2", baud=57600)`, `blimp-gs keys install FILE --port
    DIR/blimp2`). Raw mode, no line discipline; bytes no one reads are dropped. The simulator keeps
    the terminal open, so a client may close and reopen it."""

    def __init__(self, world: World, folder: str | Path):
        self.world = world
        self.folder = Path(folder)
        self.paths: list[Path] = []
        self.fds: list[tuple[int, int]] = []
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            for k in world.sysids:
                path = self.folder / f"blimp{k}"
                if path.is_symlink():
                    path.unlink()                 # left by an earlier run
                elif path.exists():
                    raise OSError(f"{path} exists and is not a symlink: not replaced")
                master, slave = os.openpty()
                self.fds.append((master, slave))
                tty.setraw(slave)
                os.set_blocking(master, False)
                os.symlink(os.ttyname(slave), path)
                self.paths.append(path)
        except OSError:
            self.close()
            raise

    def pump_in(self) -> None:
        for k, (master, _) in zip(self.world.sysids, self.fds, strict=True):
            while True:
                try:
                    data = os.read(master, 4096)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:   # EIO: nothing open at the other end just now
                    break
                if not data:
                    break
                self.world.wired(k).write(data)

    def pump_out(self) -> None:
        for k, (master, _) in zip(self.world.sysids, self.fds, strict=True):
            data = self.world.wired(k).read()
            if not data:
                continue
            try:
                os.write(master, data)
            except OSError:       # full (nobody reads) or closed: dropped, as on a real wire
                pass

    def close(self) -> None:
        for path in self.paths:
            try:
                path.unlink()
            except OSError:
                pass
        for fds in self.fds:
            for fd in fds:
                os.close(fd)
        self.paths, self.fds = [], []


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="blimp-sitl", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    board = sub.add_parser("chessboard", help="a video of a chessboard through a simulated "
                           "lens, for blimp-gs calibrate --chessboard")
    board.add_argument("--lens", default="wide120", choices=sorted(LENS_PRESETS))
    board.add_argument("--frames", type=int, default=40, help="board poses (default 40)")
    board.add_argument("--pattern", default="9x6", help="inner corners, COLSxROWS")
    board.add_argument("--square", type=float, default=0.04, metavar="M",
                       help="the squares' side [m] (default 0.04)")
    board.add_argument("--seed", type=int, default=1)
    board.add_argument("--out", default="chessboard.avi", help="the MJPEG AVI to write")
    run = sub.add_parser("run", help="run a simulated swarm with UDP MAVLink and MJPEG endpoints")
    run.add_argument("--blimps", type=int, default=3, help="number of blimps (1..12)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--scenario", default="line", choices=sorted(SCENARIOS))
    run.add_argument("--speedup", default="1", help="X simulated seconds per wall second, or max")
    run.add_argument("--radio", default="wifi", choices=sorted(RADIO_PRESETS))
    run.add_argument("--lens", default="pinhole", choices=sorted(LENS_PRESETS),
                     help="the cameras' lens (pinhole: 320 x 240, 70 deg; wide120: 640 x 480, "
                          "about 121 deg with barrel distortion; docs/sitl.md)")
    run.add_argument("--room", default="lab", choices=sorted(ROOM_PRESETS),
                     help="the room (lab: 12 x 8 x 3 m; hall: 30 x 20 x 6 m)")
    run.add_argument("--livery", default="tinted", choices=["tinted", "band"],
                     help="tinted: whole envelope in the identity colour (default); band: the "
                          "colour band only, which a follower straight behind cannot see")
    run.add_argument("--aruco", action="store_true", help="ArUco markers on the bands")
    run.add_argument("--log", default=None, help="ground-truth CSV path")
    run.add_argument("--duration", type=float, default=math.inf,
                     help="stop after this many simulated seconds (default: until Ctrl-C)")
    run.add_argument("--host", default="127.0.0.1")
    run.add_argument("--mavlink-port-base", type=int, default=14560)
    run.add_argument("--video-port-base", type=int, default=8600)
    run.add_argument("--wired-pty", metavar="DIR", default=None,
                     help="also serve each blimp's wired serial port (trusted: SETUP_SIGNING, "
                     "blimp-gs keys install) as a pseudo-terminal at DIR/blimpK")
    run.add_argument("--storage", metavar="DIR", default=None,
                     help="keep each blimp's storage (parameters, signing key and clock) in "
                     "DIR/blimpK across restarts, as a board's flash does (default: in memory, "
                     "lost at exit)")
    run.add_argument("--qemu", action="store_true", help=argparse.SUPPRESS)  # blimp-flash hil
    sub.add_parser("experiment", add_help=False,
                   help="the paper's Table I experiment (blimp-sitl experiment --help)")
    return ap


def run(args) -> int:
    from dataclasses import replace

    from sitl.params import SimParams

    try:
        speedup = parse_speedup(args.speedup)
    except ValueError as exc:
        print(f"blimp-sitl: {exc}", file=sys.stderr)
        return 2
    if not 1 <= args.blimps <= 12:
        print(f"blimp-sitl: --blimps must be in 1..12, got {args.blimps}", file=sys.stderr)
        return 2
    if args.qemu:   # the simulator does not import the board tools (they import it)
        print("blimp-sitl: the flashed image in QEMU is `blimp-flash hil --blimps N` now "
              "(docs/board.md)", file=sys.stderr)
        return 2
    params = SimParams(room=ROOM_PRESETS[args.room], camera=lens_preset(args.lens))
    if args.aruco:
        params = replace(params, camera=replace(params.camera, aruco=True))
    storage = Path(args.storage).resolve() if args.storage else None
    try:
        world = World(args.blimps, seed=args.seed, scenario=args.scenario, params=params,
                      radio=args.radio, log_path=args.log, livery=args.livery,
                      storage_root=storage)
    except FirmwareMissing as exc:
        print(f"blimp-sitl: the firmware is not available ({exc}); try `make sitl`",
              file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"blimp-sitl: cannot use --storage {args.storage}: {exc}", file=sys.stderr)
        return 1
    try:
        ends = Endpoints(world, args.host, args.mavlink_port_base, args.video_port_base)
    except OSError as exc:
        world.close()
        print(f"blimp-sitl: cannot open the endpoints: {exc}", file=sys.stderr)
        return 1
    wired = None
    if args.wired_pty:
        try:
            wired = WiredPtys(world, args.wired_pty)
        except OSError as exc:
            ends.close()
            world.close()
            print(f"blimp-sitl: cannot make the wired ports in {args.wired_pty}: {exc}",
                  file=sys.stderr)
            return 1
    stop = threading.Event()
    old = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"blimp-sitl: {args.blimps} blimps, scenario {args.scenario}, seed {args.seed}, "
          f"radio {args.radio}, speedup {args.speedup}", flush=True)
    for k in world.sysids:
        print(f"  blimp {k}: mavlink udp:{args.host}:{args.mavlink_port_base + k} (sysid {k})  "
              f"camera http://{args.host}:{args.video_port_base + k}/stream.mjpg", flush=True)
        if wired is not None:
            print(f"  blimp {k}: wired serial {wired.paths[k - 1]}", flush=True)
        if storage is not None:
            print(f"  blimp {k}: storage {storage / f'blimp{k}'}", flush=True)
    print("  Ctrl-C to stop", flush=True)
    clock = Clock(speedup)
    end_us = math.inf if math.isinf(args.duration) else int(args.duration * 1e6)
    warned_at_us = -10**12
    try:
        while not stop.is_set() and world.time_us < end_us:
            ends.pump_in()
            if wired is not None:
                wired.pump_in()
            world.step(STEP_S)
            ends.pump_out()
            if wired is not None:
                wired.pump_out()
            clock.wait_until(world.time_us)
            if clock.behind_s > 1.0 and world.time_us - warned_at_us > 10_000_000:
                warned_at_us = world.time_us
                print(f"blimp-sitl: {clock.behind_s:.1f} s behind --speedup {args.speedup} "
                      f"(the CPU does not keep up; simulated time stays exact)", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        ends.close()
        if wired is not None:
            wired.close()
        sim_s = world.time_us * 1e-6
        collisions = len(world.collisions)
        world.close()
        print(f"blimp-sitl: stopped after {sim_s:.1f} simulated s, {collisions} collisions",
              flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["experiment"]:   # its own parser: sitl/experiment.py (docs/experiment.md)
        from sitl.experiment import main as experiment_main
        return experiment_main(argv[1:])
    args = build_parser().parse_args(argv)
    if args.command == "run":
        return run(args)
    if args.command == "chessboard":
        return chessboard(args)
    return 2


def chessboard(args) -> int:
    """`blimp-sitl chessboard`: frames of a printed chessboard through a simulated lens, as a
    video for `blimp-gs calibrate --chessboard` (sitl/chessboard.py)."""
    import numpy as np

    from sitl.chessboard import chessboard_frames, write_video

    try:
        cols, rows = (int(v) for v in args.pattern.lower().split("x"))
        if cols < 3 or rows < 3 or cols == rows:
            raise ValueError
    except ValueError:
        print(f"blimp-sitl chessboard: --pattern takes COLSxROWS inner corners, at least 3 "
              f"each and not square (e.g. 9x6), got {args.pattern!r}", file=sys.stderr)
        return 2
    if not (args.frames >= 1 and args.square > 0):
        print("blimp-sitl chessboard: --frames >= 1 and --square > 0", file=sys.stderr)
        return 2
    frames = chessboard_frames(lens_preset(args.lens), args.frames,
                               np.random.default_rng(args.seed), (cols, rows), args.square)
    try:
        write_video(frames, args.out)
    except OSError as exc:
        print(f"blimp-sitl chessboard: {exc}", file=sys.stderr)
        return 1
    h, w = frames[0].shape[:2]
    print(f"blimp-sitl chessboard: {len(frames)} frames {w}x{h} of a {cols}x{rows} board "
          f"({args.square * 1000:g} mm squares) through the {args.lens} lens in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
