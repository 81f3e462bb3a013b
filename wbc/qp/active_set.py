"""Primal active-set steps on the exact hierarchy: from a feasible point to the lexicographic optimum.

The inequalities of a step, ``lo <= C z <= hi`` in the coordinates ``z`` of :mod:`wbc.qp.nullspace` (where the
metric is ``||z||``), sit above every level. The stages of the step are its levels ``||D_j z - r_j||``, highest
first, and last the metric ``||z||``. On the polyhedron ``P`` of the inequalities, stage ``j``'s minimisers
among those of the stages above are ``{z in P : D_i z = D_i z*, i < j}`` (a least-squares objective has one
optimal value of ``D_i z``), so a stage once proved optimal is *frozen*: the orthogonal complement ``F`` of
the null space its level and those above leave joins the hard rows, ``F z = F z_now`` (orthonormal rows, the
rank the exact solve gives the levels), and the later steps improve the stages below it only.

Given a feasible ``z`` and a working set ``W`` (rows held at a bound), each step solves the stages not frozen
exactly with ``W`` and the frozen rows held (:func:`~wbc.qp.nullspace.solve_equalities`), and moves towards
that answer ``z_W``:

- if a row outside ``W`` blocks the way (the ratio test; a row that the step crosses by round-off only, one
  dependent on the held rows, does not block), ``z`` stops on it and the row joins ``W``;
  A row released since ``z`` last moved that blocks again before ``z`` moves (releasing it bought a move of
  round-off only) is *settled*: its multiplier was round-off, and it is not released again until ``z`` moves.
  The rows of a degenerate point cannot then take turns forever (each is released at most once between two
  moves). Nor can they with moves of round-off: the exact answer ``z_W`` of a working set reached a second
  time (the releases since bought nothing: in a convex stage a real move lowers it) makes the row that would be
  released *stuck*, not released again in this step;
- else ``z = z_W``, and the multipliers of the held rows are read stage by stage from the first stage not
  frozen: stage ``j``'s gradient ``g_j`` (``D_j^T (D_j z - r_j)``, or ``z`` for the metric) is
  ``-H^T mu - D_<j^T nu`` (``H`` the held rows, ``D_<j`` the stages above). Projected on the null space ``N``
  of ``D_<j``, ``mu`` is the minimum-norm solution of ``N^T H^T mu = -N^T g_j``. If a held row's ``mu``
  pulls it off its bound (``< 0`` at an upper bound, ``> 0`` at a lower one, with a part ``|mu_i| |N^T H_i|``
  of the gradient beyond :data:`~wbc.tolerances.DUAL_TOLERANCE` of it: a multiplier is measured by what it
  adds to the gradient, not in its row's units), the stages above ``j`` are optimal and are frozen,
  and that row leaves ``W`` (releasing it improves stage ``j``). Else stage ``j`` is optimal too, and the
  next stage is read.
  At a *degenerate vertex* (rows at a bound outside ``W``) those multipliers are one choice among many, and a
  released row is often blocked at once by one of the rows outside ``W``: rows then swap, one exact solve each,
  without ``z`` moving. So where a row pulls there, stage ``j``'s multipliers of every row at its bound are
  read too, each with the sign that keeps it there (non-negative least squares, :func:`_sign_feasible`): if
  they meet the gradient, no direction within the bounds improves stage ``j``; it is optimal, and the next
  stage is read without a release.

When no stage has a row pulling away, ``z`` meets the KKT conditions of every stage: it is the lexicographic
optimum, unique because the last stage is the strictly convex ``||z||`` (the answer of the cascade, at
round-off, whatever the start and the order of the rows). The steps stop after ``max_steps`` (the answer is
then the last feasible point, which :func:`polish` says is not proved).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack
from scipy.optimize import nnls

from wbc.qp.kernels import NO_ROWS, compiled_module, floating_kernels
from wbc.qp.nullspace import (
    UPPER,
    Reduction,
    Rows,
    StackedRows,
    identity,
    min_norm,
    norm,
    null_space,
    row_norms,
    row_scale,
    solve_equalities,
)
from wbc.tolerances import DUAL_TOLERANCE, FEASIBILITY, INF, PINV_RCOND

Array = npt.NDArray[np.float64]
Sides = npt.NDArray[np.int8]

CLEAR_RANK = 1e-6
"""a multiplier system whose smallest QR pivot exceeds this fraction of its largest column norm (10^4 times
:data:`~wbc.tolerances.PINV_RCOND`, far from any rank decision) has one least-squares solution, which
:func:`_multipliers` reads off the QR"""


class Polished(NamedTuple):
    """The last point ``z``, its working set, whether it is proved optimal, and the exact solves it took."""

    z: Array
    working: Sides
    optimal: bool
    solves: int
    frozen: bool = False
    """a stage was frozen: ``working`` alone (without the frozen rows ``F``) does not pin ``z``"""


class StepBudget(Protocol):
    """A tick's checkpoints before several active-set steps run in one compiled call (:mod:`wbc.budget`)."""

    def allow(self, most: int) -> int:
        """How many of the next ``most`` steps may run (at least one; raises where none may)."""

    def ran(self, steps: int) -> None:
        """The call let run by the last :meth:`allow` ran ``steps`` steps."""


