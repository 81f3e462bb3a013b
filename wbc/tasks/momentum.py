"""Angular momentum about the centre of mass."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from wbc.registry import TASKS, BuildContext, Param, TargetContext
from wbc.robot import Terms
from wbc.spec import Node
from wbc.tasks.base import Array, Task, TaskRows, gain_spec
from wbc.tasks.frame import _as_trajectory
from wbc.trajectories import Constant, Trajectory, read_target, target_spec


@TASKS.register
class AngularMomentum(Task):
    """Track the angular momentum about the CoM, ``L = A_g,ang qd`` [kg m^2/s], world axes.

    A momentum is a rate, so the attractor is first order: ``Ldot = Ldot_d + Kd (L_d - L)``, i.e.
    ``A = A_g,ang`` and ``b = Ldot_d + Kd (L_d - A qd) - (Adot_g qd)_ang``. ``kd`` [1/s]; the target
    defaults to zero (the usual damping of whole-body spin).
    """

    type_name = "angular_momentum"
    summary = "the angular momentum about the CoM follows a target (first order; default zero)"
    unit = "kg m^2/s"
    gains = ("kd",)
    parameters = (Param("kd", "gain, 1 or 3 numbers", "1/s"),
                  Param("target", "trajectory, 3D (its velocity is the rate)", "kg m^2/s", [0.0, 0.0, 0.0]))

    def __init__(self, kd: npt.ArrayLike) -> None:
        super().__init__(0.0, kd, 3)
        self.target: Trajectory = Constant(np.zeros(3))

    def set_target(self, target: Trajectory | npt.ArrayLike) -> None:
        """A trajectory of angular momenta (its ``velocity`` is the rate ``Ldot_d``), or a constant [kg m^2/s]."""
        self.target = _as_trajectory(target, 3)

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> AngularMomentum:
        task = cls(node.gain("kd", 3))
        task.set_target_from_spec(node, context)
        return task

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        self.set_target(read_target(node, "target", TargetContext(3, np.zeros(3))))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "kd": gain_spec(self.kd), "target": target_spec(self.target)}

    def error(self, terms: Terms, t: float) -> Array:
        """``L_d(t) - L`` [kg m^2/s]."""
        self._bound(terms)
        return self.target.sample(t).position - terms.centroidal_matrix()[3:] @ terms.qd

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        ref = self.target.sample(t)
        A = terms.centroidal_matrix()[3:]
        b = ref.velocity + self.kd * (ref.position - A @ terms.qd) - terms.centroidal_drift()[3:]
        return TaskRows(A, b)
