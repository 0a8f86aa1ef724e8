"""The operator UI server (issue 6): aiohttp in the ground station's own asyncio loop serves the
page (static/, no build step) and one websocket per browser: state out as JSON at 10-20 Hz
(state.py), camera tiles out as binary JPEG frames with per-tile flow control (or MJPEG at
/video/K.mjpg), operator commands in: leader pick, sticks for the leader (dead-man: zero once
nothing arrives for 0.5 s), arm/disarm, emergency stop, the switch assistant's accept/ignore.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import math
import secrets
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

import mavlink_dialect
from groundstation.api import StationView
from groundstation.ui import tiles
from groundstation.ui.state import EventLog, Extras, StateBuilder, Watcher
from groundstation.ui.truth import TruthTail

STATIC = Path(__file__).parent / "static"
LOOPBACK = ("127.0.0.1", "localhost", "::1")
_D = mavlink_dialect.load()
MAV_CMD_COMPONENT_ARM_DISARM = _D.MAV_CMD_COMPONENT_ARM_DISARM
MAV_RESULT = {value: entry.name[len("MAV_RESULT_"):].lower().replace("_", " ")
              for value, entry in _D.enums["MAV_RESULT"].items()
              if not entry.name.endswith("_ENUM_END")}
FRAME_ACK_TIMEOUT_S = 2.0       # a tile whose ack never came is sent again after this
FRAMES_IN_FLIGHT = 2            # per tile and browser: sent, not yet drawn


@dataclass
class UiOptions:
    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None         # needed for commands; made up when host is not loopback
    truth_csv: str | None = None     # simulation: `blimp-sitl run --log FILE` for the top view
    video: str = "ws"                # "ws": JPEG frames over the websocket; "mjpeg": <img> streams
    state_hz: float = 15.0
    video_fps: float = 10.0


class Client:
    def __init__(self, ws: web.WebSocketResponse, controls: bool):
        self.ws = ws
        self.controls = controls
        self.last_event = 0
        self.busy = False
        self.sent_seq: dict[int, int] = {}
        self.inflight: dict[int, list[float]] = {}  # sysid -> when its unacked frames left
        self.sticks = False


class UiServer:
    """The page's server for one ground station, seen only through its typed view and commands
    (groundstation/api.py): messages through its subscribe() hook, commands through its
    operator input."""

    def __init__(self, gs: StationView, options: UiOptions | None = None):
        self.gs = gs
        self.opt = options or UiOptions()
        if self.opt.video not in ("ws", "mjpeg"):
            raise ValueError(f"video must be 'ws' or 'mjpeg', not {self.opt.video!r}")
        if self.opt.token is None and self.opt.host not in LOOPBACK:
            self.opt.token = secrets.token_urlsafe(12)
        self.extras = {s: Extras() for s in gs.cfg.order}
        self.log = EventLog()
        self.watcher = Watcher(self.log)
        truth = TruthTail(self.opt.truth_csv) if self.opt.truth_csv else None
        self.builder = StateBuilder(gs, self.extras, truth)
        self.clients: set[Client] = set()
        self.mjpeg_viewers = 0
        self.mjpeg_parts = 0
        self.ws_frames_sent = 0
        self.tiles: dict[int, tuple[int, bytes]] = {}       # sysid -> (camera seq, jpeg)
        self.state_json = ""
        self._arm_asked: dict[int, str] = {}
        self._tasks: list[asyncio.Task] = []
        self._runner: web.AppRunner | None = None
        self.url = ""
        for msg_type, handler in (("SYS_STATUS", self._on_sys_status),
                                  ("HEARTBEAT", self._on_heartbeat),
                                  ("STATUSTEXT", self._on_statustext),
                                  ("COMMAND_ACK", self._on_command_ack)):
            gs.subscribe(msg_type, handler)

    # -- what the blimps say beyond the pipeline's needs (the station's message hook) ------------

    def _on_sys_status(self, sysid: int, msg: Any, now: float) -> None:
        ex = self.extras.get(sysid)
        if ex is not None:
            mv = int(msg.voltage_battery)
            ex.battery_v = None if mv in (0, 65535) else mv / 1000.0
            ex.load_pct = msg.load / 10.0

    def _on_heartbeat(self, sysid: int, msg: Any, now: float) -> None:
        ex = self.extras.get(sysid)
        if ex is not None:
            ex.heartbeat_s = now

    def _on_statustext(self, sysid: int, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(
            "ascii", "replace")
        text = text.rstrip("\x00")
        self.log.add(now, "failsafe" if "failsafe" in text else "blimp",
                     f"blimp {sysid}: {text}", sysid)

    def _on_command_ack(self, sysid: int, msg: Any, now: float) -> None:
        if msg.command == MAV_CMD_COMPONENT_ARM_DISARM:
            what = self._arm_asked.get(sysid, "arm/disarm")
            self.log.add(now, "command", f"blimp {sysid}: {what} "
                         f"{MAV_RESULT.get(msg.result, msg.result)}", sysid)

    # -- commands: all through the operator input, like a keyboard --------------------------

    def handle_command(self, client: Client, cmd: dict) -> dict | None:
        """One command from the page, dispatched through COMMANDS (the operator's go through
        the operator input); returns a reply for the page, or None."""
        kind = cmd.get("type")
        if kind == "frame_ack":
            waiting = client.inflight.get(int(cmd.get("sysid", 0)))
            if waiting:
                waiting.pop(0)
            return None
        if kind == "ping":
            return {"type": "pong", "id": cmd.get("id"), "t_s": round(self.gs.now(), 3)}
        if not client.controls:
            return {"type": "refused", "what": kind, "text": "commands need the token"}
        handler = COMMANDS.get(kind) if isinstance(kind, str) else None
        if handler is None:
            return {"type": "refused", "what": kind, "text": "unknown command"}
        handler(self, client, cmd, self.gs.now())
        return None

    def _sysid_of(self, cmd: dict) -> int:
        s = int(cmd.get("sysid", 0))
        if s not in self.gs.cfg.order:
            raise ValueError(f"no blimp {s} in the swarm")
        return s

    def _cmd_sticks(self, client: Client, cmd: dict, now: float) -> None:
        vals = []
        for key in ("forward", "vertical", "yaw"):
            v = float(cmd.get(key, 0.0))
            vals.append(max(-1.0, min(1.0, v)) if math.isfinite(v) else 0.0)
        self.gs.operator.set_sticks(now, *vals)
        client.sticks = any(vals)

    def _cmd_leader(self, client: Client, cmd: dict, now: float) -> None:
        # an unknown blimp is refused by the swarm (an alert)
        self.gs.operator.request_leader(int(cmd.get("sysid", 0)))

    def _cmd_cancel(self, client: Client, cmd: dict, now: float) -> None:
        self.gs.operator.cancel_switch()

    def _cmd_accept(self, client: Client, cmd: dict, now: float) -> None:
        self.gs.operator.accept_proposal()

    def _cmd_ignore(self, client: Client, cmd: dict, now: float) -> None:
        self.gs.operator.ignore_proposal()
        self.log.add(now, "assistant", "operator ignored the proposal")

    def _cmd_arm_one(self, client: Client, cmd: dict, now: float) -> None:
        s, kind = self._sysid_of(cmd), cmd["type"]
        self._arm_asked[s] = kind
        self.gs.operator.arm(s, kind == "arm")

    def _cmd_arm_every(self, client: Client, cmd: dict, now: float) -> None:
        kind = cmd["type"]
        for s in self.gs.cfg.order:
            self._arm_asked[s] = kind[:-4]
        self.gs.operator.arm(0, kind == "arm_all")
        self.log.add(now, "operator", f"operator: {kind.replace('_', ' ')}")

    def _cmd_estop(self, client: Client, cmd: dict, now: float) -> None:
        for s in self.gs.cfg.order:
            self._arm_asked[s] = "disarm"
        self.gs.operator.emergency_stop()
        self.log.add(now, "estop", "EMERGENCY STOP: disarming every blimp")

    def _zero_sticks(self) -> None:
        self.gs.operator.set_sticks(self.gs.now(), 0.0, 0.0, 0.0)

    # -- HTTP ------------------------------------------------------------------------------------

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/state", self._api_state)
        app.router.add_get(r"/video/{sysid:\d+}.mjpg", self._mjpeg)
        app.router.add_get(r"/video/{sysid:\d+}.jpg", self._snapshot)
        app.router.add_get(r"/static/{name:[a-z0-9_.-]+}", self._static)
        return app

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def _static(self, request: web.Request) -> web.StreamResponse:
        path = STATIC / request.match_info["name"]
        if not path.is_file():
            raise web.HTTPNotFound()
        return web.FileResponse(path, headers={"Cache-Control": "no-store"})

    async def _api_state(self, request: web.Request) -> web.Response:
        state = self.builder.build(self.gs.now())
        state["events"] = list(self.log.items)
        state["ui"] = {"clients": len(self.clients), "mjpeg_viewers": self.mjpeg_viewers,
                       "ws_frames_sent": self.ws_frames_sent, "mjpeg_parts_sent": self.mjpeg_parts,
                       "video": self.opt.video}
        return web.json_response(state)

    def _sysid(self, request: web.Request) -> int:
        s = int(request.match_info["sysid"])
        if s not in self.gs.cfg.order:
            raise web.HTTPNotFound(text=f"no blimp {s}")
        return s

    async def _snapshot(self, request: web.Request) -> web.Response:
        s = self._sysid(request)
        await self._encode_tiles([s])
        got = self.tiles.get(s)
        body = got[1] if got else tiles.placeholder(f"blimp {s}: no camera frame yet")
        return web.Response(body=body, content_type="image/jpeg",
                            headers={"Cache-Control": "no-store"})

    async def _mjpeg(self, request: web.Request) -> web.StreamResponse:
        s = self._sysid(request)
        resp = web.StreamResponse(headers={
            "Content-Type": "multipart/x-mixed-replace; boundary=frame",
            "Cache-Control": "no-store"})
        await resp.prepare(request)
        self.mjpeg_viewers += 1
        last = -1
        try:
            while True:
                got = self.tiles.get(s)
                if got is not None and got[0] != last:
                    last = got[0]
                    await resp.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                     + str(len(got[1])).encode() + b"\r\n\r\n" + got[1] + b"\r\n")
                    self.mjpeg_parts += 1
                await asyncio.sleep(0.5 / self.opt.video_fps)
        except (ConnectionResetError, asyncio.CancelledError, RuntimeError):
            pass
        finally:
            self.mjpeg_viewers -= 1
        return resp

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=5.0, max_msg_size=1 << 16)
        await ws.prepare(request)
        token = request.query.get("token", "")
        controls = self.opt.token is None or hmac.compare_digest(token, self.opt.token)
        client = Client(ws, controls)
        self.clients.add(client)
        hello = {"type": "hello", **self.builder.hello(), "controls": controls,
                 "video": self.opt.video, "state_hz": self.opt.state_hz,
                 "deadman_s": self.gs.operator.deadman_s}
        await ws.send_str(json.dumps(hello))
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                try:
                    cmd = json.loads(msg.data)
                    reply = self.handle_command(client, cmd) if isinstance(cmd, dict) else None
                except (ValueError, TypeError) as exc:
                    reply = {"type": "refused", "what": "?", "text": str(exc)}
                if reply is not None:
                    await ws.send_str(json.dumps(reply))
        finally:
            self.clients.discard(client)
            if client.sticks:         # a browser that goes away stops commanding the leader
                self._zero_sticks()
        return ws

    # -- the loops -------------------------------------------------------------------------------

    async def _send(self, client: Client, texts: list[str]) -> None:
        client.busy = True
        try:
            for t in texts:
                await client.ws.send_str(t)
        except (ConnectionResetError, RuntimeError):
            pass
        finally:
            client.busy = False

    async def _state_loop(self) -> None:
        period = 1.0 / self.opt.state_hz
        loop = asyncio.get_running_loop()
        while True:
            t0 = loop.time()
            try:
                now = self.gs.now()
                state = self.builder.build(now)
                self.watcher.look(self.gs.pipeline, now, state["blimps"])
                self.state_json = json.dumps(state)
                for c in list(self.clients):
                    if c.busy or c.ws.closed:
                        continue        # a slow browser skips states, it never queues them
                    texts = [self.state_json]
                    new = self.log.since(c.last_event)
                    if new:
                        c.last_event = new[-1]["id"]
                        texts.insert(0, json.dumps({"type": "events", "events": new}))
                    loop.create_task(self._send(c, texts))
            except Exception as exc:  # noqa: BLE001 - the UI must never stop the flight
                print(f"ui: state error: {exc!r}", file=sys.stderr)
            await asyncio.sleep(max(0.0, period - (loop.time() - t0)))

    def _marks(self, sysid: int, now: float) -> list[tiles.Mark]:
        p = self.gs.pipeline
        leader = p.swarm.leader
        out = []
        for d in p.status[sysid].last_detections:
            est = p.estimate(sysid, d.sysid, now)
            bgr = tiles.identity_bgr(self.gs.cfg.blimp(d.sysid).identity.hue_range)
            out.append(tiles.Mark(d.sysid, tuple(d.bbox_px),
                                  est.distance_m if est is not None and est.valid else None,
                                  est.bearing_rad if est is not None and est.valid else None,
                                  bgr, d.sysid == leader, bool(d.clipped)))
        return out

    async def _encode_tiles(self, sysids: list[int]) -> list[int]:
        """Encode the newest frame of each camera that has a new one; returns those encoded."""
        now = self.gs.now()
        work = []
        for s in sysids:
            cam = self.gs.cameras.get(s)
            got = cam.latest() if cam is not None else None
            if got is None or (s in self.tiles and self.tiles[s][0] == got[0]):
                continue
            role = self.gs.pipeline.swarm.role(s).name.lower()
            work.append((s, got[0], got[2], self._marks(s, now), f"blimp {s} {role} #{got[0]}"))
        if not work:
            return []

        def run() -> list[tuple[int, int, bytes]]:
            return [(s, seq, tiles.encode(frame, marks, cap)) for s, seq, frame, marks, cap
                    in work]

        for s, seq, data in await asyncio.to_thread(run):
            self.tiles[s] = (seq, data)
        return [w[0] for w in work]

    async def _video_loop(self) -> None:
        period = 1.0 / self.opt.video_fps
        loop = asyncio.get_running_loop()
        order = list(self.gs.cfg.order)
        while True:
            t0 = loop.time()
            try:
                ws_clients = [c for c in self.clients if not c.ws.closed] \
                    if self.opt.video == "ws" else []
                if ws_clients or self.mjpeg_viewers:
                    await self._encode_tiles(order)
                for c in ws_clients:
                    for s in order:
                        got = self.tiles.get(s)
                        if got is None or c.sent_seq.get(s) == got[0]:
                            continue
                        waiting = [t for t in c.inflight.get(s, [])
                                   if t0 - t < FRAME_ACK_TIMEOUT_S]
                        if len(waiting) >= FRAMES_IN_FLIGHT:
                            c.inflight[s] = waiting
                            continue       # this browser has not drawn the last ones yet
                        waiting.append(t0)
                        c.inflight[s], c.sent_seq[s] = waiting, got[0]
                        with contextlib.suppress(ConnectionResetError, RuntimeError):
                            await c.ws.send_bytes(bytes([s]) + got[1])
                            self.ws_frames_sent += 1
            except Exception as exc:  # noqa: BLE001
                print(f"ui: video error: {exc!r}", file=sys.stderr)
            await asyncio.sleep(max(0.0, period - (loop.time() - t0)))

    # -- start / stop ----------------------------------------------------------------------------

    async def start(self) -> str:
        self._runner = web.AppRunner(self.app(), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.opt.host, self.opt.port)
        await site.start()
        port = self.opt.port
        if port == 0:
            port = site._server.sockets[0].getsockname()[1]  # noqa: SLF001 - the chosen port
        self.port = port
        host = self.opt.host if ":" not in self.opt.host else f"[{self.opt.host}]"
        self.url = f"http://{host}:{port}/"
        if self.opt.token:
            self.url += f"?token={self.opt.token}"
        self._tasks = [asyncio.create_task(t()) for t in (self._state_loop, self._video_loop)]
        return self.url

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for c in list(self.clients):
            with contextlib.suppress(Exception):
                await c.ws.close()
        if self._runner is not None:
            await self._runner.cleanup()



# the page's commands (JSON "type") -> UiServer handler; each goes to the operator input
COMMANDS = {
    "sticks": UiServer._cmd_sticks, "leader": UiServer._cmd_leader,
    "cancel": UiServer._cmd_cancel, "accept": UiServer._cmd_accept,
    "ignore": UiServer._cmd_ignore, "arm": UiServer._cmd_arm_one,
    "disarm": UiServer._cmd_arm_one, "arm_all": UiServer._cmd_arm_every,
    "disarm_all": UiServer._cmd_arm_every, "estop": UiServer._cmd_estop,
}

async def run_with_ui(gs: Any, options: UiOptions | None = None,
                      duration_s: float | None = None, announce=print):
    """Serve the UI while the ground station flies; returns gs.run()'s statistics."""
    ui = UiServer(gs, options)
    url = await ui.start()
    announce(f"blimp-gs: operator UI at {url}")
    if ui.opt.token:
        announce(f"blimp-gs: commands need the token {ui.opt.token} (in the URL above)")
    try:
        return await gs.run(duration_s)
    finally:
        await ui.stop()
