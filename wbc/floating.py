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

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack

from wbc.cascade import Hierarchy, Level
from wbc.contacts import Contact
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
        return np.asarray(self.T @ x + self.t0)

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


def floating_hierarchy(
    terms: Terms,
    task_levels: list[tuple[Array, Array]],
    contacts: list[tuple[str, Contact, float]],
    N: Array,
    tau1: Array,
    torque_limit: Array | None,
    carry_weight: bool = False,
    force_levels: list[list[ForceRows]] | None = None,
    h: Array | None = None,
    joint_bounds: tuple[npt.NDArray[np.intp], Array, Array] | None = None,
) -> tuple[Hierarchy, Layout]:
    """The hierarchy of one floating-base tick in ``x = (qdd, f)`` and its layout.

    ``contacts`` are ``(name, contact, alpha)``: ``alpha`` in ``[0, 1]`` scales the force bounds
    and the contact's static share. ``carry_weight`` subtracts ``J_{c,a}^T f_0`` from ``tau1``
    (gravity compensation with the contacts carrying the static share). ``force_levels[i]`` are
    the contact-force tasks of level ``i`` with their weights: rows ``sqrt(w) f_c = sqrt(w) f_ref``
    stacked under the level's motion rows (none for a contact not active at this tick). ``h`` is the model's
    ``C + G - sum J^T f_ext`` with the external wrenches (:mod:`wbc.wrenches`); default ``terms.h``.
    ``joint_bounds`` ``(v, lo, hi)`` bound ``qdd[v]`` (the joint limits, :mod:`wbc.joint_limits`).
    """
    robot = terms.robot
    nv, nu = robot.nv, robot.nu
    k = nv - nu
    jacobians, drifts, forces, weights = [], [], [], []
    start = nv
    for name, contact, alpha in contacts:
        J, drift_c = contact.motion(terms)
        jacobians.append(J)
        drifts.append(drift_c)
        forces.append((name, slice(start, start + contact.dim)))
        weights.append(np.full(contact.dim, max(alpha, 0.0)))
        start += contact.dim
    n, nf = start, start - nv
    Jc = np.vstack(jacobians) if jacobians else np.zeros((0, nv))
    drift = np.concatenate(drifts) if drifts else np.zeros(0)
    M = terms.M
    h = terms.h if h is None else h
    f0 = static_share(Jc[:, :k], h[:k], np.concatenate(weights) if weights else np.zeros(0))
    T = np.empty((nu, n))
    T[:, :nv] = M[k:]
    T[:, nv:] = -Jc[:, k:].T
    t0 = h[k:].copy()  # h is pinocchio's data.nle: the next tick overwrites it
    layout = Layout(nv, nu, forces, T, t0, f0)
    if carry_weight and nf:
        tau1 = tau1 + T[:, nv:] @ f0
    # base rows of the dynamics, then the contact motion
    E = np.zeros((k + nf, n))
    E[:k, :nv] = M[:k]
    E[:k, nv:] = -Jc[:, :k].T
    E[k:, :nv] = Jc
    equality = Level(E, np.concatenate([-h[:k], -drift]))
    levels = []
    for A, b in task_levels:
        padded = np.zeros((A.shape[0], n))  # no columns on f
        padded[:, :nv] = A
        levels.append(Level(padded, b))
    slices = dict(forces)
    for i, tasks in enumerate(force_levels or []):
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
            levels[i] = Level(np.vstack(rows), np.concatenate(rhs))
    # (T x + t0 - tau1)^T N (...) + eps (|qdd|^2 + |f - f0|^2) = (x - x1)^T H (x - x1) + const
    NT = N @ T
    cost = T.T @ NT
    eps = REGULARIZATION * float(cost.diagonal().max())
    cost.flat[:: n + 1] += eps
    linear = NT.T @ (tau1 - t0)
    linear[nv:] += eps * f0
    _, reference, info = scipy.linalg.lapack.dposv(cost, linear)  # cost is SPD (the regularisation)
    if info != 0:
        reference = np.linalg.solve(cost, linear)
    # inequalities: contact forces, torque limits, joint limits
    rows, lows, highs = [], [], []
    for (_, contact, alpha), (_, s) in zip(contacts, forces, strict=True):
        C, lo, hi = contact.force_bounds(alpha, robot.weight)
        block = np.zeros((C.shape[0], n))
        block[:, s] = C
        rows.append(block)
        lows.append(lo)
        highs.append(hi)
    if torque_limit is not None:
        rows.append(T)
        lows.append(-torque_limit - t0)
        highs.append(torque_limit - t0)
    if joint_bounds is not None:
        v, lo, hi = joint_bounds
        block = np.zeros((v.size, n))
        block[np.arange(v.size), v] = 1.0
        rows.append(block)
        lows.append(lo)
        highs.append(hi)
    inequality = (np.vstack(rows), np.concatenate(lows), np.concatenate(highs)) if rows else None
    hierarchy = Hierarchy(levels, cost, reference, equality, inequality, bound_every_level=True)
    return hierarchy, layout
