"""`blimp-log replay SESSION_DIR` (issue 20): vision, estimation and the swarm layout re-run over a
recorded `blimp-gs fly` session, offline and as fast as the machine goes.

A session folder holds `session.tlog` (every packet, stamped with the session's start on the
wall clock plus the time of the tick that handled it), `frames.jsonl` (one line per processed
frame: its detections and `tlog_bytes`, the tlog's length when the frame reached the
pipeline), `video/` (the received JPEGs, groundstation/recording.py) and `session.json` (the
start time and the swarm). The replay feeds a fresh `Pipeline` in the live order: the tlog's
BLIMP_STATE records and the recorded frames, each frame after exactly the records written
before it. At each of the live control steps (the ground station's "leader" estimate record
starts one) it makes the same estimate records from its own tracks and layout.

It writes into `--out` (default SESSION_DIR/replay): `replay.tlog`, the live tlog with the ground
station's estimate records replaced by the replayed ones (so `blimp-log plot` draws what the
ground station would have seen with today's code), and `frames.jsonl` (the replayed
detections). It reports how the replay compares with the live log: frames whose detections are
identical, and the largest differences of each estimate record kind.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

import mavlink_dialect
from tools.blimp_log.reader import TlogReader

FLOAT_KINDS = ("d", "psi", "lx", "ly", "lh")    # NAMED_VALUE_FLOAT records, by name prefix
FLAG_KINDS = ("v", "lo")                        # NAMED_VALUE_INT records made by estimation
LOOKAHEAD = 32           # frames decoded and detected ahead of the one the pipeline takes


class ReplayError(ValueError):
    """The folder is not a replayable session (a clear message, not a traceback)."""


@dataclass
class ReplayReport:
    frames: int = 0                 # frames the live session processed (frames.jsonl)
    replayed: int = 0               # ... of which the recording held the JPEG
    missing_video: int = 0          # ... whose JPEG was not recorded or was deleted (the cap)
    identical: int = 0              # replayed frames whose detections equal the live ones
    first_mismatch: str | None = None
    steps: int = 0                  # live control steps whose estimate records were remade
    max_abs: dict = field(default_factory=dict)      # kind -> largest |replay - live|
    flag_mismatches: dict = field(default_factory=dict)   # kind -> records that differ
    missing_records: int = 0        # live estimate records the replay could not make
    bad_records: int = 0            # damaged "lat_" records (no such blimp, not a latency)
    session_s: float = 0.0          # the session's length (its last record)
    wall_s: float = 0.0
    video_bytes: int = 0

    @property
    def speed(self) -> float:
        return self.session_s / self.wall_s if self.wall_s > 0 else float("inf")

    def text(self) -> str:
        mb_min = self.video_bytes / 1e6 / (self.session_s / 60.0) if self.session_s else 0.0
        lines = [f"frames: {self.replayed} replayed of {self.frames} processed live "
                 f"({self.missing_video} without recorded video); detections identical in "
                 f"{self.identical} of {self.replayed}",
                 f"estimate records: {self.steps} control steps remade"
                 + (f", {self.missing_records} records not remade" if self.missing_records
                    else "")
                 + (f", {self.bad_records} damaged latency records skipped"
                    if self.bad_records else "")]
        for kind in FLOAT_KINDS:
            if kind in self.max_abs:
                lines.append(f"  {kind}_*: largest |replay - live| {self.max_abs[kind]:.3g}")
        for kind in FLAG_KINDS:
            if kind in self.flag_mismatches:
                lines.append(f"  {kind}_*: {self.flag_mismatches[kind]} records differ")
        lines.append(f"speed: {self.session_s:.1f} s of session in {self.wall_s:.1f} s "
                     f"({self.speed:.1f}x real time); video {self.video_bytes / 1e6:.1f} MB, "
                     f"{mb_min:.1f} MB per minute")
        if self.first_mismatch:
            lines.append(f"first detection mismatch: {self.first_mismatch}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {**asdict(self), "speed": self.speed}


def session_config(info: dict, swarm: str | None = None):
    """The swarm the session flew: --swarm FILE if given, else what session.json names."""
    from groundstation.config import load_swarm, sitl_config, with_calibration

    if swarm is not None:
        return load_swarm(swarm)
    if "swarm" in info:
        return load_swarm(info["swarm"])
    if "sitl" in info:
        cfg = sitl_config(int(info["sitl"]), tinted=info.get("livery", "tinted") == "tinted")
        if "calibration" in info:                 # blimp-gs fly --sitl N --calibration FILE
            cfg = with_calibration(cfg, info["calibration"])
        return cfg
    raise ReplayError("session.json names no swarm: give --swarm FILE")


def _frames(path: Path) -> Iterator[dict]:
    with open(path, encoding="utf-8") as f:
        for text in f:
            try:
                line = json.loads(text)
                if "tlog_bytes" in line:
                    yield line
            except ValueError:
                continue               # a line cut by a crash


def _same_detections(live: list, replayed: list) -> bool:
    return json.loads(json.dumps(live)) == json.loads(json.dumps([asdict(d) for d in replayed]))


def replay(session: str | Path, out: str | Path | None = None, swarm: str | None = None,
           progress: Callable[[int, int], None] | None = None) -> ReplayReport:
    from groundstation.app import (
        SESSION_INFO,
        EstimateRecorder,
        Pipeline,
        SessionLog,
        is_latency,
        telemetry_from_state,
    )
    from groundstation.recording import VideoReader

    wall0 = time.perf_counter()
    session = Path(session)
    need = [session / SESSION_INFO, session / "session.tlog", session / "frames.jsonl"]
    missing = [p.name for p in need if not p.is_file()]
    if missing:
        raise ReplayError(f"{session} is not a recorded session: no {', '.join(missing)} "
                          f"(blimp-gs fly writes them)")
    try:
        info = json.loads((session / SESSION_INFO).read_text())
        t0_unix = float(info["t0_unix"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ReplayError(f"{session / SESSION_INFO}: unreadable ({exc})") from exc
    cfg = session_config(info, swarm)
    dialect = mavlink_dialect.load()
    video = {(f.observer, f.seq): f for f in VideoReader(session / "video")}
    frames = list(_frames(session / "frames.jsonl"))
    out = Path(out) if out is not None else session / "replay"
    log = SessionLog(out, "replay.tlog", "frames.jsonl")
    if log.tlog_bytes:
        log.close()
        raise ReplayError(f"{out / 'replay.tlog'} exists: give another --out")
    pipeline = Pipeline(cfg)
    recorder = EstimateRecorder(dialect, cfg.gcs_sysid)
    report = ReplayReport(frames=len(frames))
    report.video_bytes = sum(len(f.jpeg) for f in video.values() if f.jpeg is not None)
    k = 0
    recorded = [video.get((int(line["observer"]), int(line["seq"]))) for line in frames]

    def work(rec):
        """Decode and detect, off the main thread: one worker, so that each detector stays in one
        thread (more workers measured slower on two cores: the detectors hold the GIL)."""
        if rec is None or rec.jpeg is None:
            return None, None
        img = cv2.imdecode(np.frombuffer(rec.jpeg, np.uint8), cv2.IMREAD_COLOR)
        return img, (pipeline.detect(rec.observer, img) if img is not None else None)

    pool = ThreadPoolExecutor(max_workers=1)
    ahead: dict[int, Future] = {}

    def made(i: int):
        for j in range(i, min(i + LOOKAHEAD, len(frames))):
            if j not in ahead:
                ahead[j] = pool.submit(work, recorded[j])
        return ahead.pop(i).result()

    def frames_until(offset: float, now_s: float) -> None:
        nonlocal k
        while k < len(frames) and frames[k]["tlog_bytes"] <= offset:
            line, rec = frames[k], recorded[k]
            img, detected = made(k)
            k += 1
            if rec is None or rec.jpeg is None:
                report.missing_video += 1
                continue
            dets = pipeline.on_frame(rec.observer, rec.captured_s, img, detected)
            log.frame(rec.observer, rec.seq, now_s, rec.captured_s, dets)
            report.replayed += 1
            if _same_detections(line["detections"], dets):
                report.identical += 1
            elif report.first_mismatch is None:
                report.first_mismatch = (f"blimp {rec.observer} frame {rec.seq} at "
                                         f"{rec.captured_s:.3f} s")

    step: dict[str, tuple[str, float]] = {}   # the live step's remade records, by name
    step_ms = None
    reader = TlogReader(session / "session.tlog", dialect, progress=progress)
    now_s = 0.0
    for r in reader:
        now_s = r.t_us * 1e-6 - t0_unix
        frames_until(r.offset, now_s)
        msg = r.msg
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "BLIMP_STATE" and src in pipeline.status:
            pipeline.on_telemetry(src, telemetry_from_state(msg, now_s))
        elif kind == "BLIMP_SETPOINT" and src == cfg.gcs_sysid:
            # what the live session sent: the own-motion model behind the tracks (delay.py)
            pipeline.on_setpoint_sent(msg.target_system, now_s, msg.mode, msg.torque_z_nm,
                                      msg.force_x_n)
        elif (kind == "NAMED_VALUE_FLOAT" and src == cfg.gcs_sysid
              and _name(msg).startswith("lat_")):
            latency_of = _latency_sysid(_name(msg), pipeline.status)
            if latency_of is None or not is_latency(msg.value):
                report.bad_records += 1      # not one the live session wrote: kept, not taken
            else:
                pipeline.set_latency(latency_of, float(msg.value))
        elif kind in ("NAMED_VALUE_INT", "NAMED_VALUE_FLOAT") and src == cfg.gcs_sysid:
            name = _name(msg)
            if name == "leader":        # a control step's first record: remake its records
                step_ms = msg.time_boot_ms
                step = _remake(pipeline, recorder, int(msg.value), now_s, msg.time_boot_ms)
                report.steps += 1
            if step_ms == msg.time_boot_ms and name in step:
                packet, value = step[name]
                _compare(report, name, value, float(msg.value))
                log.packet(packet, stamp_us=r.t_us)
                continue
            if step_ms == msg.time_boot_ms and name.split("_")[0] in FLOAT_KINDS + FLAG_KINDS:
                report.missing_records += 1
        log.packet(msg.get_msgbuf(), stamp_us=r.t_us)
    frames_until(float("inf"), now_s)
    pool.shutdown()
    log.close()
    report.session_s = now_s
    report.wall_s = time.perf_counter() - wall0
    return report


def _remake(pipeline, recorder, leader: int, now_s: float, time_ms: int) -> dict:
    """The estimate records of one control step, from the replay's tracks and layout: name ->
    (packed record, value), for every pair of blimps (the live step wrote those of whoever
    followed or searched) and the layout in the live step's leader's frame. The swarm's state
    (who leads, who follows whom, the formation modes) is the live one's: its records are
    copied; the replay remakes only what estimation makes."""
    msgs = []
    for obs in pipeline.cfg.order:
        for tgt in pipeline.cfg.order:
            if obs != tgt:
                msgs += recorder.track_records(pipeline.estimate(obs, tgt, now_s), obs, tgt,
                                               time_ms)
    layout = pipeline.layout_at(now_s, leader)
    msgs += recorder.layout_records(layout, time_ms)
    return {_name(m): (recorder.pack(m), float(m.value)) for m in msgs}


def _latency_sysid(name: str, blimps) -> int | None:
    """The blimp a "lat_<k>" record names, or None where k is not one of the session's."""
    digits = name[4:]
    if not (digits.isascii() and digits.isdigit()):
        return None
    sysid = int(digits)
    return sysid if sysid in blimps else None


def _name(msg) -> str:
    name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
    return name.rstrip("\x00")


def _compare(report: ReplayReport, name: str, replayed: float, live: float) -> None:
    kind = name.split("_")[0]
    if kind in FLOAT_KINDS:
        # float32 records: the same value packs to the same bits
        diff = abs(float(np.float32(replayed)) - live)
        report.max_abs[kind] = max(report.max_abs.get(kind, 0.0), diff)
    elif kind in FLAG_KINDS and int(replayed) != int(live):
        report.flag_mismatches[kind] = report.flag_mismatches.get(kind, 0) + 1
