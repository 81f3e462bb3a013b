"""Metrics ``N``: the weighting of the motor command in ``u^T N u`` (paper Sect. 2.2, 3.2).

==========  =================================  ==============================
name        ``N``                              resulting law (fixed base)
==========  =================================  ==============================
``M^-2``    ``M^-1 M^-1``                      resolved acceleration, eq. (29)
``M^-1``    ``M^-1``                           Khatib's operational space, eq. (30)
``I``       identity                           eq. (31)
``torque``  ``diag(tau_max^-2)``               load shared by motor strength
matrix      a constant SPD ``(nu, nu)`` array
callable    ``f(terms) -> (nu, nu)`` SPD array  re-checked every tick
==========  =================================  ==============================

Units: ``N`` weighs torques, so ``u^T N u`` is in ``[N m]^2 [N]`` (the metric's units).

A muscle robot's command is its muscle forces (:mod:`wbc.muscles`): ``N`` weighs them, ``(nm, nm)``;
``I`` gives eq. (22), ``torque`` is ``diag(f_max^-2)`` (the load shared by the muscles' strength), and the
inertia metrics, which weigh joint torques, do not apply.
On a floating base, ``M^-1`` is replaced by ``S M^-1 S^T``, the block of the
inverse inertia seen by the actuated joints (``S`` selects them); on a fixed
base ``S = I`` and the two coincide.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from wbc.errors import MetricError, UnknownChoiceError
from wbc.qp.nullspace import LOWER
from wbc.robot import Robot, Terms
from wbc.tolerances import SYMMETRY

Array = npt.NDArray[np.float64]
MetricSpec = str | npt.ArrayLike | Callable[[Terms], npt.ArrayLike]

METRIC_NAMES = ("M^-2", "M^-1", "I", "torque")


def check_spd(matrix: npt.ArrayLike, size: int, what: str = "metric") -> Array:
    """Return ``matrix`` as a float array after checking it is a ``size x size`` SPD matrix."""
    arr = np.asarray(matrix, dtype=float)
    if arr.shape != (size, size):
        raise MetricError(f"{what} must have shape ({size}, {size}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise MetricError(f"{what} must be finite")
    scale = max(1.0, float(np.max(np.abs(arr))))
    if np.max(np.abs(arr - arr.T)) > SYMMETRY * scale:
        raise MetricError(f"{what} must be symmetric (a symmetric positive-definite matrix)")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise MetricError(f"{what} must be positive definite; its smallest eigenvalue is "
                          f"{np.linalg.eigvalsh(arr)[0]:.3g}") from None
    return arr


class Metric:
    """A metric ``N`` of the actuated torques, evaluated at each tick by :meth:`matrix`."""

    def __init__(self, spec: MetricSpec, robot: Robot) -> None:
        self.robot = robot
        self.spec = spec
        nu = robot.nu
        self._constant: Array | None = None
        self._function: Callable[[Terms], npt.ArrayLike] | None = None
        self._constant_factor: Array | None = None
        if isinstance(spec, str):
            if spec not in METRIC_NAMES:
                raise UnknownChoiceError("metric", spec, [*METRIC_NAMES, "an SPD matrix", "a callable"])
            self.name = spec
            if robot.muscles is not None and spec in ("M^-2", "M^-1"):
                raise MetricError(
                    f"metric {spec!r} weighs joint torques by the inertia; {robot.name}'s command is its "
                    f"{robot.nu} muscle forces: use 'I' (eq. 22), 'torque' (diag(f_max^-2), the load shared by the "
                    f"muscles' strength) or a ({robot.nu}, {robot.nu}) SPD matrix")
            if spec == "I":
                self._constant = np.eye(nu)
            elif spec == "torque":
                tau = robot.effort_limit
                if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
                    raise MetricError(
                        f"metric 'torque' needs finite positive effort limits; {robot.name} has {tau}"
                    )
                self._constant = np.diag(tau**-2.0)
        elif callable(spec):
            self.name = getattr(spec, "__name__", "callable")
            self._function = spec
        else:
            self.name = "matrix"
            self._constant = check_spd(spec, nu)

        if self._constant is not None:
            self._constant_factor = np.asarray(np.linalg.cholesky(np.linalg.inv(self._constant)), dtype=float)

    def matrix(self, terms: Terms) -> Array:
        """``N`` at this tick, shape ``(nu, nu)``."""
        if self._constant is not None:
            return self._constant
        if self._function is not None:
            return check_spd(self._function(terms), self.robot.nu, f"metric {self.name!r} at this tick")
        minv_a = actuated_inverse_inertia(terms)
        return minv_a @ minv_a if self.name == "M^-2" else minv_a

    def factor(self, terms: Terms) -> Array | None:
        """Fixed base: ``S`` with ``S S^T = N^-1`` at this tick, by its closed form where there is one (``M``
        for ``M^-2``, the Cholesky factor of ``M`` for ``M^-1``, ``diag(tau_max)`` for ``torque``, once for a
        constant matrix); None on a floating base or for a callable (the cascade factors its cost)."""
        if terms.robot.n_unactuated:
            return None
        if self._constant_factor is not None:
            return self._constant_factor
        if self._function is not None:
            return None
        if self.name == "M^-2":
            return terms.M
        L, info = lapack.dpotrf(terms.M, LOWER, 1)  # (clean: the upper triangle zeroed)
        return L if info == 0 else None

    @property
    def is_function(self) -> bool:
        """Whether ``N`` is a callable's, evaluated (and checked) at every tick."""
        return self._function is not None

    @property
    def constant_factor(self) -> Array | None:
        """The factor ``S`` (``S S^T = N^-1``) of a constant metric (``I``, ``torque``, a matrix), made once; None
        for the inertia metrics and a callable."""
        return self._constant_factor

    def describe(self) -> str:
        return self.name


def actuated_inverse_inertia(terms: Terms) -> Array:
    """``S M^-1 S^T``: the inverse inertia seen by the actuated joints (``M^-1`` on a fixed base)."""
    k = terms.robot.n_unactuated
    return terms.Minv if k == 0 else terms.Minv[k:, k:]
