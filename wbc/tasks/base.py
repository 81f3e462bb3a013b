"""The task abstractions: motion tasks ``A qdd = b``, force tasks on the contact forces, joint-space commands.

A motion :class:`Task` turns a tick's :class:`~wbc.robot.Terms` into ``A qdd = b``.

Every task here is a holonomic task function ``e(q, t) = 0`` made an attractor
by eq. (9) of the paper, ``edd + Kd ed + Kp e = 0``; with ``ed = J qd`` and
``edd = J qdd + Jdot qd`` this is the equality

.. math:: A \\ddot q = b, \\quad A = J, \\quad
          b = \\ddot x_d + K_d (\\dot x_d - J \\dot q) + K_p (x_d \\ominus x) - \\dot J \\dot q .

Gains live on the task; level and weight live on the stack entry
(:meth:`wbc.Controller.add_task`), so one task object can join several stacks.
A task holds no per-tick state: :meth:`Task.compute` is a function of
``(terms, t)`` and of the task's configuration (gains, target).

A :class:`ForceTask` acts on a contact's force ``f_c`` (a variable of the floating-base QP, see
:mod:`wbc.floating`), never on ``qdd``: its rows are ``f_c = f_ref``. Both kinds are a :class:`StackTask`: they
join a level of a stack the same way (:meth:`~wbc.Controller.add_task`) and each hands its rows to the
level by :meth:`StackTask.contribute`, so the controller never asks which kind it has.

Every concrete class is registered in :data:`wbc.registry.TASKS` (or :data:`~wbc.registry.JOINT_SPACES`)
with its YAML form: ``type_name``, ``summary``, ``parameters``, ``from_spec`` and ``to_spec``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING, ClassVar, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError, TaskError, check_gain
from wbc.qp.kernels import NONE, compiled_module
from wbc.registry import BuildContext, Param
from wbc.robot import Robot, Terms
from wbc.spec import Node

if TYPE_CHECKING:
    from wbc.controller import Controller

Array = npt.NDArray[np.float64]


class TaskRows(NamedTuple):
    """A task's equality at one tick: ``A`` of shape ``(k, nv)`` and ``b`` of shape ``(k,)``."""

    A: Array
    b: Array


class LevelRows(Protocol):
    """What a level collects from its tasks at one tick (see :meth:`StackTask.contribute`)."""

    def add_motion(self, rows: TaskRows, weight: float) -> None:
        """Rows ``A qdd = b`` with their weight in the level."""

    def add_force(self, task: ForceTask, weight: float) -> None:
        """Rows ``f_c = f_ref`` of a force task, assembled where the force variables are known."""

    def add_press(self, frame: int, reaction: Array, modelled: bool) -> None:
        """A task controlling a force at ``frame`` (by index): the robot presses so that the environment pushes
        back with the wrench ``reaction`` (on the robot, world axes, at the frame's origin [N, N m]); the
        joint-space command gets ``-J^T reaction`` (eq. 40). ``modelled``: the model's force ``F`` expects that
        reaction (eq. 32 with the contact force the task makes), in place of a measured wrench at the frame."""


ForceReadings = Mapping[str, tuple[Array, Array]]
"""each contact's force at a tick and its static share, ``{contact: (f, f_0)}``, in the contact frame"""


