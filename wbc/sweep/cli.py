"""``wbc sweep FILE [options]`` runs a sweep; ``wbc sweep report DIR`` writes its plots and summary.

Exit codes: 0 the sweep is done (runs that failed are rows of the table, not a failure of the sweep),
2 bad input (a message naming the file, key and line), 130 interrupted (Ctrl-C or SIGTERM; the table
holds the runs done, and ``--resume`` continues it).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from wbc.arguments import whole
from wbc.sweep.engines import ENGINE_NAMES
from wbc.sweep.file import shipped_sweeps

EXIT_OK, EXIT_INTERRUPTED = 0, 130


def run_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wbc sweep", description="Run every combination of a sweep file's axes in closed loop, on this machine "
        "(a process pool) or on Ray, into one table (Parquet and CSV). 'wbc sweep report DIR' writes its plots and "
        "a markdown summary. Exit codes: 0 done, 2 bad input, 130 interrupted (--resume continues).")
    parser.add_argument("file", type=Path, help="the sweep file (YAML; see wbc.sweep.file), or the name of a shipped "
                        f"sweep ({', '.join(shipped_sweeps())})")
    parser.add_argument("--engine", choices=ENGINE_NAMES, help="where the runs execute (default: the file's, "
                        "else local)")
    parser.add_argument("--address", help="ray: the cluster to join (HOST:6379 of 'ray start --head', or auto); "
                        "default: start a local Ray instance")
    parser.add_argument("--workers", type=whole(), help="runs at once (default: the machine's cores; for a Ray "
                        "cluster, its CPUs)")
    parser.add_argument("--out", type=Path, help="the folder of the table (default ./<file name without .yaml>)")
    parser.add_argument("--resume", action="store_true", help="continue the table in --out: skip the runs in it")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def report_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wbc sweep report", description="Write the box plots, survival maps and "
                                     "markdown summary (report.md) of a sweep's table.")
    parser.add_argument("dir", type=Path, help="the folder 'wbc sweep' wrote (--out)")
    return parser


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str]) -> int:
    """``wbc sweep``'s entry point (``argv`` without ``wbc sweep``); returns the exit code."""
    argv = list(argv)
    if argv[:1] == ["report"]:
        from wbc.sweep.report import write_report

        args = report_parser().parse_args(argv[1:])
        path = write_report(args.dir)
        print(f"wbc sweep report: {path} and its plots")
        return EXIT_OK
    args = run_parser().parse_args(argv)
    from wbc.sweep.driver import run_sweep
    from wbc.sweep.file import load_sweep

    sweep = load_sweep(args.file)
    out = args.out or Path(sweep.name)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        result = run_sweep(sweep, out, args.engine, args.workers, args.address, args.resume, not args.quiet)
    finally:
        signal.signal(signal.SIGTERM, previous)
    done = result.ok + sum(result.failures.values())
    kinds = ", ".join(f"{k} {v}" for k, v in sorted(result.failures.items()))
    rate = f", {60 * result.ran / result.wall_s:.1f} runs/min" if result.ran and result.wall_s > 0 else ""
    engine = f" on {result.engine} ({result.workers} workers)" if result.engine else ""
    print(f"{sweep.name}: {done} of {result.total} runs in {out}: {result.ok} ok"
          + (f", {done - result.ok} failed ({kinds})" if kinds else "")
          + f"; ran {result.ran} in {result.wall_s:.1f} s{engine}{rate}")
    print(f"  table: {out / 'results.parquet'} (and results.csv); report: wbc sweep report {out}")
    if result.interrupted:
        resume = f"wbc sweep {args.file} --out {out} --resume"
        print(f"wbc sweep: interrupted; continue with: {resume}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK
