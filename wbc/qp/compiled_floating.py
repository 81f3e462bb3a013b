"""A floating-base tick's numpy steps compiled by numba, each in one call and with the same floats: the state's checks
and copies and the dynamics' (:func:`checked_state`, :func:`copied_dynamics`: :meth:`wbc.robot.Robot.terms`, any
robot's), the rest posture's command (:func:`rest_command`), a level's rows padded (:func:`pad_rows`,
:func:`wbc.floating.padded_level`), the assembly (:func:`assemble`, :func:`wbc.floating.numpy_assembly`) and the
inequality rows (:func:`inequality`), the hard rows' reduction (:func:`reduce_hard`, :class:`wbc.qp.nullspace.Reducer`)
and its minimiser (:func:`on_hard_set`), the held start's solve of the levels with its test of the bounds
(:func:`held_solve`, ``wbc.cascade._Run._held_start``) and the proof of the exact start (``wbc.qp.active_set._pulling``:
:func:`pulling` from the first stage), the two together in :func:`held_start`, and with a cascade step's work in ``z``
before it in :func:`held_step`; a step without a held start (:func:`free_step`), its rows in ``z`` (:func:`_level_in_z`)
and the held start of one level from its own factorisation (:func:`level_start`, :mod:`wbc.qp.level_start`); and the
active-set steps' ratio test (:func:`ratio`), answer with the working set held (:func:`held_answer`), reading of the
stages where a row pulls, from any stage (:func:`pulling`), rows at their bounds (:func:`at_bounds`), independent held
rows (:func:`independent`) and the frozen stages' rows (:func:`complement`), and the steps themselves, several in one
call (:func:`steps`, ``wbc.qp.active_set.polish``'s loop: each of them where the numpy path or Python's reading of a
degenerate vertex is not needed).

The assembly is some thirty numpy operations on a Talos tick's small arrays (``T`` is 32 x 50): the static share
``f_0`` (a Cholesky solve of ``B B^T``), the torque map ``T``, the hard rows ``E x = e``, the cost ``T^T N T`` with
its regularisation and the linear term ``(N T)^T (tau_1 - t_0)``; the reduction a pivoted QR of the hard rows, the
metric on their null space and its Cholesky factor; the held start a minimum-norm solve of each level in the null
space of the held rows and the levels above it; the proof, at every stage, the gradient, the held rows'
multipliers in the null space of the stages above and the test of their pull. Here they are loops, LAPACK and BLAS
calls in one compiled call; each product calls numpy's own BLAS as numpy's matmul would (:mod:`wbc.qp.numpy_blas`),
each factorisation scipy's LAPACK as its wrapper does (as :mod:`wbc.qp.compiled`'s kernels, whose
:func:`~wbc.qp.compiled.min_norm` steps they reuse), and each row norm is numpy's einsum's sum, emulated lane by
lane (:func:`_square_sum`, checked against this numpy's einsum at import: :data:`EINSUM_ROWS`), so the floats are
the numpy path's, bit for bit. Each kernel answers a status where the numpy path must go on (an operand numpy would
copy, a shape left to it, a row that pulls). Imported by :func:`wbc.qp.kernels.floating_kernels` where numba runs
and numpy's BLAS is found; else the numpy path runs.
"""
from __future__ import annotations

import math
from functools import partial

import numpy as np
import numpy.typing as npt
from numba import types

from wbc.qp.compiled import (
    _C2,
    _F1,
    _F2,
    _I1,
    _OUT,
    UNCLEAR,
    _factor,
    _jit,
    _joint_bounds,
    _lapack,
    _larger,
    _min_norm,
    _null_basis,
    announce_compile,
    pulled_row,
    pulling_row,
)
from wbc.qp.numpy_blas import dot, matmul, matvec
from wbc.tolerances import (
    DUAL_TOLERANCE,
    FEASIBILITY,
    INF,
    LEVEL_MET,
    PINV_RCOND,
    REGULARIZATION,
    STATIC_SHARE_RESIDUAL,
)

Array = npt.NDArray[np.float64]

announce_compile("compiled_floating", "a floating base's kernels")

SOLVED, LEAST_SQUARES, NOT_BLASABLE = 0, 1, 2
""":func:`assemble`'s answers: done; the static share needs the least-squares share (the support cannot carry the
base's wrench exactly: the caller gives ``f_0`` and calls again); ``N`` is a layout numpy copies (the numpy path)"""

_dposv = _lapack("dposv", 8)  # uplo n nrhs a lda b ldb info
_dpotrf = _lapack("dpotrf", 5)  # uplo n a lda info
_dtrsm = _lapack("dtrsm", 11, "blas")  # side uplo transa diag m n alpha a lda b ldb


@_jit
def _static_share(Jc: Array, h: Array, weights: Array, k: int, f0: Array) -> bool:
    """:func:`wbc.floating.static_share`'s exact branch into ``f0``: ``B = J_{c,b}^T D^1/2`` (in Fortran order, as
    numpy's product makes it), ``(B B^T) y = h_b`` by ``dposv`` (upper), ``f = B^T y``; False where the Cholesky
    fails or the residual ``B f - h_b`` is not small (the least-squares share is then the caller's)."""
    nf = Jc.shape[0]
    root = np.sqrt(weights)
    Bt = np.empty((nf, k))  # B^T in C order: B in Fortran order
    for j in range(nf):
        for i in range(k):
            Bt[j, i] = Jc[j, i] * root[j]
    B = Bt.T
    G = np.empty((k, k))
    matmul(B, B.T, G)  # (symmetric: its Fortran copy, which scipy's wrapper passes, is itself)
    y = np.empty(k)
    y[:] = h[:k]
    ints = np.zeros(4, dtype=np.int32)
    ints[0], ints[1] = k, 1
    upper = np.array([ord("U")], dtype=np.uint8)
    _dposv(upper.ctypes.data, ints[0:].ctypes.data, ints[1:].ctypes.data, G.ctypes.data, ints[0:].ctypes.data,
           y.ctypes.data, ints[0:].ctypes.data, ints[2:].ctypes.data)
    if ints[2] != 0:
        return False
    f = np.empty(nf)
    matvec(Bt, y, f)
    r = np.empty(k)
    matvec(B, f, r)
    for i in range(k):
        r[i] -= h[i]
    if not dot(r, r) <= STATIC_SHARE_RESIDUAL * (1.0 + dot(h[:k], h[:k])):
        return False
    for j in range(nf):
        f0[j] = root[j] * f[j]
    return True


@_jit
def _is_diagonal(N: Array) -> bool:
    """Whether the square ``N`` is zero off its diagonal: ``N @ T`` is then each row of ``T`` scaled, ``N_ii T_ij``,
    with matmul's floats where ``+ 0.0`` is added (its sums start at ``+0.0``: a product ``-0.0`` becomes ``+0.0``)."""
    m = N.shape[0]
    for i in range(m):
        for j in range(m):
            if i != j and N[i, j] != 0.0:
                return False
    return True


@partial(_jit, signature=types.int64(_F2, _F1, _F2, _F1, _F2, _F1, _F1, types.int64, types.boolean, types.boolean,
                                     _OUT, _C2, _OUT, _C2, _OUT, _C2, _OUT))
def assemble(M: Array, h: Array, Jc: Array, drift: Array, N: Array, tau1: Array, weights: Array, nu: int,
             carry_weight: bool, known: bool, f0: Array, T: Array, t0: Array, E: Array, e: Array, cost: Array,
             linear: Array) -> int:
    """:func:`wbc.floating.numpy_assembly` into ``f0, T, t0, E, e, cost, linear`` (``known``: ``f0`` is given);
    :data:`SOLVED`, or :data:`LEAST_SQUARES` / :data:`NOT_BLASABLE` where the caller must go on."""
    nv = M.shape[0]
    nf = Jc.shape[0]
    k, n = nv - nu, nv + nf
    if nf and not known and not _static_share(Jc, h, weights, k, f0):
        return LEAST_SQUARES
    for i in range(nu):
        for j in range(nv):
            T[i, j] = M[k + i, j]
        for j in range(nf):
            T[i, nv + j] = -Jc[j, k + i]
        t0[i] = h[k + i]
    NT = np.empty((nu, n))
    if _is_diagonal(N):  # (a diagonal metric, ``torque``, ``I``: matmul's floats, each row scaled; + 0.0 as its sums)
        for i in range(nu):
            for j in range(n):
                NT[i, j] = N[i, i] * T[i, j] + 0.0
    elif not matmul(N, T, NT):
        return NOT_BLASABLE
    reference = np.empty(nu)
    if carry_weight and nf:
        matvec(T[:, nv:], f0, reference)
        for i in range(nu):
            reference[i] += tau1[i]
    else:
        reference[:] = tau1
    E[:, :] = 0.0
    for i in range(k):
        for j in range(nv):
            E[i, j] = M[i, j]
        for j in range(nf):
            E[i, nv + j] = -Jc[j, i]
        e[i] = -h[i]
    for i in range(nf):
        for j in range(nv):
            E[k + i, j] = Jc[i, j]
        e[k + i] = -drift[i]
    matmul(T.T, NT, cost)
    largest = cost[0, 0]  # np.maximum.reduce, its choice at each step
    for i in range(1, n):
        largest = _larger(largest, cost[i, i])
    eps = REGULARIZATION * largest
    for i in range(n):
        cost[i, i] += eps
    for i in range(nu):
        reference[i] -= t0[i]
    matvec(NT.T, reference, linear)
    for j in range(nf):
        linear[nv + j] += eps * f0[j]
    return SOLVED


STATE_OK, STATE_NOT_FINITE, STATE_QUATERNION, STATE_SIZE = 0, 1, 2, 3
""":func:`checked_state`'s answers: the state is checked and copied; an entry is not finite; the base quaternion's
norm is not one; a vector's size is not the state's (the caller's :meth:`~wbc.robot.Robot.check_q` then says what
is wrong)"""


