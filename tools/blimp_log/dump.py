"""`blimp-log dump` (issue 9): messages filtered by type, system id, time range and field
conditions, written as text (pymavlink's rendering), JSON lines (`{"t_us", "t_s", "sysid",
"compid", "type", "fields": {...}}`) or CSV (one type: `_t_us,_t_s,_sysid,_compid,` + fields).
A condition is `field OP value`, OP one of < <= > >= == != & (bit test); `field[i]` indexes an
array. It is parsed here with a regular expression and evaluated by comparison only (never eval).
"""

from __future__ import annotations

import csv
import json
import math
import operator
import re
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import IO, Any

from tools.blimp_log.reader import Record

_COND = re.compile(
    r"^\s*([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?\s*(<=|>=|==|!=|<|>|=|&)\s*(.*?)\s*$")
_NUMERIC_OPS: dict[str, Callable[[Any, Any], bool]] = {
    "<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge,
    "==": operator.eq, "=": operator.eq, "!=": operator.ne,
}


class ConditionError(ValueError):
    """A --where condition that cannot be parsed."""


@dataclass(frozen=True)
class Condition:
    field: str
    index: int | None
    op: str
    value: float | str

    @staticmethod
    def parse(text: str) -> Condition:
        m = _COND.match(text)
        if not m or m.group(4) == "":
            raise ConditionError(f"bad condition {text!r}: expected FIELD OP VALUE, OP one of "
                                 "< <= > >= == != & (e.g. 'height_m>1.2', 'rotor[0]<0', "
                                 "'failsafe&1', 'text==\"failsafe on: setpoint timeout\"')")
        name, index, op, raw = m.groups()
        quoted = len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\""
        value: float | str
        if quoted:
            value = raw[1:-1]
        else:
            try:
                value = int(raw, 0) if op == "&" else float(raw)
            except ValueError:
                value = raw
        if op == "&" and not isinstance(value, int):
            raise ConditionError(f"bad condition {text!r}: '&' needs an integer mask")
        if isinstance(value, str) and op not in ("==", "=", "!="):
            raise ConditionError(f"bad condition {text!r}: a text value takes == or != only")
        return Condition(name, None if index is None else int(index), op, value)

    def matches(self, msg: Any) -> bool:
        """False when the message lacks the field (or the index), or the types do not compare."""
        if self.field not in msg.get_fieldnames():
            return False
        v = getattr(msg, self.field)
        if self.index is not None:
            if not isinstance(v, (list, tuple)) or self.index >= len(v):
                return False
            v = v[self.index]
        if isinstance(v, (bytes, bytearray)):
            v = v.decode("utf-8", "replace")
        if self.op == "&":
            return isinstance(v, int) and bool(v & int(self.value))
        if isinstance(self.value, str):
            return isinstance(v, str) and _NUMERIC_OPS[self.op](v, self.value)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return _NUMERIC_OPS[self.op](float(v), self.value)
        return False


@dataclass
class Filter:
    types: frozenset[str] | None = None      # upper-case message names
    sysids: frozenset[int] | None = None
    t_from_s: float | None = None            # seconds since the log's first record
    t_to_s: float | None = None
    conditions: tuple[Condition, ...] = ()

    def matches(self, rec: Record, t_s: float) -> bool:
        msg = rec.msg
        if self.types is not None and msg.get_type() not in self.types:
            return False
        if self.sysids is not None and msg.get_srcSystem() not in self.sysids:
            return False
        if self.t_from_s is not None and t_s < self.t_from_s:
            return False
        if self.t_to_s is not None and t_s > self.t_to_s:
            return False
        return all(c.matches(msg) for c in self.conditions)


def _plain(v: Any) -> Any:
    """JSON-safe value: non-finite floats become null, bytes become text."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (bytes, bytearray)):
        return v.decode("utf-8", "replace")
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def fields_of(msg: Any) -> list[tuple[str, Any]]:
    return [(name, getattr(msg, name)) for name in msg.get_fieldnames()]


# CSV columns before the message's own; the underscore keeps them apart from field names
CSV_META = ("_t_us", "_t_s", "_sysid", "_compid")


class Writer:
    """One output format; write(rec, t_s) per matching record, close() at the end."""

    def __init__(self, fmt: str, out: IO[str]):
        self.fmt, self.out = fmt, out
        self._csv: Any = None
        self._csv_type: str | None = None
        self.count = 0

    def write(self, rec: Record, t_s: float) -> None:
        msg = rec.msg
        self.count += 1
        if self.fmt == "text":
            stamp = datetime.fromtimestamp(rec.t_us / 1e6, UTC).strftime("%Y-%m-%d %H:%M:%S.%f")
            self.out.write(f"{stamp[:-3]} {t_s:10.3f} {msg.get_srcSystem()}/"
                           f"{msg.get_srcComponent()} {msg}\n")
        elif self.fmt == "jsonl":
            row = {"t_us": rec.t_us, "t_s": round(t_s, 6), "sysid": msg.get_srcSystem(),
                   "compid": msg.get_srcComponent(), "type": msg.get_type(),
                   "fields": {k: _plain(v) for k, v in fields_of(msg)}}
            self.out.write(json.dumps(row, allow_nan=False) + "\n")
        else:
            self._write_csv(rec, t_s)

    def _write_csv(self, rec: Record, t_s: float) -> None:
        msg = rec.msg
        cols, vals = [], []
        for name, v in fields_of(msg):
            if isinstance(v, (list, tuple)):
                cols += [f"{name}[{i}]" for i in range(len(v))]
                vals += [_plain(x) for x in v]
            else:
                cols.append(name)
                vals.append(_plain(v))
        if self._csv is None:
            self._csv = csv.writer(self.out, lineterminator="\n")
            self._csv_type = msg.get_type()
            self._csv.writerow([*CSV_META, *cols])
        elif msg.get_type() != self._csv_type:
            raise ValueError(f"CSV holds one message type ({self._csv_type}); got "
                             f"{msg.get_type()}: pass --type")
        self._csv.writerow([rec.t_us, f"{t_s:.6f}", msg.get_srcSystem(), msg.get_srcComponent(),
                            *["" if v is None else v for v in vals]])
