"""Shared fixtures: the generated dialect, and building small C programs against its headers.

C programs are compiled into build/tests/ with the same warning flags as the firmware; a program
is rebuilt only when its source or the generated headers change.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

import mavlink_dialect  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
BUILD = REPO / "build" / "tests"
CFLAGS = ["-std=c11", "-O1", "-g", "-Wall", "-Wextra", "-Werror"]


@pytest.fixture(scope="session")
def dialect():
    """The generated Python module of blimp.xml (generated on demand)."""
    return mavlink_dialect.load()


@pytest.fixture(scope="session")
def mavlink_c_include(dialect) -> Path:
    return mavlink_dialect.c_include_dir()


def build_c(sources: list[Path], name: str, include: Path, extra_flags: list[str] | None = None,
            cc: str = "gcc") -> Path:
    """Compile `sources` into build/tests/<name>, skipping the build when nothing changed."""
    flags = CFLAGS + (extra_flags or []) + ["-isystem", str(include)]
    digest = hashlib.sha256()
    for src in sources:
        digest.update(Path(src).read_bytes())
    digest.update(" ".join(flags).encode())
    for header in sorted((include / "blimp").glob("*.h")):
        digest.update(header.read_bytes())
    BUILD.mkdir(parents=True, exist_ok=True)
    exe = BUILD / name
    stamp = BUILD / f"{name}.sha256"
    if exe.exists() and stamp.exists() and stamp.read_text() == digest.hexdigest():
        return exe
    result = subprocess.run([cc, *flags, "-o", str(exe), *map(str, sources)],
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise AssertionError(f"compiling {name} failed:\n{result.stderr}")
    stamp.write_text(digest.hexdigest())
    return exe
