"""The whole-body controller: a stack of tasks, a metric, a solver, a cascade.

One tick: ``(q, qd, t)`` -> :meth:`Robot.terms` (one pinocchio pass) -> each
task's ``(A, b)`` -> the levels -> the solver -> ``u``. On a fixed base the
decision variable is the motor command ``u`` and each level

.. math:: A_i \\ddot q = b_i \\iff A_i M^{-1} u = b_i + A_i M^{-1} h

is an equality in ``u``; the cost is ``(u - u1)^T N (u - u1)`` (eq. 13), with
``u1`` the joint-space command of :meth:`Controller.set_joint_space`. With no
inequality active the QP's answer is the closed form of :mod:`wbc.oracle`
(eq. 12 for one level, Prop. 4 or the lexicographic recursion for several),
which :meth:`Controller.oracle` evaluates for the same stack and state.

Levels are integers, 0 the highest priority. Tasks in one level are stacked
with their weights (rows scaled by ``sqrt(weight)``); they matter only when the
level cannot be met exactly, where they weigh the least-squares residual.
"""

from __future__ import annotations

import enum
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from wbc import oracle as closed_form
from wbc.blas import limit_blas_threads
from wbc.budget import WorkClock
from wbc.cascade import CASCADE_NAMES, ActiveSets, CascadeStatus, Hierarchy, Level, solve_cascade
from wbc.contacts import Contact, Ramp
from wbc.errors import (
    ConfigurationError,
    ContactGoneWarning,
    FallbackWarning,
    StateOverflow,
    TaskError,
    as_array,
    check_choice,
    check_integer,
    check_number,
    check_real,
)
from wbc.floating import ForceRows, Layout, Support, floating_hierarchy
from wbc.joint_limits import JointLimits
from wbc.metrics import Metric, MetricSpec
from wbc.muscles import muscle_hierarchy
from wbc.qp.backends import Backend, DaqpBackend, adapt_backend, check_solver, make_backend
from wbc.qp.direct import (
    CONSTANT,
    DIRECT_RCOND,
    M_INVERSE,
    M_INVERSE_SQUARED,
    DirectSolution,
    compiled_tick,
    solve_direct,
)
from wbc.qp.kernels import NO_JOINT_LIMITS, NONE, compiled_module, floating_kernels
from wbc.robot import ActuatorSpace, Robot, Terms
from wbc.stack_plan import StackEntry, StackPlan, stacked
from wbc.tasks.base import ForceReadings, ForceTask, JointCommand, StackTask, Task, TaskRows
from wbc.tolerances import FEASIBILITY
from wbc.wrenches import WrenchReadings, check_wrenches, joint_torque

Array = npt.NDArray[np.float64]


class _LevelRows:
    """One level's rows at a tick, as its tasks hand them over (:meth:`Task.contribute`): the motion rows
    ``A qdd = b`` with their weights, the force tasks with theirs, and the presses of the force-controlling
    tasks (:meth:`wbc.tasks.base.LevelRows.add_press`)."""

    __slots__ = ("forces", "motion", "presses")

    def __init__(self) -> None:
        self.motion: list[tuple[TaskRows, float]] = []
        self.forces: list[tuple[ForceTask, float]] = []
        self.presses: list[tuple[int, Array, bool]] = []

    def add_motion(self, rows: TaskRows, weight: float) -> None:
        self.motion.append((rows, weight))

    def add_force(self, task: ForceTask, weight: float) -> None:
        self.forces.append((task, weight))

    def add_press(self, frame: int, reaction: Array, modelled: bool) -> None:
        self.presses.append((frame, reaction, modelled))


class TickStatus(enum.Enum):
    """How a tick's command was obtained."""

    SOLVED = "solved"
    """every level met exactly (up to the solver tolerance)"""
    LEAST_SQUARES = "least_squares"
    """some level met only in the least-squares sense (conflict, singularity, active limit)"""
    FALLBACK = "fallback"
    """the solve failed: ``u`` is the fallback command ``G(q) - d M qd`` (see :class:`Controller`)"""
    DEADLINE = "deadline"
    """the tick's time budget (``Controller.deadline``) ran out: ``u`` is the fallback command"""


_TICK_STATUS = {
    CascadeStatus.SOLVED: TickStatus.SOLVED,
    CascadeStatus.LEAST_SQUARES: TickStatus.LEAST_SQUARES,
    CascadeStatus.FAILED: TickStatus.FALLBACK,
    CascadeStatus.DEADLINE: TickStatus.DEADLINE,
}


class TickResult(NamedTuple):
    """``u`` (shape ``(nu,)``, always finite), ``status``, the resulting ``qdd`` for the model,
    the per-level residual ``||A_i qdd - b_i||`` (weighted rows), the QP count and a message; ``space``
    says what ``u`` is: joint torques [N m], or a muscle robot's muscle forces [N] (the joints then feel
    ``D u``).

    On a floating base ``qdd``, the residuals and ``forces`` come from the QP; after a fallback they
    are not known (the contact forces that ``u`` would produce need a solve), so ``qdd`` and the
    residuals are NaN there and ``forces`` is empty: only ``u`` is a command."""

    u: Array
    status: TickStatus
    qdd: Array
    residuals: Array
    qp_count: int
    message: str
    forces: dict[str, Array] = {}  # noqa: RUF012 -- read-only default of a NamedTuple
    """floating base: each contact's force (wrench) in its frame [N, N m]"""
    space: ActuatorSpace = ActuatorSpace.JOINT
    """the actuator space of ``u``: :attr:`~wbc.robot.ActuatorSpace.JOINT` or ``MUSCLE``"""


