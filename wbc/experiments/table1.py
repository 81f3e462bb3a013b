"""Table 1 of the paper (Sect. 4): one figure-eight, three metrics, two speeds, an imperfect model.

The end effector of a 7-DOF arm (``talos_arm`` by default: 3 shoulder, 1
elbow, 3 wrist joints, like the paper's Sarcos Master Arm) tracks a planar
figure-eight (:class:`~wbc.trajectories.FigureEight`, centred at the
end-effector position at ``robot.q_rest``, in the ``yz`` plane) at a slow and a
fast pace (8 s and 4 s per cycle). Every controller gets the same gains:

- the task :class:`~wbc.tasks.FramePosition` with ``kp`` (default 400 1/s^2)
  and ``kd = 2 sqrt(kp)`` (critically damped, 40 1/s);
- the joint space ``u1 = u0 + C + G`` with ``u0 = M (Kp0 (q_rest - q) - Kd0 qd)``,
  :class:`~wbc.tasks.RestPosture` with ``Kp0 = 10``, ``Kd0 = 6`` and ``compensate=True``.

The three laws differ only in the metric: ``N = M^-2`` (eq. 29, resolved
acceleration), ``N = M^-1`` (eq. 30, Khatib) and ``N = I`` (eq. 31). A fourth
row is the kinematic baseline of :mod:`wbc.experiments.mink_baseline` (mink
differential IK, then joint-space inverse dynamics, eq. 18, with the same
``kp``, ``kd`` per joint).

**The imperfect model.** The controllers use the nominal robot; the plant
(``pinocchio`` ABA or ``mujoco``) has every body's mass and rotational inertia
scaled by a factor drawn uniformly in ``[1 - e, 1 + e]`` (``model_error`` ``e``,
default 0.2, seed 0; see :func:`wbc.sim.perturbed_model`) and viscous joint
friction ``-f qd`` that no controller knows of (``friction`` ``f``, default
0.5 N m s/rad on every joint). A second section repeats every run with a
perfect model (``e = 0``, ``f = 0``): all laws must then track to near zero.

**Armature.** ``armature`` (default 0.1 kg m^2) is set on every joint of the
model, for the controllers and the plant alike: it is part of the robot, not of
the model error. 0.1 kg m^2 is the reflected rotor inertia that Talos' SRDF
gives (``rotor_params``: rotor inertia 1e-5 kg m^2, gear ratio 100), which
:func:`wbc.load_robot` does not load. Without it (``armature=0``, the bare
URDF) the arm's joint-space inertia spans three decades (eigenvalues 0.004 to
1.5 kg m^2 at ``q_rest``) and the ``N = I`` law diverges within a second, with
the oracle as with the QP: it drives the task mostly with the light wrist.

**Start and RMS window.** Every run starts at ``q_rest`` with the joint
velocity ``J^+ xd_d(0)`` (the minimal-norm velocity that matches the path's
initial velocity), so no run starts with a velocity error. The table's RMS is
over cycles 2 .. n (the first cycle is the start-up transient and is reported
in its own columns); a run shorter than two cycles (``quick``) is reported over
its whole duration. The error is ``|x_d(t_k) - x(q_k)|`` at every tick.

:func:`run_table1` runs it and returns a :class:`Table1Result`;
:func:`write_outputs` writes ``table1.md``, ``table1.json`` and the figures
(:data:`FIGURES`: Figs. 3, 4 and 5 of the paper). ``wbc experiment table1``
is the command line (:func:`add_arguments`, :func:`main`).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.controller import Controller
from wbc.errors import ConfigurationError, FallbackWarning, UnknownChoiceError
from wbc.robot import Robot
from wbc.robots import load_robot
from wbc.tasks import FramePosition, RestPosture
from wbc.trajectories import PLANES, FigureEight, Trajectory

Array = npt.NDArray[np.float64]

METRICS: tuple[tuple[str, str], ...] = (
    ("M^-2", "N = M^-2 (eq. 29)"),
    ("M^-1", "N = M^-1 (eq. 30)"),
    ("I", "N = I (eq. 31)"),
)
"""the three laws of Table 1: metric name and label"""
MINK = "mink"
MINK_LABEL = "mink IK + inverse dynamics (eq. 18)"
LABELS = {**dict(METRICS), MINK: MINK_LABEL}
SHORT = {"M^-2": "M^-2", "M^-1": "M^-1", "I": "I", MINK: "mink"}
COLOURS = {"M^-2": "tab:blue", "M^-1": "tab:orange", "I": "tab:green", MINK: "tab:purple"}

PAPER_RMS = {"M^-2": (0.0122, 0.0130), "M^-1": (0.0126, 0.0136), "I": (0.0130, 0.0140)}
"""Table 1 of the paper (Sarcos Master Arm, hydraulic): slow (8 s) and fast (4 s) RMS error [m]"""

FIGURES = ("fig3_paths_slow.png", "fig4_paths_fast.png", "fig5_joints_fast.png")
"""the figures :func:`write_outputs` writes (imperfect model): Fig. 3, Fig. 4, Fig. 5 of the paper"""
REACH_TOLERANCE = 1e-4
"""[m] a kinematic RMS of the IK plan above this means the path is out of reach (0.1 x 0.1 m on talos_arm: 1e-7 m;
0.2 x 0.2 m: 0.11 m, and every controller diverges)"""
QUICK_DURATION = 1.0
"""seconds per run with ``quick``"""
PLANTS = ("pinocchio", "mujoco")


def _finite(name: str, value: object, what: str, ok: Callable[[float], bool]) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not math.isfinite(number) or not ok(number):
        raise ConfigurationError(f"{name} must be {what}, got {value!r}")
    return number


@dataclass(frozen=True)
class Table1Config:
    """Everything that defines a Table 1 experiment (units: m, s, rad, kg m^2, N m s/rad).

    ``duration`` (s per run) overrides ``cycles`` (per speed); ``kd`` defaults to
    ``2 sqrt(kp)``; ``frame`` to the robot's end effector. See the module docstring.
    """

    robot: str = "talos_arm"
    plant: str = "pinocchio"
    model_error: float = 0.2
    friction: float = 0.5
    seed: int = 0
    armature: float = 0.1
    width: float = 0.1
    height: float = 0.1
    plane: str = "yz"
    slow_period: float = 8.0
    fast_period: float = 4.0
    cycles: float = 2.0
    duration: float | None = None
    kp: float = 400.0
    kd: float | None = None
    rest_kp: float = 10.0
    rest_kd: float = 6.0
    solver: str = "proxsuite"
    dt: float = 1e-3
    frame: str | None = None
    mink: bool = True
    perfect: bool = True

    def validated(self) -> Table1Config:
        """This configuration with its numbers checked; raises :class:`~wbc.errors.ConfigurationError`."""
        positive = "a finite number > 0"
        for name in ("width", "height", "slow_period", "fast_period", "cycles", "kp", "dt"):
            _finite(name, getattr(self, name), positive, lambda v: v > 0)
        if self.duration is not None:
            _finite("duration", self.duration, "a finite number of seconds > 0", lambda v: v > 0)
        if self.kd is not None:
            _finite("kd", self.kd, "a finite number >= 0", lambda v: v >= 0)
        for name in ("rest_kp", "rest_kd", "friction", "armature"):
            _finite(name, getattr(self, name), "a finite number >= 0", lambda v: v >= 0)
        _finite("model_error", self.model_error, "a fraction in [0, 1)", lambda v: 0 <= v < 1)
        if self.plant not in PLANTS:
            raise UnknownChoiceError("plant", self.plant, PLANTS)
        if self.plane not in PLANES:
            raise UnknownChoiceError("plane", self.plane, PLANES)
        return self

    @property
    def periods(self) -> tuple[float, float]:
        return (float(self.slow_period), float(self.fast_period))

    @property
    def task_kd(self) -> float:
        return 2.0 * math.sqrt(self.kp) if self.kd is None else float(self.kd)

    def run_duration(self, period: float) -> float:
        """Simulated seconds of one run at ``period`` s per cycle."""
        return float(self.duration) if self.duration is not None else float(self.cycles) * period

    def window_start(self, period: float) -> float:
        """Start of the RMS window [s]: one period (skip the first cycle) if the run has two or more."""
        return period if self.run_duration(period) >= 2 * period - 1e-9 else 0.0

    @property
    def imperfect(self) -> bool:
        return self.model_error > 0 or self.friction > 0


def quick(config: Table1Config) -> Table1Config:
    """The short version of ``config`` (:data:`QUICK_DURATION` s per run) that tests use."""
    return dataclasses.replace(config, duration=QUICK_DURATION)


# -- building blocks -----------------------------------------------------------------------------------------------
def prepare_robot(config: Table1Config) -> Robot:
    """The robot of ``config`` with ``config.armature`` on every joint (a copy; the loaded robot is untouched)."""
    base = load_robot(config.robot)
    model = pin.Model(base.model)
    model.armature[base.n_unactuated :] = config.armature
    robot = Robot(model, name=base.name, q_rest=base.q_rest, info=base.info)
    end_effector(robot, config)
    return robot


def end_effector(robot: Robot, config: Table1Config) -> str:
    """The tracked frame: ``config.frame`` or the robot's end effector (checked against the robot)."""
    frame = config.frame or robot.info.end_effector
    if frame is None:
        raise ConfigurationError(f"robot {robot.name!r} names no end effector; give the frame to track")
    robot.frame_id(frame)
    return frame


