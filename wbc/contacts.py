"""Rigid contacts of a floating-base robot: the motion constraint and the force bounds.

A contact on frame ``c`` adds contact forces ``f`` to the dynamics and keeps the
frame still:

.. math:: M \\ddot q + h = S^T \\tau + J_c^T f, \\qquad J_c \\ddot q + \\dot J_c \\dot q = -K_d v_c

(``K_d`` a small damping of any residual contact velocity ``v_c``, default 0).
Forces are expressed in the contact frame (LOCAL), whose z axis is the contact
normal. The bounds, all linear in ``f`` (a pyramid approximation of the cone):

- unilateral: ``f_min <= f_z <= f_max``;
- friction: ``|f_x| <= mu f_z``, ``|f_y| <= mu f_z``;
- centre of pressure (6D contacts) inside the ``2 lx x 2 ly`` sole:
  ``|tau_x| <= ly f_z``, ``|tau_y| <= lx f_z``;
- yaw (6D contacts): ``tau_min <= tau_z <= tau_max`` with (X = lx, Y = ly)

  .. math:: \\tau_{max} = \\mu (X + Y) f_z - |Y f_x + \\mu \\tau_x| - |X f_y + \\mu \\tau_y|, \\qquad
            \\tau_{min} = -\\mu (X + Y) f_z + |Y f_x - \\mu \\tau_x| + |X f_y - \\mu \\tau_y|,

  eight rows. With the rows above this is the exact contact wrench cone of the sole: the wrenches
  that four corner forces, each in its friction pyramid, can make (Caron, Pham, Nakamura,
  "Stability of surface contacts for humanoid robots", ICRA 2015). The yaw moment left to the sole
  shrinks as its tangential force and its centre of pressure use up the corners' friction; a
  simpler ``|tau_z| <= mu min(lx, ly) f_z`` let the QP ask a lightly loaded foot for a wrench that
  its corners cannot carry, and the foot slid.

Units: N, N m, m. A contact can be ramped in or out over a duration (see
:class:`Ramp`): its force bounds scale with ``alpha(t)`` in ``[0, 1]``, so that
switching a foot off does not jump the torques.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import ConfigurationError, check_number, check_real
from wbc.registry import CONTACTS, BuildContext, Param
from wbc.robot import Robot, Terms
from wbc.spec import Node

Array = npt.NDArray[np.float64]

#: a one-sided bound's open side; finite because QP backends' infeasibility checks misread ``inf``
INF = 1e20


@dataclass(frozen=True)
class Ramp:
    """``alpha(t)``: 1 before ``start``, falling linearly to 0 at ``start + duration`` (``rising``
    reverses it). A contact whose ramp has fallen to 0 is no longer a contact."""

    start: float
    duration: float
    rising: bool = False

    def __post_init__(self) -> None:
        check_real("the ramp's start time t", self.start, "s")
        check_number("a ramp duration (seconds)", self.duration, allow_zero=True)

    def alpha(self, t: float) -> float:
        s = 1.0 if self.duration <= 0 else min(max((t - self.start) / self.duration, 0.0), 1.0)
        return s if self.rising else 1.0 - s

    def finished(self, t: float) -> bool:
        return t >= self.start + self.duration


COMMON = (Param("frame", "frame name"), Param("mu", "number > 0", "", 0.7), Param("f_min", "number >= 0", "N", 0.0),
          Param("f_max", "number > 0", "N", 2000.0), Param("kd", "number >= 0", "1/s", 0.0))


class Contact(ABC):
    """A contact on a frame: its size (3 or 6 force components), friction ``mu`` and normal-force bounds."""

    dim: int
    type_name: str = ""
    summary: str = ""
    parameters: tuple[Param, ...] = ()

    def __init__(self, frame: str, mu: float, f_min: float, f_max: float, kd: float) -> None:
        self.frame = frame
        self.mu = check_number("mu (friction coefficient)", mu)
        self.f_min = check_number("f_min (minimum normal force)", f_min, allow_zero=True)
        self.f_max = check_number("f_max (maximum normal force)", f_max)
        if self.f_max < self.f_min:
            raise ConfigurationError(f"f_max ({f_max}) must be >= f_min ({f_min})")
        self.kd = check_number("kd (contact velocity damping)", kd, allow_zero=True)
        self.frame_index = -1
        self._bounds: tuple[tuple[float, ...], tuple[Array, Array, Array]] | None = None

    def bind(self, robot: Robot) -> None:
        self.frame_index = robot.frame_id(self.frame)

    @staticmethod
    def _options(node: Node) -> dict[str, float]:
        """The numbers of a contact's YAML form that are given (each checked for its sign)."""
        positive, nonnegative = ("mu", "f_max", "lx", "ly"), ("f_min", "kd")
        return {k: node.number(k, positive=k in positive, nonnegative=k in nonnegative)
                for k in (*positive, *nonnegative) if node.has(k)}

    def to_spec(self) -> dict[str, object]:
        """The YAML form (``type``, ``frame`` and the numbers)."""
        return {"type": self.type_name, "frame": self.frame, "mu": self.mu, "f_min": self.f_min,
                "f_max": self.f_max, "kd": self.kd}

    @abstractmethod
    def jacobian(self, terms: Terms) -> Array:
        """``J_c`` in the contact frame, shape ``(dim, nv)``."""

    @abstractmethod
    def bias(self, terms: Terms) -> Array:
        """``Jdot_c qd``: the contact frame's acceleration at ``qdd = 0``, shape ``(dim,)``."""

    def motion(self, terms: Terms) -> tuple[Array, Array]:
        """``(J_c, drift)`` of ``J_c qdd + drift = 0``, with ``drift = Jdot_c qd + K_d J_c qd``;
        the Jacobian is computed once for both."""
        J = self.jacobian(terms)
        bias = self.bias(terms)
        return J, bias if self.kd == 0.0 else bias + self.kd * J.dot(terms.qd)

    def drift(self, terms: Terms) -> Array:
        """``Jdot_c qd + K_d J_c qd``, shape ``(dim,)``."""
        return self.motion(terms)[1]

    def force_bounds(self, alpha: float, cap: float = math.inf) -> tuple[Array, Array, Array]:
        """``(C, l, u)`` with ``l <= C f <= u`` for this contact's force ``f``, the normal-force bounds
        scaled by ``alpha``. While ramped (``alpha < 1``) the upper bound is ``alpha min(f_max, cap)``
        (``cap`` the robot's weight, say), so that it binds over the whole ramp, not only where
        ``alpha f_max`` falls below the force the foot carries. Kept for the last ``(alpha, cap)``:
        a contact's bounds change only while it is ramped."""
        upper = self.f_max if alpha >= 1.0 else min(self.f_max, cap)
        key = (alpha, upper, *self._parameters())
        cached = self._bounds
        if cached is None or cached[0] != key:
            bounds = self._force_bounds(alpha, upper)
            for arr in bounds:
                arr.setflags(write=False)  # shared by every caller until the key changes
            cached = self._bounds = (key, bounds)
        return cached[1]

    def _parameters(self) -> tuple[float, ...]:
        """What the bounds depend on besides ``alpha``: a changed ``mu`` (or sole size) recomputes them."""
        return (self.mu, self.f_min, self.f_max)

    @abstractmethod
    def _force_bounds(self, alpha: float, upper: float) -> tuple[Array, Array, Array]:
        """:meth:`force_bounds`, computed, with the normal force at most ``alpha upper``."""

    def _pyramid(self, alpha: float, upper: float) -> tuple[list[Array], list[float], list[float]]:
        """Rows on ``(f_x, f_y, f_z)``: the normal bounds and the four friction faces."""
        mu = self.mu
        rows = [np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, -mu]), np.array([-1.0, 0.0, -mu]),
                np.array([0.0, 1.0, -mu]), np.array([0.0, -1.0, -mu])]
        lo = [alpha * self.f_min, -INF, -INF, -INF, -INF]
        hi = [alpha * upper, 0.0, 0.0, 0.0, 0.0]
        return rows, lo, hi


