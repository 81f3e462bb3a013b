"""Joint position and velocity limits as bounds on the joint accelerations of one tick.

Over the control period ``dt`` [s], a joint at ``(q, qd)`` with acceleration ``qdd`` reaches
``qd' = qd + dt qdd`` and ``q' = q + dt qd + dt^2 qdd / 2``. Its bounds ``lo <= qdd <= hi`` are the
tightest of:

- the velocity limit ``|qd'| <= v_max``: ``(-v_max - qd) / dt <= qdd <= (v_max - qd) / dt``;
- viability of the position limits (Del Prete, "Joint position and velocity bounds in discrete-time
  acceleration/torque control of robot manipulators", RA-L 2018; TSID's ``TaskJointPosVelAccBounds``): after the
  tick the joint can still stop within its range at the deceleration ``a_max``, ``qd'^2 <= 2 a_max (q_max - q')``
  (and its mirror at ``q_min``). In ``qdd`` that is ``dt^2 qdd^2 + dt (2 qd + a_max dt) qdd + qd^2
  - 2 a_max (q_max - q - dt qd) <= 0``, whose larger root is the bound (no root: ``-qd / dt``, stop now).

A joint already past its velocity limit, or too fast to stop before a position limit, would be asked for a
deceleration no actuator gives (``v / dt`` at 1 kHz is thousands of rad/s^2): no bound asks for more than
``a_max`` (``hi >= -a_max``, ``lo <= a_max``), so the bounds of a tick are never empty (where the two sides
would still cross, both are their midpoint). Units: rad, rad/s, rad/s^2 (m, m/s, m/s^2 for a prismatic joint).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt

from wbc.errors import check_number
from wbc.qp.kernels import compiled_module
from wbc.robot import Robot
from wbc.tolerances import FEASIBILITY

Array = npt.NDArray[np.float64]
Floats = Sequence[float] | Array
"""a vector of floats: a list (:meth:`JointLimits.admits`) or an array (the compiled tick)"""

DEFAULT_ACCELERATION = 10.0
"""``a_max`` [rad/s^2] of a robot file without ``acceleration_limit``: a braking every arm and humanoid joint
here delivers within its torque limits (the Panda's datasheet gives 7.5-20 rad/s^2)."""


@dataclass(frozen=True)
class JointLimits:
    """The limits of the robot's bounded joints: ``v`` their indices in ``qd``, ``q`` in ``q`` (one coordinate
    each), their position range, velocity limit and braking ``a_max``."""

    v: npt.NDArray[np.intp]
    q: npt.NDArray[np.intp]
    q_min: Array
    q_max: Array
    v_max: Array
    a_max: Array

    def __post_init__(self) -> None:
        _compiled_bounds()  # numba's kernel made (or loaded) now, where it runs: no tick waits for it

    @staticmethod
    def of(robot: Robot, acceleration: float | Array | None = None) -> JointLimits | None:
        """The limits of every actuated one-coordinate joint with a finite range and a finite positive velocity
        limit in the robot's model (URDF), with ``acceleration`` (default: the robot file's
        ``acceleration_limit``, else :data:`DEFAULT_ACCELERATION`) as ``a_max``; None if no joint has them."""
        model = robot.model
        k = robot.n_unactuated
        a = robot.info.acceleration_limit if acceleration is None else acceleration
        a_all = np.broadcast_to(np.asarray(DEFAULT_ACCELERATION if a is None else a, dtype=float), (robot.nj,))
        for value in a_all:
            check_number("acceleration_limit (rad/s^2)", float(value))
        v_idx, q_idx, v_pos = [], [], []
        for j in range(1, model.njoints):
            joint = model.joints[j]
            if joint.nq != 1 or joint.nv != 1 or joint.idx_v < k:
                continue
            iq, iv = joint.idx_q, joint.idx_v
            lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
            vmax = model.velocityLimit[iv]
            if np.isfinite(lo) and np.isfinite(hi) and lo < hi and np.isfinite(vmax) and vmax > 0:
                v_idx.append(iv)
                q_idx.append(iq)
                v_pos.append(iv - k)
        if not v_idx:
            return None
        q_arr = np.array(q_idx)
        v_arr = np.array(v_idx)
        return JointLimits(v_arr, q_arr, model.lowerPositionLimit[q_arr].astype(float),
                           model.upperPositionLimit[q_arr].astype(float), model.velocityLimit[v_arr].astype(float),
                           np.array(a_all[np.array(v_pos)], dtype=float))

    def bounds(self, q: Array, qd: Array, dt: float) -> tuple[Array, Array]:
        """``(lo, hi)`` on ``qdd[self.v]`` for one tick of ``dt`` [s] from ``(q, qd)`` (module docstring).

        Both sides in one pass: the lower side is the upper side of the mirrored joint ``(-q, -qd)`` below
        ``-q_min`` (negation is exact, so each side is the same floating-point sum as on its own)."""
        kernel = _compiled_bounds()
        if kernel is not None:  # the same operations, compiled (wbc.qp.compiled): the same floats
            return kernel(q, qd, dt, self.arrays)  # type: ignore[no-any-return]
        return self.numpy_bounds(q, qd, dt)

    def numpy_bounds(self, q: Array, qd: Array, dt: float) -> tuple[Array, Array]:
        """:meth:`bounds` by numpy (without numba, or with ``WBC_NUMBA=0``)."""
        x, v = q[self.q], qd[self.v]
        n = x.size
        xs, vs = np.concatenate([x, -x]), np.concatenate([v, -v])
        v_max, x_max, a, two_a, minus_a = self._mirrored
        with np.errstate(over="ignore"):  # (a joint without a velocity limit has v_max the largest float: inf here)
            braked = np.minimum((v_max - vs) / dt, _viable(xs, vs, x_max, a, two_a, dt))
        upper = np.maximum(braked, minus_a)  # >= -a_max
        hi, lo = upper[:n], -upper[n:]
        crossed = lo > hi
        if np.logical_or.reduce(crossed):
            mid = 0.5 * (lo + hi)
            lo, hi = np.where(crossed, mid, lo), np.where(crossed, mid, hi)
        return lo, hi

    @cached_property
    def _mirrored(self) -> tuple[Array, Array, Array, Array, Array]:
        """``v_max``, the upper position limit, ``a_max``, ``2 a_max`` and ``-a_max`` of the joints followed by
        their mirrors."""
        a = np.concatenate([self.a_max, self.a_max])
        return np.concatenate([self.v_max, self.v_max]), np.concatenate([self.q_max, -self.q_min]), a, 2.0 * a, -a

    def admits(self, q: Array, qd: Array, qdd: Array, dt: float) -> bool:
        """Whether ``qdd`` (all of it, shape ``(nv,)``) is within :meth:`bounds` at ``(q, qd)``
        (:func:`admitted`, on Python lists: cheaper than numpy's calls on vectors this short)."""
        q_min, q_max, v_max, a_max = self._lists
        return admitted(q[self.q].tolist(), qd[self.v].tolist(), qdd[self.v].tolist(), q_min, q_max, v_max, a_max, dt)

    @cached_property
    def arrays(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], Array, Array, Array, Array]:
        """``(q index, qd index, q_min, q_max, v_max, a_max)`` as contiguous int64 and float arrays (what
        :func:`wbc.qp.compiled.direct_tick` reads)."""
        def floats(a: Array) -> Array:
            return np.ascontiguousarray(a, dtype=np.float64)

        return (self.q.astype(np.int64), self.v.astype(np.int64), floats(self.q_min), floats(self.q_max),
                floats(self.v_max), floats(self.a_max))

    @cached_property
    def _lists(self) -> tuple[list[float], ...]:
        """``q_min``, ``q_max``, ``v_max`` and ``a_max`` as Python lists (for :meth:`admits`' loop)."""
        return (self.q_min.tolist(), self.q_max.tolist(), self.v_max.tolist(), self.a_max.tolist())


