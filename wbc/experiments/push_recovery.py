"""Push recovery: a horizontal impulse on the pelvis of a standing Talos; the largest push it survives.

The controller is the balance stack ``talos_stand`` (both soles in 6D
contact, CoM and pelvis pose at level 0, rest posture in the joint space,
torque metric and limits) unless another factory is given; the plant is MuJoCo
at 1 kHz (:class:`~wbc.sim.MujocoPlant`, sole boxes on a floor at ``z = 0``).

**One run** (:func:`run_push`). The robot starts at rest in the flat standing
posture (:func:`standing_start`: ``q_rest``, soles on the floor). After
``settle`` seconds of standing, the impulse ``J d`` [N s] (``d`` a horizontal
unit vector) is applied at the origin of the pelvis frame ``base_link``,
spread as a constant force ``J d / push_time`` over ``push_time`` (10 ms by
default, :meth:`~wbc.sim.MujocoPlant.apply_impulse`). The loop then runs on for
``after`` seconds. Talos weighs 90.3 kg, so 1 N s gives the whole robot
about 11 mm/s.

**Survived** means all of the following, at every tick of the run
(:data:`PELVIS_DROP`, :data:`FOOT_LIFT`, :data:`FOOT_SLIP`, :data:`REST_SPEED`):

1. the loop completed: the plant did not diverge (a non-finite state) and
   neither the controller nor the plant raised a :class:`~wbc.errors.WbcError`
   (:class:`~wbc.errors.InvalidState`, :class:`~wbc.sim.PlantDiverged`, ...);
2. the pelvis (origin of ``base_link``) is never more than 10 cm below its
   start height (a fall drops it by far more; a deep crouch that does not
   fall is also counted as not standing any more);
3. neither sole (the origin of each of the robot file's ``feet``, the
   centre of the sole) ever rises more than 5 mm above its start height
   (a lifted foot, or a foot tipped by 3 degrees about its toe or heel edge),
   nor moves more than 5 mm horizontally from its start (a slide); MuJoCo's
   contact itself sinks the soles by 0.08 mm and lets them creep by 0.01 mm/s;
4. at the end, the CoM's horizontal speed is below 5 cm/s (the robot has come
   to rest, it is not still on its way down).

Fallback ticks (:attr:`~wbc.TickStatus.FALLBACK`) are counted
(:attr:`PushRun.fallback_ticks`) but do not by themselves fail a run: the
verdict is physical. A run stops at the first tick that violates 1-3 (the
verdict cannot change after it; ``stop_early=False`` runs on to the end).

**The search** (:func:`largest_survived_push`). Starting from ``first``
(4 N s), the impulse is doubled until a run fails (the bracket), then the
bracket is bisected until it is narrower than ``tolerance`` (1 N s). This
assumes that survival is monotone in the impulse (a larger push never
survives where a smaller one fails); the runs are all kept, so a
non-monotone outcome can be seen in :attr:`PushSearch.runs`.

:func:`format_table` prints the result; :func:`plot_search` draws the CoM
and pelvis horizontal displacement against time for the largest survived and
the smallest failed push. ``wbc experiment push`` is the command line
(:func:`add_arguments`, :func:`main`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.controller import Controller, TickStatus
from wbc.errors import ConfigurationError, UnknownChoiceError, WbcError, check_number
from wbc.experiments.balance import feet, standing_start
from wbc.robot import Robot
from wbc.sim import Event, Reason, RunFailure, Tick, run_closed_loop

Array = npt.NDArray[np.float64]
ControllerFactory = Callable[[], Controller]
Runner = Callable[[float], "PushRun"]

STACK = "talos_stand"
"""the shipped stack :func:`default_controller` loads"""
BASE = "base_link"
"""the frame the push acts on (Talos' pelvis)"""

PELVIS_DROP = 0.10
"""[m] largest drop of the pelvis below its start height that still counts as standing"""
FOOT_LIFT = 0.005
"""[m] largest rise of a sole's origin above its start height"""
FOOT_SLIP = 0.005
"""[m] largest horizontal displacement of a sole's origin from its start"""
REST_SPEED = 0.05
"""[m/s] largest horizontal CoM speed at the end of a run"""

DIRECTIONS: dict[str, tuple[float, float, float]] = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0)}
"""named push directions: ``x`` forward (the robot's front), ``y`` lateral (towards its left)"""
CLI_DIRECTIONS = ("x", "y", "both")