def figure_eight(robot: Robot, frame: str, config: Table1Config, period: float) -> FigureEight:
    """The figure-eight of ``config`` at ``period`` s per cycle, centred at ``frame``'s position at ``q_rest``."""
    terms = robot.terms(robot.q_rest, np.zeros(robot.nv))
    center = np.array(terms.frame_placement(robot.frame_id(frame)).translation, dtype=float)
    return FigureEight(center, config.width, config.height, period, config.plane)


def initial_velocity(robot: Robot, frame: str, path: Trajectory) -> Array:
    """``J^+ xd_d(0)`` at ``q_rest``: the minimal-norm joint velocity matching the path's start."""
    terms = robot.terms(robot.q_rest, np.zeros(robot.nv))
    J = np.array(terms.frame_jacobian(robot.frame_id(frame))[:3])
    return np.asarray(np.linalg.pinv(J) @ path.sample(0.0).velocity, dtype=float)


def make_controller(robot: Robot, frame: str, metric: str, path: Trajectory, config: Table1Config) -> Controller:
    """One of the three laws: ``FramePosition`` on ``frame`` along ``path``, rest posture with ``C + G``."""
    ctrl = Controller(robot, metric=metric, solver=config.solver, rate=1.0 / config.dt)
    task = FramePosition(frame, kp=config.kp, kd=config.task_kd)
    task.set_target(path)
    ctrl.add_task(task, name="hand")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=config.rest_kp, kd=config.rest_kd), compensate=True)
    return ctrl


