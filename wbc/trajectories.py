"""Reference trajectories: position, velocity and acceleration at time ``t`` [s].

Vector trajectories (:class:`Constant`, :class:`Sinusoid`, :class:`MinimumJerk`,
:class:`FigureEight`) return a :class:`TrajectoryPoint`; rotation targets
(:class:`ConstantRotation`) return a :class:`RotationPoint`. A trajectory is a
pure function of ``t``: it keeps no per-tick state.

Each vector trajectory is registered in :data:`wbc.registry.TRAJECTORIES` with its YAML form;
:func:`read_target` reads a task's ``target`` (the word for its initial value, a plain vector, or a
mapping with a ``type``) and :func:`target_spec` writes one back; :func:`read_rotation` and
:func:`rotation_spec` do the same for rotations.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from wbc import tolerances
from wbc.errors import (
    ConfigurationError,
    ShapeError,
    UnknownChoiceError,
    WbcError,
    as_array,
    check_number,
    check_real,
)
from wbc.registry import TRAJECTORIES, Param, TargetContext, read_registered
from wbc.spec import Node, keys_text, kind_text

Array = npt.NDArray[np.float64]


class TrajectoryPoint(NamedTuple):
    """A sample of a vector trajectory: ``position``, ``velocity`` (per s), ``acceleration`` (per s^2)."""

    position: Array
    velocity: Array
    acceleration: Array


class RotationPoint(NamedTuple):
    """A sample of a rotation trajectory: ``rotation`` (3x3, world), angular velocity and acceleration (world)."""

    rotation: Array
    angular_velocity: Array
    angular_acceleration: Array


def _vector(name: str, value: npt.ArrayLike) -> Array:
    arr = np.atleast_1d(as_array(name, value, ShapeError))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} must be a finite vector, got {value!r:.80}")
    return np.array(arr)


class Trajectory(ABC):
    """A vector-valued reference ``x_d(t)`` with its first two derivatives."""

    dim: int
    type_name: str = ""
    summary: str = ""
    parameters: tuple[Param, ...] = ()

    @abstractmethod
    def sample(self, t: float) -> TrajectoryPoint:
        """Position, velocity and acceleration at time ``t`` [s]."""

    def to_spec(self) -> dict[str, object]:
        """The YAML form (``type`` and parameters); :func:`read_target` reads it back."""
        raise ConfigurationError(f"trajectory {type(self).__name__} has no stack-file form")


def _value(node: Node, key: str, context: TargetContext) -> Array:
    """A vector parameter that may also be the context's word (its initial value)."""
    raw = node.raw(key, required=True)
    if raw == context.word:
        return context.initial.copy()
    return node.vector(key, context.size)


def _broadcast(node: Node, key: str, size: int, default: float | None = None) -> Array:
    """One number for every component, or a list of ``size``."""
    raw = node.raw(key, default, required=default is None)
    if isinstance(raw, list):
        return node.vector(key, size)
    return np.full(size, node.number(key, default))


@TRAJECTORIES.register
class Constant(Trajectory):
    """A fixed target: zero velocity and acceleration."""

    type_name = "constant"
    summary = "a fixed value (a plain list of numbers means the same)"
    parameters = (Param("value", "vector or the initial word", "task units"),)

    def __init__(self, value: npt.ArrayLike) -> None:
        self.value = _vector("value", value)
        self.dim = self.value.size
        self._zero = np.zeros(self.dim)

    def sample(self, t: float) -> TrajectoryPoint:
        return TrajectoryPoint(self.value, self._zero, self._zero)

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> Constant:
        return cls(_value(node, "value", context))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "value": self.value.tolist()}


def minimum_jerk_profile(elapsed: float, duration: float) -> tuple[float, float, float]:
    """``p = 10 s^3 - 15 s^4 + 6 s^5``, ``s = elapsed / duration`` clipped to ``[0, 1]``, and its first two time
    derivatives [1/s, 1/s^2] (zero outside the move): from 0 at rest to 1 at rest in ``duration`` seconds."""
    if elapsed >= duration:
        return 1.0, 0.0, 0.0
    if elapsed <= 0.0:
        return 0.0, 0.0, 0.0
    T = duration
    s = elapsed / T
    return (10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
            (60 * s - 180 * s**2 + 120 * s**3) / T**2)


