"""A QP's minimiser from a guess of its active set, kept only when the KKT conditions prove it.

For the convex QP of :class:`~wbc.qp.problem.QPProblem`,
``min 1/2 x^T H x + g^T x`` s.t. ``A x = b``, ``l <= C x <= u``, and a guess of the rows of
``C`` held at their upper bound (``upper``) and at their lower bound (``lower``), one linear
solve gives the point and multipliers of that active set ``W``:

.. math:: \\begin{bmatrix} H & A^T & C_W^T \\\\ A & 0 & 0 \\\\ C_W & 0 & 0 \\end{bmatrix}
          \\begin{bmatrix} x \\\\ y \\\\ z_W \\end{bmatrix} =
          \\begin{bmatrix} -g \\\\ b \\\\ d_W \\end{bmatrix}, \\qquad d_W = (u_{upper}, l_{lower}),

with the multipliers' sign convention ``H x + g + A^T y + C^T z = 0`` (``z = 0`` off ``W``).
Complementarity then holds by construction, and ``x`` is a minimiser of the QP exactly when

- stationarity and the equalities hold to round-off (the solve was accurate: the matrix is
  singular when ``W`` holds dependent rows, or ``H`` is singular on the constraints' null space);
- every row of ``C`` is within its bounds (primal feasibility);
- ``z >= 0`` on the upper bounds and ``z <= 0`` on the lower ones (dual feasibility),

which are the KKT conditions, sufficient for a convex QP. Each is checked to :data:`TOLERANCE`,
absolute on a problem normalised as the cascade hands it over (unit constraint rows, the cost's
largest entry 1; see :meth:`wbc.cascade._Run.solve`). A control loop's active set seldom changes
from one tick to the next, so that the previous tick's set is usually still the answer: a solve
of the ``(n + m) x (n + m)`` KKT matrix, at round-off, in place of an iterative QP solve.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack

from wbc.qp.problem import Array, QPProblem

Mask = npt.NDArray[np.bool_]

#: tolerance of the stationarity, feasibility and multiplier-sign checks (normalised problem)
TOLERANCE = 1e-9


class ActiveSet(NamedTuple):
    """Masks over the rows of ``C``: those held at ``u`` (``upper``) and at ``l`` (``lower``)."""

    upper: Mask
    lower: Mask

    @staticmethod
    def of_solution(problem: QPProblem, x: Array, z: Array) -> ActiveSet:
        """The rows at a bound at a solver's ``x`` (to :data:`TOLERANCE`, relative to the bound's
        size) whose multiplier ``z`` pushes against it: ``z > 0`` upper, ``z < 0`` lower. The sign
        alone is not enough: an iterative solver leaves multipliers of ~1e-77 on inactive rows."""
        cx = problem.C @ x
        at_upper = problem.u - cx <= TOLERANCE * (1.0 + np.abs(problem.u))
        at_lower = cx - problem.l <= TOLERANCE * (1.0 + np.abs(problem.l))
        return ActiveSet(at_upper & (z > 0.0), at_lower & (z < 0.0))


class KktPoint(NamedTuple):
    """``x`` and the inequality multipliers ``z`` (zero off the active set) of one KKT solve."""

    x: Array
    z: Array


def solve_on(problem: QPProblem, active: ActiveSet) -> KktPoint | None:
    """The KKT point of ``active`` (the module docstring's system), or None when the solve is not
    accurate (a singular or nearly singular matrix) or not finite."""
    H, A, C = problem.H, problem.A, problem.C
    up, lo = active.upper, active.lower
    K = np.vstack([A, C[up], C[lo]])
    d = np.concatenate([problem.b, problem.u[up], problem.l[lo]])
    n, m = problem.n, K.shape[0]
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = H
    kkt[:n, n:] = K.T
    kkt[n:, :n] = K
    rhs = np.concatenate([-problem.g, d])
    *_, solution, info = scipy.linalg.lapack.dgesv(kkt, rhs)
    if info != 0 or not np.all(np.isfinite(solution)):
        return None
    residual = kkt @ solution - rhs
    if np.max(np.abs(residual), initial=0.0) > TOLERANCE * (1.0 + float(np.max(np.abs(rhs), initial=0.0))):
        return None
    x = solution[:n]
    z = np.zeros(C.shape[0])
    n_eq, n_up = A.shape[0], int(np.count_nonzero(up))
    z[up] = solution[n + n_eq : n + n_eq + n_up]
    z[lo] = solution[n + n_eq + n_up :]
    return KktPoint(x, z)


def feasible(problem: QPProblem, x: Array) -> bool:
    """Every inequality holds at ``x`` to :data:`TOLERANCE` (relative to the bound's size)."""
    if not problem.C.shape[0]:
        return True
    cx = problem.C @ x
    over = cx - problem.u > TOLERANCE * (1.0 + np.abs(problem.u))
    under = problem.l - cx > TOLERANCE * (1.0 + np.abs(problem.l))
    return not bool(np.any(over) or np.any(under))


def optimal(problem: QPProblem, point: KktPoint, active: ActiveSet) -> bool:
    """The KKT conditions at a point of :func:`solve_on`: primal and dual feasibility."""
    z = point.z
    signs_ok = not (np.any(z[active.upper] < -TOLERANCE) or np.any(z[active.lower] > TOLERANCE))
    return signs_ok and feasible(problem, point.x)


def solve_if_optimal(problem: QPProblem, active: ActiveSet) -> KktPoint | None:
    """The QP's minimiser when ``active`` is its active set (proved by the KKT conditions), else None."""
    point = solve_on(problem, active)
    return point if point is not None and optimal(problem, point, active) else None