def make_experiment_plant(name: str, robot: Robot, dt: float, model_error: float, friction: float, seed: int) -> Any:
    """The plant ``name`` with the model error and friction.

    The MuJoCo plant of :mod:`wbc.sim.mujoco_plant` takes no ``model_error`` /
    ``friction`` options (yet): it is then built from the same perturbed model
    (:func:`wbc.sim.perturbed_model`, same seed, hence the same bodies as the
    pinocchio plant) and the friction is MuJoCo's joint damping
    (``dof_damping``; MuJoCo's Euler integrator treats it implicitly).
    """
    from wbc.sim import make_plant, perturbed_model

    if name != "mujoco":
        return make_plant(name, robot, dt, model_error=model_error, friction=friction, seed=seed)
    from wbc.sim.mujoco_plant import MujocoPlant

    if {"model_error", "friction", "seed"} <= set(inspect.signature(MujocoPlant).parameters):
        return make_plant(name, robot, dt, model_error=model_error, friction=friction, seed=seed)
    wrong = Robot(perturbed_model(robot.model, model_error, seed), name=robot.name, q_rest=robot.q_rest,
                  info=robot.info)
    plant: Any = make_plant("mujoco", wrong, dt)
    plant.mj_model.dof_damping[:] = friction
    return plant


# -- results -------------------------------------------------------------------------------------------------------
@dataclass
class Run:
    """One closed-loop run: controller ``key`` (a metric or ``"mink"``) at ``period`` s per cycle.

    Arrays have one row per tick: ``t (n,)``, ``q (n, nq)``, ``x`` and
    ``x_desired (n, 3)`` [m], ``error (n,)`` the norm of ``x_d - x`` [m],
    ``tick_us (n,)`` the controller's time per tick (for mink: IK step + control) [µs].
    ``diverged`` is a message if the plant blew up (the arrays then stop there).
    """

    key: str
    period: float
    window_start: float
    t: Array
    q: Array
    x: Array
    x_desired: Array
    error: Array
    tick_us: Array
    peak_torque_ratio: float
    status: dict[str, int]
    wall_s: float
    diverged: str | None = None
    extra: dict[str, float] = field(default_factory=dict)

    def _rms(self, mask: npt.NDArray[np.bool_]) -> float:
        err = self.error[mask]
        if self.diverged is not None or err.size == 0:
            return math.nan
        return float(np.sqrt(np.mean(np.square(err))))

    @property
    def rms(self) -> float:
        """RMS task error over the window (cycles 2 .. n, or the whole run) [m]; NaN if diverged."""
        return self._rms(self.t >= self.window_start - 1e-9)

    @property
    def rms_first_cycle(self) -> float:
        """RMS over the first cycle (or the whole run if shorter) [m]."""
        return self._rms(self.t < self.period - 1e-9)

    @property
    def rms_all(self) -> float:
        return self._rms(np.ones(self.t.shape, dtype=bool))

    @property
    def max_error(self) -> float:
        return float(np.max(self.error)) if self.error.size and self.diverged is None else math.nan

    def to_dict(self) -> dict[str, Any]:
        return {
            "controller": self.key, "period_s": self.period, "ticks": int(self.t.size),
            "rms_window_start_s": self.window_start, "rms_m": self.rms, "rms_first_cycle_m": self.rms_first_cycle,
            "rms_whole_run_m": self.rms_all, "max_error_m": self.max_error,
            "tick_median_us": float(np.median(self.tick_us)) if self.tick_us.size else math.nan,
            "peak_torque_over_limit": self.peak_torque_ratio, "status": self.status, "wall_s": self.wall_s,
            "diverged": self.diverged, **self.extra,
        }


