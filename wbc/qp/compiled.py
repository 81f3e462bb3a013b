"""A fixed base's direct tick compiled by numba: :mod:`wbc.qp.direct`'s solve and the checks of its answer, in one
call; the joint limits' bounds of every tick (:func:`joint_bounds`); the exact solve's minimum-norm solution and
null space (:func:`min_norm`, :func:`null_space`), which every floating-base tick runs some ten times; and the proof
of optimality's multipliers and its decision at a stage (:func:`clear_multipliers`, :func:`pulled_row`). The kernels
that also make products (a floating base's assembly, its reduction and its held start) are
:mod:`wbc.qp.compiled_floating`'s: they call numpy's own BLAS (:mod:`wbc.qp.numpy_blas`). Optional
(``pip install 'wbc[fast]'``):
:func:`wbc.qp.kernels.compiled_module` imports this module where numba is installed (and the environment variable
``WBC_NUMBA`` is not ``0``); else the numpy path runs.

The numpy path is some forty calls of numpy and LAPACK on matrices of a few rows (a panda's ``M`` is 7 x 7): each
costs a µs of dispatch for well under a µs of arithmetic. Here the same steps are loops over the entries, compiled
once (cached on disk by numba: the first import on a machine takes some 20 s here, the next ones 0.4 s).

:func:`direct_tick` is, step for step, :func:`wbc.qp.direct.solve_direct` followed by the controller's checks
(:meth:`wbc.Controller._direct`) and the levels' residuals, its levels handed over as they are (up to
:data:`LEVEL_SLOTS`: numpy's stacking of three levels, with their ends, cost more in the loop than the solve):

1. ``M = L L^T`` (Cholesky), ``qdd_1 = M^-1 (u_1 - h)``, ``r = b - A qdd_1``;
2. ``D^T = S^T M^-1 A^T`` (``L^-1 A^T`` for ``M^-1``, whose ``S`` is ``L``; ``A^T`` for ``M^-2``, whose ``S`` is ``M``);
3. per level (``gauss``: from the lowest up, each on its own; ``lexicographic``: all levels in one QR, their
   columns in priority order) the Householder QR ``D^T = Q R``, declined where a level's smallest ``|R_jj|`` is not
   above ``rcond`` times its largest row norm, and the minimum-norm step ``w = Q R^-T r``;
4. ``u = u_1 + S z``, ``qdd = M^-1 (u - h)``; declined where ``u`` or ``qdd`` is not finite, where
   ``|u| - tau_max`` passes ``FEASIBILITY (1 + ||u||)``, or where ``qdd`` leaves the joint limits' bounds
   (:func:`wbc.joint_limits.admitted`, compiled: the numpy path's own function);
5. the residual ``||A_i qdd - b_i||`` of every level.

Its answer is the numpy path's to round-off (both are the same exact solve; the factorisations' sums run in another
order), and it declines where that path declines, but within round-off of a threshold.

:func:`joint_bounds` is :meth:`wbc.joint_limits.JointLimits.bounds` joint by joint, the same operations in the same
order: the same floats, bit for bit (a floating base's tick, which has no direct tick, is then the same on either
path). On Talos's 32 joints it takes 5.6 µs against numpy's 58.5 (timeit, this project's VM).

:func:`min_norm` and :func:`null_space` are :func:`wbc.qp.nullspace.numpy_min_norm` and
:func:`~wbc.qp.nullspace.numpy_null_space` call for call: the same LAPACK routines (scipy's, through
``scipy.linalg.cython_lapack``, which its wrappers call too), with scipy's default workspaces, on the same arrays in
the same order, so the same floats bit for bit; what they save is the glue between the calls (the copies, slices,
pivots and the wrappers' argument parsing), which was most of the time at these sizes (a Talos tick's hard rows are
18 x 50, its levels 35 x 32). A kernel calls LAPACK through a symbol of ours (``llvmlite.binding.add_symbol``), so
that numba can cache it (it does not cache code that holds a pointer).

Each kernel writes into arrays made by its Python caller and returns a flag at most: numba's boxing of a returned
array costs more than making it (the panda's closed-loop tick 0.95x with the outputs passed in, one process A/B).
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any, Literal

import llvmlite.binding
import numba
import numpy as np
import numpy.typing as npt
from numba import types
from numba.extending import get_cython_function_address

from wbc.joint_limits import admitted
from wbc.qp.direct import CONSTANT, DIRECT_RCOND, M_INVERSE, M_INVERSE_SQUARED
from wbc.qp.kernels import NO_ENDS, NO_ROWS, NONE
from wbc.tolerances import FEASIBILITY, PINV_RCOND

Array = npt.NDArray[np.float64]


def _cache_folder() -> str:
    """Where numba caches the kernel: a folder per digest of every source it takes code or constants from.

    numba's cache knows the stamp of this file only; the kernel also compiles in :func:`wbc.joint_limits.admitted`,
    :data:`~wbc.tolerances.FEASIBILITY` and :mod:`wbc.qp.direct`'s metric codes, whose edits it would not see (and
    the floating base's kernels, :mod:`wbc.qp.compiled_floating`, the products of :mod:`wbc.qp.numpy_blas`). The
    folder is under this package's ``__pycache__`` where it is writable, else under ``$XDG_CACHE_HOME/wbc``
    (``~/.cache/wbc``); "" (numba's own places) where neither is."""
    here = Path(__file__).resolve().parent
    sources = (Path(__file__).resolve(), here.parent / "joint_limits.py", here.parent / "tolerances.py",
               here / "direct.py", here / "numpy_blas.py", here / "compiled_floating.py")
    digest = hashlib.sha256(b"".join(path.read_bytes() for path in sources)).hexdigest()[:16]
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "wbc"
    for root in (here / "__pycache__", user):
        folder = root / f"numba-{digest}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=folder):
                return str(folder)
        except OSError:
            continue
    return ""


STALE_AFTER = 3600.0
"""[s] a cache folder of other sources that no process has opened for this long is removed (:func:`_sweep`)"""


def _sweep(folder: str, root: Path) -> None:
    """Mark ``folder`` as in use (its time stamp: each import sets it) and remove the other ``numba-*`` folders
    beside it in ``root`` (this package's ``__pycache__``), each the cache of an earlier version of these sources
    (some MB each: without this every edit or upgrade left one behind), that no import has marked for
    :data:`STALE_AFTER` (a process of the old sources still running recompiles what it misses; numba makes the
    folder anew). The user's cache folder is left as it is: other installs may share it."""
    if not folder or Path(folder).parent != root:
        return
    now = time.time()
    try:
        os.utime(folder, (now, now))
    except OSError:  # (not ours to mark: nor to sweep)
        return
    for other in root.glob("numba-*"):
        try:
            if other.name != Path(folder).name and now - other.stat().st_mtime > STALE_AFTER:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:  # (removed meanwhile by another process)
            continue


_CACHE = _cache_folder()
_sweep(_CACHE, Path(__file__).resolve().parent / "__pycache__")


def announce_compile(module: str, what: str) -> None:
    """One line on a terminal's stderr where numba is about to compile ``module``'s kernels (none of them in
    :data:`_CACHE` yet): the first import on a machine, or after an upgrade, waits some tens of seconds, once (a
    progress line: not written where stderr is a file or a pipe)."""
    terminal = sys.stderr is not None and sys.stderr.isatty()
    if terminal and _CACHE and not any(Path(_CACHE).rglob(f"{module}.*.nbi")):
        print(f"wbc: numba compiles {what} once for this machine and this version of wbc (some 20-30 s; cached in "
              f"{_CACHE})", file=sys.stderr, flush=True)


announce_compile("compiled", "the kernels")


def _jit(function: Any, signature: Any = None, inline: bool = False) -> Any:
    """``numba.njit(cache=True)`` (with ``signature``: compiled now, else at the first call that needs it; ``inline``:
    inlined where a kernel calls it), its cache in :data:`_CACHE` (numba reads ``config.CACHE_DIR`` when the function
    is wrapped; it is set back)."""
    config: Any = numba.config
    previous = config.CACHE_DIR
    config.CACHE_DIR = _CACHE
    how: Literal["always", "never"] = "always" if inline else "never"
    try:
        if signature is None:
            return numba.njit(cache=True, nogil=True, inline=how)(function)
        return numba.njit(signature, cache=True, nogil=True, inline=how)(function)
    finally:
        config.CACHE_DIR = previous


_F1 = types.Array(types.float64, 1, "A", readonly=True)
_F2 = types.Array(types.float64, 2, "A", readonly=True)
_I1 = types.Array(types.int64, 1, "A", readonly=True)
_OUT = types.Array(types.float64, 1, "C")
_SIGNATURE = types.boolean(
    _F2, _F1, _F1, _F2, _F1, _F2, _F1, _F2, _F1, _I1, types.int64, _F2, types.boolean, types.float64, _F1, _F1, _F1,
    types.float64, _I1, _I1, _F1, _F1, _F1, _F1, _OUT, _OUT, _OUT)
"""the entry point's one signature, on arrays of any layout and read only or not (a frame Jacobian's rows are a
strided view; the arrays shared by the ticks are read only), so that it is compiled once"""


@_jit
def _cholesky(M: Array, L: Array) -> bool:
    """``M = L L^T`` into the lower triangle of ``L`` (its upper triangle left zero); False where ``M`` is not
    positive definite (or not finite)."""
    n = M.shape[0]
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return True


@_jit
def _forward(L: Array, x: Array) -> None:
    """``x <- L^-1 x`` (``L`` lower triangular)."""
    n = L.shape[0]
    for i in range(n):
        s = x[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]


@_jit
def _backward(L: Array, x: Array) -> None:
    """``x <- L^-T x``."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@_jit
def _solve_inertia(L: Array, x: Array) -> None:
    """``x <- M^-1 x`` from ``M = L L^T``."""
    _forward(L, x)
    _backward(L, x)


@_jit
def _step(DT: Array, r: Array, start: int, stop: int, ends: npt.NDArray[np.int64], rcond: float,
          w: Array) -> bool:
    """The minimum-norm ``w`` of ``D w = r`` for the columns ``start:stop`` of ``D^T`` (``r`` theirs), by the
    Householder QR of those columns; False where a level (the blocks ``ends``, within ``start:stop``, in priority
    order) is not of full row rank: its smallest pivot ``|R_jj|`` (in the null space of the levels before it) not
    above ``rcond`` times its largest row norm ``|D_i|``. ``w`` is written (length ``m``)."""
    m = DT.shape[0]
    k = stop - start
    if k > m:
        return False
    Q = DT[:, start:stop].copy()
    squares = np.zeros(k)
    for j in range(k):
        s = 0.0
        for i in range(m):
            s += Q[i, j] * Q[i, j]
        squares[j] = s
    taus = np.zeros(k)
    diagonal = np.zeros(k)
    for j in range(k):
        s = 0.0
        for i in range(j, m):
            s += Q[i, j] * Q[i, j]
        size = math.sqrt(s)
        if not math.isfinite(size):
            return False
        beta = -size if Q[j, j] >= 0.0 else size  # (LAPACK's sign: R_jj = beta, v_j = 1 after scaling)
        diagonal[j] = beta
        if size > 0.0:
            v0 = Q[j, j] - beta
            Q[j, j] = v0
            norm2 = v0 * v0
            for i in range(j + 1, m):
                norm2 += Q[i, j] * Q[i, j]
            tau = 2.0 / norm2 if norm2 > 0.0 else 0.0
            taus[j] = tau
            for c in range(j + 1, k):
                s = 0.0
                for i in range(j, m):
                    s += Q[i, j] * Q[i, c]
                s *= tau
                for i in range(j, m):
                    Q[i, c] -= s * Q[i, j]
    for level in range(ends.size - 1):
        lo, hi = max(ends[level], start) - start, min(ends[level + 1], stop) - start
        if hi <= lo:
            continue
        largest, smallest = 0.0, math.inf
        for j in range(lo, hi):
            largest = max(largest, squares[j])
            smallest = min(smallest, abs(diagonal[j]))
        scale = math.sqrt(largest)
        if not (scale > 0.0 and smallest > rcond * scale):
            return False
    for i in range(m):
        w[i] = 0.0
    for i in range(k):  # R^T y = r (R: diagonal `diagonal`, above it Q's upper triangle)
        s = r[start + i]
        for c in range(i):
            s -= Q[c, i] * w[c]
        w[i] = s / diagonal[i]
    for j in range(k - 1, -1, -1):  # w = Q y = H_0 ... H_(k-1) y
        s = 0.0
        for i in range(j, m):
            s += Q[i, j] * w[i]
        s *= taus[j]
        for i in range(j, m):
            w[i] -= s * Q[i, j]
    return True


@_jit
def _product(A: Array, x: Array, transposed: bool) -> Array:
    """``A x`` (or ``A^T x``) by a loop: for a matrix of any layout."""
    rows, columns = A.shape
    out = np.zeros(columns if transposed else rows)
    for i in range(rows):
        for j in range(columns):
            if transposed:
                out[j] += A[i, j] * x[i]
            else:
                out[i] += A[i, j] * x[j]
    return out


_admitted = _jit(admitted)  # the joint limits' test, the numpy path's own function


@_jit
def _smaller(a: float, b: float) -> float:
    """``np.minimum``'s choice: ``a`` where ``a <= b`` or ``a`` is NaN, else ``b``."""
    return a if a <= b or a != a else b


@_jit
def _larger(a: float, b: float) -> float:
    """``np.maximum``'s choice: ``a`` where ``a >= b`` or ``a`` is NaN, else ``b``."""
    return a if a >= b or a != a else b


@_jit
def _upper_bound(x: float, v: float, v_max: float, x_max: float, a: float, dt: float) -> float:
    """One side of :meth:`wbc.joint_limits.JointLimits.bounds` for one joint: the same operations in the same order
    (its ``_viable`` root, the velocity limit, the cap ``-a``), so the same float."""
    A = dt * dt
    B = (2.0 * v + a * dt) * dt  # (the numpy path's in-place steps, as one expression each: the same order)
    C = v * v - (x_max - x - dt * v) * (2.0 * a)
    delta = B * B - 4.0 * A * C
    root = (math.sqrt(_larger(delta, 0.0)) - B) / (2.0 * A) if delta >= 0.0 else v / -dt
    bound: float = _larger(_smaller((v_max - v) / dt, root), -a)
    return bound


@partial(_jit, signature=types.void(_F1, _F1, types.float64, _I1, _I1, _F1, _F1, _F1, _F1, _OUT, _OUT, types.int64))
def _joint_bounds(q: Array, qd: Array, dt: float, iq: npt.NDArray[np.int64], iv: npt.NDArray[np.int64],
                  q_min: Array, q_max: Array, v_max: Array, a_max: Array, lo: Array, hi: Array, at: int) -> None:
    """:func:`joint_bounds` into ``lo[at:]`` and ``hi[at:]``."""
    for j in range(iq.size):
        x, v = q[iq[j]], qd[iv[j]]
        high = _upper_bound(x, v, v_max[j], q_max[j], a_max[j], dt)
        low = -_upper_bound(-x, -v, v_max[j], -q_min[j], a_max[j], dt)  # the mirrored joint's upper side
        if low > high:
            low = high = 0.5 * (low + high)
        lo[at + j], hi[at + j] = low, high


def joint_bounds(q: Array, qd: Array, dt: float,
                 limits: tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], Array, Array, Array, Array]
                 ) -> tuple[Array, Array]:
    """:meth:`wbc.joint_limits.JointLimits.bounds` in one call, bit for bit: ``(lo, hi)`` on ``qdd[v]`` for one
    tick of ``dt`` [s] from ``(q, qd)``; ``limits`` the limits' :attr:`~wbc.joint_limits.JointLimits.arrays`."""
    lo, hi = np.empty(limits[0].size), np.empty(limits[0].size)  # (filled by the kernel: no boxing)
    _joint_bounds(q, qd, dt, *limits, lo, hi, 0)
    return lo, hi


