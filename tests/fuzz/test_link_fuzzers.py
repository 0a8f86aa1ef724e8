"""Smoke runs of the libFuzzer harnesses over the firmware's link (fuzz/; docs/fuzzing.md; issues
10, 18): every regression input in fuzz/regressions/ passes, each harness fuzzes a few seconds from
the seed corpus without a sanitizer report or a broken property, the custom mutator only writes
frames with a valid CRC, the reset between inputs equals a fresh boot (and the check of that fails
when a firmware file's state is left out of the reset), and each property is shown to fail on a
firmware broken on purpose (a mutant build of one file), so that a quiet fuzzer means something.
`make fuzz` runs them for longer.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from fuzz import make_corpus
from fuzz import run as fr

REPO = Path(__file__).resolve().parents[2]
OBJ = fr.BUILD / "obj"
# smoke executions per harness, a few seconds each (execution costs differ by about 3x)
RUNS = {"link_raw": 8000, "link_frames": 6000, "link_keyed": 4000}
SEED = 20261214


def _clang_missing() -> str | None:
    if shutil.which("clang") is None:
        return "clang is not installed: run `tools/setup.sh debs fuzz` as root (make test does)"
    out = subprocess.run(["clang", "-print-resource-dir"], capture_output=True, text=True).stdout
    if not list(Path(out.strip()).glob("lib/linux/libclang_rt.fuzzer-*.a")):
        return ("clang's libFuzzer runtime is missing: install libclang-rt-14-dev "
                "(tools/setup.sh debs fuzz)")
    return None


@pytest.fixture(scope="session")
def harnesses() -> dict[str, Path]:
    missing = _clang_missing()
    if missing:
        pytest.skip(missing)
    proc = subprocess.run(["make", "--no-print-directory", "-s", "fuzz-build"], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, f"make fuzz-build failed:\n{proc.stdout}\n{proc.stderr}"
    return {h: fr.binary(h) for h in fr.HARNESSES}


@pytest.fixture(scope="session")
def seeds(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("seeds")
    make_corpus.write(root)
    return root


@pytest.mark.parametrize("harness", fr.HARNESSES)
def test_regression_inputs_pass(harnesses, harness):
    # every crash found so far, kept as an input, runs clean on the fixed firmware
    inputs = fr.regression_inputs(harness)
    assert inputs, f"fuzz/regressions/{harness}/ is empty"
    res = fr.replay(harness, inputs)
    assert not res.crashes, "\n".join(res.crashes) + "\n" + res.log[-3000:]
    assert res.execs == len(inputs)


@pytest.mark.parametrize("harness", fr.HARNESSES)
def test_smoke_fuzzing_finds_nothing(harnesses, seeds, tmp_path, harness):
    corpus = tmp_path / "corpus"
    shutil.copytree(seeds / harness, corpus)
    n_seeds = len(list(corpus.iterdir()))
    res = fr.fuzz(harness, runs=RUNS[harness], corpus=corpus, seed=SEED)
    assert not res.crashes, "\n".join(res.crashes) + "\n" + res.log[-3000:]
    assert res.execs >= RUNS[harness]
    assert res.corpus > n_seeds  # the fuzzer found inputs that reach code the seeds do not


def _records(data: bytes) -> list[tuple[int, bytes]]:
    """Split a link_frames input into (control byte, frame) as fuzz/link_frames.c does."""
    out, i = [], 0
    while i + 1 < len(data) and data[i + 1] == 0xFD and i + 12 <= len(data):
        size = 12 + data[i + 2] + (13 if data[i + 3] & 1 else 0)
        if i + 1 + size > len(data):
            break
        out.append((data[i], data[i + 1: i + 1 + size]))
        i += 1 + size
    assert i == len(data), "bytes after the last record"
    return out


def test_mutator_keeps_every_frame_valid(harnesses, seeds, tmp_path, dialect):
    # what the custom mutator wrote into the corpus parses, record by record, with a good CRC
    corpus = tmp_path / "corpus"
    shutil.copytree(seeds / "link_frames", corpus)
    before = {p.name for p in corpus.iterdir()}
    res = fr.fuzz("link_frames", runs=1500, corpus=corpus, seed=SEED)
    assert not res.crashes, res.log[-3000:]
    new = [p for p in corpus.iterdir() if p.name not in before]
    assert len(new) >= 20
    ids = set()
    for p in new:
        for _, frame in _records(p.read_bytes()):
            mav = dialect.MAVLink(None)
            mav.robust_parsing = True
            msgs = mav.parse_buffer(frame) or []
            known = [m for m in msgs if m.get_type() != "BAD_DATA"]
            msgid = int.from_bytes(frame[7:10], "little")
            if msgid in dialect.mavlink_map:
                assert len(known) == 1, f"{p.name}: frame of message {msgid} does not parse"
                ids.add(msgid)
    # past the parser into the parameter protocol, commands and signing
    for name in ("PARAM_SET", "COMMAND_LONG", "SETUP_SIGNING", "BLIMP_SETPOINT"):
        assert getattr(dialect, f"MAVLINK_MSG_ID_{name}") in ids, name


# ---- the reset between inputs is complete -------------------------------------------------------
# Before each input the harness copies the firmware's whole static memory back as it was after
# boot (fuzz/fw_state.h). With FUZZ_CHECK_RESET it runs every input twice, after that copy (and thus
# after the input before it) and after a fresh boot (the memory as the process started, then the
# boot sequence), and fails unless every iteration leaves the same firmware memory and sends the
# same bytes.

RESET_RUNS = {"link_raw": 1500, "link_frames": 800, "link_keyed": 600}


@pytest.mark.parametrize("harness", fr.HARNESSES)
def test_reset_equals_a_fresh_boot(harnesses, seeds, tmp_path, harness):
    # every input the fuzzer makes in a short run from the seeds, each after the one before it
    corpus = tmp_path / "corpus"
    shutil.copytree(seeds / harness, corpus)
    res = fr.fuzz(harness, runs=RESET_RUNS[harness], corpus=corpus, seed=SEED,
                  env={"FUZZ_CHECK_RESET": "1"})
    assert not res.crashes, "\n".join(res.crashes) + "\n" + res.log[-3000:]
    assert res.execs >= RESET_RUNS[harness]


def test_reset_check_catches_state_left_out_of_the_copy(harnesses, seeds, tmp_path):
    # link.c built without fw_state.h: its state (counters, sequence numbers, timers) outlives
    # the copy
    exe = mutant("link_frames", "firmware/modules/link.c", [], tmp_path,
                 drop_flags=("-include", "fuzz/fw_state.h"))
    pair = [seeds / "link_frames" / "seed_session", seeds / "link_frames" / "seed_param_list"]
    res = fr.replay("link_frames", pair, exe=exe, env={"FUZZ_CHECK_RESET": "1"})
    assert res.crashes and "reset: iteration" in res.log, res.log[-2000:]
    # the same pair passes on the real build
    assert not fr.replay("link_frames", pair, env={"FUZZ_CHECK_RESET": "1"}).crashes


# ---- every property can fail: mutant firmware, one file changed, and an input that shows it -----

def _flags() -> dict[str, list[str]]:
    out = subprocess.run(["make", "--no-print-directory", "-s", "fuzz-print-flags"], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout
    kv = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
    return {k: v.split() for k, v in kv.items()}


def mutant(harness: str, source: str, edits: list[tuple[str, str]], tmp_path: Path,
           drop_flags: tuple[str, ...] = ()) -> Path:
    """The harness linked against the fuzz build's objects, with `source` (a firmware file)
    recompiled after the textual edits (each must apply), without the flags in drop_flags."""
    text = (REPO / source).read_text()
    for old, new in edits:
        assert old in text, f"{source} no longer contains {old!r}: update this mutant"
        text = text.replace(old, new)
    src = tmp_path / Path(source).name
    src.write_text(text)
    flags = _flags()
    cflags = [f for f in flags["CFLAGS"] if f not in drop_flags]
    assert len(cflags) == len(flags["CFLAGS"]) - len(drop_flags), "a flag to drop is not there"
    obj = tmp_path / (src.stem + ".o")
    subprocess.run([flags["CC"][0], *cflags, f"-I{REPO / Path(source).parent}", "-c",
                    "-o", str(obj), str(src)], cwd=REPO, check=True, capture_output=True)
    replaced = OBJ / Path(source).with_suffix(".o")
    objs = [REPO / p for p in flags["OBJS"] if REPO / p != replaced]
    assert len(objs) == len(flags["OBJS"]) - 1, f"{source} is not part of the fuzz build"
    exe = tmp_path / f"{harness}_mutant"
    subprocess.run([flags["CC"][0], *flags["LDFLAGS"], "-o", str(exe), str(OBJ / "fuzz" /
                    f"{harness}.o"), str(OBJ / "fuzz" / "fw_harness.o"), *map(str, objs),
                    str(obj), "-lm"], cwd=REPO, check=True, capture_output=True)
    return exe


def param_set(name: str, value: float, ctl: int = 0):
    """A record (radio, sent as is): PARAM_SET name = value."""
    def make(d) -> bytes:
        mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
        msg = mav.param_set_encode(1, 1, name.encode(), value, d.MAV_PARAM_TYPE_REAL32)
        return bytes([ctl]) + msg.pack(mav)
    return make


def arm_and_push(d) -> bytes:
    """Records: arm, then an operator setpoint at the SP_* limits, with 7 more iterations."""
    mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
    arm = mav.command_long_encode(1, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    sp = mav.blimp_setpoint_encode(1000, 1, 1, d.BLIMP_SETPOINT_MODE_OPERATOR, 0.3, -0.3, 0.05,
                                   0.0, 1.0, 1)
    return bytes([0]) + arm.pack(mav) + bytes([7 << 3]) + sp.pack(mav)


MUTANTS = [
    # (case, harness, file, edits, input, what the harness must report)
    ("link_obeys_unsigned_frames", "link_keyed", "firmware/modules/link.c",
     [("if (msgid != MAVLINK_MSG_ID_SETUP_SIGNING) return false;",
       "if (msgid != MAVLINK_MSG_ID_SETUP_SIGNING) return true;"),
      ("handle(port, rx, !L.keyed || (verified && !L.locked));",
       "handle(port, rx, true);")],
     param_set("PIT_KP", 0.5), "keyed link: a frame without a valid signature"),
    ("params_take_out_of_range_values", "link_frames", "firmware/modules/params.c",
     [("if (value < def->min || value > def->max) return PARAM_SET_RANGE;", "")],
     param_set("PIT_KP", 1e9), "parameter PIT_KP = 1e+09 outside"),
    ("telemetry_period_overflows", "link_frames", "firmware/modules/link.c",
     [("return us < 4.0e9f ? (uint32_t)us : 4000000000u;", "return (uint32_t)us;")],
     param_set("TEL_STATE_HZ", 1e-45, 1 << 3), "runtime error"),
    ("mixer_without_saturation", "link_frames", "firmware/lib/mixer.c",
     [("cmd[r] = clampf(cmd[r] + scale * d[r], lo[r], hi[r]);", "cmd[r] = cmd[r] + d[r];")],
     arm_and_push, "outside [-1, 1]"),
]


@pytest.mark.parametrize("case,harness,source,edits,make_input,report", MUTANTS,
                         ids=[m[0] for m in MUTANTS])
def test_harness_catches_a_broken_firmware(harnesses, dialect, tmp_path, case, harness, source,
                                           edits, make_input, report):
    exe = mutant(harness, source, edits, tmp_path)
    bad = tmp_path / "input"
    bad.write_bytes(make_input(dialect))
    res = fr.replay(harness, [bad], exe=exe)
    assert res.crashes, f"the {case} mutant passed:\n{res.log[-2000:]}"
    assert report in res.log
    # and the same input passes on the real firmware
    assert not fr.replay(harness, [bad]).crashes


def test_regression_inputs_fail_on_the_unfixed_firmware(harnesses, tmp_path):
    # the inputs kept for the telemetry period overflow (link.c period_from_hz) each show that bug
    _, harness, source, edits, _, report = MUTANTS[2]
    exe = mutant(harness, source, edits, tmp_path)
    inputs = [p for p in fr.regression_inputs(harness) if "tel" in p.name]
    assert len(inputs) >= 2
    for p in inputs:
        res = fr.replay(harness, [p], exe=exe)
        assert res.crashes and report in res.log, p.name