QUICK = {"after": 1.0, "tolerance": 4.0}
"""what ``--quick`` changes: 1 s after the push (instead of 2.5 s), a 4 N s bracket (instead of 1 N s)"""


def default_controller() -> Controller:
    """A fresh controller of the shipped stack :data:`STACK`."""
    from wbc.config import load_stack

    return load_stack(STACK)


def push_direction(direction: str | float | npt.ArrayLike) -> Array:
    """The horizontal unit vector of ``direction``: a name of :data:`DIRECTIONS`, an angle [rad] from
    ``+x`` towards ``+y``, or a 2- or 3-vector with ``z = 0`` (normalised)."""
    if isinstance(direction, str):
        if direction not in DIRECTIONS:
            raise UnknownChoiceError("push direction", direction, DIRECTIONS)
        return np.array(DIRECTIONS[direction])
    arr = np.atleast_1d(np.asarray(direction, dtype=float))
    if arr.shape == (1,):
        if not math.isfinite(arr[0]):
            raise ConfigurationError(f"a push direction angle must be finite [rad], got {direction!r}")
        return np.array([math.cos(arr[0]), math.sin(arr[0]), 0.0])
    if arr.shape == (2,):
        arr = np.append(arr, 0.0)
    norm = float(np.linalg.norm(arr[:2])) if arr.shape == (3,) and np.all(np.isfinite(arr)) else 0.0
    if arr.shape != (3,) or not norm > 0 or arr[2] != 0:
        raise ConfigurationError(f"a push direction must be 'x', 'y', an angle [rad] or a horizontal vector "
                                 f"(x, y[, 0]) that is not zero, got {direction!r}")
    return arr / norm


@dataclass
class PushRun:
    """One push and what followed (see the module docstring for the criteria).

    Displacements are from the start state, in metres: ``peak_com`` and
    ``peak_pelvis`` horizontal, ``pelvis_drop`` downwards, ``foot_lift`` the
    larger rise of a sole, ``foot_slip`` its larger horizontal displacement.
    ``t`` [s] (from the start of the run), ``com_xy`` and ``pelvis_xy``
    (shape ``(n, 2)``, [m], from the start) are one row per tick.
    """

    impulse: float
    """[N s]"""
    survived: bool
    direction: Array = field(default_factory=lambda: np.array(DIRECTIONS["x"]))
    reason: str = ""
    """why it did not survive (empty when it did)"""
    t_fail: float = math.nan
    """[s] the time of the first violated criterion"""
    peak_com: float = math.nan
    peak_pelvis: float = math.nan
    pelvis_drop: float = math.nan
    foot_lift: float = math.nan
    foot_slip: float = math.nan
    final_com_speed: float = math.nan
    """[m/s] horizontal CoM speed at the last tick"""
    ticks: int = 0
    status: dict[str, int] = field(default_factory=dict)
    """ticks per :class:`~wbc.TickStatus` value"""
    solve_median_us: float = math.nan
    solve_p99_us: float = math.nan
    wall_s: float = 0.0
    push_t: float = math.nan
    """[s] the time the push began"""
    t: Array = field(default_factory=lambda: np.zeros(0))
    com_xy: Array = field(default_factory=lambda: np.zeros((0, 2)))
    pelvis_xy: Array = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def fallback_ticks(self) -> int:
        return self.status.get(TickStatus.FALLBACK.value, 0)

    def summary(self) -> dict[str, Any]:
        """The scalars, for JSON (no time series)."""
        keys = ("impulse", "survived", "reason", "t_fail", "peak_com", "peak_pelvis", "pelvis_drop", "foot_lift",
                "foot_slip", "final_com_speed", "ticks", "status", "solve_median_us", "solve_p99_us", "wall_s")
        out = {k: getattr(self, k) for k in keys}
        out["direction"] = [float(v) for v in self.direction]
        out["fallback_ticks"] = self.fallback_ticks
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}

    def line(self) -> str:
        """One line for progress and logs."""
        verdict = "survived" if self.survived else f"failed ({self.reason})"
        return (f"{self.impulse:g} N s: {verdict}; peak CoM {1e3 * self.peak_com:.1f} mm, pelvis "
                f"{1e3 * self.peak_pelvis:.1f} mm, {self.fallback_ticks} fallback tick(s), "
                f"{self.ticks} ticks in {self.wall_s:.1f} s")


