"""The floating-base problem: decision variables ``x = (qdd, f)``, the torques eliminated.

No closed form of the paper covers an unactuated base standing on contacts, which is
why the QP exists. The dynamics ``M qdd + h = S^T tau + J_c^T f`` split into the
base rows (the first ``nv - nu``, no torque in them) and the actuated rows, which
give the torques as an affine map of ``x`` (see :class:`Layout`):

.. math:: \\tau(x) = T x + t_0, \\qquad T = [M_a \\;\\; -J_{c,a}^T], \\quad t_0 = h_a

(``_a``: the actuated rows of ``M`` and ``h``, the actuated columns of ``J_c``). Over
``x`` (``nv + nf``) each tick is the :class:`~wbc.cascade.Hierarchy`

- hard equalities: the base rows ``M_b qdd - J_{c,b}^T f = -h_b`` and every contact's
  ``J_c qdd + Jdot_c qd = -K_d v_c``;
- levels: each task's ``A qdd = b`` (zero columns on ``f``);
- cost: ``(tau(x) - tau1)^T N (tau(x) - tau1)``, the metric on the actuated torques
  (see :mod:`wbc.metrics`: ``M^-1`` there is ``S M^-1 S^T``, the inverse inertia seen by
  the actuated joints), plus :data:`REGULARIZATION` ``max(diag T^T N T) (||qdd||^2 + ||f - f_0||^2)``
  so that every QP is strictly convex;
- inequalities: every contact's unilateral and friction-pyramid bounds and, for a sole, its
  contact wrench cone (centre of pressure, yaw moment; :class:`~wbc.contacts.Contact6D`), and
  the torque limits ``|T x + t_0| <= tau_max``; the ``gauss`` cascade imposes them
  at every step (:attr:`~wbc.cascade.Hierarchy.bound_every_level`).

Eliminating ``tau`` leaves the same minimisers as the problem over ``(qdd, tau, f)``
with ``tau`` free, the actuated rows as equalities and the same cost, in a QP of ``nu``
fewer variables and ``nu`` fewer equalities (on Talos 50 variables instead of 82).

``f_0`` is the *static share*: the contact forces that carry the robot at ``qdd = 0``,
the least-norm solution of the base rows ``J_{c,b}^T f = h_b`` weighted by each
contact's ramp ``alpha`` (a contact ramping out carries less, one at ``alpha = 0``
nothing). With gravity compensation on (:meth:`~wbc.Controller.set_joint_space`) the
joint-space reference is ``tau1 = u0 + h_a - J_{c,a}^T f_0``: the torque that, with
``f_0``, holds the robot still. Then a robot at rest on its targets is commanded
``qdd = 0`` for every metric; ``u0 + h_a`` alone would leave out what the contacts
carry, and a coupled metric such as ``S M^-1 S^T`` turns that gap into accelerations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack

from wbc.cascade import Hierarchy, Level
from wbc.contacts import Contact
from wbc.joint_limits import JointLimits
from wbc.qp.kernels import NO_JOINT_LIMITS, NONE, floating_kernels
from wbc.robot import Terms
from wbc.tolerances import REGULARIZATION, STATIC_SHARE_RESIDUAL

Array = npt.NDArray[np.float64]


class ForceTarget(Protocol):
    """What the assembly reads of a force task (:class:`wbc.tasks.ForceTask`): its contact's name and its
    reference force given the contact's static share."""

    contact: str

    def reference(self, static: Array) -> Array: ...


ForceRows = tuple[ForceTarget, float]
"""a force task of a level and its weight"""


@dataclass(frozen=True)
class Layout:
    """Where ``qdd`` and each contact's force sit in ``x``, and the torques ``tau = T x + t_0``."""

    nv: int
    nu: int
    forces: list[tuple[str, slice]]
    T: Array
    t0: Array
    static_forces: Array
    """``f_0``, the static share of the contact forces (see the module docstring), shape ``(nf,)``"""

    @property
    def n(self) -> int:
        return self.nv + int(self.static_forces.size)

    def qdd(self, x: Array) -> Array:
        return x[: self.nv]

    def tau(self, x: Array) -> Array:
        """The actuated torques of ``x`` [N m], shape ``(nu,)``."""
        return np.asarray(self.T.dot(x) + self.t0)

    def force(self, x: Array, name: str) -> Array:
        for key, s in self.forces:
            if key == name:
                return x[s]
        raise KeyError(name)


