"""Fixtures for the blimp-log tests (issue 9): flights recorded as .tlog files, one of the real
host-board firmware (simulated time) and one of a real `blimp-sitl run` swarm (wall-clock time,
with its ground truth), the same frames decoded one by one by a plain pymavlink parser (the oracle
the tests compute their expected values from), and `run_cli` to call `blimp-log` in-process."""

from __future__ import annotations

import ctypes
import io
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass

import pytest

from tests.firmware.conftest import LIB, build_firmware
from tests.tools import sitlflight
from tests.tools.hostflight import Flight, fly
from tools.blimp_log.cli import main


@dataclass
class Decoded:
    t_us: int
    msg: object


@pytest.fixture(scope="session")
def host_flight(dialect, tmp_path_factory) -> Flight:
    """12 s of the host-board firmware flying (tests/tools/hostflight.py), as a .tlog."""
    build_firmware("fw-host")
    lib = ctypes.CDLL(str(LIB))
    return fly(lib, dialect, tmp_path_factory.mktemp("hostflight") / "flight.tlog")


@pytest.fixture(scope="session")
def sitl_flight(dialect, tmp_path_factory) -> sitlflight.SitlFlight:
    """8 s of a three-blimp `blimp-sitl run` swarm flown by a pymavlink ground station."""
    sitlflight.build_firmware()
    return sitlflight.fly(dialect, tmp_path_factory.mktemp("sitlflight"))


def decode_frames(dialect, frames) -> list[Decoded]:
    """Each written frame decoded on its own by pymavlink (no tlog reader involved)."""
    mav = dialect.MAVLink(None)
    return [Decoded(t, mav.decode(bytearray(frame))) for t, frame in frames]


@pytest.fixture(scope="session")
def decoded(host_flight, dialect) -> list[Decoded]:
    return decode_frames(dialect, host_flight.frames)


@pytest.fixture(scope="session", params=["host", "sitl"])
def recorded(request, dialect):
    """(flight, decoded frames) for each recorded flight in turn."""
    flight = request.getfixturevalue(f"{request.param}_flight")
    return flight, decode_frames(dialect, flight.frames)


@dataclass
class CliResult:
    rc: int
    out: str
    err: str


def run_cli(*argv: str) -> CliResult:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return CliResult(rc, out.getvalue(), err.getvalue())
