"""Frame tasks: position (eqs. 23-28), orientation on SO(3), and the full pose."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import ShapeError, TaskError, as_array
from wbc.registry import TASKS, BuildContext, Param, TargetContext
from wbc.robot import Robot, Terms
from wbc.spec import Node
from wbc.tasks.base import Array, Task, TaskRows, gain_spec
from wbc.trajectories import (
    Constant,
    ConstantRotation,
    RotationPoint,
    Trajectory,
    read_rotation,
    read_target,
    rotation_spec,
    target_spec,
)

FRAME = Param("frame", "frame name")
POSE_TARGET = Param("target", "{position: trajectory, rotation: rotation}", "m, rad",
                    {"position": "initial", "rotation": "initial"})

PoseTarget: TypeAlias = pin.SE3 | npt.ArrayLike | tuple[Trajectory | npt.ArrayLike, npt.ArrayLike]
"""a pose target: a ``pin.SE3``, a 4x4 homogeneous matrix, or ``(position trajectory or vector, 3x3 rotation)``"""


def _as_trajectory(target: Trajectory | npt.ArrayLike, dim: int) -> Trajectory:
    traj = target if isinstance(target, Trajectory) else Constant(target)
    if traj.dim != dim:
        raise ShapeError(f"a position target must have {dim} components, got {traj.dim}")
    return traj


def pose_target(target: PoseTarget) -> tuple[Trajectory, ConstantRotation]:
    """The position trajectory and the rotation of a pose target (see :data:`PoseTarget`), both checked."""
    if isinstance(target, pin.SE3):
        position, rotation = target.translation, target.rotation
    elif isinstance(target, tuple):
        if len(target) != 2:
            raise ShapeError(f"a pose target pair is (position, rotation), got {len(target)} items")
        position, rotation = target
    else:
        T = np.array(as_array("a pose target", target, ShapeError))
        if T.shape != (4, 4):
            raise ShapeError(f"a pose target must be a pin.SE3, a 4x4 matrix or a pair, got shape {T.shape}")
        position, rotation = T[:3, 3], T[:3, :3]
    trajectory = _as_trajectory(position, 3)
    orientation = rotation if isinstance(rotation, ConstantRotation) else ConstantRotation(rotation)
    return trajectory, orientation


def read_pose_target(node: Node, placement: pin.SE3) -> tuple[Trajectory, ConstantRotation]:
    """A task's ``target: {position, rotation}`` (each ``initial`` by default: ``placement``, the frame's pose at
    ``q_rest``)."""
    target = node.child("target", ("position", "rotation"), {"position": "initial", "rotation": "initial"})
    return (read_target(target, "position", TargetContext(3, np.array(placement.translation))),
            read_rotation(target, "rotation", np.array(placement.rotation)))


def pose_target_spec(position: Trajectory | None, rotation: ConstantRotation | None) -> dict[str, object]:
    """The YAML form of a pose target that :func:`read_pose_target` reads back."""
    return {"position": target_spec(position), "rotation": rotation_spec(rotation)}


def rotation_error(R_d: Array, R: Array) -> Array:
    """``log3(R_d R^T)``: the world-axes rotation vector taking ``R`` to ``R_d`` [rad]."""
    return np.asarray(pin.log3(R_d.dot(R.T)))


class FrameTask(Task):
    """Common part of the frame tasks: the frame name, resolved at :meth:`bind`."""

    def __init__(self, frame: str, kp: npt.ArrayLike, kd: npt.ArrayLike, dim: int) -> None:
        self.frame = frame
        self.frame_index = -1
        super().__init__(kp, kd, dim)

    def bind(self, robot: Robot) -> None:
        self.frame_index = robot.frame_id(self.frame)
        super().bind(robot)

    def _no_target(self) -> TaskError:
        return TaskError(f"{type(self).__name__}({self.frame!r}) has no target; call set_target first")

    def _initial(self, context: BuildContext) -> pin.SE3:
        """The frame's placement at ``q_rest`` (its ``initial`` target)."""
        return context.initial.frame_placement(context.robot.frame_id(self.frame))