@partial(_jit, signature=types.int64(_F1, _F1, types.int64, types.float64, _OUT, _OUT))
def checked_state(q: Array, qd: Array, quaternion: int, tolerance: float, q_own: Array, qd_own: Array) -> int:
    """:meth:`wbc.robot.Robot.check_q` (``own``) and ``check_v`` of one state, bit for bit, into ``q_own`` and
    ``qd_own``: every entry finite, and on a floating base (``quaternion`` the index of its ``(x, y, z, w)``, -1
    on a fixed base) the quaternion's norm ``sqrt(q . q)`` (numpy's ``ddot``) within ``tolerance`` of one, and the
    quaternion divided by it where it is not one. :data:`STATE_OK`, or the first check that fails (nothing is
    then to be read from ``q_own``); a ``q`` or ``qd`` of another size than ``q_own``'s, ``qd_own``'s:
    :data:`STATE_SIZE` (one that is not a float vector: numba's TypeError)."""
    if q.size != q_own.size or qd.size != qd_own.size:
        return STATE_SIZE
    for i in range(q.size):
        if not np.isfinite(q[i]):
            return STATE_NOT_FINITE
    for i in range(qd.size):
        if not np.isfinite(qd[i]):
            return STATE_NOT_FINITE
    q_own[:] = q
    qd_own[:] = qd
    if quaternion >= 0:
        part = q[quaternion:quaternion + 4]
        norm = np.sqrt(dot(part, part))
        if not abs(norm - 1.0) <= tolerance:
            return STATE_QUATERNION
        if norm != 1.0:
            for i in range(quaternion, quaternion + 4):
                q_own[i] = q[i] / norm
    return STATE_OK


@partial(_jit, signature=types.boolean(_F2, _F1, _F1, _F1, types.Array(types.float64, 2, "A"), _OUT, _OUT))
def copied_dynamics(M: Array, h: Array, g: Array, ones: Array, M_own: Array, h_own: Array, g_own: Array) -> bool:
    """The tick's own copies of pinocchio's ``M``, ``C + G`` and ``G`` (``M_own`` laid out as ``M``), and
    :meth:`wbc.robot.Robot.terms`' test of them: whether ``h . h + 1^T (M 1)`` is finite (a NaN, an infinity or an
    overflow makes it not; the numpy path sums ``h . h`` in scipy's BLAS, which may round it otherwise, so the two
    may differ only at the edge of overflow)."""
    n = h.size
    for j in range(n):
        for i in range(n):
            M_own[i, j] = M[i, j]
        h_own[j] = h[j]
        g_own[j] = g[j]
    column = np.empty(n)
    matvec(M_own, ones, column)
    return bool(np.isfinite(dot(h_own, h_own) + dot(ones, column)))


@partial(_jit, signature=types.void(_F2, _F1, _F1, _F1, types.float64, types.float64, types.int64, _OUT))
def rest_command(M: Array, target: Array, q: Array, qd: Array, kp: float, kd: float, k: int, u0: Array) -> None:
    """:class:`wbc.tasks.joint.RestPosture`'s ``u0 = M (kp (target - q) - kd qd)`` into ``u0`` (``q`` empty: the
    error ``target`` as it is, pinocchio's ``difference`` made by the caller), the first ``k`` accelerations zero
    (a floating base's), bit for bit numpy's (its product as ``ndarray.dot``'s)."""
    n = qd.size
    acc = np.empty(n)
    for i in range(n):
        error = target[i] if q.size == 0 else target[i] - q[i]
        acc[i] = kp * error - kd * qd[i]
    for i in range(k):
        acc[i] = 0.0
    matvec(M, acc, u0)


@partial(_jit, signature=types.void(_C2, _OUT, types.int64, types.int64, _F2, _F1, types.float64))
def pad_rows(E: Array, e: Array, start: int, nv: int, A: Array, b: Array, scale: float) -> None:
    """One task's rows of :func:`wbc.floating.padded_level` into ``E[start:start + k, :nv]`` and ``e[start:start + k]``
    (the other columns of ``E`` left as they are), bit for bit: ``A`` and ``b`` as they are where ``scale`` is 1,
    else each entry times ``scale``. Raises ValueError where ``A`` is not ``(k, nv)``, ``b`` not ``(k,)`` or the rows
    do not fit (numpy's assignment then says what is wrong)."""
    k = A.shape[0]
    if A.shape[1] != nv or b.size != k or start < 0 or start + k > E.shape[0] or nv > E.shape[1] \
            or start + k > e.size:
        raise ValueError("a task's rows do not fit its level")
    for i in range(k):
        if scale == 1.0:
            for j in range(nv):
                E[start + i, j] = A[i, j]
            e[start + i] = b[i]
        else:
            for j in range(nv):
                E[start + i, j] = A[i, j] * scale
            e[start + i] = b[i] * scale


@partial(_jit, signature=types.void(_F2, _F1, _F1, _F2, _F1, types.int64, _F1, types.int64, _F1, _F1, types.float64,
                                     _I1, _I1, _F1, _F1, _F1, _F1, _C2, _OUT, _OUT))
def inequality(rows: Array, lows: Array, highs: Array, T: Array, t0: Array, torque: int, effort: Array, joints: int,
               q: Array, qd: Array, dt: float, iq: npt.NDArray[np.int64], iv: npt.NDArray[np.int64], q_min: Array,
               q_max: Array, v_max: Array, a_max: Array, C: Array, lo: Array, hi: Array) -> None:
    """:func:`wbc.floating.floating_hierarchy`'s inequality ``lo <= C x <= hi`` into ``C, lo, hi``, bit for bit: the
    support's rows and bounds, then from row ``torque`` the torque rows ``-tau_max - t_0 <= T x <= tau_max - t_0``
    (``effort`` ``tau_max``) and from row ``joints`` the joint limits' bounds on ``qdd`` at ``(q, qd)`` over ``dt``
    (:meth:`wbc.joint_limits.JointLimits.bounds` of the limits' ``iq ... a_max``); a negative row: none."""
    C[:, :] = rows
    lo[:] = lows
    hi[:] = highs
    if torque >= 0:
        nu, n = T.shape
        for i in range(nu):
            for j in range(n):
                C[torque + i, j] = T[i, j]
            lo[torque + i] = -effort[i] - t0[i]
            hi[torque + i] = effort[i] - t0[i]
    if joints >= 0:
        _joint_bounds(q, qd, dt, iq, iv, q_min, q_max, v_max, a_max, lo, hi, joints)


INCONSISTENT, NOT_DEFINITE = 3, 4
""":func:`reduce_hard`'s answers besides :data:`SOLVED` and :data:`NOT_BLASABLE`: the hard rows cannot all be met;
the metric is not positive definite on their solutions"""

_F2_OUT = types.Array(types.float64, 2, "F")
_REDUCTION = types.Tuple((types.int64, types.float64, types.Array(types.float64, 1, "C"), _F2_OUT, _F2_OUT, _C2,
                          _OUT))


@_jit
def _largest_abs(x: Array) -> float:
    """``np.maximum.reduce(np.abs(x), initial=0.0)``, its choice at each step (a NaN wins)."""
    largest = 0.0
    for i in range(x.size):
        largest = _larger(largest, abs(x[i]))
    return largest


@partial(_jit, signature=types.float64(_F1))
def largest_abs(x: Array) -> float:
    """:func:`_largest_abs` of a vector, from Python (the cascade's test of its answer's size)."""
    return _largest_abs(x)  # type: ignore[no-any-return]


_dpotrs = _lapack("dpotrs", 8)  # uplo n nrhs a lda b ldb info
_dgeqrf = _lapack("dgeqrf", 8)  # m n a lda tau work lwork info
_dorgqr = _lapack("dorgqr", 9)  # m n k a lda tau work lwork info


@_jit
def _on_hard_set(W: Array, x_p: Array, Z: Array, L: Array, v: Array, linear: bool, x0: Array) -> None:
    n, r = Z.shape
    pull = np.empty(n)
    if linear:
        matvec(W, x_p, pull)
        for i in range(n):
            pull[i] = v[i] - pull[i]
    else:
        offset = np.empty(n)
        for i in range(n):
            offset[i] = v[i] - x_p[i]
        matvec(W, offset, pull)
    y = np.empty(r)
    matvec(Z.T, pull, y)
    if r:
        ints = np.zeros(4, dtype=np.int32)
        ints[0], ints[1], ints[2] = r, 1, r
        chars = np.array([ord("L")], dtype=np.uint8)
        _dpotrs(chars.ctypes.data, ints[0:].ctypes.data, ints[1:].ctypes.data, L.ctypes.data, ints[2:].ctypes.data,
                y.ctypes.data, ints[2:].ctypes.data, ints[3:].ctypes.data)
    matvec(Z, y, x0)
    for i in range(n):
        x0[i] += x_p[i]


@partial(_jit, signature=types.void(_F2, _F1, _F2, _F2, _F1, types.boolean, _OUT))
def on_hard_set(W: Array, x_p: Array, Z: Array, L: Array, v: Array, linear: bool, x0: Array) -> None:
    """:class:`wbc.qp.nullspace.Reducer`'s ``x0 = x_p + Z y1``, ``y1 = (L L^T)^-1 Z^T pull`` (``dpotrs``, as
    scipy's wrapper calls it on ``L`` as it lies, Fortran), into ``x0``, bit for bit: ``pull = v - W x_p`` where
    ``linear`` (``v`` the cost's linear term: :meth:`~wbc.qp.nullspace.Reducer.minimising`), else
    ``W (v - x_p)`` (``v`` the reference: :meth:`~wbc.qp.nullspace.Reducer.around`)."""
    _on_hard_set(W, x_p, Z, L, v, linear, x0)


UNSUPPORTED = 5
""":func:`held_solve`'s answer for shapes it leaves to the numpy path (a level of fewer than two rows, one unknown
left, no level and no row held)"""

_I8 = types.Array(types.int8, 1, "C")
_I64 = types.Array(types.int64, 1, "C")
_HELD = types.Tuple((types.int64, types.int64, types.Array(types.float64, 1, "C"), _I8))