LEVEL_SLOTS = 3
"""the levels :func:`direct_tick` hands its kernel as they are (more: stacked by numpy first)"""


@partial(_jit, inline=True)  # (one kernel with its entry point: no call between the two)
def _direct_core(M: Array, h: Array, u1: Array, A: Array, b: Array, ends: npt.NDArray[np.int64], metric: int,
                 S: Array, lexicographic: bool, rcond: float, effort: Array, q: Array, qd: Array, dt: float,
                 iq: npt.NDArray[np.int64], iv: npt.NDArray[np.int64], q_min: Array, q_max: Array, v_max: Array,
                 a_max: Array, u: Array, qdd: Array, residuals: Array) -> bool:
    n = M.shape[0]
    levels = ends.size - 1
    L = np.zeros((n, n))
    if not _cholesky(M, L):
        return False
    qdd1 = u1 - h
    _solve_inertia(L, qdd1)
    rows = A.shape[0]
    r = b - _product(A, qdd1, False)
    DT = np.empty((n, rows))
    column = np.empty(n)
    for j in range(rows):
        for i in range(n):
            column[i] = A[j, i]
        if metric == M_INVERSE:
            _forward(L, column)
        elif metric == CONSTANT:
            _solve_inertia(L, column)
            column = _product(S, column, True)  # S^T M^-1 A_j^T
        for i in range(n):
            DT[i, j] = column[i]
    z = np.zeros(n)
    w = np.empty(n)
    if rows and (lexicographic or levels == 1):
        if not _step(DT, r, 0, rows, ends, rcond, w):
            return False
        z[:] = w
    elif rows:  # gauss, from the lowest level up: each its own minimum-norm correction
        for level in range(levels - 1, -1, -1):
            start, stop = ends[level], ends[level + 1]
            if stop == start:
                continue
            rhs = r.copy()
            for j in range(start, stop):
                s = 0.0
                for i in range(n):
                    s += DT[i, j] * z[i]
                rhs[j] -= s
            if not _step(DT, rhs, start, stop, ends, rcond, w):
                return False
            z += w
    correction = _product(L if metric == M_INVERSE else M if metric == M_INVERSE_SQUARED else S, z, False)
    size = 0.0
    for i in range(n):
        u[i] = u1[i] + correction[i]
        qdd[i] = u[i] - h[i]
        size += u[i] * u[i]
    _solve_inertia(L, qdd)
    total = size
    for i in range(n):
        total += qdd[i] * qdd[i]
    if not math.isfinite(total):
        return False
    if effort.size:
        largest = -math.inf
        for i in range(n):
            largest = max(largest, abs(u[i]) - effort[i])
        if largest > FEASIBILITY * (1.0 + math.sqrt(size)):
            return False
    if not _admitted(q[iq], qd[iv], qdd[iv], q_min, q_max, v_max, a_max, dt):
        return False
    off = _product(A, qdd, False) - b
    for level in range(levels):
        s = 0.0
        for j in range(ends[level], ends[level + 1]):
            s += off[j] * off[j]
        residuals[level] = math.sqrt(s)
    return True


