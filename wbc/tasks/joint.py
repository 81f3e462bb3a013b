"""Joint-space tasks: :class:`JointTrajectory` (eqs. 15-17) and :class:`Posture`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import ShapeError, TaskError
from wbc.robot import Robot, Terms
from wbc.tasks.base import Array, JointCommand, Task, TaskRows
from wbc.trajectories import Constant, Trajectory


class JointTrajectory(Task):
    """Track ``q_d(t)`` on some joints: ``A = S_j`` (rows of the identity), eq. (16), and

    ``b = qdd_d + Kd (qd_d - qd) + Kp (q_d - q)``, eq. (17) (with the sign of
    eq. (15); ``q_d - q`` is ``pin.difference`` on the configuration manifold).

    ``joints`` names the tracked joints (default: every actuated joint); the
    trajectory gives their configuration values in order (one value per
    revolute or prismatic joint) [rad or m].
    """

    type_name = "joint_trajectory"

    def __init__(
        self,
        trajectory: Trajectory,
        kp: npt.ArrayLike,
        kd: npt.ArrayLike,
        joints: Sequence[str] | None = None,
    ) -> None:
        self.joints = None if joints is None else tuple(joints)
        self.trajectory = trajectory
        super().__init__(kp, kd, trajectory.dim)

    def bind(self, robot: Robot) -> None:
        joints = self.joints if self.joints is not None else robot.joint_names
        v_idx = robot.velocity_indices(joints)
        q_idx = robot.configuration_indices(joints)
        if q_idx.size != v_idx.size:
            raise TaskError(f"{type(self).__name__} supports joints with nq == nv only; {joints} are not")
        if self.trajectory.dim != v_idx.size:
            raise ShapeError(
                f"{type(self).__name__}: the target has {self.trajectory.dim} values but "
                f"{len(joints)} joints ({v_idx.size} DOF) are tracked"
            )
        self._v_idx, self._q_idx = v_idx, q_idx
        self._A = np.eye(robot.nv)[v_idx]
        self._q_full = robot.q_neutral.copy()
        super().bind(robot)

    def set_target(self, trajectory: Trajectory | npt.ArrayLike) -> None:
        """A new reference (a trajectory, or a constant vector) of the same size."""
        traj = trajectory if isinstance(trajectory, Trajectory) else Constant(trajectory)
        if self.robot is not None and traj.dim != self._v_idx.size:
            raise ShapeError(f"target must have {self._v_idx.size} values, got {traj.dim}")
        self.trajectory = traj

    def error(self, terms: Terms, t: float) -> Array:
        """``q_d(t) - q`` on the tracked joints (manifold difference)."""
        robot = self._bound(terms)
        q_full = self._q_full
        q_full[:] = terms.q
        q_full[self._q_idx] = self.trajectory.sample(t).position
        return np.asarray(pin.difference(robot.model, terms.q, q_full)[self._v_idx])

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        ref = self.trajectory.sample(t)
        err = self.error(terms, t)
        b = self.attractor(ref.acceleration, ref.velocity, terms.qd[self._v_idx], err, 0.0 * err)
        return TaskRows(self._A, b)


class Posture(JointTrajectory):
    """Hold a constant posture ``target`` on ``joints`` (default all actuated joints)."""

    type_name = "posture"

    def __init__(
        self,
        target: npt.ArrayLike,
        kp: npt.ArrayLike,
        kd: npt.ArrayLike,
        joints: Sequence[str] | None = None,
    ) -> None:
        super().__init__(Constant(target), kp, kd, joints)


class RestPosture(JointCommand):
    """Joint-space PD towards a rest posture, scaled by the inertia (paper Sect. 4):

    ``u0 = M (Kp0 (q_rest - q) - Kd0 qd)`` [N m], with ``Kp0`` [1/s^2], ``Kd0`` [1/s].
    """

    type_name = "rest_posture"

    def __init__(self, q_rest: npt.ArrayLike, kp: float, kd: float) -> None:
        self.q_rest = np.asarray(q_rest, dtype=float)
        if not (np.isfinite(kp) and np.isfinite(kd) and kp >= 0 and kd >= 0):
            raise TaskError(f"RestPosture gains must be finite and >= 0, got kp={kp}, kd={kd}")
        self.kp = float(kp)
        self.kd = float(kd)
        self._robot: Robot | None = None

    def bind(self, robot: Robot) -> None:
        self.q_rest = robot.check_q(self.q_rest, "q_rest")
        self._robot = robot

    def compute(self, terms: Terms, t: float) -> Array:
        robot = terms.robot
        acc = self.kp * pin.difference(robot.model, terms.q, self.q_rest) - self.kd * terms.qd
        k = robot.n_unactuated
        acc[:k] = 0.0  # a floating base is not pulled to a rest pose: only the joints are
        u0: Array = terms.M @ acc
        return u0[k:]
