"""Hybrid position/force control (the paper's Sect. 3.3.2, eqs. 39-42): move along a surface, press on it.

A frame's origin ``x`` moves on a constraint (:mod:`wbc.surfaces`: a plane, a sphere, a user's ``phi`` with
its gradient, or the velocity form ``a^T xd = beta``) whose unit normal ``g`` points to the free side. The
task has three rows, ``A = [T J; g^T J]``:

- along the surface (``T``, two unit rows orthogonal to ``g``) the target is tracked,
  ``T xdd = T (xdd_d + kd (xd_d - xd) + kp (x_d - x))`` (the target's part along the normal is not used);
- across it, the constraint's row ``g^T xdd = r`` (eq. 39 at acceleration level, with ``kp_normal`` and
  ``kd_normal``: 0 and a little damping by default, so that the row does not fight the real surface where
  the model's one is a little off);

and the force goes through the joint space, eq. (40): the robot presses ``F`` [N] into the surface,
``u1 += J^T (-g F)`` (``J_phi^T lam`` with ``J_phi = g^T J``, ``lam = -F``), so that the surface pushes back
with the reaction ``w = (g F, 0)``. Where the wrench at the frame is measured, ``w`` also takes the measured
rest of it (the friction along the surface and the moment, :meth:`HybridForce.reaction_wrench`), and
``u1 += -J^T w`` then also holds against those: what the task does not control is taken as measured.
With ``reaction: true`` (the default) the model expects that reaction,
``F_model = -(C + G) + J^T w`` (eq. 32 with the contact force the task makes): the command then meets the
three rows with the surface pushing ``F``, and since the surface holds the normal row, its reaction is
``F``; the force term is not projected. With ``reaction: false`` the model has no contact and the press is
projected on the null space of the rows, eq. (42) as printed: under ``M^-1`` nothing of it is left, since
``J_phi`` is in the rows (:func:`wbc.oracle.hybrid_position_force`, and the wiping example shows the arm not
pressing).

``F = force + force_gain (force - f_n)``, clipped at 0 (a surface cannot pull), with ``f_n = g^T f`` the
measured normal force (``f_ext`` at the frame; required when ``force_gain > 0``). Force control starts only
with the frame within ``max_distance`` of its surface (:class:`~wbc.errors.ContactNotMade` otherwise, at the
first build after the task is added or enabled).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import numpy.typing as npt

from wbc.errors import ContactNotMade, TaskError, check_gain, check_number
from wbc.registry import TASKS, BuildContext, Param, TargetContext
from wbc.robot import Robot, Terms
from wbc.spec import Node
from wbc.surfaces import Surface, read_surface, tangent_basis
from wbc.tasks.base import Array, ForceReadings, LevelRows, StackTask, TaskRows
from wbc.tasks.frame import FRAME
from wbc.trajectories import Constant, Trajectory, read_target, target_spec


@TASKS.register
class HybridForce(StackTask):
    """Track a target along ``surface`` with ``frame``'s origin and press ``force`` [N] into it (see the module
    docstring): 3 rows, the two along the surface then the normal one."""

    type_name = "hybrid_force"
    summary = "move a frame along a surface and press a force into it (hybrid position/force, eqs. 39-42)"
    unit = "m"
    parameters: ClassVar[tuple[Param, ...]] = (
        FRAME,
        Param("surface", "mapping with a surface type (see surfaces)"),
        Param("force", "number >= 0, pressed into the surface", "N"),
        Param("kp", "number >= 0, along the surface", "1/s^2"),
        Param("kd", "number >= 0, along the surface", "1/s"),
        Param("target", "trajectory, 3D (its part along the surface is tracked)", "m", "initial"),
        Param("kp_normal", "number >= 0, toward the surface", "1/s^2", 0.0),
        Param("kd_normal", "number >= 0, across the surface", "1/s", 10.0),
        Param("force_gain", "number >= 0, feedback of the measured normal force", "", 0.0),
        Param("max_distance", "number > 0, from the surface when force control starts", "m", 0.01),
        Param("reaction", "true: the model expects the surface's reaction; false: eq. 42 as printed", "", True),
    )
    dim = 3
    #: the gains :meth:`set_gains` changes (along the surface)
    gains: ClassVar[tuple[str, ...]] = ("kp", "kd")

    def __init__(self, frame: str, surface: Surface, force: float, kp: float, kd: float, kp_normal: float = 0.0,
                 kd_normal: float = 10.0, force_gain: float = 0.0, max_distance: float = 0.01,
                 reaction: bool = True) -> None:
        if not isinstance(surface, Surface):
            raise TaskError(f"hybrid_force: surface must be a wbc.surfaces.Surface, got {type(surface).__name__}")
        self.frame = frame
        self.frame_index = -1
        self.robot: Robot | None = None
        self.surface = surface
        self.force = check_number("hybrid_force: force (N, pressed into the surface)", force, allow_zero=True)
        self.kp = check_number("hybrid_force: kp (1/s^2)", kp, allow_zero=True)
        self.kd = check_number("hybrid_force: kd (1/s)", kd, allow_zero=True)
        self.kp_normal = check_number("hybrid_force: kp_normal (1/s^2)", kp_normal, allow_zero=True)
        self.kd_normal = check_number("hybrid_force: kd_normal (1/s)", kd_normal, allow_zero=True)
        self.force_gain = check_number("hybrid_force: force_gain", force_gain, allow_zero=True)
        self.max_distance = check_number("hybrid_force: max_distance (m)", max_distance)
        self.reaction = bool(reaction)
        self.target: Trajectory | None = None

    def set_target(self, target: Trajectory | npt.ArrayLike) -> None:
        """A trajectory of 3D positions, or a constant position [m]; its part along the surface is tracked."""
        trajectory = target if isinstance(target, Trajectory) else Constant(target)
        if trajectory.dim != 3:
            raise TaskError(f"hybrid_force: the target must be a 3D position, got {trajectory.dim} values")
        self.target = trajectory

    def set_gains(self, kp: npt.ArrayLike | None = None, kd: npt.ArrayLike | None = None) -> None:
        """The gains along the surface, ``kp`` [1/s^2] and ``kd`` [1/s], each a number >= 0 (None keeps it); both
        are checked before either changes. The normal ones are :attr:`kp_normal` and :attr:`kd_normal`."""
        new_kp = self.kp if kp is None else float(check_gain("kp", kp, 1)[0])
        new_kd = self.kd if kd is None else float(check_gain("kd", kd, 1)[0])
        self.kp, self.kd = new_kp, new_kd

    def set_force(self, force: float) -> None:
        """A new force [N] to press into the surface (>= 0)."""
        self.force = check_number("hybrid_force: force (N, pressed into the surface)", force, allow_zero=True)

    def bind(self, robot: Robot) -> None:
        self.frame_index = robot.frame_id(self.frame)
        self.robot = robot

    def _state(self, terms: Terms) -> tuple[Array, Array, Array]:
        if self.robot is None or terms.robot is not self.robot:
            raise TaskError(f"hybrid_force on {self.frame!r} is not bound to this robot; add it to a Controller first")
        J = terms.frame_jacobian(self.frame_index)[:3]
        return terms.frame_position(self.frame_index), J, J @ terms.qd

    def _normal(self, terms: Terms, t: float) -> tuple[Array, float, Array, Array]:
        x, J, v = self._state(terms)
        g, r = self.surface.row(x, v, t, self.kp_normal, self.kd_normal)
        return g, r, x, J

    def compute(self, terms: Terms, t: float) -> TaskRows:
        """``A = [T J; g^T J]``, ``b = [T (a_d - Jdot qd); r - g^T Jdot qd]`` (module docstring)."""
        return self._rows(terms, t)[0]

    def _rows(self, terms: Terms, t: float) -> tuple[TaskRows, Array]:
        """The task's rows and the surface's unit normal ``g`` at this tick."""
        if self.target is None:
            raise TaskError(f"hybrid_force on {self.frame!r} has no target; call set_target first")
        g, r, x, J = self._normal(terms, t)
        ref = self.target.sample(t)
        drift = terms.frame_drift(self.frame_index)[:3]
        wanted = ref.acceleration + self.kd * (ref.velocity - J @ terms.qd) + self.kp * (ref.position - x) - drift
        T = tangent_basis(g)
        return TaskRows(np.vstack([T @ J, g @ J]), np.concatenate([T @ wanted, [r - g @ drift]])), g

    def pressed(self, terms: Terms, g: Array) -> float:
        """The force ``F`` [N] pressed this tick: ``force + force_gain (force - g^T f)``, clipped at 0."""
        if self.force_gain == 0.0:
            return self.force
        wrench = terms.wrench(self.frame_index)
        if wrench is None:
            raise TaskError(f"hybrid_force on {self.frame!r} has force_gain {self.force_gain:g} > 0: it needs the "
                            f"measured wrench at {self.frame!r} (f_ext={{{self.frame!r}: [f, tau]}}); none was given")
        return max(0.0, self.force + self.force_gain * (self.force - float(g @ wrench[:3])))

    def contribute(self, rows: LevelRows, terms: Terms, t: float, weight: float) -> None:
        task_rows, g = self._rows(terms, t)
        rows.add_motion(task_rows, weight)
        rows.add_press(self.frame_index, self.reaction_wrench(terms, g), self.reaction)

    def reaction_wrench(self, terms: Terms, g: Array) -> Array:
        """The wrench ``w`` the surface is to exert on the frame: ``g F`` along the normal, and, where the wrench
        at the frame is measured, the rest of the measurement (the friction along the surface, the moment): what
        the task does not control is taken as measured, what it controls as it asks."""
        wrench = np.zeros(6)
        measured = terms.wrench(self.frame_index)
        if measured is not None:
            wrench[:3] = measured[:3] - g * float(g @ measured[:3])
            wrench[3:] = measured[3:]
        wrench[:3] += g * self.pressed(terms, g)
        return wrench

    def error(self, terms: Terms, t: float) -> Array:
        """The target's offset along the surface, ``(I - g g^T)(x_d - x)`` [m], world axes."""
        if self.target is None:
            raise TaskError(f"hybrid_force on {self.frame!r} has no target; call set_target first")
        g, _, x, _ = self._normal(terms, t)
        offset = self.target.sample(t).position - x
        return np.asarray(offset - g * (g @ offset))

    def error_at(self, terms: Terms, t: float, forces: ForceReadings) -> Array | None:
        return self.error(terms, t)

    def trace(self, terms: Terms, t: float) -> tuple[Array, Array] | None:
        """The frame origin's position and its target [m]."""
        if self.target is None:
            return None
        return self._state(terms)[0], self.target.sample(t).position

    def sensed_frames(self) -> tuple[str, ...]:
        return (self.frame,)

    def check_start(self, terms: Terms, t: float) -> None:
        """Force control starts only within ``max_distance`` of the surface (:class:`~wbc.errors.ContactNotMade`)."""
        x, _, _ = self._state(terms)
        distance = self.surface.distance(x)
        if distance is not None and distance > self.max_distance:
            raise ContactNotMade(
                f"hybrid_force on {self.frame!r}: the frame is {distance:.4g} m from its surface "
                f"({self.surface.describe()}); force control starts only within max_distance = {self.max_distance:g} m "
                "of it: bring the frame to the surface first (e.g. a frame_position task), then enable this task")

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> HybridForce:
        frame = node.string("frame", required=True)
        initial = np.array(context.initial.frame_placement(context.robot.frame_id(frame)).translation)
        surface = read_surface(node, "surface", TargetContext(3, initial))
        task = cls(frame, surface, node.number("force", nonnegative=True), node.number("kp", nonnegative=True),
                   node.number("kd", nonnegative=True), node.number("kp_normal", 0.0, nonnegative=True),
                   node.number("kd_normal", 10.0, nonnegative=True),
                   node.number("force_gain", 0.0, nonnegative=True), node.number("max_distance", 0.01, positive=True),
                   node.boolean("reaction", True))
        task.set_target_from_spec(node, context)
        return task

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        initial = np.array(context.initial.frame_placement(context.robot.frame_id(self.frame)).translation)
        self.set_target(read_target(node, "target", TargetContext(3, initial)))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "frame": self.frame, "surface": self.surface.to_spec(), "force": self.force,
                "kp": self.kp, "kd": self.kd, "target": target_spec(self.target), "kp_normal": self.kp_normal,
                "kd_normal": self.kd_normal, "force_gain": self.force_gain, "max_distance": self.max_distance,
                "reaction": self.reaction}

    def __repr__(self) -> str:
        return f"HybridForce({self.frame!r}, {self.surface.describe()}, {self.force:g} N)"
