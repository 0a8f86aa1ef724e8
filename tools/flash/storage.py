"""The board's storage as bytes: a parameter block in the firmware's layout (modules/params.c:
'BPRM', layout 1, count, table hash, values, CRC-32, from build/firmware/gen/params.json) inside a
storage record in the STM32F405 board's layout (boards/stm32f405/storage.c: sequence number, slot
lengths, CRC-32, commit word, then 2 x 2 KiB of slots), for one 16 KiB flash sector. Used to preload
an emulated board's flash (QEMU) with chosen parameters, e.g. each blimp's SYSID."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PARAMS_JSON = REPO / "build" / "firmware" / "gen" / "params.json"
PARAMS_MAGIC = 0x4D525042           # "BPRM"
PARAMS_LAYOUT = 1
STORAGE_COMMIT = 0x52545342         # "BSTR"
SLOT_SIZE = 2048
SLOTS = 2                           # HAL_STORAGE_PARAMS, HAL_STORAGE_SIGNING
SECTOR_BYTES = 16 * 1024


def params_block(values: dict[str, float], table: Path = PARAMS_JSON) -> bytes:
    """Every parameter at its default except those named in values."""
    t = json.loads(table.read_text())
    unknown = set(values) - {p["name"] for p in t["params"]}
    if unknown:
        raise KeyError(f"unknown parameters: {sorted(unknown)}")
    out = struct.pack("<IHHI", PARAMS_MAGIC, PARAMS_LAYOUT, t["count"], int(t["table_hash"], 16))
    for p in sorted(t["params"], key=lambda p: p["index"]):
        v = values.get(p["name"], p["default"])
        out += struct.pack("<f", v) if p["type"] == "float" else struct.pack("<i", int(v))
    return out + struct.pack("<I", zlib.crc32(out))


def record(seq: int, slots: list[bytes], commit: bool = True, crc_ok: bool = True) -> bytes:
    """One sector holding a storage record; commit=False is a save cut before its last word,
    crc_ok=False one whose data went bad."""
    slots = list(slots) + [b""] * (SLOTS - len(slots))
    lens = [len(s) for s in slots]
    crc = zlib.crc32(struct.pack("<I", seq) + struct.pack(f"<{SLOTS}H", *lens)
                     + b"".join(slots))
    if not crc_ok:
        crc ^= 1
    head = struct.pack("<I", seq) + struct.pack(f"<{SLOTS}H", *lens) + struct.pack("<I", crc)
    head += struct.pack("<I", STORAGE_COMMIT) if commit else b"\xff" * 4
    body = b"".join(s + b"\xff" * (SLOT_SIZE - len(s)) for s in slots)
    sector = head + body
    return sector + b"\xff" * (SECTOR_BYTES - len(sector))


def blank() -> bytes:
    return b"\xff" * SECTOR_BYTES
