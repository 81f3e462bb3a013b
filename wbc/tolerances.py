"""Every accuracy constant of wbc, in one place, with what it means.

Relative tolerances are fractions of the quantity's own size, as each docstring says. Change one only
with a test that shows why: the QP-equals-closed-form tests, the determinism tests and the reference
torques (``tests/reference``) all rest on them.
"""

from __future__ import annotations

#: singular values below this fraction of the largest count as zero in the oracle's pseudo-inverses;
#: without it the projected matrices of the lexicographic recursion, whose null directions carry
#: round-off of order 1e-15, would be inverted along those directions
PINV_RCOND = 1e-10

#: a stack of rows counts as full row rank when its Gram matrix's Cholesky pivots stay above this
#: fraction of its largest diagonal entry
RANK_TOLERANCE = 1e-12

#: the QP that finds a level's active set minimises its residual plus this fraction (of its largest
#: curvature) of the metric on the level's null space; only its active set is used, the answer is the exact
#: solve on it (1e-4 and above bias which rows bind; 1e-8 and below leave DAQP's dual ill-conditioned)
ACTIVE_SET_REGULARIZATION = 1e-6

#: a row counts as pushing on its bound in an active-set QP when its multiplier exceeds this fraction of
#: the QP's largest multiplier: smaller ones are the regularisation's own pushes
ACTIVE_MULTIPLIER = 1e-3

#: relative weight of the held levels where the backend calls holding them exactly infeasible
HELD_PENALTY = 1e6

#: a level counts as met when its residual is within this fraction of ``1 + |e|`` (else the tick's
#: status is least squares)
LEVEL_MET = 1e-9

#: a bound this large (in magnitude) is no bound: the open side of a one-sided row
INF = 1e19

#: floating base: weight of ``||qdd||^2 + ||f - f_0||^2`` in the cost, relative to the largest diagonal
#: entry of ``T^T N T`` (makes every floating-base QP strictly convex)
REGULARIZATION = 1e-8

#: a point meets a level's equalities, the hard equality and the inequalities when it is off by no more
#: than this fraction of their size (the tie-break's and the inequality checks of the cascade)
FEASIBILITY = 1e-9

#: active set (normalised problem): stationarity, bounds and multiplier signs
KKT_TOLERANCE = 1e-9

#: active set: the KKT point's equalities and active bounds, relative to the largest right-hand side
CONSTRAINT_TOLERANCE = 1e-12

#: active set: ``delta`` of the factorised KKT matrix's ``-delta I`` block (dependent but consistent
#: rows stay solvable; iterative refinement removes its bias)
DUAL_REGULARIZATION = 1e-12

#: the static share's residual ``|J_b^T f - h_b|^2 / (1 + |h_b|^2)`` below which the support carries the
#: robot exactly (else the least-squares share is used)
STATIC_SHARE_RESIDUAL = 1e-18

#: a metric matrix is symmetric when ``max |N - N^T|`` is below this fraction of ``max(1, max |N|)``
SYMMETRY = 1e-10

#: a rotation matrix is orthonormal when ``max |R^T R - I|`` is below this
ORTHONORMALITY = 1e-6

#: a quaternion is a unit quaternion when ``| |q| - 1 |`` is below this
UNIT_QUATERNION = 1e-6

#: a state entry beyond this magnitude (or NaN, inf) is a diverged simulation (its square would overflow)
DIVERGED = 1e150
