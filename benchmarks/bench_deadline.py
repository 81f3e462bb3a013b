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
the OS preempts the process. The warmup runs under the budget and teaches the stretches (they are measured
under a budget only); after it the garbage collector is frozen as ``wbc serve`` freezes it (a collection of the
stack's own objects takes ~0.9 ms here). A benchmark, not a test: nothing is asserted.

Two figures tell the controller's overruns from the machine's:

- *over 1.1 deadline (preempted)*: the ticks longer than 1.1 budgets (the issue's bound), and among them those
  whose wall time passed their thread's CPU time (``time.thread_time``) by more than 0.1 budget: the OS ran
  something else meanwhile. Time a hypervisor takes from the whole VM is not seen by the guest's CPU clock,
  so the rest are not all the controller's;
- the rows *one state*: no budget, every tick the same state (the middle one of the recording), so the same
  work each time. Their *max / median* is the spread this machine gives one and the same work: no budget can
  be held tighter than that.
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
OVER = 1.1
"""the issue's bound: a tick longer than this many budgets is *over*"""


def run(cascade: str, deadline: float | None, ticks: int, warmup: int, fixed: bool = False) -> dict[str, float]:
    """``ticks`` ticks of Example 2 under ``cascade`` and the budget ``deadline`` [s] (None: none), after
    ``warmup`` ticks under the same budget that are not counted. ``fixed``: every tick solves the same state (the
    middle one of the recording), the same work each time: its spread is the machine's, not the controller's."""
    ctrl = wbc.load_stack("talos_balance", {"cascade": cascade})
    with np.load(REFERENCE) as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    ctrl.deadline = deadline  # (the warmup's ticks measure the stretches the budget's checkpoints read)
    for k in range(warmup):
        ctrl.solve(q[k % t.size], qd[k % t.size], float(t[k % t.size]))
    gc.collect()
    gc.freeze()  # as wbc serve does once its stack is built: a collection then scans the ticks' objects only
    times, cpu = np.empty(ticks), np.empty(ticks)
    late = 0
    for k in range(ticks):
        i = t.size // 2 if fixed else k % t.size
        cpu_start = time.thread_time()
        start = time.perf_counter()
        result = ctrl.solve(q[i], qd[i], float(t[i]))
        times[k] = time.perf_counter() - start
        cpu[k] = time.thread_time() - cpu_start
        late += result.status is wbc.TickStatus.DEADLINE
    us = stats(times * 1e6)
    budget = float("nan") if deadline is None else deadline * 1e6
    over = preempted = 0
    if deadline is not None:
        long = times > OVER * deadline
        over, preempted = int(long.sum()), int((long & (times - cpu > (OVER - 1.0) * deadline)).sum())
    return {"deadline_us": budget, "misses": late, **us, "max_over_deadline": us["max_us"] / budget,
            "max_over_median": us["max_us"] / us["median_us"], "over": over, "over_preempted": preempted}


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
    cases = [(cascade, budget, False) for cascade in ("lexicographic", "gauss") for budget in budgets]
    cases += [(cascade, None, True) for cascade in ("lexicographic", "gauss")]
    progress = Progress(True, len(cases), "bench_deadline", "cases")
    rows, results = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wbc.errors.FallbackWarning)
        for cascade, budget, fixed in cases:
            r = run(cascade, budget, args.ticks, args.warmup, fixed)
            progress.advance()
            results.append({"cascade": cascade, "fixed_state": fixed, **r})
            rows.append((cascade, "one state, none" if fixed else "none" if budget is None else f"{budget * 1e6:.0f}",
                         int(r["misses"]), r["median_us"], r["p99_us"], r["max_us"], f"{r['max_over_median']:.2f}",
                         "" if budget is None else f"{r['max_over_deadline']:.2f}",
                         "" if budget is None else f"{r['over']} ({r['over_preempted']})"))
    progress.close()
    print_table(f"Example 2, {args.ticks} ticks per row (its recorded states, open loop) [µs]",
                ("cascade", "deadline", "misses", "median", "p99", "max", "max / median", "max / deadline",
                 f"over {OVER:g} deadline (preempted)"), rows)
    write_json(args.json, env, ticks=args.ticks, results=results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