Reading = tuple[int, int, Array]
"""a reading of the stages where a held row pulls: the stage, the row (of the held ones), the null space above the
stage (:func:`~wbc.qp.compiled_floating.pulling`'s)"""

_NO_BASIS = np.zeros((0, 0))
"""a null space not given (the stages' before any is frozen, ``N`` None): not read"""
NO_NULL = NO_ROWS
"""no level null space handed over to the compiled readings (:data:`wbc.qp.kernels.NO_ROWS`, read only:
:mod:`wbc.qp.level_start`'s ``null`` where it made none)"""

_UNREAD: Reading = (-1, -1, _NO_BASIS)


def held_rows(C: Array, lo: Array, hi: Array, working: Sides) -> Rows:
    """The rows of ``working`` as equalities at their bounds."""
    held = working != 0
    return C[held], np.where(working > 0, hi, lo)[held]


def at_bounds(C: Array, lo: Array, hi: Array, z: Array) -> Sides:
    """The rows of ``C z`` at (or past) a finite bound, to 10 :data:`~wbc.tolerances.FEASIBILITY` of
    ``1 + |C z|``: +1 upper, -1 lower (in one compiled call where numba runs: the same floats)."""
    compiled = floating_kernels()
    if compiled is not None:
        return compiled.at_bounds(C, lo, hi, z)  # type: ignore[no-any-return]
    return numpy_at_bounds(C, lo, hi, z)


def numpy_at_bounds(C: Array, lo: Array, hi: Array, z: Array) -> Sides:
    """:func:`at_bounds` on numpy (the path without numba, and the kernel's reference)."""
    cz = C @ z
    tol = 10 * FEASIBILITY * (1.0 + np.abs(cz))
    upper = (hi - cz <= tol) & (np.abs(hi) < INF)
    lower = (cz - lo <= tol) & (np.abs(lo) < INF) & ~upper
    return np.asarray(upper.astype(np.int8) - lower.astype(np.int8))


def independent(C: Array, working: Sides, N: Array | None = None) -> Sides:
    """``working`` without the rows that depend on the others, or on the frozen rows whose null space is ``N``
    (pivoted QR of the held rows projected on ``N``, each scaled by its own norm): the multipliers of the rows
    left are then unique. A dropped row is held at its bound by the others, and never blocks a step."""
    held = np.flatnonzero(working)
    if not held.size:
        return working
    if held.size == 1 and N is None:  # one row, scaled to unit norm: independent unless it is zero
        return working if bool(C[held[0]].any()) else np.zeros_like(working)
    compiled = floating_kernels()
    if compiled is not None and compiled.EINSUM_ROWS:  # (one compiled call: the same floats)
        status, kept = compiled.independent(C, working, _NO_BASIS if N is None else N, N is not None)
        if status == compiled.SOLVED:
            return kept  # type: ignore[no-any-return]
    return numpy_independent(C, working, N)