@dataclass
class Section:
    """All runs with one plant model: ``name`` is ``"imperfect"`` or ``"perfect"``."""

    name: str
    model_error: float
    friction: float
    runs: dict[tuple[str, float], Run] = field(default_factory=dict)

    @property
    def keys(self) -> list[str]:
        return list(dict.fromkeys(k for k, _ in self.runs))

    def joint_distance(self, a: str, b: str, period: float) -> float:
        """RMS over the window of ``|q_a(t) - q_b(t)|`` [rad] between two controllers' joint trajectories."""
        ra, rb = self.runs[(a, period)], self.runs[(b, period)]
        if ra.diverged or rb.diverged:
            return math.nan
        mask = ra.t >= ra.window_start - 1e-9
        return float(np.sqrt(np.mean(np.sum((ra.q[mask] - rb.q[mask]) ** 2, axis=1))))

    def pairs(self) -> list[tuple[str, str]]:
        keys = self.keys
        return [(keys[i], keys[j]) for i in range(len(keys)) for j in range(i + 1, len(keys))]


@dataclass
class Table1Result:
    """The experiment: its configuration, the sections (imperfect first), and a few facts for the report."""

    config: Table1Config
    robot: str
    frame: str
    joint_names: tuple[str, ...]
    center: Array
    sections: list[Section]
    ik_kinematic_rms: dict[float, float]
    wall_s: float

    @property
    def main(self) -> Section:
        """The section the figures show: the imperfect model (or the only one)."""
        return self.sections[0]

    @property
    def failed(self) -> list[str]:
        return [f"{s.name} {LABELS[r.key]} {r.period:g} s: {r.diverged}" for s in self.sections
                for r in s.runs.values() if r.diverged]


# -- running -------------------------------------------------------------------------------------------------------
class _Progress:
    """Progress lines on stderr: one every :attr:`every` seconds of wall time within a run, one at its end."""

    every = 2.0

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled = enabled
        self.total = total
        self.index = 0
        self.label = ""
        self.run_start = self.last = time.perf_counter()

    def begin(self, label: str) -> None:
        self.index += 1
        self.label = label
        self.run_start = self.last = time.perf_counter()

    def line(self, text: str) -> None:
        if self.enabled:
            print(f"wbc experiment table1: [{self.index}/{self.total}] {self.label}: {text}", file=sys.stderr,
                  flush=True)

    def __call__(self, k: int, n: int) -> None:
        now = time.perf_counter()
        if now - self.last >= self.every and k < n:
            self.last = now
            self.line(f"{100 * k // n}% ({k}/{n} steps, {now - self.run_start:.1f} s)")


def _end_effector_path(robot: Robot, frame: str, q: Array) -> Array:
    model = robot.model
    data = model.createData()
    fid = robot.frame_id(frame)
    out = np.empty((q.shape[0], 3))
    for k, qk in enumerate(q):
        pin.forwardKinematics(model, data, qk)
        out[k] = pin.updateFramePlacement(model, data, fid).translation
    return out


