"""Centre-of-mass task."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError, TaskError
from wbc.registry import TASKS, BuildContext, Param, TargetContext
from wbc.robot import Terms
from wbc.spec import Node
from wbc.tasks.base import Array, Task, TaskRows, gain_spec, index_view
from wbc.tasks.frame import _as_trajectory
from wbc.trajectories import Trajectory, read_target, target_spec

#: the CoM axes a task may track, by letter
AXES = "xyz"
#: the ``axes`` a ``com`` task may track
AXES_CHOICES = ("xyz", "xy", "xz", "yz", "x", "y", "z")


@TASKS.register

class CoM(Task):
    """Track a CoM position ``c_d(t)`` [m], world axes, or some of its axes (``axes="xy"`` tracks the
    horizontal position only, ``"z"`` the height; the target is still a full 3D position).

    ``A = S J_com``, ``b = S (cdd_d + Kd (cd_d - J_com qd) + Kp (c_d - c) - Jdot_com qd)``, ``S`` the rows of ``axes``.
    """

    type_name = "com"
    summary = "the centre of mass (or some of its axes) follows a 3D target"
    unit = "m"
    parameters = (Param("kp", "gain, 1 or len(axes) numbers", "1/s^2"),
                  Param("kd", "gain, 1 or len(axes) numbers", "1/s"),
                  Param("target", "trajectory, 3D", "m", "initial"),
                  Param("axes", "one of " + ", ".join(AXES_CHOICES), "", "xyz"))

    def __init__(self, kp: npt.ArrayLike, kd: npt.ArrayLike, axes: str = AXES) -> None:
        if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes) or list(axes) != sorted(axes):
            raise ConfigurationError(f"CoM axes must be distinct letters of 'xyz' in order (e.g. 'xy', 'z'), "
                                     f"got {axes!r}")
        super().__init__(kp, kd, len(axes))
        self.axes = axes
        self._rows = index_view(np.array([AXES.index(a) for a in axes]))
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

    def trace(self, terms: Terms, t: float) -> tuple[Array, Array] | None:
        """The CoM and its target [m] (all three axes)."""
        if self.target is None:
            return None
        return terms.com().copy(), self.target.sample(t).position

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> CoM:
        axes = node.choice("axes", AXES_CHOICES, "xyz")
        task = cls(node.gain("kp", len(axes)), node.gain("kd", len(axes)), axes)
        task.set_target_from_spec(node, context)
        return task

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        self.set_target(read_target(node, "target", TargetContext(3, context.initial.com().copy())))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "kp": gain_spec(self.kp), "kd": gain_spec(self.kd), "axes": self.axes,
                "target": target_spec(self.target)}

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        if self.target is None:
            raise TaskError("CoM has no target; call set_target first")
        ref = self.target.sample(t)
        J = terms.com_jacobian()
        rows = self._rows
        if self.dim < 3:
            J = J[rows].copy()  # (a row view has another layout for BLAS, which sums J qd in another order)
            b = self.attractor(ref.acceleration[rows], ref.velocity[rows], J.dot(terms.qd),
                               (ref.position - terms.com())[rows], terms.com_drift()[rows])
        else:
            b = self.tracking(ref.acceleration, ref.velocity, J.dot(terms.qd), ref.position, terms.com(),
                              terms.com_drift())
        return TaskRows(J, b)
