"""Joint-space tasks (:class:`JointTrajectory`, eqs. 15-17, and :class:`Posture`) and the joint-space
commands (:class:`RestPosture`, :class:`GravityCompensation`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import ConfigurationError, ShapeError, TaskError, WbcError, check_number
from wbc.qp.kernels import NONE, floating_kernels
from wbc.registry import JOINT_SPACES, TASKS, BuildContext, Param, TargetContext
from wbc.robot import Robot, Terms
from wbc.spec import Node
from wbc.tasks.base import Array, JointCommand, Task, TaskRows, gain_spec, index_view
from wbc.trajectories import Constant, Trajectory, read_target, target_spec

JOINTS = Param("joints", "list of joint names", "", "every actuated joint")


def _joint_rest(node: Node, context: BuildContext) -> tuple[list[str] | None, Array]:
    """The node's ``joints`` (None: all) and ``q_rest`` on them (their ``rest`` target)."""
    joints = node.strings("joints")
    try:
        return joints, _rest(context.robot, joints)
    except WbcError as exc:
        raise node.error("joints", str(exc)) from None


def _rest(robot: Robot, joints: Sequence[str] | None) -> Array:
    """``q_rest`` on ``joints`` (None: every actuated joint)."""
    rest: Array = robot.q_rest[robot.configuration_indices(list(robot.joint_names if joints is None else joints))]
    return rest


def _posture(node: Node, rest: Array) -> Array:
    """A posture target: ``rest``, or one value per joint."""
    return rest if node.raw("target", "rest") == "rest" else node.vector("target", rest.size)


@TASKS.register

class JointTrajectory(Task):
    """Track ``q_d(t)`` on some joints: ``A = S_j`` (rows of the identity), eq. (16), and

    ``b = qdd_d + Kd (qd_d - qd) + Kp (q_d - q)``, eq. (17) (with the sign of
    eq. (15); the tracked joints' configurations are vectors, ``nq == nv``, where ``q_d - q`` on the
    configuration manifold, pinocchio's ``difference``, is the subtraction).

    ``joints`` names the tracked joints (default: every actuated joint); the
    trajectory gives their configuration values in order (one value per
    revolute or prismatic joint) [rad or m].
    """

    type_name = "joint_trajectory"
    summary = "the joints follow a trajectory q_d(t) (eqs. 15-17; A = I is inverse dynamics, eq. 18)"
    unit = "rad"
    parameters = (Param("kp", "gain, 1 or one per joint", "1/s^2"), Param("kd", "gain, 1 or one per joint", "1/s"),
                  JOINTS, Param("target", "trajectory over the joints", "rad or m"))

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
        twice = sorted({j for j in joints if list(joints).count(j) > 1})
        if twice:
            raise ConfigurationError(f"{type(self).__name__}: joints {twice} are listed more than once; name each once")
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
        self._v_rows, self._q_rows = index_view(v_idx), index_view(q_idx)  # (the tick reads these)
        self._A = np.eye(robot.nv)[v_idx]
        self._no_drift = np.zeros(v_idx.size)
        super().bind(robot)

    def set_target(self, trajectory: Trajectory | npt.ArrayLike) -> None:
        """A new reference (a trajectory, or a constant vector) of the same size."""
        traj = trajectory if isinstance(trajectory, Trajectory) else Constant(trajectory)
        if self.robot is not None and traj.dim != self._v_idx.size:
            raise ShapeError(f"target must have {self._v_idx.size} values, got {traj.dim}")
        self.trajectory = traj

    def error(self, terms: Terms, t: float) -> Array:
        """``q_d(t) - q`` on the tracked joints (manifold difference)."""
        self._bound(terms)
        return self._error_to(terms, self.trajectory.sample(t).position)

    def _error_to(self, terms: Terms, position: Array) -> Array:
        """``q_d - q`` on the tracked joints for their target values ``position``: their configurations are
        vectors (``nq == nv``, checked at :meth:`bind`), where pinocchio's ``difference`` is the subtraction."""
        return position - terms.q[self._q_rows]

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        ref = self.trajectory.sample(t)  # (once: the error reads the same sample)
        b = self.tracking(ref.acceleration, ref.velocity, terms.qd[self._v_rows], ref.position,
                          terms.q[self._q_rows], self._no_drift)  # (A is constant; the error as _error_to's)
        return TaskRows(self._A, b)

    def trace(self, terms: Terms, t: float) -> tuple[Array, Array] | None:
        """The tracked joints' values and targets [rad or m]."""
        return terms.q[self._q_rows].copy(), self.trajectory.sample(t).position

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> JointTrajectory:
        joints, rest = _joint_rest(node, context)
        kp, kd = node.gain("kp", rest.size), node.gain("kd", rest.size)
        return JointTrajectory(read_target(node, "target", TargetContext(rest.size, rest, "rest"), required=True),
                               kp, kd, joints)

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        rest = _rest(context.robot, self.joints)
        self.set_target(read_target(node, "target", TargetContext(rest.size, rest, "rest"), required=True))

    def to_spec(self) -> dict[str, object]:
        spec: dict[str, object] = {"type": self.type_name, "kp": gain_spec(self.kp), "kd": gain_spec(self.kd)}
        if self.joints is not None:
            spec["joints"] = list(self.joints)
        spec["target"] = target_spec(self.trajectory)
        return spec