@CONTACTS.register
class PointContact(Contact):
    """A point contact: 3 force components in the contact frame, no moments."""

    dim = 3
    type_name = "point"
    summary = "a point contact: 3 force components in the contact frame, friction pyramid"
    parameters = COMMON

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> PointContact:
        return cls(node.string("frame", required=True), **cls._options(node))

    def __init__(self, frame: str, mu: float = 0.7, f_min: float = 0.0, f_max: float = 2000.0,
                 kd: float = 0.0) -> None:
        super().__init__(frame, mu, f_min, f_max, kd)

    def jacobian(self, terms: Terms) -> Array:
        robot = terms.robot
        return np.asarray(pin.getFrameJacobian(robot.model, robot.data, self.frame_index, pin.LOCAL)[:3])

    def bias(self, terms: Terms) -> Array:
        robot = terms.robot
        acc = pin.getFrameClassicalAcceleration(robot.model, robot.data, self.frame_index, pin.LOCAL)
        return np.asarray(acc.linear)

    def _force_bounds(self, alpha: float, upper: float) -> tuple[Array, Array, Array]:
        rows, lo, hi = self._pyramid(alpha, upper)
        return np.array(rows), np.array(lo), np.array(hi)


@CONTACTS.register
class Contact6D(Contact):
    """A flat sole in contact: the full wrench ``(f, tau)`` in the sole frame, centre of pressure
    inside the rectangle of half-lengths ``lx`` (along the sole's x) and ``ly`` [m]."""

    dim = 6
    type_name = "contact_6d"
    summary = "a flat sole: the wrench in the sole frame, in its exact contact wrench cone"
    parameters = (COMMON[0], Param("lx", "number > 0", "m", doc="half length of the sole"),
                  Param("ly", "number > 0", "m", doc="half width of the sole"), *COMMON[1:])

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> Contact6D:
        options = cls._options(node)
        frame = node.string("frame", required=True)
        for key in ("lx", "ly"):
            if key not in options:
                raise node.error(key, "a 6D contact needs the sole's half sizes lx and ly [m]")
        return cls(frame, **options)

    def to_spec(self) -> dict[str, object]:
        spec = super().to_spec()
        return {"type": spec.pop("type"), "frame": spec.pop("frame"), "lx": self.lx, "ly": self.ly, **spec}

    def __init__(self, frame: str, lx: float, ly: float, mu: float = 0.7, f_min: float = 0.0,
                 f_max: float = 2000.0, kd: float = 0.0) -> None:
        super().__init__(frame, mu, f_min, f_max, kd)
        self.lx = check_number("lx (half length of the sole)", lx)
        self.ly = check_number("ly (half width of the sole)", ly)

    def jacobian(self, terms: Terms) -> Array:
        robot = terms.robot
        return np.asarray(pin.getFrameJacobian(robot.model, robot.data, self.frame_index, pin.LOCAL))

    def bias(self, terms: Terms) -> Array:
        """The spatial acceleration at ``qdd = 0`` (a rigid 6D contact keeps the frame's twist zero)."""
        robot = terms.robot
        acc = pin.getFrameAcceleration(robot.model, robot.data, self.frame_index, pin.LOCAL)
        return np.asarray(acc.vector)

    def _parameters(self) -> tuple[float, ...]:
        return (*super()._parameters(), self.lx, self.ly)

    def _force_bounds(self, alpha: float, upper: float) -> tuple[Array, Array, Array]:
        rows3, lo, hi = self._pyramid(alpha, upper)
        rows = [np.concatenate([r, np.zeros(3)]) for r in rows3]
        X, Y, mu = self.lx, self.ly, self.mu
        # centre of pressure: |tau_x| <= Y f_z, |tau_y| <= X f_z
        for axis, half in ((3, Y), (4, X)):
            for sign in (1.0, -1.0):
                row = np.zeros(6)
                row[axis], row[2] = sign, -half
                rows.append(row)
        # yaw: +-tau_z + s1 (Y f_x +- mu tau_x) + s2 (X f_y +- mu tau_y) <= mu (X + Y) f_z, every s1, s2
        for side in (1.0, -1.0):
            for s1 in (1.0, -1.0):
                for s2 in (1.0, -1.0):
                    rows.append(np.array([s1 * Y, s2 * X, -mu * (X + Y), side * s1 * mu, side * s2 * mu, side]))
        lo += [-INF] * (len(rows) - len(lo))
        hi += [0.0] * (len(rows) - len(hi))
        return np.array(rows), np.array(lo), np.array(hi)
