"""Centre-of-mass task."""

from __future__ import annotations

import numpy.typing as npt

from wbc.errors import TaskError
from wbc.robot import Terms
from wbc.tasks.base import Array, Task, TaskRows
from wbc.tasks.frame import _as_trajectory
from wbc.trajectories import Trajectory


class CoM(Task):
    """Track a CoM position ``c_d(t)`` [m], world axes.

    ``A = J_com``, ``b = cdd_d + Kd (cd_d - J_com qd) + Kp (c_d - c) - Jdot_com qd``.
    """

    type_name = "com"

    def __init__(self, kp: npt.ArrayLike, kd: npt.ArrayLike) -> None:
        super().__init__(kp, kd, 3)
        self.target: Trajectory | None = None

    def set_target(self, target: Trajectory | npt.ArrayLike) -> None:
        """A trajectory of CoM positions, or a constant position [m]."""
        self.target = _as_trajectory(target, 3)

    def error(self, terms: Terms, t: float) -> Array:
        """``c_d(t) - c`` [m]."""
        self._bound(terms)
        if self.target is None:
            raise TaskError("CoM has no target; call set_target first")
        return self.target.sample(t).position - terms.com()

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        if self.target is None:
            raise TaskError("CoM has no target; call set_target first")
        ref = self.target.sample(t)
        J = terms.com_jacobian()
        b = self.attractor(ref.acceleration, ref.velocity, J @ terms.qd, ref.position - terms.com(), terms.com_drift())
        return TaskRows(J, b)