@dataclass
class TickProblem:
    """What :meth:`Controller.build` assembles: the terms, each level's ``(A, b)``, ``u1``, the metric, the
    joint limits' bounds on ``qdd`` and the QP hierarchy (on a fixed base the hierarchy, the metric matrix and
    its factor are made when first read: a tick that the direct solve of :mod:`wbc.qp.direct` answers needs
    only the factor)."""

    terms: Terms
    task_levels: list[tuple[Array, Array]]
    u1: Array
    metric_of: Metric
    """the stack's metric, evaluated at :attr:`terms` by :attr:`metric` and :attr:`factor`"""
    layout: Layout | None = None
    """floating base: where ``qdd`` and the contact forces sit in the QP's ``x = (qdd, f)``, and the map
    ``tau = T x + t0``. (``u1`` is the joint-space command before the contacts' static share is
    subtracted; the QP's reference torque is ``u1 - J_{c,a}^T f_0``.)"""
    limits: JointLimits | None = None
    """the joint limits, over a tick of ``dt`` [s] (:mod:`wbc.joint_limits`)"""
    dt: float = 1e-3
    built: Hierarchy | None = None
    make: Callable[[TickProblem], Hierarchy] | None = None
    F: Array | None = None
    """the model force ``F = -(C + G) + sum_k J_k^T f_k`` [N m] of eq. (32) (:mod:`wbc.wrenches`): the measured
    wrenches and the reactions the stack's presses expect; None: ``-terms.h``, no external wrench"""
    _metric: Array | None = field(default=None, init=False, repr=False)
    _factor: tuple[Array | None] | None = field(default=None, init=False, repr=False)

    @property
    def metric(self) -> Array:
        """``N`` at this tick, shape ``(nu, nu)`` (:meth:`Metric.matrix <wbc.metrics.Metric.matrix>`)."""
        if self._metric is None:
            self._metric = self.metric_of.matrix(self.terms)
        return self._metric

    @property
    def factor(self) -> Array | None:
        """``S`` with ``S S^T = N^-1`` at this tick, or None (:meth:`Metric.factor <wbc.metrics.Metric.factor>`)."""
        if self._factor is None:
            self._factor = (self.metric_of.factor(self.terms),)
        return self._factor[0]

    @property
    def model_force(self) -> Array:
        """``F`` of every law this tick (``-terms.h`` without external wrenches)."""
        return -self.terms.h if self.F is None else self.F

    @property
    def bounds(self) -> tuple[npt.NDArray[np.intp], Array, Array] | None:
        """The joint limits' ``(v, lo, hi)`` at this tick: ``lo <= qdd[v] <= hi``."""
        if self.limits is None:
            return None
        lo, hi = self.limits.bounds(self.terms.q, self.terms.qd, self.dt)
        return self.limits.v, lo, hi

    @property
    def hierarchy(self) -> Hierarchy:
        """The QP hierarchy of the tick (see :mod:`wbc.cascade`)."""
        if self.built is None:
            assert self.make is not None
            self.built = self.make(self)
        return self.built


