"""Per-tick wall time of the Talos balance stacks, closed loop on MuJoCo at 1 kHz.

Usage::

    python benchmarks/bench_balance.py [--ticks 5000] [--warmup 500] [--quick] [--json out.json]

Cases (both soles in 6D contact with friction pyramids and centre-of-pressure bounds, torque limits):

``stand``
    ``tasks/talos_stand.yaml``: level 0 CoM + pelvis pose, joint space rest posture with C + G,
    metric ``torque``, cascade ``gauss``: the stack TSID's 220 µs figure is for (CoM + posture +
    two 6D contacts + actuation bounds).
``stand M^-1``
    the same with the metric ``M^-1`` (``S M^-1 S^T`` on the torques); it stands for a few seconds
    only (its upper body drifts away, a known problem), and a fall ends the case early.
``example2``
    ``tasks/talos_balance.yaml``: balance > 5 cm CoM sway > rest posture (32 rows), lexicographic.
``example2 M^-1``
    ``tasks/talos_balance_M-1.yaml``: the same with ``M^-1`` and contact-force regularisation.

Every case runs through ``wbc.sim.run_closed_loop`` from standing (``Robot.standing_start``), which
times ``ctrl.build`` and ``ctrl.solve_problem`` of each tick separately (their sum is the tick); the
plant step is not timed. The first ``--warmup`` ticks are run, not counted; a fall ends a case early.
Columns: median, p99 and max of the tick, median and p99 of the build (pinocchio pass, tasks, the QP's
matrices) and of the solve (the cascade of QPs) [µs], and the tick statuses.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

import wbc
from wbc.sim import RunFailure, make_plant, run_closed_loop
from wbc.sim.progress import Progress

sys.path.insert(0, str(Path(__file__).parent))
from common import describe_environment, environment, print_table, stats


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
    "example2 M^-1": lambda: wbc.load_stack("talos_balance_M-1"),
}


def bench(make: Callable[[], wbc.Controller], ticks: int, warmup: int) -> dict[str, object]:
    """One case: ``warmup + ticks`` ticks on MuJoCo from standing (a fall ends it early, and says so)."""
    ctrl = make()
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
            "statuses": {str(k): int(v) for k, v in statuses.items()}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--quick", action="store_true", help="300 ticks after 50 (a smoke test)")
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args(argv)
    ticks, warmup = (300, 50) if args.quick else (args.ticks, args.warmup)
    env = environment()
    print(describe_environment(env))
    progress = Progress(True, len(CASES), "bench_balance", "cases")
    results = {}
    for name, make in CASES.items():
        results[name] = bench(make, ticks, warmup)
        progress.advance()
    progress.close()
    print_table(f"Talos on MuJoCo, {ticks} ticks after {warmup} of warm-up [µs]",
                ("case", "tick med", "tick p99", "tick max", "build med", "build p99", "solve med", "solve p99",
                 "statuses"),
                [(name, r["tick_median_us"], r["tick_p99_us"], r["tick_max_us"], r["build_median_us"],
                  r["build_p99_us"], r["solve_median_us"], r["solve_p99_us"],
                  " ".join(f"{k}={v}" for k, v in r["statuses"].items()))  # type: ignore[union-attr]
                 for name, r in results.items()])
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"ticks": ticks, "warmup": warmup, "environment": env, "results": results}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
