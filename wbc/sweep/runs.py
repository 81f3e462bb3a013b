"""The runs of a sweep: each one a picklable :class:`RunSpec`, and :func:`run_one`, the pure function of it.

:func:`expand` turns a sweep into its runs, one per point of the grid (the last axis varying fastest),
each with its index, the values of the axes, its own copy of the stack with them set, and the run
parameters. Its ``run_id`` is a digest of all of that (not of the index), so that a run is recognised
in a table written before, whatever engine wrote it (``--resume``).

:func:`run_one` builds the controller with :func:`wbc.load_stack` from the run's stack, the plant with
:func:`wbc.sim.make_plant`, and runs :func:`wbc.sim.run_closed_loop`; nothing in it depends on the
process, the machine or the engine, so it gives the same figures anywhere. It never raises (but for
Ctrl-C): a run that ends early or raises is a row whose ``failure`` says how and ``reason`` why:

============  ==================================================================================
failure       when
============  ==================================================================================
(empty)       the run completed (``ok``)
diverged      the plant's state became non-finite (``diverged`` is true)
rejected      the controller rejected the plant's state (``diverged`` is true)
fell          a floating base dropped ``fall_drop`` below its start (``fell`` is true)
stopped       a sole lifted or slid (``stop.foot_lift``, ``stop.foot_slip``; the reason says which)
error         building or running it raised an exception (its type and message are the reason)
crashed       the worker process died, or the engine lost the task (made by the engine)
============  ==================================================================================

A row (:func:`make_row`, columns :func:`columns`) holds the summary figures of ``wbc run``
(:meth:`wbc.sim.Record.figures`): ``ticks``, ``status:<status>`` counts, ``rms:<task>`` [the task's unit],
``torque_peak`` [N m] and its joint, and ``tick_median_us`` / ``tick_p99_us`` [µs], with ``t_end`` [s]
the simulated time reached and ``wall_s`` [s] the run's wall time. The timing figures
(:data:`TIMING_COLUMNS`) are the only ones that differ between two runs of the same spec.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import itertools
import json
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.config import load_stack
from wbc.controller import Controller, TickStatus
from wbc.errors import ConfigurationError
from wbc.robot import Robot
from wbc.sim import Event, Plant, Reason, Record, RunFailure, RunInterrupted, Tick, make_plant, run_closed_loop
from wbc.sweep.file import Sweep
from wbc.sweep.params import RUN_PARAMETERS, apply

ERROR, CRASHED = "error", "crashed"
TIMING_COLUMNS = ("tick_median_us", "tick_p99_us", "wall_s")
"""the columns that legitimately differ between two runs of the same spec (the machine's speed)"""
PLANT_OPTIONS = ("model_error", "friction", "seed")
"""the run parameters that go to the plant's constructor"""


@dataclass(frozen=True)
class Push:
    """A push: ``impulse`` [N s] on the origin of ``frame``, horizontal at ``direction`` [deg] from +x towards
    +y, spread over ``duration`` [s] from time ``at`` [s]."""

    frame: str
    at: float
    impulse: float
    direction: float
    duration: float

    def event(self) -> Event:
        angle = math.radians(self.direction)
        impulse = self.impulse * np.array([math.cos(angle), math.sin(angle), 0.0])

        def push(_: Controller, plant: Plant) -> None:
            apply_impulse = getattr(plant, "apply_impulse", None)
            if apply_impulse is None:
                raise ConfigurationError(f"the plant {type(plant).__name__} cannot be pushed; use plant mujoco")
            apply_impulse(self.frame, impulse, self.duration)

        return Event(self.at, push, "push")


class FeetWatch:
    """A stop predicate: a sole (a frame of the robot file's ``feet``) more than ``lift`` [m] above where it
    started, or more than ``slip`` [m] from it horizontally (0: not checked), ends the run; measured after
    every step on a pinocchio data of its own."""

    def __init__(self, robot: Robot, q0: npt.NDArray[np.float64], lift: float, slip: float) -> None:
        self.model, self.data = robot.model, robot.model.createData()
        self.feet = [(name, robot.frame_id(name)) for name in robot.info.feet]
        self.lift, self.slip = lift, slip
        self.start = self._positions(q0)

    def _positions(self, q: npt.NDArray[np.float64]) -> list[npt.NDArray[np.float64]]:
        pin.framesForwardKinematics(self.model, self.data, q)
        return [np.array(self.data.oMf[frame].translation) for _, frame in self.feet]

    def __call__(self, tick: Tick) -> str | None:
        for (name, _), now, start in zip(self.feet, self._positions(tick.q_next), self.start, strict=True):
            rise, shift = float(now[2] - start[2]), float(np.linalg.norm((now - start)[:2]))
            if self.lift and rise > self.lift:
                return f"sole {name} lifted {1e3 * rise:.1f} mm"
            if self.slip and shift > self.slip:
                return f"sole {name} slid {1e3 * shift:.1f} mm"
        return None


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs (plain data: it is pickled to the worker that runs it)."""

    index: int
    run_id: str
    params: dict[str, Any]
    """the values of the sweep's axes, by key path (the table's parameter columns)"""
    stack: dict[str, Any]
    plant: str
    plant_options: dict[str, Any]
    duration: float
    fall_drop: float
    push: Push | None
    start_on_path: str | None
    armature: float | None
    """[kg m^2] on every actuated joint of the controller's model, which the plant copies (None: the robot's)"""
    foot_lift: float
    """[m] a sole this far above its start stops the run (0: never)"""
    foot_slip: float
    """[m] a sole this far from its start horizontally stops the run (0: never)"""
    tasks: tuple[str, ...]
    """the base stack's task names (the ``rms:`` columns)"""
    keep_log: bool = False