@TRAJECTORIES.register
class Sinusoid(Trajectory):
    """``x(t) = center + e(t) amplitude sin(2 pi f t + phase)``, per component; ``f`` in Hz.

    ``e(t)`` fades the oscillation in over ``fade_in`` seconds from ``t = 0`` (the minimum-jerk
    profile ``10 s^3 - 15 s^4 + 6 s^5``, ``s = t / fade_in``), so that a motion starting from
    rest is not asked for a velocity step; ``fade_in = 0`` (default) gives ``e = 1``.
    """

    type_name = "sinusoid"
    summary = "center + amplitude sin(2 pi frequency t + phase), faded in over fade_in seconds"
    parameters = (
        Param("center", "vector or the initial word", "task units"),
        Param("amplitude", "number or vector", "task units"),
        Param("frequency", "number > 0", "Hz"),
        Param("phase", "number or vector", "rad", 0.0),
        Param("fade_in", "number >= 0", "s", 0.0),
    )

    def __init__(
        self, center: npt.ArrayLike, amplitude: npt.ArrayLike, frequency: float, phase: npt.ArrayLike = 0.0,
        fade_in: float = 0.0,
    ) -> None:
        self.center = _vector("center", center)
        self.dim = self.center.size
        self.amplitude = np.broadcast_to(_vector("amplitude", amplitude), (self.dim,)).copy()
        self.phase = phase  # (the property: checked, one per component, read only)
        self.frequency = check_number("frequency", frequency)
        self.fade_in = check_number("fade_in (seconds)", fade_in, allow_zero=True)

    @property
    def phase(self) -> Array:
        """The phase of each component [rad] (read only: set a new one as a whole)."""
        return self._phase

    @phase.setter
    def phase(self, phase: npt.ArrayLike) -> None:
        self._phase = np.broadcast_to(_vector("phase", phase), (self.dim,)).copy()
        self._phase.flags.writeable = False
        first = float(self._phase[0]) if self.dim else 0.0
        # the components' one phase, where they share it: a sample takes one sine and one cosine, of floats
        self._one_phase: float | None = first if bool(np.all(self._phase == first)) else None

    def envelope(self, t: float) -> tuple[float, float, float]:
        """``e(t)`` and its first two derivatives."""
        if self.fade_in == 0.0:
            return 1.0, 0.0, 0.0
        return minimum_jerk_profile(t, self.fade_in)

    def sample(self, t: float) -> TrajectoryPoint:
        w = 2.0 * math.pi * self.frequency
        one = self._one_phase
        s: float | Array
        c: float | Array
        if one is not None:  # (libm's sine: numpy's own for float64 arrays too, but with AVX-512, to the last bit)
            s, c = math.sin(w * t + one), math.cos(w * t + one)
        else:
            arg = w * t + self.phase
            s, c = np.sin(arg), np.cos(arg)
        a = self.amplitude
        if self.fade_in == 0.0 or t >= self.fade_in:  # e = 1, de = dde = 0: the same values as below in 9 array
            return TrajectoryPoint(self.center + a * s, a * (w * c), a * (-(w * w) * s))  # operations, not 16
        e, de, dde = self.envelope(t)
        return TrajectoryPoint(self.center + e * a * s, a * (de * s + e * w * c),
                               a * (dde * s + 2.0 * de * w * c - e * w * w * s))

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> Sinusoid:
        size = context.size
        return cls(_value(node, "center", context), _broadcast(node, "amplitude", size),
                   node.number("frequency", positive=True), _broadcast(node, "phase", size, 0.0),
                   node.number("fade_in", 0.0, nonnegative=True))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "center": self.center.tolist(), "amplitude": self.amplitude.tolist(),
                "frequency": self.frequency, "phase": self.phase.tolist(), "fade_in": self.fade_in}


