"""Impedance (the paper's Sect. 3.3.1, eqs. 33-38): a frame behaves as a chosen mass-spring-damper.

The frame's pose ``x`` (position [m], orientation [rad]) is asked to follow, under the measured wrench ``f``
the environment exerts on it (world axes, at its origin; :mod:`wbc.wrenches`),

.. math:: M_d (\\ddot x - \\ddot x_d) + D_d (\\dot x - \\dot x_d) + P_d (x - x_d) = f

(eq. 33, written with the wrench on the robot: the paper's ``F_C`` is ``-f``). With ``xdd = J qdd + Jdot qd``
it is the task (eq. 34)

.. math:: A = M_d J, \\quad b = f + M_d (\\ddot x_d - \\dot J \\dot q) + D_d (\\dot x_d - J \\dot q)
          + P_d (x_d \\ominus x),

``x_d (-) x`` the position difference and ``log3(R_d R^T)``, as :class:`~wbc.tasks.FramePose`. In steady
state (``xdd = xd = 0``) ``P_d (x - x_d) = f``: the frame gives way by ``P_d^-1 f`` [m] under a push ``f``
[N]. The same wrench is in the model (eq. 32, :class:`~wbc.Controller`), so the robot's own inertia does not
add to ``M_d``: the rendered behaviour is the one asked for. The metric chooses the rest: ``M^-2`` gives
eq. (36), where part of the push moves the null space, ``M^-1`` gives eq. (38), where none of it does
(:mod:`wbc.oracle`). Without a measured wrench at the frame ``f = 0``.

``M_d`` [kg, kg m^2] is symmetric positive definite, ``D_d`` [N s/m, N m s/rad] and ``P_d`` [N/m, N m/rad]
symmetric positive semidefinite; each is a number (times the 6x6 identity), 6 numbers (a diagonal) or a 6x6
matrix, rows and columns in the order ``(x, y, z, rx, ry, rz)``, world axes.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError, ShapeError, TaskError, as_array
from wbc.registry import TASKS, BuildContext, Param
from wbc.robot import Robot, Terms
from wbc.spec import Node, kind_text
from wbc.tasks.base import Array, ForceReadings, LevelRows, StackTask, TaskRows
from wbc.tasks.frame import (
    FRAME,
    POSE_TARGET,
    PoseTarget,
    pose_target,
    pose_target_spec,
    read_pose_target,
    rotation_error,
)
from wbc.tolerances import SYMMETRY
from wbc.trajectories import ConstantRotation, Trajectory

MATRIX_FORM = "a number, 6 numbers (a diagonal) or a 6x6 matrix (6 rows of 6)"


def impedance_matrix(name: str, value: npt.ArrayLike, definite: bool) -> Array:
    """``value`` as a symmetric 6x6 matrix (a number times ``I``, 6 diagonal numbers, or 6x6), positive
    definite with ``definite`` (a mass), else positive semidefinite (a damping, a stiffness); raises
    :class:`~wbc.errors.ShapeError` or :class:`~wbc.errors.ConfigurationError` naming ``name``."""
    arr = as_array(name, value, ShapeError)
    if arr.ndim == 0:
        arr = np.full(6, float(arr))
    if arr.shape == (6,):
        arr = np.diag(arr)
    if arr.shape != (6, 6):
        raise ShapeError(f"{name} must be {MATRIX_FORM}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} must be finite, got {arr.tolist()}")
    scale = max(1.0, float(np.max(np.abs(arr))))
    if np.max(np.abs(arr - arr.T)) > SYMMETRY * scale:
        raise ConfigurationError(f"{name} must be symmetric, got {arr.tolist()}")
    smallest = float(np.linalg.eigvalsh(0.5 * (arr + arr.T))[0])
    if definite and smallest <= SYMMETRY * scale:
        raise ConfigurationError(f"{name} must be symmetric positive definite (a desired mass: invertible, every "
                                 f"direction > 0); its smallest eigenvalue is {smallest:.3g}"
                                 + (" (singular)" if abs(smallest) <= SYMMETRY * scale else ""))
    if not definite and smallest < -SYMMETRY * scale:
        raise ConfigurationError(f"{name} must be symmetric positive semidefinite (no negative stiffness or damping "
                                 f"along any direction); its smallest eigenvalue is {smallest:.3g}")
    return np.array(0.5 * (arr + arr.T))


def matrix_spec(matrix: Array) -> object:
    """A 6x6 matrix for a YAML file: one number for ``c I``, 6 numbers for a diagonal, else 6 rows."""
    diagonal = np.diag(matrix)
    if np.array_equal(matrix, np.diag(diagonal)):
        return float(diagonal[0]) if np.all(diagonal == diagonal[0]) else diagonal.tolist()
    return matrix.tolist()


@TASKS.register
class Impedance(StackTask):
    """The pose of ``frame`` behaves as ``M_d (xdd - xdd_d) + D_d (xd - xd_d) + P_d (x - x_d) = f`` (see the
    module docstring): 6 rows ``M_d J qdd = b``, linear then angular."""

    type_name = "impedance"
    summary = "a frame's pose is a mass-spring-damper under the measured wrench: M_d, D_d, P_d (eqs. 33-38)"
    unit = "m, rad"
    parameters: ClassVar[tuple[Param, ...]] = (
        FRAME,
        Param("mass", f"M_d: {MATRIX_FORM}, positive definite", "kg, kg m^2"),
        Param("damping", f"D_d: {MATRIX_FORM}, positive semidefinite", "N s/m, N m s/rad"),
        Param("stiffness", f"P_d: {MATRIX_FORM}, positive semidefinite", "N/m, N m/rad"),
        POSE_TARGET,
    )
    dim = 6

    def __init__(self, frame: str, mass: npt.ArrayLike, damping: npt.ArrayLike, stiffness: npt.ArrayLike) -> None:
        self.frame = frame
        self.frame_index = -1
        self.robot: Robot | None = None
        self.mass, self.damping, self.stiffness = self._checked(mass, damping, stiffness)
        self.position: Trajectory | None = None
        self.rotation: ConstantRotation | None = None

    @staticmethod
    def _checked(mass: npt.ArrayLike, damping: npt.ArrayLike, stiffness: npt.ArrayLike) -> tuple[Array, Array, Array]:
        return (impedance_matrix("impedance mass M_d", mass, definite=True),
                impedance_matrix("impedance damping D_d", damping, definite=False),
                impedance_matrix("impedance stiffness P_d", stiffness, definite=False))

    def set_impedance(self, mass: npt.ArrayLike | None = None, damping: npt.ArrayLike | None = None,
                      stiffness: npt.ArrayLike | None = None) -> None:
        """New ``M_d``, ``D_d``, ``P_d`` (the ones not given are kept); all are checked before any changes."""
        self.mass, self.damping, self.stiffness = self._checked(
            self.mass if mass is None else mass, self.damping if damping is None else damping,
            self.stiffness if stiffness is None else stiffness)

    def set_gains(self, kp: npt.ArrayLike | None = None, kd: npt.ArrayLike | None = None) -> None:
        """An impedance has no gains ``kp``, ``kd``: its law is ``M_d``, ``D_d``, ``P_d`` (:meth:`set_impedance`)."""
        raise ConfigurationError("Impedance has no gains kp, kd: its law is the mass M_d, damping D_d and stiffness "
                                 "P_d; change them with set_impedance(mass, damping, stiffness)")

    def set_target(self, target: PoseTarget) -> None:
        """The equilibrium pose ``x_d``: a ``pin.SE3``, a 4x4 matrix, or ``(position trajectory or vector, 3x3
        rotation)``; checked before it changes."""
        self.position, self.rotation = pose_target(target)

    def bind(self, robot: Robot) -> None:
        self.frame_index = robot.frame_id(self.frame)
        self.robot = robot

    def _pose_terms(self, terms: Terms, t: float) -> tuple[Array, Array, Array, Array]:
        """The pose error ``x_d (-) x``, the velocity error ``xd_d - J qd``, ``xdd_d`` and ``J`` at this tick."""
        if self.robot is None or terms.robot is not self.robot:
            raise TaskError(f"impedance on {self.frame!r} is not bound to this robot; add it to a Controller first")
        if self.position is None or self.rotation is None:
            raise TaskError(f"impedance on {self.frame!r} has no target; call set_target first")
        p, r = self.position.sample(t), self.rotation.sample(t)
        placement = terms.frame_placement(self.frame_index)
        J = terms.frame_jacobian(self.frame_index)
        error = np.concatenate([p.position - placement.translation, rotation_error(r.rotation, placement.rotation)])
        velocity = np.concatenate([p.velocity, r.angular_velocity]) - J @ terms.qd
        return error, velocity, np.concatenate([p.acceleration, r.angular_acceleration]), J

    def compute(self, terms: Terms, t: float) -> TaskRows:
        """``A = M_d J``, ``b = f + M_d (xdd_d - Jdot qd) + D_d (xd_d - J qd) + P_d (x_d (-) x)`` (eq. 34)."""
        error, velocity, acceleration, J = self._pose_terms(terms, t)
        wrench = terms.wrench(self.frame_index)
        b = (self.mass @ (acceleration - terms.frame_drift(self.frame_index)) + self.damping @ velocity
             + self.stiffness @ error)
        if wrench is not None:
            b = b + wrench
        return TaskRows(self.mass @ J, b)

    def contribute(self, rows: LevelRows, terms: Terms, t: float, weight: float) -> None:
        rows.add_motion(self.compute(terms, t), weight)

    def error(self, terms: Terms, t: float) -> Array:
        """``x_d (-) x``: position [m] then rotation [rad] (from the equilibrium, not from the compliant pose)."""
        return self._pose_terms(terms, t)[0]

    def error_at(self, terms: Terms, t: float, forces: ForceReadings) -> Array | None:
        return self.error(terms, t)

    def trace(self, terms: Terms, t: float) -> tuple[Array, Array] | None:
        """The frame origin's position and its equilibrium [m]."""
        if self.position is None:
            return None
        return terms.frame_position(self.frame_index), self.position.sample(t).position

    def sensed_frames(self) -> tuple[str, ...]:
        return (self.frame,)

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> Impedance:
        matrices = []
        for key, definite in (("mass", True), ("damping", False), ("stiffness", False)):
            raw = node.raw(key, required=True)
            try:
                matrices.append(impedance_matrix(f"impedance {key}", raw, definite))
            except (ShapeError, ConfigurationError) as exc:
                raise node.error(key, f"{exc} (given: {kind_text(raw)})") from None
        task = cls(node.string("frame", required=True), *matrices)
        task.set_target_from_spec(node, context)
        return task

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        placement = context.initial.frame_placement(context.robot.frame_id(self.frame))
        self.set_target(read_pose_target(node, placement))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "frame": self.frame, "mass": matrix_spec(self.mass),
                "damping": matrix_spec(self.damping), "stiffness": matrix_spec(self.stiffness),
                "target": pose_target_spec(self.position, self.rotation)}

    def __repr__(self) -> str:
        return f"Impedance({self.frame!r})"
