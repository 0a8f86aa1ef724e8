"""Streaming .tlog reader (issue 9): each record is an 8-byte big-endian timestamp (microseconds
since the Unix epoch) followed by one raw MAVLink frame, the format of pymavlink's mavlogfile,
MAVProxy and QGroundControl. Frames are cut and decoded by pymavlink's parser with our generated
dialect; the file is read in fixed-size chunks (bounded memory), damage is reported, not raised.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mavlink_dialect

TIMESTAMP_LEN = 8
CHUNK_BYTES = 1 << 20
# A tlog timestamp outside these years is not one (it catches files that are not tlogs).
MIN_PLAUSIBLE_US = 946_684_800 * 10**6      # 2000-01-01
MAX_PLAUSIBLE_US = 4_102_444_800 * 10**6    # 2100-01-01

TRUNCATED, NOT_A_TLOG, LOST_SYNC = "truncated", "not a tlog", "damaged"


@dataclass(frozen=True)
class Record:
    t_us: int          # the record's timestamp [us since the Unix epoch]
    msg: Any           # a pymavlink message of our dialect (or MAVLink_unknown)
    offset: int        # byte offset of the record's timestamp in the file


@dataclass
class ReadReport:
    """What the reader saw, filled while iterating; final once iteration ends."""
    path: str
    size_bytes: int
    records: int = 0
    bytes_ok: int = 0                         # bytes of complete, framed records
    bad_frames: int = 0                       # framed but undecodable (CRC, length)
    unknown_ids: Counter = field(default_factory=Counter)   # message id -> count
    damage: str | None = None                 # TRUNCATED, NOT_A_TLOG, LOST_SYNC or None
    damage_offset: int | None = None
    damage_detail: str = ""

    def damage_text(self) -> str:
        if self.damage is None:
            return ""
        if self.damage == NOT_A_TLOG:
            return f"{self.path}: not a tlog ({self.damage_detail})"
        return (f"{self.path}: {self.damage} at byte {self.damage_offset} of {self.size_bytes} "
                f"({self.damage_detail}); {self.records} records before it were read")


def unknown_id(msg: Any) -> int | None:
    """The message id of a frame our dialect does not define (pymavlink names it UNKNOWN_<id>)."""
    name = msg.get_type()
    if name.startswith("UNKNOWN_") and name[8:].isdigit():
        return int(name[8:])
    return None


class TlogReader:
    """Iterate over the records of one tlog; `report` describes the file once iteration ends.

    progress(bytes_done, bytes_total) is called about once per chunk read."""

    def __init__(self, path: str | os.PathLike, dialect: Any = None,
                 progress: Callable[[int, int], None] | None = None,
                 chunk_bytes: int = CHUNK_BYTES):
        self.path = Path(path)
        self.dialect = dialect if dialect is not None else mavlink_dialect.load()
        self.progress = progress
        self.chunk_bytes = chunk_bytes
        self.report = ReadReport(str(self.path), self.path.stat().st_size)

    def _damaged(self, kind: str, offset: int, detail: str) -> None:
        rep = self.report
        if rep.records == 0 and kind != TRUNCATED:
            kind = NOT_A_TLOG
        elif rep.records == 0 and kind == TRUNCATED and offset == 0 and rep.size_bytes < 8:
            kind = NOT_A_TLOG
            detail = f"{rep.size_bytes} bytes, shorter than one record"
        rep.damage, rep.damage_offset, rep.damage_detail = kind, offset, detail

    def __iter__(self) -> Iterator[Record]:
        rep = self.report
        parser = self.dialect.MAVLink(None)
        parser.robust_parsing = True
        buf = b""
        pos = 0           # position in buf
        base = 0          # file offset of buf[0]
        eof = False
        with open(self.path, "rb") as f:
            def fill(need: int) -> bool:
                """Make `need` bytes available at pos; False at end of file."""
                nonlocal buf, pos, base, eof
                while len(buf) - pos < need and not eof:
                    chunk = f.read(self.chunk_bytes)
                    if not chunk:
                        eof = True
                        break
                    base += pos
                    buf = buf[pos:] + chunk
                    pos = 0
                    if self.progress is not None:
                        self.progress(base + len(buf), rep.size_bytes)
                return len(buf) - pos >= need

            while True:
                start = base + pos
                if not fill(TIMESTAMP_LEN):
                    if len(buf) - pos:
                        self._damaged(TRUNCATED, start,
                                      f"partial timestamp: {len(buf) - pos} of 8 bytes")
                    return
                t_us = int.from_bytes(buf[pos:pos + TIMESTAMP_LEN], "big")
                if not MIN_PLAUSIBLE_US <= t_us <= MAX_PLAUSIBLE_US:
                    self._damaged(LOST_SYNC, start, f"implausible timestamp {t_us}")
                    return
                pos += TIMESTAMP_LEN
                msg = None
                while msg is None:
                    need = parser.bytes_needed()
                    if not fill(need):
                        held = parser.buf_len()
                        self._damaged(TRUNCATED, start, f"partial MAVLink frame: "
                                      f"{held + len(buf) - pos} of {held + need} bytes")
                        return
                    msg = parser.parse_char(buf[pos:pos + need])
                    pos += need
                name = msg.get_type()
                if name == "BAD_DATA":
                    if msg.reason == "Bad prefix" or parser.buf_len():
                        self._damaged(LOST_SYNC, start, "no MAVLink frame after the timestamp")
                        return
                    rep.bad_frames += 1
                    rep.bytes_ok = base + pos
                    continue
                uid = unknown_id(msg)
                if uid is not None:
                    rep.unknown_ids[uid] += 1
                rep.records += 1
                rep.bytes_ok = base + pos
                yield Record(t_us, msg, start)