class _Watch:
    """The run's measurements after every step, on its own pinocchio data (the controller's is left alone), and
    the first violated criterion (its reason and time)."""

    def __init__(self, robot: Robot, q0: Array, n: int, dt: float) -> None:
        self.model = robot.model
        self.data = robot.model.createData()
        self.base = robot.frame_id(BASE)
        self.feet = [robot.frame_id(f) for f in feet(robot)]
        self.com0, self.base0, self.feet0 = self.measure(q0)
        self.dt = dt
        self.t, self.com_xy, self.pelvis_xy = np.full(n, math.nan), np.full((n, 2), math.nan), np.full((n, 2), math.nan)
        self.peaks = np.zeros(5)  # com, pelvis, drop, lift, slip
        self.com_prev = self.com0
        self.com_speed = math.nan
        self.reason, self.t_fail = "", math.nan

    def measure(self, q: Array) -> tuple[Array, Array, list[Array]]:
        pin.framesForwardKinematics(self.model, self.data, q)
        com = np.array(pin.centerOfMass(self.model, self.data, q, False))
        return com, self.data.oMf[self.base].translation.copy(), [self.data.oMf[f].translation.copy()
                                                                   for f in self.feet]

    def __call__(self, tick: Tick) -> None:
        k = tick.k
        com, base, feet_now = self.measure(tick.q_next)
        self.t[k], self.com_xy[k], self.pelvis_xy[k] = tick.t + self.dt, (com - self.com0)[:2], (base - self.base0)[:2]
        self.com_speed = float(np.linalg.norm((com - self.com_prev)[:2])) / self.dt
        self.com_prev = com
        drop = float(self.base0[2] - base[2])
        lift = max(float(f[2] - f0[2]) for f, f0 in zip(feet_now, self.feet0, strict=True))
        slip = max(float(np.linalg.norm((f - f0)[:2])) for f, f0 in zip(feet_now, self.feet0, strict=True))
        self.peaks = np.maximum(self.peaks, np.array([np.linalg.norm(self.com_xy[k]), np.linalg.norm(self.pelvis_xy[k]),
                                                      drop, lift, slip]))
        if not self.reason:
            if drop > PELVIS_DROP:
                self.reason = f"the pelvis dropped {100 * drop:.1f} cm"
            elif lift > FOOT_LIFT:
                self.reason = f"a sole lifted {1e3 * lift:.1f} mm"
            elif slip > FOOT_SLIP:
                self.reason = f"a sole slid {1e3 * slip:.1f} mm"
            if self.reason:
                self.t_fail = tick.t + self.dt

    def failed(self, tick: Tick) -> str | None:
        """The stop predicate: the first violated criterion."""
        return self.reason or None