@TRAJECTORIES.register
class MinimumJerk(Trajectory):
    """Fifth-order minimum-jerk move from ``start`` to ``goal`` in ``duration`` s, starting at ``t0``.

    ``x = x0 + (x1 - x0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = (t - t0) / T`` clipped to ``[0, 1]``.
    """

    type_name = "minimum_jerk"
    summary = "a fifth-order minimum-jerk move from start to goal in duration seconds, from t0"
    parameters = (
        Param("start", "vector or the initial word", "task units"),
        Param("goal", "vector or the initial word", "task units"),
        Param("duration", "number > 0", "s"),
        Param("t0", "number", "s", 0.0),
    )

    def __init__(self, start: npt.ArrayLike, goal: npt.ArrayLike, duration: float, t0: float = 0.0) -> None:
        self.start = _vector("start", start)
        self.goal = _vector("goal", goal)
        if self.goal.shape != self.start.shape:
            raise ShapeError(f"start and goal must have the same shape, got {self.start.shape} and {self.goal.shape}")
        self.dim = self.start.size
        self.duration = check_number("duration", duration)
        self.t0 = check_real("t0", t0, "s")

    def sample(self, t: float) -> TrajectoryPoint:
        p, dp, ddp = minimum_jerk_profile(t - self.t0, self.duration)
        d = self.goal - self.start
        return TrajectoryPoint(self.start + d * p, d * dp, d * ddp)

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> MinimumJerk:
        return cls(_value(node, "start", context), _value(node, "goal", context),
                   node.number("duration", positive=True), node.number("t0", 0.0))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "start": self.start.tolist(), "goal": self.goal.tolist(),
                "duration": self.duration, "t0": self.t0}


PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2), "yx": (1, 0), "zx": (2, 0), "zy": (2, 1)}


@TRAJECTORIES.register
class FigureEight(Trajectory):
    """A planar "8" (paper Sect. 4): two stacked loops crossing at ``center``.

    With ``(e1, e2)`` the axes of ``plane`` (``"yz"``: horizontal ``y``, vertical ``z``)
    and ``w = 2 pi / period``::

        x(t) = center + e1 (width / 2) sin(2 w t) + e2 (height / 2) sin(w t)

    ``width`` and ``height`` in m, ``period`` in s (one full "8").
    """

    type_name = "figure_eight"
    summary = "a planar figure eight through center (a 3D position target)"
    parameters = (
        Param("center", "3-vector or the initial word", "m"),
        Param("width", "number > 0", "m"),
        Param("height", "number > 0", "m"),
        Param("period", "number > 0", "s"),
        Param("plane", "one of " + ", ".join(PLANES), "", "yz"),
    )

    def __init__(
        self, center: npt.ArrayLike, width: float, height: float, period: float, plane: str = "yz"
    ) -> None:
        self.center = _vector("center", center)
        if self.center.size != 3:
            raise ShapeError(f"center must have 3 components, got {self.center.size}")
        if plane not in PLANES:
            raise UnknownChoiceError("plane", plane, PLANES)
        self.dim = 3
        self.width = check_number("width", width)
        self.height = check_number("height", height)
        self.period = check_number("period", period)
        self.plane = plane

    def sample(self, t: float) -> TrajectoryPoint:
        w = 2.0 * math.pi / self.period
        a, b = 0.5 * self.width, 0.5 * self.height
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        s1, c1 = math.sin(w * t), math.cos(w * t)
        i, j = PLANES[self.plane]
        pos, vel, acc = self.center.tolist(), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]  # (lists: 3 numbers, cheaper)
        pos[i] += a * s2
        pos[j] += b * s1
        vel[i], vel[j] = 2 * w * a * c2, w * b * c1
        acc[i], acc[j] = -4 * w * w * a * s2, -w * w * b * s1
        return TrajectoryPoint(np.array(pos), np.array(vel), np.array(acc))

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> FigureEight:
        if context.size != 3:
            raise node.source.error(node.path, f"a figure_eight is a 3D path; this target has {context.size} values")
        return cls(_value(node, "center", context), node.number("width", positive=True),
                   node.number("height", positive=True), node.number("period", positive=True),
                   node.choice("plane", tuple(PLANES), "yz"))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "center": self.center.tolist(), "width": self.width, "height": self.height,
                "period": self.period, "plane": self.plane}


