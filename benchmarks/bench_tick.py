"""Per-tick wall time of :meth:`wbc.Controller.tick` on realistic successive states.

Usage::

    python benchmarks/bench_tick.py [--ticks 5000] [--warmup 500] [--quick] [--json out.json]
                                    [--breakdown] [--no-gc] [--width 0.1] [--height 0.1]
                                    [--only TEXT ...]

Every case closes the loop on a simple plant: the command ``u`` of a tick drives
a semi-implicit Euler step of the same model (``qdd = pin.aba(model, data, q, qd, u)``,
``qd += qdd dt``, ``q = pin.integrate(model, q, qd dt)``, ``dt = 1 ms``) from
``robot.q_rest`` at rest, so the warm-started QP solvers see the state sequence a
real controller sees. Only the ``ctrl.tick(q, qd, t)`` call is timed
(``time.perf_counter_ns``); the plant step and the bookkeeping are not. The first
``--warmup`` ticks are run but not recorded. Should the plant diverge (a non-finite state, or
a joint speed above 100 rad/s: an unreachable target drives the undamped operational-space
law into a singularity), it is put back at ``q_rest`` at rest and the ``resets`` column
counts it; the trajectory time runs on.

Stacks (task gains ``kp = 100``, ``kd = 20``; metric ``M^-1``):

``arm``
    level 0 ``FramePosition`` of the end-effector tracking a figure eight
    (centre = the hand at ``q_rest``, ``--width`` 0.1 m x ``--height`` 0.1 m, inside both arms'
    reach, period 4 s, plane ``yz``), and the
    joint-space command ``RestPosture(q_rest, kp=10, kd=6)`` with ``compensate=True``.
``3-level``
    level 0 the same ``FramePosition``, level 1 ``FrameOrientation`` holding the hand's
    rotation at ``q_rest``, level 2 ``Posture(q_rest, kp=10, kd=6)``.
``terms``
    ``robot.terms(q, qd)`` alone, the one pinocchio pass every tick starts with (a floor);
    the states come from the ``arm`` stack with the closed form (``oracle``) in the loop.

Columns: median and p99 of the per-tick time [µs], the mean and the maximum, the number
of QPs per tick, the RMS tracking error of the hand position [mm] over the timed ticks,
the plant resets, and the count of each :class:`wbc.TickStatus` over the timed ticks. The status is read
from a subclass of :class:`wbc.Controller` whose ``solve`` keeps its last
:class:`wbc.TickResult` (``tick`` calls ``solve``), which adds one Python call (well
under 1 µs) to each timed tick.

``--breakdown`` adds, for the proxsuite ``arm`` and ``3-level`` (gauss) cases, where a
tick's time goes: a second controller with the same stack and its own (timed) backend
goes through the steps of ``Controller.solve`` one public call at a time (``robot.terms``,
``task_levels``, ``joint_space_command``, the level assembly, ``wbc.solve_cascade``, ``qdd``)
on the same states as the controller that drives the plant; the ``sum`` and ``tick`` rows
show whether that mirror still matches ``Controller.solve``.

This is a benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import sys
import time
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import metadata
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

import wbc
from wbc.controller import Controller, TickResult, TickStatus
from wbc.errors import FallbackWarning
from wbc.qp.backends import Backend
from wbc.qp.problem import QPProblem, QPSolution
from wbc.robot import Robot
from wbc.tasks import FrameOrientation, FramePosition, Posture, RestPosture
from wbc.trajectories import FigureEight

Array = npt.NDArray[np.float64]

DT = 1e-3
"""plant and controller period [s]"""
TASK_KP, TASK_KD = 100.0, 20.0
"""gains of the frame tasks [1/s^2], [1/s] (critically damped)"""
REST_KP, REST_KD = 10.0, 6.0
"""gains of the rest posture / posture task"""
ROBOTS = ("panda", "talos_arm")
ARM_SOLVERS = ("oracle", "proxsuite", "osqp", "qpsolvers:daqp")
ARM_STACKS = ("arm", "3-level")
STATUSES = tuple(s.value for s in TickStatus)
PROGRESS_EVERY = 50
QD_RESET = 100.0
"""a joint speed [rad/s] above which the plant counts as diverged and is reset"""


@dataclass(frozen=True)
class Settings:
    """What every case shares: timed and warm-up ticks, and the figure eight's size [m]."""

    ticks: int
    warmup: int
    width: float = 0.1
    height: float = 0.1


