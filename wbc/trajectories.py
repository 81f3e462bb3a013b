"""Reference trajectories: position, velocity and acceleration at time ``t`` [s].

Vector trajectories (:class:`Constant`, :class:`Sinusoid`, :class:`MinimumJerk`,
:class:`FigureEight`) return a :class:`TrajectoryPoint`; rotation targets
(:class:`ConstantRotation`) return a :class:`RotationPoint`. A trajectory is a
pure function of ``t``: it keeps no per-tick state.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from wbc.errors import ShapeError, UnknownChoiceError, check_number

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
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} must be a finite vector, got {value!r}")
    return arr


class Trajectory(ABC):
    """A vector-valued reference ``x_d(t)`` with its first two derivatives."""

    dim: int

    @abstractmethod
    def sample(self, t: float) -> TrajectoryPoint:
        """Position, velocity and acceleration at time ``t`` [s]."""


class Constant(Trajectory):
    """A fixed target: zero velocity and acceleration."""

    def __init__(self, value: npt.ArrayLike) -> None:
        self.value = _vector("value", value)
        self.dim = self.value.size
        self._zero = np.zeros(self.dim)

    def sample(self, t: float) -> TrajectoryPoint:
        return TrajectoryPoint(self.value, self._zero, self._zero)


class Sinusoid(Trajectory):
    """``x(t) = center + e(t) amplitude sin(2 pi f t + phase)``, per component; ``f`` in Hz.

    ``e(t)`` fades the oscillation in over ``fade_in`` seconds from ``t = 0`` (the minimum-jerk
    profile ``10 s^3 - 15 s^4 + 6 s^5``, ``s = t / fade_in``), so that a motion starting from
    rest is not asked for a velocity step; ``fade_in = 0`` (default) gives ``e = 1``.
    """

    def __init__(
        self, center: npt.ArrayLike, amplitude: npt.ArrayLike, frequency: float, phase: npt.ArrayLike = 0.0,
        fade_in: float = 0.0,
    ) -> None:
        self.center = _vector("center", center)
        self.dim = self.center.size
        self.amplitude = np.broadcast_to(_vector("amplitude", amplitude), (self.dim,)).copy()
        self.phase = np.broadcast_to(_vector("phase", phase), (self.dim,)).copy()
        self.frequency = check_number("frequency", frequency)
        self.fade_in = check_number("fade_in (seconds)", fade_in, allow_zero=True)

    def envelope(self, t: float) -> tuple[float, float, float]:
        """``e(t)`` and its first two derivatives."""
        if self.fade_in == 0.0 or t >= self.fade_in:
            return 1.0, 0.0, 0.0
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        T = self.fade_in
        s = t / T
        return (10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
                (60 * s - 180 * s**2 + 120 * s**3) / T**2)

    def sample(self, t: float) -> TrajectoryPoint:
        w = 2.0 * math.pi * self.frequency
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        a = self.amplitude
        e, de, dde = self.envelope(t)
        return TrajectoryPoint(self.center + e * a * s, a * (de * s + e * w * c),
                               a * (dde * s + 2.0 * de * w * c - e * w * w * s))


class MinimumJerk(Trajectory):
    """Fifth-order minimum-jerk move from ``start`` to ``goal`` in ``duration`` s, starting at ``t0``.

    ``x = x0 + (x1 - x0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = (t - t0) / T`` clipped to ``[0, 1]``.
    """

    def __init__(self, start: npt.ArrayLike, goal: npt.ArrayLike, duration: float, t0: float = 0.0) -> None:
        self.start = _vector("start", start)
        self.goal = _vector("goal", goal)
        if self.goal.shape != self.start.shape:
            raise ShapeError(f"start and goal must have the same shape, got {self.start.shape} and {self.goal.shape}")
        self.dim = self.start.size
        self.duration = check_number("duration", duration)
        self.t0 = float(t0)

    def sample(self, t: float) -> TrajectoryPoint:
        T = self.duration
        s = min(max((t - self.t0) / T, 0.0), 1.0)
        d = self.goal - self.start
        p = 10 * s**3 - 15 * s**4 + 6 * s**5
        inside = 0.0 < (t - self.t0) < T
        dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / T if inside else 0.0
        ddp = (60 * s - 180 * s**2 + 120 * s**3) / T**2 if inside else 0.0
        return TrajectoryPoint(self.start + d * p, d * dp, d * ddp)


PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2), "yx": (1, 0), "zx": (2, 0), "zy": (2, 1)}


class FigureEight(Trajectory):
    """A planar "8" (paper Sect. 4): two stacked loops crossing at ``center``.

    With ``(e1, e2)`` the axes of ``plane`` (``"yz"``: horizontal ``y``, vertical ``z``)
    and ``w = 2 pi / period``::

        x(t) = center + e1 (width / 2) sin(2 w t) + e2 (height / 2) sin(w t)

    ``width`` and ``height`` in m, ``period`` in s (one full "8").
    """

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
        pos = self.center.copy()
        vel = np.zeros(3)
        acc = np.zeros(3)
        pos[i] += a * s2
        pos[j] += b * s1
        vel[i], vel[j] = 2 * w * a * c2, w * b * c1
        acc[i], acc[j] = -4 * w * w * a * s2, -w * w * b * s1
        return TrajectoryPoint(pos, vel, acc)


class ConstantRotation:
    """A fixed orientation target (3x3 rotation matrix in world axes)."""

    def __init__(self, rotation: npt.ArrayLike) -> None:
        R = np.asarray(rotation, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ShapeError(f"rotation must be a finite 3x3 matrix, got shape {R.shape}")
        if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0:
            raise ShapeError("rotation must be orthonormal with determinant +1")
        self.rotation = R
        self._zero = np.zeros(3)

    def sample(self, t: float) -> RotationPoint:
        return RotationPoint(self.rotation, self._zero, self._zero)