def numpy_independent(C: Array, working: Sides, N: Array | None = None) -> Sides:
    """:func:`independent` of two held rows or more (or of rows projected on ``N``) on numpy (the path without numba,
    and the kernel's reference)."""
    held = np.flatnonzero(working)
    rows = C[held] if N is None else C[held] @ N
    rows = rows / np.maximum(row_norms(C[held]), 1e-300)[:, None]
    if not rows.shape[1]:
        return np.zeros_like(working)
    qr, jpvt, _, _, _ = lapack.dgeqp3(rows.T)  # (on a copy)
    rank = int(np.count_nonzero(np.abs(qr.diagonal()[: min(qr.shape)]) > PINV_RCOND))
    kept = working.copy()
    kept[held[jpvt[rank:] - 1]] = 0
    return kept


def _ratio(C: Array, lo: Array, hi: Array, z: Array, step: Array, working: Sides,
           norms: Array) -> tuple[float, int, int]:
    """The largest ``alpha <= 1`` keeping ``z + alpha step`` within the bounds of the rows outside ``working``, the
    blocking row and its side (``-1`` row when nothing blocks). A row whose change along the whole step is
    round-off does not block: ``|C_i step|`` within :data:`~wbc.tolerances.PINV_RCOND` of ``|C_i| |step|`` (a row
    dependent on the held ones) or within :data:`~wbc.tolerances.FEASIBILITY` of ``1 + |C_i z|`` (the checks of
    the cascade); ``norms`` the ``|C_i|``. In one compiled call where numba runs
    (:func:`wbc.qp.compiled_floating.ratio`, the same floats)."""
    compiled = floating_kernels()
    if compiled is not None:
        alpha, row, side = compiled.ratio(C, lo, hi, z, step, working, norms)
        return alpha, row, side
    free = working == 0
    cz, cd = C @ z, C @ step
    moves = (np.abs(cd) > PINV_RCOND * norms * norm(step)) & (
        np.abs(cd) > FEASIBILITY * (1.0 + np.abs(cz)))
    alpha, row, side = 1.0, -1, 0
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(free & moves & (cd > 0) & (np.abs(hi) < INF), np.maximum(hi - cz, 0.0) / cd, np.inf)
        down = np.where(free & moves & (cd < 0) & (np.abs(lo) < INF), np.maximum(cz - lo, 0.0) / -cd, np.inf)
    i, j = int(up.argmin()), int(down.argmin())
    if up[i] < alpha:
        alpha, row, side = float(up[i]), i, 1
    if down[j] < alpha:
        alpha, row, side = float(down[j]), j, -1
    return alpha, row, side


def _held_answer(reduction: Reduction, stages: Sequence[Rows], first: int, C: Array, lo: Array, hi: Array,
                 working: Sides, F: Array, f: Array, stacked: StackedRows | None) -> Array:
    """``z`` of the stages from ``first`` on with the rows of ``working`` held at their bounds and the frozen rows
    ``F z = f`` under them (:func:`solve_equalities`); in one compiled call where it runs
    (:func:`wbc.qp.compiled_floating.held_answer`, the same floats), ``stacked`` the stages stacked (None: numpy's
    path)."""
    compiled = floating_kernels() if stacked is not None else None
    if compiled is not None and compiled.EINSUM_ROWS:
        assert stacked is not None
        status, _, z, _ = compiled.held_answer(C, lo, hi, working, F, f, *stacked, first)
        if status == compiled.SOLVED:
            return z  # type: ignore[no-any-return]
    H, h = held_rows(C, lo, hi, working)
    H, h = np.concatenate([H, F]), np.concatenate([h, f])
    return solve_equalities(reduction, (), "lexicographic", (H, h), blocks=stages[first:]).z


def _null_space(D: Array, N: Array | None) -> Array | None:
    """``N`` times an orthonormal basis of the null space of ``D N`` (a level's rank, as the exact solve
    decides it); ``N`` None is the identity (no product with it), and stays None under a level without rows."""
    if not D.shape[0] or (N is not None and not N.shape[1]):
        return N
    if N is None:  # (C order, as the product with the identity was: the same later sums)
        return np.ascontiguousarray(null_space(D, row_scale(D)))
    return N @ null_space(D @ N, row_scale(D))


