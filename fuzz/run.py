"""Runs the link fuzzers (docs/fuzzing.md; issue 10): `make fuzz` calls this after building them.
Each harness first replays every regression input of fuzz/regressions/<harness>/, then fuzzes for
--seconds from the seed corpus (fuzz/make_corpus.py) and what earlier runs found
(build/fuzz/corpus/), printing a progress line every 10 s and one result line at the end:
executions, coverage, crashes. A crash leaves its input in build/fuzz/artifacts/<harness>/;
fix the firmware, then commit the input to fuzz/regressions/<harness>/.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BUILD = REPO / "build" / "fuzz"
REGRESSIONS = REPO / "fuzz" / "regressions"
HARNESSES = ("link_raw", "link_frames", "link_keyed")
MAX_LEN = 4096
BAR_EXECS_S = 20_000  # executions per second per harness (issue 18)
SAN_ENV = {
    "ASAN_OPTIONS": "abort_on_error=1:detect_leaks=1:symbolize=1",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
}
_STATUS = re.compile(r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+) corp: (\d+)/")
_STAT = re.compile(r"^stat::(\w+):\s+(\d+)")


@dataclass
class Result:
    harness: str
    execs: int = 0
    cov: int = 0
    features: int = 0  # libFuzzer's "ft": coverage features (edges, counters, comparisons)
    corpus: int = 0
    seconds: float = 0.0
    regressions: int = 0
    crashes: list[str] = field(default_factory=list)  # what broke, one line each
    artifacts: list[Path] = field(default_factory=list)
    log: str = ""
    stats: str = ""  # the harness's own totals (==fuzz stats==), when it prints them

    def line(self) -> str:
        rate = self.execs / self.seconds if self.seconds else 0.0
        return (f"fuzz {self.harness}: {self.execs} executions in {self.seconds:.0f} s "
                f"({rate:.0f}/s, bar {BAR_EXECS_S:,}/s), coverage {self.cov}, "
                f"features {self.features}, corpus {self.corpus}, "
                f"{self.regressions} regression inputs, crashes {len(self.crashes)}")


def binary(harness: str) -> Path:
    return BUILD / harness


def regression_inputs(harness: str) -> list[Path]:
    folder = REGRESSIONS / harness
    return sorted(p for p in folder.iterdir() if p.is_file() and p.name != "README.md") \
        if folder.is_dir() else []


def _crash_lines(text: str) -> list[str]:
    keys = ("==fuzz== property broken", "runtime error:", "ERROR: AddressSanitizer",
            "ERROR: libFuzzer", "deadly signal")
    return [ln.strip() for ln in text.splitlines() if any(k in ln for k in keys)][:3]


def replay(harness: str, inputs: list[Path], exe: Path | None = None) -> Result:
    """Run each input once (libFuzzer given files runs them and exits; non-zero on a crash)."""
    res = Result(harness, regressions=len(inputs))
    if not inputs:
        return res
    proc = subprocess.run([str(exe or binary(harness)), *map(str, inputs)], capture_output=True,
                          text=True, env={**os.environ, **SAN_ENV}, timeout=300)
    res.log = proc.stderr
    res.execs = len(re.findall(r"^Executed ", proc.stderr, re.M))
    if proc.returncode != 0:
        res.crashes = _crash_lines(proc.stderr) or [f"exit status {proc.returncode}"]
    return res


def fuzz(harness: str, seconds: float | None = None, runs: int | None = None,
         corpus: Path | None = None, exe: Path | None = None, progress: bool = False,
         seed: int | None = None) -> Result:
    """Fuzz one harness from its corpus folder for `seconds` or `runs` executions."""
    corpus = corpus or BUILD / "corpus" / harness
    corpus.mkdir(parents=True, exist_ok=True)
    artifacts = BUILD / "artifacts" / harness
    artifacts.mkdir(parents=True, exist_ok=True)
    cmd = [str(exe or binary(harness)), f"-max_len={MAX_LEN}", "-print_final_stats=1",
           f"-artifact_prefix={artifacts}/", "-timeout=10", "-rss_limit_mb=2048"]
    cmd += [f"-max_total_time={int(seconds)}"] if seconds else []
    cmd += [f"-runs={runs}"] if runs else []
    cmd += [f"-seed={seed}"] if seed is not None else []
    cmd += [str(corpus)]
    before = set(artifacts.iterdir())
    res = Result(harness)
    started = last = time.monotonic()
    log = []
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **SAN_ENV, "FUZZ_STATS": "1"})
    assert proc.stderr is not None
    for line in proc.stderr:
        log.append(line)
        m = _STATUS.match(line)
        if m:
            res.execs, res.cov, res.features, res.corpus = (int(m[1]), int(m[2]), int(m[3]),
                                                            int(m[4]))
        s = _STAT.match(line)
        if s and s[1] == "number_of_executed_units":
            res.execs = int(s[2])
        if progress and time.monotonic() - last >= 10.0:
            last = time.monotonic()
            total = f"/{seconds:.0f}" if seconds else ""
            print(f"  {harness}: {last - started:.0f}{total} s, {res.execs} executions, "
                  f"coverage {res.cov}, corpus {res.corpus}", flush=True)
    proc.wait()
    res.seconds = time.monotonic() - started
    res.log = "".join(log)
    res.artifacts = sorted(set(artifacts.iterdir()) - before)
    res.stats = next((ln.split("==fuzz stats== ", 1)[1].strip() for ln in log
                      if ln.startswith("==fuzz stats== ")), "")
    if proc.returncode != 0:
        res.crashes = _crash_lines(res.log) or [f"exit status {proc.returncode}"]
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=float(os.environ.get("FUZZ_SECONDS", 60)))
    p.add_argument("--harness", action="append", choices=HARNESSES,
                   help="only this harness (repeatable); default: all")
    a = p.parse_args(argv)
    from fuzz import make_corpus

    make_corpus.write(BUILD / "corpus")
    failed = False
    for h in a.harness or HARNESSES:
        if not binary(h).exists():
            print(f"fuzz {h}: {binary(h)} missing (make fuzz-build)", file=sys.stderr)
            return 2
        reg = replay(h, regression_inputs(h))
        if reg.crashes:
            print(f"fuzz {h}: a regression input fails again: {reg.crashes[0]}")
            failed = True
            continue
        print(f"fuzz {h}: {reg.regressions} regression inputs pass; fuzzing for {a.seconds:.0f} s",
              flush=True)
        res = fuzz(h, seconds=a.seconds, progress=True)
        res.regressions = reg.regressions
        print(res.line(), flush=True)
        if res.stats:
            print(f"  {res.stats}", flush=True)
        for c in res.crashes:
            print(f"  {c}")
        for art in res.artifacts:
            print(f"  input: {art.relative_to(REPO)}  (reproduce: {binary(h).relative_to(REPO)} "
                  f"{art.relative_to(REPO)}; after the fix, copy it to "
                  f"fuzz/regressions/{h}/)")
        failed = failed or bool(res.crashes)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    sys.exit(main())
