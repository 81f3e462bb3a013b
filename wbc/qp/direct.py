"""A fixed base's tick solved directly: the cascade from the Cholesky factor of ``M``, when nothing binds.

On a fixed base the decision is ``u``, the metric part is ``||u - u1||_W`` (``W = N``) and each level reads
``A_i qdd = b_i`` with ``qdd = M^-1 (u - h)``. With ``S S^T = W^-1`` (the metric's factor, :meth:`Metric.factor
<wbc.metrics.Metric.factor>`) and ``u = u1 + S z``, the metric is ``||z||`` and level ``i`` is ``D_i z = r_i``:

.. math:: D_i^T = S^T M^{-1} A_i^T, \\qquad r_i = b_i - A_i \\ddot q_1, \\quad \\ddot q_1 = M^{-1} (u_1 - h),

both from one Cholesky factor ``M = L L^T`` (``N = M^-1``: ``S = L``, so ``D^T = L^-1 A^T``; ``N = M^-2``:
``S = M``, ``D = A``). Under ``gauss`` each level is then met by its minimum-norm correction, from the QR
factorisation of ``D_i^T``: the steps of :func:`wbc.qp.nullspace.solve_equalities` without hard rows, in fewer
calls. Under ``lexicographic`` levels jointly of full row rank are all met, and the recursion's answer (each
level's minimum-norm correction in the null space of the levels above) is the minimum-norm solution of all
their rows at once: one QR of the stacked ``D^T``, whose diagonal holds each level's pivots in that null space.

:func:`solve_direct` gives up (returns None) where the general path is needed: a level not of full row rank
(its smallest QR pivot, in the null space of the levels above, below :data:`DIRECT_RCOND` of the level's own
size: least squares, a singularity, a level nearly dependent on those above), a metric
without a factor, or an answer that leaves a bound (the caller's ``within``). Otherwise its answer is the
cascade's (:func:`wbc.cascade.solve_cascade`) to round-off, with every level met.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from itertools import accumulate, pairwise
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from wbc.qp.kernels import compiled_module
from wbc.qp.nullspace import LOWER, TRANSPOSED, UPPER

Array = npt.NDArray[np.float64]

DIRECT_RCOND = 1e-7
"""a level's smallest QR pivot must exceed this fraction of its largest row norm for the direct solve (well
above :data:`~wbc.tolerances.PINV_RCOND`, so that the general path, with its pivoted rank decisions, takes every
level near a singularity)"""


M_INVERSE, M_INVERSE_SQUARED, CONSTANT = 0, 1, 2
"""the metric codes of :func:`compiled_tick`'s kernel: ``S = L`` (``M^-1``), ``S = M`` (``M^-2``), a constant ``S``"""


class DirectSolution(NamedTuple):
    """``u``, ``qdd = M^-1 (u - h)`` and, where they were computed with it (:mod:`wbc.qp.compiled`), the levels'
    residuals ``||A_i qdd - b_i||``."""

    u: Array
    qdd: Array
    residuals: Array | None = None


def solve_direct(M: Array, h: Array, u1: Array, levels: Sequence[tuple[Array, Array]], factor: Array | None,
                 metric: str, semantics: str) -> DirectSolution | None:
    """The cascade's ``u`` for ``levels`` ``[(A_i, b_i)]`` (highest first) without inequalities, or None where
    the direct solve does not apply (module docstring). ``factor`` is ``S`` (``S S^T = N^-1``), ``metric`` the
    metric's name (``M^-1`` and ``M^-2`` skip a product; ``S`` is then ``L``, the lower Cholesky factor of ``M`` as
    :meth:`Metric.factor <wbc.metrics.Metric.factor>` makes it, and ``M``)."""
    if factor is None:  # a metric given as a function: the general path factors it
        return None
    if metric == "M^-1":
        L = factor  # the metric's own factor (Metric.factor: the same dpotrf of M)
    else:
        L, info = lapack.dpotrf(M, LOWER, 1)  # (clean: the upper triangle zeroed)
        if info != 0:
            return None
    qdd1 = lapack.dpotrs(L, u1 - h, LOWER)[0]
    z = None
    if levels:
        A = levels[0][0] if len(levels) == 1 else np.vstack([a for a, _ in levels])
        b = levels[0][1] if len(levels) == 1 else np.concatenate([e for _, e in levels])
        r = b - A @ qdd1
        if metric == "M^-1":
            DT = lapack.dtrtrs(L, A.T, LOWER)[0]
        elif metric == "M^-2":
            DT = A.T
        else:
            DT = factor.T @ lapack.dpotrs(L, A.T, LOWER)[0]
        if len(levels) == 1:  # either cascade: the level's minimum-norm correction
            factored = _factor(DT)
            if factored is None:
                return None
            z = _step(factored, r)
        else:
            cascaded = _cascade(DT, r, [a.shape[0] for a, _ in levels], semantics)
            if cascaded is None:
                return None
            z = cascaded
    u = u1.copy() if z is None else u1 + (L @ z if metric == "M^-1" else factor @ z)  # (no levels: z = 0)
    qdd = lapack.dpotrs(L, u - h, LOWER)[0]
    return DirectSolution(u, qdd)