@_jit
def _stacked(A: Array, b: Array, A1: Array, b1: Array, A2: Array, b2: Array, ends: npt.NDArray[np.int64], count: int,
             n: int) -> tuple[Array, Array, npt.NDArray[np.int64], bool]:
    """:func:`_direct_tick`'s levels as one block of rows, their right-hand sides and where each level ends (as
    there), and whether they fit (every row of ``n`` entries, one right-hand side a row)."""
    at = np.zeros(count + 1, dtype=np.int64)
    if ends.size:
        at[:] = ends
    else:
        for level in range(count):
            at[level + 1] = at[level] + (A if level == 0 else A1 if level == 1 else A2).shape[0]
    rows, rhs = np.empty((at[count], n)), np.empty(at[count])
    if ends.size:
        if A.shape[1] != n or b.size != A.shape[0] or ends[count] != A.shape[0]:
            return rows, rhs, at, False
        rows[:, :] = A
        rhs[:] = b
        return rows, rhs, at, True
    for level in range(count):
        part, e = (A, b) if level == 0 else (A1, b1) if level == 1 else (A2, b2)
        if part.shape[1] != n or e.size != part.shape[0]:
            return rows, rhs, at, False
        rows[at[level]:at[level + 1], :] = part
        rhs[at[level]:at[level + 1]] = e
    return rows, rhs, at, True