@_jit
def _one_row(a: Array, b: float, scale: float, w: Array) -> tuple[int, Array]:
    """:func:`wbc.qp.nullspace._one_row` of ``a . w = b`` with its null space: ``w = a (b / |a|^2)`` into ``w``
    (left as it is at rank 0: the caller's zeros), the rank and the basis (a C-ordered view)."""
    d = a.size
    size = np.sqrt(dot(a, a))
    if not size > PINV_RCOND * scale or not scale > 0:
        return 0, np.eye(d)[:, 0:d]
    factor = b / (size * size)
    for j in range(d):
        w[j] = a[j] * factor
    basis = np.empty((d, d - 1))
    u = a / size
    beta = 1.0 / (1.0 + abs(u[0]))
    u[0] += math.copysign(1.0, u[0])
    for i in range(d):
        for j in range(d - 1):
            basis[i, j] = u[i] * (-beta * u[1 + j])
    for i in range(d - 1):  # (+= the identity: its zeros too, which turn a -0.0 into 0.0)
        for j in range(d - 1):
            basis[1 + i, j] += 1.0 if i == j else 0.0
    return 1, basis[:, 0 : d - 1]


@_jit
def _held(C: Array, lo: Array, hi: Array, working: npt.NDArray[np.int8], F: Array, f: Array
          ) -> tuple[Array, Array, Array]:
    """:func:`wbc.qp.active_set.held_rows` of ``working`` with the rows ``F z = f`` stacked under them: ``H``, ``h``
    and the held rows' sides (+1 upper, -1 lower; ``F``'s rows have none)."""
    m, d = C.shape
    k = 0
    for i in range(m):
        if working[i] != 0:
            k += 1
    frozen = F.shape[0]
    H, h, sides = np.empty((k + frozen, d)), np.empty(k + frozen), np.empty(k)
    row = 0
    for i in range(m):
        if working[i] != 0:
            H[row, :] = C[i]
            h[row] = hi[i] if working[i] > 0 else lo[i]
            sides[row] = float(working[i])
            row += 1
    for i in range(frozen):
        H[k + i, :] = F[i]
        h[k + i] = f[i]
    return H, h, sides


@_jit
def _as_divisors(norms: Array) -> None:
    """:func:`wbc.qp.nullspace.divisor_norms` of row norms, in place: a zero row's counts as 1."""
    for i in range(norms.size):
        if norms[i] == 0.0:
            norms[i] = 1.0


@partial(_jit, signature=_HELD(_F2, _F1, _F1, _F2, _F1, _I64, _F1, _F2, _F1, _F1, _F1))
def held_solve(H: Array, h: Array, norms: Array, D: Array, r: Array, ends: npt.NDArray[np.int64], scales: Array,
               C: Array, lo: Array, hi: Array, C_norms: Array) -> tuple[int, int, Array, npt.NDArray[np.int8]]:
    """:func:`wbc.qp.nullspace.solve_equalities`' lexicographic ``z`` for the levels ``D z = r`` (level ``i`` the
    rows ``ends[i]:ends[i + 1]``, ``scales[i]`` their row scale) with the held rows ``H z = h`` (``norms`` their
    :func:`~wbc.qp.nullspace.divisor_norms`; none: the levels alone), then the rows of ``lo <= C z <= hi`` the
    answer passes (:func:`wbc.cascade._passed`, ``C_norms`` the ``|C_i|``), bit for bit. Answers the status
    (:data:`SOLVED`, :data:`INCONSISTENT` held rows, :data:`UNSUPPORTED`), the held rows' rank, ``z`` and the rows
    passed."""
    k, d = H.shape
    z = np.zeros(d)
    passed = np.zeros(C.shape[0], dtype=np.int8)
    levels = ends.size - 1
    if d < 2 or (k == 0 and levels == 0):
        return UNSUPPORTED, 0, z, passed
    for i in range(levels):
        if ends[i + 1] - ends[i] < 2:
            return UNSUPPORTED, 0, z, passed
    rank, start = 0, 0
    if k == 0:  # no row held: the first level's minimum-norm z and null space as numpy's (C order), z zero before
        m = ends[1]
        qr, jpvt, tau = np.empty((m, d)), np.empty(m, dtype=np.int32), np.empty(min(m, d))
        first_rank = _min_norm(D[0:m], r[0:m], scales[0], qr, jpvt, tau, z)
        basis = np.empty((d - first_rank, d)).T
        if levels > 1 and d > first_rank:
            _null_basis(qr, tau, first_rank, basis)
        space = np.empty((d, d - first_rank))
        space[:, :] = basis
        N, start = space[:, 0 : d - first_rank], 1
    else:
        A = np.empty((k, d))
        b = np.empty(k)
        for i in range(k):
            for j in range(d):
                A[i, j] = H[i, j] / norms[i]
            b[i] = h[i] / norms[i]
        if k == 1:
            rank, N = _one_row(A[0], b[0], 1.0, z)
        else:
            qr, jpvt, tau = np.empty((k, d)), np.empty(k, dtype=np.int32), np.empty(min(k, d))
            rank = _min_norm(A, b, 1.0, qr, jpvt, tau, z)
            Nf = np.empty((d - rank, d)).T
            if d > rank:
                _null_basis(qr, tau, rank, Nf)
            N = Nf[:, 0 : d - rank]
        residual = np.empty(k)
        matvec(A, z, residual)
        for i in range(k):
            residual[i] -= b[i]
        if _largest_abs(residual) > FEASIBILITY * (1.0 + _largest_abs(b)):
            return INCONSISTENT, rank, z, passed
    for level in range(start, levels):
        free = N.shape[1]
        if free == 0:  # (nothing left to move: the levels below are skipped, as numpy's)
            break
        if free == 1:
            return UNSUPPORTED, rank, z, passed
        Di, ri = D[ends[level] : ends[level + 1]], r[ends[level] : ends[level + 1]]
        m = Di.shape[0]
        DN = np.empty((m, free))
        if not matmul(Di, N, DN):
            return UNSUPPORTED, rank, z, passed
        rhs = np.empty(m)
        matvec(Di, z, rhs)
        for i in range(m):
            rhs[i] = ri[i] - rhs[i]
        qr2, jpvt2, tau2, w = np.empty((m, free)), np.empty(m, dtype=np.int32), np.empty(min(m, free)), np.empty(free)
        level_rank = _min_norm(DN, rhs, scales[level], qr2, jpvt2, tau2, w)
        step = np.empty(d)
        matvec(N, w, step)
        for j in range(d):
            z[j] += step[j]
        if level < levels - 1:  # the null space of the levels so far, for the next (F order, as min_norm's)
            space = np.empty((free - level_rank, free)).T
            if free > level_rank:
                _null_basis(qr2, tau2, level_rank, space)
            below = np.empty((d, free - level_rank))
            if not matmul(N, space, below):
                return UNSUPPORTED, rank, z, passed
            N = below[:, 0 : free - level_rank]
    cz = np.empty(C.shape[0])
    matvec(C, z, cz)
    size = np.sqrt(dot(z, z))
    for i in range(cz.size):
        tol = C_norms[i] * size
        tol += 1.0
        tol *= FEASIBILITY
        passed[i] = np.int8(cz[i] > hi[i] + tol) - np.int8(cz[i] < lo[i] - tol)
    return SOLVED, rank, z, passed


@_jit
def _square_sum(x: Array) -> float:
    """``np.einsum("ij,ij->i", X, X)`` of one C-ordered row ``x``, bit for bit: numpy's
    ``sum_of_products_contig_contig_outstride0_two`` in its baseline SIMD (two lanes of doubles, four vectors a
    block, each block added last vector first, the rest by pairs; no fused multiply-add), the lanes then added
    and the sum added to the output's 0. :data:`EINSUM_ROWS` says whether this numpy's einsum is that."""
    n = x.size
    lane0, lane1, i = 0.0, 0.0, 0
    while n - i >= 8:
        for block in range(3, -1, -1):
            lane0 = x[i + 2 * block] * x[i + 2 * block] + lane0
            lane1 = x[i + 2 * block + 1] * x[i + 2 * block + 1] + lane1
        i += 8
    while i < n:
        lane0 = x[i] * x[i] + lane0
        lane1 = (x[i + 1] * x[i + 1] if i + 1 < n else 0.0) + lane1
        i += 2
    return 0.0 + (lane0 + lane1)


@_jit
def _row_norms(X: Array, norms: Array) -> None:
    """:func:`wbc.qp.nullspace.row_norms` of the C-ordered ``X`` into ``norms`` (where :data:`EINSUM_ROWS`)."""
    for i in range(X.shape[0]):
        norms[i] = np.sqrt(_square_sum(X[i]))


@partial(_jit, signature=types.void(_F2, _I64, _OUT))
def level_scales(D: Array, ends: npt.NDArray[np.int64], scales: Array) -> None:
    """:func:`wbc.qp.nullspace.row_scale` of each level of ``D`` (the rows ``ends[i]:ends[i + 1]``) into
    ``scales``, bit for bit where :data:`EINSUM_ROWS`: the square root of the largest row sum (0 for a level
    without rows or columns)."""
    for level in range(ends.size - 1):
        largest = 0.0
        if ends[level + 1] > ends[level] and D.shape[1]:
            largest = _square_sum(D[ends[level]])
            for i in range(ends[level] + 1, ends[level + 1]):
                largest = _larger(largest, _square_sum(D[i]))
        scales[level] = np.sqrt(largest)


