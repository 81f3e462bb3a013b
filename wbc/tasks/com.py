"""Centre-of-mass task."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError, TaskError
from wbc.robot import Terms
from wbc.tasks.base import Array, Task, TaskRows
from wbc.tasks.frame import _as_trajectory
from wbc.trajectories import Trajectory

#: the CoM axes a task may track, by letter
AXES = "xyz"


class CoM(Task):
    """Track a CoM position ``c_d(t)`` [m], world axes, or some of its axes (``axes="xy"`` tracks the
    horizontal position only, ``"z"`` the height; the target is still a full 3D position).

    ``A = S J_com``, ``b = S (cdd_d + Kd (cd_d - J_com qd) + Kp (c_d - c) - Jdot_com qd)``, ``S`` the rows of ``axes``.
    """

    type_name = "com"

    def __init__(self, kp: npt.ArrayLike, kd: npt.ArrayLike, axes: str = AXES) -> None:
        if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes) or list(axes) != sorted(axes):
            raise ConfigurationError(f"CoM axes must be distinct letters of 'xyz' in order (e.g. 'xy', 'z'), "
                                     f"got {axes!r}")
        super().__init__(kp, kd, len(axes))
        self.axes = axes
        self._rows = np.array([AXES.index(a) for a in axes])
        self.target: Trajectory | None = None

    def set_target(self, target: Trajectory | npt.ArrayLike) -> None:
        """A trajectory of CoM positions, or a constant position [m] (3D, whatever ``axes``)."""
        self.target = _as_trajectory(target, 3)

    def error(self, terms: Terms, t: float) -> Array:
        """``c_d(t) - c`` on ``axes`` [m]."""
        self._bound(terms)
        if self.target is None:
            raise TaskError("CoM has no target; call set_target first")
        error: Array = (self.target.sample(t).position - terms.com())[self._rows]
        return error

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        if self.target is None:
            raise TaskError("CoM has no target; call set_target first")
        ref = self.target.sample(t)
        J = terms.com_jacobian()
        rows = self._rows
        if rows.size < 3:
            J = J[rows]
            b = self.attractor(ref.acceleration[rows], ref.velocity[rows], J @ terms.qd,
                               (ref.position - terms.com())[rows], terms.com_drift()[rows])
        else:
            b = self.attractor(ref.acceleration, ref.velocity, J @ terms.qd, ref.position - terms.com(),
                               terms.com_drift())
        return TaskRows(J, b)