@partial(_jit, signature=_SIGNATURE)
def _direct_tick(M: Array, h: Array, u1: Array, A: Array, b: Array, A1: Array, b1: Array, A2: Array, b2: Array,
                 ends: npt.NDArray[np.int64], metric: int, S: Array, lexicographic: bool, rcond: float, effort: Array,
                 q: Array, qd: Array, dt: float, iq: npt.NDArray[np.int64], iv: npt.NDArray[np.int64], q_min: Array,
                 q_max: Array, v_max: Array, a_max: Array, u: Array, qdd: Array, residuals: Array) -> bool:
    """The entry point: the levels (``ends`` empty: ``(A, b)``, ``(A1, b1)`` and ``(A2, b2)``, as many as
    ``residuals`` has entries; else ``A, b`` are every level's rows, level ``i`` the rows ``ends[i]:ends[i + 1]``)
    stacked (:func:`_stacked`; one level as it is), then :func:`_direct_core`. False where they do not fit (the
    numpy path says what is wrong)."""
    n, count = M.shape[0], residuals.size
    rows, rhs, at = A, b, np.array([0, A.shape[0]], dtype=np.int64)
    if count != 1 or ends.size or A.shape[1] != n or b.size != A.shape[0]:  # (one level as it is, else stacked)
        rows, rhs, at, fit = _stacked(A, b, A1, b1, A2, b2, ends, count, n)
        if not fit:
            return False
    solved: bool = _direct_core(M, h, u1, rows, rhs, at, metric, S, lexicographic, rcond, effort, q, qd, dt, iq, iv,
                                q_min, q_max, v_max, a_max, u, qdd, residuals)
    return solved


