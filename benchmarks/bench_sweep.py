"""Throughput of ``wbc sweep``: a 40-run sweep on the local engine (1 and 2 workers) and on Ray (2 CPUs).

Usage::

    python benchmarks/bench_sweep.py [--runs 40] [--duration 5] [--json out.json] [--skip-ray]

The sweep: ``talos_arm_eight_M-1`` (Table 1's arm on the figure eight, pinocchio plant, 10 % model
error), ``--duration`` simulated seconds a run (5 s: about 2 s of wall time here), with the metrics
``M^-2`` and ``M^-1`` and ``--runs / 2`` seeds. (With ``I`` or ``torque`` and the stack's torque limits
the arm saturates and diverges in most runs: runs of 2 to 25 s, whose figures do not repeat from one
process to the next, see tests/test_sweep.py.) Each engine case runs it whole through
:func:`wbc.sweep.run_sweep` into a fresh folder:

``bare``
    every run's :func:`wbc.sweep.run_one` called in turn in this process (no engine, no table): the
    run itself, controller and plant built included.
``local 1`` / ``local 2``
    the local engine (a process pool) with 1 and 2 workers.
``ray 2``
    a local Ray instance with 2 CPUs, started (and stopped) by the sweep.

Columns: ``total s``, the call from start to end (engine start-up and table included); ``engine s``,
from the engine's start to its last run (what the sweep prints; the pool's workers start inside it);
``runs/min`` over ``engine s``; ``run s``, the mean run as timed inside the worker (with 2 workers on
this 2-core VM, the two slow each other down, and so does whatever else the VM runs); the engine's
overhead per run, ``engine s * workers / runs - run s`` [s] and in % of the bare run: dispatch,
pickling, the workers' start-up, idle slots at the end; ``start s``, ``total - engine`` (Ray's
start-up); ``load``, the machine's 1-minute load average at the case's end (this case's own workers
included: more than the workers means others were using the cores). The tables of every case are
compared with the bare runs' (timing columns left out).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import describe_environment, environment, print_table, write_json

from wbc.sweep import expand, load_sweep, run_one, run_sweep
from wbc.sweep.runs import TIMING_COLUMNS
from wbc.sweep.table import differences, read_rows

SWEEP = """\
description: bench_sweep.py's sweep
base: {{stack: talos_arm_eight_M-1}}
set: {{duration: {duration}, model_error: 0.1}}
axes:
  metric: [M^-2, M^-1]
  seed: {{from: 0, to: {last_seed}}}
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=40, help="runs in the sweep, an even number (default 40)")
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds a run (default 5)")
    parser.add_argument("--json", type=Path, help="also write every figure to this JSON file")
    parser.add_argument("--skip-ray", action="store_true", help="leave out the ray case")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    path = folder / "bench.yaml"
    path.write_text(SWEEP.format(duration=args.duration, last_seed=max(1, args.runs // 2) - 1))
    sweep = load_sweep(path)
    n = sweep.size
    env = environment()
    print(describe_environment(env))
    print(f"{n} runs of {args.duration:g} s simulated ({folder})", flush=True)

    began = time.perf_counter()
    bare_rows = [run_one(spec).row for spec in expand(sweep)]
    bare_total = time.perf_counter() - began
    bare = float(np.mean([r["wall_s"] for r in bare_rows]))
    cases: list[dict[str, Any]] = [{"case": "bare", "workers": 1, "total_s": bare_total, "engine_s": bare_total,
                                    "run_s": bare, "differences": 0, "load": os.getloadavg()[0]}]
    plans = [("local 1", "local", 1), ("local 2", "local", 2)] + ([] if args.skip_ray else [("ray 2", "ray", 2)])
    for label, engine, workers in plans:
        out = folder / label.replace(" ", "_")
        began = time.perf_counter()
        result = run_sweep(sweep, out, engine=engine, workers=workers, progress=False)
        total = time.perf_counter() - began
        table = read_rows(out)
        diff = differences(table, bare_rows, ignore=TIMING_COLUMNS)
        cases.append({"case": label, "workers": workers, "total_s": total, "engine_s": result.wall_s,
                      "run_s": float(np.mean([r["wall_s"] for r in table])), "differences": len(diff), "ok": result.ok,
                      "load": os.getloadavg()[0]})
        print(f"{label}: {total:.1f} s, {len(diff)} differences from the bare runs", flush=True)
    rows = []
    for case in cases:
        per_run = case["engine_s"] * case["workers"] / n
        case.update(runs_per_min=60 * n / case["engine_s"], overhead_s=per_run - case["run_s"],
                    overhead_pct=100 * (per_run - case["run_s"]) / bare, start_s=case["total_s"] - case["engine_s"])
        rows.append([case["case"], case["total_s"], case["engine_s"], case["runs_per_min"], f"{case['run_s']:.3f}",
                     f"{case['overhead_s']:.3f}", f"{case['overhead_pct']:.1f}", case["start_s"], f"{case['load']:.1f}",
                     case["differences"]])
    print_table(f"{n} runs, bare run {bare:.2f} s mean (min {min(r['wall_s'] for r in bare_rows):.2f}, max "
                f"{max(r['wall_s'] for r in bare_rows):.2f})",
                ["case", "total s", "engine s", "runs/min", "run s", "overhead s/run", "overhead %", "start s", "load",
                 "differences"], rows)
    by = {c["case"]: c for c in cases}
    print(f"speed-up from 1 to 2 local workers: {by['local 1']['engine_s'] / by['local 2']['engine_s']:.2f}x")
    write_json(args.json, env, runs=n, duration_s=args.duration, bare_mean_s=bare, cases=cases)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
