"""Generate the parameter table from firmware/params.toml (STYLE.md: parameters defined once):
<out>/params_table.h (ids PARAM_<NAME>, the const table, the hash of names and types a stored block
carries) and <out>/params.json (for the ground station). Refuses, naming the file and parameter, a
name over 16 characters, duplicates, unknown keys or types, a default outside [min, max].
Usage: gen_params.py PARAMS_TOML OUT_DIR"""

from __future__ import annotations

import json
import math
import re
import sys
import tomllib
from pathlib import Path

NAME_MAX = 16  # MAVLink param_id is char[16]
KEYS = ("name", "type", "default", "min", "max", "unit", "description")
# type -> (C enum, lowest, highest). int values travel C-cast in a float, exact up to 2^24.
TYPES = {
    "float": ("PARAM_TYPE_FLOAT", -3.4e38, 3.4e38),
    "int32": ("PARAM_TYPE_INT32", -(2**24), 2**24),
    "uint8": ("PARAM_TYPE_UINT8", 0, 255),
}
NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")


class ParamError(Exception):
    pass


def _number(value, what: str, integral: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{what} must be a number, not {value!r}")
    if not math.isfinite(value):
        raise ParamError(f"{what} must be finite, not {value!r}")
    if integral and float(value) != math.floor(value):
        raise ParamError(f"{what} must be an integer for this type, not {value!r}")
    return float(value)


def _text(value, what: str) -> str:
    if not isinstance(value, str):
        raise ParamError(f"{what} must be a string, not {value!r}")
    if any(ord(c) < 0x20 for c in value):
        raise ParamError(f"{what} contains a control character")
    return value


def validate(doc: dict) -> list[dict]:
    """The checked list of parameters; raises ParamError naming the parameter."""
    extra = set(doc) - {"param"}
    if extra:
        raise ParamError(f"unknown top-level key(s) {sorted(extra)} (only [[param]] entries)")
    entries = doc.get("param", [])
    if not isinstance(entries, list) or not entries:
        raise ParamError("no [[param]] entries")
    seen: set[str] = set()
    out = []
    for index, entry in enumerate(entries, start=1):
        label = (
            f"param #{index} ({entry.get('name', '?')!r})"
            if isinstance(entry, dict)
            else f"param #{index}"
        )
        try:
            if not isinstance(entry, dict):
                raise ParamError("is not a table")
            unknown = set(entry) - set(KEYS)
            if unknown:
                raise ParamError(f"unknown key(s) {sorted(unknown)}")
            missing = [k for k in KEYS if k not in entry]
            if missing:
                raise ParamError(f"missing key(s) {missing}")
            name = _text(entry["name"], "name")
            if len(name) > NAME_MAX:
                raise ParamError(f"name is {len(name)} characters, over the limit of {NAME_MAX}")
            if not NAME_RE.match(name):
                raise ParamError(
                    "name must be upper case letters, digits and '_', starting with a letter"
                )
            if name in seen:
                raise ParamError("duplicate name")
            seen.add(name)
            ptype = entry["type"]
            if ptype not in TYPES:
                raise ParamError(f"unknown type {ptype!r} (known: {', '.join(TYPES)})")
            _, lowest, highest = TYPES[ptype]
            integral = ptype != "float"
            lo = _number(entry["min"], "min", integral)
            hi = _number(entry["max"], "max", integral)
            default = _number(entry["default"], "default", integral)
            if lo > hi:
                raise ParamError(f"min {lo:g} is above max {hi:g}")
            if lo < lowest or hi > highest:
                raise ParamError(f"[min, max] = [{lo:g}, {hi:g}] does not fit type {ptype}")
            if not lo <= default <= hi:
                raise ParamError(f"default {default:g} is outside [min, max] = [{lo:g}, {hi:g}]")
            unit = _text(entry["unit"], "unit")
            if not unit.isascii():
                raise ParamError("unit must be ASCII")
            description = _text(entry["description"], "description")
        except ParamError as exc:
            raise ParamError(f"{label}: {exc}") from None
        out.append(
            {
                "index": index - 1,
                "name": name,
                "type": ptype,
                "default": default,
                "min": lo,
                "max": hi,
                "unit": unit,
                "description": description,
            }
        )
    return out


def table_hash(params: list[dict]) -> int:
    """FNV-1a (32 bit) over every name and type in order: a stored block from a firmware with
    another table carries another hash and is not read."""
    h = 0x811C9DC5
    for p in params:
        for byte in f"{p['name']}\0{p['type']}\0".encode():
            h = ((h ^ byte) * 0x01000193) & 0xFFFFFFFF
    return h


def _c_string(text: str) -> str:
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 0x20 <= byte < 0x7F and ch != "?":  # '?' escaped: no trigraphs
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def _c_float(value: float) -> str:
    text = repr(float(value))
    return text + "f" if ("e" in text or "." in text) else text + ".0f"


def render_header(params: list[dict], source: str) -> str:
    h = table_hash(params)
    lines = [
        f"/* Generated by firmware/gen_params.py from {source}: do not edit.",
        " * The parameter ids, their definitions (firmware/modules/params.h serves them) and the",
        " * hash of names and types that a stored parameter block must carry. */",
        "#ifndef PARAMS_TABLE_H",
        "#define PARAMS_TABLE_H",
        "#include <stdint.h>",
        "",
        "typedef enum {",
    ]
    lines += [f"    PARAM_{p['name']} = {p['index']}," for p in params]
    lines += [
        f"    PARAM_COUNT = {len(params)}",
        "} param_id_t;",
        "",
        "typedef enum { PARAM_TYPE_FLOAT = 0, PARAM_TYPE_INT32 = 1, PARAM_TYPE_UINT8 = 2 }",
        "    param_type_t;",
        "",
        "typedef struct {",
        "    char name[17];            /* up to 16 characters + NUL */",
        "    param_type_t type;",
        "    float default_value;      /* int types: exact integers (|v| <= 2^24) */",
        "    float min, max;           /* inclusive limits */",
        '    const char *unit;         /* SI unit, "" for none */',
        "    const char *description;",
        "} param_def_t;",
        "",
        f"#define PARAMS_TABLE_HASH 0x{h:08X}u",
        "extern const param_def_t params_table[PARAM_COUNT];",
        "#endif /* PARAMS_TABLE_H */",
        "",
        "#if defined(PARAMS_TABLE_DEFINE) && !defined(PARAMS_TABLE_DEFINED)",
        "#define PARAMS_TABLE_DEFINED",
        "const param_def_t params_table[PARAM_COUNT] = {",
    ]
    for p in params:
        lines.append(
            f"    [PARAM_{p['name']}] = {{{_c_string(p['name'])}, {TYPES[p['type']][0]}, "
            f"{_c_float(p['default'])}, {_c_float(p['min'])}, {_c_float(p['max'])}, "
            f"{_c_string(p['unit'])},\n        {_c_string(p['description'])}}},"
        )
    lines += ["};", "#endif", ""]
    return "\n".join(lines)


def render_json(params: list[dict]) -> str:
    doc = {
        "table_hash": f"0x{table_hash(params):08X}",
        "count": len(params),
        "params": [
            dict(
                p,
                default=(int(p["default"]) if p["type"] != "float" else p["default"]),
                min=(int(p["min"]) if p["type"] != "float" else p["min"]),
                max=(int(p["max"]) if p["type"] != "float" else p["max"]),
            )
            for p in params
        ],
    }
    return json.dumps(doc, indent=1) + "\n"


def _write_if_changed(path: Path, text: str) -> None:
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print("usage: gen_params.py PARAMS_TOML OUT_DIR", file=sys.stderr)
        return 2
    src, out_dir = Path(argv[1]), Path(argv[2])
    try:
        with src.open("rb") as f:
            doc = tomllib.load(f)
        params = validate(doc)
    except (OSError, tomllib.TOMLDecodeError, ParamError) as exc:
        print(f"gen_params: {src}: {exc}", file=sys.stderr)
        return 1
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_if_changed(out_dir / "params.json", render_json(params))
    # The header last and always touched: make compares its time with params.toml.
    (out_dir / "params_table.h").write_text(render_header(params, src.as_posix()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