def direct_tick(M: Array, h: Array, u1: Array, levels: list[tuple[Array, Array]], metric: int, S: Array,
                lexicographic: bool, rcond: float, effort: Array, q: Array, qd: Array, dt: float,
                limits: tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], Array, Array, Array, Array]
                ) -> tuple[Array, Array, Array] | None:
    """The direct tick (module docstring): ``(u, qdd, residuals)``, or None where it declines. ``levels`` each
    level's ``(A_i, b_i)``, highest priority first (up to :data:`LEVEL_SLOTS` handed over as they are, more stacked
    first); ``metric`` a code of :mod:`wbc.qp.direct` (``M_INVERSE``, ``M_INVERSE_SQUARED``, ``CONSTANT``: then
    ``S`` is the constant factor, ``S S^T = N^-1``); ``effort`` ``tau_max`` [N m] (empty: no torque limits);
    ``limits`` the joint limits' ``(q index, qd index, q_min, q_max, v_max, a_max)`` (empty arrays: none), over a
    tick of ``dt`` [s]."""
    n, count = M.shape[0], len(levels)
    u, qdd, residuals = np.empty(n), np.empty(n), np.empty(count)  # (filled by the kernel: no boxing)
    try:
        if count == 1:  # (the common case without a call of _slots)
            (A, b), = levels
            ok = _direct_tick(M, h, u1, A, b, NO_ROWS, NONE, NO_ROWS, NONE, NO_ENDS, metric, S, lexicographic, rcond,
                              effort, q, qd, dt, *limits, u, qdd, residuals)
        else:
            ok = _direct_tick(M, h, u1, *_slots(levels, n), metric, S, lexicographic, rcond, effort, q, qd, dt,
                              *limits, u, qdd, residuals)
    except TypeError:  # not all float64 arrays (a task's rows of integers, a one-row task's b a number): as numpy
        M, h, u1 = (np.asarray(a, dtype=np.float64) for a in (M, h, u1))  # would take them
        levels = [(np.asarray(A, dtype=np.float64), np.atleast_1d(np.asarray(b, dtype=np.float64)))
                  for A, b in levels]
        ok = _direct_tick(M, h, u1, *_slots(levels, n), metric, S, lexicographic, rcond, effort, q, qd, dt, *limits,
                          u, qdd, residuals)
    return (u, qdd, residuals) if ok else None


def _slots(levels: list[tuple[Array, Array]], n: int) -> tuple[npt.NDArray[Any], ...]:
    """The kernel's ``A, b, A1, b1, A2, b2, ends`` of ``levels`` (:func:`_direct_tick`)."""
    count = len(levels)
    if 0 < count <= LEVEL_SLOTS:
        slots = [*levels, *[(NO_ROWS, NONE)] * (LEVEL_SLOTS - count)]
        (A, b), (A1, b1), (A2, b2) = slots
        return A, b, A1, b1, A2, b2, NO_ENDS
    ends = np.zeros(count + 1, dtype=np.int64)
    if not count:
        return np.zeros((0, n)), NONE, NO_ROWS, NONE, NO_ROWS, NONE, ends
    ends[1:] = np.cumsum([A.shape[0] for A, _ in levels])
    return (np.concatenate([A for A, _ in levels]), np.concatenate([b for _, b in levels]), NO_ROWS, NONE, NO_ROWS,
            NONE, ends)


