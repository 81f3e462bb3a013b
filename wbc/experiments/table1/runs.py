"""Table 1's runs: the robot, the three laws and the mink baseline, each in closed loop at both speeds."""

from __future__ import annotations

import inspect
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.controller import Controller
from wbc.errors import ConfigurationError, FallbackWarning
from wbc.experiments.table1.config import LABELS, METRICS, MINK, Table1Config
from wbc.robot import Robot
from wbc.robots import load_robot
from wbc.sim import PlantDiverged, Record, run_closed_loop
from wbc.sim.progress import Progress
from wbc.tasks import FramePosition, RestPosture
from wbc.trajectories import FigureEight, Trajectory

Array = npt.NDArray[np.float64]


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



@dataclass
class Run:
    """One closed-loop run: controller ``key`` (a metric or ``"mink"``) at ``period`` s per cycle.

    Arrays have one row per tick: ``t (n,)``, ``q (n, nq)``, ``x`` and
    ``x_desired (n, 3)`` [m], ``error (n,)`` the norm of ``x_d - x`` [m],
    ``tick_us (n,)`` the controller's time per tick (for mink: IK step + control) [µs].
    ``diverged`` is a message if the plant blew up (the arrays then stop there); ``record`` is the closed
    loop's own record (for its replay, ``--html``).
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
    record: Record | None = field(default=None, repr=False, compare=False)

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
    config: Table1Config, progress: Progress, label: str, extra_us: Array | None = None,
) -> Run:
    qd0 = initial_velocity(robot, frame, path)
    start = time.perf_counter()
    diverged = None
    with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):  # quiet while a run blows up
        warnings.simplefilter("ignore", FallbackWarning)
        try:
            record = run_closed_loop(controller, plant, config.run_duration(period), robot.q_rest, qd0)
        except PlantDiverged as exc:
            record, diverged = exc.record, f"diverged at t = {exc.record.t[-1] if len(exc.record) else 0.0:.3f} s"
    wall = time.perf_counter() - start
    x = _end_effector_path(robot, frame, record.q)
    desired = np.array([path.sample(float(t)).position for t in record.t]).reshape(-1, 3)
    tick_us = np.array(record.tick_us, dtype=float)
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
              peak_torque_ratio=peak, status=record.status_counts(), wall_s=wall, diverged=diverged, extra=extra,
              record=record)
    progress.note(f"{label}: " + (diverged or f"RMS {run.rms:.3g} m (first cycle {run.rms_first_cycle:.3g} m), "
                                   f"median tick {np.median(tick_us):.0f} µs, {wall:.1f} s"))
    progress.advance()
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
    report = Progress(progress, len(models) * len(keys) * len(config.periods) + (2 if config.mink else 0),
                      "wbc experiment table1", "runs")
    paths = {p: figure_eight(robot, frame, config, p) for p in config.periods}
    make_controller(robot, frame, METRICS[0][0], paths[config.slow_period], config)  # a bad solver fails here, early
    references: dict[float, IKReference] = {}
    if config.mink:
        for period in config.periods:
            references[period] = ik_reference(robot, frame, paths[period], config.run_duration(period), config.dt)
            ref = references[period]
            report.note(f"mink IK plan, {period:g} s per cycle: kinematic RMS {ref.kinematic_rms:.3g} m, median IK "
                        f"step {np.median(ref.step_us):.0f} µs")
            report.advance()
    sections = []
    for name, error, friction in models:
        section = Section(name, error, friction)
        for period in config.periods:
            for key in keys:
                label = f"{name} model, {LABELS[key]}, {period:g} s per cycle"
                plant = make_experiment_plant(config.plant, robot, config.dt, error, friction, config.seed)
                if key == MINK:
                    ref = references[period]
                    ctrl = inverse_dynamics_controller(robot, ref.trajectory(), config.kp, config.task_kd,
                                                       config.solver, 1.0 / config.dt)
                    run = _run(ctrl, plant, robot, frame, key, paths[period], period, config, report, label,
                               ref.step_us)
                    run.extra["ik_kinematic_rms_m"] = ref.kinematic_rms
                else:
                    ctrl = make_controller(robot, frame, key, paths[period], config)
                    run = _run(ctrl, plant, robot, frame, key, paths[period], period, config, report, label)
                section.runs[(key, period)] = run
        sections.append(section)
    report.close()
    center = paths[config.slow_period].center.copy()
    return Table1Result(config, robot.name, frame, robot.joint_names, center, sections,
                        {p: r.kinematic_rms for p, r in references.items()}, time.perf_counter() - started)