def _run(
    controller: Controller, plant: Any, robot: Robot, frame: str, key: str, path: Trajectory, period: float,
    config: Table1Config, progress: _Progress, extra_us: Array | None = None,
) -> Run:
    from wbc.sim import PlantDiverged, run_closed_loop

    qd0 = initial_velocity(robot, frame, path)
    start = time.perf_counter()
    diverged = None
    with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):  # quiet while a run blows up
        warnings.simplefilter("ignore", FallbackWarning)
        try:
            record = run_closed_loop(controller, plant, config.run_duration(period), robot.q_rest, qd0,
                                     progress=progress)
        except PlantDiverged as exc:
            record, diverged = exc.record, f"diverged at t = {exc.record.t[-1] if len(exc.record) else 0.0:.3f} s"
    wall = time.perf_counter() - start
    x = _end_effector_path(robot, frame, record.q)
    desired = np.array([path.sample(float(t)).position for t in record.t]).reshape(-1, 3)
    tick_us = np.array(record.solve_us, dtype=float)
    extra: dict[str, float] = {}
    if extra_us is not None:
        extra = {"ik_median_us": float(np.median(extra_us)), "control_median_us": float(np.median(tick_us))}
        tick_us = tick_us + extra_us[: tick_us.size]
    u = np.asarray(record.u)
    limit = robot.effort_limit
    ok = np.isfinite(limit) & (limit > 0)
    peak = float(np.max(np.abs(u[:, ok]) / limit[ok])) if u.size and ok.any() else math.nan
    run = Run(key=key, period=period, window_start=config.window_start(period), t=np.asarray(record.t), q=record.q,
              x=x, x_desired=desired, error=np.linalg.norm(desired - x, axis=1), tick_us=tick_us,
              peak_torque_ratio=peak, status=record.status_counts(), wall_s=wall, diverged=diverged, extra=extra)
    progress.line(diverged or f"RMS {run.rms:.3g} m (first cycle {run.rms_first_cycle:.3g} m), "
                  f"median tick {np.median(tick_us):.0f} µs, {wall:.1f} s")
    return run


def run_table1(config: Table1Config, progress: bool = True) -> Table1Result:
    """Run every controller at both speeds on the imperfect plant, then on the perfect one (if
    ``config.perfect`` and the model is imperfect). Progress goes to stderr when ``progress``."""
    from wbc.experiments.mink_baseline import IKReference, ik_reference, inverse_dynamics_controller

    config = config.validated()
    started = time.perf_counter()
    robot = prepare_robot(config)
    frame = end_effector(robot, config)
    models = [("imperfect" if config.imperfect else "perfect", config.model_error, config.friction)]
    if config.perfect and config.imperfect:
        models.append(("perfect", 0.0, 0.0))
    keys = [m for m, _ in METRICS] + ([MINK] if config.mink else [])
    report = _Progress(progress, len(models) * len(keys) * len(config.periods) + (2 if config.mink else 0))
    paths = {p: figure_eight(robot, frame, config, p) for p in config.periods}
    make_controller(robot, frame, METRICS[0][0], paths[config.slow_period], config)  # a bad solver fails here, early
    references: dict[float, IKReference] = {}
    if config.mink:
        for period in config.periods:
            report.begin(f"mink IK plan, {period:g} s per cycle")
            references[period] = ik_reference(robot, frame, paths[period], config.run_duration(period), config.dt,
                                               progress=report)
            ref = references[period]
            report.line(f"kinematic RMS {ref.kinematic_rms:.3g} m, median IK step {np.median(ref.step_us):.0f} µs")
    sections = []
    for name, error, friction in models:
        section = Section(name, error, friction)
        for period in config.periods:
            for key in keys:
                report.begin(f"{name} model, {LABELS[key]}, {period:g} s per cycle")
                plant = make_experiment_plant(config.plant, robot, config.dt, error, friction, config.seed)
                if key == MINK:
                    ref = references[period]
                    ctrl = inverse_dynamics_controller(robot, ref.trajectory(), config.kp, config.task_kd,
                                                       config.solver, 1.0 / config.dt)
                    run = _run(ctrl, plant, robot, frame, key, paths[period], period, config, report, ref.step_us)
                    run.extra["ik_kinematic_rms_m"] = ref.kinematic_rms
                else:
                    ctrl = make_controller(robot, frame, key, paths[period], config)
                    run = _run(ctrl, plant, robot, frame, key, paths[period], period, config, report)
                section.runs[(key, period)] = run
        sections.append(section)
    center = paths[config.slow_period].center.copy()
    return Table1Result(config, robot.name, frame, robot.joint_names, center, sections,
                        {p: r.kinematic_rms for p, r in references.items()}, time.perf_counter() - started)


# -- reporting -----------------------------------------------------------------------------------------------------
def _num(value: float) -> str:
    if not math.isfinite(value):
        return "diverged" if math.isnan(value) else str(value)
    return f"{value:.3g}" if abs(value) >= 1e-3 else f"{value:.2e}"


