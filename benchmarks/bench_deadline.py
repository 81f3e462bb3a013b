"""How tight a tick's time budget holds: the largest tick of Example 2 under ``Controller.deadline`` (issue #9).

Usage::

    python benchmarks/bench_deadline.py [--ticks 10000] [--warmup 200] [--deadline-us 1000 2000 3000] [--json out.json]

Example 2 (``tasks/talos_balance.yaml``) under each cascade is fed the states of its recorded 2 s closed loop
(``tests/reference/talos_balance.npz``) over and over, ``--ticks`` ticks in all, open loop (a budget shorter
than a tick would make a closed loop fall, and the bound is about the tick, not the robot). Each tick is
``ctrl.solve(q, qd, t)``, timed from before the build to its return (``time.perf_counter``). For each budget:
the ticks that ran out of it (status ``deadline``), the median, p99 and largest tick, and the largest tick
against the budget. At each checkpoint (after the build, before a direct answer, a cascade step, a QP start
or an active-set step) a tick goes on only if the work that follows, as long as the longest of its last 64
stretches, still fits (:mod:`wbc.budget`): a tick passes its budget only where a stretch outlasts those or
the OS preempts the process. The warmup teaches the stretches (they are measured without a budget too); after
it the garbage collector is frozen as ``wbc serve`` freezes it (a collection of the stack's own objects takes
~0.9 ms here). A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import wbc
from wbc.sim.progress import Progress

sys.path.insert(0, str(Path(__file__).parent))
from common import describe_environment, environment, print_table, stats, write_json

REFERENCE = Path(__file__).resolve().parent.parent / "tests" / "reference" / "talos_balance.npz"


def run(cascade: str, deadline: float | None, ticks: int, warmup: int) -> dict[str, float]:
    """``ticks`` ticks of Example 2 under ``cascade`` and the budget ``deadline`` [s] (None: none), after
    ``warmup`` ticks without a budget that are not counted."""
    ctrl = wbc.load_stack("talos_balance", {"cascade": cascade})
    with np.load(REFERENCE) as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    for k in range(warmup):
        ctrl.solve(q[k % t.size], qd[k % t.size], float(t[k % t.size]))
    gc.collect()
    gc.freeze()  # as wbc serve does once its stack is built: a collection then scans the ticks' objects only
    ctrl.deadline = deadline
    times = np.empty(ticks)
    late = 0
    for k in range(ticks):
        i = k % t.size
        start = time.perf_counter()
        result = ctrl.solve(q[i], qd[i], float(t[i]))
        times[k] = time.perf_counter() - start
        late += result.status is wbc.TickStatus.DEADLINE
    us = stats(times * 1e6)
    budget = float("nan") if deadline is None else deadline * 1e6
    return {"deadline_us": budget, "misses": late, **us, "max_over_deadline": us["max_us"] / budget}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=10000)
    parser.add_argument("--warmup", type=int, default=200, help="ticks run first, without a budget, not counted")
    parser.add_argument("--deadline-us", type=float, nargs="+", default=[1000.0, 2000.0, 3000.0])
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    env = environment()
    print(describe_environment(env))
    budgets: list[float | None] = [None, *(d * 1e-6 for d in args.deadline_us)]
    cases = [(cascade, budget) for cascade in ("lexicographic", "gauss") for budget in budgets]
    progress = Progress(True, len(cases), "bench_deadline", "cases")
    rows, results = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wbc.errors.FallbackWarning)
        for cascade, budget in cases:
            r = run(cascade, budget, args.ticks, args.warmup)
            progress.advance()
            results.append({"cascade": cascade, **r})
            rows.append((cascade, "none" if budget is None else f"{budget * 1e6:.0f}", int(r["misses"]),
                         r["median_us"], r["p99_us"], r["max_us"],
                         "" if budget is None else f"{r['max_over_deadline']:.2f}"))
    progress.close()
    print_table(f"Example 2, {args.ticks} ticks per row (its recorded states, open loop) [µs]",
                ("cascade", "deadline", "misses", "median", "p99", "max", "max / deadline"), rows)
    write_json(args.json, env, ticks=args.ticks, results=results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