def _pulling(stages: Sequence[Rows], first: int, H: Array, sides: Array, z: Array,
             settled: npt.NDArray[np.bool_], nulls: list[Array | None]) -> tuple[int, int, Array]:
    """The first stage from ``first`` on whose multipliers pull a held row off its bound, the index (into the
    held rows) of the row that pulls hardest, and the null space of the stages above it; ``(-1, -1, N)`` when
    none does. A ``settled`` row is not released (its multiplier proved to be round-off). ``nulls``: the null
    spaces of the stages above each stage as far as they are known (:func:`_above`), extended here."""
    N = _above(stages, first, nulls)  # None: everything (the identity, whose products are skipped)
    if not H.shape[0]:
        return -1, -1, identity(z.size) if N is None else N
    for j in range(first, len(stages) + 1):
        if N is not None and not N.shape[1]:
            break
        g = _gradient(stages, j, z)
        A = (H if N is None else H @ N).T  # (dim N, held)
        k = _pulled_row(A, -(g if N is None else N.T @ g), sides, settled, norm(g))
        if k >= 0:
            return j, k, identity(z.size) if N is None else N
        if j < len(stages):
            N = _above(stages, j + 1, nulls)
    return -1, -1, identity(z.size) if N is None else N


def _pulled_row(A: Array, b: Array, sides: Array, settled: npt.NDArray[np.bool_], g_norm: float) -> int:
    """The held row whose multiplier pulls hardest off its bound (:func:`numpy_pulled_row`), -1 where none pulls:
    ``A mu = b`` the stage's stationarity (``A (k, h)``, the held rows' normals in the null space of the stages
    above; ``b`` minus the gradient there), ``g_norm`` the gradient's norm. Where numba is, in one compiled call
    (the same floats: :func:`wbc.qp.compiled.pulled_row`), unless a pivot is not clear."""
    parts = row_norms(A.T)  # |A_i|: their largest is row_scale(A.T)
    scale = float(np.maximum.reduce(parts))
    k, h = A.shape
    if h == 1:  # one held row (most often): numpy_pulled_row's operations on its one entry, in floats
        return _one_pulled_row(float(_multipliers(A, b, scale)[0]), float(parts[0]), float(sides[0]),
                               bool(settled[0]), g_norm)
    compiled = compiled_module()
    if compiled is not None and 1 < h <= k and scale > 0:
        row: int = compiled.pulled_row(A, b, parts, sides, settled, g_norm, CLEAR_RANK * scale, DUAL_TOLERANCE)
        if row != compiled.UNCLEAR:
            return row
        mu = min_norm(A, b, scale, null=False)[0]  # (the kernel's clear multipliers declined, as numpy's would)
    else:
        mu = _multipliers(A, b, scale)
    return numpy_pulled_row(mu, parts, sides, settled, g_norm)


def numpy_pulled_row(mu: Array, parts: Array, sides: Array, settled: npt.NDArray[np.bool_], g_norm: float) -> int:
    """The held row whose multiplier ``mu_i`` pulls hardest off its bound (the upper one pulls at ``mu_i < 0``),
    each measured as its part of the gradient ``|mu_i| |A_i|`` (``parts`` the ``|A_i|``), where one pulls by more
    than :data:`~wbc.tolerances.DUAL_TOLERANCE` of ``1 + |g| + max |mu_i| |A_i|``; -1 where none does. A
    ``settled`` row does not pull (its multiplier proved to be round-off)."""
    mu = mu * parts
    pull = np.where(settled, -np.inf, np.where(sides > 0, -mu, mu))
    tol = DUAL_TOLERANCE * (1.0 + g_norm + float(np.maximum.reduce(np.abs(mu), initial=0.0)))
    k = int(pull.argmax())
    return k if pull[k] > tol else -1


def _one_pulled_row(mu: float, part: float, side: float, settled: bool, g_norm: float) -> int:
    """:func:`numpy_pulled_row` of one held row (0 where it pulls, else -1): the same products and comparisons in
    Python's floats (IEEE doubles, as numpy's), without a dozen array operations on one entry."""
    mu *= part
    pull = -math.inf if settled else (-mu if side > 0 else mu)
    tol = DUAL_TOLERANCE * (1.0 + g_norm + abs(mu))  # (a NaN multiplier: a NaN tolerance, and nothing pulls)
    return 0 if pull > tol else -1


