"""A session's camera video, as it arrived (issue 20, "Recorded flights with video, and replay").

`VideoRecorder` keeps each camera's received JPEG bytes, not re-encoded, in segment files
`<session>/video/blimp<k>-<n>.mjpg` (the JPEGs back to back: `ffplay -f mjpeg FILE` plays one),
and one line per frame in `<session>/video/index.jsonl`:

    {"observer": k, "seq": s, "segment": "blimp1-0.mjpg", "offset": o, "length": n,
     "captured_s": t, "arrival_unix_s": u}

`captured_s` is the session time the ground station gave the frame (its camera thread's clock at
the read, minus the session's start: what the pipeline used), written exactly (a float's repr);
`arrival_unix_s` is the wall clock then. An MJPEG camera sends no capture time, so the two are
the same instant, on two clocks.

Disk use is bounded: a segment is closed at `segment_bytes`, and while the video holds more than
`max_bytes` the oldest closed segment is deleted (its index lines stay, and say which segment
they were in: replay skips frames whose segment is gone). Camera threads write concurrently; one
lock orders them. `VideoReader` reads a recording back.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

JPEG_SOI = b"\xff\xd8"
INDEX_NAME = "index.jsonl"
DEFAULT_SEGMENT_BYTES = 64 << 20
DEFAULT_MAX_BYTES = 1 << 30


class VideoRecorder:
    """Write the received JPEGs of every camera of one session into `folder` (created)."""

    def __init__(self, folder: str | Path, t0: float, max_bytes: int = DEFAULT_MAX_BYTES,
                 segment_bytes: int = DEFAULT_SEGMENT_BYTES,
                 wall_clock: Callable[[], float] = time.time):
        if max_bytes <= 0 or segment_bytes <= 0:
            raise ValueError(f"video size limits must be positive: max {max_bytes} B, "
                             f"segment {segment_bytes} B")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.t0 = t0                       # the session's start on the camera threads' clock
        self.max_bytes = max_bytes
        self.segment_bytes = min(segment_bytes, max_bytes)
        self.wall_clock = wall_clock
        self._lock = threading.Lock()
        self._index = open(self.folder / INDEX_NAME, "a", encoding="utf-8")  # noqa: SIM115
        self._open: dict[int, tuple[str, object, int]] = {}   # observer -> (name, file, size)
        self._next_segment: dict[int, int] = {}
        self._closed: list[tuple[str, int]] = []               # (name, size), oldest first
        self.bytes_on_disk = 0
        self.frames = 0
        self.bytes_written = 0
        self.deleted_segments = 0
        self.refused = 0                   # frames that were not JPEG (not recorded)
        self.closed = False

    def write(self, observer: int, seq: int, captured: float, jpeg: bytes) -> bool:
        """Record one received frame (`captured` on the camera threads' clock). Returns False
        (and records nothing) for bytes that are not a JPEG, or once closed."""
        if not jpeg.startswith(JPEG_SOI):
            with self._lock:
                self.refused += 1
            return False
        with self._lock:
            if self.closed:
                return False
            name, f, size = self._segment(observer, len(jpeg))
            f.write(jpeg)
            self._open[observer] = (name, f, size + len(jpeg))
            line = {"observer": observer, "seq": seq, "segment": name, "offset": size,
                    "length": len(jpeg), "captured_s": captured - self.t0,
                    "arrival_unix_s": round(self.wall_clock(), 6)}
            self._index.write(json.dumps(line) + "\n")
            self.frames += 1
            self.bytes_written += len(jpeg)
            self.bytes_on_disk += len(jpeg)
            self._bound()
            return True

    def _segment(self, observer: int, need: int) -> tuple[str, object, int]:
        """The observer's open segment, a fresh one when this frame would overfill it."""
        cur = self._open.get(observer)
        if cur is not None and cur[2] > 0 and cur[2] + need > self.segment_bytes:
            cur[1].close()
            self._closed.append((cur[0], cur[2]))
            cur = None
        if cur is None:
            n = self._next_segment.get(observer, 0)
            self._next_segment[observer] = n + 1
            name = f"blimp{observer}-{n}.mjpg"
            cur = (name, open(self.folder / name, "wb"), 0)  # noqa: SIM115 - closed above/close()
            self._open[observer] = cur
        return cur

    def _bound(self) -> None:
        """Delete the oldest closed segments while the video is over max_bytes."""
        while self.bytes_on_disk > self.max_bytes and self._closed:
            name, size = self._closed.pop(0)
            (self.folder / name).unlink(missing_ok=True)
            self.bytes_on_disk -= size
            self.deleted_segments += 1

    def flush(self) -> None:
        with self._lock:
            if self.closed:
                return
            self._index.flush()
            for _, f, _ in self._open.values():
                f.flush()

    def close(self) -> None:
        with self._lock:
            if self.closed:
                return
            self.closed = True
            for _, f, _ in self._open.values():
                f.close()
            self._index.close()


@dataclass(frozen=True)
class RecordedFrame:
    observer: int
    seq: int
    captured_s: float       # session time, as the live pipeline had it
    arrival_unix_s: float
    jpeg: bytes | None      # None: its segment was deleted (the size cap) or is cut short


class VideoReader:
    """The frames of a recording, in the order they were recorded."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.index_path = self.folder / INDEX_NAME
        if not self.index_path.is_file():
            raise FileNotFoundError(f"no recorded video in {self.folder} (no {INDEX_NAME}: "
                                    f"was the session flown with --no-video?)")
        self.bad_lines = 0

    def __iter__(self) -> Iterator[RecordedFrame]:
        files: dict[str, object] = {}
        try:
            with open(self.index_path, encoding="utf-8") as index:
                for text in index:
                    try:
                        line = json.loads(text)
                        name, off, n = line["segment"], int(line["offset"]), int(line["length"])
                        fields = (int(line["observer"]), int(line["seq"]),
                                  float(line["captured_s"]), float(line["arrival_unix_s"]))
                    except (ValueError, KeyError, TypeError):
                        self.bad_lines += 1     # a line cut by a crash, or edited by hand
                        continue
                    if name not in files:
                        path = self.folder / Path(name).name
                        files[name] = open(path, "rb") if path.is_file() else None  # noqa: SIM115
                    f = files[name]
                    jpeg = None
                    if f is not None:
                        f.seek(off)
                        data = f.read(n)
                        jpeg = data if len(data) == n else None
                    yield RecordedFrame(*fields, jpeg)
        finally:
            for f in files.values():
                if f is not None:
                    f.close()