def static_share(Jc_base: Array, h_base: Array, weights: Array) -> Array:
    """``f_0 = argmin sum_j f_j^2 / w_j`` s.t. ``J_{c,b}^T f = h_b``: ``f_0 = D^1/2 (J_{c,b}^T D^1/2)^+ h_b``,
    ``D = diag(w)``. A support that cannot produce ``h_b`` (one point contact) gets the least-squares share."""
    if Jc_base.shape[0] == 0:
        return np.zeros(0)
    root = np.sqrt(weights)
    B = Jc_base.T * root  # (nv - nu, nf)
    # B^T (B B^T)^-1 h_b, when the support can produce any base wrench (checked by its residual)
    _, y, info = scipy.linalg.lapack.dposv(B @ B.T, h_base)
    if info == 0:
        f = B.T @ y
        r = B @ f - h_base
        if r @ r <= STATIC_SHARE_RESIDUAL * (1.0 + h_base @ h_base):
            return np.asarray(root * f)
    sol, *_ = np.linalg.lstsq(B, h_base, rcond=1e-12)
    return np.asarray(root * sol)


@dataclass(frozen=True)
class Support:
    """What a floating-base tick keeps while its contacts and their bounds stay the same (a changed contact, ramp
    value ``alpha`` or bound makes a new one): where each force sits in ``x``, the static share's weights, and
    the inequality rows that do not move with the state, in the order ``floating_hierarchy`` stacks them
    (force bounds, then the torque rows ``T`` as zeros, then the joint-limit selection ``qdd[v]``)."""

    key: tuple[tuple[str, ...], tuple[float, ...], bool]
    """the contacts' names and ``alpha`` and whether there are torque limits"""
    objects: tuple[object, ...]
    """the contacts, their bound arrays and the joint-limit indices it was made from (compared by identity:
    a contact's bounds are new arrays whenever they change, :meth:`~wbc.contacts.Contact.force_bounds`)"""
    forces: list[tuple[str, slice]]
    weights: Array
    rows: Array
    lows: Array
    highs: Array
    torque: slice | None
    joints: slice | None

    @staticmethod
    def of(contacts: list[tuple[str, Contact, float]], nv: int, nu: int, cap: float, torque: bool,
           joints: npt.NDArray[np.intp] | None, last: Support | None = None) -> Support:
        """The support of ``contacts`` (``(name, contact, alpha)``) with the force-bound ``cap`` [N], torque-limit
        rows if ``torque``, and joint-limit rows on ``qdd[joints]``: ``last`` itself when nothing changed."""
        bounds = [contact.force_bounds(alpha, cap) for _, contact, alpha in contacts]
        if last is not None and last._made_of(contacts, bounds, torque, joints):
            return last
        key = (tuple(name for name, _, _ in contacts), tuple(alpha for _, _, alpha in contacts), torque)
        objects = (*(contact for _, contact, _ in contacts), *bounds, joints)
        forces, weights, start = [], [], nv
        for name, contact, alpha in contacts:
            forces.append((name, slice(start, start + contact.dim)))
            weights.append(np.full(contact.dim, max(alpha, 0.0)))
            start += contact.dim
        n = start
        blocks, lows, highs = [], [], []
        for (C, lo, hi), (_, s) in zip(bounds, forces, strict=True):
            block = np.zeros((C.shape[0], n))
            block[:, s] = C
            blocks.append(block)
            lows.append(lo)
            highs.append(hi)
        m = sum(b.shape[0] for b in blocks)
        torque_rows = slice(m, m + nu) if torque else None
        if torque:
            blocks.append(np.zeros((nu, n)))
            lows.append(np.zeros(nu))
            highs.append(np.zeros(nu))
            m += nu
        joint_rows = None
        if joints is not None:
            joint_rows = slice(m, m + joints.size)
            block = np.zeros((joints.size, n))
            block[np.arange(joints.size), joints] = 1.0
            blocks.append(block)
            lows.append(np.zeros(joints.size))
            highs.append(np.zeros(joints.size))
        rows = np.vstack(blocks) if blocks else np.zeros((0, n))
        low = np.concatenate(lows) if lows else np.zeros(0)
        high = np.concatenate(highs) if highs else np.zeros(0)
        share = np.concatenate(weights) if weights else np.zeros(0)
        for arr in (share, rows, low, high):
            arr.setflags(write=False)  # shared by the ticks (which copy the rows and bounds)
        return Support(key, objects, forces, share, rows, low, high, torque_rows, joint_rows)

    def _made_of(self, contacts: list[tuple[str, Contact, float]], bounds: list[tuple[Array, Array, Array]],
                 torque: bool, joints: npt.NDArray[np.intp] | None) -> bool:
        """Whether this support is the one :meth:`of` would make: the same key, and the same objects by identity."""
        names, alphas, had_torque = self.key
        objects, count = self.objects, len(contacts)
        if len(names) != count or had_torque != torque or objects[-1] is not joints:
            return False
        for i, (name, contact, alpha) in enumerate(contacts):
            if (name != names[i] or alpha != alphas[i] or contact is not objects[i]
                    or bounds[i] is not objects[count + i]):
                return False
        return True


