"""The constraints a hybrid position/force task moves on (the paper's eq. 39): surfaces, and a velocity form.

A constraint acts on a frame's origin, position ``x`` [m] and velocity ``v = xd`` [m/s], world axes, and is
turned into one acceleration-level row with a unit normal ``g``,

.. math:: g^T \\ddot x = r,

``g`` also the direction of the contact force: it points out of the surface, to the side the frame comes
from (where ``phi > 0``).

- A **holonomic** surface ``phi(x) = 0`` (:class:`Holonomic`: :class:`Plane`, :class:`Sphere`, or
  :class:`SurfaceFunction` with a user's ``phi`` and gradient) is made an attractor as every task,
  ``phi_dd + kd phi_d + kp phi = 0``; with ``phi_d = grad^T v`` and ``phi_dd = grad^T xdd + v^T H v``
  (``H`` the Hessian of ``phi``) the row is ``g = grad / |grad|``,
  ``r = -(v^T H v + kd grad^T v + kp phi) / |grad|``. ``|phi| / |grad|`` is the distance to it (exact for a
  plane and a sphere, first order otherwise).
- The **non-holonomic** form (:class:`VelocityConstraint`), ``a(x)^T v = beta``, eq. (39) in the frame's
  coordinates, at acceleration level ``a^T xdd + (da/dx v)^T v = -kd (a^T v - beta)``; ``g = a / |a|``. It
  has no position to come back to and no distance.

Each type is registered in :data:`wbc.registry.SURFACES` with its YAML form (the Python-only
:class:`SurfaceFunction` and a callable :class:`VelocityConstraint` have none); :func:`read_surface` reads a
task's ``surface`` key.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError, ShapeError, check_number, check_real, check_vector
from wbc.registry import SURFACES, Param, TargetContext, read_registered
from wbc.spec import Node, keys_text, kind_text

Array = npt.NDArray[np.float64]
VectorField = Callable[[Array], npt.ArrayLike]

#: the step [m] of the central differences of a :class:`SurfaceFunction`'s gradient when it gives no Hessian
HESSIAN_STEP = 1e-5


def _unit(name: str, value: npt.ArrayLike) -> Array:
    vec = check_vector(name, value, 3)
    norm = float(np.linalg.norm(vec))
    if not norm > 0:
        raise ShapeError(f"{name} must be a non-zero 3-vector, got {vec.tolist()}")
    return vec / norm


def tangent_basis(g: Array) -> Array:
    """Two orthonormal rows ``(2, 3)`` orthogonal to the unit ``g`` (built from the world axis least aligned
    with ``g``; a task's rows depend only on their span, so on no choice made here)."""
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(g)))] = 1.0
    t1 = axis - (axis @ g) * g
    t1 /= np.linalg.norm(t1)
    return np.vstack([t1, np.cross(g, t1)])


class Surface(ABC):
    """A constraint on a frame's origin (see the module docstring)."""

    type_name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    parameters: ClassVar[tuple[Param, ...]] = ()

    @abstractmethod
    def row(self, x: Array, v: Array, t: float, kp: float, kd: float) -> tuple[Array, float]:
        """``(g, r)``: the unit normal and the right side of ``g^T xdd = r`` at position ``x`` [m], velocity ``v``
        [m/s], time ``t`` [s], with the attractor's gains ``kp`` [1/s^2] and ``kd`` [1/s]."""

    def distance(self, x: Array) -> float | None:
        """The distance [m] from ``x`` to the surface; None for a constraint without one (a velocity form)."""
        return None

    @abstractmethod
    def describe(self) -> str:
        """One phrase for messages (``plane through [0.3, 0, 0.5] with normal [0, 0, 1]``)."""

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> Surface:
        raise ConfigurationError(f"surface {cls.__name__} has no stack-file form")

    def to_spec(self) -> dict[str, object]:
        raise ConfigurationError(f"surface {type(self).__name__} has no stack-file form; it is defined in Python")