@TASKS.register
class FramePosition(FrameTask):
    """Track a position ``x_d(t)`` [m] of the frame origin, world axes.

    ``A = J_lin`` (eq. 27), ``b = xdd_d + Kd (xd_d - J qd) + Kp (x_d - x) - Jdot qd`` (eq. 28).
    """

    type_name = "frame_position"
    summary = "the position of a frame's origin follows a target (eqs. 23-28)"
    unit = "m"
    parameters = (FRAME, Param("kp", "gain, 1 or 3 numbers", "1/s^2"), Param("kd", "gain, 1 or 3 numbers", "1/s"),
                  Param("target", "trajectory, 3D", "m", "initial"))

    def __init__(self, frame: str, kp: npt.ArrayLike, kd: npt.ArrayLike) -> None:
        super().__init__(frame, kp, kd, 3)
        self.target: Trajectory | None = None

    def set_target(self, target: Trajectory | npt.ArrayLike) -> None:
        """A trajectory of 3D positions, or a constant position [m]."""
        self.target = _as_trajectory(target, 3)

    def position(self, terms: Terms) -> Array:
        return terms.frame_position(self.frame_index)

    def trace(self, terms: Terms, t: float) -> tuple[Array, Array] | None:
        if self.target is None:
            return None
        return self.position(terms), self.target.sample(t).position

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> FramePosition:
        task = cls(node.string("frame"), node.gain("kp", 3), node.gain("kd", 3))
        task.set_target_from_spec(node, context)
        return task

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        initial = np.array(self._initial(context).translation)
        self.set_target(read_target(node, "target", TargetContext(3, initial)))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "frame": self.frame, "kp": gain_spec(self.kp), "kd": gain_spec(self.kd),
                "target": target_spec(self.target)}

    def error(self, terms: Terms, t: float) -> Array:
        """``x_d(t) - x`` [m]."""
        self._bound(terms)
        if self.target is None:
            raise self._no_target()
        return self.target.sample(t).position - self.position(terms)

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        if self.target is None:
            raise self._no_target()
        ref = self.target.sample(t)
        J = terms.frame_jacobian(self.frame_index)[:3]
        x, _ = terms.live_frame(self.frame_index)  # (only read: the difference is a new array)
        b = self.tracking(ref.acceleration, ref.velocity, J.dot(terms.qd), ref.position, x,
                          terms.frame_drift(self.frame_index)[:3])
        return TaskRows(J, b)


@TASKS.register
class FrameOrientation(FrameTask):
    """Track an orientation ``R_d(t)``; the error lives on SO(3).

    ``e = log3(R_d R^T)`` is the world-axes rotation vector taking the frame's
    rotation ``R`` to ``R_d`` [rad]; ``A = J_ang`` and
    ``b = wd_d + Kd (w_d - J_ang qd) + Kp e - (Jdot qd)_ang``.
    """

    type_name = "frame_orientation"
    summary = "the orientation of a frame follows a rotation target (error on SO(3))"
    unit = "rad"
    parameters = (FRAME, Param("kp", "gain, 1 or 3 numbers", "1/s^2"), Param("kd", "gain, 1 or 3 numbers", "1/s"),
                  Param("target", "rotation: initial, {rpy: [r, p, y]} or 3x3", "rad", "initial"))

    def __init__(self, frame: str, kp: npt.ArrayLike, kd: npt.ArrayLike) -> None:
        super().__init__(frame, kp, kd, 3)
        self.target: ConstantRotation | None = None

    def set_target(self, target: ConstantRotation | npt.ArrayLike) -> None:
        """A rotation target: a 3x3 rotation matrix or a :class:`ConstantRotation`."""
        self.target = target if isinstance(target, ConstantRotation) else ConstantRotation(target)

    def error(self, terms: Terms, t: float) -> Array:
        """``log3(R_d R^T)`` [rad], world axes."""
        self._bound(terms)
        if self.target is None:
            raise self._no_target()
        return self.rotation_error(terms, self.target.sample(t))

    def rotation_error(self, terms: Terms, ref: RotationPoint) -> Array:
        return rotation_error(ref.rotation, terms.live_frame(self.frame_index)[1])  # (only read)

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> FrameOrientation:
        task = cls(node.string("frame"), node.gain("kp", 3), node.gain("kd", 3))
        task.set_target_from_spec(node, context)
        return task

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        self.set_target(read_rotation(node, "target", np.array(self._initial(context).rotation)))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "frame": self.frame, "kp": gain_spec(self.kp), "kd": gain_spec(self.kd),
                "target": rotation_spec(self.target)}

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        if self.target is None:
            raise self._no_target()
        ref = self.target.sample(t)
        J = terms.frame_jacobian(self.frame_index)[3:]
        b = self.attractor(
            ref.angular_acceleration, ref.angular_velocity, J.dot(terms.qd),
            self.rotation_error(terms, ref), terms.frame_drift(self.frame_index)[3:],
        )
        return TaskRows(J, b)