class Assembly(NamedTuple):
    """The state's part of a floating-base tick's hierarchy (:func:`numpy_assembly`)."""

    static_forces: Array
    """``f_0`` (nf,) [N, N m]"""
    T: Array
    """the torque map ``tau = T x + t_0`` (nu, n)"""
    t0: Array
    E: Array
    """the hard rows ``E x = e``: the base rows of the dynamics, then the contacts' motion (nv - nu + nf, n)"""
    e: Array
    cost: Array
    """``T^T N T + eps I`` (n, n), ``eps`` the :data:`REGULARIZATION` of its largest diagonal entry"""
    linear: Array
    """``(N T)^T (tau_1 - t_0)`` with ``eps f_0`` added on the forces (n,)"""


def numpy_assembly(M: Array, h: Array, Jc: Array, drift: Array, N: Array, tau1: Array, weights: Array, nu: int,
                   carry_weight: bool) -> Assembly:
    """The hard rows, the torque map and the cost of the module docstring from the state: ``M``, ``h`` (with the
    external wrenches), the active contacts' stacked Jacobian ``Jc`` (nf, nv) and drift ``Jdot_c qd + K_d v_c``,
    the metric ``N`` on the torques, the joint-space reference ``tau1`` and the static share's ``weights``. The
    cost ``(T x + t0 - tau1)^T N (...) + eps (|qdd|^2 + |f - f0|^2)`` is ``(x - x1)^T H (x - x1) + const`` with
    ``H x1`` the linear term (the cascade reads ``x1`` only so: :meth:`~wbc.cascade.Hierarchy.reference`)."""
    nv, nf = M.shape[0], Jc.shape[0]
    k, n = nv - nu, nv + nf
    f0 = static_share(Jc[:, :k], h[:k], weights)
    T = np.empty((nu, n))
    T[:, :nv] = M[k:]
    T[:, nv:] = -Jc[:, k:].T
    t0 = h[k:].copy()  # h is pinocchio's data.nle: the next tick overwrites it
    if carry_weight and nf:
        tau1 = tau1 + T[:, nv:] @ f0
    # base rows of the dynamics, then the contact motion
    E = np.zeros((k + nf, n))
    E[:k, :nv] = M[:k]
    E[:k, nv:] = -Jc[:, :k].T
    E[k:, :nv] = Jc
    e = np.empty(k + nf)
    np.negative(h[:k], out=e[:k])
    np.negative(drift, out=e[k:])
    NT = N @ T
    cost = T.T @ NT
    eps = REGULARIZATION * float(np.maximum.reduce(cost.diagonal()))
    diagonal = cost.reshape(-1)[:: n + 1]  # (a view: cost is a fresh C-ordered product)
    diagonal += eps
    linear = NT.T @ (tau1 - t0)
    linear[nv:] += eps * f0
    return Assembly(f0, T, t0, E, e, cost, linear)