@dataclass(frozen=True)
class Case:
    """One row of the table."""

    robot: str
    stack: str
    solver: str
    cascade: str
    limits: bool

    @property
    def label(self) -> str:
        return f"{self.robot} {self.stack} {self.solver} {self.cascade}" + (" limits" if self.limits else "")


@dataclass
class CaseResult:
    """Timing statistics of one case, in microseconds."""

    case: Case
    ticks: int
    median_us: float
    p99_us: float
    mean_us: float
    max_us: float
    qp_per_tick: float
    tracking_rms_mm: float
    resets: int
    statuses: dict[str, int]


def all_cases() -> list[Case]:
    cases: list[Case] = []
    for robot in ROBOTS:
        cases.append(Case(robot, "terms", "-", "-", False))
        cases.extend(Case(robot, "arm", solver, "gauss", False) for solver in ARM_SOLVERS)
        cases.append(Case(robot, "arm", "proxsuite", "gauss", True))
        cases.extend(Case(robot, "3-level", "proxsuite", cascade, False) for cascade in ("gauss", "lexicographic"))
    return cases


class RecordingController(Controller):
    """A :class:`Controller` that keeps the :class:`TickResult` of its last solve (``tick`` calls ``solve``)."""

    last: TickResult | None = None

    def solve(self, q: npt.ArrayLike, qd: npt.ArrayLike, t: float) -> TickResult:
        result = super().solve(q, qd, t)
        self.last = result
        return result


class TimedBackend(Backend):
    """Delegates to a backend and accumulates the time spent in its ``solve`` [ns]."""

    def __init__(self, inner: Backend) -> None:
        self.inner = inner
        self.name = inner.name
        self.needs_strictly_convex = inner.needs_strictly_convex
        self.accepts_start = inner.accepts_start
        self.elapsed_ns = 0

    def solve(self, problem: QPProblem, slot: str = "", start: np.ndarray | None = None) -> QPSolution:
        t0 = time.perf_counter_ns()
        solution = self.inner.solve(problem, slot) if start is None else self.inner.solve(  # type: ignore[call-arg]
            problem, slot, start=start)
        self.elapsed_ns += time.perf_counter_ns() - t0
        return solution


class Plant:
    """The robot's own model integrated by semi-implicit Euler with ABA, in its own pinocchio data."""

    def __init__(self, robot: Robot) -> None:
        self.model = robot.model
        self.data = robot.model.createData()
        self.q_rest = robot.q_rest.copy()
        self.q: Array = self.q_rest.copy()
        self.qd: Array = np.zeros(robot.nv)

    def step(self, u: Array) -> bool:
        """Advance by ``DT`` under ``u``; if the state diverges, reset it to rest and return True."""
        with np.errstate(all="ignore"):
            qdd = pin.aba(self.model, self.data, self.q, self.qd, u)
            self.qd = self.qd + DT * qdd
            self.q = pin.integrate(self.model, self.q, DT * self.qd)
        if np.all(np.isfinite(self.q)) and np.all(np.abs(self.qd) <= QD_RESET):  # False for NaN too
            return False
        self.q, self.qd = self.q_rest.copy(), np.zeros_like(self.qd)
        return True