class StackTask(ABC):
    """What every entry of a stack is, motion or force task: a registered type with a YAML form, that hands
    its rows to its level (:meth:`contribute`) and says how far it is from its target (:meth:`error_at`)."""

    #: the registry name used in YAML stacks
    type_name: ClassVar[str] = ""
    #: one line for ``wbc tasks``
    summary: ClassVar[str] = ""
    #: the keys of the YAML form (see :mod:`wbc.registry`)
    parameters: ClassVar[tuple[Param, ...]] = ()
    #: the unit of the task's error (``m``, ``rad``, ``N``, ...)
    unit: ClassVar[str] = ""

    @abstractmethod
    def bind(self, robot: Robot) -> None:
        """Resolve names (frames, joints) against ``robot``; raises if any is unknown."""

    @abstractmethod
    def contribute(self, rows: LevelRows, terms: Terms, t: float, weight: float) -> None:
        """Hand this task's rows to its level at this tick."""

    @abstractmethod
    def error_at(self, terms: Terms, t: float, forces: ForceReadings) -> Array | None:
        """The task's error at a tick, in its unit (None where it cannot be known: a force task whose
        contact is not in force, or a tick that fell back)."""

    def trace(self, terms: Terms, t: float) -> tuple[Array, Array] | None:
        """The task's value and its target at this tick, in task units, for logs and plots (None for a task
        without a point-like value, such as an orientation or a force)."""
        return None

    def attach(self, controller: Controller) -> None:  # noqa: B027 (most tasks have nothing to check)
        """Check that the task fits ``controller`` beyond its robot (called by ``add_task``)."""

    def acts_on_contact(self, name: str) -> bool:
        """True for a task on the force of contact ``name``."""
        return False

    def sensed_frames(self) -> tuple[str, ...]:
        """The frames whose measured external wrench (``f_ext``, :mod:`wbc.wrenches`) this task reads."""
        return ()

    def check_start(self, terms: Terms, t: float) -> None:  # noqa: B027 (most tasks start anywhere)
        """Check that the task can start acting in this state (called at the first build after it is added or
        enabled; raising leaves it not started, and the build changes nothing)."""

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> StackTask:
        """Build the task from its YAML mapping (see :mod:`wbc.registry`)."""
        raise ConfigurationError(f"task {cls.__name__} has no stack-file form")

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        """Retarget the task from the ``target`` key of ``node``, in the form its YAML mapping gives it (the one
        :meth:`from_spec` reads: ``initial`` is the task's value at ``q_rest``). A target that is not valid raises
        (:class:`~wbc.spec.SpecError` naming the key) and leaves the task's own."""
        raise ConfigurationError(f"task {type(self).__name__} has no target of a stack-file form")

    def set_gains(self, kp: npt.ArrayLike | None = None, kd: npt.ArrayLike | None = None) -> None:
        """Change the task's gains ``kp`` [1/s^2] and ``kd`` [1/s] (None keeps one); a task without gains raises."""
        raise ConfigurationError(f"task {type(self).__name__} has no gains")

    def to_spec(self) -> dict[str, object]:
        """The YAML mapping :meth:`from_spec` reads back (``type`` included)."""
        raise ConfigurationError(f"task {type(self).__name__} has no stack-file form")


class Task(StackTask):
    """Base class of the motion tasks: gains ``kp`` [1/s^2] and ``kd`` [1/s], scalars or one per task row."""

    #: number of rows of ``A``
    dim: int
    #: the gains the task's attractor uses (the ones :meth:`set_gains` changes)
    gains: ClassVar[tuple[str, ...]] = ("kp", "kd")

    def __init__(self, kp: npt.ArrayLike, kd: npt.ArrayLike, dim: int) -> None:
        self.dim = dim
        self.kp = check_gain("kp", kp, dim)
        self.kd = check_gain("kd", kd, dim)
        self.robot: Robot | None = None

    def bind(self, robot: Robot) -> None:
        """Resolve names (frames, joints) against ``robot``; raises if any is unknown."""
        self.robot = robot

    def _bound(self, terms: Terms | None = None) -> Robot:
        """The robot this task is bound to; raises if it is unbound or ``terms`` are another robot's."""
        if self.robot is None:
            raise TaskError(f"{type(self).__name__} is not bound to a robot; add it to a Controller first")
        if terms is not None and terms.robot is not self.robot:
            raise TaskError(f"{type(self).__name__} is bound to {self.robot.name!r}, not to {terms.robot.name!r}")
        return self.robot

    @abstractmethod
    def compute(self, terms: Terms, t: float) -> TaskRows:
        """``(A, b)`` of this task at the tick's state and time ``t`` [s]."""

    @abstractmethod
    def error(self, terms: Terms, t: float) -> Array:
        """The task error ``x_d(t) - x`` (on the task's manifold), shape ``(dim,)``, in task units."""

    def set_gains(self, kp: npt.ArrayLike | None = None, kd: npt.ArrayLike | None = None) -> None:
        """``kp`` [1/s^2] and ``kd`` [1/s], each a number >= 0 or one per row (None keeps it); both are checked
        before either changes, and a gain the task does not use (:attr:`gains`) is refused."""
        unused = [name for name, gain in (("kp", kp), ("kd", kd)) if gain is not None and name not in self.gains]
        if unused:
            raise ConfigurationError(f"{type(self).__name__} has no gain {unused[0]}; its gains: "
                                     f"{', '.join(self.gains)}")
        new_kp = self.kp if kp is None else check_gain("kp", kp, self.dim)
        new_kd = self.kd if kd is None else check_gain("kd", kd, self.dim)
        self.kp, self.kd = new_kp, new_kd

    def attractor(self, xdd_d: Array, xd_d: Array, xd: Array, error: Array, drift: Array | float) -> Array:
        """``b = xdd_d + Kd (xd_d - xd) + Kp error - drift`` (eq. 9 with eq. 28): of float vectors of the task's
        size, in one compiled call where numba runs (:func:`wbc.qp.compiled.attractor`, the same floats where they
        are finite); numpy's otherwise."""
        return self.tracking(xdd_d, xd_d, xd, error, NONE, drift)

    def tracking(self, xdd_d: Array, xd_d: Array, xd: Array, x_d: Array, x: Array, drift: Array | float) -> Array:
        """:meth:`attractor` of the error ``x_d - x`` (a vector space's: the subtraction is the kernel's, the same
        floats; ``x`` empty: the error ``x_d`` as it is)."""
        kernels = compiled_module()
        if kernels is not None:
            try:
                b = np.empty(len(xdd_d))
                kernels.attractor(xdd_d, xd_d, xd, x_d, x, drift, self.kp, self.kd, b)
                return b
            except (TypeError, ValueError):  # (not float vectors of one size: numpy broadcasts them)
                pass
        error = x_d if np.size(x) == 0 else x_d - x
        return xdd_d + self.kd * (xd_d - xd) + self.kp * error - drift

    def contribute(self, rows: LevelRows, terms: Terms, t: float, weight: float) -> None:
        """Hand this task's rows ``A qdd = b`` to its level."""
        rows.add_motion(self.compute(terms, t), weight)

    def error_at(self, terms: Terms, t: float, forces: ForceReadings) -> Array | None:
        return self.error(terms, t)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dim={self.dim})"