@partial(_jit, signature=_REDUCTION(_F2, _F1, _F2, types.float64, _F1))
def reduce_hard(E: Array, e: Array, W: Array, scale: float, linear: Array
                ) -> tuple[int, float, Array, Array, Array, Array, Array]:
    """:class:`wbc.qp.nullspace.Reducer`'s hard rows eliminated, bit for bit: ``E x = e`` (at least two rows and two
    unknowns, ``scale`` their :func:`~wbc.qp.nullspace.row_scale`, made here where it is negative: where
    :data:`EINSUM_ROWS`) met by its minimum-norm ``x_p`` and null space ``Z`` (Fortran order, as
    :func:`~wbc.qp.compiled.min_norm`'s), its residual ``max |E x_p - e|`` checked, then ``Z^T W Z = L L^T``
    (``dpotrf``, the upper triangle zeroed, as scipy's wrapper with ``clean``) and ``B = Z L^-T`` (``dtrsm``), and,
    where ``linear`` has ``n`` entries (the cost's linear term; ``W`` C-ordered), the minimiser on the hard set that
    :func:`on_hard_set` makes of it (:meth:`~wbc.qp.nullspace.Reducer.minimising`'s ``x0``; else no entries).
    Answers the status, the residual, ``x_p``, ``Z``, ``L``, ``B`` and that ``x0``."""
    k, n = E.shape
    x0 = np.empty(n if linear.size == n else 0)
    if scale < 0.0:
        scales, ends = np.empty(1), np.zeros(2, dtype=np.int64)
        ends[1] = k
        level_scales(E, ends, scales)
        scale = scales[0]
    qr, jpvt, tau, x_p = np.empty((k, n)), np.empty(k, dtype=np.int32), np.empty(min(k, n)), np.empty(n)
    rank = _min_norm(E, e, scale, qr, jpvt, tau, x_p)
    r = n - rank
    Z = np.empty((r, n)).T
    L = np.empty((r, r)).T
    B = np.empty((n, r))
    if r:
        _null_basis(qr, tau, rank, Z)
    residual = np.empty(k)
    matvec(E, x_p, residual)
    for i in range(k):
        residual[i] -= e[i]
    off = _largest_abs(residual)
    if off > FEASIBILITY * (1.0 + _largest_abs(e)):
        return INCONSISTENT, off, x_p, Z, L, B, x0
    ZW = np.empty((r, n))
    if not matmul(Z.T, W, ZW):
        return NOT_BLASABLE, off, x_p, Z, L, B, x0
    G = np.empty((r, r))
    matmul(ZW, Z, G)
    L[:, :] = G
    ints = np.zeros(4, dtype=np.int32)
    ints[0], ints[3] = r, max(1, r)  # (the leading dimension scipy's wrappers pass)
    chars = np.array([ord("L"), ord("N")], dtype=np.uint8)
    _dpotrf(chars[0:].ctypes.data, ints[0:].ctypes.data, L.ctypes.data, ints[3:].ctypes.data, ints[1:].ctypes.data)
    for j in range(r):  # (clean: the upper triangle zeroed)
        for i in range(j):
            L[i, j] = 0.0
    if ints[1] != 0:
        return NOT_DEFINITE, off, x_p, Z, L, B, x0
    solved = np.empty((r, n)).T  # B L^T = Z (dtrsm on the right, as scipy's wrapper calls it), Fortran
    solved[:, :] = Z
    sides = np.array([ord("R"), ord("L"), ord("T"), ord("N")], dtype=np.uint8)
    sizes, one = np.array([n, r, max(1, r), max(1, n)], dtype=np.int32), np.ones(1)
    _dtrsm(sides[0:].ctypes.data, sides[1:].ctypes.data, sides[2:].ctypes.data, sides[3:].ctypes.data,
           sizes[0:].ctypes.data, sizes[1:].ctypes.data, one.ctypes.data, L.ctypes.data, sizes[2:].ctypes.data,
           solved.ctypes.data, sizes[3:].ctypes.data)
    B[:, :] = solved
    if x0.size:
        _on_hard_set(W, x_p, Z, L, linear, True, x0)
    return SOLVED, off, x_p, Z, L, B, x0


def _einsum_rows() -> bool:
    """Whether :func:`_square_sum` is this numpy's einsum, on random rows of 0 to 40 entries (a numpy built for
    other SIMD sums in another order: then the kernels that take row norms are not used)."""
    from wbc.qp.nullspace import row_norms

    rng = np.random.default_rng(0)
    for n in range(41):
        X = rng.standard_normal((3, n)) * rng.uniform(0.01, 100.0, (3, 1))
        mine = np.empty(3)
        _row_norms(X, mine)
        if mine.tobytes() != row_norms(X).tobytes():
            return False
    return True


EINSUM_ROWS = _einsum_rows()
"""numpy's einsum sums a row as :func:`_square_sum` does (the kernels that take row norms are then used)"""

NO_PULL, DECLINED, PULLS = -1, -2, -3
""":func:`pulling`'s answers: no held row pulls at any stage (the start is optimal); the numpy path decides; a held
row pulls"""


@_jit
def _pull_of_one(mu: float, part: float, side: float, settled: bool, g_norm: float) -> int:
    """:func:`wbc.qp.active_set._one_pulled_row`: 0 where the one held row pulls, else -1."""
    mu *= part
    pull = -math.inf if settled else (-mu if side > 0 else mu)
    tol = DUAL_TOLERANCE * (1.0 + g_norm + abs(mu))
    return 0 if pull > tol else -1


@_jit
def _level_null_space(A: Array, scale: float) -> Array:
    """:func:`wbc.qp.compiled.null_space` of ``A`` (``k >= 2`` rows in ``d >= 2`` unknowns) inside a kernel: the
    Fortran-ordered basis of its pivoted QR's null space."""
    k, d = A.shape
    qr, jpvt, tau = np.empty((k, d)), np.empty(k, dtype=np.int32), np.empty(min(k, d))
    rank = _factor(A, scale, qr, jpvt, tau)
    basis = np.empty((d - rank, d)).T
    if d > rank:
        _null_basis(qr, tau, rank, basis)
    return basis


_B1 = types.Array(types.boolean, 1, "A", readonly=True)
_KNOWN = types.Array(types.float64, 2, "C", readonly=True)
"""the ``known`` of :func:`held_start`, :func:`held_step` and :func:`steps`: a level's null space the caller made
from the same factorisation (:func:`_read_stages`), or no rows"""


@_jit
def _off(A: Array, x: Array, b: Array) -> Array:
    """``A @ x - b`` as numpy makes it (numpy's matmul emulated, then the difference entry by entry)."""
    y = np.empty(A.shape[0])
    matvec(A, x, y)
    for i in range(y.size):
        y[i] -= b[i]
    return y


@_jit
def _stage_gradient(D: Array, r: Array, ends: npt.NDArray[np.int64], stage: int, z: Array) -> Array:
    """``wbc.qp.active_set._gradient`` of the levels ``D z = r`` (level ``i`` the rows ``ends[i]:ends[i + 1]``) at
    stage ``stage``, bit for bit: ``D_j^T (D_j z - r_j)``, or a copy of ``z`` at the last stage (the metric)."""
    if stage == ends.size - 1:
        return z.copy()
    Dj, rj = D[ends[stage] : ends[stage + 1]], r[ends[stage] : ends[stage + 1]]
    g = np.empty(z.size)
    matvec(Dj.T, _off(Dj, z, rj), g)
    return g


@_jit
def _read_stages(D: Array, r: Array, ends: npt.NDArray[np.int64], scales: Array, z: Array, H: Array, sides: Array,
                 settled: npt.NDArray[np.bool_], clear_rank: float, first: int, above: Array, known: Array
                 ) -> tuple[int, int, int, Array]:
    """:func:`wbc.qp.active_set._pulling` from stage ``first``, bit for bit: the stages the levels ``D z = r``
    (level ``i`` the rows ``ends[i]:ends[i + 1]``, ``scales[i]`` their row scale), then the metric; ``H`` the held rows,
    ``sides`` their sides (+1 upper, -1 lower), ``settled`` those that do not pull; ``above`` the null space of the
    stages above ``first`` (read where they have rows: as ``_pulling`` makes it). At each stage the gradient, the
    held rows' normals and the gradient in the null space of the stages above, their multipliers and the test of
    their pull, then that null space for the next stage. Answers ``(NO_PULL, -1, -1, N)``; ``(PULLS, stage, row,
    N)`` where held row ``row`` pulls at ``stage`` (the first where one does; ``N`` the null space of the stages
    above it, the identity above the first, as ``_pulling``'s); or ``(DECLINED, ...)`` where a shape is left to the
    numpy path (which then reads the stages itself, to the same floats). ``clear_rank``:
    :data:`wbc.qp.active_set.CLEAR_RANK`. ``known``: the null space of the first level with rows from stage
    ``first`` where none has rows above it (C-ordered, :func:`_level_null_space`'s floats: made by the caller from
    the same factorisation), or no rows: made here."""
    h, d = H.shape
    levels = ends.size - 1
    whole = ends[first] == 0  # no rows above: the null space so far is everything (N the identity: its products
    N = np.eye(d)[:, 0:d] if whole else above[:, 0 : above.shape[1]]  # skipped, as numpy's)
    if h == 0:
        return NO_PULL, -1, -1, N
    parts = np.empty(h)
    for stage in range(first, levels + 1):
        free = d if whole else N.shape[1]
        if free == 0:
            break
        g = _stage_gradient(D, r, ends, stage, z)
        b = np.empty(free)
        normals = np.empty((h, free))
        if whole:
            normals[:, :] = H
            for i in range(d):
                b[i] = -g[i]
        else:
            if not matmul(H, N, normals):
                return DECLINED, -1, -1, N
            matvec(N.T, g, b)
            for i in range(free):
                b[i] = -b[i]
        g_norm = np.sqrt(dot(g, g))
        _row_norms(normals, parts)
        scale = parts[0]
        for i in range(1, h):
            scale = _larger(scale, parts[i])
        if h == 1:  # min_norm's closed form of one unknown
            a = normals[0]
            mu = 0.0
            if _largest_abs(a) > PINV_RCOND * scale and scale > 0:
                mu = dot(a, b) / dot(a, a)
            row = _pull_of_one(mu, parts[0], sides[0], settled[0], g_norm)
        else:
            row = UNCLEAR
            if h <= free and scale > 0:
                row = pulled_row(normals.T, b, parts, sides, settled, g_norm, clear_rank * scale, DUAL_TOLERANCE)
            if row == UNCLEAR:  # min_norm's multipliers (a rank decision close, or more rows than directions)
                if free < 2:
                    return DECLINED, -1, -1, N
                qr, jpvt, tau = np.empty((free, h)), np.empty(free, dtype=np.int32), np.empty(min(free, h))
                multipliers = np.empty(h)
                _min_norm(normals.T, b, scale, qr, jpvt, tau, multipliers)
                row = pulling_row(multipliers, parts, sides, settled, g_norm, DUAL_TOLERANCE)
        if row != -1:  # a pull
            return PULLS, stage, row, N
        if stage < levels:
            Dj = D[ends[stage] : ends[stage + 1]]
            m = Dj.shape[0]
            if m == 0:
                continue
            if m < 2 or free < 2:
                return DECLINED, -1, -1, N
            if whole and known.shape[0] == d:  # (the caller's, made from the level's own factorisation)
                below = known.copy()
            elif whole:  # (the null space of the level itself, C-ordered as numpy's ascontiguousarray makes it)
                basis = _level_null_space(Dj, scales[stage])
                below = np.empty(basis.shape)
                below[:, :] = basis
            else:  # N times the null space of the level in N
                DN = np.empty((m, free))
                if not matmul(Dj, N, DN):
                    return DECLINED, -1, -1, N
                basis = _level_null_space(DN, scales[stage])
                below = np.empty((d, basis.shape[1]))
                if not matmul(N, basis, below):
                    return DECLINED, -1, -1, N
            N = below[:, 0 : below.shape[1]]
            whole = False
    return NO_PULL, -1, -1, N