@dataclass
class Outcome:
    """What a run gives back: its table row, and its record when the sweep keeps the logs."""

    row: dict[str, Any]
    record: Record | None = None


def expand(sweep: Sweep) -> list[RunSpec]:
    """Every run of ``sweep``, in grid order. A combination that cannot run (a floating base on pinocchio,
    a push on a plant that cannot be pushed, model error on a plant that has none) is a
    :class:`~wbc.spec.SpecError` at the line of the parameter that asks for it."""
    base = sweep.base
    specs = []
    for index, choice in enumerate(itertools.product(*(range(len(axis.points)) for axis in sweep.axes))):
        values, where = dict(sweep.fixed), dict(sweep.fixed_paths)
        params: dict[str, Any] = {}
        for axis, i in zip(sweep.axes, choice, strict=True):
            for key, value in zip(axis.keys, axis.points[i], strict=True):
                values[key] = params[key] = value
                where[key] = axis.paths[i]
        settings = {**base.settings, **{k: v for k, v in values.items() if k in RUN_PARAMETERS}}
        conflict = _conflict(settings, sweep)
        if conflict is not None:
            key, message = conflict
            raise sweep.source.error(where.get(key, ("base",)), message)
        push = None
        if settings["push.impulse"] > 0:
            push = Push(settings["push.frame"], settings["push.at"], settings["push.impulse"],
                        settings["push.direction"], settings["push.duration"])
        options = {k: settings[k] for k in PLANT_OPTIONS if k in _plant_parameters(settings["plant"])}
        spec = RunSpec(index, "", params, apply(base.stack, values), settings["plant"], options,
                       float(settings["duration"]), float(settings["fall_drop"]), push, base.start_on_path,
                       settings["armature"], float(settings["stop.foot_lift"]), float(settings["stop.foot_slip"]),
                       tuple(base.units), keep_log=sweep.log is not None)
        specs.append(dataclasses.replace(spec, run_id=_digest(spec)))
    return specs


def _digest(spec: RunSpec) -> str:
    """The run's id: a digest of everything that makes the run (not its index, nor whether its log is kept)."""
    fields = dataclasses.asdict(spec)
    for key in ("index", "run_id", "keep_log"):
        del fields[key]
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]


def _plant_parameters(plant: str) -> set[str]:
    import wbc.sim

    cls = wbc.sim.PinocchioPlant if plant == "pinocchio" else wbc.sim.MujocoPlant
    return set(inspect.signature(cls).parameters)


def _conflict(settings: dict[str, Any], sweep: Sweep) -> tuple[str, str] | None:
    """The parameter whose value cannot run with the others, and why; None when they can."""
    base, plant = sweep.base, settings["plant"]
    if base.floating and plant == "pinocchio":
        return "plant", "a floating-base robot needs plant mujoco (pinocchio's ABA has no floor: it would free-fall)"
    accepted = _plant_parameters(plant)
    for key in ("model_error", "friction"):
        if settings[key] and key not in accepted:
            return key, f"plant {plant} takes no {key}; use plant pinocchio, or leave {key} at 0"
    if settings["push.impulse"] > 0:
        if plant != "mujoco":
            return "push.impulse", f"a push needs plant mujoco (plant {plant} cannot be pushed)"
        frame = settings["push.frame"]
        if frame is None:
            return "push.impulse", "a push needs push.frame, the frame to push (e.g. base_link)"
        if frame not in base.frames:
            return "push.frame", f"the robot has no frame {frame!r}"
    for key in ("stop.foot_lift", "stop.foot_slip"):
        if settings[key] and not base.feet:
            return key, "the robot file names no feet (its key 'feet': the sole frames) to watch"
    return None