def assembly(M: Array, h: Array, Jc: Array, drift: Array, N: Array, tau1: Array, weights: Array, nu: int,
             carry_weight: bool) -> Assembly:
    """:func:`numpy_assembly`, in one compiled call where numba runs (:mod:`wbc.qp.compiled_floating`: the same
    floats, bit for bit)."""
    compiled = floating_kernels()
    if compiled is None:
        return numpy_assembly(M, h, Jc, drift, N, tau1, weights, nu, carry_weight)
    nv, nf = M.shape[0], Jc.shape[0]
    k, n = nv - nu, nv + nf
    out = Assembly(np.empty(nf), np.empty((nu, n)), np.empty(nu), np.empty((k + nf, n)), np.empty(k + nf),
                   np.empty((n, n)), np.empty(n))
    answer = compiled.assemble(M, h, Jc, drift, N, tau1, weights, nu, carry_weight, False, *out)
    if answer == compiled.LEAST_SQUARES:  # (one point contact, say: the share of numpy's least squares)
        out.static_forces[:] = static_share(Jc[:, :k], h[:k], weights)
        answer = compiled.assemble(M, h, Jc, drift, N, tau1, weights, nu, carry_weight, True, *out)
    if answer != compiled.SOLVED:  # a metric in a layout numpy copies before its product
        return numpy_assembly(M, h, Jc, drift, N, tau1, weights, nu, carry_weight)
    return out


def padded_level(tasks: Sequence[tuple[tuple[Array, Array], float]], nv: int, n: int) -> tuple[Array, Array]:
    """One level's rows over ``x = (qdd, f)`` (``n`` values, ``nv`` of them ``qdd``): its tasks' ``A`` stacked, each
    scaled by ``sqrt(weight)``, with zero columns on ``f``, and their ``b`` so scaled (one task of weight 1: its
    ``b`` as it is). Written in place, the same floats as stacking the scaled rows and padding them: a task's rows
    in one compiled call where numba runs (:func:`wbc.qp.compiled_floating.pad_rows`; in the tick a numpy
    operation costs three to five of its own time, and a level of two tasks took five of them)."""
    rows = 0
    for (A, _), _ in tasks:
        rows += A.shape[0]
    E = np.zeros((rows, n))  # (half the time of zeroing f's columns)
    if len(tasks) == 1 and tasks[0][1] == 1.0:
        (A, b), _ = tasks[0]
        E[:, :nv] = A
        return E, b
    e = np.empty(rows)
    compiled = floating_kernels()
    start = 0
    for (A, b), weight in tasks:
        stop = start + A.shape[0]
        scale = math.sqrt(weight)
        if compiled is not None:
            try:
                compiled.pad_rows(E, e, start, nv, A, b, scale)
                start = stop
                continue
            except (TypeError, ValueError):  # (not float arrays, or not of the level's shapes: numpy says what)
                pass
        if scale == 1.0:  # (1.0 * x is x)
            E[start:stop, :nv], e[start:stop] = A, b
        else:
            np.multiply(A, scale, out=E[start:stop, :nv])
            np.multiply(b, scale, out=e[start:stop])
        start = stop
    return E, e


