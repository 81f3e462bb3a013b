"""A hierarchy of equalities solved exactly, by nested null spaces (no QP, no iteration).

**The reduction** (:class:`Reducer`). The hard equalities ``K x = k`` (a floating base's dynamics and contacts)
are eliminated first, in ``x`` itself: ``x = x_p + Z y`` with ``Z`` an orthonormal basis of their null space
(pivoted QR of ``K^T``). On that set the metric is ``H_y = Z^T W Z``, positive definite whenever the cascade is
well posed (on a floating base ``W = T^T N T`` is singular, but not on the contact-consistent motions), and
``H_y = L L^T`` gives ``x = x_0 + B z`` with ``B = Z L^-T`` and ``x_0`` the metric's choice on the hard set:
then ``||x - x_ref||_W^2 = ||z||^2 + const``. Without hard rows ``B`` is a factor ``S`` with
``S S^T = W^-1`` (``M`` for ``N = M^-2``: no factorisation at all) and ``x_0 = x_ref``.

**The solve** (:func:`solve_equalities`). In ``z`` every row block ``E x = e`` reads ``D z = r`` with
``D = E B``, ``r = e - E x_0``, and the metric is ``||z||``. With pivoted QR factorisations ``D^T P = Q R`` of
each block (its rank read off ``|R_jj|``):

- extra hard rows (the inequality rows of a working set, held at their bounds) are met exactly first:
  their minimum-norm solution, and the null space they leave (inconsistent rows: :class:`Inconsistent`);
- ``"lexicographic"``: each level, highest first, is met in the least-squares sense within the null space
  left by the rows above it (``z += N w``, ``w`` the minimum-norm least-squares solution of
  ``D_i N w = r_i - D_i z``), whose null space then shrinks to ``N <- N Q_2``;
- ``"gauss"`` (Prop. 4): from the lowest level to the highest, each level corrects ``z`` by the minimum-norm
  least-squares ``w`` of ``D_i N_0 w = r_i - D_i z`` (only the hard rows are kept).

The answer is the paper's closed form (eq. 12, Prop. 4, the lexicographic recursion) in factored form: the
same minimiser, at round-off, for every metric, and the same answer whatever the order of the rows (up to
round-off). A row block whose pivots fall below :data:`~wbc.tolerances.PINV_RCOND` of its unprojected size
has that many directions counted as dependent, as the oracle's pseudo-inverses count them.

Where numba runs, :func:`min_norm` and :func:`null_space` are kernels (:mod:`wbc.qp.compiled`) that make
:func:`numpy_min_norm`'s and :func:`numpy_null_space`'s LAPACK calls in one compiled call: the same floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.linalg import blas, lapack

from wbc.errors import WbcError
from wbc.qp.kernels import NONE, compiled_module, floating_kernels
from wbc.tolerances import FEASIBILITY, PINV_RCOND

Array = npt.NDArray[np.float64]
Rows = tuple[Array, Array]

LOWER, UPPER, TRANSPOSED = 1, 0, 1
"""LAPACK's flags, passed by position: f2py parses a keyword argument in about half a µs, as long as the solve of
a tick's small triangular system takes"""


class Inconsistent(WbcError, ArithmeticError):
    """Hard rows that cannot all be met (dependent rows with different right-hand sides), or a metric that is
    not positive definite on the hard set."""


class Reduction(NamedTuple):
    """``x = x0 + B z``: ``x0`` the metric's minimiser on the hard equality, ``B (n, d)`` its metric-orthonormal
    directions (``||x - x_ref||_W^2 = ||z||^2 + const``)."""

    x0: Array
    B: Array

    def rows(self, E: Array, e: Array) -> Rows:
        """``E x = e`` in ``z``: ``(E B, e - E x0)``."""
        return E @ self.B, e - E @ self.x0


class EqualitySolution(NamedTuple):
    """``x`` and what the active-set steps read of the solve. A level's residual is ``||D_i z - r_i||`` of its
    block in ``z`` (the caller's: the active-set steps' solves need none)."""

    x: Array
    z: Array = np.zeros(0)
    """the answer in the reduction's coordinates (``x = x0 + B z``)"""
    nulls: tuple[Array, ...] = ()
    """lexicographic without held rows: the null space (in ``z``) of the levels above each level, the first
    the identity (for :func:`wbc.qp.active_set.polish`, whose multipliers are read in them)"""
    held_rank: int = 0
    """the rank of the held rows (each scaled to unit norm: the test of
    :func:`~wbc.qp.active_set.independent`); as many as there are, they are independent"""


