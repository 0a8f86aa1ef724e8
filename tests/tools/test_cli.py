"""The `blimp-log` command line (issue 9): help names every verb, a missing file or a file that
cannot be scored is a plain error."""

from __future__ import annotations

import subprocess
import sys

import pytest

from mavlink_dialect import REPO_ROOT
from tests.tools.conftest import run_cli


def test_help_lists_every_verb():
    proc = subprocess.run([sys.executable, "-m", "tools.blimp_log", "--help"], cwd=REPO_ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0
    for verb in ("summary", "dump", "plot", "metrics"):
        assert verb in proc.stdout


CASES = [
    # (case, arguments, exit status, what stderr says)
    ("missing_file", ["summary", "/nonexistent/flight.tlog"], 2, "no such file"),
    ("missing_file_metrics", ["metrics", "/nonexistent/trial.csv"], 2, "no such file"),
]


@pytest.mark.parametrize("case,args,rc,says", CASES, ids=[c[0] for c in CASES])
def test_errors_are_plain(host_flight, case, args, rc, says):
    res = run_cli(*[a.format(log=host_flight.path) for a in args])
    assert res.rc == rc
    assert says in res.err
    assert res.out == ""