class Holonomic(Surface):
    """A surface ``phi(x) = 0`` given by ``phi`` [m], its gradient and its Hessian."""

    @abstractmethod
    def value(self, x: Array) -> float:
        """``phi(x)``, ``> 0`` on the free side."""

    @abstractmethod
    def gradient(self, x: Array) -> Array:
        """``d phi / dx``, shape ``(3,)``."""

    @abstractmethod
    def hessian(self, x: Array) -> Array:
        """``d^2 phi / dx^2``, shape ``(3, 3)``."""

    def row(self, x: Array, v: Array, t: float, kp: float, kd: float) -> tuple[Array, float]:
        grad = self.gradient(x)
        scale = float(np.linalg.norm(grad))
        if not scale > 0:
            raise ConfigurationError(f"the gradient of the surface {self.describe()} vanishes at x = {x.tolist()}: "
                                     "no normal there")
        r = -(float(v @ self.hessian(x) @ v) + kd * float(grad @ v) + kp * self.value(x)) / scale
        return grad / scale, r

    def distance(self, x: Array) -> float | None:
        return abs(self.value(x)) / float(np.linalg.norm(self.gradient(x)))


def _text(vec: Array) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in vec) + "]"


@SURFACES.register
class Plane(Holonomic):
    """``phi = n^T (x - p)``: the plane through ``point`` with unit ``normal`` (e.g. a table top, ``n = z``)."""

    type_name = "plane"
    summary = "a plane through point with normal (pointing to the free side): phi = n . (x - point)"
    parameters = (Param("normal", "3 numbers (made unit)", "", [0.0, 0.0, 1.0]),
                  Param("point", "3 numbers, or initial (the frame at q_rest)", "m", "initial"))

    def __init__(self, normal: npt.ArrayLike, point: npt.ArrayLike) -> None:
        self.normal = _unit("the plane's normal", normal)
        self.point = check_vector("the plane's point", point, 3, "m")

    def value(self, x: Array) -> float:
        return float(self.normal @ (x - self.point))

    def gradient(self, x: Array) -> Array:
        return self.normal

    def hessian(self, x: Array) -> Array:
        return np.zeros((3, 3))

    def describe(self) -> str:
        return f"plane through {_text(self.point)} with normal {_text(self.normal)}"

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> Plane:
        point = context.initial.copy() if node.raw("point", "initial") == "initial" else node.vector("point", 3)
        return cls(node.vector("normal", 3, node.raw("normal", [0.0, 0.0, 1.0])), point)

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "normal": self.normal.tolist(), "point": self.point.tolist()}


@SURFACES.register
class Sphere(Holonomic):
    """``phi = |x - c| - R`` (the frame outside the ball, ``inside: false``) or ``R - |x - c|`` (inside)."""

    type_name = "sphere"
    summary = "a sphere of center and radius, the frame outside it (or inside): phi = +-(|x - center| - radius)"
    parameters = (Param("center", "3 numbers", "m"), Param("radius", "number > 0", "m"),
                  Param("inside", "true: the frame moves inside the sphere", "", False))

    def __init__(self, center: npt.ArrayLike, radius: float, inside: bool = False) -> None:
        self.center = check_vector("the sphere's center", center, 3, "m")
        self.radius = check_number("the sphere's radius (m)", radius)
        self.inside = bool(inside)
        self._sign = -1.0 if self.inside else 1.0

    def _offset(self, x: Array) -> tuple[Array, float]:
        d = x - self.center
        norm = float(np.linalg.norm(d))
        if not norm > 0:
            raise ConfigurationError(f"the frame is at the center of the {self.describe()}: no normal there")
        return d, norm

    def value(self, x: Array) -> float:
        return self._sign * (float(np.linalg.norm(x - self.center)) - self.radius)

    def gradient(self, x: Array) -> Array:
        d, norm = self._offset(x)
        return self._sign * d / norm

    def hessian(self, x: Array) -> Array:
        d, norm = self._offset(x)
        u = d / norm
        return self._sign * (np.eye(3) - np.outer(u, u)) / norm

    def describe(self) -> str:
        return f"sphere of center {_text(self.center)} and radius {self.radius:g} m" + (" (inside)" if self.inside
                                                                                       else "")

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> Sphere:
        return cls(node.vector("center", 3), node.number("radius", positive=True), node.boolean("inside", False))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "center": self.center.tolist(), "radius": self.radius, "inside": self.inside}