class StackedRows(NamedTuple):
    """A step's levels in ``z`` stacked for the compiled kernels: level ``i`` the rows ``ends[i]:ends[i + 1]`` of
    ``D z = r``, ``scales[i]`` its :func:`row_scale`."""

    D: Array
    r: Array
    ends: npt.NDArray[np.int64]
    scales: Array


def stack_rows(blocks: Sequence[Rows]) -> StackedRows:
    """``blocks`` (each ``(D_i, r_i)``) as :class:`StackedRows` (one level as it is, not copied)."""
    D, r = blocks[0] if len(blocks) == 1 else (np.concatenate([rows for rows, _ in blocks]),
                                               np.concatenate([rhs for _, rhs in blocks]))
    ends = [0]
    for rows, _ in blocks:
        ends.append(ends[-1] + rows.shape[0])
    at = np.array(ends, dtype=np.int64)
    compiled = floating_kernels()
    if compiled is not None and compiled.EINSUM_ROWS and D.flags.c_contiguous:  # (one call: the same floats)
        scales = np.empty(len(blocks))
        compiled.level_scales(D, at, scales)
    else:
        scales = np.array([row_scale(rows) for rows, _ in blocks])
    return StackedRows(D, r, at, scales)


def min_norm(A: Array, b: Array, scale: float, null: bool = True) -> tuple[Array, int, Array | None]:
    """The minimum-norm least-squares solution ``w`` of ``A w = b`` (``A`` of shape ``(k, d)``), its rank, and
    (with ``null``) an orthonormal basis ``(d, d - rank)`` of the null space of ``A``. Pivots below
    ``PINV_RCOND * scale`` count as zero."""
    k, d = A.shape
    if k == 0 or d == 0:
        return np.zeros(d), 0, np.eye(d) if null else None
    if d == 1:  # one unknown (a multiplier of one held row): w = a.b / a.a, its rank by the pivoted QR's test
        a = A[:, 0]
        if not float(np.maximum.reduce(np.abs(a))) > PINV_RCOND * scale or not scale > 0:
            return np.zeros(1), 0, np.ones((1, 1)) if null else None
        return np.array([a.dot(b) / a.dot(a)]), 1, np.zeros((1, 0)) if null else None
    if k == 1:
        return _one_row(A[0], float(b[0]), scale, null)
    compiled = compiled_module()
    if compiled is not None:  # the same LAPACK calls in one compiled call: the same floats
        return compiled.min_norm(A, b, scale, null)  # type: ignore[no-any-return]
    return numpy_min_norm(A, b, scale, null)


def numpy_min_norm(A: Array, b: Array, scale: float, null: bool = True) -> tuple[Array, int, Array | None]:
    """:func:`min_norm` of ``k >= 2`` rows in ``d >= 2`` unknowns by scipy's LAPACK wrappers (the path without
    numba, and the reference of :func:`wbc.qp.compiled.min_norm`, which makes the same calls)."""
    k, d = A.shape
    qr, jpvt, tau, rank = _pivoted_qr(A, scale)
    bp = b[jpvt[:k] - 1]  # P^T b
    # A = P R^T Q^T; on the first `rank` columns of Q: A w = P T y with T = R[:rank, :]^T (k, rank)
    y = np.zeros(d)
    if rank:
        if rank == k:  # R^T y = P^T b (dtrtrs reads the lower triangle only: R^T's)
            y[:rank] = lapack.dtrtrs(qr[:k, :k].T, bp, LOWER)[0]
        else:  # T = R[:rank, :]^T (k, rank), lower trapezoidal, of full column rank: its least squares (dgels)
            y[:rank] = lapack.dgels(np.where(_upper(rank, k), qr[:rank, :k], 0.0).T, bp)[1][:rank]
    w = lapack.dormqr("L", "N", qr[:, : tau.size], tau, y.reshape(d, 1), max(1, 64 * d))[0]
    return w[:, 0], rank, _basis(qr, tau, rank) if null else None


