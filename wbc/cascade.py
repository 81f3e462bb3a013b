"""Strict priorities by a cascade of QPs, in the two semantics of DESIGN §1.

A :class:`Hierarchy` is what one tick hands to the solver: over a decision
vector ``x`` (the motor command ``u`` on a fixed base),

- ``levels``: equalities ``E_i x = e_i``, highest priority FIRST, each the
  stacked (``sqrt(weight)``-scaled) rows of the tasks of that level;
- ``cost, reference``: the metric part ``(x - x1)^T H0 (x - x1)``;
  ``rank_weight``, the SPD weight ``W`` of the rank checks' Gram matrices ``E W E^T``
  (default ``H0^-1``, which the caller may pass when it has it cheaply);
- ``equality``: hard equalities every QP keeps (e.g. floating-base dynamics);
- ``inequality``: hard ``l <= C x <= u`` (e.g. torque limits) on the returned ``x``.

``priority`` means exactly this, once, for both semantics:

``"gauss"`` -- Prop. 4 of the paper. From the lowest level to the highest,
    ``x_sum <- argmin ||x - x_sum||_H0`` s.t. level ``i`` only. A higher level
    enforces its own task and may disturb a lower one, even a compatible one.
    Inequalities bound the command, so they enter the last step (level 0) only; a
    hierarchy with ``bound_every_level`` (the floating base) imposes them at every step.

``"lexicographic"`` -- strict hierarchical least squares. Level ``k`` minimises
    ``||E_k x - e_k||`` among the minimisers of every higher level; what freedom
    is left is resolved by ``min ||x - x1||_H0``. A lower level can never
    degrade a higher one; compatible levels are all achieved.

A level that cannot be met exactly (conflict, singularity, an active
inequality) is met in the least-squares sense: a first QP finds a minimiser
``x*`` of its residual under the constraints kept so far, the level is then
imposed as ``E x = E x*`` and a second QP picks the ``H0``-closest point of
that set (skipped, without inequalities, where the set is one point). Where inequalities are imposed
the first QP carries a vanishing ``H0`` term (:data:`STRICT_CONVEXITY`) that
keeps it strictly convex; the second QP still makes the choice, because the
solvers' tolerances cannot resolve that term (without it the torques of the
same least-squares tick differed by up to 280 % between two runs of Example 2,
with the same level residuals). When a level is full row rank and compatible with the ones kept
before it, the first QP is skipped (checked by a Cholesky factorisation of the
stacked rows' Gram matrix).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.linalg.lapack

from wbc.errors import check_choice
from wbc.qp.backends import Backend
from wbc.qp.problem import QPProblem, QPSolution
from wbc.tolerances import DIVERGED, FEASIBILITY, RANK_TOLERANCE, STRICT_CONVEXITY

Array = npt.NDArray[np.float64]

CASCADE_NAMES = ("gauss", "lexicographic")


class Level(NamedTuple):
    """One priority level: ``E x = e``, ``E`` of shape ``(k, n)``."""

    E: Array
    e: Array


@dataclass
class Hierarchy:
    """The per-tick prioritised problem (see the module docstring)."""

    levels: list[Level]
    cost: Array
    reference: Array
    equality: Level | None = None
    inequality: tuple[Array, Array, Array] | None = None
    rank_weight: Array | None = None
    bound_every_level: bool = False
    """``gauss``: impose the inequalities at every step, not at the last one only (a floating base:
    its contact cones are physics, and sums with impossible contact forces leave the last step a
    QP far outside its feasible set)"""

    @property
    def n(self) -> int:
        return int(self.reference.size)

    def rank_weight_matrix(self) -> Array:
        """The weight of the rank checks: ``rank_weight``, or ``H0^-1`` (computed once)."""
        if self.rank_weight is None:
            self.rank_weight = np.asarray(np.linalg.inv(self.cost))
        return self.rank_weight

    def save(self, path: str | Path) -> None:
        """Write the hierarchy to ``.npz``, to replay a tick with :meth:`load`."""
        arrays: dict[str, Array] = {"cost": self.cost, "reference": self.reference}
        for i, lv in enumerate(self.levels):
            arrays[f"E{i}"], arrays[f"e{i}"] = lv.E, lv.e
        if self.equality is not None:
            arrays["Aeq"], arrays["beq"] = self.equality.E, self.equality.e
        if self.inequality is not None:
            arrays["C"], arrays["l"], arrays["u"] = self.inequality
        if self.rank_weight is not None:
            arrays["rank_weight"] = self.rank_weight
        arrays["n_levels"] = np.array(float(len(self.levels)))
        arrays["bound_every_level"] = np.array(float(self.bound_every_level))
        np.savez(path, **arrays)  # type: ignore[arg-type]

    @staticmethod
    def load(path: str | Path) -> Hierarchy:
        with np.load(path) as f:
            levels = [Level(np.array(f[f"E{i}"]), np.array(f[f"e{i}"])) for i in range(int(f["n_levels"]))]
            eq = Level(np.array(f["Aeq"]), np.array(f["beq"])) if "Aeq" in f else None
            ineq = (np.array(f["C"]), np.array(f["l"]), np.array(f["u"])) if "C" in f else None
            weight = np.array(f["rank_weight"]) if "rank_weight" in f else None
            every = bool(f["bound_every_level"]) if "bound_every_level" in f else False
            return Hierarchy(levels, np.array(f["cost"]), np.array(f["reference"]), eq, ineq, weight, every)


class CascadeStatus(enum.Enum):
    """How a tick was solved."""

    SOLVED = "solved"
    """every level imposed exactly"""
    LEAST_SQUARES = "least_squares"
    """at least one level met in the least-squares sense (conflict, singularity or active limit)"""
    FAILED = "failed"
    """a QP failed; the caller must use its fallback"""


class CascadeResult(NamedTuple):
    """``x``; ``status``; the residual ``||E_i x - e_i||`` of every level; QPs solved; solver message."""

    x: Array
    status: CascadeStatus
    residuals: Array
    qp_count: int
    message: str


_EMPTY = np.zeros(0)
_EMPTY_ROWS: dict[int, Array] = {}


def _empty_rows(n: int) -> tuple[Array, Array]:
    """A ``(0, n)`` block and its ``(0,)`` right-hand side (shared, never written to)."""
    rows = _EMPTY_ROWS.get(n)
    if rows is None:
        rows = _EMPTY_ROWS[n] = np.zeros((0, n))
    return rows, _EMPTY


def _row_norms(E: Array) -> Array:
    """Euclidean norm of each row, zero rows counted as 1."""
    norms: Array = np.sqrt(np.einsum("ij,ij->i", E, E))
    norms[norms == 0] = 1.0
    return norms


def _unit_rows(E: Array, e: Array) -> tuple[Array, Array]:
    """Rows of ``E x = e`` scaled to unit norm (zero rows left as they are)."""
    norms = _row_norms(E)
    return E / norms[:, None], e / norms


def independent_rows(levels: list[Level]) -> list[Level]:
    """A maximal linearly independent subset of the rows of ``levels`` (pivoted QR of the
    stacked ``E^T``), as one level. For a consistent system the solution set is unchanged."""
    E = np.vstack([lv.E for lv in levels])
    e = np.concatenate([lv.e for lv in levels])
    if E.shape[0] == 0:
        return []
    _, R, piv = scipy.linalg.qr(E.T, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rank = int(np.sum(d > RANK_TOLERANCE**0.5 * d[0])) if d.size and d[0] > 0 else 0
    keep = np.sort(piv[:rank])
    return [Level(E[keep], e[keep])]


def full_row_rank(E: Array, W: Array | None = None) -> bool:
    """True when the rows of ``E`` are linearly independent (numerically): the Cholesky factor of
    the Gram matrix ``E W E^T`` exists and its pivots stay above :data:`RANK_TOLERANCE` of its
    largest diagonal entry.

    The cascade passes ``W = H0^-1``: then ``E W E^T = D D^T`` with ``D = A M^-1 N^-1/2``, the
    matrix the closed form pseudo-inverts, so that both judge rank on the same, best-scaled rows.
    """
    k = E.shape[0]
    if k == 0:
        return True
    if k > E.shape[1]:
        return False
    G = E @ E.T if W is None else E @ W @ E.T
    L, info = scipy.linalg.lapack.dpotrf(G, lower=1, clean=0)
    if info != 0:
        return False
    d = L.diagonal()
    return bool(d.min() ** 2 > RANK_TOLERANCE * G.diagonal().max())


@dataclass
class _Run:
    """Book-keeping of one cascade solve."""

    hierarchy: Hierarchy
    backend: Backend
    qp_count: int = 0
    relaxed: bool = False
    failure: str = ""

    def solve(
        self, H: Array, g: Array, eqs: list[Level], slot: str, bounded: bool = True, start: Array | None = None
    ) -> QPSolution | None:
        """One QP: ``min 1/2 x^T H x + g^T x`` s.t. ``eqs``, the hard equality and (if ``bounded``)
        the inequalities; ``start`` a feasible point near the answer, for the backend.

        The problem is normalised before the backend sees it (the cost by its largest diagonal
        entry or gradient entry, every constraint row to unit norm), which leaves the solution
        unchanged and makes the backend's absolute tolerances relative: ``M^-2`` on an arm spans
        six decades, and a far reference makes ``g`` much larger than ``H``.
        """
        h = self.hierarchy
        all_eqs = eqs if h.equality is None else [*eqs, h.equality]
        if len(all_eqs) == 1:
            A, b = _unit_rows(*all_eqs[0])
        elif all_eqs:
            A, b = _unit_rows(np.vstack([lv.E for lv in all_eqs]), np.concatenate([lv.e for lv in all_eqs]))
        else:
            A, b = _empty_rows(h.n)
        if h.inequality is not None and bounded:
            C, lo, hi = h.inequality
            norms = _row_norms(C)
            C, lo, hi = C / norms[:, None], lo / norms, hi / norms
        else:
            C, lo, hi = (*_empty_rows(h.n), _EMPTY)
        # one scalar for the objective: its largest curvature or slope becomes 1 (never <= 0: H is PSD)
        scale = 1.0 / max(float(H.diagonal().max()), float(np.abs(g).max()), 1e-300)
        qp = QPProblem(scale * H, scale * g, A, b, C, lo, hi)
        sol = self.backend.solve(qp, slot, start)
        self.qp_count += 1
        if not sol.found:
            self.failure = f"{slot}: {self.backend.name} returned {sol.status}"
            return None
        return sol

    def bounded(self, bounded: bool) -> bool:
        """Whether a QP asked to be ``bounded`` really has inequalities."""
        return bounded and self.hierarchy.inequality is not None

    def closest(self, x_ref: Array, eqs: list[Level], slot: str, bounded: bool = True) -> Array | None:
        """``argmin ||x - x_ref||_H0`` subject to ``eqs`` and the hierarchy's hard constraints.

        When the equalities (checked independent by the caller) number ``n``, their one
        solution is the answer and a linear solve replaces the QP; with inequalities it must
        also satisfy them, or there is no answer.
        """
        h = self.hierarchy
        all_eqs = eqs if h.equality is None else [*eqs, h.equality]
        if sum(lv.e.size for lv in all_eqs) == h.n:
            A = np.vstack([lv.E for lv in all_eqs]) if len(all_eqs) > 1 else all_eqs[0].E
            b = np.concatenate([lv.e for lv in all_eqs]) if len(all_eqs) > 1 else all_eqs[0].e
            try:
                x: Array = np.linalg.solve(A, b)
            except np.linalg.LinAlgError:  # independent to the rank test's tolerance, yet singular
                self.failure = f"{slot}: the equalities are singular"
                return None
            if bounded and not _within(h.inequality, x):
                self.failure = f"{slot}: the only point of the equalities violates the inequalities"
                return None
            return x
        H0 = h.cost
        sol = self.solve(H0, H0 @ -x_ref, eqs, slot, bounded)
        return None if sol is None else sol.x

    def least_squares(
        self, level: Level, eqs: list[Level], slot: str, x_ref: Array, bounded: bool = True
    ) -> tuple[list[Level], Array] | None:
        """Meet ``level`` as well as possible under ``eqs``: ``min ||E x - e||^2``.

        Where inequalities are imposed, or the backend needs a strictly convex QP, the cost
        gains ``eps ||x - x_ref||_H0^2`` with ``eps`` :data:`STRICT_CONVEXITY` relative, which
        makes ``x*`` unique and, in exact arithmetic, the ``H0``-closest minimiser; at a relative
        weight of 1e-12 the solvers' tolerances do not resolve that choice, which is why
        :func:`_closest_or_unique` makes it by a QP of its own.

        Returns ``eqs + [level]`` re-targeted at the minimiser ``x*`` (``E_j x = E_j x*``),
        stacked as they are: consistent by construction, so that :func:`independent_rows` may
        drop their dependent rows where a QP needs them independent; and ``x*``.
        """
        self.relaxed = True
        E, e = level
        H, g = E.T @ E, -E.T @ e
        if self.bounded(bounded) or self.backend.needs_strictly_convex:
            H0 = self.hierarchy.cost
            eps = STRICT_CONVEXITY * float(np.trace(H)) / float(np.trace(H0))
            H, g = H + eps * H0, g - eps * H0 @ x_ref
        sol = self.solve(H, g, eqs, slot + ":ls", bounded)
        if sol is None:
            return None
        return [Level(lv.E, lv.E @ sol.x) for lv in [*eqs, level]], sol.x


def _level_fits(hierarchy: Hierarchy, level: Level, kept: list[Level]) -> bool:
    """Can ``level`` be imposed exactly beside ``kept`` (and the hard equality)? Yes when the
    stacked rows are independent; that needs no QP, only a small Cholesky factorisation."""
    equality = hierarchy.equality
    if not kept and equality is None:
        return full_row_rank(level.E, hierarchy.rank_weight_matrix())
    rows = [lv.E for lv in kept] + [level.E] + ([equality.E] if equality is not None else [])
    return full_row_rank(np.vstack(rows), hierarchy.rank_weight_matrix())


def solve_cascade(hierarchy: Hierarchy, semantics: str, backend: Backend) -> CascadeResult:
    """Solve ``hierarchy`` by the cascade ``semantics`` (``"gauss"`` or ``"lexicographic"``)."""
    check_choice("cascade", semantics, CASCADE_NAMES)
    run = _Run(hierarchy, backend)
    x = _gauss(run) if semantics == "gauss" else _lexicographic(run)
    if x is None or not np.all(np.isfinite(x)):
        return CascadeResult(
            np.full(hierarchy.n, np.nan), CascadeStatus.FAILED, np.full(len(hierarchy.levels), np.nan),
            run.qp_count, run.failure or "non-finite solution",
        )
    residuals = _residual_norms(hierarchy.levels, x)
    status = CascadeStatus.LEAST_SQUARES if run.relaxed else CascadeStatus.SOLVED
    return CascadeResult(x, status, residuals, run.qp_count, "")


def _residual_norms(levels: list[Level], x: Array) -> Array:
    """``||E_i x - e_i||`` of every level (inf, without an overflow warning, for a diverged ``x``)."""
    residuals = [lv.E @ x - lv.e for lv in levels]
    if all(float(np.abs(r).max(initial=0.0)) < DIVERGED for r in residuals):
        return np.array([math.sqrt(r @ r) for r in residuals])
    with np.errstate(over="ignore"):
        return np.array([math.sqrt(r @ r) for r in residuals])


def _gauss(run: _Run) -> Array | None:
    """Prop. 4, lowest level first. The inequalities bound the command, so they are imposed on the
    last step (the top level) only: the intermediate sums are not commands, and bounding them
    would make the result differ from Prop. 4 even where the final command is within bounds.
    A hierarchy with ``bound_every_level`` (a floating base) imposes them at every step."""
    h = run.hierarchy
    x = h.reference
    for i in reversed(range(len(h.levels))):
        level, slot, bounded = h.levels[i], f"gauss{i}", i == 0 or h.bound_every_level
        fits = _level_fits(h, level, [])
        x_new = run.closest(x, [level], slot, bounded) if fits else None
        if x_new is None:  # rank-deficient, or in conflict with the hard constraints: least squares
            met = run.least_squares(level, [], slot, x, bounded)
            x_new = None if met is None else _closest_or_unique(run, x, *met, slot, bounded)
        if x_new is None:
            return None
        x = x_new
    if not h.levels and h.inequality is not None:
        return run.closest(x, [], "gauss", True)
    return x


def _closest_or_unique(
    run: _Run, x_ref: Array, met: list[Level], x_kept: Array, slot: str, bounded: bool = True
) -> Array | None:
    """``argmin ||x - x_ref||_H0`` on ``met``, the levels re-targeted at ``x_kept`` (stacked, see
    :meth:`_Run.least_squares`): the tie-break among the least-squares minimisers.

    Without inequalities the rows are reduced to independent ones first, and no QP is needed when
    ``n`` remain (``x_kept`` is the only point). With inequalities the QP keeps the stacked rows
    (the active-set guess takes consistent dependent rows by its regularised KKT matrix) and starts
    from the previous tick's active set, or from the bounds active at ``x_kept``, a feasible point
    of it. Its answer is kept only if it meets the re-targeted levels, the hard equality and the
    inequalities as well as ``x_kept`` does (:func:`_keeps`). Should that QP fail (proxsuite calls
    some of these degenerate QPs infeasible: ~5 % of the gauss Example 2 ticks, after ~3 ms), or its
    answer not be kept, ``x_kept`` is still an answer that meets every level as well as possible;
    only the ``H0`` tie-break among its minimisers is lost.
    """
    if run.bounded(bounded):
        h = run.hierarchy
        sol = run.solve(h.cost, h.cost @ -x_ref, met, slot + ":tie", bounded, start=x_kept)
        return sol.x if sol is not None and _keeps(run, met, x_kept, sol.x) else x_kept
    kept = independent_rows(met)
    if sum(lv.E.shape[0] for lv in kept) >= run.hierarchy.n:
        return x_kept
    x = run.closest(x_ref, kept, slot, bounded)
    return x_kept if x is None else x


def _keeps(run: _Run, met: list[Level], x_kept: Array, x: Array) -> bool:
    """``x`` meets the re-targeted levels ``met`` to 1e-9 of their size, and the hard equality and
    the inequalities no worse than ``x_kept`` (plus 1e-9 of their size): the tie-break QP moved
    along the minimisers, not off them (a rescue's answer may break them by ~4e-9)."""
    h = run.hierarchy

    def off(E: Array, e: Array, y: Array) -> float:
        return float(np.max(np.abs(E @ y - e), initial=0.0))

    for lv in met:
        if off(lv.E, lv.e, x) > FEASIBILITY * (1.0 + float(np.max(np.abs(lv.e), initial=0.0))):
            return False
    if h.equality is not None:
        E, e = h.equality
        if off(E, e, x) > off(E, e, x_kept) + FEASIBILITY * (1.0 + float(np.max(np.abs(e), initial=0.0))):
            return False
    return _within(h.inequality, x)


def _within(inequality: tuple[Array, Array, Array] | None, x: Array) -> bool:
    """``l <= C x <= u`` to 1e-9 of ``|C x|`` (True without inequalities)."""
    if inequality is None:
        return True
    C, lo, hi = inequality
    cx = C @ x
    tol = FEASIBILITY * (1.0 + np.abs(cx))
    return not bool(np.any(cx < lo - tol) or np.any(cx > hi + tol))


def _lexicographic_least_squares(run: _Run, kept: list[Level], first: int) -> Array | None:
    """Levels ``first, first+1, ...`` met in the least-squares sense after the exact ones in ``kept``.

    Should a lower level's QP fail, the answer of the levels above it is returned: the
    hierarchy is kept, the lower levels are given up (the status says least squares)."""
    h = run.hierarchy
    x_kept: Array | None = None
    stacked: list[Level] = []
    for i in range(first, len(h.levels)):
        if stacked:  # the next level's QP keeps the ones above exactly, on independent rows
            kept = independent_rows(stacked)
        met = run.least_squares(h.levels[i], kept, f"lex{i}", h.reference)
        if met is None:
            if x_kept is None and kept:  # the exact levels above still hold
                x = run.closest(h.reference, kept, "lex:kept")
                if x is None and first > 0 and h.inequality is not None:
                    # the levels kept exact are incompatible with the inequalities: all in least squares
                    return _lexicographic_least_squares(run, [], 0)
                return x
            return x_kept
        stacked, x_kept = met
    if x_kept is None:
        return run.closest(h.reference, kept, "lex")
    return _closest_or_unique(run, h.reference, stacked, x_kept, "lex")


def _lexicographic(run: _Run) -> Array | None:
    h = run.hierarchy
    kept: list[Level] = []
    for i, level in enumerate(h.levels):
        if not _level_fits(h, level, kept):
            return _lexicographic_least_squares(run, kept, i)
        kept.append(level)
    x = run.closest(h.reference, kept, "lex")
    if x is None and h.inequality is not None:
        # independent levels, made incompatible by the inequalities: every level in least squares
        return _lexicographic_least_squares(run, [], 0)
    return x