def _gradient(stages: Sequence[Rows], j: int, z: Array) -> Array:
    """Stage ``j``'s gradient at ``z``: ``D_j^T (D_j z - r_j)``, or ``z`` for the last stage, the metric."""
    if j == len(stages):
        return z
    D, r = stages[j]
    return D.T @ (D @ z - r)


def _sign_feasible(stages: Sequence[Rows], j: int, N: Array, C: Array, working: Sides, at: Sides,
                   z: Array, stacked: StackedRows | None = None) -> bool:
    """Whether stage ``j`` is optimal at a degenerate vertex ``z`` (rows ``at`` at a bound outside the working
    set ``W``), where a held row's multiplier pulls: stage ``j``'s multipliers of all the rows at a bound, each
    with the sign that keeps it on its bound (Lawson-Hanson's non-negative least squares of
    ``N^T g_j = -N^T H^T mu``, the columns signed by the rows' sides), meet its gradient to
    :data:`~wbc.tolerances.DUAL_TOLERANCE`. Then no direction that keeps every row within its bounds improves
    stage ``j``: the pull was one choice among the many multipliers of a degenerate point, and releasing the
    row would only swap it for a row at a bound that blocks at once (one exact solve each). ``stacked``: ``stages``
    for the compiled kernels, which then make the problem (:func:`wbc.qp.compiled_floating.sign_problem`, the same
    floats) and scipy's NNLS routine solves it without its wrapper's checks (:func:`_nnls`)."""
    signs = working + at  # (at is zero on W)
    compiled = floating_kernels() if stacked is not None else None
    if compiled is not None:
        assert stacked is not None
        made, At, b, g_norm = compiled.sign_problem(stacked.D, stacked.r, stacked.ends, j, N, C, signs, z)
        if made:  # (A^T C-ordered: A lies as the product below lays it out; both finite)
            return _nonnegative_fit(At.T, b, g_norm, True)
    rows = np.flatnonzero(signs)
    g = _gradient(stages, j, z)
    A = (C[rows] @ N).T * signs[rows].astype(float)  # (dim N, rows): a multiplier >= 0 keeps its row on its bound
    return _nonnegative_fit(A, -(N.T @ g), norm(g), False)


def _nonnegative_fit(A: Array, b: Array, g_norm: float, finite: bool) -> bool:
    """Whether ``A nu = b`` has a solution ``nu >= 0`` to :data:`~wbc.tolerances.DUAL_TOLERANCE` of ``1 + |g| +
    |A nu|`` (:func:`_sign_feasible`'s test; ``g_norm`` its gradient's ``|g|``; ``finite``: ``A`` and ``b`` are
    known finite); False where NNLS does not converge or the problem is not finite (not proved)."""
    try:
        nu, residual = _nnls(A, b, finite)
    except (RuntimeError, ValueError):
        return False
    return bool(residual <= DUAL_TOLERANCE * (1.0 + g_norm + norm(A @ nu)))


def _scipy_nnls_routine() -> Callable[[Array, Array, int], tuple[Array, float, int]] | None:
    """The Fortran routine scipy's ``nnls`` wraps (``scipy.optimize._slsqplib.nnls``, private), where it is there
    and answers a small problem as the wrapper does, bit for bit, and too few iterations with the code the wrapper
    raises at; else None (the wrapper, public, is called)."""
    try:
        from scipy.optimize._slsqplib import nnls as routine  # (scipy's own, not public)
    except ImportError:
        return None
    A = np.array([[1.0, 0.5, -0.3], [0.2, -1.0, 0.7], [0.4, 0.1, 1.0], [-0.6, 0.3, 0.2]])
    b = np.array([1.0, -2.0, 0.5, 0.3])
    try:
        x, rnorm, _ = routine(A, b, 3 * A.shape[1])
        ours, theirs = np.asarray(x, dtype=float), nnls(A, b)
        *_, short = routine(A, b, 1)  # (one iteration is too few here: the code the wrapper raises at)
    except Exception:  # (a changed routine: the public wrapper)
        return None
    if ours.tobytes() != theirs[0].tobytes() or float(rnorm) != theirs[1] or short != 3:
        return None
    return routine  # type: ignore[no-any-return]


