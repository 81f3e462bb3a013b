"""Per-tick wall time of the arm stacks, closed loop on pinocchio's ABA, through ``wbc.sim.run_closed_loop``.

Usage::

    python benchmarks/bench_tick.py [--ticks 5000] [--warmup 500] [--quick] [--json out.json]
                                    [--no-gc] [--width 0.1] [--height 0.1] [--only TEXT ...]

Every case closes the loop on :class:`wbc.sim.PinocchioPlant` (ABA, semi-implicit Euler, ``dt = 1 ms``) from
``robot.q_rest`` at rest, so that the warm-started solvers see the state sequence a real controller
sees. The runner times ``controller.build`` and ``controller.solve_problem`` of every tick
(``time.perf_counter``); the plant step and the bookkeeping are not timed. The first ``--warmup`` ticks
are run, not counted.

Stacks (task gains ``kp = 100``, ``kd = 20``; metric ``M^-1``):

``arm``
    level 0 ``FramePosition`` of the end effector tracking a figure eight (centre = the hand at
    ``q_rest``, ``--width`` x ``--height`` m, inside both arms' reach, period 4 s, plane ``yz``), and the
    joint-space command ``RestPosture(q_rest, kp=10, kd=6)`` with ``compensate=True``.
``3-level``
    level 0 the same ``FramePosition``, level 1 ``FrameOrientation`` holding the hand's rotation at
    ``q_rest``, level 2 ``Posture(q_rest, kp=10, kd=6)``.

Columns: median and p99 of the tick (build + solve) [µs], the median build and solve, the mean and the
maximum tick, the QPs per tick, the RMS tracking error of the hand [mm], and the tick statuses. A case
whose loop ends early (a diverged plant) says so. This is a benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import gc
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import wbc
from wbc.errors import FallbackWarning
from wbc.robot import Robot
from wbc.sim import RunFailure, Tick, make_plant, run_closed_loop
from wbc.sim.progress import Progress
from wbc.tasks import FrameOrientation, FramePosition, Posture, RestPosture
from wbc.trajectories import FigureEight

sys.path.insert(0, str(Path(__file__).parent))
from common import describe_environment, environment, print_table, stats, write_json

DT = 1e-3
TASK_KP, TASK_KD = 100.0, 20.0
REST_KP, REST_KD = 10.0, 6.0
ROBOTS = ("panda", "talos_arm")
ARM_SOLVERS = ("oracle", "proxsuite", "osqp", "qpsolvers:daqp")


@dataclass(frozen=True)
class Case:
    robot: str
    stack: str
    solver: str
    cascade: str
    limits: bool

    @property
    def label(self) -> str:
        return f"{self.robot} {self.stack} {self.solver} {self.cascade}" + (" limits" if self.limits else "")


def all_cases() -> list[Case]:
    cases: list[Case] = []
    for robot in ROBOTS:
        cases.extend(Case(robot, "arm", solver, "gauss", False) for solver in ARM_SOLVERS)
        cases.append(Case(robot, "arm", "proxsuite", "gauss", True))
        cases.extend(Case(robot, "3-level", "proxsuite", cascade, False) for cascade in ("gauss", "lexicographic"))
    return cases


def make_controller(robot: Robot, case: Case, width: float, height: float) -> wbc.Controller:
    """The controller of ``case``; its hand task is named ``hand``."""
    frame = robot.info.end_effector
    if frame is None:
        raise SystemExit(f"{robot.name} has no end_effector in its robot file")
    placement = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_placement(robot.frame_id(frame))
    ctrl = wbc.Controller(robot, metric="M^-1", solver=case.solver, cascade=case.cascade, torque_limits=case.limits)
    hand = FramePosition(frame, kp=TASK_KP, kd=TASK_KD)
    hand.set_target(FigureEight(np.array(placement.translation), width=width, height=height, period=4.0))
    ctrl.add_task(hand, level=0, name="hand")
    if case.stack == "arm":
        ctrl.set_joint_space(RestPosture(robot.q_rest, kp=REST_KP, kd=REST_KD), compensate=True)
    else:
        orientation = FrameOrientation(frame, kp=TASK_KP, kd=TASK_KD)
        orientation.set_target(np.array(placement.rotation))
        ctrl.add_task(orientation, level=1)
        ctrl.add_task(Posture(robot.q_rest, kp=REST_KP, kd=REST_KD), level=2)
    return ctrl


def run_case(case: Case, ticks: int, warmup: int, width: float, height: float) -> dict[str, object]:
    robot = wbc.load_robot(case.robot)
    ctrl = make_controller(robot, case, width, height)
    qps: list[int] = []

    def count(tick: Tick) -> None:
        qps.append(tick.result.qp_count)

    ended = ""
    try:
        record = run_closed_loop(ctrl, make_plant("pinocchio", robot, dt=DT), (warmup + ticks) * DT, observers=[count])
    except RunFailure as exc:
        record, ended = exc.record, str(exc).split(":")[0]
    timed = slice(warmup, None)
    hand = record.error("hand")[timed]
    return {"case": case.label, **stats(record.tick_us[timed]), "build_median_us": stats(record.build_us[timed])[
        "median_us"], "solve_median_us": stats(record.solve_us[timed])["median_us"],
        "qp_per_tick": float(np.mean(qps[warmup:])) if len(qps) > warmup else float("nan"),
        "tracking_rms_mm": 1e3 * float(np.sqrt(np.mean(hand**2))) if hand.size else float("nan"),
        "statuses": {**dict(zip(*np.unique(record.status[timed], return_counts=True), strict=True)),
                     **({"ended early": ended} if ended else {})},
        "timed_ticks": max(0, len(record) - warmup)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0] if __doc__ else None)
    parser.add_argument("--ticks", type=int, default=None, help="timed ticks per case (default 5000, --quick 300)")
    parser.add_argument("--warmup", type=int, default=None, help="untimed ticks first (default 500, --quick 50)")
    parser.add_argument("--quick", action="store_true", help="smoke test: 300 timed ticks after 50 of warm-up")
    parser.add_argument("--json", metavar="PATH", help="also write the results to this JSON file")
    parser.add_argument("--no-gc", action="store_true", help="disable the garbage collector while timing")
    parser.add_argument("--only", metavar="TEXT", action="append", default=[],
                        help="run only the cases whose label contains TEXT; repeat to give several")
    parser.add_argument("--width", type=float, default=0.1, help="figure-eight width (horizontal, y) [m]")
    parser.add_argument("--height", type=float, default=0.1, help="figure-eight height (vertical, z) [m]")
    args = parser.parse_args(argv)
    ticks = args.ticks if args.ticks is not None else (300 if args.quick else 5000)
    warmup = args.warmup if args.warmup is not None else (50 if args.quick else 500)
    if ticks < 1 or warmup < 0 or not (args.width > 0 and args.height > 0):
        parser.error("--ticks must be >= 1, --warmup >= 0, --width and --height > 0")
    env = environment()
    print(f"wbc tick benchmark: {ticks} timed ticks per case after {warmup} of warm-up, dt = {DT} s, figure eight "
          f"{args.width} x {args.height} m, gc {'off' if args.no_gc else 'on'}")
    print(describe_environment(env))
    cases = [c for c in all_cases() if not args.only or any(text in c.label for text in args.only)]
    progress = Progress(True, len(cases), "bench_tick", "cases")
    results = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)  # counted in the statuses instead
        if args.no_gc:
            gc.disable()
        try:
            for case in cases:
                results.append(run_case(case, ticks, warmup, args.width, args.height))
                progress.advance()
        finally:
            gc.enable()
            progress.close()
    print_table("tick times [µs] (tick = build + solve)",
                ("case", "median", "p99", "build med", "solve med", "mean", "max", "QP/tick", "track mm", "statuses"),
                [(r["case"], r["median_us"], r["p99_us"], r["build_median_us"], r["solve_median_us"], r["mean_us"],
                  r["max_us"], r["qp_per_tick"], r["tracking_rms_mm"],
                  " ".join(f"{k}={v}" for k, v in r["statuses"].items())) for r in results])  # type: ignore[union-attr]
    write_json(args.json, env, ticks=ticks, warmup=warmup, results=results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