def _lapack(name: str, arguments: int, library: str = "lapack") -> Any:
    """LAPACK's ``name`` (or BLAS's, ``library="blas"``) from scipy's Cython exports (the routine scipy's own
    wrappers call), as a function a kernel calls by a symbol of ours: numba caches code that calls a symbol, not
    code that holds a pointer."""
    symbol = f"wbc_scipy_{name}"
    llvmlite.binding.add_symbol(symbol, get_cython_function_address(f"scipy.linalg.cython_{library}", name))
    return types.ExternalFunction(symbol, types.void(*([types.voidptr] * arguments)))


_dgeqp3 = _lapack("dgeqp3", 9)  # m n a lda jpvt tau work lwork info
_dtrtrs = _lapack("dtrtrs", 10)  # uplo trans diag n nrhs a lda b ldb info
_dgels = _lapack("dgels", 11)  # trans m n nrhs a lda b ldb work lwork info
_dormqr = _lapack("dormqr", 13)  # side trans m n k a lda tau c ldc work lwork info

_I32 = types.Array(types.int32, 1, "C")
_C2 = types.Array(types.float64, 2, "C")
_BASIS = types.Array(types.float64, 2, "A")  # (made in Fortran order; one column is C order too)


@_jit
def _apply_q(qr: Array, tau: Array, c: Array, columns: int, work: Array, ints: npt.NDArray[np.int32],
             chars: npt.NDArray[np.uint8]) -> None:
    """``c <- Q c`` (``dormqr("L", "N")``, ``c`` Fortran ``(d, columns)``), ``Q`` the reflectors of ``qr``
    (C ``(k, d)``: Fortran ``(d, k)``, its first ``tau.size`` columns read), with scipy's default ``lwork = 64 d``."""
    d = qr.shape[1]
    ints[0], ints[1], ints[2], ints[3], ints[4] = d, columns, tau.size, max(1, 64 * d), 0
    _dormqr(chars[0:].ctypes.data, chars[1:].ctypes.data, ints[0:].ctypes.data, ints[1:].ctypes.data,
            ints[2:].ctypes.data, qr.ctypes.data, ints[0:].ctypes.data, tau.ctypes.data, c.ctypes.data,
            ints[0:].ctypes.data, work.ctypes.data, ints[3:].ctypes.data, ints[4:].ctypes.data)


@_jit
def _pivoted_qr(A: Array, scale: float, qr: Array, jpvt: npt.NDArray[np.int32], tau: Array, work: Array,
                ints: npt.NDArray[np.int32]) -> int:
    """:func:`wbc.qp.nullspace._pivoted_qr`: ``A^T P = Q R`` into ``qr`` (C ``(k, d)``: ``A^T`` in Fortran's
    order), ``jpvt`` and ``tau`` (``dgeqp3`` with scipy's default ``lwork``); the rank, the pivots above
    ``PINV_RCOND * scale``."""
    k, d = A.shape
    for i in range(k):
        for j in range(d):
            qr[i, j] = A[i, j]
    jpvt[:] = 0
    ints[0], ints[1], ints[2] = d, k, 3 * (k + 1)
    _dgeqp3(ints[0:].ctypes.data, ints[1:].ctypes.data, qr.ctypes.data, ints[0:].ctypes.data, jpvt.ctypes.data,
            tau.ctypes.data, work.ctypes.data, ints[2:].ctypes.data, ints[3:].ctypes.data)
    rank = 0
    if scale > 0:
        threshold = PINV_RCOND * scale
        for j in range(min(d, k)):
            if abs(qr[j, j]) > threshold:
                rank += 1
    return rank


@partial(_jit, signature=types.int64(_F2, types.float64, _C2, _I32, _OUT))
def _factor(A: Array, scale: float, qr: Array, jpvt: npt.NDArray[np.int32], tau: Array) -> int:
    k = A.shape[0]
    rank: int = _pivoted_qr(A, scale, qr, jpvt, tau, np.empty(3 * (k + 1)), np.zeros(8, dtype=np.int32))
    return rank


@partial(_jit, signature=types.int64(_F2, _F1, types.float64, _C2, _I32, _OUT, _OUT))
def _min_norm(A: Array, b: Array, scale: float, qr: Array, jpvt: npt.NDArray[np.int32], tau: Array,
              w: Array) -> int:
    k, d = A.shape
    ints = np.zeros(8, dtype=np.int32)
    chars = np.array([ord("L"), ord("N")], dtype=np.uint8)
    work = np.empty(max(64 * d, 3 * (k + 1), 2 * k))
    rank: int = _pivoted_qr(A, scale, qr, jpvt, tau, work, ints)
    bp = np.empty(k)
    for i in range(k):
        bp[i] = b[jpvt[i] - 1]
    w[:] = 0.0
    if rank == k:  # R^T y = P^T b: the lower triangle of qr[:k, :k]^T in Fortran's order is R^T
        T = np.empty((k, k))
        for i in range(k):
            for j in range(k):
                T[j, i] = qr[i, j]
        ints[0], ints[1], ints[2] = k, 1, 0
        _dtrtrs(chars[0:].ctypes.data, chars[1:].ctypes.data, chars[1:].ctypes.data, ints[0:].ctypes.data,
                ints[1:].ctypes.data, T.ctypes.data, ints[0:].ctypes.data, bp.ctypes.data, ints[0:].ctypes.data,
                ints[2:].ctypes.data)
        for i in range(k):
            w[i] = bp[i]
    elif rank:  # the least squares of R[:rank, :]^T (k, rank), lower trapezoidal, with scipy's default lwork
        G = np.zeros((rank, k))  # Fortran (k, rank)
        for j in range(rank):
            for i in range(j, k):
                G[j, i] = qr[i, j]
        ints[0], ints[1], ints[2], ints[3], ints[4] = k, rank, 1, 2 * rank, 0
        _dgels(chars[1:].ctypes.data, ints[0:].ctypes.data, ints[1:].ctypes.data, ints[2:].ctypes.data,
               G.ctypes.data, ints[0:].ctypes.data, bp.ctypes.data, ints[0:].ctypes.data, work.ctypes.data,
               ints[3:].ctypes.data, ints[4:].ctypes.data)
        for i in range(rank):
            w[i] = bp[i]
    _apply_q(qr, tau, w, 1, work, ints, chars)
    return rank