_NNLS_ROUTINE = _scipy_nnls_routine()


def _nnls(A: Array, b: Array, finite: bool) -> tuple[Array, float]:
    """``scipy.optimize.nnls(A, b)``: its routine called as the wrapper calls it (``A`` C-ordered, at most ``3 n``
    iterations, RuntimeError where they do not converge), without the wrapper's checks (12 of its 15 µs on a 6 x 5
    problem), where :func:`_scipy_nnls_routine` found it and ``A (m, n)`` and ``b (m,)`` are float arrays, finite
    (``finite``: known so); else the wrapper itself (which raises ValueError where they are not finite)."""
    if (_NNLS_ROUTINE is None or A.dtype != np.float64 or b.dtype != np.float64 or b.shape != (A.shape[0],)
            or not (finite or (np.isfinite(A).all() and np.isfinite(b).all()))):
        return nnls(A, b)  # type: ignore[no-any-return]
    x, rnorm, info = _NNLS_ROUTINE(np.ascontiguousarray(A), b, 3 * A.shape[1])
    if info == 3:
        raise RuntimeError("Maximum number of iterations reached.")
    return x, float(rnorm)


def _above(stages: Sequence[Rows], j: int, nulls: list[Array | None]) -> Array | None:
    """The null space of the stages above stage ``j`` (None: everything, above stage 0): ``nulls[j]``, made from
    the last one known and kept in ``nulls`` where it is not (the stages do not change within a step)."""
    while len(nulls) <= j:
        i = len(nulls) - 1
        nulls.append(_null_space(stages[i][0], nulls[i]))
    return nulls[j]


def _multipliers(A: Array, b: Array, scale: float) -> Array:
    """The minimum-norm least-squares ``mu`` of ``A mu = b`` (``A (k, h)``: the held rows' normals, in the null
    space of the stages above): :func:`~wbc.qp.nullspace.min_norm`, or, where ``A`` has full column rank by a
    wide margin (every pivot of its column-pivoted QR ``A P = Q R`` above :data:`CLEAR_RANK` of ``scale``, its
    largest column norm), the one least-squares solution ``mu = P R^-1 Q^T b`` of that QR: the same ``mu`` to
    round-off, without min_norm's second factorisation (timeit, 32 x 12: 15 against 33 µs)."""
    k, h = A.shape
    if 1 < h <= k and scale > 0:  # (one row: min_norm's closed form)
        compiled = compiled_module()  # (the same LAPACK calls in one compiled call: the same floats)
        clear = numpy_clear_multipliers if compiled is None else compiled.clear_multipliers
        mu: Array | None = clear(A, b, CLEAR_RANK * scale)
        if mu is not None:
            return mu
    return min_norm(A, b, scale, null=False)[0]


def numpy_clear_multipliers(A: Array, b: Array, threshold: float) -> Array | None:
    """``mu = P R^-1 Q^T b`` of the column-pivoted QR ``A P = Q R`` (``A (k, h)``, ``1 < h <= k``) where every
    pivot is above ``threshold``, else None, on scipy's LAPACK wrappers (the path without numba, and
    :func:`wbc.qp.compiled.clear_multipliers`'s reference)."""
    k, h = A.shape
    qr, jpvt, tau, _, info = lapack.dgeqp3(A)  # (on a copy)
    if info != 0 or not float(np.minimum.reduce(np.abs(qr.diagonal()))) > threshold:
        return None
    y = lapack.dormqr("L", "T", qr, tau, b.reshape(k, 1), 64)[0]  # Q^T b
    w = lapack.dtrtrs(qr[:h, :h], y[:h, 0], UPPER)[0]  # R w = (Q^T b)_1
    mu = np.empty(h)
    mu[jpvt - 1] = w  # P w
    return mu


