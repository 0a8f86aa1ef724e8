"""The blimp MAVLink dialect: generation and explicit loading (DESIGN.md, contract 1).

`blimp.xml` beside this file is the one definition. `generate()` runs pymavlink's mavgen into
`build/mavlink/` (C headers under `c/`, the Python module under `python/`); `load()` imports the
generated Python module by path, regenerating it when the XML is newer. Nothing here reads
`MAVLINK_DIALECT` or writes into site-packages.
"""

from __future__ import annotations

import contextlib
import enum
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
import types
from pathlib import Path
from typing import Any

# pymavlink picks MAVLink 1 or 2 when mavutil is first imported, from MAVLINK20: this is the one
# place that sets it; import this package before pymavlink's mavutil.
os.environ.setdefault("MAVLINK20", "1")

NAME = "blimp"
XML_PATH = Path(__file__).resolve().parent / "blimp.xml"
REPO_ROOT = XML_PATH.parent.parent
# Message ids 42600..42649 are this dialect's block (free of the public dialects).
ID_BLOCK = range(42600, 42650)
# Standard messages blimp.xml carries as word-for-word copies of upstream MAVLink, because the
# pinned pymavlink's XML lacks them: id -> (name, upstream CRC extra). Same CRC extra, same frames.
UPSTREAM_COPIES = {300: ("PROTOCOL_VERSION", 217), 435: ("AVAILABLE_MODES", 134),
                   436: ("CURRENT_MODE", 193)}


def build_dir() -> Path:
    """Where generated code goes: `$BLIMP_BUILD_DIR/mavlink` or `<repo>/build/mavlink`."""
    root = os.environ.get("BLIMP_BUILD_DIR")
    return (Path(root) if root else REPO_ROOT / "build") / "mavlink"


def c_include_dir() -> Path:
    """The folder to pass as `-isystem`; `#include <blimp/mavlink.h>` then works."""
    return build_dir() / "c"


def python_module_path() -> Path:
    return build_dir() / "python" / f"{NAME}.py"


def _pymavlink_xml_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def _stage_xml(dest: Path) -> Path:
    """Copy blimp.xml and the public XML files it includes into one folder, so that
    `<include>common.xml</include>` resolves relative to the XML's folder as mavgen expects."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("common.xml", "standard.xml", "minimal.xml"):
        shutil.copyfile(_pymavlink_xml_dir() / name, dest / name)
    staged = dest / XML_PATH.name
    shutil.copyfile(XML_PATH, staged)
    return staged


def _mavgen(language: str, output: Path, xml: Path) -> None:
    from pymavlink.generator import mavgen

    # The schema's unit list lacks N and N.m; tests/dialect checks our units instead.
    opts = mavgen.Opts(str(output), wire_protocol="2.0", language=language, validate=True,
                       strict_units=False)
    chatter = io.StringIO()
    with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
        ok = mavgen.mavgen(opts, [str(xml)])
    if not ok:
        raise RuntimeError(f"mavgen ({language}) failed on {XML_PATH}:\n{chatter.getvalue()}")


def xml_digest() -> str:
    """SHA-256 of blimp.xml, recorded beside the generated code to detect stale output."""
    return hashlib.sha256(XML_PATH.read_bytes()).hexdigest()


# Connect-time compatibility check (docs/dialect.md "Compatibility"): the firmware reports these
# 8 ASCII hex digits in AUTOPILOT_VERSION.flight_custom_version
# (build/firmware/gen/dialect_checksum.h).
CHECKSUM_LEN = 8


def dialect_checksum() -> bytes:
    """The first 8 hex digits of the SHA-256 of blimp.xml, in ASCII (QGroundControl shows this
    field as text): what a blimp built from this checkout reports in
    AUTOPILOT_VERSION.flight_custom_version."""
    return xml_digest()[:CHECKSUM_LEN].encode("ascii")


def dialect_mismatch(flight_custom_version, sysid: int | None = None) -> str | None:
    """None when a blimp's AUTOPILOT_VERSION.flight_custom_version (bytes or the list pymavlink
    decodes) names this dialect; else the message the ground station shows before refusing it."""
    reported = bytes(flight_custom_version)[:CHECKSUM_LEN]
    ours = dialect_checksum()
    if reported == ours:
        return None
    who = f"blimp {sysid}" if sysid is not None else "the blimp"
    text = reported.decode("ascii", "replace")
    built = ("an unknown dialect" if not any(reported) else
             f"dialect {text}" if text.isalnum() else f"dialect bytes {reported.hex()}")
    return (f"{who} was built with {built}, this ground station speaks dialect {ours.decode()} "
            f"({XML_PATH.name}): flash it with this checkout's firmware "
            f"(make firmware, then blimp-flash write build/firmware/stm32f405/blimp.hex "
            f"--port PORT)")


def is_current() -> bool:
    stamp = build_dir() / "xml.sha256"
    return (stamp.exists() and stamp.read_text().strip() == xml_digest()
            and python_module_path().exists()
            and (c_include_dir() / NAME / "mavlink.h").exists())


def generate(force: bool = False) -> Path:
    """Generate the C headers and the Python module into build/mavlink (atomically)."""
    out = build_dir()
    if not force and is_current():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="mavlink.", dir=out.parent))
    try:
        xml = _stage_xml(tmp / "xml")
        _mavgen("C", tmp / "c", xml)
        (tmp / "python").mkdir()
        _mavgen("Python3", tmp / "python" / f"{NAME}.py", xml)
        (tmp / "xml.sha256").write_text(xml_digest() + "\n")
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out


_loaded: types.ModuleType | None = None


def load() -> types.ModuleType:
    """Import the generated Python module for this dialect (generating it when missing or stale).

    The module is loaded under the private name `blimp_mavlink_dialect`, so it never shadows or
    replaces pymavlink's own dialect modules.
    """
    global _loaded
    if _loaded is not None:
        return _loaded
    generate()
    spec = importlib.util.spec_from_file_location("blimp_mavlink_dialect", python_module_path())
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    _loaded = module
    return module


def int_enum(name: str, python_name: str, module: str, flag: bool = False) -> Any:
    """An IntEnum (IntFlag when `flag`) of the dialect's enum `name`, members named without the
    enum's prefix (BLIMP_ROLE_LEADER -> LEADER), the generated *_ENUM_END left out: Python code
    takes enum values from blimp.xml through this, never from a copy. `python_name` and
    `module` are where it is bound (so that it pickles)."""
    entries = load().enums[name]
    prefix = name + "_"
    members = {e.name[len(prefix):] if e.name.startswith(prefix) else e.name: value
               for value, e in sorted(entries.items()) if not e.name.endswith("_ENUM_END")}
    return (enum.IntFlag if flag else enum.IntEnum)(python_name, members, module=module,
                                                   qualname=python_name)
