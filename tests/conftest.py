"""Shared fixtures: the generated dialect, and building small C programs against its headers.

C programs are compiled into build/tests/ with the same warning flags as the firmware; a program
is rebuilt only when its source or the generated headers change.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import random
import socket
import subprocess
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
# a ground-station controller or frame-handling exception is raised in tests (and in the
# processes they start), never held as HOLD (groundstation/app.py STRICT_ENV)
os.environ["BLIMP_GS_STRICT"] = "1"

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


def free_port_base(count: int) -> int:
    """A port base with base+1..base+count free for both UDP and TCP on 127.0.0.1 (blimp k of a
    `blimp-sitl run` uses base+k for MAVLink or video)."""
    for _ in range(200):
        base = random.randrange(20000, 60000)
        socks = []
        try:
            for k in range(1, count + 1):
                for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                    s = socket.socket(socket.AF_INET, kind)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range")


def sitl_missing(*modules: str) -> str:
    """Why a simulator flight cannot run here ("" when it can): a module missing, or the SITL
    firmware library not building or lacking entry points. For precise skipif reasons."""
    for mod in modules:
        if importlib.util.find_spec(mod) is None:
            return f"{mod} is missing"
    from sitl.firmware import FirmwareMissing, build, missing_entry_points

    try:
        build()
    except FirmwareMissing as exc:
        return f"the SITL firmware library does not build: {str(exc)[:200]}"
    missing = missing_entry_points()
    return f"the SITL firmware lacks {missing}" if missing else ""


def heartbeat_then_arm(conn, sysid: int, timeout_s: float) -> None:
    """As a plain pymavlink ground station on `conn` (a mavutil connection): say hello, expect
    blimp sysid's HEARTBEAT as an airship, arm it and expect MAV_RESULT_ACCEPTED."""
    from pymavlink import mavutil

    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                            0, 0, 0)
    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s)
    assert hb is not None and hb.get_srcSystem() == sysid
    assert hb.type == mavutil.mavlink.MAV_TYPE_AIRSHIP
    conn.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                               1, 0, 0, 0, 0, 0, 0)
    ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout_s)
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED


@pytest.fixture(scope="session")
def image() -> bytes:
    """The real STM32F405 image (`make fw-stm32`), built once per session (board, flash tests)."""
    import shutil

    from tools.flash.qemu import IMAGE, build_image

    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc missing: `tools/setup.sh debs cross` installs it")
    build_image()
    return IMAGE.read_bytes()