class SurfaceFunction(Holonomic):
    """A user's surface: ``phi(x)`` [m] (``> 0`` on the free side), its ``gradient(x)`` and, optionally, its
    ``hessian(x)`` (else central differences of the gradient, step :data:`HESSIAN_STEP`). Python only."""

    def __init__(self, phi: Callable[[Array], float], gradient: VectorField,
                 hessian: Callable[[Array], npt.ArrayLike] | None = None, name: str = "user surface") -> None:
        if not (callable(phi) and callable(gradient) and (hessian is None or callable(hessian))):
            raise ConfigurationError("a SurfaceFunction takes callables phi(x) -> float, gradient(x) -> (3,) and "
                                     "optionally hessian(x) -> (3, 3)")
        self._phi, self._gradient, self._hessian, self.name = phi, gradient, hessian, name

    def value(self, x: Array) -> float:
        return check_real(f"{self.name}: phi(x)", self._phi(x), "m")

    def gradient(self, x: Array) -> Array:
        return check_vector(f"{self.name}: gradient(x)", self._gradient(x), 3)

    def hessian(self, x: Array) -> Array:
        if self._hessian is not None:
            H = np.asarray(self._hessian(x), dtype=float)
            if H.shape != (3, 3) or not np.all(np.isfinite(H)):
                raise ShapeError(f"{self.name}: hessian(x) must be a finite 3x3 matrix, got shape {H.shape}")
            return H
        h = HESSIAN_STEP
        columns = [(self.gradient(x + h * e) - self.gradient(x - h * e)) / (2 * h) for e in np.eye(3)]
        H = np.column_stack(columns)
        return np.asarray(0.5 * (H + H.T))

    def describe(self) -> str:
        return self.name


@SURFACES.register
class VelocityConstraint(Surface):
    """The non-holonomic form ``a(x)^T v = speed`` (eq. 39): a constant direction ``a`` (YAML), or a callable
    ``a(x)`` with its Jacobian ``da/dx`` (Python). Its row keeps ``a^T v`` at ``speed`` with damping ``kd``;
    ``kp`` has nothing to act on."""

    type_name = "velocity"
    summary = "the non-holonomic form n . v = speed (eq. 39): no position along n, no distance"
    parameters = (Param("normal", "3 numbers (made unit)", ""), Param("speed", "number", "m/s", 0.0))

    def __init__(self, normal: npt.ArrayLike | VectorField, speed: float = 0.0,
                 jacobian: Callable[[Array], npt.ArrayLike] | None = None) -> None:
        self.speed = check_real("the velocity constraint's speed", speed, "m/s")
        self.normal: Array | None = None
        if callable(normal):
            if jacobian is None or not callable(jacobian):
                raise ConfigurationError("a velocity constraint with a direction field a(x) needs its jacobian "
                                         "da/dx(x) -> (3, 3) as well")
            self._field, self._jacobian = normal, jacobian
        else:
            unit = self.normal = _unit("the velocity constraint's normal", normal)
            self._field, self._jacobian = (lambda x: unit), (lambda x: np.zeros((3, 3)))

    def row(self, x: Array, v: Array, t: float, kp: float, kd: float) -> tuple[Array, float]:
        a = check_vector("the velocity constraint's a(x)", self._field(x), 3)
        J = np.asarray(self._jacobian(x), dtype=float)
        if J.shape != (3, 3) or not np.all(np.isfinite(J)):
            raise ShapeError(f"the velocity constraint's da/dx(x) must be a finite 3x3 matrix, got shape {J.shape}")
        scale = float(np.linalg.norm(a))
        if not scale > 0:
            raise ConfigurationError(f"the velocity constraint's direction vanishes at x = {x.tolist()}")
        return a / scale, (-float((J @ v) @ v) - kd * (float(a @ v) - self.speed)) / scale

    def describe(self) -> str:
        if self.normal is None:
            return f"velocity constraint a(x) . v = {self.speed:g} m/s"
        return f"velocity constraint {_text(self.normal)} . v = {self.speed:g} m/s"

    @classmethod
    def from_spec(cls, node: Node, context: TargetContext) -> VelocityConstraint:
        return cls(node.vector("normal", 3), node.number("speed", 0.0))

    def to_spec(self) -> dict[str, object]:
        if self.normal is None:
            raise ConfigurationError("a velocity constraint with a direction field a(x) is defined in Python; it has "
                                     "no stack-file form")
        return {"type": self.type_name, "normal": self.normal.tolist(), "speed": self.speed}


def read_surface(node: Node, key: str, context: TargetContext) -> Surface:
    """A task's ``surface`` under ``key``: a mapping with a registered ``type`` (``point: initial`` is the
    frame's position at ``q_rest``, ``context.initial``)."""
    raw = node.raw(key, required=True)
    kind = raw.get("type") if isinstance(raw, Mapping) else None
    if kind not in SURFACES:
        raise node.error(key, f"a surface must be a mapping with a type in {keys_text(SURFACES.names())}; got "
                         f"{kind_text(raw)}")
    cls = SURFACES.get(kind)
    surface: Surface = read_registered(cls, node, key, raw, context)
    return surface

