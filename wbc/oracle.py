"""The paper's closed-form laws, literally: the reference the QP must match.

Notation as in the paper: ``M qdd = u + F`` with ``F = -h = -(C + G)``; a task
``A qdd = b``; a metric ``N`` (SPD). These functions use ``np.linalg.pinv`` and
matrix square roots on purpose: they are the specification, not the fast path.

- :func:`prop1`, eq. (6): ``u = N^-1/2 (A M^-1 N^-1/2)^+ (b - A M^-1 F)``
- :func:`prop3`, eq. (12): ``u = u1 + N^-1/2 (A M^-1 N^-1/2)^+ (b - A M^-1 (F + u1))``
- :func:`gauss_cascade`, Prop. 4: ``u = u1 + u2(u1) + u3(u1 + u2) + ...``
- :func:`lexicographic_cascade`: strict hierarchical least squares by the
  recursive null-space projector, the ``N``-norm resolving the freedom left
- specialised laws: eq. (18) :func:`inverse_dynamics`, eq. (22)
  :func:`overactuated_inverse_dynamics`, eq. (29) :func:`resolved_acceleration`,
  eq. (30) :func:`operational_space`, eq. (31) :func:`identity_metric_law`; with contact (eq. 32):
  impedance, eq. (36) :func:`impedance_separation` and eq. (38) :func:`impedance_consistent`;
  hybrid position/force, eq. (42) :func:`hybrid_position_force`

Levels are given highest priority FIRST (the paper numbers the highest LAST).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from wbc.tolerances import PINV_RCOND

Array = npt.NDArray[np.float64]


def pinv(D: npt.ArrayLike, scale: float | None = None) -> Array:
    """The pseudo-inverse ``D^+``, singular values below ``PINV_RCOND * scale`` counted as zero.

    ``scale`` defaults to ``D``'s largest singular value; the recursion passes the norm of the
    unprojected ``D_i``, so that a level entirely projected away (``D P`` pure round-off) is
    recognised as such instead of being inverted.
    """
    U, s, Vt = np.linalg.svd(np.asarray(D, dtype=float), full_matrices=False)
    cut = PINV_RCOND * (s[0] if scale is None and s.size else (scale or 0.0))
    inv = np.where(s > cut, 1.0 / np.where(s > cut, s, 1.0), 0.0)
    return np.asarray((Vt.T * inv) @ U.T)


TaskLevel = tuple[Array, Array]  # (A, b) of one level


def spd_sqrt(N: Array) -> tuple[Array, Array]:
    """``(N^1/2, N^-1/2)`` of a symmetric positive-definite ``N``, by eigendecomposition."""
    w, V = np.linalg.eigh(0.5 * (N + N.T))
    if w[0] <= 0:
        raise np.linalg.LinAlgError(f"metric is not positive definite (smallest eigenvalue {w[0]:.3g})")
    s = np.sqrt(w)
    return (V * s) @ V.T, (V / s) @ V.T


def prop1(M: Array, F: Array, A: Array, b: Array, N: Array) -> Array:
    """Eq. (6): the command minimising ``u^T N u`` subject to ``A qdd = b``."""
    return prop3(M, F, A, b, N, np.zeros(M.shape[0]))


def prop3(M: Array, F: Array, A: Array, b: Array, N: Array, u1: Array) -> Array:
    """Eq. (12): ``u1`` plus the minimal-``N`` correction that achieves ``A qdd = b``."""
    _, N_ih = spd_sqrt(N)
    Minv = np.linalg.inv(M)
    D = A @ Minv @ N_ih
    return u1 + N_ih @ pinv(D) @ (b - A @ Minv @ (F + u1))


def gauss_cascade(M: Array, F: Array, levels: Sequence[TaskLevel], N: Array, u1: Array) -> Array:
    """Prop. 4: each level, from the lowest priority to the highest, adds the minimal-``N``
    correction ``u_i(u_sum)`` that achieves its own task given everything below it."""
    u = np.array(u1, dtype=float)
    for A, b in reversed(levels):
        u = prop3(M, F, A, b, N, u)
    return u


def lexicographic_cascade(M: Array, F: Array, levels: Sequence[TaskLevel], N: Array, u1: Array) -> Array:
    """Strict hierarchical least squares, highest priority first.

    In ``z = N^1/2 (u - u1)`` every level reads ``D_i z = r_i`` with
    ``D_i = A_i M^-1 N^-1/2`` and ``r_i = b_i - A_i M^-1 (F + u1)``. The recursion

    .. math:: z_i = z_{i-1} + (D_i P_{i-1})^+ (r_i - D_i z_{i-1}), \\quad
              P_i = P_{i-1} - (D_i P_{i-1})^+ D_i P_{i-1}, \\quad z_0 = 0,\\ P_0 = I

    makes each level's residual least-squares minimal while keeping every
    higher level's optimum, and ``z`` of minimal norm, i.e. ``u`` closest to
    ``u1`` in the ``N`` norm. Returns ``u = u1 + N^-1/2 z``.
    """
    _, N_ih = spd_sqrt(N)
    Minv = np.linalg.inv(M)
    n = M.shape[0]
    z = np.zeros(n)
    P = np.eye(n)
    for A, b in levels:
        D = A @ Minv @ N_ih
        r = b - A @ Minv @ (F + u1)
        DP_pinv = pinv(D @ P, scale=float(np.linalg.norm(D, 2)))
        z = z + DP_pinv @ (r - D @ z)
        P = P - DP_pinv @ (D @ P)
    return np.asarray(u1 + N_ih @ z)


# -- specialised laws of Sect. 3 ---------------------------------------------------------------


def inverse_dynamics(M: Array, h: Array, b: Array) -> Array:
    """Eq. (18): with ``A = I`` every metric and every ``u1`` give ``u = M b + C + G``,
    ``b = qdd_d + Kd (qd_d - qd) + Kp (q_d - q)``."""
    return M @ b + h


def overactuated_inverse_dynamics(M: Array, h: Array, D: Array, b: Array, f1: Array | None = None) -> Array:
    """Eq. (22): actuators ``D u = M qdd + h`` (e.g. muscle pairs, eq. 20) give
    ``u = D^+ M b + D^+ (C + G)``; with a reference ``f1`` of the actuators (e.g. a muscle tone) its part in
    the null space of ``D`` is added, ``+ (I - D^+ D) f1`` (Prop. 3 over ``u`` with ``N = I``: ``A = I``
    fixes ``D u``, and ``f1`` only chooses among the ``u`` that make it).

    The paper's intermediate eq. (21), ``u = M~^1/2 (A M~^-1/2)^+ (...)`` with ``M~ = D^+ M``, is not
    well formed as printed (``D^+ M`` is ``nm x nv``, it has no square root); eq. (22) is what the
    minimum of ``||u||^2`` subject to ``D u = M b + C + G`` is, and what this function returns."""
    Dp = pinv(D)
    u = Dp @ M @ b + Dp @ h
    if f1 is not None:
        u = u + f1 - Dp @ (D @ f1)
    return np.asarray(u)


def resolved_acceleration(M: Array, h: Array, J: Array, b: Array, u0: Array) -> Array:
    """Eq. (29), ``N = M^-2`` and ``u1 = u0 + C + G``:
    ``u = M J^+ b + M (I - J^+ J) M^-1 u0 + C + G`` (``b`` of eq. 28, ``Jdot qd`` inside)."""
    Jp = pinv(J)
    n = M.shape[0]
    return M @ Jp @ b + M @ (np.eye(n) - Jp @ J) @ np.linalg.solve(M, u0) + h


def operational_space(M: Array, h: Array, J: Array, b: Array, u0: Array) -> Array:
    """Eq. (30), ``N = M^-1`` and ``u1 = u0 + C + G`` (Khatib):
    ``u = J^T (J M^-1 J^T)^-1 b + C + G + M (I - M^-1 J^T (J M^-1 J^T)^-1 J) M^-1 u0``."""
    Minv = np.linalg.inv(M)
    Lam = np.linalg.inv(J @ Minv @ J.T)
    n = M.shape[0]
    return J.T @ Lam @ b + h + M @ (np.eye(n) - Minv @ J.T @ Lam @ J) @ Minv @ u0


def identity_metric_law(M: Array, h: Array, J: Array, b: Array, u1: Array) -> Array:
    """Eq. (31), ``N = I``:
    ``u = (J M^-1)^+ (b + J M^-1 (C + G)) + (I - (J M^-1)^+ J M^-1) u1``."""
    JMi = J @ np.linalg.inv(M)
    P = pinv(JMi)
    n = M.shape[0]
    return P @ (b + JMi @ h) + (np.eye(n) - P @ JMi) @ u1


# -- constrained manipulators (Sect. 3.3): the contact wrench in the model, eq. (32) ---------------------------
#
# With a measured wrench ``f`` [N, N m] the environment exerts on the robot at the end effector (world axes,
# at its origin), the model is ``M qdd + h = u + J^T f``, i.e. ``F = -(C + G) + J^T f`` (eq. 32 with
# ``F_C = -f``, the wrench the robot exerts). Impedance (eq. 33) asks the end effector to behave as
# ``M_d (xdd - xdd_d) + D_d (xd - xd_d) + P_d (x - x_d) = f``: the task (eq. 34) is
# ``A = M_d J``, ``b = f + M_d (xdd_d - Jdot qd) + D_d (xd_d - J qd) + P_d (x_d - x)``. (As printed, eq. 34
# carries ``F_C`` and ``M_d xdd_d`` with the opposite signs of its own eq. 33; these follow eq. 33.) Its
# desired end-effector acceleration is ``a = xdd_d + M_d^-1 (f + D_d (xd_d - J qd) + P_d (x_d - x))``.


def impedance_separation(M: Array, h: Array, J: Array, drift: Array, M_d: Array, D_d: Array, P_d: Array,
                         error: Array, velocity_error: Array, acceleration: Array, f: Array, u0: Array) -> Array:
    """Eq. (36), ``N = M^-2``, ``u1 = C + G + u0``, the wrench ``f`` in the model (eq. 32):

    ``u = M J^+ (a - Jdot qd) + C + G + M (I - J^+ J) M^-1 u0 - M J^+ J M^-1 J^T f``

    with ``a`` the desired acceleration above (``(M_d J)^+ = J^+ M_d^-1``, ``J`` of full row rank). The last
    term is the model's ``J^T f`` that the kinematic metric hands to the task; the rest of ``J^T f``,
    ``(I - J^+ J) M^-1 J^T f``, moves the null space: a push on the hand swings the arm's redundancy. With
    ``f = 0`` it is eq. (36) as printed (up to eq. 34's signs). ``error = x_d (-) x``,
    ``velocity_error = xd_d - J qd``, ``acceleration = xdd_d``, ``drift = Jdot qd``."""
    Jp = pinv(J)
    Minv = np.linalg.inv(M)
    a = acceleration + np.linalg.solve(M_d, f + D_d @ velocity_error + P_d @ error)
    n = M.shape[0]
    return np.asarray(M @ Jp @ (a - drift) + h + M @ (np.eye(n) - Jp @ J) @ Minv @ u0 - M @ Jp @ J @ Minv @ J.T @ f)


def impedance_consistent(M: Array, h: Array, J: Array, drift: Array, M_d: Array, D_d: Array, P_d: Array,
                         error: Array, velocity_error: Array, acceleration: Array, f: Array, u0: Array) -> Array:
    """Eq. (38), ``N = M^-1`` (dynamically consistent), ``u1 = C + G + u0``, the wrench ``f`` in the model:

    ``u = J^T L (a - Jdot qd) + C + G + (I - J^T L J M^-1) u0 - J^T f``, ``L = (J M^-1 J^T)^-1``,

    derived from eq. (37) with ``(M_d J M^-1/2)^+ = M^-1/2 J^T L M_d^-1``. The whole ``J^T f`` is
    handed to the task: a push on the hand does not move the null space. As printed, eq. (38) carries
    eq. (36)'s ``M J^+`` in its drift and null-space terms and drops ``M_d xdd_d``; the derivation from
    eq. (37), which the generic law (eq. 12) reproduces, has ``J^T L`` there."""
    Minv = np.linalg.inv(M)
    L = np.linalg.inv(J @ Minv @ J.T)
    a = acceleration + np.linalg.solve(M_d, f + D_d @ velocity_error + P_d @ error)
    n = M.shape[0]
    return np.asarray(J.T @ L @ (a - drift) + h + (np.eye(n) - J.T @ L @ J @ Minv) @ u0 - J.T @ f)


def hybrid_position_force(M: Array, h: Array, A: Array, b: Array, N: Array, J_phi: Array, lam: Array, u0: Array,
                          reaction: bool = True) -> Array:
    """Eq. (42): the constraint and motion rows ``A qdd = b`` (eqs. 39, 41) and the force through the joint
    space, ``u1 = C + G + u0 + J_phi^T lam`` (eq. 40; ``lam`` the force the robot exerts along the rows
    ``J_phi``, so pressing into a surface of outward unit normal ``n`` with ``F_d`` is ``J_phi = n^T J``,
    ``lam = -F_d``). With ``D = A M^-1 N^-1/2``:

    - ``reaction=False``, eq. (42) as printed, the model without the contact (``F = -(C + G)``):
      ``u = C + G + N^-1/2 D^+ b + N^-1/2 (I - D^+ D) N^1/2 (J_phi^T lam + u0)``. The force is projected on the
      null space of the rows; when they include the constraint (``J_phi`` in the row space of ``A``) and
      ``N = M^-1``, nothing of it is left: the arm does not press.
    - ``reaction=True``, the model in contact (eq. 32 with ``F_C = J_phi^T lam``: the surface pushes back with
      what the robot presses, ``F = -(C + G) - J_phi^T lam``), so ``F + u1 = u0``:
      ``u = C + G + N^-1/2 D^+ b + J_phi^T lam + N^-1/2 (I - D^+ D) N^1/2 u0``. The whole ``J_phi^T lam`` is
      pressed; the surface holds the rows' constraint, so its reaction is ``lam`` (the rows are met with it).
    """
    N_h, N_ih = spd_sqrt(N)
    D = A @ np.linalg.inv(M) @ N_ih
    Dp = pinv(D)
    free = np.eye(M.shape[0]) - Dp @ D
    u = h + N_ih @ Dp @ b
    if reaction:
        return np.asarray(u + J_phi.T @ lam + N_ih @ free @ N_h @ u0)
    return np.asarray(u + N_ih @ free @ N_h @ (J_phi.T @ lam + u0))


# -- any hierarchy without inequalities (floating base) ---------------------------------------


def hierarchy_closed_form(
    cost: Array, reference: Array, equality: tuple[Array, Array] | None, levels: Sequence[TaskLevel], semantics: str
) -> Array:
    """The cascade's answer in closed form, for a :class:`~wbc.cascade.Hierarchy` without inequalities.

    The hard equality ``K x = k`` is eliminated, ``x = x_p + Z y`` with ``x_p = K^+ k`` and ``Z``
    an orthonormal null-space basis of ``K`` (SVD). In ``y`` the cost is
    ``(y - y1)^T H_y (y - y1)`` with ``H_y = Z^T H0 Z`` (SPD when ``H0`` is positive on the null
    space) and each level reads ``E_i Z y = e_i - E_i x_p``; there the fixed-base laws apply with
    ``H_y`` in the place of ``N`` and ``E_i Z`` in the place of ``A M^-1``: Prop. 4 for ``"gauss"``,
    the recursive projector for ``"lexicographic"``.
    """
    n = reference.size
    if equality is None:
        x_p, Z = np.zeros(n), np.eye(n)
    else:
        K, k = equality
        _, s, Vt = np.linalg.svd(K)
        rank = int(np.sum(s > PINV_RCOND * s[0])) if s.size else 0
        x_p = pinv(K) @ k
        Z = Vt[rank:].T
    H_y = Z.T @ cost @ Z
    y1 = np.linalg.solve(H_y, Z.T @ cost @ (reference - x_p))
    _, H_ih = spd_sqrt(H_y)
    rows = [(E @ Z, e - E @ x_p) for E, e in levels]
    if semantics == "gauss":
        y = y1.copy()
        for D, r in reversed(rows):
            Dn = D @ H_ih
            y = y + H_ih @ pinv(Dn) @ (r - D @ y)
    else:
        z = np.zeros(y1.size)
        P = np.eye(y1.size)
        for D, r in rows:
            Dn = D @ H_ih
            DP_pinv = pinv(Dn @ P, scale=float(np.linalg.norm(Dn, 2)))
            z = z + DP_pinv @ (r - D @ y1 - Dn @ z)
            P = P - DP_pinv @ (Dn @ P)
        y = y1 + H_ih @ z
    return np.asarray(x_p + Z @ y)