@partial(_jit, signature=types.Tuple((types.int64, types.int64, types.int64, types.Array(types.float64, 2, "A")))(
    _F2, _F1, _I64, _F1, _F1, _F2, _F1, _B1, types.float64, types.int64, types.Array(types.float64, 2, "A")))
def pulling(D: Array, r: Array, ends: npt.NDArray[np.int64], scales: Array, z: Array, H: Array, sides: Array,
            settled: npt.NDArray[np.bool_], clear_rank: float, first: int, above: Array
            ) -> tuple[int, int, int, Array]:
    """:func:`wbc.qp.active_set._pulling` from stage ``first`` (``above`` the null space of the stages above it,
    read where they have rows), bit for bit: :func:`_read_stages`' answer."""
    return _read_stages(D, r, ends, scales, z, H, sides, settled, clear_rank, first,  # type: ignore[no-any-return]
                        above, np.empty((0, 0)))


@_jit
def _first_least(x: Array) -> int:
    """``np.argmin(x)``'s choice: the first of the smallest entries, or the first NaN."""
    best = 0
    for i in range(x.size):
        if x[i] != x[i]:
            return i
        if x[i] < x[best]:
            best = i
    return best


@partial(_jit, signature=types.Tuple((types.float64, types.int64, types.int64))(
    _F2, _F1, _F1, _F1, _F1, types.Array(types.int8, 1, "A", readonly=True), _F1))
def ratio(C: Array, lo: Array, hi: Array, z: Array, step: Array, working: npt.NDArray[np.int8],
          norms: Array) -> tuple[float, int, int]:
    """:func:`wbc.qp.active_set._ratio` over the rows outside ``working``, bit for bit: ``C z`` and ``C step``, the
    rows that move, each side's ratio and numpy's choice of the smallest. Answers ``(alpha, row, side)``."""
    m = C.shape[0]
    cz, cd = np.empty(m), np.empty(m)
    matvec(C, z, cz)
    matvec(C, step, cd)
    size = np.sqrt(dot(step, step))
    up, down = np.full(m, np.inf), np.full(m, np.inf)
    for i in range(m):
        if working[i] != 0:
            continue
        change = abs(cd[i])
        if not (change > PINV_RCOND * norms[i] * size and change > FEASIBILITY * (1.0 + abs(cz[i]))):
            continue
        if cd[i] > 0 and abs(hi[i]) < INF:
            up[i] = _larger(hi[i] - cz[i], 0.0) / cd[i]
        if cd[i] < 0 and abs(lo[i]) < INF:
            down[i] = _larger(cz[i] - lo[i], 0.0) / -cd[i]
    alpha, row, side = 1.0, -1, 0
    i, j = _first_least(up), _first_least(down)
    if m and up[i] < alpha:
        alpha, row, side = up[i], i, 1
    if m and down[j] < alpha:
        alpha, row, side = down[j], j, -1
    return alpha, row, side


@partial(_jit, signature=_I8(_F2, _F1, _F1, _F1))
def at_bounds(C: Array, lo: Array, hi: Array, z: Array) -> npt.NDArray[np.int8]:
    """:func:`wbc.qp.active_set.at_bounds`, bit for bit: the rows of ``C z`` at (or past) a finite bound, to 10
    :data:`~wbc.tolerances.FEASIBILITY` of ``1 + |C z|``; +1 upper, -1 lower."""
    m = C.shape[0]
    cz = np.empty(m)
    matvec(C, z, cz)
    sides = np.zeros(m, dtype=np.int8)
    for i in range(m):
        tol = 10 * FEASIBILITY * (1.0 + abs(cz[i]))
        if hi[i] - cz[i] <= tol and abs(hi[i]) < INF:
            sides[i] = 1
        elif cz[i] - lo[i] <= tol and abs(lo[i]) < INF:
            sides[i] = -1
    return sides


@partial(_jit, signature=types.Tuple((types.int64, _I8))(_F2, types.Array(types.int8, 1, "A", readonly=True),
                                                        types.Array(types.float64, 2, "A"), types.boolean))
def independent(C: Array, working: npt.NDArray[np.int8], N: Array, projected: bool
                ) -> tuple[int, npt.NDArray[np.int8]]:
    """:func:`wbc.qp.active_set.independent` of two held rows or more, bit for bit: the held rows (projected on
    ``N`` where ``projected``), each divided by its norm, their pivoted QR and the rows past its rank dropped.
    Answers :data:`SOLVED` and the rows kept, or :data:`NOT_BLASABLE` where numpy would copy ``N`` for its product.
    Only where :data:`EINSUM_ROWS` (the rows' norms are taken here)."""
    d = C.shape[1]
    kept = working.copy()
    held = np.flatnonzero(working)
    k = held.size
    H, norms = np.empty((k, d)), np.empty(k)
    for row in range(k):
        H[row, :] = C[held[row]]
    _row_norms(H, norms)
    f = N.shape[1] if projected else d
    rows = np.empty((k, f))
    if not projected:
        rows[:, :] = H
    elif not matmul(H, N, rows):
        return NOT_BLASABLE, kept
    for row in range(k):
        size = _larger(norms[row], 1e-300)
        for j in range(f):
            rows[row, j] /= size
    if f == 0:
        kept[:] = 0
        return SOLVED, kept
    qr, jpvt, tau = np.empty((k, f)), np.empty(k, dtype=np.int32), np.empty(min(k, f))
    rank = _factor(rows, 1.0, qr, jpvt, tau)
    for j in range(rank, k):
        kept[held[jpvt[j] - 1]] = 0
    return SOLVED, kept


@partial(_jit, signature=_HELD(_F2, _F1, _F1, types.Array(types.int8, 1, "A", readonly=True), _F2, _F1, _F2, _F1,
                               _I64, _F1, types.int64))
def held_answer(C: Array, lo: Array, hi: Array, working: npt.NDArray[np.int8], F: Array, f: Array, D: Array,
                r: Array, ends: npt.NDArray[np.int64], scales: Array, first: int
                ) -> tuple[int, int, Array, npt.NDArray[np.int8]]:
    """An active-set step's answer, bit for bit as ``wbc.qp.active_set._held_answer``: the rows of ``working`` at
    their bounds (:func:`wbc.qp.active_set.held_rows`) and the frozen stages' rows ``F z = f`` under them, their
    :func:`~wbc.qp.nullspace.divisor_norms`, and :func:`held_solve` of the levels from ``first`` on (``D z = r``
    stacked, level ``i`` the rows ``ends[i]:ends[i + 1]``) with them held. Answers :func:`held_solve`'s status,
    rank, ``z`` and (no bounds tested) no rows passed. Only where :data:`EINSUM_ROWS`; the norms are those of the rows
    stacked as ``np.concatenate`` lays them out (C order, or Fortran order where one held row meets an ``F`` of
    several rows lying in Fortran order, as polish's complements do)."""
    d = C.shape[1]
    H, h, sides = _held(C, lo, hi, working, F, f)
    k, frozen = sides.size, F.shape[0]
    norms = np.empty(k + frozen)
    if k == 1 and frozen > 1 and F.strides[0] < F.strides[1]:  # numpy stacks them in Fortran order (F decides,
        for i in range(k + frozen):  # the one held row cannot), where einsum adds each row's squares in turn
            total = 0.0
            for j in range(d):
                total += H[i, j] * H[i, j]
            norms[i] = np.sqrt(total)
    else:
        _row_norms(H, norms)
    _as_divisors(norms)
    start = ends[first]
    below = ends[first:] - start
    return held_solve(H, h, norms, D[start:], r[start:], below, scales[first:],  # type: ignore[no-any-return]
                      np.zeros((0, d)), np.empty(0), np.empty(0), np.empty(0))


@partial(_jit, signature=types.Array(types.float64, 2, "A")(types.Array(types.float64, 2, "A", readonly=True)))
def complement(N: Array) -> Array:
    """:func:`wbc.qp.active_set._complement` of ``N`` (``d x k``, ``k >= 1`` orthonormal columns), bit for bit and in
    its layout: ``dgeqrf`` of ``N``, ``dorgqr`` of all ``d`` columns of ``Q`` (each with scipy's default ``lwork``),
    ``Q`` C-ordered and the rows of its last ``d - k`` columns (a view)."""
    d, k = N.shape
    qr = np.empty((k, d))  # Fortran (d, k): N
    for i in range(d):
        for j in range(k):
            qr[j, i] = N[i, j]
    tau = np.empty(min(d, k))
    ints = np.zeros(6, dtype=np.int32)
    ints[0], ints[1], ints[2], ints[3] = d, k, max(3 * k, 1), max(3 * d, 1)
    work = np.empty(max(3 * k, 3 * d, 1))
    _dgeqrf(ints[0:].ctypes.data, ints[1:].ctypes.data, qr.ctypes.data, ints[0:].ctypes.data, tau.ctypes.data,
            work.ctypes.data, ints[2:].ctypes.data, ints[4:].ctypes.data)
    Q = np.zeros((d, d))  # Fortran (d, d): the reflectors in its first k columns
    Q[:k, :] = qr
    _dorgqr(ints[0:].ctypes.data, ints[0:].ctypes.data, ints[1:].ctypes.data, Q.ctypes.data, ints[0:].ctypes.data,
            tau.ctypes.data, work.ctypes.data, ints[3:].ctypes.data, ints[5:].ctypes.data)
    C_ordered = np.ascontiguousarray(Q.T)
    return C_ordered[:, k:].T