def admitted(x: Floats, v: Floats, acc: Floats, lo: Floats, hi: Floats, v_max: Floats, a_max: Floats,
             dt: float) -> bool:
    """Whether each joint ``j`` at ``(x_j, v_j)`` with acceleration ``acc_j`` is within its bounds of a tick of
    ``dt`` (:meth:`JointLimits.bounds`), read off the next state ``(x', v')`` instead of the bounds' roots: per
    side, ``v' <= v_max`` and viability (``v'^2 <= 2 a_max (q_max - x')``, or ``acc`` below the vertex of that
    quadratic, or ``v' <= 0`` where it has no root), or the cap (``acc <= -a_max``); the mirror at ``q_min``
    (its speed, acceleration and room negated: exact). To :data:`~wbc.tolerances.FEASIBILITY` of the terms.

    One loop over sequences of floats: :meth:`JointLimits.admits` runs it on lists, and the compiled tick
    (:mod:`wbc.qp.compiled`) compiles this very function."""
    for j in range(len(x)):
        a, now, ddot = a_max[j], v[j], acc[j]
        v1 = now + dt * ddot
        x1 = x[j] + dt * now + 0.5 * dt * dt * ddot
        tol = FEASIBILITY * (1.0 + v1 * v1 + 2.0 * a * (abs(x1) + abs(lo[j]) + abs(hi[j])))
        vertex = -0.5 * a * dt
        for upper in (True, False):
            if upper:
                toward, speed, present, room, margin = ddot, v1, now, 2.0 * a * (hi[j] - x1), hi[j] - x[j]
            else:
                toward, speed, present, room, margin = -ddot, -v1, -now, 2.0 * a * (x1 - lo[j]), x[j] - lo[j]
            if not toward > -a:  # at the cap: braking as hard as it may
                continue
            if not speed <= v_max[j] * (1.0 + FEASIBILITY):
                return False
            if speed * speed <= room + tol or speed < vertex:
                continue
            slope = 2.0 * present + a * dt  # (squared by a product: Python's ** 2 is libm's pow, numba's a product)
            delta = slope * slope - 4.0 * (present * present - 2.0 * a * (margin - dt * present))
            if not (speed <= 0.0 and delta < 0.0):  # (over dt^2: no root, and not moving toward the limit)
                return False
    return True