@TASKS.register
class FramePose(FrameTask):
    """Position and orientation together (6 rows: linear then angular).

    The target is a ``pin.SE3`` or a 4x4 homogeneous matrix, or a pair
    ``(position trajectory, rotation)``. Gains may be 6-vectors.
    """

    type_name = "frame_pose"
    summary = "position and orientation of a frame together (6 rows: linear, then angular)"
    unit = "m, rad"
    parameters = (FRAME, Param("kp", "gain, 1 or 6 numbers", "1/s^2"), Param("kd", "gain, 1 or 6 numbers", "1/s"),
                  Param("target", "{position: trajectory, rotation: rotation}", "m, rad",
                        {"position": "initial", "rotation": "initial"}))

    def __init__(self, frame: str, kp: npt.ArrayLike, kd: npt.ArrayLike) -> None:
        super().__init__(frame, kp, kd, 6)
        self._position = FramePosition(frame, self.kp[:3], self.kd[:3])
        self._orientation = FrameOrientation(frame, self.kp[3:], self.kd[3:])

    def bind(self, robot: Robot) -> None:
        super().bind(robot)
        self._position.bind(robot)
        self._orientation.bind(robot)

    def set_target(self, target: PoseTarget) -> None:
        """An SE3 / 4x4 pose, or ``(position trajectory or vector, 3x3 rotation)``; both parts are checked
        before either is changed (a rejected target leaves the task as it was)."""
        trajectory, orientation = pose_target(target)
        self._position.set_target(trajectory)
        self._orientation.set_target(orientation)

    @property
    def target(self) -> tuple[Trajectory | None, ConstantRotation | None]:
        return self._position.target, self._orientation.target

    def error(self, terms: Terms, t: float) -> Array:
        """Position error [m] then rotation error [rad]."""
        return np.concatenate([self._position.error(terms, t), self._orientation.error(terms, t)])

    def trace(self, terms: Terms, t: float) -> tuple[Array, Array] | None:
        """The frame origin's position and target [m]."""
        return self._position.trace(terms, t)

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> FramePose:
        task = cls(node.string("frame", required=True), node.gain("kp", 6), node.gain("kd", 6))
        task.set_target_from_spec(node, context)
        return task

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        position, rotation = read_pose_target(node, self._initial(context))
        self.set_target((position, rotation.rotation))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "frame": self.frame, "kp": gain_spec(self.kp), "kd": gain_spec(self.kd),
                "target": pose_target_spec(*self.target)}

    def compute(self, terms: Terms, t: float) -> TaskRows:
        """``A = J`` (6 rows), ``b`` the position and the orientation attractors stacked (one Jacobian,
        one drift and one placement read for both)."""
        self._bound(terms)
        position, rotation = self.target
        if position is None or rotation is None:
            raise self._no_target()
        p, r = position.sample(t), rotation.sample(t)
        frame = self.frame_index
        x, R = terms.live_frame(frame)  # (only read)
        J = terms.frame_jacobian(frame)
        error = np.empty(6)
        np.subtract(p.position, x, out=error[:3])
        error[3:] = rotation_error(r.rotation, R)
        b = self.attractor(
            np.concatenate([p.acceleration, r.angular_acceleration]), np.concatenate([p.velocity, r.angular_velocity]),
            J.dot(terms.qd), error, terms.frame_drift(frame),
        )
        return TaskRows(J, b)