def _ordering(section: Section, period: float) -> str:
    rms = {k: section.runs[(k, period)].rms for k, _ in METRICS if (k, period) in section.runs}
    finite = {k: v for k, v in rms.items() if math.isfinite(v)}
    order = sorted(finite, key=finite.__getitem__)
    text = " < ".join(f"{SHORT[k]}" for k in order)
    missing = [SHORT[k] for k in rms if k not in finite]
    if missing:
        text += f" ({', '.join(missing)} diverged)"
    verdict = "the paper's ordering" if order == ["M^-2", "M^-1", "I"] else "not the paper's M^-2 < M^-1 < I"
    return f"{text}: {verdict}"


def _window_text(config: Table1Config) -> str:
    slow, fast = config.periods
    if config.window_start(slow) > 0 and config.window_start(fast) > 0:
        return ("RMS over cycles 2 and later of each run (the first cycle, the start-up transient, is in its own "
                "columns)")
    return ("RMS over the whole run (a run shorter than two cycles: no transient skipped; the first-cycle columns "
            "then hold the same numbers)")


def format_markdown(result: Table1Result) -> str:
    """``table1.md``: the setup, then per section the RMS table, the ordering and the joint-space distances."""
    c = result.config
    slow, fast = c.periods
    x, y, z = result.center
    lines = [
        f"# Table 1: figure-eight tracking with three metrics ({result.robot}, {c.plant} plant)",
        "",
        f"- path: `FigureEight` {c.width:g} m wide x {c.height:g} m high in the {c.plane} plane, centred at the "
        f"end-effector position at q_rest ({x:.4f}, {y:.4f}, {z:.4f}) m; frame `{result.frame}`",
        f"- speeds: {slow:g} s (slow) and {fast:g} s (fast) per cycle, "
        + (f"{c.duration:g} s per run" if c.duration is not None else f"{c.cycles:g} cycles per run")
        + f", control and plant at {1 / c.dt:g} Hz, solver `{c.solver}`",
        f"- gains, the same for every law: FramePosition kp {c.kp:g} 1/s², kd {c.task_kd:g} 1/s; "
        f"RestPosture(q_rest, kp {c.rest_kp:g}, kd {c.rest_kd:g}) with C + G compensation (u1 = u0 + C + G); "
        f"mink baseline: JointTrajectory kp {c.kp:g}, kd {c.task_kd:g} on every joint",
        f"- armature {c.armature:g} kg m² on every joint, controller and plant alike (Talos' SRDF gives 0.1: rotor "
        "inertia 1e-5 kg m² x gear ratio 100²; 0 is the bare URDF)",
        f"- start at q_rest with qd = J^+ xd_d(0); {_window_text(c)}",
        "- the error is |x_d(t) - x(q)| [m] at every tick; tick = the controller's solve time (for mink: IK step "
        "+ control); no torque limits",
        "",
    ]
    for section in result.sections:
        title = ("Imperfect model" if section.name == "imperfect" else "Perfect model")
        lines += [f"## {title}: model_error {section.model_error:g}"
                  + (f" (seed {c.seed})" if section.model_error else "")
                  + f", viscous friction {section.friction:g} N m s/rad", ""]
        lines += ["| Controller | Slow RMS error [m] | Fast RMS error [m] | Slow, 1st cycle [m] | Fast, 1st cycle [m] "
                  "| Median tick [µs] | Paper slow / fast [m] |",
                  "|---|---|---|---|---|---|---|"]
        for key in section.keys:
            rs, rf = section.runs[(key, slow)], section.runs[(key, fast)]
            ticks = np.concatenate([rs.tick_us, rf.tick_us])
            tick = f"{np.median(ticks):.0f}"
            if key == MINK:
                ik = np.median([rs.extra.get("ik_median_us", math.nan), rf.extra.get("ik_median_us", math.nan)])
                tick += f" (IK {ik:.0f})"
            paper = PAPER_RMS.get(key)
            paper_text = f"{paper[0]:.4f} / {paper[1]:.4f}" if paper else "-"
            cells = [_num(rs.rms) if not rs.diverged else rs.diverged, _num(rf.rms) if not rf.diverged else rf.diverged,
                     _num(rs.rms_first_cycle), _num(rf.rms_first_cycle)]
            lines.append(f"| {LABELS[key]} | " + " | ".join(cells) + f" | {tick} | {paper_text} |")
        lines += ["", f"Ordering, slow: {_ordering(section, slow)}.  ",
                  f"Ordering, fast: {_ordering(section, fast)}.", ""]
        if section.name == "perfect":
            lines += ["With a perfect model what is left is the discretisation (the command is held over each "
                      "1/rate s tick), so the ordering here says nothing about the metrics.", ""]
        if MINK in section.keys and result.ik_kinematic_rms:
            ik = ", ".join(f"{_num(v)} m at {p:g} s" for p, v in result.ik_kinematic_rms.items())
            lines += [f"The mink plan itself (kinematics only) follows the path with RMS {ik}."]
            if max(result.ik_kinematic_rms.values()) > REACH_TOLERANCE:
                lines += [f"That is more than {REACH_TOLERANCE:g} m: the path leaves the arm's reach; choose a "
                          "smaller --width / --height."]
            lines.append("")
        peaks = {LABELS[r.key]: r.peak_torque_ratio for r in section.runs.values()
                 if r.diverged is None and math.isfinite(r.peak_torque_ratio)}
        if peaks:
            worst = max(peaks, key=peaks.__getitem__)
            lines += [f"Largest |u| / effort limit of the runs that did not diverge: {_num(peaks[worst])} ({worst}).",
                      ""]
        lines += ["Joint-space RMS distance between the joint trajectories [rad] (same window):", "",
                  "| Pair | Slow | Fast |", "|---|---|---|"]
        for a, b in section.pairs():
            lines.append(f"| {SHORT[a]} vs {SHORT[b]} | {_num(section.joint_distance(a, b, slow))} | "
                         f"{_num(section.joint_distance(a, b, fast))} |")
        lines.append("")
    lines += [f"Wall time of the whole table: {result.wall_s:.1f} s.", ""]
    return "\n".join(lines)


