"""The one closed loop of wbc: controller -> plant -> controller, recorded tick by tick.

:func:`run_closed_loop` runs ``n = round(duration / dt)`` ticks. At tick ``k`` (time ``t_k``, the plant's
clock) it

1. applies the :class:`Event`\\ s due at ``t_k`` (a push, a contact switch, a retarget);
2. reads the plant state ``(q_k, qd_k)`` and, when the stack reads external wrenches
   (:attr:`~wbc.Controller.sensed_frames`), the plant's wrenches at those frames during the last step
   (``plant.external_wrenches``, :mod:`wbc.wrenches`: a sensor's reading, one step old), and times
   ``controller.build`` (with them as ``f_ext``) and ``controller.solve_problem``;
3. records ``t_k, q_k, qd_k, u_k``, the error norm of every enabled stack entry, the traces (value and
   target) of the tasks that have them, the contact forces, the measured wrenches, the two times and the
   tick status (:class:`~wbc.sim.record.Record`);
4. steps the plant with ``u_k`` and calls the observers, then the stop predicates, with a :class:`Tick`.

With the controller's torque limits off, the first tick that commands a joint past its URDF effort limit
gives one :class:`~wbc.errors.EffortLimitWarning` (one per run, however many ticks follow).

A run ends early with a :class:`~wbc.sim.failure.RunFailure` that carries the record so far (saved to
``log_path`` as well) for one of the reasons of :mod:`wbc.sim.failure`: the plant diverged, the controller
rejected its state (a non-finite state, or a force-controlling task started away from its surface), a
floating base fell, a stop predicate said so, or Ctrl-C.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from wbc.controller import Controller, TickProblem, TickResult
from wbc.errors import ConfigurationError, ContactNotMade, EffortLimitWarning, InvalidState, StateOverflow, check_number
from wbc.sim.failure import EXCEPTIONS, FALL_DROP, Reason, RunFailure, diverged, fell
from wbc.sim.plant import Array, Plant, SensingPlant
from wbc.sim.progress import Progress, ProgressCallback
from wbc.sim.record import SAVE_FORMATS, Record, coordinate_names
from wbc.tolerances import effort_margin


@dataclass(frozen=True)
class Event:
    """``action(controller, plant)`` run once, before the first tick at plant time ``t`` [s] or later
    (within half a period); ``label`` names it in messages."""

    t: float
    action: Callable[[Controller, Plant], object]
    label: str = ""


@dataclass(frozen=True)
class Tick:
    """One tick as observers and stop predicates see it, after the plant step: index ``k``, time ``t`` [s], the
    state ``(q, qd)`` the command was computed for, the state ``(q_next, qd_next)`` after the step, the
    tick's ``problem`` (its terms are still current) and ``result``, the controller and the plant."""

    k: int
    t: float
    q: Array
    qd: Array
    q_next: Array
    qd_next: Array
    problem: TickProblem
    result: TickResult
    controller: Controller
    plant: Plant


Observer = Callable[[Tick], object]
StopPredicate = Callable[[Tick], "str | None"]