class Controller:
    """Gauss-principle whole-body controller.

    Parameters
    ----------
    robot:
        The robot. On a floating base the QP is over ``(qdd, f)`` (``tau`` eliminated) with the contacts of
        :meth:`add_contact` (see :mod:`wbc.floating`); on a fixed base over ``u``.
    metric:
        ``"M^-2"``, ``"M^-1"``, ``"I"``, ``"torque"``, an SPD ``(nu, nu)`` matrix,
        or a callable ``terms -> matrix`` (see :mod:`wbc.metrics`); default ``"M^-1"``, and ``"I"`` (eq. 22's)
        for a muscle robot, whose metric weighs its muscle forces.
    solver:
        The QP backend that finds the active set where inequalities bind (every answer is the exact solve
        of :mod:`wbc.cascade`): ``"daqp"`` (default), ``"proxsuite"``, ``"osqp"``, ``"qpsolvers:<backend>"``;
        or ``"oracle"``, the closed form (no inequalities).
    cascade:
        ``"gauss"`` (Prop. 4) or ``"lexicographic"`` (see :mod:`wbc.cascade`).
    torque_limits:
        Enforce ``|u| <= effort limit`` of the URDF as hard QP constraints.
        The oracle cannot express them.
    joint_limits:
        Keep every joint with a position range and a velocity limit in its URDF within them: bounds on the
        tick's ``qdd`` (velocity, and viability of the range at the robot file's ``acceleration_limit``, see
        :mod:`wbc.joint_limits`) as hard QP constraints over the control period ``1 / rate``. The oracle cannot
        express them. (A stack file turns both limits on unless it says otherwise; here they are what is asked.)
    fallback_damping:
        ``d`` [1/s] of the fallback command ``u = G(q) - d M qd`` returned,
        clipped to the torque limits, when a solve fails.
    rate:
        The control rate the stack is meant for [Hz]; runners and the service
        step at ``dt = 1 / rate``.
    deadline:
        A time budget per tick [s], or None. A tick that would pass it returns the fallback command with
        status ``deadline`` instead of running on. At each checkpoint (after the build, before a direct
        answer, before each cascade step, QP start and active-set step) the tick goes on only if the work
        that follows, as long as the longest of its last 64 stretches, and the fallback still fit
        (:mod:`wbc.budget`); DAQP is given the time left. A tick then passes its budget only where a
        stretch outlasts those 64 or the OS preempts the process; ``benchmarks/bench_deadline.py`` measures
        it. The stretches are measured under a budget only (a tick without one pays for no checkpoint): a
        budget's first ticks only ask whether the deadline has passed. The count is :attr:`deadline_misses`.
    blas_threads:
        The BLAS threads of the process, set when the controller is built (:mod:`wbc.blas`): one by
        default, as a tick's small matrices only lose time to threads (milliseconds of p99 on a loaded
        machine); None leaves the process's setting alone.
    tone:
        A muscle robot's tone [N], one number or one per muscle (>= 0): the co-contraction the metric pulls
        the muscle forces toward, projected on the null space of ``D`` (it makes no torque; see
        :mod:`wbc.muscles`). A muscle robot's forces are bounded, ``0 <= f <= f_max``, by every QP
        solver; the closed form (solver ``oracle``, eq. 22) knows no bounds and may ask a muscle to push
        (``examples/muscles.py`` shows it).

    **External wrenches.** ``build``, ``solve``, ``tick`` and ``oracle`` take ``f_ext``, the measured wrenches
    ``{frame: (f, tau)}`` the environment exerts on the robot (world axes, at the frame's origin, [N, N m];
    :mod:`wbc.wrenches`). They enter the model force of every law, ``F = -(C + G) + sum J^T f`` (eq. 32), and
    the tasks that read them (:class:`~wbc.tasks.Impedance`); :attr:`sensed_frames` names the frames the stack
    reads, which :func:`wbc.sim.run_closed_loop` measures on its plant.
    """

    def __init__(
        self,
        robot: Robot,
        metric: MetricSpec | None = None,
        solver: str = "daqp",
        cascade: str = "gauss",
        torque_limits: bool = False,
        fallback_damping: float = 10.0,
        rate: float = 1000.0,
        deadline: float | None = None,
        joint_limits: bool = False,
        blas_threads: int | None = 1,
        tone: npt.ArrayLike | None = None,
    ) -> None:
        check_choice("cascade", cascade, CASCADE_NAMES)
        check_solver(solver)
        if metric is None:
            metric = "M^-1" if robot.muscles is None else "I"
        if robot.muscles is not None and torque_limits:
            raise ConfigurationError(f"{robot.name} is moved by muscles: its limits are the muscles' 0 <= f <= f_max, "
                                     "always imposed; torque_limits applies to joint motors (leave it off)")
        if robot.muscles is None and tone is not None:
            raise ConfigurationError(f"tone is the co-contraction of a muscle robot's muscles; {robot.name} has joint "
                                     "motors (leave tone unset)")
        for asked, what in ((torque_limits, "torque_limits"), (joint_limits, "joint_limits")):
            if solver == "oracle" and asked:
                raise ConfigurationError(
                    f"solver 'oracle' (the closed form) cannot express {what.replace('_', ' ')}; "
                    f"use a QP solver (daqp, proxsuite, osqp, qpsolvers:<backend>) or {what}=False"
                )
        if torque_limits and not np.all(np.isfinite(robot.effort_limit) & (robot.effort_limit > 0)):
            raise ConfigurationError(f"torque_limits needs finite positive effort limits; {robot.name} has "
                                     f"{robot.effort_limit}")
        fallback_damping = check_number("fallback_damping", fallback_damping, allow_zero=True)
        rate = check_number("rate (Hz)", rate)
        self.robot = robot
        self.metric = Metric(metric, robot)
        self.solver = solver
        self.cascade = cascade
        self.torque_limits = torque_limits
        self.joint_limits = joint_limits
        self._joint_limits = JointLimits.of(robot) if joint_limits else None
        self.fallback_damping = float(fallback_damping)
        self.rate = float(rate)
        self.deadline = None if deadline is None else check_number("deadline (seconds)", deadline)
        self.deadline_misses = 0
        """ticks that ran out of their time budget"""
        self._work_clock = WorkClock()
        if blas_threads is not None:
            limit_blas_threads(blas_threads)
        self.tone = _check_tone(robot, tone)
        """a muscle robot's tone [N], one per muscle (empty for joint motors)"""
        self.simulation: object | None = None
        """how a stack file says to simulate this stack (:class:`wbc.sim.setup.Simulation`, set by
        :func:`wbc.load_stack`); the controller itself never reads it"""
        self._active_sets = ActiveSets()
        self._backend: Backend | None = None if solver == "oracle" else make_backend(solver)
        self._entries: dict[str, StackEntry] = {}
        self._plan: StackPlan | None = None  # the enabled entries by level, as of StackEntry.edits (wbc.stack_plan)
        self._contacts: dict[str, tuple[Contact, Ramp | None]] = {}
        self.joint_space: JointCommand | None = None
        self.compensate = False
        nu = robot.nu
        self._zero_u = np.zeros(robot.nj)
        self._support: Support | None = None  # the last floating-base tick's (wbc.floating.Support)
        self._inequality = (np.eye(nu), -robot.effort_limit, robot.effort_limit.copy()) if torque_limits else None
        compiled_module()  # the kernels (wbc.qp.compiled, where numba runs: the exact solve's too), made now
        floating_kernels()  # (and wbc.qp.compiled_floating's: a floating base's assembly, any held start's solve)
        self._direct_kernel = compiled_tick() if self.has_direct_tick else None
        """the compiled direct tick (:mod:`wbc.qp.compiled`, where numba is installed), made now: no tick waits"""

    @property
    def has_direct_tick(self) -> bool:
        """Whether a tick where nothing binds is solved directly (:mod:`wbc.qp.direct`): a fixed base without
        muscles (a floating base's decision is ``(qdd, f)``, a muscle robot's its bounded muscle forces)."""
        return not self.robot.floating_base and self.robot.muscles is None

    @property
    def backend(self) -> Backend | None:
        """The QP backend (None for the closed form); a backend set here whose ``solve`` predates ``start``
        is adapted (:func:`wbc.qp.backends.adapt_backend`)."""
        return self._backend

    @backend.setter
    def backend(self, backend: Backend | None) -> None:
        self._backend = None if backend is None else adapt_backend(backend)

    # -- the stack -------------------------------------------------------
    def add_task(self, task: StackTask, level: int = 0, weight: float = 1.0, name: str | None = None) -> StackTask:
        """Add ``task`` at priority ``level`` (0 highest) with ``weight`` (> 0) inside its level: a motion
        task (``A qdd = b``) or a force task (on a contact's force, floating base).

        ``name`` defaults to the task type and frame (``"frame_position:panda_hand"``);
        names are unique in a stack. Returns the task, bound to the robot.
        """
        level = check_integer("level", level, hint="0 is the highest priority")
        weight = check_number("weight", weight)
        if name is None:
            frame = getattr(task, "frame", None)
            name = task.type_name + (f":{frame}" if frame else "")
            base, k = name, 2
            while name in self._entries:
                name, k = f"{base}#{k}", k + 1
        if name in self._entries:
            raise ConfigurationError(f"a task named {name!r} is already in the stack; names: {list(self._entries)}")
        task.bind(self.robot)
        task.attach(self)
        self._entries[name] = StackEntry(name, task, level, weight)
        return task

    def remove_task(self, name: str) -> StackTask:
        """Take the task called ``name`` out of the stack and return it."""
        entry = self._entries.pop(self._entry(name).name)
        StackEntry.edits += 1
        return entry.task

    def task(self, name: str) -> StackTask:
        """The task called ``name`` (to retarget it live with ``set_target``)."""
        return self._entry(name).task

    def enable(self, name: str) -> None:
        """Bring the task back into the solve; it starts at the next :meth:`build` (which runs its start checks,
        :meth:`~wbc.tasks.base.StackTask.check_start`, e.g. a hybrid task's distance to its surface)."""
        self._entry(name).enabled = True

    def disable(self, name: str) -> None:
        """Leave the task in the stack but out of the solve until :meth:`enable`."""
        entry = self._entry(name)
        entry.enabled = False
        entry.started = False

    @property
    def sensed_frames(self) -> tuple[str, ...]:
        """The frames whose measured wrench (``f_ext``) the enabled tasks read, each once, in stack order."""
        frames: list[str] = []
        for entry in self._entries.values():
            if entry.enabled:
                frames += [f for f in entry.task.sensed_frames() if f not in frames]
        return tuple(frames)

    def set_weight(self, name: str, weight: float) -> None:
        """Set the weight (a finite number > 0) of task ``name`` inside its level; a rejected call (unknown
        task, bad weight) raises and changes nothing."""
        entry = self._entry(name)
        entry.weight = check_number(f"the weight of task {name!r}", weight)

    def set_gains(self, name: str, kp: npt.ArrayLike | None = None, kd: npt.ArrayLike | None = None) -> None:
        """Set the gains ``kp`` [1/s^2] and/or ``kd`` [1/s] of task ``name`` (:meth:`StackTask.set_gains`): each a
        number >= 0 or one per task row, None keeps it. A rejected call (unknown task, a task without that gain,
        a bad gain) raises and changes neither gain."""
        task = self._entry(name).task
        if kp is None and kd is None:
            raise ConfigurationError(f"set_gains({name!r}): give kp, kd or both")
        task.set_gains(kp, kd)

    @property
    def entries(self) -> list[StackEntry]:
        """The stack entries, by level then insertion order."""
        return sorted(self._entries.values(), key=lambda e: e.level)

    def _entry(self, name: str) -> StackEntry:
        try:
            return self._entries[name]
        except KeyError:
            raise TaskError(f"no task named {name!r}; the stack has: {list(self._entries)}") from None

    def set_joint_space(self, command: JointCommand | None = None, compensate: bool = True) -> None:
        """The joint-space command ``u1 = u0 (+ C + G if compensate)`` (Prop. 3, Sect. 2.3.2).

        It acts in the ``N``-orthogonal null space of the tasks. Without this call ``u1 = 0``.
        On a floating base ``C + G`` is its actuated part minus what the contacts carry,
        ``h_a - J_{c,a}^T f_0`` (the static share ``f_0``, see :mod:`wbc.floating`).
        """
        if command is not None:
            command.bind(self.robot)
        self.joint_space = command
        self.compensate = bool(compensate)

    # -- contacts (floating base) ----------------------------------------
    def add_contact(self, contact: Contact, name: str | None = None, t: float | None = None,
                    duration: float = 0.0) -> Contact:
        """Add a contact (floating base only); with ``t`` and ``duration`` its force bounds ramp up
        from zero over ``[t, t + duration]`` [s]."""
        if not self.robot.floating_base:
            raise ConfigurationError(f"contacts are for floating-base robots; {self.robot.name} has a fixed base")
        name = contact.frame if name is None else name
        if name in self._contacts:
            raise ConfigurationError(f"a contact named {name!r} exists already; contacts: {list(self._contacts)}")
        ramp = None if t is None else Ramp(t, duration, rising=True)
        contact.bind(self.robot)
        self._contacts[name] = (contact, ramp)
        return contact

    def remove_contact(self, name: str, t: float | None = None, duration: float = 0.0) -> None:
        """Remove a contact now, or ramp its force bounds down to zero over ``[t, t + duration]`` [s],
        after which it is gone; the ramp keeps the torques from jumping. It is dropped at the first
        :meth:`build` at or after the ramp's end (a replay from an earlier ``t`` does not bring it
        back: add it again)."""
        if name not in self._contacts:
            raise ConfigurationError(f"no contact named {name!r}; contacts: {list(self._contacts)}")
        if t is None:
            self._forget_contact(name, "removed")
            return
        ramp = Ramp(t, duration, rising=False)
        contact, _ = self._contacts[name]
        self._contacts[name] = (contact, ramp)

    def _forget_contact(self, name: str, why: str) -> None:
        """Drop contact ``name``; warn (:class:`~wbc.errors.ContactGoneWarning`) about the enabled
        contact-force tasks on it, which are then left out of the solve."""
        del self._contacts[name]
        orphans = [e.name for e in self._entries.values() if e.enabled and e.task.acts_on_contact(name)]
        if orphans:
            warnings.warn(f"wbc: contact {name!r} {why}; the contact force task(s) {orphans} on it are left out of "
                          f"the solve until a contact named {name!r} is added again (or remove/disable them)",
                          ContactGoneWarning, stacklevel=3)

    def _drop_finished_contacts(self, t: float) -> None:
        """Contacts whose ramp-out has finished at ``t`` are gone (a contact of that name can be added again)."""
        done = [name for name, (_, ramp) in self._contacts.items()
                if ramp is not None and not ramp.rising and ramp.finished(t)]
        for name in done:
            self._forget_contact(name, f"ramped out (at t = {t:g} s)")

    @property
    def contacts(self) -> dict[str, Contact]:
        return {name: c for name, (c, _) in self._contacts.items()}

    def active_contacts(self, t: float) -> list[tuple[str, Contact, float]]:
        """``(name, contact, alpha)`` of the contacts in force at ``t``, ``alpha`` their bound scale."""
        out = []
        for name, (contact, ramp) in self._contacts.items():
            if ramp is None:
                out.append((name, contact, 1.0))
            elif ramp.rising or not ramp.finished(t):
                out.append((name, contact, ramp.alpha(t)))
        return out

    # -- one tick --------------------------------------------------------
    def joint_space_command(self, terms: Terms, t: float) -> Array:
        """``u1`` at this tick, joint torques of shape ``(nv - n_unactuated,)`` (on a floating base: with the
        actuated part of ``C + G``; :func:`wbc.floating.floating_hierarchy` subtracts the contacts' static
        share). The presses of force-controlling tasks are added by :meth:`build` (eq. 40)."""
        u1 = self._zero_u if self.joint_space is None else self.joint_space.compute(terms, t)
        if not self.compensate:
            return u1
        k = self.robot.n_unactuated
        return u1 + (terms.h if k == 0 else terms.h[k:])

    def stack_plan(self) -> StackPlan:
        """The enabled entries by level as they are now (:mod:`wbc.stack_plan`: made again after a change)."""
        plan = self._plan
        if plan is None or plan.edits != StackEntry.edits:
            plan = self._plan = StackPlan(self._entries.values(), StackEntry.edits)
        return plan

    def level_rows(self, terms: Terms, t: float) -> list[_LevelRows]:
        """The rows of every non-empty level at this tick, highest priority first (see :meth:`Task.contribute`)."""
        out = []
        for level in self.stack_plan().levels:
            rows = _LevelRows()
            for task, weight in level:
                task.contribute(rows, terms, t, weight)
            out.append(rows)
        return out

    def task_levels(self, terms: Terms, t: float) -> list[tuple[Array, Array]]:
        """``(A_i, b_i)`` of every non-empty level, highest priority first, weights applied (a level of
        contact-force tasks only has no rows here: they act on the forces, see :mod:`wbc.floating`)."""
        return [stacked(level.motion, self.robot.nv) for level in self.level_rows(terms, t)]

    def build(self, q: npt.ArrayLike, qd: npt.ArrayLike, t: float, f_ext: WrenchReadings | None = None) -> TickProblem:
        """Assemble the tick's problem without solving it (see :class:`TickProblem`); ``f_ext`` the measured
        external wrenches (:mod:`wbc.wrenches`). Every input is checked before anything changes."""
        t = check_real("t", t, "s")
        wrenches = check_wrenches(self.robot, f_ext)
        terms = self.robot.terms(q, qd, wrenches)
        plan = self.stack_plan()
        if plan.needs_start:
            self._start_entries(plan, terms, t)
        if self._contacts:
            self._drop_finished_contacts(t)
        dt = 1.0 / self.rate
        if plan.motion_only and not wrenches:  # (the rows are the tasks' own: no force row, no press, no wrench)
            h, F = terms.h, None
            if not self.robot.floating_base:
                return TickProblem(terms, plan.task_levels(terms, t), self.joint_space_command(terms, t), self.metric,
                                   None, self._joint_limits, dt, None, self._fixed_hierarchy, None)
            motion, u1 = plan.motion_rows(terms, t), self.joint_space_command(terms, t)
            force_rows: list[list[ForceRows]] = [[] for _ in motion]
        else:
            rows = self.level_rows(terms, t)
            u1 = self.joint_space_command(terms, t)
            h, u1 = self._external(terms, rows, u1)
            F = None if h is terms.h else -h
            if not self.robot.floating_base:
                return TickProblem(terms, [stacked(level.motion, self.robot.nv) for level in rows], u1, self.metric,
                                   None, self._joint_limits, dt, None, self._fixed_hierarchy, F)
            motion, force_rows = [level.motion for level in rows], [list(level.forces) for level in rows]
        limit = self.robot.effort_limit if self.torque_limits else None
        problem = TickProblem(terms, [], u1, self.metric, None, self._joint_limits, dt, F=F)
        hierarchy, layout, self._support, problem.task_levels = floating_hierarchy(
            terms, motion, self.active_contacts(t), problem.metric, u1, limit, carry_weight=self.compensate,
            force_levels=force_rows, h=h, joint_limits=self._joint_limits, dt=dt, support=self._support,
        )
        problem.layout, problem.built = layout, hierarchy
        return problem

    def _fixed_hierarchy(self, problem: TickProblem) -> Hierarchy:
        """A fixed base's QP hierarchy over ``u`` (module docstring), or over a muscle robot's forces."""
        terms, task_levels, u1, N = problem.terms, problem.task_levels, problem.u1, problem.metric
        h = -problem.model_force
        bounds = problem.bounds
        if self.robot.muscles is not None:  # over the muscle forces, 0 <= f <= f_max (wbc.muscles)
            return muscle_hierarchy(terms, task_levels, h, N, problem.factor, u1, self.tone, bounds)
        Minv = terms.Minv
        levels = []
        for A, b in task_levels:
            E = A @ Minv
            levels.append(Level(E, b + E @ h))
        inequality = self._inequality
        if bounds is not None:  # qdd = M^-1 (u - h) within [lo, hi]
            v, lo, hi = bounds
            shift = (Minv @ h)[v]
            joint = (Minv[v], lo + shift, hi + shift)
            inequality = joint if inequality is None else tuple(  # type: ignore[assignment]
                np.concatenate([a, b]) for a, b in zip(inequality, joint, strict=True))
        return Hierarchy(levels, N, u1, None, inequality, problem.factor)

    @staticmethod
    def _start_entries(plan: StackPlan, terms: Terms, t: float) -> None:
        """Run the start checks of the plan's entries that have not acted since they were added or enabled
        (all of them, before any is marked started: a failing check changes nothing), with the rows of each motion
        task checked to fit the robot (a task of one's own whose ``A`` is not ``(k, nv)`` and ``b`` not ``(k,)``
        is told here, by name, not by numpy's error in the middle of the solve)."""
        fresh = [e for e in plan.entries if not e.started]
        nv = terms.robot.nv
        for entry in fresh:
            entry.task.check_start(terms, t)
            if isinstance(entry.task, Task):
                A, b = entry.task.compute(terms, t)
                A_shape, b_shape = np.shape(A), np.shape(b)
                if len(A_shape) != 2 or A_shape[1] != nv or b_shape != (A_shape[0],):
                    raise TaskError(f"task {entry.name!r} ({type(entry.task).__name__}) gives rows A of shape "
                                    f"{A_shape} and b of shape {b_shape}; a task's rows are A of shape (k, {nv}) "
                                    "and b of shape (k,), one row a task coordinate, nv columns")
        for entry in fresh:
            entry.started = True
        plan.needs_start = False

    def _external(self, terms: Terms, rows: list[_LevelRows], u1: Array) -> tuple[Array, Array]:
        """The model's ``h - sum J^T f`` (eq. 32) and ``u1`` with the presses (eq. 40) at this tick.

        A press (a force-controlling task, :meth:`~wbc.tasks.base.LevelRows.add_press`) adds ``-J^T w`` to
        ``u1``: the robot pushes so that the environment can push back with ``w``. A modelled press puts
        that reaction ``w`` into the model in place of any measured wrench at its frame; every other
        measured wrench enters the model as it was measured. ``terms.h`` itself when nothing is external."""
        presses = [press for level in rows for press in level.presses]
        if not presses and not terms.wrenches:
            return terms.h, u1
        modelled = {frame for frame, _, is_modelled in presses if is_modelled}
        external = [(frame, w) for frame, w in terms.wrenches.items() if frame not in modelled]
        external += [(frame, w) for frame, w, is_modelled in presses if is_modelled]
        torque = joint_torque(terms, external)
        h = terms.h if torque is None else terms.h - torque
        pushed = joint_torque(terms, [(frame, w) for frame, w, _ in presses])
        if pushed is not None:
            u1 = u1 - pushed[self.robot.n_unactuated:]
        with np.errstate(over="ignore", invalid="ignore"):
            finite = math.isfinite(float(h @ h)) and math.isfinite(float(u1 @ u1))
        if not finite:
            raise StateOverflow("the measured wrenches (f_ext) overflow the model force h - J^T f: they are far "
                                "outside any physical range")
        return h, u1

    def solve(self, q: npt.ArrayLike, qd: npt.ArrayLike, t: float, f_ext: WrenchReadings | None = None) -> TickResult:
        """Solve one tick; the command is always finite (fallback and status on failure)."""
        start = time.perf_counter()
        return self.solve_problem(self.build(q, qd, t, f_ext), start)

    def solve_problem(self, problem: TickProblem, start: float | None = None) -> TickResult:
        """Solve a problem made by :meth:`build` (build and solve are separate steps, so that a tick
        can be inspected, saved with ``problem.hierarchy.save`` and replayed). ``start`` is the
        ``time.perf_counter()`` at which the tick began, for :attr:`deadline` (default: now)."""
        terms, layout = problem.terms, problem.layout
        # the clock runs under a budget only (wbc.budget: a budget's first ticks, as a new controller's, have no
        # estimates yet); a tick without one pays for no checkpoint
        clock = None if self.deadline is None else self._work_clock.tick(
            time.perf_counter() if start is None else start, self.deadline)
        direct: DirectSolution | None = None
        if clock is not None and not clock.go_on("build"):  # the rest of the tick would pass the budget
            x, status, qp_count, message, residuals = terms.h, TickStatus.DEADLINE, 0, "the time budget ran out", None
        elif self.backend is None:
            x = self._closed_form(problem)
            status, qp_count, message = TickStatus.SOLVED, 0, ""
            with np.errstate(over="ignore", invalid="ignore"):
                finite = math.isfinite(x @ x)
            if not finite:
                status, message = TickStatus.FALLBACK, "closed form not finite"
            residuals = None
        elif (direct := self._direct(problem)) is not None:
            self._active_sets.clear()  # as the cascade forgets its working sets where nothing binds
            x, status, qp_count, message, residuals = direct.u, TickStatus.SOLVED, 0, "", direct.residuals
            if clock is not None and not clock.go_on("direct answer"):  # a command late is not sent
                status, message = TickStatus.DEADLINE, "the time budget ran out"
        else:
            if isinstance(self.backend, DaqpBackend):  # (None: a budget removed since leaves no limit behind)
                self.backend.time_limit = None if clock is None else max(clock.left(), 0.0)
            result = solve_cascade(problem.hierarchy, self.cascade, self.backend, self._active_sets, clock)
            x, qp_count, message = result.x, result.qp_count, result.message
            status = _TICK_STATUS[result.status]
            residuals = result.residuals  # E x - e of each level is A qdd - b
        forces: dict[str, Array] = {}
        robot = self.robot
        if status is TickStatus.DEADLINE:
            self.deadline_misses += 1
        if status in (TickStatus.FALLBACK, TickStatus.DEADLINE):
            u = self.fallback_command(terms)
            qdd = (np.full(robot.nv, np.nan) if layout is not None
                   else terms.Minv @ (robot.joint_torques(u) + problem.model_force))
            residuals = None if layout is None else np.full(len(problem.task_levels), np.nan)
        elif layout is not None:
            u, qdd = layout.tau(x), layout.qdd(x)
            forces = {name: x[s] for name, s in layout.forces}
        elif direct is not None:
            u, qdd = direct.u, direct.qdd
        else:
            u = x
            if robot.muscles is not None and self.backend is not None:
                u = robot.muscles.pull(x)  # met to round-off (FEASIBILITY): no muscle is ever asked to push
            qdd = terms.Minv @ (robot.joint_torques(u) + problem.model_force)
        if residuals is None:
            with np.errstate(over="ignore", invalid="ignore"):
                residuals = np.array([math.sqrt(r.dot(r)) for r in (A @ qdd - b for A, b in problem.task_levels)])
        if clock is not None:
            clock.finish()
        return TickResult(u, status, qdd, residuals, qp_count, message, forces, robot.actuator_space)

    def _direct(self, problem: TickProblem) -> DirectSolution | None:
        """A fixed base's tick by :func:`wbc.qp.direct.solve_direct`, where its answer meets every level and every
        bound (to :data:`~wbc.tolerances.FEASIBILITY`): the cascade's answer, in fewer steps. None otherwise, and
        always for a muscle robot (its decision is the muscle forces, bounded by ``0 <= f <= f_max``). The
        model force is the tick's (``-F``, with the external wrenches and presses of eq. 32, in place of ``h``)."""
        kernel = self._direct_kernel  # (made where has_direct_tick, if numba is there)
        if kernel is None and not self.has_direct_tick:
            return None
        terms = problem.terms
        h = terms.h if problem.F is None else -problem.F  # (-(-h) is h, bit for bit)
        if kernel is not None:
            return self._compiled_direct(problem, h, kernel)
        direct = solve_direct(terms.M, h, problem.u1, problem.task_levels, problem.factor, problem.metric_of.name,
                              self.cascade)
        if direct is None:
            return None
        u, qdd = direct.u, direct.qdd
        with np.errstate(over="ignore", invalid="ignore"):
            size = u.dot(u)
            if not math.isfinite(size + qdd.dot(qdd)):
                return None  # the general path says what overflowed
        if self.torque_limits and (  # |u| <= limit, to FEASIBILITY of 1 + |u|
                float(np.maximum.reduce(np.abs(u) - self.robot.effort_limit)) > FEASIBILITY * (1.0 + math.sqrt(size))):
            return None
        if problem.limits is not None and not problem.limits.admits(terms.q, terms.qd, qdd, problem.dt):
            return None
        return direct

    def _compiled_direct(self, problem: TickProblem, h: Array,
                         kernel: Callable[..., tuple[Array, Array, Array] | None]) -> DirectSolution | None:
        """:meth:`_direct` in one call of :func:`wbc.qp.compiled.direct_tick` (numba), with the levels' residuals;
        None for a metric given as a function, as there. The metric is the problem's (the one it was built with)."""
        metric = problem.metric_of
        if metric.is_function:  # the general path factors it
            return None
        S = metric.constant_factor
        terms = problem.terms
        answer = kernel(
            terms.M, h, problem.u1, problem.task_levels, CONSTANT if S is not None else _METRIC_CODES[metric.name],
            terms.M if S is None else S, self.cascade == "lexicographic", DIRECT_RCOND,
            self.robot.effort_limit if self.torque_limits else NONE,
            terms.q, terms.qd, problem.dt, NO_JOINT_LIMITS if problem.limits is None else problem.limits.arrays)
        return None if answer is None else DirectSolution(*answer)

    def tick(self, q: npt.ArrayLike, qd: npt.ArrayLike, t: float, f_ext: WrenchReadings | None = None) -> Array:
        """The motor command ``u``, shape ``(nu,)``, never NaN: joint torques [N m], or a muscle robot's
        muscle forces [N] (:attr:`TickResult.space`). ``f_ext``: the measured external wrenches
        (:mod:`wbc.wrenches`), optional.

        A failed solve returns :meth:`fallback_command` and emits a
        :class:`~wbc.errors.FallbackWarning`; :meth:`solve` gives the status.
        """
        result = self.solve(q, qd, t, f_ext)
        if result.status in (TickStatus.FALLBACK, TickStatus.DEADLINE):
            warnings.warn(f"wbc: tick at t={t} fell back to G(q) - d M qd ({result.status.value}): {result.message}",
                          FallbackWarning, stacklevel=2)
        return result.u

    def oracle(self, q: npt.ArrayLike, qd: npt.ArrayLike, t: float, f_ext: WrenchReadings | None = None) -> Array:
        """The closed form for the same stack, metric, cascade and state (no inequalities): the motor
        command ``u`` (on a floating base, ``tau`` of the equality-constrained closed form; for muscles,
        their forces without the bounds ``0 <= f <= f_max``, which may be negative)."""
        problem = self.build(q, qd, t, f_ext)
        x = self._closed_form(problem)
        return x if problem.layout is None else problem.layout.tau(x)

    def _closed_form(self, problem: TickProblem) -> Array:
        """Fixed base: the paper's laws in ``u``. Floating base and muscles: the equality-constrained closed form
        of the hierarchy in ``x = (qdd, f)`` or the muscle forces (:func:`wbc.oracle.hierarchy_closed_form`)."""
        terms = problem.terms
        if problem.layout is not None or self.robot.muscles is not None:
            h = problem.hierarchy
            eq = (h.equality.E, h.equality.e) if h.equality is not None else None
            return closed_form.hierarchy_closed_form(h.cost, h.reference, eq, h.levels, self.cascade)
        law = closed_form.gauss_cascade if self.cascade == "gauss" else closed_form.lexicographic_cascade
        return law(terms.M, problem.model_force, problem.task_levels, problem.metric, problem.u1)

    def task_errors(self, problem: TickProblem, result: TickResult, t: float) -> dict[str, float]:
        """The error norm of every enabled entry at a solved tick (:meth:`StackTask.error_at`): a motion
        task's ``|x_d(t) - x|``, a force task's ``|f_ref - f|``; NaN where it is not known (a force task whose
        contact is not in force, or a tick that fell back). ``problem`` and ``result`` are the tick's."""
        readings: ForceReadings = {}
        layout = problem.layout
        if layout is not None and result.forces:
            nv = layout.nv
            readings = {name: (result.forces[name], layout.static_forces[s.start - nv : s.stop - nv])
                        for name, s in layout.forces if name in result.forces}
        out: dict[str, float] = {}
        for entry in self._entries.values():
            if entry.enabled:
                error = entry.task.error_at(problem.terms, t, readings)
                out[entry.name] = math.nan if error is None else math.sqrt(float(error @ error))
        return out

    def fallback_command(self, terms: Terms) -> Array:
        """``G(q) - d M qd``: gravity compensation and inertia-scaled damping, within the torque limits
        (on a floating base, its actuated part; for muscles, the forces in ``[0, f_max]`` whose torque is
        nearest it)."""
        k = self.robot.n_unactuated
        u: Array = (terms.g - self.fallback_damping * (terms.M @ terms.qd))[k:]
        if self.robot.muscles is not None:
            return self.robot.muscles.forces_for(u)
        if self.torque_limits:
            u = np.clip(u, -self.robot.effort_limit, self.robot.effort_limit)
        return u


_METRIC_CODES = {"M^-1": M_INVERSE, "M^-2": M_INVERSE_SQUARED}


def _check_tone(robot: Robot, tone: npt.ArrayLike | None) -> Array:
    """``tone`` as one force >= 0 per muscle [N] (zeros when None; empty for a robot without muscles)."""
    if robot.muscles is None:
        return np.zeros(0)
    nm = robot.muscles.count
    if tone is None:
        return np.zeros(nm)
    arr = np.atleast_1d(as_array("tone", tone, ConfigurationError))
    if arr.shape == (1,):
        arr = np.full(nm, arr[0])
    if arr.shape != (nm,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ConfigurationError(f"tone must be one force >= 0 [N] or {nm} of them (one per muscle: "
                                 f"{', '.join(robot.muscles.names)}), got {tone!r}")
    return arr