def _one_row(a: Array, b: float, scale: float, null: bool) -> tuple[Array, int, Array | None]:
    """:func:`min_norm` of one row ``a . w = b``: ``w = a b / |a|^2``, rank 1 where ``|a|`` (the pivoted QR's one
    pivot) is above ``PINV_RCOND * scale``; its null space the last ``d - 1`` columns of the Householder reflector
    ``I - beta u u^T``, ``u = a / |a| + sign(a_0) e_1``, ``beta = 2 / |u|^2 = 1 / (1 + |a_0| / |a|)`` (orthonormal
    columns orthogonal to ``a``: what LAPACK's QR of one column makes, without its calls)."""
    d = a.size
    size = norm(a)
    if not size > PINV_RCOND * scale or not scale > 0:
        return np.zeros(d), 0, np.eye(d) if null else None
    w = a * (b / (size * size))
    if not null:
        return w, 1, None
    u = a / size
    beta = 1.0 / (1.0 + abs(u[0]))
    u[0] += math.copysign(1.0, u[0])
    basis = np.multiply.outer(u, -beta * u[1:])
    basis[1:] += identity(d - 1)
    return w, 1, basis


def null_space(A: Array, scale: float) -> Array:
    """The orthonormal basis ``(d, d - rank)`` of the null space of ``A`` that :func:`min_norm` gives, without
    its solve."""
    k, d = A.shape
    if k == 0 or d == 0:
        return np.eye(d)
    compiled = compiled_module() if k > 1 and d > 1 else None
    if compiled is not None:  # (as min_norm's)
        return compiled.null_space(A, scale)  # type: ignore[no-any-return]
    return numpy_null_space(A, scale)


def numpy_null_space(A: Array, scale: float) -> Array:
    """:func:`null_space` by scipy's LAPACK wrappers (the path without numba, :func:`wbc.qp.compiled.null_space`'s
    reference)."""
    qr, _, tau, rank = _pivoted_qr(A, scale)
    return _basis(qr, tau, rank)


def _pivoted_qr(A: Array, scale: float) -> tuple[Array, Array, Array, int]:
    """``A^T P = Q R`` (LAPACK's compact form, pivots ``jpvt``) and the rank: the pivots above ``PINV_RCOND *
    scale``."""
    k, d = A.shape
    qr, jpvt, tau, _, _ = lapack.dgeqp3(A.T)  # Q (d, d), R (d, k) (on a copy of A^T)
    pivots = np.abs(qr.diagonal()[: min(d, k)])
    rank = int(np.count_nonzero(pivots > PINV_RCOND * scale)) if scale > 0 else 0
    return qr, jpvt, tau, rank


def _basis(qr: Array, tau: Array, rank: int) -> Array:
    """The last ``d - rank`` columns of ``Q``: an orthonormal basis of the null space."""
    d = qr.shape[0]
    basis = np.zeros((d, d - rank), order="F")
    basis[rank:, :] = identity(d - rank)
    return lapack.dormqr("L", "N", qr[:, : tau.size], tau, basis, max(1, 64 * d))[0] if d > rank else basis


@cache
def _upper(rows: int, columns: int) -> npt.NDArray[np.bool_]:
    """The mask of the upper triangle (diagonal included) of a ``(rows, columns)`` matrix: ``np.triu``'s own."""
    mask = np.tri(rows, columns, -1, dtype=bool)
    np.logical_not(mask, out=mask)
    mask.flags.writeable = False
    return mask


try:  # the C function np.einsum calls, without its Python wrapper (the same floats; 1.2 µs less a call, timeit)
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:  # (numpy < 2)
    _einsum = np.einsum


@cache
def identity(n: int) -> Array:
    """``np.eye(n)``, made once per size (read only)."""
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def norm(x: Array) -> float:
    """``|x|`` of a vector: ``np.linalg.norm(x)``'s own sum (``sqrt(x . x)``), bit for bit, without its dispatch."""
    return math.sqrt(x.dot(x))


def row_norms(E: Array) -> Array:
    """``|E_i|``, the Euclidean norm of each row (``np.linalg.norm(E, axis=1)``'s values)."""
    norms: Array = np.sqrt(_einsum("ij,ij->i", E, E))
    return norms


def divisor_norms(E: Array) -> Array:
    """:func:`row_norms` with zero rows counted as 1: what each row is divided by to have unit norm (a zero row
    stays zero)."""
    norms = row_norms(E)
    norms[norms == 0] = 1.0
    return norms