def hand_pose_at_rest(robot: Robot, frame: str) -> tuple[Array, Array]:
    """Position and rotation of ``frame`` at ``robot.q_rest``."""
    terms = robot.terms(robot.q_rest, np.zeros(robot.nv))
    placement = terms.frame_placement(robot.frame_id(frame))
    return np.array(placement.translation), np.array(placement.rotation)


def end_effector(robot: Robot) -> str:
    frame = robot.info.end_effector
    if frame is None:
        raise SystemExit(f"{robot.name} has no end_effector in its robot file")
    return frame


def make_controller(robot: Robot, case: Case, settings: Settings) -> tuple[RecordingController, FigureEight]:
    """The controller of ``case`` (``terms`` cases get the ``arm`` stack with the oracle) and its hand target."""
    frame = end_effector(robot)
    center, rotation = hand_pose_at_rest(robot, frame)
    eight = FigureEight(center, width=settings.width, height=settings.height, period=4.0, plane="yz")
    if case.stack == "terms":
        solver, cascade = "oracle", "gauss"
    else:
        solver, cascade = case.solver, case.cascade
    ctrl = RecordingController(robot, metric="M^-1", solver=solver, cascade=cascade, torque_limits=case.limits)
    position = FramePosition(frame, kp=TASK_KP, kd=TASK_KD)
    position.set_target(eight)
    ctrl.add_task(position, level=0)
    if case.stack in ("arm", "terms"):
        ctrl.set_joint_space(RestPosture(robot.q_rest, kp=REST_KP, kd=REST_KD), compensate=True)
    elif case.stack == "3-level":
        orientation = FrameOrientation(frame, kp=TASK_KP, kd=TASK_KD)
        orientation.set_target(rotation)
        ctrl.add_task(orientation, level=1)
        ctrl.add_task(Posture(robot.q_rest, kp=REST_KP, kd=REST_KD), level=2)
    else:
        raise ValueError(f"unknown stack {case.stack!r}")
    return ctrl, eight