def run_closed_loop(
    controller: Controller,
    plant: Plant,
    duration: float,
    q0: npt.ArrayLike | None = None,
    qd0: npt.ArrayLike | None = None,
    progress: bool | ProgressCallback | None = None,
    log_path: str | Path | None = None,
    *,
    events: Iterable[Event] = (),
    observers: Sequence[Observer] = (),
    stop: Sequence[StopPredicate] = (),
    fall_drop: float | None = FALL_DROP,
    meta: dict[str, str] | None = None,
) -> Record:
    """Run ``controller`` on ``plant`` for ``duration`` seconds and return the :class:`Record`.

    Parameters
    ----------
    controller, plant:
        The controller and the plant; their robots must have the same sizes. The plant is reset to
        ``(q0, qd0)`` at ``t = 0``.
    duration:
        Simulated time [s], > 0; the run has ``max(1, round(duration / plant.dt))`` ticks.
    q0, qd0:
        Initial state; default ``controller.robot.q_rest`` and zero velocity.
    progress:
        ``True``: a progress bar with the time left on stderr; a callable ``progress(k, n)`` is called every
        ~1 % with ``k`` ticks done out of ``n``.
    log_path:
        If given, the record is saved there (``.csv`` or ``.npz``) at the end, also when the run fails.
    events:
        :class:`Event`\\ s, applied in time order.
    observers, stop:
        Called after every step with a :class:`Tick`; a stop predicate that returns a reason (a string)
        ends the run (:class:`~wbc.sim.failure.RunStopped`).
    fall_drop:
        Floating base: a drop of the base origin this far below its start [m] ends the run
        (:class:`~wbc.sim.failure.RobotFell`); None: never.
    meta:
        Written into the record (what ran: ``stack``, ``plant``, ...).

    Raises
    ------
    RunFailure
        (:class:`~wbc.sim.failure.PlantDiverged`, ``RobotFell``, ``RunStopped``, ``RunInterrupted``) when the
        run ends early; its ``record`` holds the ticks done (saved to ``log_path``).
    ConfigurationError
        For a non-positive duration, mismatched robot sizes or a bad ``log_path``.
    """
    robot = controller.robot
    seconds = check_number("duration (seconds)", duration)
    probot = plant.robot
    if (probot.nq, probot.nv, probot.nu) != (robot.nq, robot.nv, robot.nu):
        raise ConfigurationError(
            f"the plant's robot {probot.name!r} (nq={probot.nq}, nv={probot.nv}, nu={probot.nu}) does not match "
            f"the controller's robot {robot.name!r} (nq={robot.nq}, nv={robot.nv}, nu={robot.nu})"
        )
    if log_path is not None and Path(log_path).suffix.lower() not in SAVE_FORMATS:
        raise ConfigurationError(f"log_path must end in {' or '.join(SAVE_FORMATS)}, got {str(log_path)!r}")
    q = robot.check_q(robot.q_rest if q0 is None else q0, "q0").copy()
    qd = robot.check_v(np.zeros(robot.nv) if qd0 is None else qd0, "qd0").copy()
    n = max(1, round(seconds / plant.dt))
    entries = controller.entries
    record = Record.empty(n, robot, [e.name for e in entries], {c: contact.dim for c, contact in
                                                                  controller.contacts.items()})
    record.units = {e.name: e.task.unit for e in entries}
    record.meta = {"robot": robot.name, "plant": type(plant).__name__, "metric": controller.metric.name,
                   "cascade": controller.cascade, "solver": controller.solver,
                   "tasks": json.dumps({e.name: e.task.type_name for e in entries}),
                   "contacts": json.dumps({c: contact.frame for c, contact in controller.contacts.items()}),
                   **(meta or {})}
    pending = sorted(events, key=lambda e: e.t)
    drop = fall_drop if robot.floating_base else None
    start_height = float(q[2]) if robot.floating_base else math.nan
    report = Progress(progress, n, "wbc.sim")
    effort = _EffortWatch(controller)
    plant.reset(q, qd)
    perf = time.perf_counter

    def end(reason: Reason, k: int, t: float, detail: str) -> RunFailure:
        partial = record.head(k)
        if log_path is not None:
            partial.save(log_path)
        report.close()
        message = (f"the closed loop {'was interrupted' if reason is Reason.INTERRUPTED else reason.value} at tick "
                   f"{k} (t = {t:.6g} s): {detail}; {k} of {n} ticks recorded"
                   + (f", saved to {log_path}" if log_path else ""))
        return EXCEPTIONS[reason](reason, message, partial, k, t)

    k = 0
    try:
        for k in range(n):
            t = plant.t
            while pending and pending[0].t <= t + 0.5 * plant.dt:
                pending.pop(0).action(controller, plant)
            frames = controller.sensed_frames
            f_ext = _measure(plant, frames) if frames else None
            begin = perf()
            try:
                problem = controller.build(q, qd, t, f_ext)
                built = perf()
                result = controller.solve_problem(problem)
            except StateOverflow as exc:
                raise end(Reason.DIVERGED, k, t, f"the plant state diverged: {exc}") from exc
            except (InvalidState, ContactNotMade) as exc:
                raise end(Reason.REJECTED, k, t, f"the controller rejected the state: {exc}") from exc
            solved = perf()
            effort.check(result.u, t)
            _record(record, k, t, q, qd, controller, problem, result)
            if f_ext:
                _record_wrenches(record, k, f_ext)
            record.build_us[k] = (built - begin) * 1e6
            record.solve_us[k] = (solved - built) * 1e6
            q_next, qd_next = plant.step(result.u)
            if diverged(q_next, qd_next):
                raise end(Reason.DIVERGED, k + 1, plant.t, "the plant state is not finite (or beyond 1e150) "
                          "after the step")
            if drop is not None and fell(float(q_next[2]), start_height, drop):
                raise end(Reason.FELL, k + 1, plant.t, f"the base dropped more than {drop:g} m below its start")
            if observers or stop:
                tick = Tick(k, t, q, qd, q_next, qd_next, problem, result, controller, plant)
                for observe in observers:
                    observe(tick)
                for predicate in stop:
                    reason = predicate(tick)
                    if reason:
                        raise end(Reason.STOPPED, k + 1, plant.t, reason)
            q, qd = q_next, qd_next
            report(k + 1, plant.t)
    except KeyboardInterrupt:
        raise end(Reason.INTERRUPTED, k, plant.t, "Ctrl-C") from None
    report.close()
    if log_path is not None:
        record.save(log_path)
    return record