@TASKS.register
class Posture(JointTrajectory):
    """Hold a constant posture ``target`` on ``joints`` (default all actuated joints)."""

    type_name = "posture"
    summary = "hold the joints at a constant posture (rest: q_rest)"
    parameters = (Param("kp", "gain, 1 or one per joint", "1/s^2"), Param("kd", "gain, 1 or one per joint", "1/s"),
                  JOINTS, Param("target", "list of joint values, or rest", "rad or m", "rest"))

    def __init__(
        self,
        target: npt.ArrayLike,
        kp: npt.ArrayLike,
        kd: npt.ArrayLike,
        joints: Sequence[str] | None = None,
    ) -> None:
        super().__init__(Constant(target), kp, kd, joints)

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> Posture:
        joints, rest = _joint_rest(node, context)
        kp, kd = node.gain("kp", rest.size), node.gain("kd", rest.size)
        return cls(_posture(node, rest), kp, kd, joints)

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        self.set_target(_posture(node, _rest(context.robot, self.joints)))

    def to_spec(self) -> dict[str, object]:
        spec = super().to_spec()
        if isinstance(self.trajectory, Constant):
            spec["type"] = self.type_name
        else:  # retargeted with a trajectory: a joint trajectory now
            spec["type"] = JointTrajectory.type_name
        return spec


@JOINT_SPACES.register
class RestPosture(JointCommand):
    """Joint-space PD towards a rest posture, scaled by the inertia (paper Sect. 4):

    ``u0 = M (Kp0 (q_rest - q) - Kd0 qd)`` [N m], with ``Kp0`` [1/s^2], ``Kd0`` [1/s].
    """

    type_name = "rest_posture"
    summary = "u0 = M (kp (q_rest - q) - kd qd), in the tasks' null space (Sect. 4)"
    parameters = (Param("kp", "number >= 0", "1/s^2"), Param("kd", "number >= 0", "1/s"),
                  Param("q_rest", "configuration (nq numbers), or rest", "rad or m", "rest"))

    def __init__(self, q_rest: npt.ArrayLike, kp: float, kd: float) -> None:
        self.q_rest = np.asarray(q_rest, dtype=float)
        self.kp = check_number("RestPosture gain kp", kp, allow_zero=True)
        self.kd = check_number("RestPosture gain kd", kd, allow_zero=True)
        self._robot: Robot | None = None
        self._vectors = False

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> RestPosture:
        robot = context.robot
        q_rest = node.raw("q_rest", "rest")
        q = robot.q_rest if q_rest == "rest" else node.vector("q_rest", robot.nq)
        return cls(q, kp=node.number("kp", nonnegative=True), kd=node.number("kd", nonnegative=True))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "kp": self.kp, "kd": self.kd, "q_rest": self.q_rest.tolist()}

    def bind(self, robot: Robot) -> None:
        self.q_rest = robot.check_q(self.q_rest, "q_rest")
        self._robot = robot
        self._vectors = robot.nq == robot.nv
        """every joint's configuration is a vector (nq == nv), where ``q_rest - q``, pinocchio's ``difference``
        on the configuration manifold, is the subtraction"""

    def compute(self, terms: Terms, t: float) -> Array:
        robot = terms.robot
        k = robot.n_unactuated
        kernels = floating_kernels()
        if kernels is not None:  # (the same floats in one call)
            command = np.empty(robot.nv)
            if self._vectors:
                kernels.rest_command(terms.M, self.q_rest, terms.q, terms.qd, self.kp, self.kd, k, command)
            else:
                kernels.rest_command(terms.M, pin.difference(robot.model, terms.q, self.q_rest), NONE, terms.qd,
                                     self.kp, self.kd, k, command)
            return command[k:] if k else command
        error = self.q_rest - terms.q if self._vectors else pin.difference(robot.model, terms.q, self.q_rest)
        acc = self.kp * error - self.kd * terms.qd
        if k:
            acc[:k] = 0.0  # a floating base is not pulled to a rest pose: only the joints are
        u0: Array = terms.M.dot(acc)  # (ndarray.dot: half the cost of `@` on a vector)
        return u0[k:] if k else u0


@JOINT_SPACES.register
class GravityCompensation(JointCommand):
    """No joint-space command of its own: ``u0 = 0``, so that with compensation ``u1 = C + G`` (on a
    floating base ``h_a - J_{c,a}^T f_0``, see :mod:`wbc.floating`)."""

    type_name = "gravity_compensation"
    summary = "u0 = 0: the joint space only compensates C + G (with the contacts carrying their share)"
    parameters = ()

    def bind(self, robot: Robot) -> None:
        self._zero = np.zeros(robot.nj)

    def compute(self, terms: Terms, t: float) -> Array:
        return self._zero

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> GravityCompensation:
        return cls()

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name}