class Progress:
    """A tick counter on stderr: in place on a terminal, else a line every few seconds of a long case."""

    def __init__(self, index: int, count: int, label: str, total: int) -> None:
        self.prefix = f"[{index}/{count}] {label}"
        self.total = total
        self.tty = sys.stderr.isatty()
        self.interval = 0.25 if self.tty else 10.0
        self.last = time.monotonic()
        if not self.tty:
            print(f"{self.prefix}: {total} ticks", file=sys.stderr, flush=True)

    def update(self, k: int) -> None:
        if k % PROGRESS_EVERY:
            return
        now = time.monotonic()
        if now - self.last >= self.interval:
            self.last = now
            print(f"\r{self.prefix}: {k}/{self.total}", end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.tty:
            print(f"\r{self.prefix}: {self.total}/{self.total}", file=sys.stderr, flush=True)


def closed_loop(
    robot: Robot,
    ctrl: RecordingController,
    eight: FigureEight,
    n_ticks: int,
    warmup: int,
    progress: Progress,
    timed: Callable[[Array, Array, float], None] | None = None,
) -> tuple[npt.NDArray[np.int64], Counter[str], int, float, int]:
    """Run ``warmup + n_ticks`` closed-loop ticks; time ``ctrl.tick`` (or ``timed`` if given, then tick untimed).

    Returns the per-tick times [ns] of the last ``n_ticks`` ticks, their status counts, their QP count,
    the RMS hand tracking error [m] and the number of plant resets over them.
    """
    plant = Plant(robot)
    resets = 0
    frame_id = robot.frame_id(end_effector(robot))
    samples = np.empty(n_ticks, dtype=np.int64)
    statuses: Counter[str] = Counter()
    qp_count = 0
    squared_error = 0.0
    clock = time.perf_counter_ns
    total = warmup + n_ticks
    for k in range(total):
        t = k * DT
        q, qd = plant.q, plant.qd
        if timed is None:
            t0 = clock()
            u = ctrl.tick(q, qd, t)
            elapsed = clock() - t0
        else:
            t0 = clock()
            timed(q, qd, t)
            elapsed = clock() - t0
            u = ctrl.tick(q, qd, t)
        if k >= warmup:
            samples[k - warmup] = elapsed
            last = ctrl.last
            assert last is not None
            statuses[last.status.value] += 1
            qp_count += last.qp_count
            # robot.data holds the kinematics of this tick's state (ctrl.tick ran robot.terms last)
            error = robot.data.oMf[frame_id].translation - eight.sample(t).position
            squared_error += float(error @ error)
        if plant.step(u) and k >= warmup:
            resets += 1
        progress.update(k + 1)
    progress.done()
    return samples, statuses, qp_count, (squared_error / max(n_ticks, 1)) ** 0.5, resets


def run_case(case: Case, settings: Settings, progress: Progress) -> CaseResult:
    robot = wbc.load_robot(case.robot)  # a fresh robot (and pinocchio data) per case
    ctrl, eight = make_controller(robot, case, settings)
    n_ticks = settings.ticks

    def terms_only(q: Array, qd: Array, t: float) -> None:
        robot.terms(q, qd)

    timed = terms_only if case.stack == "terms" else None
    samples, statuses, qp_count, rms, resets = closed_loop(robot, ctrl, eight, n_ticks, settings.warmup, progress,
                                                           timed)
    us = samples / 1e3
    return CaseResult(
        case=case,
        ticks=n_ticks,
        median_us=float(np.median(us)),
        p99_us=float(np.percentile(us, 99)),
        mean_us=float(np.mean(us)),
        max_us=float(np.max(us)),
        qp_per_tick=qp_count / n_ticks if case.stack != "terms" else 0.0,
        tracking_rms_mm=1e3 * rms,
        resets=resets,
        statuses={s: statuses[s] for s in STATUSES if statuses[s]} if case.stack != "terms" else {},
    )


# -- the breakdown -----------------------------------------------------------------------------

BREAKDOWN_STAGES = ("terms", "tasks", "u1", "assembly", "backend", "cascade-other", "post", "sum", "tick")
BREAKDOWN_NOTES = {
    "terms": "robot.terms(q, qd): computeAllTerms + computeMinverse + forwardKinematics + frame placements",
    "tasks": "ctrl.task_levels(terms, t): every task's compute (Jacobian, drift, target, attractor)",
    "u1": "ctrl.joint_space_command(terms, t): RestPosture (or 0) + h",
    "assembly": "metric N, E = A M^-1, e = b + E h per level, Hierarchy (as in Controller.build)",
    "backend": "Backend.solve calls inside solve_cascade: QP conversion, solver, solution check",
    "cascade-other": "solve_cascade minus backend: rank checks, row scaling, stacking, QPProblem, residuals",
    "post": "qdd = M^-1 (u - h) (as in Controller.solve, which takes the residuals from the cascade)",
    "sum": "sum of the stages above",
    "tick": "ctrl.tick(q, qd, t) of the controller that drives the plant, same state",
}


@dataclass
class Breakdown:
    case: Case
    ticks: int
    median_us: dict[str, float]
    mean_us: dict[str, float]


def run_breakdown(case: Case, settings: Settings, progress: Progress) -> Breakdown:
    """Stage times of ``case`` on the closed-loop states (see :data:`BREAKDOWN_NOTES`).

    A second controller with the same stack and its own timed backend (its own warm start) goes
    through the steps of ``Controller.solve`` one by one, with the same public calls; the controller
    that drives the plant is timed as a whole on the same state, for comparison with the sum.
    """
    robot = wbc.load_robot(case.robot)
    ctrl, _ = make_controller(robot, case, settings)
    probe, _ = make_controller(robot, case, settings)
    n_ticks, warmup = settings.ticks, settings.warmup
    assert probe.backend is not None, "the breakdown needs a QP solver"
    backend = TimedBackend(probe.backend)
    limits = (np.eye(robot.nu), -robot.effort_limit, robot.effort_limit.copy()) if case.limits else None
    plant = Plant(robot)
    clock = time.perf_counter_ns
    names = ("terms", "tasks", "u1", "assembly", "backend", "cascade", "post", "tick")
    raw = {name: np.empty(n_ticks, dtype=np.int64) for name in names}
    for k in range(warmup + n_ticks):
        t = k * DT
        q, qd = plant.q, plant.qd
        t0 = clock()
        terms = robot.terms(q, qd)
        t1 = clock()
        task_levels = probe.task_levels(terms, t)
        t2 = clock()
        u1 = probe.joint_space_command(terms, t)
        t3 = clock()
        N = probe.metric.matrix(terms)
        levels = []
        for A, b in task_levels:
            E = A @ terms.Minv
            levels.append(wbc.Level(E, b + E @ terms.h))
        hierarchy = wbc.Hierarchy(levels, N, u1, None, limits)
        t4 = clock()
        backend.elapsed_ns = 0
        result = wbc.solve_cascade(hierarchy, probe.cascade, backend)
        t5 = clock()
        terms.Minv @ (result.x - terms.h)  # qdd (the residuals come with the cascade's result)
        t6 = clock()
        u = ctrl.tick(q, qd, t)
        t7 = clock()
        if k >= warmup:
            i = k - warmup
            for name, value in zip(names, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, backend.elapsed_ns, t5 - t4,
                                           t6 - t5, t7 - t6), strict=True):
                raw[name][i] = value
        plant.step(u)
        progress.update(k + 1)
    progress.done()
    stages = {name: values / 1e3 for name, values in raw.items()}
    stages["cascade-other"] = stages["cascade"] - stages["backend"]
    stages["sum"] = sum((stages[s] for s in ("terms", "tasks", "u1", "assembly", "cascade", "post")),
                        np.zeros(n_ticks))
    return Breakdown(
        case=case,
        ticks=n_ticks,
        median_us={s: float(np.median(stages[s])) for s in BREAKDOWN_STAGES},
        mean_us={s: float(np.mean(stages[s])) for s in BREAKDOWN_STAGES},
    )