def compiled_tick() -> Callable[..., tuple[Array, Array, Array] | None] | None:
    """:func:`wbc.qp.compiled.direct_tick`, the direct tick compiled by numba (:func:`compiled_module`); None
    without it (the numpy path)."""
    module = compiled_module()
    return None if module is None else module.direct_tick  # type: ignore[no-any-return]


def tick_path() -> str:
    """Which direct tick a fixed base runs in this process: ``"numba <version>"`` (:func:`compiled_tick`) or
    ``"numpy"``. The two agree to round-off, not bit for bit (a session log records it, :mod:`wbc.service.log`)."""
    if compiled_tick() is None:
        return "numpy"
    from importlib.metadata import version

    return f"numba {version('numba')}"


def _cascade(DT: Array, r: Array, sizes: list[int], semantics: str) -> Array | None:
    """``z`` of several levels (``sizes`` rows each, highest first, stacked in ``D^T`` and ``r``): gauss from the
    lowest level up, each correcting ``z`` by its minimum-norm step; lexicographic from the highest down, each
    within the null space the levels above it leave. None where a level is not of full row rank."""
    ends = list(accumulate(sizes, initial=0))
    if semantics == "gauss":
        z = np.zeros(DT.shape[0])
        for i in reversed(range(len(sizes))):
            s = slice(ends[i], ends[i + 1])
            factored = _factor(DT[:, s])
            if factored is None:
                return None
            z += _step(factored, r[s] - DT[:, s].T @ z)
        return z
    # lexicographic: levels jointly of full row rank are all met, and the lexicographic answer is then the
    # minimum-norm solution of all their rows at once (each level's correction lies in the row space of the
    # stack): one QR of the stacked D^T, whose diagonal holds each level's pivots in the null space of the
    # levels above (its columns come in priority order)
    factored = _factor(DT, ends)
    return None if factored is None else _step(factored, r)


class _Factored(NamedTuple):
    """``D^T = Q R`` (LAPACK's compact form) of a level of full row rank."""

    qr: Array
    tau: Array


def _factor(DT: Array, ends: Sequence[int] | None = None) -> _Factored | None:
    """The QR factorisation of ``D^T`` (``m x k``), or None if ``D`` is not of full row rank by
    :data:`DIRECT_RCOND`: each level's smallest pivot against its own largest row norm. The levels are the
    column blocks ``ends[i]:ends[i + 1]`` in priority order (default: one level, all of ``D^T``); a level's
    pivots are those in the null space of the levels before it, so that a level nearly dependent on them is
    declined, as the general path counts it dependent."""
    m, k = DT.shape
    if k > m:
        return None
    if k == 0:
        return _Factored(np.zeros((m, 0)), np.zeros(0))
    qr, tau, _, info = lapack.dgeqrf(DT)
    if info != 0:
        return None
    # each row's |D_i|^2 and pivot |R_ii| as Python floats (a few per level: a loop over them costs less than
    # numpy's calls on slices); a NaN or an infinity anywhere declines
    squares = np.add.reduce(DT * DT).tolist()
    pivots = np.abs(qr.diagonal()).tolist()
    if not math.isfinite(sum(squares) + sum(pivots)):
        return None
    for start, stop in pairwise((0, k) if ends is None else ends):
        if stop > start:
            scale = math.sqrt(max(squares[start:stop]))
            if not (scale > 0 and min(pivots[start:stop]) > DIRECT_RCOND * scale):
                return None
    return _Factored(qr, tau)


def _step(f: _Factored, rhs: Array) -> Array:
    """The minimum-norm ``w`` with ``D w = rhs``: ``w = Q_1 R^-T rhs``."""
    m, k = f.qr.shape
    y = np.zeros((m, 1))
    if k:
        y[:k, 0] = lapack.dtrtrs(f.qr[:k, :k], rhs, UPPER, TRANSPOSED)[0]  # R^T y = rhs
        y = lapack.dormqr("L", "N", f.qr, f.tau, y, 64 * m)[0]
    return np.asarray(y[:, 0])