def row_scale(D: Array) -> float:
    """The size of a row block: its largest row norm (the scale of its rank decisions)."""
    if not D.size:
        return 0.0
    return math.sqrt(float(np.maximum.reduce(_einsum("ij,ij->i", D, D))))  # (the ufunc: .max() wraps it)


def _meet(A: Array, b: Array, scale: float | None = None) -> tuple[Array, Array, int]:
    """The minimum-norm solution of the hard rows ``A w = b``, the null space they leave and their rank; raises
    :class:`Inconsistent` when they cannot all be met. ``scale``: the rows' :func:`row_scale`, where known."""
    w, rank, space = min_norm(A, b, row_scale(A) if scale is None else scale)
    assert space is not None
    off = float(np.maximum.reduce(np.abs(A @ w - b), initial=0.0))
    if off > FEASIBILITY * (1.0 + float(np.maximum.reduce(np.abs(b), initial=0.0))):
        raise Inconsistent(_inconsistent(off))
    return w, space, rank


def _inconsistent(off: float) -> str:
    return f"the hard equalities cannot all be met (off by {off:.3g})"


_NOT_DEFINITE = "the metric is not positive definite on the hard equality's solutions"


class Reducer:
    """The hard equality eliminated and the metric factored on its solutions, once per tick: :meth:`around`
    gives the :class:`Reduction` for a reference ``x_ref`` (the gauss cascade moves it step by step)."""

    def __init__(self, W: Array, hard: Rows | None, factor: Array | None = None, linear: Array | None = None) -> None:
        """``linear``: the cost's linear term, where :meth:`minimising` will be asked for it (the compiled call then
        makes that answer with the rest)."""
        self.W = W
        self.hard = hard is not None and bool(hard[0].shape[0])
        self._minimum: tuple[Array, Array] | None = None  # (linear, x0) made with the reduction
        if not self.hard:
            self.B = factor if factor is not None else _inverse_factor(W)
            return
        assert hard is not None
        E, e = hard
        fits = E.shape[0] > 1 and E.shape[1] > 1 and E.dtype == e.dtype == W.dtype == float  # (the kernel's shapes)
        compiled = floating_kernels() if fits else None
        if compiled is not None:  # the same steps in one compiled call (wbc.qp.compiled_floating): the same floats
            # (negative: the call takes it, where its sums are einsum's: C-ordered rows)
            scale = -1.0 if compiled.EINSUM_ROWS and E.flags.c_contiguous else row_scale(E)
            with_linear = linear is not None and linear.shape == (E.shape[1],) and _minimiser_compiles(W, linear)
            status, off, self.x_p, self.Z, self.L, self.B, x0 = compiled.reduce_hard(
                E, e, W, scale, linear if with_linear else NONE)
            if status == compiled.INCONSISTENT:
                raise Inconsistent(_inconsistent(off))
            if status == compiled.NOT_DEFINITE:
                raise Inconsistent(_NOT_DEFINITE)
            if status == compiled.SOLVED:
                if with_linear:
                    assert linear is not None
                    self._minimum = linear, x0
                return
        self.x_p, self.Z, _ = _meet(E, e)
        L, info = lapack.dpotrf(self.Z.T @ W @ self.Z, LOWER, 1)  # (clean: the upper triangle zeroed)
        if info != 0:
            raise Inconsistent(_NOT_DEFINITE)
        self.L = L
        self.B = np.ascontiguousarray(blas.dtrsm(1.0, L, self.Z, side=1, lower=1, trans_a=1))  # B L^T = Z

    def around(self, x_ref: Array) -> Reduction:
        """``x0 = argmin ||x - x_ref||_W`` on the hard set, and ``B``."""
        if not self.hard:
            return Reduction(x_ref, self.B)
        if self._compiled(x_ref):
            x0 = np.empty(x_ref.size)
            floating_kernels().on_hard_set(self.W, self.x_p, self.Z, self.L, x_ref, False, x0)
            return Reduction(x0, self.B)
        return self._on_hard_set(self.W @ (x_ref - self.x_p))

    def minimising(self, linear: Array) -> Reduction:
        """:meth:`around` ``W^-1 linear`` (``linear = W x_ref``, the cost's linear term), with a hard equality:
        the same ``x0`` without a solve with ``W``."""
        assert self.hard
        if self._minimum is not None and self._minimum[0] is linear:  # (made with the reduction; once)
            x0, self._minimum = self._minimum[1], None
            return Reduction(x0, self.B)
        if self._compiled(linear):
            x0 = np.empty(linear.size)
            floating_kernels().on_hard_set(self.W, self.x_p, self.Z, self.L, linear, True, x0)
            return Reduction(x0, self.B)
        return self._on_hard_set(linear - self.W @ self.x_p)

    def _compiled(self, v: Array) -> bool:
        """Whether :func:`wbc.qp.compiled_floating.on_hard_set` makes ``x0`` (the same floats in one call): where
        numba runs, :func:`_minimiser_compiles`, with ``L`` Fortran (LAPACK's)."""
        return floating_kernels() is not None and _minimiser_compiles(self.W, v) and self.L.flags.f_contiguous

    def _on_hard_set(self, pull: Array) -> Reduction:
        """``x0 = x_p + Z y1`` with ``pull = W (x_ref - x_p)``: ``y1 = argmin ||x_p + Z y - x_ref||_W =
        (Z^T W Z)^-1 Z^T pull``."""
        y1 = lapack.dpotrs(self.L, self.Z.T @ pull, LOWER)[0] if self.L.size else np.zeros(0)  # (no freedom left)
        return Reduction(self.x_p + self.Z @ y1, self.B)