OPTIMAL, STEPS_RUN, HANDED_OVER, ANSWERED, READ, DEPENDENT = 8, 9, 10, 11, 12, 13
""":func:`steps`' answers: the point is proved optimal; the steps allowed have run (the next is to come); the numpy
path goes on from this step (:data:`HANDED_OVER`: from its start; :data:`ANSWERED`: with its answer ``z_W`` made,
not blocked; :data:`READ`: with the reading of its stages made too, a pull at a degenerate vertex); a stage was
frozen and the independence of the rows held is the numpy path's to decide (then the next step)"""

_A2 = types.Array(types.float64, 2, "A")
_BOOLS = types.Array(types.boolean, 1, "C")
_STEPS = types.Tuple((types.int64, types.int64, types.int64, types.Array(types.float64, 1, "C"), _I8, _A2,
                      types.Array(types.float64, 1, "C"), _A2, types.int64, types.Array(types.float64, 1, "C"),
                      types.int64, types.int64, _A2))


@partial(_jit, signature=_STEPS(_F2, _F1, _F1, _F1, types.Array(types.int8, 1, "A", readonly=True), _F1, _F2, _F1,
                                _I64, _F1, _A2, _F1, _A2, types.int64, _BOOLS, _BOOLS, _BOOLS, _I64,
                                types.Array(types.int8, 2, "C"), types.int64, types.int64, types.int64,
                                types.boolean, types.float64, types.int64, types.int64, _A2, _KNOWN))
def steps(C: Array, lo: Array, hi: Array, z: Array, working: npt.NDArray[np.int8], norms: Array, D: Array, r: Array,
          ends: npt.NDArray[np.int64], scales: Array, F: Array, f: Array, frozen_null: Array, first: int,
          released: npt.NDArray[np.bool_], settled: npt.NDArray[np.bool_], stuck: npt.NDArray[np.bool_],
          visit_firsts: npt.NDArray[np.int64], visit_sets: npt.NDArray[np.int8], visits: int, solves: int, last: int,
          exact: bool, clear_rank: float, read_stage: int, read_row: int, read_null: Array, known: Array
          ) -> tuple[int, int, int, Array, npt.NDArray[np.int8], Array, Array, Array, int, Array, int, int, Array]:
    """The active-set steps ``solves`` to ``last`` of ``wbc.qp.active_set.polish``, bit for bit, in one call: each
    step's answer with the working set held (:func:`held_answer`), the ratio test (:func:`ratio`), the move or the
    block, the reading of the stages from the first not frozen (:func:`pulling`) and the release of the row that
    pulls, with the stages above it frozen (:func:`complement`, ``F z = f``, :func:`independent`). The state is
    polish's: ``z``, ``working``, the frozen rows ``F z = f`` and their null space ``frozen_null``, the first stage
    not frozen, the rows ``released``, ``settled`` and ``stuck`` (changed in place), and the working sets whose
    answer was reached (``visit_firsts[:visits]`` with ``visit_sets[:visits]``, added to in place). What polish
    leaves to numpy, or decides in Python, is handed over at the step where it comes: a held answer numpy makes (a
    shape it leaves to numpy), a working set reached before (a cycle), a reading declined, a pull at a degenerate
    vertex (rows at a bound outside the working set), the independence of the rows held after a freeze where numpy
    would copy. Answers the status (:data:`OPTIMAL`, :data:`STEPS_RUN`, :data:`HANDED_OVER`, :data:`ANSWERED`,
    :data:`READ`, :data:`DEPENDENT`), the step polish goes on from (at :data:`OPTIMAL`: the step that proved it),
    the first stage not frozen, ``z`` and ``working`` at that step's start, ``F``, ``f``, ``frozen_null``, the
    visits, (:data:`ANSWERED`, :data:`READ`) that step's ``z_W`` and (:data:`READ`) its reading: the stage, the row
    (of the held ones) that pulls and the null space above the stage, as :func:`pulling` answers them. ``read_stage``,
    ``read_row``, ``read_null``: that reading of the exact start (step 1), made already (:func:`held_start`), or
    ``-1``; ``known``: the first level's null space where the caller made it (:func:`_read_stages`), or no rows.
    Only where :data:`EINSUM_ROWS`."""
    m, d = C.shape
    z, working, f, none = z.copy(), working.copy(), f.copy(), np.empty(0)
    move = np.zeros(d)
    step = solves
    while step <= last:
        at_z = exact and step == 1  # (the exact start: its answer is z, no step, nothing blocks)
        if at_z:
            z_w = z
        else:
            status, _, z_w, _ = held_answer(C, lo, hi, working, F, f, D, r, ends, scales, first)
            if status != SOLVED:
                return HANDED_OVER, step, first, z, working, F, f, frozen_null, visits, none, -1, -1, frozen_null
        alpha, row, side, moved = 1.0, -1, 0, False
        if not at_z:
            for i in range(d):
                move[i] = z_w[i] - z[i]
            alpha, row, side = ratio(C, lo, hi, z, move, working, norms)
            moved = alpha * np.sqrt(dot(move, move)) > PINV_RCOND * (1.0 + np.sqrt(dot(z, z)))
        if moved:
            settled[:] = False
            released[:] = False
        if row >= 0:
            scaled = alpha * move
            z = z + scaled
            working[row] = side
            if released[row] and not moved:
                settled[row] = True
            step += 1
            continue
        handed = ANSWERED if not at_z else HANDED_OVER  # (from here on: z_W is the step's answer)
        for v in range(visits):  # a working set reached before: polish marks the row stuck
            if visit_firsts[v] == first:
                same = True
                for i in range(m):
                    if visit_sets[v, i] != working[i]:
                        same = False
                        break
                if same:
                    return handed, step, first, z, working, F, f, frozen_null, visits, z_w, -1, -1, frozen_null
        held = np.flatnonzero(working)
        k = held.size
        H, sides, kept = np.empty((k, d)), np.empty(k), np.empty(k, dtype=np.bool_)
        for i in range(k):
            H[i, :] = C[held[i]]
            sides[i] = float(working[held[i]])
            kept[i] = settled[held[i]] or stuck[held[i]]
        if at_z and read_stage >= 0:  # (the start's reading, made with it)
            verdict, stage, pulled, N = PULLS, read_stage, read_row, read_null
        else:
            verdict, stage, pulled, N = _read_stages(D, r, ends, scales, z_w, H, sides, kept, clear_rank, first,
                                                     frozen_null, known)
        if verdict == NO_PULL:
            return OPTIMAL, step, first, z_w, working, F, f, frozen_null, visits, none, -1, -1, frozen_null
        if verdict != PULLS:
            return handed, step, first, z, working, F, f, frozen_null, visits, z_w, -1, -1, frozen_null
        outside = at_bounds(C, lo, hi, z_w)
        for i in range(k):
            outside[held[i]] = 0
        for i in range(m):
            if outside[i] != 0:  # a degenerate vertex: polish reads the rows at their bounds
                return READ, step, first, z, working, F, f, frozen_null, visits, z_w, stage, pulled, N
        z = z_w
        visit_firsts[visits] = first
        visit_sets[visits, :] = working
        visits += 1
        row = held[pulled]
        working[row] = 0
        released[row] = True
        step += 1
        if stage > first:  # the stages above `stage` are optimal: frozen
            first, frozen_null = stage, N
            F = complement(N)
            f = np.empty(F.shape[0])
            matvec(F, z, f)
            if k > 1:
                status, independent_rows = independent(C, working, N, True)
                if status != SOLVED:
                    return DEPENDENT, step, first, z, working, F, f, frozen_null, visits, none, -1, -1, frozen_null
                working = independent_rows
    return STEPS_RUN, step, first, z, working, F, f, frozen_null, visits, none, -1, -1, frozen_null


PASSED, PROVED = 6, 7
""":func:`held_start`'s answers besides :func:`held_solve`'s: the answer passes some bounds (the rows passed come
back); the answer is within them and proved optimal (no held row pulls at any stage)"""


_START = types.Tuple((types.int64, types.int64, types.Array(types.float64, 1, "C"), _I8, types.int64, types.int64,
                      types.Array(types.float64, 2, "A")))


@partial(_jit, signature=_START(_F2, _F1, _F1, types.Array(types.int8, 1, "A", readonly=True), _F1, _F2, _F1, _I64,
                                _F1, types.float64, _KNOWN))
def held_start(C: Array, lo: Array, hi: Array, working: npt.NDArray[np.int8], C_norms: Array, D: Array, r: Array,
               ends: npt.NDArray[np.int64], scales: Array, clear_rank: float, known: Array
               ) -> tuple[int, int, Array, npt.NDArray[np.int8], int, int, Array]:
    """One try of ``wbc.cascade._Run._held_start`` and, where it holds, the proof of ``polish``'s exact start, bit
    for bit: the rows of ``working`` held at their bounds (:func:`wbc.qp.active_set.held_rows`, each divided by its
    norm), :func:`held_solve` of the levels ``D z = r`` with them, the test of ``lo <= C z <= hi``, and, where
    the answer is within the bounds and the held rows independent, the proof of it (:func:`pulling` from the first
    stage). Answers the status
    (:func:`held_solve`'s where it is not :data:`SOLVED`; :data:`PASSED` with the rows passed; :data:`PROVED`;
    :data:`SOLVED`: within the bounds, not proved here), the held rows' rank, ``z``, the rows passed and, where the
    proof found a held row pulling, its reading as :func:`pulling` answers it (the stage, the row, the null space
    above the stage; else ``-1, -1``): polish's first step reads the same. ``known``: the first level's null space
    where the caller has it from the same factorisation (:func:`level_start`'s, C-ordered: the proof's floats), or
    no rows. Only where :data:`EINSUM_ROWS` (the held rows' norms are taken here)."""
    m = C.shape[0]
    H, h, sides = _held(C, lo, hi, working, C[0:0], lo[0:0])
    k = sides.size
    norms = np.empty(k)
    settled = np.zeros(k, dtype=np.bool_)
    _row_norms(H, norms)
    _as_divisors(norms)
    status, rank, z, passed = held_solve(H, h, norms, D, r, ends, scales, C, lo, hi, C_norms)
    unread = np.empty((0, 0))[:, 0:0]
    if status != SOLVED:
        return status, rank, z, passed, -1, -1, unread
    for i in range(m):
        if passed[i] != 0:
            return PASSED, rank, z, passed, -1, -1, unread
    if rank == k:  # (proof's reading, with its pull where it finds one; pulling's compiled code)
        verdict, stage, row, N = _read_stages(D, r, ends, scales, z, H, sides, settled, clear_rank, ends[0], unread,
                                              known)
        if verdict == NO_PULL:
            return PROVED, rank, z, passed, -1, -1, unread
        if verdict == PULLS:
            return SOLVED, rank, z, passed, stage, row, N
    return SOLVED, rank, z, passed, -1, -1, unread


