"""Package dependencies point one way (docs/groundstation.md): a ground station flying real
blimps imports without the simulator or the tools. Each module is imported in a fresh interpreter
in which importing `sitl` or `tools` fails, so an import hidden inside a function that runs at
import time is caught too."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BLOCK = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("sitl", "tools"):
            raise ImportError(f"{name} imported by the ground station")
        return None
sys.meta_path.insert(0, Block())
import {module}
print("ok")
"""

MODULES = [
    # every ground-station module a flight loads
    "groundstation.app", "groundstation.cli", "groundstation.api", "groundstation.formation",
    "groundstation.ui.server", "groundstation.ui.state", "groundstation.keys",
    "groundstation.config",
]


@pytest.mark.parametrize("module", MODULES)
def test_ground_station_imports_without_the_simulator(module):
    res = subprocess.run([sys.executable, "-c", BLOCK.replace("{module}", module)], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]


def test_the_blocker_catches_a_simulator_import():
    # the check itself can fail: importing the lockstep session (which flies the simulator) does
    res = subprocess.run([sys.executable, "-c", BLOCK.replace("{module}", "sitl.lockstep")],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "imported by the ground station" in res.stderr