def run_push(
    ctrl_factory: ControllerFactory | None = None,
    impulse: float = 2.0,
    direction: str | float | npt.ArrayLike = "x",
    settle: float = 0.5,
    after: float = 2.5,
    dt: float = 1e-3,
    push_time: float = 0.01,
    stop_early: bool = True,
) -> PushRun:
    """Stand ``settle`` s, push the pelvis by ``impulse`` [N s] along ``direction``, run ``after`` s more.

    ``ctrl_factory`` makes a fresh controller (default :func:`default_controller`);
    ``direction`` is read by :func:`push_direction`; ``push_time`` [s] is how long
    the impulse is spread over. Returns a :class:`PushRun`; never raises for a
    run that falls or diverges (that is ``survived = False`` with a ``reason``).
    Bad arguments raise :class:`~wbc.errors.ConfigurationError`.
    """
    from wbc.sim.mujoco_plant import MujocoPlant

    impulse = check_number("impulse", impulse, allow_zero=True)
    settle, after = check_number("settle", settle, allow_zero=True), check_number("after", after)
    dt, push_time = check_number("dt", dt), check_number("push_time", push_time)
    unit = push_direction(direction)
    ctrl = (ctrl_factory or default_controller)()
    robot = ctrl.robot
    q = standing_start(robot)
    plant = MujocoPlant(robot, dt=dt)
    push_tick = round(settle / dt)
    n = push_tick + max(1, round(after / dt))
    watch = _Watch(robot, q, n, dt)
    run = PushRun(impulse, False, unit, push_t=push_tick * dt)
    events = [Event(push_tick * dt, lambda *_: plant.apply_impulse(BASE, impulse * unit, push_time), "push")] \
        if impulse > 0 else []
    start = time.perf_counter()
    record = None
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            record = run_closed_loop(ctrl, plant, n * dt, q, events=events, observers=[watch],
                                     stop=[watch.failed] if stop_early else [], fall_drop=None)
        except RunFailure as exc:
            record = exc.record
            if not watch.reason:
                watch.reason, watch.t_fail = ("the plant diverged (non-finite state)" if exc.reason is Reason.DIVERGED
                                              else str(exc)), exc.t
        except WbcError as exc:  # the controller or the plant refused to go on
            watch.reason, watch.t_fail = f"{type(exc).__name__}: {exc}", math.nan
    run.wall_s = time.perf_counter() - start
    run.reason, run.t_fail = watch.reason, watch.t_fail
    if record is not None:
        run.ticks = len(record)
        run.status = record.status_counts()
        measured = record.tick_us[np.isfinite(record.tick_us)]
        if measured.size:
            run.solve_median_us, run.solve_p99_us = float(np.median(measured)), float(np.percentile(measured, 99))
    if not run.reason and watch.com_speed > REST_SPEED:
        run.reason, run.t_fail = f"the CoM still moves at {100 * watch.com_speed:.1f} cm/s at the end", n * dt
    run.survived = not run.reason
    run.peak_com, run.peak_pelvis, run.pelvis_drop, run.foot_lift, run.foot_slip = (float(p) for p in watch.peaks)
    run.final_com_speed = watch.com_speed
    kept = np.isfinite(watch.t)
    run.t, run.com_xy, run.pelvis_xy = watch.t[kept], watch.com_xy[kept], watch.pelvis_xy[kept]
    return run


# -- the search ----------------------------------------------------------------------------------------------------
@dataclass
class PushSearch:
    """The result of :func:`largest_survived_push` along one direction (impulses in N s).

    ``largest`` is the largest survived impulse (``lo`` if none survived);
    ``smallest_failed`` the smallest failed one (``None`` if every run up to
    ``max_impulse`` survived); the true threshold lies between them.
    ``runs`` holds every run, in the order they were made.
    """

    direction: str
    largest: float
    smallest_failed: float | None
    tolerance: float
    runs: list[PushRun] = field(default_factory=list)
    wall_s: float = 0.0

    def run_at(self, impulse: float | None) -> PushRun | None:
        """The run made with ``impulse`` (``None`` if there is none)."""
        return next((r for r in self.runs if impulse is not None and r.impulse == impulse), None)

    def summary(self) -> dict[str, Any]:
        return {"direction": self.direction, "largest_survived_Ns": self.largest,
                "smallest_failed_Ns": self.smallest_failed, "tolerance_Ns": self.tolerance, "wall_s": self.wall_s,
                "runs": [r.summary() for r in self.runs]}