_STEP = types.Tuple((types.int64, types.int64, types.Array(types.float64, 1, "C"), _I8, _C2, _OUT, _OUT, _C2, _OUT,
                     _OUT, _OUT, types.boolean, types.int64, types.int64, types.Array(types.float64, 2, "A")))


@partial(_jit, signature=_STEP(_F2, _F1, _I64, _F2, _F1, _F2, _F1, _F1, _F2, _F1,
                               types.Array(types.int8, 1, "A", readonly=True), types.float64, _KNOWN))
def held_step(E: Array, e: Array, ends: npt.NDArray[np.int64], B: Array, x0: Array, C: Array, lo: Array, hi: Array,
              CB: Array, CB_norms: Array, working: npt.NDArray[np.int8], clear_rank: float, known: Array
              ) -> tuple[int, int, Array, npt.NDArray[np.int8], Array, Array, Array, Array, Array, Array, Array, bool,
                         int, int, Array]:
    """A cascade step's work in ``z`` up to its first held start, bit for bit as ``wbc.cascade._Run.step``: each
    level's rows ``E_i x = e_i`` (stacked, level ``i`` the rows ``ends[i]:ends[i + 1]``) in ``z``,
    ``(E_i B, e_i - E_i x0)`` (:meth:`~wbc.qp.nullspace.Reduction.rows`), their row scales
    (:func:`level_scales`), the bounds ``lo <= C x <= hi`` in ``z``: ``C B`` (given where the tick has it: ``CB``
    with as many rows as ``C``, then copied; else made) and their norms (likewise), ``lo - C x0`` and ``hi - C x0``,
    then one try of the held start with the rows of ``working`` (:func:`held_start`) and, where it is within the
    bounds, whether every level is met at its ``z`` (``wbc.cascade._Run._note_met``: ``|D_i z - r_i|`` within
    :data:`~wbc.tolerances.LEVEL_MET` of ``1 + |e_i|``). Answers the try's status, rank, ``z`` and rows passed,
    then ``D, r``, the scales, ``C B``, its norms, the bounds in ``z``, whether the levels are met and the try's
    reading of a pull (:func:`held_start`, ``known`` its first level's null space where the caller has it);
    :data:`NOT_BLASABLE` first where an operand is one numpy would copy (the numpy path then runs)."""
    k, d, m = E.shape[0], B.shape[1], C.shape[0]
    levels = ends.size - 1
    D, r, scales = np.empty((k, d)), np.empty(k), np.empty(levels)
    rows, norms, low, high = np.empty((m, d)), np.empty(m), np.empty(m), np.empty(m)
    z, passed, none = np.zeros(d), np.zeros(m, dtype=np.int8), np.empty((0, 0))[:, 0:0]
    for level in range(levels):
        a, b = ends[level], ends[level + 1]
        if not matmul(E[a:b], B, D[a:b]):
            return NOT_BLASABLE, 0, z, passed, D, r, scales, rows, norms, low, high, False, -1, -1, none
        product = np.empty(b - a)
        matvec(E[a:b], x0, product)
        for i in range(b - a):
            r[a + i] = e[a + i] - product[i]
    level_scales(D, ends, scales)
    if CB.shape[0] != m:
        if not matmul(C, B, rows):
            return NOT_BLASABLE, 0, z, passed, D, r, scales, rows, norms, low, high, False, -1, -1, none
        _row_norms(rows, norms)
    else:  # (the tick's, copied)
        rows[:, :] = CB
        norms[:] = CB_norms
    cx = np.empty(m)
    matvec(C, x0, cx)
    for i in range(m):
        low[i] = lo[i] - cx[i]
        high[i] = hi[i] - cx[i]
    status, rank, z, passed, stage, row, N = held_start(rows, low, high, working, norms, D, r, ends, scales,
                                                        clear_rank, known)
    met = status in (SOLVED, PROVED)
    for level in range(levels if met else 0):
        a, b = ends[level], ends[level + 1]
        off = _off(D[a:b], z, r[a:b])
        if not np.sqrt(dot(off, off)) <= LEVEL_MET * (1.0 + np.sqrt(dot(e[a:b], e[a:b]))):
            met = False
    return status, rank, z, passed, D, r, scales, rows, norms, low, high, met, stage, row, N


@_jit
def _level_in_z(E: Array, e: Array, B: Array, x0: Array, D: Array, r: Array, scales: Array) -> bool:
    """One level ``E x = e`` in ``z`` (:meth:`~wbc.qp.nullspace.Reduction.rows`: ``D = E B``, ``r = e - E x0``)
    into ``D`` and ``r``, and its row scale (:func:`level_scales`) into ``scales[0]``; False, as
    :func:`~wbc.qp.numpy_blas.matmul`, where numpy would copy an operand."""
    if not matmul(E, B, D):
        return False
    product = np.empty(E.shape[0])
    matvec(E, x0, product)
    for i in range(r.size):
        r[i] = e[i] - product[i]
    ends = np.zeros(2, dtype=np.int64)
    ends[1] = E.shape[0]
    level_scales(D, ends, scales)
    return True


_FREE = types.Tuple((types.int64, _OUT, _OUT, _C2, _OUT, _OUT, _OUT, types.boolean, types.boolean))


@partial(_jit, signature=_FREE(_F2, _F1, _F2, _F1, _F2, _F1, _F1, _F1))
def free_step(E: Array, e: Array, B: Array, x0: Array, C: Array, lo: Array, hi: Array, C_norms: Array
              ) -> tuple[int, Array, Array, Array, Array, Array, Array, bool, bool]:
    """A cascade step of one level ``E x = e`` without a held start, bit for bit as ``wbc.cascade._Run.step``: its
    rows in ``z`` (:meth:`~wbc.qp.nullspace.Reduction.rows`) and their row scale, the level's minimum-norm
    least-squares ``z`` (:func:`wbc.qp.nullspace.solve_equalities`), ``x = x0 + B z``, whether ``x`` is within
    ``lo <= C x <= hi`` (``wbc.cascade._within``; ``C_norms`` the ``|C_i|``, given where the tick has them, else
    made from the C-ordered ``C``) and whether it meets the level (``_note_met``). Answers :data:`SOLVED`, ``x``,
    ``z``, ``D, r``, the scale (one), the norms of ``C``, within, met; :data:`UNSUPPORTED` for shapes it leaves to
    numpy (fewer than two rows or unknowns), :data:`NOT_BLASABLE` for an operand numpy would copy."""
    k, n = E.shape
    d, m = B.shape[1], C.shape[0]
    D, r, scales, norms = np.empty((k, d)), np.empty(k), np.empty(1), np.empty(m)
    x, z = np.empty(n), np.zeros(d)
    if k < 2 or d < 2:
        return UNSUPPORTED, x, z, D, r, scales, norms, False, False
    if not _level_in_z(E, e, B, x0, D, r, scales):
        return NOT_BLASABLE, x, z, D, r, scales, norms, False, False
    qr, jpvt, tau = np.empty((k, d)), np.empty(k, dtype=np.int32), np.empty(min(k, d))
    _min_norm(D, r, scales[0], qr, jpvt, tau, z)
    matvec(B, z, x)
    for i in range(n):
        x[i] = x0[i] + x[i]
    if C_norms.size == m:
        norms[:] = C_norms
    else:
        _row_norms(C, norms)
    cx = np.empty(m)
    matvec(C, x, cx)
    size = np.sqrt(dot(x, x))
    within = True
    for i in range(m):
        tol = norms[i] * size
        tol += 1.0
        tol *= FEASIBILITY
        if cx[i] > hi[i] + tol or cx[i] < lo[i] - tol:
            within = False
    off = _off(D, z, r)
    met = np.sqrt(dot(off, off)) <= LEVEL_MET * (1.0 + np.sqrt(dot(e, e)))
    return SOLVED, x, z, D, r, scales, norms, within, met


_LEVEL_START = types.Tuple((types.int64, _OUT, _OUT, _I8, _C2, _OUT, types.int64, _C2))


@partial(_jit, signature=_LEVEL_START(_F2, _F1, _F2, _F1, _F2, _F1, _F1, _F1,
                                      types.Array(types.int8, 1, "A", readonly=True), types.float64, types.int64))
