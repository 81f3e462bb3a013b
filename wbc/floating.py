"""The floating-base problem: decision variables ``x = (qdd, tau, f)``.

No closed form of the paper covers an unactuated base standing on contacts, which is
why the QP exists. Over ``x`` (``nv + nu + nf``) each tick is the :class:`~wbc.cascade.Hierarchy`

- hard equalities: the dynamics ``M qdd + h = S^T tau + J_c^T f`` and every
  contact's ``J_c qdd + Jdot_c qd = -K_d v_c``;
- levels: each task's ``A qdd = b`` (zero columns on ``tau`` and ``f``);
- cost: ``(tau - tau1)^T N (tau - tau1)``, the metric on the actuated torques
  (see :mod:`wbc.metrics`: ``M^-1`` there is ``S M^-1 S^T``, the inverse inertia
  seen by the actuated joints), plus :data:`REGULARIZATION` ``max(diag N) (||qdd||^2 + ||f||^2)``
  so that every QP is strictly convex; ``qdd`` and ``f`` otherwise follow from
  ``tau`` through the equalities;
- inequalities: every contact's unilateral, friction-pyramid and centre-of-pressure
  bounds, and the torque limits.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from wbc.cascade import Hierarchy, Level
from wbc.contacts import Contact
from wbc.robot import Terms

Array = npt.NDArray[np.float64]

#: weight of ``||qdd||^2 + ||f||^2`` in the cost, relative to the largest diagonal entry of ``N``
REGULARIZATION = 1e-8


class Layout(NamedTuple):
    """Where ``qdd``, ``tau`` and each contact's force sit in ``x``."""

    nv: int
    nu: int
    forces: list[tuple[str, slice]]

    @property
    def n(self) -> int:
        return self.nv + self.nu + sum(int(s.stop) - int(s.start) for _, s in self.forces)

    def qdd(self, x: Array) -> Array:
        return x[: self.nv]

    def tau(self, x: Array) -> Array:
        return x[self.nv : self.nv + self.nu]

    def force(self, x: Array, name: str) -> Array:
        for key, s in self.forces:
            if key == name:
                return x[s]
        raise KeyError(name)


def floating_hierarchy(
    terms: Terms,
    task_levels: list[tuple[Array, Array]],
    contacts: list[tuple[str, Contact, float]],
    N: Array,
    tau1: Array,
    torque_limit: Array | None,
    N_inv: Array | None = None,
) -> tuple[Hierarchy, Layout, Array, Array]:
    """The hierarchy of one floating-base tick, its layout, and the contact ``(J_c, drift)`` stacked.

    ``contacts`` are ``(name, contact, alpha)``: ``alpha`` in ``[0, 1]`` scales the force bounds.
    ``N_inv`` is ``N^-1`` if the caller has it (a constant metric's is computed once).
    """
    robot = terms.robot
    nv, nu = robot.nv, robot.nu
    jacobians, drifts, forces = [], [], []
    start = nv + nu
    for name, contact, _ in contacts:
        J, drift_c = contact.motion(terms)
        jacobians.append(J)
        drifts.append(drift_c)
        forces.append((name, slice(start, start + contact.dim)))
        start += contact.dim
    layout = Layout(nv, nu, forces)
    n, nf = layout.n, start - nv - nu
    Jc = np.vstack(jacobians) if jacobians else np.zeros((0, nv))
    drift = np.concatenate(drifts) if drifts else np.zeros(0)
    # dynamics and contact motion
    dyn = np.hstack([terms.M, -robot.S.T, -Jc.T])
    motion = np.hstack([Jc, np.zeros((Jc.shape[0], nu + nf))])
    equality = Level(np.vstack([dyn, motion]), np.concatenate([-terms.h, -drift]))
    levels = [Level(np.hstack([A, np.zeros((A.shape[0], nu + nf))]), b) for A, b in task_levels]
    cost = np.zeros((n, n))
    cost[nv : nv + nu, nv : nv + nu] = N
    # a vanishing weight on qdd and f makes every QP strictly convex (the closed form carries it too)
    eps = REGULARIZATION * float(np.max(np.diag(N)))
    cost[np.arange(nv), np.arange(nv)] = eps
    cost[np.arange(nv + nu, n), np.arange(nv + nu, n)] = eps
    reference = np.zeros(n)
    reference[nv : nv + nu] = tau1
    # inequalities: contact forces, torque limits
    rows, lows, highs = [], [], []
    for (_, contact, alpha), (_, s) in zip(contacts, forces, strict=True):
        C, lo, hi = contact.force_bounds(alpha)
        block = np.zeros((C.shape[0], n))
        block[:, s] = C
        rows.append(block)
        lows.append(lo)
        highs.append(hi)
    if torque_limit is not None:
        block = np.zeros((nu, n))
        block[:, nv : nv + nu] = np.eye(nu)
        rows.append(block)
        lows.append(-torque_limit)
        highs.append(torque_limit)
    inequality = (np.vstack(rows), np.concatenate(lows), np.concatenate(highs)) if rows else None
    # rank checks need an SPD weight; the cost is singular in (qdd, f), so weigh those by 1
    rank_weight = np.eye(n)
    rank_weight[nv : nv + nu, nv : nv + nu] = np.linalg.inv(N) if N_inv is None else N_inv
    hierarchy = Hierarchy(levels, cost, reference, equality, inequality, rank_weight)
    return hierarchy, layout, Jc, drift