# -- one run -------------------------------------------------------------------------------------------------------
def run_one(spec: RunSpec) -> Outcome:
    """Run ``spec`` and return its row (and its record if ``spec.keep_log``). Raises only KeyboardInterrupt."""
    began = time.perf_counter()
    record: Record | None = None
    failure = reason = ""
    t_end: float | None = spec.duration
    with warnings.catch_warnings(), np.errstate(all="ignore"):  # quiet while a run blows up
        warnings.simplefilter("ignore")
        try:
            record = _simulate(spec)
        except RunInterrupted:
            raise KeyboardInterrupt from None
        except RunFailure as exc:
            record, failure, reason, t_end = exc.record, exc.reason.value, str(exc), exc.t
        except Exception as exc:  # whatever a run raises is its row's reason, never the end of the sweep
            failure, reason, t_end = ERROR, f"{type(exc).__name__}: {str(exc).removeprefix('<dict>: ')}", None
    row = make_row(spec, record, failure, reason, t_end, time.perf_counter() - began)
    return Outcome(row, record if spec.keep_log and record is not None else None)


def _simulate(spec: RunSpec) -> Record:
    ctrl = load_stack(spec.stack)
    robot = ctrl.robot
    if spec.armature is not None:  # the controller's own model (robots load anew), before the plant copies it
        robot.model.armature[robot.n_unactuated:] = spec.armature
    plant = make_plant(spec.plant, robot, dt=1.0 / ctrl.rate, **spec.plant_options)
    q0 = robot.standing_start()
    qd0 = _start_velocity(ctrl, spec.start_on_path) if spec.start_on_path else None
    events = [spec.push.event()] if spec.push is not None else []
    stop = [FeetWatch(robot, q0, spec.foot_lift, spec.foot_slip)] if spec.foot_lift or spec.foot_slip else []
    return run_closed_loop(ctrl, plant, spec.duration, q0, qd0, events=events, stop=stop, fall_drop=spec.fall_drop,
                           meta={"sweep_run": spec.run_id})


def _start_velocity(ctrl: Controller, name: str) -> npt.NDArray[np.float64]:
    """``J^+ xd_d(0)`` at ``q_rest`` for frame-position task ``name``: a start on its path (as Table 1's)."""
    from wbc.experiments.table1.runs import initial_velocity
    from wbc.tasks import FramePosition

    task = ctrl.task(name)
    if not isinstance(task, FramePosition) or task.target is None:
        raise ConfigurationError(f"a run starts on the path of task {name!r}, which is not a frame_position task "
                                 "with a target")
    return initial_velocity(ctrl.robot, task.frame, task.target)


# -- rows ----------------------------------------------------------------------------------------------------------
STATUS = tuple(s.value for s in TickStatus)


def columns(params: list[str], tasks: tuple[str, ...]) -> list[str]:
    """The columns of a row, in table order, for parameter columns ``params`` and the base's ``tasks``."""
    return ["index", "run_id", *params, "ok", "failure", "reason", "fell", "diverged", "t_end", "ticks",
            *(f"status:{s}" for s in STATUS), *(f"rms:{t}" for t in tasks), "torque_peak", "torque_peak_joint",
            "tick_median_us", "tick_p99_us", "wall_s", "log"]


def cell(value: Any) -> Any:
    """A parameter value as a table cell: a list or a mapping as its JSON text, anything else as it is."""
    return json.dumps(value) if isinstance(value, (list, dict)) else value


def make_row(spec: RunSpec, record: Record | None, failure: str, reason: str, t_end: float | None,
             wall: float | None) -> dict[str, Any]:
    """The table row of a run (see the module docstring); ``record`` is None when the run has none."""
    row: dict[str, Any] = dict.fromkeys(columns(list(spec.params), spec.tasks))
    row.update(index=spec.index, run_id=spec.run_id, **{k: cell(v) for k, v in spec.params.items()})
    figures: dict[str, Any] = record.figures() if record is not None else {"ticks": 0, "status": {}, "rms_error": {}}
    row.update(ok=not failure, failure=failure, reason=reason, fell=failure == Reason.FELL.value,
               diverged=failure in (Reason.DIVERGED.value, Reason.REJECTED.value), t_end=t_end,
               ticks=figures["ticks"], wall_s=wall, log="")
    for status in STATUS:
        row[f"status:{status}"] = figures["status"].get(status, 0)
    for task, rms in figures["rms_error"].items():
        row[f"rms:{task}"] = rms
    for key in ("torque_peak", "torque_peak_joint", "tick_median_us", "tick_p99_us"):
        row[key] = figures.get(key)
    return row


def lost(spec: RunSpec, reason: str) -> Outcome:
    """The row of a run whose worker died or whose task the engine lost (``failure`` ``crashed``)."""
    return Outcome(make_row(spec, None, CRASHED, reason, None, None))
