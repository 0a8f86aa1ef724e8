"""The `blimp-log` command (issue 9): summary, dump, plot and metrics of a .tlog.
Exit status: 0 the whole file was read; 1 the file is truncated or damaged (everything before the
damage was still reported, and stderr says where); 2 not a tlog, or bad arguments; 3 metrics
cannot be computed (no experiment scoring code, or a file that cannot be scored).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable

import mavlink_dialect  # noqa: E402
from tools.blimp_log import dump as dump_mod  # noqa: E402
from tools.blimp_log.reader import NOT_A_TLOG, ReadReport, TlogReader  # noqa: E402
from tools.blimp_log.summary import GAP_S, Summary, format_text  # noqa: E402

PROGRESS_MIN_BYTES = 16 << 20     # files at least this big show progress (unless --quiet)
EXIT_OK, EXIT_DAMAGED, EXIT_NOT_TLOG, EXIT_UNAVAILABLE = 0, 1, 2, 3


def progress_printer(quiet: bool, force: bool) -> Callable[[int, int], None] | None:
    """Progress on stderr at most once a second for long files."""
    if quiet:
        return None
    last = [0.0]

    def show(done: int, total: int) -> None:
        now = time.monotonic()
        if (force or total >= PROGRESS_MIN_BYTES) and (now - last[0] >= 1.0 or done >= total):
            last[0] = now
            pct = 100.0 * done / total if total else 100.0
            sys.stderr.write(f"\rblimp-log: {pct:5.1f}% ({done / 1e6:.1f} of "
                             f"{total / 1e6:.1f} MB)" + ("\n" if done >= total else ""))
            sys.stderr.flush()
    return show


def open_reader(args) -> TlogReader:
    return TlogReader(args.log, mavlink_dialect.load(),
                      progress=progress_printer(args.quiet, args.progress))


def finish(report: ReadReport) -> int:
    """Say what was wrong with the file on stderr; the exit status."""
    if report.damage is None:
        return EXIT_OK
    sys.stderr.write(f"blimp-log: {report.damage_text()}\n")
    return EXIT_NOT_TLOG if report.damage == NOT_A_TLOG else EXIT_DAMAGED


def cmd_summary(args) -> int:
    reader = open_reader(args)
    summ = Summary(reader.dialect, gap_s=args.gap)
    for rec in reader:
        summ.add(rec)
    result = summ.result(reader.report)
    if reader.report.damage != NOT_A_TLOG:
        if args.json:
            sys.stdout.write(json.dumps(result, indent=1) + "\n")
        else:
            sys.stdout.write(format_text(result))
    return finish(reader.report)


def cmd_dump(args) -> int:
    try:
        conditions = tuple(dump_mod.Condition.parse(c) for c in args.where)
    except dump_mod.ConditionError as e:
        sys.stderr.write(f"blimp-log dump: {e}\n")
        return EXIT_NOT_TLOG
    types = None
    if args.type:
        types = frozenset(t.strip().upper() for group in args.type for t in group.split(",")
                          if t.strip())
    if args.format == "csv" and (types is None or len(types) != 1):
        sys.stderr.write("blimp-log dump: --format csv needs exactly one --type\n")
        return EXIT_NOT_TLOG
    filt = dump_mod.Filter(types=types, sysids=frozenset(args.sysid) if args.sysid else None,
                           t_from_s=args.start, t_to_s=args.end, conditions=conditions)
    reader = open_reader(args)
    writer = dump_mod.Writer(args.format, sys.stdout)
    t0 = None
    for rec in reader:
        t0 = rec.t_us if t0 is None else t0
        t_s = (rec.t_us - t0) / 1e6
        if filt.matches(rec, t_s):
            writer.write(rec, t_s)
    sys.stdout.flush()
    return finish(reader.report)


def cmd_plot(args) -> int:
    from tools.blimp_log import plot as plot_mod

    reader = open_reader(args)
    collected = plot_mod.collect(reader, truth=args.truth)
    if reader.report.damage == NOT_A_TLOG:
        return finish(reader.report)
    written = plot_mod.write_all(collected, args.out)
    for path, note in written:
        print(f"{path}" + (f"  ({note})" if note else ""))
    return finish(reader.report)


def cmd_metrics(args) -> int:
    from pathlib import Path

    from tools.blimp_log import metrics as metrics_mod

    try:
        m, report = metrics_mod.trial_metrics(Path(args.log),
                                              Path(args.course) if args.course else None,
                                              Path(args.truth) if args.truth else None)
    except metrics_mod.MetricsUnavailable as e:
        sys.stderr.write(f"blimp-log metrics: {e}\n")
        return EXIT_UNAVAILABLE
    if args.json:
        sys.stdout.write(json.dumps(m, indent=1, default=float) + "\n")
    else:
        sys.stdout.write(metrics_mod.format_text(m))
    return finish(report) if report is not None else EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="blimp-log",
        description="Inspect MAVLink 2 telemetry logs (.tlog: 8-byte big-endian microsecond "
                    "timestamp + MAVLink frame per record) that use the blimp dialect or "
                    "common.xml. Truncated or damaged files are read up to the damage.",
        epilog="exit status: 0 read whole, 1 truncated/damaged (reported up to the damage), "
               "2 not a tlog or bad arguments, 3 metrics cannot be computed")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("log", help="the .tlog file")
        sp.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
        sp.add_argument("--progress", action="store_true",
                        help=f"progress on stderr even for files under "
                             f"{PROGRESS_MIN_BYTES >> 20} MB")

    s = sub.add_parser("summary", help="systems, duration, counts and rates, gaps, failsafes, "
                       "leader switches, alerts, changed parameters")
    common(s)
    s.add_argument("--gap", type=float, default=GAP_S,
                   help="a link gap is no message from a system for more than this [s] "
                        f"(default {GAP_S:g})")
    s.add_argument("--json", action="store_true", help="machine-readable JSON")
    s.set_defaults(func=cmd_summary)

    d = sub.add_parser("dump", help="messages filtered by type, system, time and condition")
    common(d)
    d.add_argument("-t", "--type", action="append", default=[],
                   help="message name(s), comma separated or repeated (e.g. BLIMP_STATE)")
    d.add_argument("-s", "--sysid", action="append", type=int, default=[],
                   help="source system id (repeatable)")
    d.add_argument("--from", dest="start", type=float, default=None,
                   help="start time [s since the first record]")
    d.add_argument("--to", dest="end", type=float, default=None,
                   help="end time [s since the first record]")
    d.add_argument("-w", "--where", action="append", default=[],
                   help="field condition, repeatable (all must hold): 'height_m>1.2', "
                        "'rotor[2]<=0', 'failsafe&1', 'param_id==TEL_ATT_HZ'")
    d.add_argument("-f", "--format", choices=("text", "jsonl", "csv"), default="text",
                   help="output format (csv needs exactly one --type)")
    d.set_defaults(func=cmd_dump)

    pl = sub.add_parser("plot", help="PNG figures: height, attitude, setpoint vs response, "
                        "rotors, follower estimates, formation area, top-view trajectories")
    common(pl)
    pl.add_argument("-o", "--out", default="plots", help="folder for the PNG files")
    pl.add_argument("--truth", default=None,
                    help="simulator ground-truth CSV (blimp-sitl's truth log); default: "
                         "truth.csv beside the log when it exists")
    pl.set_defaults(func=cmd_plot)

    m = sub.add_parser("metrics", help="experiment metrics (completed, area, area RMSE) of a "
                       "trial, by the experiment's own scoring (sitl/metrics.py), from its "
                       ".tlog and ground truth or its samples CSV")
    m.add_argument("log", help="a trial recorded by `blimp-sitl experiment --tlog` "
                   "(<name>.tlog, with its ground truth beside it), or its samples CSV "
                   "(<name>.csv)")
    m.add_argument("--course", default=None,
                   help="the trial's JSON with waypoints_ne (default: <name>.json beside it)")
    m.add_argument("--truth", default=None,
                   help="the simulator's ground-truth CSV of a .tlog (default: "
                        "<name>.truth.csv beside it, else truth.csv)")
    m.add_argument("--json", action="store_true", help="machine-readable JSON")
    m.set_defaults(func=cmd_metrics)

    r = sub.add_parser("replay", help="re-run vision, estimation and the swarm layout over a "
                       "session recorded by `blimp-gs fly` (its tlog, frames and video), "
                       "faster than real time; compare with what was logged live")
    r.add_argument("session", help="the session folder (logs/<date-time>/)")
    r.add_argument("-o", "--out", default=None,
                   help="folder for replay.tlog and frames.jsonl (default: SESSION/replay)")
    r.add_argument("--swarm", default=None, metavar="FILE",
                   help="the swarm file (default: the one session.json names)")
    r.add_argument("--json", action="store_true", help="machine-readable JSON")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    r.set_defaults(func=cmd_replay)
    return p


def cmd_replay(args) -> int:
    from groundstation.config import ConfigError
    from tools.blimp_log.replay import ReplayError, replay

    if not os.path.isdir(args.session):
        sys.stderr.write(f"blimp-log: {args.session}: no such folder\n")
        return EXIT_NOT_TLOG
    try:
        report = replay(args.session, args.out, args.swarm,
                        progress=progress_printer(args.quiet, force=True))
    except (ReplayError, ConfigError, FileNotFoundError) as exc:
        sys.stderr.write(f"blimp-log: {exc}\n")
        return EXIT_NOT_TLOG
    print(json.dumps(report.as_dict(), indent=1) if args.json else report.text())
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if hasattr(args, "log") and not os.path.isfile(args.log):
        sys.stderr.write(f"blimp-log: {args.log}: no such file\n")
        return EXIT_NOT_TLOG
    try:
        return args.func(args)
    except BrokenPipeError:        # `blimp-log dump ... | head`
        sys.stderr.close()
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
