"""Every accuracy constant of wbc, in one place, with what it means.

Relative tolerances are fractions of the quantity's own size, as each docstring says. Change one only
with a test that shows why: the QP-equals-closed-form tests, the determinism tests and the reference
torques (``tests/reference``) all rest on them.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import numpy.typing as npt

#: pivots or singular values below this fraction of a row block's size count as zero, in the oracle's
#: pseudo-inverses and the exact solve alike: without it the projected matrices of the lexicographic
#: recursion, whose null directions carry round-off of order 1e-15, would be inverted along those directions
PINV_RCOND = 1e-10


#: a held inequality row is released when its multiplier pulls it off its bound, with a part of the gradient
#: (``|mu_i|`` times its row's norm) of more than this fraction of ``1 + |gradient| + the largest part`` (the
#: primal active-set steps of :mod:`wbc.qp.active_set`); at a degenerate vertex, the sign-constrained
#: multipliers of every row at its bound are proved when they meet the gradient to this fraction
DUAL_TOLERANCE = 1e-9

#: the largest number of those steps (exact solves) per cascade step: this plus two per inequality row
ACTIVE_SET_STEPS = 20

#: the start of those steps, where the previous tick's working set does not fit: the backend's QP of the
#: step's weighted levels plus this fraction of their largest curvature times ``||z||^2`` (a guess only)
START_REGULARIZATION = 1e-9

#: a level counts as met when its residual is within this fraction of ``1 + |e|`` (else the tick's
#: status is least squares)
LEVEL_MET = 1e-9

#: a bound this large (in magnitude) is no bound: the open side of a one-sided row
INF = 1e19

#: floating base: weight of ``||qdd||^2 + ||f - f_0||^2`` in the cost, relative to the largest diagonal
#: entry of ``T^T N T`` (makes every floating-base QP strictly convex)
REGULARIZATION = 1e-8

#: a point meets the hard equality and the inequalities when each row is off by no more than this fraction
#: of ``1 +`` the size of its terms, ``|C_i| |x|`` (what round-off in evaluating the row can reach)
FEASIBILITY = 1e-9

Limit = TypeVar("Limit", float, npt.NDArray[np.float64])


def effort_margin(limit: Limit) -> Limit:
    """The largest ``|u|`` [N m] within the effort limit ``limit`` (a number, or one per joint): ``limit`` plus
    :data:`FEASIBILITY` of ``1 + limit`` (round-off past a limit is within it)."""
    return limit + FEASIBILITY * (1.0 + limit)

#: the static share's residual ``|J_b^T f - h_b|^2 / (1 + |h_b|^2)`` below which the support carries the
#: robot exactly (else the least-squares share is used)
STATIC_SHARE_RESIDUAL = 1e-18

#: a metric matrix is symmetric when ``max |N - N^T|`` is below this fraction of ``max(1, max |N|)``
SYMMETRY = 1e-10

#: a rotation matrix is orthonormal when ``max |R^T R - I|`` is below this
ORTHONORMALITY = 1e-6

#: a quaternion is a unit quaternion when ``| |q| - 1 |`` is below this (a robot file's ``q_rest``, and a
#: floating base's state, which is then normalised)
UNIT_QUATERNION = 1e-6

#: a state entry beyond this magnitude (or NaN, inf) is a diverged simulation (its square would overflow)
DIVERGED = 1e150