def to_json(result: Table1Result) -> dict[str, Any]:
    """``table1.json``: the configuration and every run's numbers (NaN written as null)."""
    c = result.config
    slow, fast = c.periods

    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        if isinstance(value, np.generic):
            return clean(value.item())
        return value

    sections = {}
    for s in result.sections:
        sections[s.name] = {
            "model_error": s.model_error, "friction": s.friction,
            "rms_m": {k: {"slow": s.runs[(k, slow)].rms, "fast": s.runs[(k, fast)].rms} for k in s.keys},
            "ordering": {"slow": _ordering(s, slow), "fast": _ordering(s, fast)},
            "joint_distance_rad": {f"{a} vs {b}": {"slow": s.joint_distance(a, b, slow),
                                                   "fast": s.joint_distance(a, b, fast)} for a, b in s.pairs()},
            "runs": [r.to_dict() for r in s.runs.values()],
        }
    data = {
        "robot": result.robot, "frame": result.frame, "center_m": result.center.tolist(),
        "config": dataclasses.asdict(c), "rms_window": _window_text(c),
        "paper_rms_m": {k: {"slow": v[0], "fast": v[1]} for k, v in PAPER_RMS.items()},
        "ik_kinematic_rms_m": {f"{p:g}": v for p, v in result.ik_kinematic_rms.items()},
        "sections": sections, "wall_s": result.wall_s, "failed": result.failed,
    }
    cleaned: dict[str, Any] = clean(data)
    return cleaned