def index_view(indices: npt.NDArray[np.intp]) -> slice | npt.NDArray[np.intp]:
    """``indices`` (from 0 up) as a slice where they are increasing by one, else as they are: an array read through
    the slice is a view, not numpy's copy by an index array (the same floats; rows of a matrix in a tenth of the
    time, a vector's entries in two thirds)."""
    if indices.size and indices[0] >= 0 and bool(np.all(np.diff(indices) == 1)):
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices


def gain_spec(values: Array) -> float | list[float]:
    """A gain for a YAML file: one number when every row has the same, else the list."""
    return float(values[0]) if np.all(values == values[0]) else values.tolist()


class ForceTask(StackTask):
    """Base class of the tasks on a contact's force ``f_c`` (floating base): rows ``f_c = f_ref``.

    The rows act on the QP's force variables, assembled by :mod:`wbc.floating` from :meth:`reference`; a
    contact not in force at a tick contributes none. ``f_ref`` is in the contact frame: a wrench
    ``(f, tau)`` [N, N m] for a 6D contact, a force [N] for a point contact.
    """

    unit: ClassVar[str] = "N, N m"

    def __init__(self, contact: str) -> None:
        self.contact = contact
        self.robot: Robot | None = None

    def bind(self, robot: Robot) -> None:
        if not robot.floating_base:
            raise TaskError(f"a contact force task needs a floating base with contacts; {robot.name} has a fixed base")
        self.robot = robot

    def attach(self, controller: Controller) -> None:
        """The contact must be in ``controller``."""
        if self.contact not in controller.contacts:
            raise ConfigurationError(f"contact force task: no contact named {self.contact!r}; contacts: "
                                     f"{list(controller.contacts)} (add the contact first)")

    def acts_on_contact(self, name: str) -> bool:
        return self.contact == name

    def contribute(self, rows: LevelRows, terms: Terms, t: float, weight: float) -> None:
        rows.add_force(self, weight)

    @abstractmethod
    def reference(self, static: Array) -> Array:
        """``f_ref`` given the contact's static share ``f_0`` (its least-norm share of the weight)."""

    def error(self, force: Array, static: Array) -> Array:
        """``f_ref - f_c`` [N, N m] for the contact's force ``force`` of a tick."""
        return self.reference(static) - force

    def error_at(self, terms: Terms, t: float, forces: ForceReadings) -> Array | None:
        reading = forces.get(self.contact)
        return None if reading is None else self.error(*reading)


class JointCommand(ABC):
    """A joint-space motor command ``u0(q, qd, t)`` of shape ``(nu,)`` (the paper's Sect. 2.3.2)."""

    type_name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    parameters: ClassVar[tuple[Param, ...]] = ()

    @abstractmethod
    def bind(self, robot: Robot) -> None:
        """Check the command against ``robot``; raises if it does not fit."""

    @abstractmethod
    def compute(self, terms: Terms, t: float) -> Array:
        """The command ``u0`` [N m] at this tick."""

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> JointCommand:
        raise ConfigurationError(f"joint-space command {cls.__name__} has no stack-file form")

    def to_spec(self) -> dict[str, object]:
        raise ConfigurationError(f"joint-space command {type(self).__name__} has no stack-file form")
