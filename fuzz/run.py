"""Runs the link fuzzers (docs/fuzzing.md; issues 10, 18): `make fuzz` calls this after building
them. Each harness first replays every regression input of fuzz/regressions/<harness>/, then fuzzes
for --seconds (or --runs executions: a campaign) from the seed corpus (fuzz/make_corpus.py) and
what earlier runs found (build/fuzz/corpus/), printing a progress line every 10 s (every minute in
a long run) and one result line per harness at the end: executions, rate, coverage, crashes; then
the total. --parallel runs the harnesses at once, one core each. A crash leaves its input in
build/fuzz/artifacts/<harness>/; fix the firmware, then commit the input to
fuzz/regressions/<harness>/.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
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


def replay(harness: str, inputs: list[Path], exe: Path | None = None,
           env: dict[str, str] | None = None) -> Result:
    """Run each input once, in order, in one process (libFuzzer given files runs them and exits;
    non-zero on a crash)."""
    res = Result(harness, regressions=len(inputs))
    if not inputs:
        return res
    proc = subprocess.run([str(exe or binary(harness)), *map(str, inputs)], capture_output=True,
                          text=True, env={**os.environ, **SAN_ENV, **(env or {})}, timeout=300)
    res.log = proc.stderr
    res.execs = len(re.findall(r"^Executed ", proc.stderr, re.M))
    if proc.returncode != 0:
        res.crashes = _crash_lines(proc.stderr) or [f"exit status {proc.returncode}"]
    return res


def fuzz(harness: str, seconds: float | None = None, runs: int | None = None,
         corpus: Path | None = None, exe: Path | None = None, progress: bool = False,
         seed: int | None = None, env: dict[str, str] | None = None) -> Result:
    """Fuzz one harness from its corpus folder for `seconds` or `runs` executions (both: whichever
    comes first)."""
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
    progress_s = 60.0 if (seconds or 0) > 600 or (runs or 0) > 5_000_000 else 10.0
    started = last = time.monotonic()
    log = []
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **SAN_ENV, "FUZZ_STATS": "1", **(env or {})})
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
        if progress and time.monotonic() - last >= progress_s:
            last = time.monotonic()
            total = f"/{seconds:.0f}" if seconds else ""
            goal = f"/{runs}" if runs else ""
            print(f"  {harness}: {last - started:.0f}{total} s, {res.execs}{goal} executions "
                  f"({res.execs / (last - started):.0f}/s), coverage {res.cov}, "
                  f"features {res.features}, corpus {res.corpus}", flush=True)
    proc.wait()
    res.seconds = time.monotonic() - started
    res.log = "".join(log)
    res.artifacts = sorted(set(artifacts.iterdir()) - before)
    res.stats = next((ln.split("==fuzz stats== ", 1)[1].strip() for ln in log
                      if ln.startswith("==fuzz stats== ")), "")
    if proc.returncode != 0:
        res.crashes = _crash_lines(res.log) or [f"exit status {proc.returncode}"]
    return res


def campaign(h: str, seconds: float | None, runs: int | None) -> tuple[bool, list[str]]:
    """Replay the regression inputs, then fuzz; the lines to print at the end."""
    reg = replay(h, regression_inputs(h))
    if reg.crashes:
        return True, [f"fuzz {h}: a regression input fails again: {reg.crashes[0]}"]
    what = f"{runs} executions" if runs else f"{seconds:.0f} s"
    print(f"fuzz {h}: {reg.regressions} regression inputs pass; fuzzing for {what}", flush=True)
    res = fuzz(h, seconds=None if runs else seconds, runs=runs, progress=True)
    res.regressions = reg.regressions
    lines = [res.line()]
    lines += [f"  {res.stats}"] if res.stats else []
    lines += [f"  {c}" for c in res.crashes]
    lines += [f"  input: {art.relative_to(REPO)}  (reproduce: {binary(h).relative_to(REPO)} "
              f"{art.relative_to(REPO)}; after the fix, copy it to fuzz/regressions/{h}/)"
              for art in res.artifacts]
    return bool(res.crashes), lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=float(os.environ.get("FUZZ_SECONDS", 60)))
    p.add_argument("--runs", type=int, default=int(os.environ.get("FUZZ_RUNS", 0)) or None,
                   help="executions per harness instead of --seconds (a campaign)")
    p.add_argument("--parallel", action="store_true",
                   help="the harnesses at once, one process (one core) each")
    p.add_argument("--harness", action="append", choices=HARNESSES,
                   help="only this harness (repeatable); default: all")
    a = p.parse_args(argv)
    from fuzz import make_corpus

    make_corpus.write(BUILD / "corpus")
    harnesses = a.harness or list(HARNESSES)
    for h in harnesses:
        if not binary(h).exists():
            print(f"fuzz {h}: {binary(h)} missing (make fuzz-build)", file=sys.stderr)
            return 2
    started = time.monotonic()
    if a.parallel:
        with ThreadPoolExecutor(len(harnesses)) as pool:
            results = list(pool.map(lambda h: campaign(h, a.seconds, a.runs), harnesses))
    else:
        results = []
        for h in harnesses:
            results.append(campaign(h, a.seconds, a.runs))
            print("\n".join(results[-1][1]), flush=True)
    if a.parallel:
        for _, lines in results:
            print("\n".join(lines), flush=True)
    total = sum(int(m[1]) for _, lines in results for ln in lines[:1]
                for m in [re.search(r": (\d+) executions", ln)] if m)
    print(f"fuzz: {total} executions in {time.monotonic() - started:.0f} s, "
          f"crashes {'yes' if any(f for f, _ in results) else 0}", flush=True)
    return 1 if any(f for f, _ in results) else 0


if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    sys.exit(main())