def _minimiser_compiles(W: Array, v: Array) -> bool:
    """Whether the compiled minimiser on the hard set takes ``W`` and the vector ``v``: floats, ``W`` C-ordered (the
    assembly's own cost)."""
    return v.dtype == W.dtype == float and W.flags.c_contiguous and v.ndim == 1


def _inverse_factor(W: Array) -> Array:
    """``S = L^-T`` of the Cholesky factor ``W = L L^T`` (so that ``S S^T = W^-1``)."""
    L, info = lapack.dpotrf(W, LOWER, 1)
    if info != 0:
        raise Inconsistent(f"the metric is not positive definite (Cholesky info {info})")
    return np.asarray(lapack.dtrtri(L, LOWER)[0].T)


def solve_equalities(
    reduction: Reduction, levels: Sequence[Rows], semantics: str, held: Rows | None = None,
    blocks: Sequence[Rows] | None = None,
) -> EqualitySolution:
    """The cascade's answer over ``x`` for these levels (see the module docstring), with the extra hard rows
    ``held`` (in ``z``: ``D z = r``, each scaled to unit norm) met first. Raises :class:`Inconsistent` when
    those cannot be met. ``blocks``: the levels already in ``z`` (``reduction.rows`` of each), where the caller
    has them.

    Until a level or held row is met, ``z`` is zero and the null space is everything: the products with them
    are skipped (with finite rows they are exact: the same answer, bit for bit)."""
    d = reduction.B.shape[1]
    z = np.zeros(d)
    N: Array | None = None  # the null space left so far, None: everything (z is then still zero)
    held_rank = 0
    if held is not None and held[0].shape[0]:
        H, h = held
        norms = divisor_norms(H)
        z, N, held_rank = _meet(H / norms[:, None], h / norms, 1.0)  # unit rows: their rank is their geometry
    if blocks is None:
        blocks = [reduction.rows(E, e) for E, e in levels]
    nulls_of: list[Array] = []
    if semantics == "gauss":
        for i in reversed(range(len(blocks))):
            D, r = blocks[i]
            fresh = N is None and i == len(blocks) - 1  # z is still zero
            w, _, _ = min_norm(D if N is None else D @ N, r if fresh else r - D @ z, row_scale(D), null=False)
            z = w if fresh else z + (w if N is None else N @ w)
    else:
        last = len(blocks) - 1
        for i, (D, r) in enumerate(blocks):
            nulls_of.append(identity(d) if N is None else N)  # (read only)
            if N is None or N.shape[1]:
                w, _, space = min_norm(D if N is None else D @ N, r if N is None else r - D @ z, row_scale(D),
                                       null=i < last)
                z = w if N is None else z + N @ w
                if space is not None:  # (C order, as the product with the identity was: the same later sums)
                    N = np.ascontiguousarray(space) if N is None else N @ space
    x = reduction.x0 + reduction.B @ z
    return EqualitySolution(x, z, tuple(nulls_of) if semantics != "gauss" and held is None
                            else (), held_rank)
