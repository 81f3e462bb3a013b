"""The task abstraction: a task turns a tick's :class:`~wbc.robot.Terms` into ``A qdd = b``.

Every task here is a holonomic task function ``e(q, t) = 0`` made an attractor
by eq. (9) of the paper, ``edd + Kd ed + Kp e = 0``; with ``ed = J qd`` and
``edd = J qdd + Jdot qd`` this is the equality

.. math:: A \\ddot q = b, \\quad A = J, \\quad
          b = \\ddot x_d + K_d (\\dot x_d - J \\dot q) + K_p (x_d \\ominus x) - \\dot J \\dot q .

Gains live on the task; level and weight live on the stack entry
(:meth:`wbc.Controller.add_task`), so one task object can join several stacks.
A task holds no per-tick state: :meth:`Task.compute` is a function of
``(terms, t)`` and of the task's configuration (gains, target).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from wbc.errors import TaskError, check_gain
from wbc.robot import Robot, Terms

Array = npt.NDArray[np.float64]


class TaskRows(NamedTuple):
    """A task's equality at one tick: ``A`` of shape ``(k, nv)`` and ``b`` of shape ``(k,)``."""

    A: Array
    b: Array


class Task(ABC):
    """Base class: gains ``kp`` [1/s^2] and ``kd`` [1/s], scalars or one per task row."""

    #: number of rows of ``A``
    dim: int
    #: the registry name used in YAML stacks
    type_name: str = ""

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

    def attractor(self, xdd_d: Array, xd_d: Array, xd: Array, error: Array, drift: Array) -> Array:
        """``b = xdd_d + Kd (xd_d - xd) + Kp error - drift`` (eq. 9 with eq. 28)."""
        return xdd_d + self.kd * (xd_d - xd) + self.kp * error - drift

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dim={self.dim})"


class JointCommand(ABC):
    """A joint-space motor command ``u0(q, qd, t)`` of shape ``(nu,)`` (the paper's Sect. 2.3.2)."""

    type_name: str = ""

    @abstractmethod
    def bind(self, robot: Robot) -> None:
        """Check the command against ``robot``; raises if it does not fit."""

    @abstractmethod
    def compute(self, terms: Terms, t: float) -> Array:
        """The command ``u0`` [N m] at this tick."""
