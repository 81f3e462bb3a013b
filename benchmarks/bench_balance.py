"""Per-tick wall time of the Talos balance stacks, closed loop on MuJoCo at 1 kHz.

Usage::

    python benchmarks/bench_balance.py [--ticks 5000] [--warmup 500] [--quick] [--json out.json]
                                       [--deadline-us N] [--only CASE ...]

Cases (both soles in 6D contact with friction pyramids and centre-of-pressure bounds, torque limits):

``stand``
    ``tasks/talos_stand.yaml``: level 0 CoM + pelvis pose, joint space rest posture with C + G,
    metric ``torque``, cascade ``gauss``: the stack TSID's 220 µs figure is for (CoM + posture +
    two 6D contacts + actuation bounds).
``stand M^-1``
    the same with the metric ``M^-1`` (``S M^-1 S^T`` on the torques); it stands the 10^4 ticks (on 2026-12-13
    it fell after about 4 s; a fall ends a case early).
``example2``
    ``tasks/talos_balance.yaml``: balance > 5 cm CoM sway > rest posture (32 rows), lexicographic.
``example2 gauss``
    the same under the cascade ``gauss``.
``example2 M^-1``
    ``tasks/talos_balance_M-1.yaml``: the same with ``M^-1`` and contact-force regularisation.

``--deadline-us N`` gives every controller that per-tick budget (``Controller.deadline``): a tick that
runs out of it returns the fallback with status ``deadline``. The budget is checked between the solve's
steps, so a tick can pass it by the one step that was running, and the build (about a quarter of a tick) is
not cut short; the column ``max / deadline`` says by how much the largest tick passed it.

Every case runs through ``wbc.sim.run_closed_loop`` from standing (``Robot.standing_start``), which
times ``ctrl.build`` and ``ctrl.solve_problem`` of each tick separately (their sum is the tick); the
plant step is not timed. The first ``--warmup`` ticks are run, not counted; a fall ends a case early.
Columns: median, p99 and max of the tick, median and p99 of the build (pinocchio pass, tasks, the QP's
matrices) and of the solve (the cascade of QPs) [µs], and the tick statuses.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

import wbc
from wbc.sim import RunFailure, make_plant, run_closed_loop
from wbc.sim.progress import Progress

sys.path.insert(0, str(Path(__file__).parent))
from common import describe_environment, environment, print_table, stats, write_json


def _with_metric(name: str, metric: str) -> Callable[[], wbc.Controller]:
    def make() -> wbc.Controller:
        ctrl = wbc.load_stack(name)
        ctrl.metric = wbc.metrics.Metric(metric, ctrl.robot)
        return ctrl

    return make


CASES: dict[str, Callable[[], wbc.Controller]] = {
    "stand": lambda: wbc.load_stack("talos_stand"),
    "stand M^-1": _with_metric("talos_stand", "M^-1"),
    "example2": lambda: wbc.load_stack("talos_balance"),
    "example2 gauss": lambda: wbc.load_stack("talos_balance", {"cascade": "gauss"}),
    "example2 M^-1": lambda: wbc.load_stack("talos_balance_M-1"),
}


def bench(make: Callable[[], wbc.Controller], ticks: int, warmup: int, deadline: float | None = None
          ) -> dict[str, object]:
    """One case: ``warmup + ticks`` ticks on MuJoCo from standing (a fall ends it early, and says so), under the
    per-tick budget ``deadline`` [s] or none."""
    ctrl = make()
    ctrl.deadline = deadline
    robot = ctrl.robot
    plant = make_plant("mujoco", robot, dt=1.0 / ctrl.rate)
    ended = ""
    try:
        record = run_closed_loop(ctrl, plant, (warmup + ticks) / ctrl.rate, robot.standing_start())
    except RunFailure as exc:
        record, ended = exc.record, f"{exc.reason.value} at tick {exc.tick}"
    timed = slice(warmup, None)
    statuses = dict(zip(*np.unique(record.status[timed], return_counts=True), strict=True))
    if ended:
        statuses[ended] = 1
    tick, build, solve = stats(record.tick_us[timed]), stats(record.build_us[timed]), stats(record.solve_us[timed])
    return {"tick_median_us": tick["median_us"], "tick_p99_us": tick["p99_us"], "tick_max_us": tick["max_us"],
            "build_median_us": build["median_us"], "build_p99_us": build["p99_us"],
            "solve_median_us": solve["median_us"], "solve_p99_us": solve["p99_us"],
            "statuses": {str(k): int(v) for k, v in statuses.items()},
            "max_over_deadline": tick["max_us"] / (deadline * 1e6) if deadline else float("nan")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--quick", action="store_true", help="300 ticks after 50 (a smoke test)")
    parser.add_argument("--json", type=str, default=None)
    parser.add_argument("--deadline-us", type=float, default=None, help="every controller's per-tick budget [us]")
    parser.add_argument("--only", nargs="+", choices=tuple(CASES), default=tuple(CASES), metavar="CASE",
                        help=f"run these cases only (of: {', '.join(CASES)})")
    args = parser.parse_args(argv)
    deadline = None if args.deadline_us is None else args.deadline_us * 1e-6
    cases = {name: CASES[name] for name in args.only}
    ticks, warmup = (300, 50) if args.quick else (args.ticks, args.warmup)
    env = environment()
    print(describe_environment(env))
    progress = Progress(True, len(cases), "bench_balance", "cases")
    results = {}
    for name, make in cases.items():
        results[name] = bench(make, ticks, warmup, deadline)
        progress.advance()
    progress.close()
    budget = "no deadline" if deadline is None else f"deadline {args.deadline_us:g} us"
    print_table(f"Talos on MuJoCo, {ticks} ticks after {warmup} of warm-up, {budget} [µs]",
                ("case", "tick med", "tick p99", "tick max", "max / deadline", "build med", "build p99", "solve med",
                 "solve p99", "statuses"),
                [(name, r["tick_median_us"], r["tick_p99_us"], r["tick_max_us"], f"{r['max_over_deadline']:.2f}",
                  r["build_median_us"], r["build_p99_us"], r["solve_median_us"], r["solve_p99_us"],
                  " ".join(f"{k}={v}" for k, v in r["statuses"].items()))  # type: ignore[union-attr]
                 for name, r in results.items()])
    write_json(args.json, env, ticks=ticks, warmup=warmup, deadline_us=args.deadline_us, results=results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
