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

- stationarity and the equalities hold to round-off (the solve was accurate). The matrix is
  factorised with a tiny ``-delta I`` in its lower right block (:data:`DUAL_REGULARIZATION`),
  so that dependent but consistent rows in ``A, C_W`` are solved, not refused, and refined
  iteratively on the system without it; inconsistent rows, or ``H`` singular on the
  constraints' null space, fail this check;
- every row of ``C`` is within its bounds (primal feasibility);
- ``z >= 0`` on the upper bounds and ``z <= 0`` on the lower ones (dual feasibility),

which are the KKT conditions, sufficient for a convex QP. On a problem normalised as the cascade
hands it over (unit constraint rows, the cost's largest entry 1; see :meth:`wbc.cascade._Run.solve`)
stationarity and the multiplier signs are checked to :data:`TOLERANCE` (absolute), the bounds to
:data:`TOLERANCE` relative to each bound's size, the equalities and active bounds of the KKT system
to :data:`CONSTRAINT_TOLERANCE` relative to the largest right-hand side. An infinite bound is never
active. A control loop's active set seldom changes
from one tick to the next, so that the previous tick's set, or one a row or two away from it
(:func:`solve_from`), is usually the answer: a solve or two of the ``(n + m) x (n + m)`` KKT
matrix, at round-off, in place of an iterative QP solve.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack

from wbc.qp.problem import Array, QPProblem
from wbc.tolerances import CONSTRAINT_TOLERANCE, DUAL_REGULARIZATION
from wbc.tolerances import KKT_TOLERANCE as TOLERANCE

Mask = npt.NDArray[np.bool_]

#: steps of iterative refinement of a KKT solve, on the system without its ``-delta I`` block
REFINEMENT_STEPS = 1


class ActiveSet(NamedTuple):
    """Masks over the rows of ``C``: those held at ``u`` (``upper``) and at ``l`` (``lower``)."""

    upper: Mask
    lower: Mask

    @staticmethod
    def at_point(problem: QPProblem, x: Array) -> ActiveSet:
        """The rows at a bound at ``x`` (to :data:`TOLERANCE`, relative to the bound's size)."""
        cx = problem.C @ x
        at_upper, at_lower = _at_bounds(problem, cx)
        return ActiveSet(at_upper, at_lower & ~at_upper)

    @staticmethod
    def of_solution(problem: QPProblem, x: Array, z: Array) -> ActiveSet:
        """The rows at a bound at a solver's ``x`` (to :data:`TOLERANCE`, relative to the bound's
        size) whose multiplier ``z`` pushes against it: ``z > 0`` upper, ``z < 0`` lower. The sign
        alone is not enough: an iterative solver leaves multipliers of ~1e-77 on inactive rows."""
        cx = problem.C @ x
        at_upper, at_lower = _at_bounds(problem, cx)
        return ActiveSet(at_upper & (z > 0.0), at_lower & (z < 0.0))


def _at_bounds(problem: QPProblem, cx: Array) -> tuple[Mask, Mask]:
    """The rows of ``C x`` (given) at their finite upper and lower bounds, to :data:`TOLERANCE`
    relative to the bound's size (an infinite side is never active)."""
    with np.errstate(invalid="ignore"):  # inf - inf on an infinite side, masked below
        at_upper = (problem.u - cx <= TOLERANCE * (1.0 + np.abs(problem.u))) & np.isfinite(problem.u)
        at_lower = (cx - problem.l <= TOLERANCE * (1.0 + np.abs(problem.l))) & np.isfinite(problem.l)
    return at_upper, at_lower


class KktPoint(NamedTuple):
    """``x`` and the inequality multipliers ``z`` (zero off the active set) of one KKT solve."""

    x: Array
    z: Array


def solve_on(problem: QPProblem, active: ActiveSet) -> KktPoint | None:
    """The KKT point of ``active`` (the module docstring's system), or None when the solve is not
    accurate (a singular or nearly singular matrix) or not finite."""
    H, A, C = problem.H, problem.A, problem.C
    up, lo = active.upper, active.lower
    n_up, n_lo = int(np.count_nonzero(up)), int(np.count_nonzero(lo))
    if n_up or n_lo:
        K = np.vstack([A, C[up], C[lo]])
        d = np.concatenate([problem.b, problem.u[up], problem.l[lo]])
    else:
        K, d = A, problem.b
    n, m = problem.n, K.shape[0]
    kkt = np.empty((n + m, n + m))
    kkt[:n, :n] = H
    kkt[:n, n:] = K.T
    kkt[n:, :n] = K
    kkt[n:, n:] = 0.0
    kkt.flat[n * (n + m) + n :: n + m + 1] = -DUAL_REGULARIZATION  # the (2, 2) block: -delta I
    rhs = np.concatenate([-problem.g, d])
    lu, piv, info = scipy.linalg.lapack.dgetrf(kkt)
    if info != 0:
        return None
    solution, info = scipy.linalg.lapack.dgetrs(lu, piv, rhs)
    for _ in range(REFINEMENT_STEPS):  # iterative refinement towards the system without delta
        residual = rhs - kkt @ solution
        residual[n:] -= DUAL_REGULARIZATION * solution[n:]
        step, info = scipy.linalg.lapack.dgetrs(lu, piv, residual)
        solution += step
    residual = kkt @ solution - rhs
    residual[n:] += DUAL_REGULARIZATION * solution[n:]  # that of the system without delta
    if info != 0 or not np.isfinite(solution).all():
        return None
    # stationarity to TOLERANCE of the gradient's size, the constraints to CONSTRAINT_TOLERANCE of theirs
    if float(np.abs(residual[:n]).max()) > TOLERANCE * (1.0 + float(np.abs(problem.g).max(initial=0.0))):
        return None
    if m and float(np.abs(residual[n:]).max()) > CONSTRAINT_TOLERANCE * (1.0 + float(np.abs(d).max())):
        return None
    z = np.zeros(C.shape[0])
    if n_up or n_lo:
        start = n + A.shape[0]
        z[up] = solution[start : start + n_up]
        z[lo] = solution[start + n_up :]
    return KktPoint(solution[:n], z)


def _bound_violations(problem: QPProblem, x: Array) -> tuple[Array, Array]:
    """How far ``C x`` is over ``u`` and under ``l``, relative to each bound's size (``-inf`` on an
    infinite side: it is never violated)."""
    cx = problem.C @ x
    with np.errstate(invalid="ignore"):  # inf / inf on an infinite side, replaced below
        over = np.where(np.isfinite(problem.u), (cx - problem.u) / (1.0 + np.abs(problem.u)), -np.inf)
        under = np.where(np.isfinite(problem.l), (problem.l - cx) / (1.0 + np.abs(problem.l)), -np.inf)
    return over, under


def _wrong_signs(point: KktPoint, active: ActiveSet) -> Array:
    """How far each active row's multiplier has the wrong sign (``-z`` at ``u``, ``z`` at ``l``; 0 off ``W``)."""
    return np.where(active.upper, -point.z, 0.0) + np.where(active.lower, point.z, 0.0)


def feasible(problem: QPProblem, x: Array) -> bool:
    """Every inequality holds at ``x`` to :data:`TOLERANCE` (relative to the bound's size)."""
    if not problem.C.shape[0]:
        return True
    over, under = _bound_violations(problem, x)
    return max(float(over.max()), float(under.max())) <= TOLERANCE


def optimal(problem: QPProblem, point: KktPoint, active: ActiveSet) -> bool:
    """The KKT conditions at a point of :func:`solve_on`: primal and dual feasibility."""
    wrong = _wrong_signs(point, active)
    return (not wrong.size or float(wrong.max()) <= TOLERANCE) and feasible(problem, point.x)


def solve_if_optimal(problem: QPProblem, active: ActiveSet) -> KktPoint | None:
    """The QP's minimiser when ``active`` is its active set (proved by the KKT conditions), else None."""
    point = solve_on(problem, active)
    return point if point is not None and optimal(problem, point, active) else None


def solve_from(problem: QPProblem, guess: ActiveSet, solves: int = 3) -> tuple[KktPoint, ActiveSet] | None:
    """The QP's minimiser and active set, searched from ``guess`` by single-row changes, breadth
    first, in at most ``solves`` KKT solves: a set whose KKT point violates a bound is followed by
    the set with the most violated row added; one with a multiplier of the wrong sign, by the set
    with the worst such row removed (both, when both happen). With the default 3, every set one
    row away from ``guess`` whose two checks point at that row is found. None when no set met is
    proved optimal; every point returned satisfies the KKT conditions."""
    queue = [ActiveSet(guess.upper.copy(), guess.lower.copy())]
    for _ in range(solves):
        if not queue:
            return None
        active = queue.pop(0)
        point = solve_on(problem, active)
        if point is None:
            continue
        if not problem.C.shape[0]:
            return point, active
        over, under = _bound_violations(problem, point.x)
        wrong = _wrong_signs(point, active)
        i, j, k = int(np.argmax(over)), int(np.argmax(under)), int(np.argmax(wrong))
        infeasible, misdirected = max(over[i], under[j]) > TOLERANCE, wrong[k] > TOLERANCE
        if not (infeasible or misdirected):  # the KKT conditions of optimal(), from the same numbers
            return point, active
        if infeasible:  # the most violated row joins
            joined = ActiveSet(active.upper.copy(), active.lower.copy())
            if over[i] >= under[j]:
                joined.upper[i] = True
            else:
                joined.lower[j] = True
            queue.append(joined)
        if misdirected:  # the row of the worst multiplier leaves
            left = ActiveSet(active.upper.copy(), active.lower.copy())
            left.upper[k] = left.lower[k] = False
            queue.append(left)
    return None