def _complement(N: Array) -> Array:
    """Orthonormal rows spanning the orthogonal complement of ``N``'s (orthonormal) columns: the last ``d - k`` columns
    of the complete ``Q`` of ``N = Q R`` (``dgeqrf``, then ``dorgqr`` of all ``d`` columns: the LAPACK calls of
    ``np.linalg.qr(N, "complete")``, the same floats and layout in half its time)."""
    d, k = N.shape
    if k == 0:
        return np.eye(d)
    compiled = floating_kernels()
    if compiled is not None:  # (one compiled call: the same floats and layout)
        return compiled.complement(N)  # type: ignore[no-any-return]
    qr, tau, _, _ = lapack.dgeqrf(N)
    reflectors = np.zeros((d, d), order="F")
    reflectors[:, :k] = qr
    Q = np.ascontiguousarray(lapack.dorgqr(reflectors, tau, overwrite_a=True)[0])
    return Q[:, k:].T


def polish(reduction: Reduction, stages: Sequence[Rows], C: Array, lo: Array, hi: Array, z: Array,
           working: Sides, max_steps: int, check_time: Callable[[], None], exact: bool,
           nulls: Sequence[Array], norms: Array, stacked: StackedRows | None = None, proved: bool = False,
           budget: StepBudget | None = None, start_reading: Reading | None = None,
           level_null: Array = NO_NULL) -> Polished:
    """The primal active-set steps of the module docstring, from the feasible ``z`` with ``working`` (its
    independent rows) held; ``stages`` the levels in ``z`` (``(D_j, r_j)``, :meth:`Reduction.rows
    <wbc.qp.nullspace.Reduction.rows>` of each).
    ``exact``: ``z`` is already that solve's answer with ``working`` held, and the rows of ``working`` are
    independent (the first step then reads the multipliers at once). ``nulls``: the null spaces of the
    levels above each level (:attr:`~wbc.qp.nullspace.EqualitySolution.nulls`), where known (else empty);
    ``norms`` the ``|C_i|``; ``stacked``: ``stages`` for the compiled kernels (:func:`wbc.qp.nullspace.stack_rows`),
    whose :func:`~wbc.qp.compiled_floating.pulling` then reads the stages from the first not frozen (the same
    verdict, the same floats, in one call); ``proved``: that proof of the exact start is read already
    (:func:`~wbc.qp.compiled_floating.held_start`), ``z`` is the answer. ``budget``: the tick's checkpoints of
    several steps at once, where the compiled steps run (:func:`~wbc.qp.compiled_floating.steps`: the same floats,
    the steps' Python left out; each call ``budget.allow`` lets run); None: ``check_time`` before each step, here.
    ``start_reading``: the reading of the exact start where a row pulls, made with it
    (:func:`~wbc.qp.compiled_floating.held_start`: the first step's, the same), for the compiled steps.
    ``level_null``: the first level's null space where the caller made it from the same factorisation (a declined
    level start's, :mod:`wbc.qp.level_start`), for the compiled steps' readings (the same floats); no rows: none."""
    if proved:
        return Polished(z, working, True, 1)
    proof = floating_kernels() if stacked is not None else None
    if proof is not None and not proof.EINSUM_ROWS:
        proof = None
    if not exact:
        working = independent(C, working)
    first = 0  # the stages above it are proved optimal and frozen: F z = F z_frozen
    known: list[Array | None] = [None, *nulls[1:]]  # the null spaces above each stage, as _pulling makes them
    F, f = np.zeros((0, z.size)), np.zeros(0)
    frozen_null = _NO_BASIS  # the null space of the frozen stages (F's complement), once some are
    released = np.zeros(working.size, dtype=bool)  # rows released since z last moved
    settled = np.zeros(working.size, dtype=bool)
    stuck = np.zeros(working.size, dtype=bool)  # rows a cycle proved round-off, for the rest of the step
    firsts, sets, seen = np.empty(max_steps, dtype=np.int64), np.empty((max_steps, working.size), np.int8), 0
    """the working sets (with the first stage not frozen) whose z_W was reached: ``sets[:seen]``, ``firsts[:seen]``"""
    compiled = budget is not None and proof is not None and stacked is not None  # (the steps in compiled calls)
    solves = 1
    given: Array | None = None  # z_W of a step handed back, made in the compiled call
    reading: Reading | None = None  # and its stages' reading, where made there
    while solves <= max_steps:
        if compiled:  # (the steps it makes; the one it hands back, if any, below)
            assert budget is not None and proof is not None and stacked is not None
            allowed = budget.allow(max_steps - solves + 1)
            status, after, first, z, working, F, f, frozen_null, seen, z_w, stage, k, N = proof.steps(
                C, lo, hi, z, working, norms, *stacked, F, f, frozen_null, first, released, settled, stuck, firsts,
                sets, seen, solves, solves + allowed - 1, exact, CLEAR_RANK, *(start_reading or _UNREAD), level_null)
            begun = status in (proof.OPTIMAL, proof.ANSWERED, proof.READ)  # (the last step made, or begun, there)
            budget.ran(max(after - solves + begun, 1))
            if status == proof.OPTIMAL:
                return Polished(z, working, True, after, first > 0)
            solves = after
            if status == proof.DEPENDENT:
                working = independent(C, working, frozen_null)
            if status in (proof.STEPS_RUN, proof.DEPENDENT):
                continue
            if status in (proof.ANSWERED, proof.READ):
                given = z_w
            if status == proof.READ:
                reading = stage, k, N
        check_time()  # (a step in Python: a checkpoint of its own)
        if reading is None:
            if given is not None:
                z_w, given = given, None
            else:
                z_w = z if exact and solves == 1 else _held_answer(reduction, stages, first, C, lo, hi, working, F,
                                                                     f, stacked)
            step = z_w - z
            if z_w is z:  # the exact start: no step, nothing blocks and nothing moves
                alpha, row, side, moved = 1.0, -1, 0, False
            else:
                alpha, row, side = _ratio(C, lo, hi, z, step, working, norms)
                moved = alpha * norm(step) > PINV_RCOND * (1.0 + norm(z))
            if moved:
                settled[:] = False
                released[:] = False
            if row >= 0:
                solves += 1
                z = z + alpha * step
                working[row] = side
                if released[row] and not moved:
                    settled[row] = True  # released and back before z moved: its multiplier was round-off
                continue
            z = z_w
        else:  # (z_W made and not blocked, the moves' marks set, the stages read: in the compiled call)
            assert given is not None
            z, given = given, None
        solves += 1
        held = np.flatnonzero(working)
        # z_W of this working set, met before: the releases since bought nothing
        again = bool(seen) and bool(((firsts[:seen] == first) & (sets[:seen] == working).all(axis=1)).any())
        firsts[seen], sets[seen] = first, working
        seen += 1
        H, sides = C[held], working[held].astype(float)
        read = reading is not None
        if read:
            assert reading is not None
            stage, k, N = reading
            reading = None
        elif proof is not None and stacked is not None:  # (one compiled call: the same reading)
            verdict, stage, k, N = proof.pulling(*stacked, z, H, sides, (settled | stuck)[held], CLEAR_RANK, first,
                                                 frozen_null)
            if verdict == proof.NO_PULL:
                return Polished(z, working, True, solves - 1, first > 0)
            read = verdict == proof.PULLS
        if not read:
            stage, k, N = _pulling(stages, first, H, sides, z, (settled | stuck)[held], known)
        outside: Sides | None = None  # the rows at a bound outside W, where a held row pulls
        while stage >= 0:
            if again:  # a cycle: this row's multiplier is round-off, it is not released again
                stuck[held[k]] = True
            else:
                if outside is None:
                    outside = at_bounds(C, lo, hi, z)
                    outside[held] = 0
                if not outside.any() or not _sign_feasible(stages, stage, N, C, working, outside, z, stacked):
                    break
                # a degenerate vertex where stage `stage` is optimal: read the stages below it
                if stage == len(stages):  # (the last, the metric: z is the optimum)
                    stage = -1
                    break
            # (after a row is stuck the stages above `stage` still pull none: the read goes on from it)
            stage, k, N = _pulling(stages, stage if again else stage + 1, H, sides, z, (settled | stuck)[held], known)
        if stage < 0:
            return Polished(z, working, True, solves - 1, first > 0)
        row = int(held[k])
        working[row] = 0
        released[row] = True
        if stage > first:
            first, frozen_null = stage, N
            F = _complement(N)
            f = F @ z
            working = independent(C, working, N)
    return Polished(z, working, False, max_steps, first > 0)