class ConstantRotation:
    """A fixed orientation target (3x3 rotation matrix in world axes)."""

    def __init__(self, rotation: npt.ArrayLike) -> None:
        R = np.array(as_array("rotation", rotation, ShapeError))
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ShapeError(f"rotation must be a finite 3x3 matrix, got shape {R.shape}")
        if np.max(np.abs(R.T @ R - np.eye(3))) > tolerances.ORTHONORMALITY or np.linalg.det(R) < 0:
            raise ShapeError("rotation must be orthonormal with determinant +1")
        self.rotation = R
        self._zero = np.zeros(3)

    def sample(self, t: float) -> RotationPoint:
        return RotationPoint(self.rotation, self._zero, self._zero)


def read_target(node: Node, key: str, context: TargetContext, required: bool = False) -> Trajectory:
    """A task's target under ``key``: the context's word (its initial value, also when the key is absent
    and not ``required``), a plain vector (a :class:`Constant`), or a mapping with a registered ``type``."""
    raw = node.raw(key, None, required)
    if raw is None or raw in ("initial", "rest"):
        if raw is not None and raw != context.word:
            raise node.error(key, f"the word for this target is {context.word!r}, not {raw!r}")
        return Constant(context.initial)
    if isinstance(raw, list):
        return Constant(node.vector(key, context.size))
    kind = raw.get("type") if isinstance(raw, Mapping) else None
    if kind not in TRAJECTORIES:
        raise node.error(key, f"a target must be {context.word!r}, a list of {context.size} numbers, or a mapping "
                         f"with a type in {keys_text(TRAJECTORIES.names())}; got {kind_text(raw)}")
    cls = TRAJECTORIES.get(kind)
    trajectory: Trajectory = read_registered(cls, node, key, raw, context)
    if trajectory.dim != context.size:
        raise node.error(key, f"the target has {trajectory.dim} values; this task needs {context.size}")
    return trajectory


def target_spec(trajectory: Trajectory | None) -> object:
    """The YAML form of a target: a plain list for a :class:`Constant`, else the trajectory's mapping."""
    if trajectory is None:
        raise ConfigurationError("a task without a target cannot be written to a stack file")
    if isinstance(trajectory, Constant):
        return trajectory.value.tolist()
    return trajectory.to_spec()


def read_rotation(node: Node, key: str, initial: Array) -> ConstantRotation:
    """A rotation target: ``initial``, ``{rpy: [roll, pitch, yaw]}`` [rad] or a 3x3 matrix (3 rows)."""
    raw = node.raw(key, "initial")
    if raw == "initial":
        return ConstantRotation(initial)
    if isinstance(raw, Mapping) and set(raw) == {"rpy"}:
        import pinocchio as pin

        rpy = Node(node.source, raw, (*node.path, key), ("rpy",)).vector("rpy", 3)
        return ConstantRotation(pin.rpy.rpyToMatrix(*rpy))
    if isinstance(raw, list) and len(raw) == 3:
        rows = [node.vector(key, 3, row) for row in raw]
        try:
            return ConstantRotation(np.array(rows))
        except WbcError as exc:
            raise node.error(key, str(exc)) from None
    raise node.error(key, f"a rotation must be 'initial', {{rpy: [roll, pitch, yaw]}} [rad] or a 3x3 matrix "
                     f"(a list of 3 rows); got {kind_text(raw)}")


def rotation_spec(target: ConstantRotation | None) -> object:
    """The YAML form of a rotation target (a 3x3 matrix as 3 rows)."""
    if target is None:
        raise ConfigurationError("a task without a target cannot be written to a stack file")
    return target.rotation.tolist()
