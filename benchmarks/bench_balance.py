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

Every tick reads the MuJoCo state, and ``ctrl.build`` then ``ctrl.solve_problem`` are timed
separately with ``time.perf_counter_ns`` (their sum is the tick); the plant step is not timed.
The first ``--warmup`` ticks are run, not recorded. Columns: median and p99 of the tick, of the
build (pinocchio pass, tasks, the QP's matrices) and of the solve (the cascade of QPs) [µs], and
the tick statuses.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import numpy as np

import wbc
from wbc.experiments.balance import standing_start
from wbc.sim import make_plant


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
    ctrl = make()
    robot = ctrl.robot
    plant = make_plant("mujoco", robot, dt=1.0 / ctrl.rate)
    q, qd = standing_start(robot), np.zeros(robot.nv)
    plant.reset(q, qd)
    build: list[float] = []
    solve: list[float] = []
    statuses: dict[str, int] = {}
    for k in range(warmup + ticks):
        if not np.all(np.isfinite(q)) or q[2] < 0.5:  # fell (the pelvis starts at ~1.0 m) or diverged
            statuses[f"fell at tick {k}"] = 1
            break
        t = k / ctrl.rate
        t0 = time.perf_counter_ns()
        problem = ctrl.build(q, qd, t)
        t1 = time.perf_counter_ns()
        result = ctrl.solve_problem(problem)
        t2 = time.perf_counter_ns()
        q, qd = plant.step(result.u)
        if k >= warmup:
            build.append((t1 - t0) / 1e3)
            solve.append((t2 - t1) / 1e3)
            statuses[result.status.value] = statuses.get(result.status.value, 0) + 1
        if k % 1000 == 0:
            print(f"  tick {k}/{warmup + ticks}", file=sys.stderr)
    b, s = np.array(build), np.array(solve)
    tick = b + s
    return {
        "tick_median_us": float(np.median(tick)), "tick_p99_us": float(np.percentile(tick, 99)),
        "build_median_us": float(np.median(b)), "build_p99_us": float(np.percentile(b, 99)),
        "solve_median_us": float(np.median(s)), "solve_p99_us": float(np.percentile(s, 99)),
        "statuses": statuses,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--quick", action="store_true", help="300 ticks after 50 (a smoke test)")
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args(argv)
    ticks, warmup = (300, 50) if args.quick else (args.ticks, args.warmup)
    results = {}
    print(f"{'case':<14} {'tick med':>9} {'tick p99':>9} {'build med':>10} {'build p99':>10} "
          f"{'solve med':>10} {'solve p99':>10}  statuses")
    for name, make in CASES.items():
        print(f"{name}:", file=sys.stderr)
        r = results[name] = bench(make, ticks, warmup)
        print(f"{name:<14} {r['tick_median_us']:9.0f} {r['tick_p99_us']:9.0f} {r['build_median_us']:10.0f} "
              f"{r['build_p99_us']:10.0f} {r['solve_median_us']:10.0f} {r['solve_p99_us']:10.0f}  {r['statuses']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"ticks": ticks, "warmup": warmup, "results": results}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
