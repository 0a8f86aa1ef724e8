"""Builds tests/firmware/c/test_lib.c with firmware/lib under ASan + UBSan (and the firmware's
warning flags) and runs it: the lib must pass its plain-C asserts with no sanitizer report."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "build" / "tests" / "test_lib_san"
FLAGS = ["-std=c11", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-Wshadow", "-Wdouble-promotion",
         "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]


def test_lib_c_program_passes_under_sanitizers():
    sources = [REPO / "tests" / "firmware" / "c" / "test_lib.c",
               *sorted((REPO / "firmware" / "lib").glob("*.c"))]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    build = subprocess.run(["gcc", *FLAGS, f"-I{REPO / 'firmware'}", "-o", str(OUT),
                            *map(str, sources), "-lm"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    run = subprocess.run([str(OUT)], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "test_lib: ok" in run.stdout
    assert "runtime error" not in run.stderr