def _compiled_bounds() -> Any:
    """:func:`wbc.qp.compiled.joint_bounds` where numba runs (:func:`wbc.qp.kernels.compiled_module`, which caches
    the look-up), else None."""
    module = compiled_module()
    return None if module is None else module.joint_bounds


def _viable(x: Array, v: Array, x_max: Array, a: Array, two_a: Array, dt: float) -> Array:
    """The largest ``qdd`` after which a joint at ``(x, v)`` can still stop below ``x_max`` braking at ``a``
    (``two_a = 2 a``): the larger root of ``A qdd^2 + B qdd + C``, ``A = dt^2``, ``B = dt (2 v + a dt)``,
    ``C = v^2 - 2 a (x_max - x - dt v)``; ``-v / dt`` where there is none. (In place, the same sums in the same
    order as those formulas.)"""
    A = dt * dt
    B = 2.0 * v
    B += a * dt
    B *= dt
    C = x_max - x
    C -= dt * v
    C *= two_a
    np.subtract(v * v, C, out=C)
    delta = B * B
    delta -= 4.0 * A * C
    root = np.maximum(delta, 0.0)
    np.sqrt(root, out=root)
    root -= B  # (-B + s is s - B exactly)
    root /= 2.0 * A
    return np.where(delta >= 0.0, root, v / -dt)