# -- output ------------------------------------------------------------------------------------

HEADER = (
    f"{'robot':<10} {'stack':<8} {'solver':<15} {'cascade':<14} {'limits':<6} {'median µs':>10} {'p99 µs':>9} "
    f"{'mean µs':>9} {'max µs':>9} {'QP/tick':>7} {'track mm':>8} {'resets':>6}  status"
)


def format_row(r: CaseResult) -> str:
    c = r.case
    statuses = " ".join(f"{s}={n}" for s, n in r.statuses.items()) or "-"
    qps = f"{r.qp_per_tick:7.2f}" if c.stack != "terms" else f"{'-':>7}"
    return (
        f"{c.robot:<10} {c.stack:<8} {c.solver:<15} {c.cascade:<14} {'yes' if c.limits else 'no':<6} "
        f"{r.median_us:10.1f} {r.p99_us:9.1f} {r.mean_us:9.1f} {r.max_us:9.1f} {qps} {r.tracking_rms_mm:8.2f} "
        f"{r.resets:6d}  {statuses}"
    )


def format_breakdown(breakdowns: list[Breakdown]) -> list[str]:
    labels = [f"{b.case.robot} {b.case.stack}" for b in breakdowns]
    width = max(18, *(len(label) for label in labels))
    lines = [
        "",
        "breakdown (proxsuite, gauss): median µs per tick [mean]; 'cascade-other' and 'sum' are medians of "
        "per-tick differences and sums",
        f"{'stage':<14} " + " ".join(f"{label:>{width}}" for label in labels) + "  what",
    ]
    for stage in BREAKDOWN_STAGES:
        cells = " ".join(f"{f'{b.median_us[stage]:.1f} [{b.mean_us[stage]:.1f}]':>{width}}" for b in breakdowns)
        lines.append(f"{stage:<14} {cells}  {BREAKDOWN_NOTES[stage]}")
    return lines