def largest_survived_push(
    ctrl_factory: ControllerFactory | None = None,
    direction: str | float | npt.ArrayLike = "x",
    lo: float = 0.0,
    hi: float | None = None,
    tolerance: float = 1.0,
    first: float = 4.0,
    max_impulse: float = 512.0,
    runner: Runner | None = None,
    progress: bool = True,
    **run_options: Any,
) -> PushSearch:
    """The largest impulse [N s] along ``direction`` that the robot survives, to within ``tolerance``.

    ``lo`` is taken as survived without a run (0: no push). Without ``hi``,
    the bracket is found by doubling from ``first`` (``max(first, 2 lo)``)
    until a run fails or the impulse would exceed ``max_impulse``; with
    ``hi``, that impulse is run first (and doubled from if it survives).
    Then bisection until ``hi - lo <= tolerance``. ``runner(impulse) -> PushRun``
    replaces :func:`run_push` (with ``ctrl_factory``, ``direction`` and
    ``run_options``: ``settle``, ``after``, ``dt``, ``push_time``). One line per
    run on stderr unless ``progress`` is false.
    """
    lo = check_number("lo", lo, allow_zero=True)
    tolerance = check_number("tolerance", tolerance)
    first, max_impulse = check_number("first", first), check_number("max_impulse", max_impulse)
    if hi is not None and not check_number("hi", hi) > lo:
        raise ConfigurationError(f"hi must be > lo, got lo = {lo:g}, hi = {hi!r}")
    label = direction if isinstance(direction, str) else "(" + ", ".join(
        f"{v:.3g}" for v in push_direction(direction)) + ")"
    if runner is None:
        unit = push_direction(direction)

        def runner(impulse: float) -> PushRun:
            return run_push(ctrl_factory, impulse, unit, **run_options)

    search = PushSearch(label, lo, None, tolerance)
    start = time.perf_counter()

    def attempt(impulse: float) -> bool:
        run = runner(impulse)
        search.runs.append(run)
        if progress:
            print(f"wbc experiment push: {label} [{len(search.runs)}] {run.line()}", file=sys.stderr, flush=True)
        return run.survived

    bracket = hi if hi is not None else max(first, 2 * lo)
    failed: float | None = None
    while bracket <= max_impulse:
        if attempt(bracket):
            lo, bracket = bracket, 2 * bracket
        else:
            failed = bracket
            break
    if failed is not None:
        while failed - lo > tolerance:
            mid = 0.5 * (lo + failed)
            if attempt(mid):
                lo = mid
            else:
                failed = mid
    search.largest, search.smallest_failed = lo, failed
    search.wall_s = time.perf_counter() - start
    return search


# -- outputs -------------------------------------------------------------------------------------------------------
def format_table(searches: Sequence[PushSearch]) -> str:
    """A markdown table: per direction, the largest survived and smallest failed impulse and the runs."""
    lines = ["| direction | largest survived [N s] | smallest failed [N s] | peak CoM at largest [mm] | "
             "why the smallest failed | runs | wall [s] |",
             "|---|---:|---:|---:|---|---:|---:|"]
    for s in searches:
        best, worst = s.run_at(s.largest), s.run_at(s.smallest_failed)
        peak = f"{1e3 * best.peak_com:.1f}" if best is not None else "-"
        failed = "-" if s.smallest_failed is None else f"{s.smallest_failed:g}"
        why = "-" if worst is None else f"{worst.reason} at t = {worst.t_fail:.3f} s"
        if worst is not None and worst.fallback_ticks:
            why += f" ({worst.fallback_ticks} fallback ticks)"
        lines.append(f"| {s.direction} | {s.largest:g} | {failed} | {peak} | {why} | {len(s.runs)} | "
                     f"{s.wall_s:.0f} |")
    return "\n".join(lines)