@partial(_jit, signature=types.void(_C2, _OUT, types.int64, _BASIS))
def _null_basis(qr: Array, tau: Array, rank: int, basis: Array) -> None:
    d = qr.shape[1]
    basis[:, :] = 0.0
    for j in range(d - rank):
        basis[rank + j, j] = 1.0
    ints = np.zeros(8, dtype=np.int32)
    chars = np.array([ord("L"), ord("N")], dtype=np.uint8)
    _apply_q(qr, tau, basis, d - rank, np.empty(max(1, 64 * d)), ints, chars)


def _null_space_of(qr: Array, tau: Array, rank: int) -> Array:
    """The last ``d - rank`` columns of ``Q`` (``qr`` C ``(k, d)``), in Fortran order as the numpy path's."""
    d = qr.shape[1]
    basis = np.empty((d, d - rank), order="F")
    if d > rank:
        _null_basis(qr, tau, rank, basis)
    return basis


def min_norm(A: Array, b: Array, scale: float, null: bool) -> tuple[Array, int, Array | None]:
    """:func:`wbc.qp.nullspace.numpy_min_norm` (``k >= 2`` rows in ``d >= 2`` unknowns) bit for bit: the same LAPACK
    routines (scipy's, with its default workspaces) on the same arrays, and the glue around them in one call
    (0.45-0.74x the numpy path's time, interleaved, on the Talos work's shapes)."""
    k, d = A.shape
    qr, jpvt, tau, w = np.empty((k, d)), np.empty(k, dtype=np.int32), np.empty(min(k, d)), np.empty(d)
    rank = _min_norm(A, b, scale, qr, jpvt, tau, w)
    return w, rank, _null_space_of(qr, tau, rank) if null else None


@partial(_jit, signature=types.boolean(_F2, _F1, types.float64, _OUT))
def _clear_multipliers(A: Array, b: Array, threshold: float, mu: Array) -> bool:
    k, h = A.shape
    qr = np.empty((h, k))  # Fortran (k, h): A
    for i in range(k):
        for j in range(h):
            qr[j, i] = A[i, j]
    jpvt = np.zeros(h, dtype=np.int32)
    tau = np.empty(h)
    work = np.empty(max(64, 3 * (h + 1)))
    ints = np.zeros(8, dtype=np.int32)
    chars = np.array([ord("L"), ord("T"), ord("U"), ord("N")], dtype=np.uint8)
    ints[0], ints[1], ints[2] = k, h, 3 * (h + 1)  # scipy's default lwork
    _dgeqp3(ints[0:].ctypes.data, ints[1:].ctypes.data, qr.ctypes.data, ints[0:].ctypes.data, jpvt.ctypes.data,
            tau.ctypes.data, work.ctypes.data, ints[2:].ctypes.data, ints[3:].ctypes.data)
    if ints[3] != 0:
        return False
    for j in range(h):
        if not abs(qr[j, j]) > threshold:  # (a NaN pivot too)
            return False
    y = np.empty(k)
    for i in range(k):
        y[i] = b[i]
    ints[2], ints[4], ints[5] = 1, 64, 0  # y <- Q^T y, the lwork the numpy path passes
    _dormqr(chars[0:].ctypes.data, chars[1:].ctypes.data, ints[0:].ctypes.data, ints[2:].ctypes.data,
            ints[1:].ctypes.data, qr.ctypes.data, ints[0:].ctypes.data, tau.ctypes.data, y.ctypes.data,
            ints[0:].ctypes.data, work.ctypes.data, ints[4:].ctypes.data, ints[5:].ctypes.data)
    R = np.empty((h, h))  # Fortran (h, h): qr's first h rows and columns
    for j in range(h):
        for i in range(h):
            R[j, i] = qr[j, i]
    ints[6] = 0  # R w = (Q^T b)_1
    _dtrtrs(chars[2:].ctypes.data, chars[3:].ctypes.data, chars[3:].ctypes.data, ints[1:].ctypes.data,
            ints[2:].ctypes.data, R.ctypes.data, ints[1:].ctypes.data, y.ctypes.data, ints[1:].ctypes.data,
            ints[6:].ctypes.data)
    for i in range(h):
        mu[jpvt[i] - 1] = y[i]
    return True