def _measure(plant: Plant, frames: tuple[str, ...]) -> dict[str, Array]:
    """The plant's external wrenches at ``frames``; :class:`~wbc.errors.ConfigurationError` for a plant that
    cannot measure them."""
    if not isinstance(plant, SensingPlant):
        raise ConfigurationError(f"the stack reads external wrenches at {list(frames)} (f_ext), but the plant "
                                 f"{type(plant).__name__} has no external_wrenches(frames) to measure them")
    return plant.external_wrenches(frames)


def _record_wrenches(record: Record, k: int, f_ext: dict[str, Array]) -> None:
    for frame, wrench in f_ext.items():
        column = record.wrenches.get(frame)
        if column is None:
            column = record.wrenches[frame] = np.full((len(record), 6), math.nan)
        column[k] = wrench


class _EffortWatch:
    """Warns (:class:`~wbc.errors.EffortLimitWarning`) at the first command past a joint's URDF effort limit in a
    run whose controller has its torque limits off, and never again in that run. Past means beyond
    :func:`~wbc.tolerances.effort_margin`; joints without a finite positive limit are not watched."""

    def __init__(self, controller: Controller) -> None:
        robot = controller.robot
        limit = robot.effort_limit
        watched = np.isfinite(limit) & (limit > 0)
        # a muscle robot's command is its forces, always within [0, f_max]: nothing to watch
        self.armed = not controller.torque_limits and robot.muscles is None and bool(np.any(watched))
        self.joints = coordinate_names(robot).joints if self.armed else ()
        self.limit = np.where(watched, limit, np.inf)
        with np.errstate(over="ignore"):  # (pinocchio's default limit, the largest float: its margin is inf)
            self.margin = effort_margin(self.limit)

    def check(self, u: Array, t: float) -> None:
        if not self.armed:
            return
        past = np.abs(u) > self.margin
        if not np.any(past):
            return
        self.armed = False
        i = int(np.argmax(np.where(past, np.abs(u) / self.limit, 0.0)))
        others = int(np.count_nonzero(past)) - 1
        warnings.warn(f"wbc: at t = {t:.6g} s the command of {self.joints[i]} is {u[i]:.4g} N m, past its URDF "
                      f"effort limit {self.limit[i]:.4g} N m"
                      + (f" ({others} other joint(s) past theirs too)" if others else "")
                      + ", with torque limits off (this run warns once; Controller(torque_limits=True), or "
                      "'limits: {torque: true}', a stack file's default, keeps |u| within them)",
                      EffortLimitWarning, stacklevel=3)


def _record(record: Record, k: int, t: float, q: Array, qd: Array, controller: Controller, problem: TickProblem,
            result: TickResult) -> None:
    """Row ``k`` of ``record``: the state, the command, the task errors, traces and forces (from the tick's own
    terms, still valid: nothing has run pinocchio since the build)."""
    record.t[k] = t
    record.q[k] = q
    record.qd[k] = qd
    record.u[k] = result.u
    record.status[k] = result.status.value
    for name, error in controller.task_errors(problem, result, t).items():
        column = record.errors.get(name)
        if column is None:  # a task added during the run
            column = record.errors[name] = np.full(len(record), math.nan)
            record.units[name] = controller.task(name).unit
        column[k] = error
    terms = problem.terms
    for entry in controller.entries:
        if not entry.enabled:
            continue
        trace = entry.task.trace(terms, t)
        if trace is None:
            continue
        columns = record.traces.get(entry.name)
        if columns is None:
            n = len(record)
            columns = record.traces[entry.name] = (np.full((n, trace[0].size), math.nan),
                                                   np.full((n, trace[1].size), math.nan))
        columns[0][k], columns[1][k] = trace
    for name, force in result.forces.items():
        if name in record.forces:
            record.forces[name][k] = force