def plot_search(search: PushSearch, path: Path) -> Path:
    """A PNG of the horizontal CoM and pelvis displacement [mm] against time, for the largest survived
    (solid) and the smallest failed (dashed, ending at the failure) push; returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for run, style, what in ((search.run_at(search.largest), "-", "survived"),
                             (search.run_at(search.smallest_failed), "--", "failed")):
        if run is None or run.t.size == 0:
            continue
        for xy, colour, name in ((run.com_xy, "tab:blue", "CoM"), (run.pelvis_xy, "tab:orange", "pelvis")):
            ax.plot(run.t, 1e3 * np.linalg.norm(xy, axis=1), style, color=colour,
                    label=f"{name}, {run.impulse:g} N s ({what})")
        if not run.survived and math.isfinite(run.t_fail):
            ax.axvline(run.t_fail, color="tab:red", linestyle=":", linewidth=1)
        ax.axvline(run.push_t, color="grey", linestyle=":", linewidth=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("horizontal displacement from the start [mm]")
    ax.set_title(f"push on {BASE} along {search.direction}: largest survived {search.largest:g} N s")
    if ax.lines:  # (no time series: runs made by an injected runner)
        ax.legend(loc="upper right", fontsize="small")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# -- command line --------------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``wbc experiment push``."""
    parser.add_argument("--direction", choices=CLI_DIRECTIONS, default="both",
                        help="x (forward), y (lateral, to the left) or both (default)")
    parser.add_argument("--duration", type=float, default=2.5,
                        help="simulated time after the push [s] (default 2.5)")
    parser.add_argument("--settle", type=float, default=0.5, help="standing time before the push [s] (default 0.5)")
    parser.add_argument("--push-time", type=float, default=0.01,
                        help="the impulse is spread over this time [s] (default 0.01)")
    parser.add_argument("--tolerance", type=float, default=1.0, help="bisection tolerance [N s] (default 1)")
    parser.add_argument("--out", type=Path, default=Path("push"), help="output directory (default ./push)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK['after']:g} s after the push, {QUICK['tolerance']:g} N s tolerance")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def main(argv: list[str]) -> int:
    """Run ``wbc experiment push ARGS``: 0 done, 1 not even the smallest push was survived (the stack does not
    stand); bad options exit 2 (argparse) or raise :class:`~wbc.errors.ConfigurationError` (exit 2)."""
    parser = argparse.ArgumentParser(prog="wbc experiment push", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    after = check_number("--duration", args.duration)
    tolerance = check_number("--tolerance", args.tolerance)
    settle = check_number("--settle", args.settle, allow_zero=True)
    push_time = check_number("--push-time", args.push_time)
    if args.quick:
        after, tolerance = QUICK["after"], QUICK["tolerance"]
    directions = ("x", "y") if args.direction == "both" else (args.direction,)
    searches = [largest_survived_push(direction=d, tolerance=tolerance, progress=not args.quiet, settle=settle,
                                      after=after, push_time=push_time) for d in directions]
    figures = [plot_search(s, args.out / f"push_{s.direction}.png") for s in searches]
    if args.json:
        print(json.dumps({"searches": [s.summary() for s in searches], "figures": [str(f) for f in figures]},
                         indent=2, default=float))
    else:
        print(format_table(searches))
        print("wrote: " + ", ".join(str(f) for f in figures))
    if all(s.largest == 0 for s in searches):
        print("wbc experiment push: failed: no push was survived", file=sys.stderr)
        return 1
    return 0