def level_start(E: Array, e: Array, B: Array, x0: Array, C: Array, lo: Array, hi: Array, C_norms: Array,
                working: npt.NDArray[np.int8], clear_rank: float, tries: int
                ) -> tuple[int, Array, Array, npt.NDArray[np.int8], Array, Array, int, Array]:
    """:func:`wbc.qp.level_start.numpy_level_start` bit for bit: the held start of one level ``E x = e`` from the
    level's own factorisation. The level in ``z`` (``D = E B``, ``r = e - E x0``), its minimum-norm least squares
    ``z_D`` and null space ``N`` (one pivoted QR); the rows of ``working`` in ``z`` (``A = C_W B`` and
    ``b = bound - C_W x0``, each divided by its norm) met by ``z = z_D + N y``, ``y`` the minimum-norm answer of
    ``A N y = b - A z_D`` (``A N`` of full row rank, every pivot above ``clear_rank``: ``A``'s rows are unit and
    ``N`` orthonormal); ``x = x0 + B z`` within ``lo <= C x <= hi`` (``C_norms``
    the ``|C_i|``; where it passes rows, they are held too, up to ``tries`` tries in all) and the proof that no
    held row pulls (:func:`_read_stages` with ``N`` for the stage past the level). Answers :data:`PROVED`, ``z``,
    ``x``, the rows held, ``D``, ``r``, the solves it made and ``N`` (C-ordered: :func:`held_step` reads it for its
    proof where this start is declined, as :data:`DECLINED`; no rows where it was not made, and ``D``, ``r`` not
    made where the level has fewer than two rows or unknowns); :data:`NOT_BLASABLE` for an operand numpy would
    copy."""
    k, n = E.shape
    d, m = B.shape[1], C.shape[0]
    D, r, scales = np.empty((k, d)), np.empty(k), np.empty(1)
    z, x, held = np.zeros(d), np.empty(n), working.copy()
    if k < 2 or d < 2:
        return DECLINED, z, x, held, D, r, 0, np.empty((0, 0))
    if not _level_in_z(E, e, B, x0, D, r, scales):
        return NOT_BLASABLE, z, x, held, D, r, 0, np.empty((0, 0))
    ends = np.zeros(2, dtype=np.int64)
    qr, jpvt, tau, z_level = np.empty((k, d)), np.empty(k, dtype=np.int32), np.empty(min(k, d)), np.empty(d)
    rank = _min_norm(D, r, scales[0], qr, jpvt, tau, z_level)
    free = d - rank
    if free < 2:
        return DECLINED, z, x, held, D, r, 0, np.empty((0, 0))
    N = np.empty((free, d)).T  # (Fortran order, as min_norm's)
    _null_basis(qr, tau, rank, N)
    known = np.empty((d, free))
    known[:, :] = N
    for solve in range(tries):
        rows = np.flatnonzero(held)
        h = rows.size
        if h == 0 or h > free:
            return DECLINED, z, x, held, D, r, 0, known
        Ch, bound = np.empty((h, n)), np.empty(h)
        for i in range(h):
            Ch[i, :] = C[rows[i]]
            bound[i] = hi[rows[i]] if held[rows[i]] > 0 else lo[rows[i]]
        H = np.empty((h, d))
        if not matmul(Ch, B, H):
            return NOT_BLASABLE, z, x, held, D, r, 0, known
        cx = np.empty(h)
        matvec(Ch, x0, cx)
        norms = np.empty(h)
        _row_norms(H, norms)
        _as_divisors(norms)
        A, b = np.empty((h, d)), np.empty(h)
        for i in range(h):
            for j in range(d):
                A[i, j] = H[i, j] / norms[i]
            b[i] = (bound[i] - cx[i]) / norms[i]
        G = np.empty((h, free))
        if not matmul(A, N, G):
            return NOT_BLASABLE, z, x, held, D, r, 0, known
        rhs = np.empty(h)
        matvec(A, z_level, rhs)
        for i in range(h):
            rhs[i] = b[i] - rhs[i]  # b - A z_D
        y = np.zeros(free)
        clear = clear_rank / PINV_RCOND  # (A N's pivots above clear_rank count: A's rows unit, N orthonormal)
        if h == 1:
            rank_G, _ = _one_row(G[0], rhs[0], clear, y)
        else:
            qr2, jpvt2, tau2 = np.empty((h, free)), np.empty(h, dtype=np.int32), np.empty(min(h, free))
            rank_G = _min_norm(G, rhs, clear, qr2, jpvt2, tau2, y)
        if rank_G != h:
            return DECLINED, z, x, held, D, r, 0, known
        step = np.empty(d)
        matvec(N, y, step)
        for j in range(d):
            z[j] = z_level[j] + step[j]
        residual = _off(A, z, b)
        if not _largest_abs(residual) <= FEASIBILITY * (1.0 + _largest_abs(b)):
            return DECLINED, z, x, held, D, r, 0, known
        matvec(B, z, x)
        for i in range(n):
            x[i] = x0[i] + x[i]
        cxx = np.empty(m)
        matvec(C, x, cxx)
        size = np.sqrt(dot(x, x))
        passed = np.zeros(m, dtype=np.int8)
        outside = False
        for i in range(m):
            tol = C_norms[i] * size
            tol += 1.0
            tol *= FEASIBILITY
            passed[i] = np.int8(cxx[i] > hi[i] + tol) - np.int8(cxx[i] < lo[i] - tol)
            outside = outside or passed[i] != 0
        if outside:
            for i in range(m):
                if held[i] == 0:
                    held[i] = passed[i]
            continue
        sides = np.empty(h)
        for i in range(h):
            sides[i] = float(held[rows[i]])
        ends[1] = k
        verdict, _, _, _ = _read_stages(D, r, ends, scales, z, H, sides, np.zeros(h, dtype=np.bool_), clear_rank, 0,
                                        np.empty((0, 0))[:, 0:0], known)
        return (PROVED if verdict == NO_PULL else DECLINED), z, x, held, D, r, solve + 1, known
    return DECLINED, z, x, held, D, r, 0, known


@partial(_jit, signature=types.Tuple((types.boolean, _C2, _OUT, types.float64))(
    _F2, _F1, _I64, types.int64, types.Array(types.float64, 2, "A", readonly=True), _F2,
    types.Array(types.int8, 1, "A", readonly=True), _F1))
def sign_problem(D: Array, r: Array, ends: npt.NDArray[np.int64], stage: int, N: Array, C: Array,
                 signs: npt.NDArray[np.int8], z: Array) -> tuple[bool, Array, Array, float]:
    """``wbc.qp.active_set._sign_feasible``'s non-negative least squares at stage ``stage`` of the levels ``D z = r``
    (level ``i`` the rows ``ends[i]:ends[i + 1]``; the last stage the metric), bit for bit: the stage's gradient
    ``g`` at ``z`` (as :func:`_read_stages` reads it), the rows at a bound (``signs`` nonzero: their sides) in ``N``,
    ``A^T = (C_rows N) * sides`` (C-ordered: ``A`` lies as numpy's product lays it out), ``b = -(N^T g)`` and
    ``|g|``. Answers False first where numpy would copy ``N`` for its product, or ``A`` or ``b`` is not finite (the
    numpy path then decides)."""
    d = z.size
    g = _stage_gradient(D, r, ends, stage, z)
    rows = np.flatnonzero(signs)
    k, f = rows.size, N.shape[1]
    H = np.empty((k, d))
    for i in range(k):
        H[i, :] = C[rows[i]]
    At, b = np.empty((k, f)), np.empty(f)
    if not matmul(H, N, At):
        return False, At, b, 0.0
    finite = True
    for i in range(k):
        side = float(signs[rows[i]])
        for j in range(f):
            At[i, j] *= side
            finite = finite and math.isfinite(At[i, j])
    matvec(N.T, g, b)
    for j in range(f):
        b[j] = -b[j]
        finite = finite and math.isfinite(b[j])
    return finite, At, b, math.sqrt(dot(g, g))


@partial(_jit, signature=types.boolean(_F2, _F1, _F1, _F1))
def level_met(D: Array, r: Array, z: Array, e: Array) -> bool:
    """``wbc.cascade._Run._note_met`` of one level, bit for bit and quietly: ``|D @ z - r|`` within
    :data:`~wbc.tolerances.LEVEL_MET` of ``1 + |e|`` (as :func:`held_step` tests its levels). Raises ValueError
    where ``r`` is not one entry a row (numpy would broadcast it)."""
    m = D.shape[0]
    if r.size != m:
        raise ValueError("a level's right-hand side has another size than its rows")
    off = _off(D, z, r)
    return bool(np.sqrt(dot(off, off)) <= LEVEL_MET * (1.0 + np.sqrt(dot(e, e))))


@partial(_jit, signature=types.float64(_F2, _F1, _F1))
def residual_norm(E: Array, e: Array, x: Array) -> float:
    """``|E x - e|`` as numpy makes it (``math.sqrt(r.dot(r))`` of ``r = E @ x - e``), bit for bit, with none of
    numpy's floating-point warnings (an overflow is inf, quietly): a level's residual at the cascade's answer.
    Raises ValueError where ``e`` is not one entry a row (numpy would broadcast it)."""
    m = E.shape[0]
    if e.size != m:
        raise ValueError("a level's right-hand side has another size than its rows")
    r = _off(E, x, e)
    return math.sqrt(dot(r, r))


def _warm_up() -> None:
    """One call of each kernel (a one-joint base standing on one point; two hard rows, or one held row and a
    two-row level, in three unknowns) when the module is imported (as :mod:`wbc.qp.compiled`'s): numba's first call
    sets up what the later ones reuse."""
    M, h, one = np.eye(7), np.zeros(7), np.ones(1)
    Jc = np.zeros((1, 7))
    Jc[0, 2] = 1.0
    n = 8
    assemble(M, h, Jc, np.zeros(1), np.eye(1), np.zeros(1), one, 1, True, False, np.empty(1), np.empty((1, n)),
             np.empty(1), np.empty((7, n)), np.empty(7), np.empty((n, n)), np.empty(n))
    pad_rows(np.zeros((1, n)), np.empty(1), 0, 7, np.ones((1, 7)), one, 0.5)
    checked_state(np.ones(7), h, 3, 1e-3, np.empty(7), np.empty(7))
    copied_dynamics(M, h, h, np.ones(7), np.empty((7, 7), order="F"), np.empty(7), np.empty(7))
    reduce_hard(np.eye(2, 3), np.ones(2), np.eye(3), -1.0, np.ones(3))
    held_solve(np.eye(1, 3), np.ones(1), np.ones(1), np.eye(2, 3), np.ones(2), np.array([0, 2]), np.ones(1), np.eye(3),
               -np.ones(3), np.ones(3), np.ones(3))
    pulling(np.eye(2, 3), np.ones(2), np.array([0, 2]), np.ones(1), np.ones(3), np.eye(1, 3), np.ones(1),
            np.zeros(1, dtype=np.bool_), 1e-6, 0, np.empty((0, 0)))
    held_start(np.eye(3), -np.ones(3), np.ones(3), np.array([1, 0, 0], dtype=np.int8), np.ones(3), np.eye(2, 3),
               np.ones(2), np.array([0, 2]), np.ones(1), 1e-6, np.empty((0, 0)))


_warm_up()