def _plot_paths(result: Table1Result, period: float, path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    section = result.main
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j, xlabel) in zip(axes, ((0, 2, "x [m]"), (1, 2, "y [m]")), strict=True):
        first = section.runs[(section.keys[0], period)]
        for key in section.keys:
            run = section.runs[(key, period)]
            ax.plot(run.x[:, i], run.x[:, j], color=COLOURS[key], lw=1.2, label=LABELS[key])
        ax.plot(first.x_desired[:, i], first.x_desired[:, j], color="black", lw=0.6, label="desired")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("z [m]")
        ax.grid(True, lw=0.3)
    axes[0].set_title("x-z plane (x axis stretched: the offset from the plane)")
    axes[1].set_title("y-z plane")
    axes[1].set_aspect("equal", adjustable="datalim")
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small", frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_joints(result: Table1Result, period: float, path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    section = result.main
    joints = min(4, len(result.joint_names))
    fig, axes = plt.subplots(joints, 1, figsize=(9, 2.2 * joints + 0.8), sharex=True, squeeze=False)
    for row in range(joints):
        ax = axes[row, 0]
        for key in section.keys:
            run = section.runs[(key, period)]
            ax.plot(run.t, run.q[:, row], color=COLOURS[key], lw=1.0, label=LABELS[key])
        ax.set_ylabel(f"{result.joint_names[row]}\n[rad]", fontsize="small")
        ax.grid(True, lw=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small", frameon=False)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.04, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(result: Table1Result, out: str | Path) -> list[Path]:
    """Write ``table1.md``, ``table1.json`` and :data:`FIGURES` into ``out`` (created); returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = out / "table1.md"
    md.write_text(format_markdown(result))
    js = out / "table1.json"
    js.write_text(json.dumps(to_json(result), indent=2, allow_nan=False) + "\n")
    c = result.config
    slow, fast = c.periods
    model = (f"model_error {result.main.model_error:g}, friction {result.main.friction:g} N m s/rad"
             if result.main.name == "imperfect" else "perfect model")
    where = f"{result.robot} on {c.plant}, {model}"
    figures = [out / name for name in FIGURES]
    _plot_paths(result, slow, figures[0], f"Fig. 3: end-point paths, {slow:g} s per cycle ({where})")
    _plot_paths(result, fast, figures[1], f"Fig. 4: end-point paths, {fast:g} s per cycle ({where})")
    _plot_joints(result, fast, figures[2], f"Fig. 5: the first four joints, {fast:g} s per cycle ({where})")
    return [md, js, *figures]


# -- command line --------------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``wbc experiment table1``."""
    d = Table1Config()
    parser.add_argument("--robot", default=d.robot, help=f"a shipped robot or a robot file (default {d.robot})")
    parser.add_argument("--plant", choices=PLANTS, default=d.plant, help="the simulator (default pinocchio)")
    parser.add_argument("--model-error", type=float, default=d.model_error,
                        help=f"the plant's mass and inertia error, a fraction in [0, 1) (default {d.model_error:g})")
    parser.add_argument("--friction", type=float, default=d.friction,
                        help=f"the plant's viscous joint friction [N m s/rad] (default {d.friction:g})")
    parser.add_argument("--seed", type=int, default=d.seed, help="seed of the model-error draw (default 0)")
    parser.add_argument("--armature", type=float, default=d.armature,
                        help=f"armature on every joint, controller and plant [kg m^2] (default {d.armature:g}, "
                        "Talos' SRDF rotor inertia x gear ratio^2; 0 = the bare URDF)")
    parser.add_argument("--width", type=float, default=d.width, help=f"figure-eight width [m] (default {d.width:g})")
    parser.add_argument("--height", type=float, default=d.height,
                        help=f"figure-eight height [m] (default {d.height:g})")
    parser.add_argument("--plane", default=d.plane, help=f"plane of the figure-eight (default {d.plane})")
    parser.add_argument("--periods", type=float, nargs=2, metavar=("SLOW", "FAST"),
                        default=[d.slow_period, d.fast_period], help="seconds per cycle (default 8 4)")
    parser.add_argument("--cycles", type=float, default=d.cycles, help="cycles per run (default 2)")
    parser.add_argument("--duration", type=float, help="seconds per run (overrides --cycles)")
    parser.add_argument("--kp", type=float, default=d.kp, help=f"task stiffness [1/s^2] (default {d.kp:g})")
    parser.add_argument("--kd", type=float, help="task damping [1/s] (default 2 sqrt(kp))")
    parser.add_argument("--solver", default=d.solver, help=f"wbc solver (default {d.solver})")
    parser.add_argument("--out", type=Path, default=Path("table1"), help="output directory (default ./table1)")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_DURATION:g} s per run (a smoke test)")
    parser.add_argument("--no-mink", action="store_true", help="leave out the mink baseline")
    parser.add_argument("--no-perfect", action="store_true", help="leave out the perfect-model section")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def config_from_args(args: argparse.Namespace) -> Table1Config:
    config = Table1Config(
        robot=args.robot, plant=args.plant, model_error=args.model_error, friction=args.friction, seed=args.seed,
        armature=args.armature, width=args.width, height=args.height, plane=args.plane,
        slow_period=args.periods[0], fast_period=args.periods[1], cycles=args.cycles, duration=args.duration,
        kp=args.kp, kd=args.kd, solver=args.solver, mink=not args.no_mink, perfect=not args.no_perfect,
    )
    return (quick(config) if args.quick else config).validated()


def main(args: argparse.Namespace) -> int:
    """Run ``wbc experiment table1``: 0 done, 1 some run diverged (the files are still written)."""
    config = config_from_args(args)
    result = run_table1(config, progress=not args.quiet)
    files = write_outputs(result, args.out)
    print(format_markdown(result))
    print("wrote: " + ", ".join(str(f) for f in files))
    if result.failed:
        print("wbc experiment table1: failed: " + "; ".join(result.failed), file=sys.stderr)
        return 1
    return 0