def environment() -> dict[str, Any]:
    versions: dict[str, str] = {}
    for package in ("wbc", "numpy", "scipy", "pin", "proxsuite", "osqp", "qpsolvers", "daqp"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "versions": versions,
    }


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0] if __doc__ else None)
    parser.add_argument("--ticks", type=int, default=None, help="timed ticks per case (default 5000, --quick 300)")
    parser.add_argument("--warmup", type=int, default=None, help="untimed ticks first (default 500, --quick 50)")
    parser.add_argument("--quick", action="store_true", help="smoke test: 300 timed ticks after 50 of warm-up")
    parser.add_argument("--json", metavar="PATH", help="also write the results to this JSON file")
    parser.add_argument("--breakdown", action="store_true", help="also time the stages of a proxsuite tick")
    parser.add_argument("--no-gc", action="store_true", help="disable the garbage collector while timing")
    parser.add_argument("--only", metavar="TEXT", action="append", default=[],
                        help="run only the cases whose label (e.g. 'talos_arm arm proxsuite gauss limits') contains "
                             "TEXT; repeat to give several")
    parser.add_argument("--width", type=float, default=0.1, help="figure-eight width (horizontal, y) [m]")
    parser.add_argument("--height", type=float, default=0.1, help="figure-eight height (vertical, z) [m]")
    args = parser.parse_args(argv)
    if args.ticks is None:
        args.ticks = 300 if args.quick else 5000
    if args.warmup is None:
        args.warmup = 50 if args.quick else 500
    if args.ticks < 1 or args.warmup < 0:
        parser.error("--ticks must be >= 1 and --warmup >= 0")
    if not (args.width > 0 and args.height > 0):
        parser.error("--width and --height must be > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    settings = Settings(ticks=args.ticks, warmup=args.warmup, width=args.width, height=args.height)
    env = environment()
    def selected(case: Case) -> bool:
        return not args.only or any(text in case.label for text in args.only)

    cases = [case for case in all_cases() if selected(case)]
    breakdown_cases = [
        case for case in (Case(robot, stack, "proxsuite", "gauss", False) for robot in ROBOTS for stack in ARM_STACKS)
        if selected(case)
    ] if args.breakdown else []
    count = len(cases) + len(breakdown_cases)
    total = settings.ticks + settings.warmup
    print(f"wbc tick benchmark: {settings.ticks} timed ticks per case after {settings.warmup} warm-up ticks, "
          f"dt = {DT} s, figure eight {settings.width} m x {settings.height} m, gc {'off' if args.no_gc else 'on'}")
    print(f"python {env['python']} on {env['platform']}; "
          + ", ".join(f"{k} {v}" for k, v in env["versions"].items()))
    results: list[CaseResult] = []
    breakdowns: list[Breakdown] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)  # counted in the status column instead
        if args.no_gc:
            gc.disable()
        try:
            for i, case in enumerate(cases, 1):
                results.append(run_case(case, settings, Progress(i, count, case.label, total)))
            for i, case in enumerate(breakdown_cases, len(cases) + 1):
                breakdowns.append(run_breakdown(case, settings, Progress(i, count, "breakdown " + case.label, total)))
        finally:
            gc.enable()
    print()
    print(HEADER)
    print("-" * len(HEADER))
    for result in results:
        print(format_row(result))
    if breakdowns:
        print("\n".join(format_breakdown(breakdowns)))
    if args.json:
        payload = {
            "settings": asdict(settings),
            "dt": DT,
            "gc": not args.no_gc,
            "environment": env,
            "results": [asdict(r) for r in results],
            "breakdown": [asdict(b) for b in breakdowns],
        }
        with open(args.json, "w") as f:
            json.dump(payload, f, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
