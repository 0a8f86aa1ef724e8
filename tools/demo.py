"""`make demo`: the main job — a keyed simulated swarm of three blimps with the operator UI at
http://127.0.0.1:8080 (`blimp-gs demo`: the swarm key in build/demo/swarm.key, installed over the
blimps' wired ports; docs/sitl.md, "Keyed by default"). Until every part exists, it runs what is
built and says plainly what is not.
"""

from __future__ import annotations

import importlib.util
import sys

# (module that must exist, what it is, the issue that builds it)
PARTS = [
    ("mavlink_dialect", "MAVLink dialect (generated C and Python)", "foundation"),
    ("sitl.cli", "simulated swarm (blimp-sitl run)", "SITL"),
    ("groundstation.cli", "ground station (blimp-gs fly)", "ground station"),
    ("groundstation.ui", "operator UI", "operator UI"),
]


def main() -> int:
    missing = []
    for module, what, issue in PARTS:
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        print(f"  [{'built' if found else 'not built yet'}] {what}")
        if not found:
            missing.append((what, issue))
    if missing:
        print("make demo: the simulated swarm with the operator UI cannot start yet; missing: "
              + "; ".join(f"{w} ({i} issue)" for w, i in missing), file=sys.stderr)
        return 2
    from groundstation.cli import main as gs_main  # noqa: PLC0415

    return gs_main(["demo"])


if __name__ == "__main__":
    sys.exit(main())