def clear_multipliers(A: Array, b: Array, threshold: float) -> Array | None:
    """:func:`wbc.qp.active_set.numpy_clear_multipliers` bit for bit (its calls, as :func:`min_norm`'s): ``mu =
    P R^-1 Q^T b`` of ``A P = Q R`` where every pivot is above ``threshold``, else None."""
    mu = np.empty(A.shape[1])
    return mu if _clear_multipliers(A, b, threshold, mu) else None


UNCLEAR = -2
""":func:`pulled_row`'s answer where a pivot of the multipliers' QR is not clear (:func:`clear_multipliers` None)"""


@_jit
def pulling_row(mu: Array, parts: Array, sides: Array, settled: npt.NDArray[np.bool_], g_norm: float,
                dual_tolerance: float) -> int:
    """:func:`wbc.qp.active_set.numpy_pulled_row` of the multipliers ``mu`` (scaled here in place by ``parts``):
    the held row that pulls hardest, -1 where none pulls (products and comparisons one by one: the same row)."""
    largest = 0.0
    for i in range(mu.size):
        mu[i] *= parts[i]
        size = abs(mu[i])
        if size != size:  # NaN: so is the tolerance, and nothing pulls past it
            return -1
        largest = max(largest, size)
    tol = dual_tolerance * (1.0 + g_norm + largest)
    row, best = 0, -np.inf
    for i in range(mu.size):
        pull = -np.inf if settled[i] else (-mu[i] if sides[i] > 0 else mu[i])
        if pull > best:  # (the first of equal pulls, as argmax)
            row, best = i, pull
    return row if best > tol else -1


@partial(_jit, signature=types.int64(_F2, _F1, _F1, _F1, types.Array(types.boolean, 1, "A", readonly=True),
                                     types.float64, types.float64, types.float64))
def pulled_row(A: Array, b: Array, parts: Array, sides: Array, settled: npt.NDArray[np.bool_], g_norm: float,
               threshold: float, dual_tolerance: float) -> int:
    """:func:`wbc.qp.active_set.numpy_pulled_row` on :func:`clear_multipliers`' ``mu``, in one call: the held row
    that pulls hardest, -1 where none pulls, or :data:`UNCLEAR` (then the caller's min_norm gives ``mu``). The same
    floats (the multipliers bit for bit, then products and comparisons one by one), so the same row."""
    mu = np.empty(A.shape[1])
    if not _clear_multipliers(A, b, threshold, mu):
        return UNCLEAR
    row: int = pulling_row(mu, parts, sides, settled, g_norm, dual_tolerance)
    return row


def null_space(A: Array, scale: float) -> Array:
    """:func:`wbc.qp.nullspace.numpy_null_space` (``k >= 2`` rows in ``d >= 2`` unknowns) bit for bit, as
    :func:`min_norm`."""
    k, d = A.shape
    qr, jpvt, tau = np.empty((k, d)), np.empty(k, dtype=np.int32), np.empty(min(k, d))
    return _null_space_of(qr, tau, _factor(A, scale, qr, jpvt, tau))


@partial(_jit, signature=types.void(_F1, _F1, _F1, _F1, _F1, _F1, _F1, _F1, _OUT))
def attractor(xdd_d: Array, xd_d: Array, xd: Array, x_d: Array, x: Array, drift: Array, kp: Array, kd: Array,
              b: Array) -> None:
    """:meth:`wbc.tasks.base.Task.attractor`'s ``b = xdd_d + Kd (xd_d - xd) + Kp (x_d - x) - drift`` of vectors of
    one size (the gains one per row; ``x`` empty: the error ``x_d`` as it is), written into ``b``, entry by entry in
    numpy's order of its operations: the same floats where they are finite (a NaN's sign bit may differ, and
    nothing warns of an overflow: the tick's checks of its answer report it), in one call for numpy's eight.
    Raises ValueError where the sizes differ (numpy's broadcasting then decides)."""
    n = xdd_d.size
    if (xd_d.size != n or xd.size != n or x_d.size != n or drift.size != n or kp.size != n or kd.size != n
            or b.size != n or (x.size != n and x.size != 0)):
        raise ValueError("the attractor's vectors differ in size")
    if x.size == 0:
        for i in range(n):
            b[i] = xdd_d[i] + kd[i] * (xd_d[i] - xd[i]) + kp[i] * x_d[i] - drift[i]
    else:
        for i in range(n):
            b[i] = xdd_d[i] + kd[i] * (xd_d[i] - xd[i]) + kp[i] * (x_d[i] - x[i]) - drift[i]


def _warm_up() -> None:
    """One call on a one-joint problem, when the module is imported: numba's first call sets up what the later ones
    reuse (0.3 ms), so that a controller's first tick does not pay it."""
    one, zero, none, index = np.ones((1, 1)), np.zeros(1), np.zeros(0), np.zeros(0, dtype=np.int64)
    direct_tick(one, zero, zero, [(one, zero)], M_INVERSE, one, False, DIRECT_RCOND, none, zero, zero, 1e-3,
                (index, index, none, none, none, none))


_warm_up()