def floating_hierarchy(
    terms: Terms,
    task_rows: Sequence[Sequence[tuple[tuple[Array, Array], float]]],
    contacts: list[tuple[str, Contact, float]],
    N: Array,
    tau1: Array,
    torque_limit: Array | None,
    carry_weight: bool = False,
    force_levels: list[list[ForceRows]] | None = None,
    h: Array | None = None,
    joint_limits: JointLimits | None = None,
    dt: float | None = None,
    support: Support | None = None,
) -> tuple[Hierarchy, Layout, Support, list[tuple[Array, Array]]]:
    """The hierarchy of one floating-base tick in ``x = (qdd, f)``, its layout, its :class:`Support`, and each
    level's ``(A, b)`` over ``qdd`` (views of the hierarchy's levels).

    ``task_rows[i]`` are the rows ``(A, b)`` of level ``i``'s motion tasks with their weights (see
    :func:`padded_level`).
    ``contacts`` are ``(name, contact, alpha)``: ``alpha`` in ``[0, 1]`` scales the force bounds
    and the contact's static share. ``carry_weight`` subtracts ``J_{c,a}^T f_0`` from ``tau1``
    (gravity compensation with the contacts carrying the static share). ``force_levels[i]`` are
    the contact-force tasks of level ``i`` with their weights: rows ``sqrt(w) f_c = sqrt(w) f_ref``
    stacked under the level's motion rows (none for a contact not active at this tick). ``h`` is the model's
    ``C + G - sum J^T f_ext`` with the external wrenches (:mod:`wbc.wrenches`); default ``terms.h``.
    ``joint_limits`` bound ``qdd`` over a tick of ``dt`` [s] (:meth:`~wbc.joint_limits.JointLimits.bounds`; ``dt``
    is needed with them).
    ``support``: the previous tick's, reused where the contacts and bounds are the same.
    """
    robot = terms.robot
    nv, nu = robot.nv, robot.nu
    support = Support.of(contacts, nv, nu, robot.weight, torque_limit is not None,
                         None if joint_limits is None else joint_limits.v, support)
    forces = support.forces
    n = forces[-1][1].stop if forces else nv
    nf = n - nv
    Jc, drift = np.empty((nf, nv)), np.empty(nf)
    for (_, contact, _), (_, where) in zip(contacts, forces, strict=True):
        part = slice(where.start - nv, where.stop - nv)
        Jc[part], drift[part] = contact.motion(terms)
    h = terms.h if h is None else h
    f0, T, t0, E, e, cost, linear = assembly(terms.M, h, Jc, drift, N, tau1, support.weights, nu, carry_weight)
    layout = Layout(nv, nu, list(forces), T, t0, f0)  # the tick's own list
    equality = Level(E, e)
    levels = [Level(*padded_level(tasks, nv, n)) for tasks in task_rows]
    task_levels = [(level.E[:, :nv], level.e) for level in levels]
    slices = dict(forces)
    for i, tasks in enumerate(force_levels or []):
        if not tasks:  # (a level of motion tasks only: its rows as they are)
            continue
        rows, rhs = [levels[i].E], [levels[i].e]
        for task, weight in tasks:
            s = slices.get(task.contact)
            if s is None:
                continue
            block = np.zeros((s.stop - s.start, n))
            block[:, s] = np.sqrt(weight) * np.eye(s.stop - s.start)
            rows.append(block)
            rhs.append(np.sqrt(weight) * task.reference(f0[s.start - nv : s.stop - nv]))
        if len(rows) > 1:
            levels[i] = Level(np.concatenate(rows), np.concatenate(rhs))
    inequality = None
    if support.rows.shape[0]:  # contact forces, torque limits, joint limits
        inequality = _inequality(support, T, t0, torque_limit, terms, joint_limits, dt)
    hierarchy = Hierarchy(levels, cost, None, equality, inequality, bound_every_level=True, linear=linear)
    return hierarchy, layout, support, task_levels


def _inequality(support: Support, T: Array, t0: Array, torque_limit: Array | None, terms: Terms,
                joint_limits: JointLimits | None, dt: float | None) -> tuple[Array, Array, Array]:
    """The tick's ``lo <= C x <= hi``: the support's rows and bounds (the tick's own copies), the torque rows
    ``|T x + t_0| <= tau_max`` and the joint limits' bounds on ``qdd`` at the tick's state (one compiled call
    where numba runs: :func:`wbc.qp.compiled_floating.inequality`, the same floats)."""
    torque, joints = support.torque, support.joints
    assert joints is None or (joint_limits is not None and dt is not None), "joint limits need the tick's dt"
    compiled = floating_kernels()
    if compiled is not None:
        rows = support.rows
        C, lo, hi = np.empty(rows.shape), np.empty(rows.shape[0]), np.empty(rows.shape[0])
        limits = NO_JOINT_LIMITS if joint_limits is None else joint_limits.arrays
        compiled.inequality(rows, support.lows, support.highs, T, t0, -1 if torque is None else torque.start,
                            NONE if torque_limit is None else torque_limit, -1 if joints is None else joints.start,
                            terms.q, terms.qd, 0.0 if dt is None else dt, *limits, C, lo, hi)
        return C, lo, hi
    C, lo, hi = support.rows.copy(), support.lows.copy(), support.highs.copy()
    if torque is not None:
        assert torque_limit is not None
        C[torque] = T
        np.subtract(-torque_limit, t0, out=lo[torque])
        np.subtract(torque_limit, t0, out=hi[torque])
    if joints is not None:
        assert joint_limits is not None and dt is not None
        lo[joints], hi[joints] = joint_limits.bounds(terms.q, terms.qd, dt)
    return C, lo, hi
