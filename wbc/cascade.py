"""Strict priorities by a cascade, in the two semantics of DESIGN §1, solved exactly on an active set.

A :class:`Hierarchy` is what one tick hands to the solver: over a decision vector ``x`` (the motor command
``u`` on a fixed base, ``(qdd, f)`` on a floating one),

- ``levels``: equalities ``E_i x = e_i``, highest priority FIRST, each the stacked
  (``sqrt(weight)``-scaled) rows of the tasks of that level;
- ``cost, reference``: the metric part ``(x - x1)^T W (x - x1)``, ``W = cost`` SPD; ``cost_factor`` an ``S``
  with ``S S^T = W^-1`` where one is known cheaply (``M`` for ``N = M^-2``, the Cholesky factor of ``M`` for
  ``M^-1``), else it is computed from ``W``;
- ``equality``: hard equalities every solve keeps (e.g. floating-base dynamics and contacts);
- ``inequality``: hard ``l <= C x <= u`` (torque limits, contact forces).

``priority`` means exactly this, once, for both semantics:

``"gauss"`` -- Prop. 4 of the paper. From the lowest level to the highest,
    ``x_sum <- argmin ||x - x_sum||_W`` s.t. level ``i`` only (in the least-squares sense if it cannot be
    met). A higher level enforces its own task and may disturb a lower one, even a compatible one.
    Inequalities bound the command, so they enter the last step (level 0) only; a hierarchy with
    ``bound_every_level`` (the floating base) imposes them at every step.

``"lexicographic"`` -- strict hierarchical least squares. Level ``k`` minimises ``||E_k x - e_k||`` among
    the minimisers of every higher level; what freedom is left is resolved by ``min ||x - x1||_W``. A lower
    level can never degrade a higher one; compatible levels are all achieved.

**How it is solved.** Every step is the exact solve of :mod:`wbc.qp.nullspace` (nested null spaces,
pivoted QR; no iteration), first without the inequalities: when its answer meets them, it is the answer
(a convex problem's unconstrained optimum that is feasible is its optimum). Otherwise the active set is
found by the QP backend (:func:`_working_set`): for each level, from the first that the unconstrained
answer cannot keep, one strictly convex QP, the level's residual plus :data:`~wbc.tolerances.
ACTIVE_SET_REGULARIZATION` of the metric, under the hard rows, the levels above (held at their values)
and the inequalities. The rows at a bound in its answer are the working set ``A``; the exact solve with
those rows held at their bounds is the answer when it meets every inequality: the level at its least-squares
minimum under the constraints, and the metric's choice among its minimisers, to round-off and whatever the
order of the rows. Should it not (the active set of the regularised QP is not that of the exact problem),
the QP's own answer is kept, which meets the constraints and the levels to the regularisation's size, and
the message says so.

The status is :attr:`CascadeStatus.SOLVED` when every level is met: under ``lexicographic`` each level's
residual in the final answer, under ``gauss`` each step's residual of its own level, is within
:data:`~wbc.tolerances.LEVEL_MET` of the level's size; else :attr:`CascadeStatus.LEAST_SQUARES` (a conflict,
a singularity, an active bound that keeps a level from its target). A time budget (``deadline``, an absolute
``time.perf_counter`` time) stops the cascade between steps: :attr:`CascadeStatus.DEADLINE`.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from wbc.errors import check_choice
from wbc.qp.backends import Backend
from wbc.qp.nullspace import (
    EqualitySolution,
    Inconsistent,
    Reducer,
    Reduction,
    Rows,
    row_space,
    solve_equalities,
)
from wbc.qp.problem import QPProblem
from wbc.tolerances import (
    ACTIVE_MULTIPLIER,
    ACTIVE_SET_REGULARIZATION,
    DIVERGED,
    FEASIBILITY,
    HELD_PENALTY,
    INF,
    LEVEL_MET,
    PINV_RCOND,
)

Array = npt.NDArray[np.float64]
Sides = npt.NDArray[np.int8]
"""a working set: per inequality row, +1 held at its upper bound, -1 at its lower bound, 0 free"""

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
    cost_factor: Array | None = None
    bound_every_level: bool = False
    """``gauss``: impose the inequalities at every step, not at the last one only (a floating base:
    its contact cones are physics, and sums with impossible contact forces leave the last step a
    QP far outside its feasible set)"""

    @property
    def n(self) -> int:
        return int(self.reference.size)


    def save(self, path: str | Path) -> None:
        """Write the hierarchy to ``.npz``, to replay a tick with :meth:`load`."""
        arrays: dict[str, Array] = {"cost": self.cost, "reference": self.reference}
        for i, lv in enumerate(self.levels):
            arrays[f"E{i}"], arrays[f"e{i}"] = lv.E, lv.e
        if self.equality is not None:
            arrays["Aeq"], arrays["beq"] = self.equality.E, self.equality.e
        if self.inequality is not None:
            arrays["C"], arrays["l"], arrays["u"] = self.inequality
        if self.cost_factor is not None:
            arrays["cost_factor"] = self.cost_factor
        arrays["n_levels"] = np.array(float(len(self.levels)))
        arrays["bound_every_level"] = np.array(float(self.bound_every_level))
        np.savez(path, **arrays)  # type: ignore[arg-type]

    @staticmethod
    def load(path: str | Path) -> Hierarchy:
        with np.load(path) as f:
            levels = [Level(np.array(f[f"E{i}"]), np.array(f[f"e{i}"])) for i in range(int(f["n_levels"]))]
            eq = Level(np.array(f["Aeq"]), np.array(f["beq"])) if "Aeq" in f else None
            ineq = (np.array(f["C"]), np.array(f["l"]), np.array(f["u"])) if "C" in f else None
            factor = np.array(f["cost_factor"]) if "cost_factor" in f else None
            every = bool(f["bound_every_level"]) if "bound_every_level" in f else False
            return Hierarchy(levels, np.array(f["cost"]), np.array(f["reference"]), eq, ineq, factor, every)


class CascadeStatus(enum.Enum):
    """How a tick was solved."""

    SOLVED = "solved"
    """every level met exactly"""
    LEAST_SQUARES = "least_squares"
    """at least one level met in the least-squares sense (conflict, singularity or active bound)"""
    FAILED = "failed"
    """no answer (a QP failed, the hard rows are inconsistent); the caller must use its fallback"""
    DEADLINE = "deadline"
    """the time budget ran out; the caller must use its fallback"""


class CascadeResult(NamedTuple):
    """``x``; ``status``; the residual ``||E_i x - e_i||`` of every level; QPs solved; a message."""

    x: Array
    status: CascadeStatus
    residuals: Array
    qp_count: int
    message: str


@dataclass
class ActiveSets:
    """Each step's working set of the previous tick (by slot), handed to the backend as its first guess."""

    rows: dict[str, Sides] = field(default_factory=dict)

    def clear(self) -> None:
        self.rows.clear()


class _Deadline(Exception):
    pass


class _Failed(Exception):
    pass


@dataclass
class _Run:
    """Book-keeping of one cascade solve."""

    hierarchy: Hierarchy
    backend: Backend | None
    memory: ActiveSets
    deadline: float | None
    qp_count: int = 0
    met: bool = True
    notes: list[str] = field(default_factory=list)
    reducer: Reducer | None = None

    def check_time(self) -> None:
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise _Deadline

    def reduction(self, x_ref: Array) -> Reduction:
        """The hard equality eliminated (once per tick) and the metric around ``x_ref``."""
        if self.reducer is None:
            h = self.hierarchy
            hard = None if h.equality is None else (h.equality.E, h.equality.e)
            try:
                self.reducer = Reducer(h.cost, hard, h.cost_factor)
            except Inconsistent as exc:
                raise _Failed(str(exc)) from None
        return self.reducer.around(x_ref)

    def exact(self, reduction: Reduction, levels: list[Level], held: Rows | None) -> EqualitySolution:
        """The exact solve (lexicographic among ``levels``) with the rows ``held`` (in ``z``) met first."""
        try:
            return solve_equalities(reduction, levels, "lexicographic", held)
        except Inconsistent as exc:
            raise _Failed(str(exc)) from None

    def step(self, levels: list[Level], x_ref: Array, bounded: bool, slot: str) -> Array:
        """One step of the cascade: ``levels`` (lexicographic among themselves) with the metric around ``x_ref``,
        under the hard rows and, if ``bounded``, the inequalities (see the module docstring)."""
        self.check_time()
        h = self.hierarchy
        reduction = self.reduction(x_ref)
        solution = self.exact(reduction, levels, None)
        if not (bounded and h.inequality is not None) or _within(h.inequality, solution.x):
            self._note_met(levels, solution)
            return solution.x
        if self.backend is None:
            raise _Failed("the inequalities bind and there is no QP backend to find the active set")
        C, lo, hi = h.inequality
        CB, cx = C @ reduction.B, C @ reduction.x0
        active, fallback = self._working_set(reduction, levels, solution, CB, lo - cx, hi - cx, slot)
        held = active != 0
        try:
            exact: EqualitySolution | None = solve_equalities(
                reduction, levels, "lexicographic", (CB[held], np.where(active > 0, hi - cx, lo - cx)[held]))
        except Inconsistent:  # rows the QPs held at different stages that cannot all be held at once
            exact = None
        if exact is not None and _within(h.inequality, exact.x):
            self._note_met(levels, exact)
            return exact.x
        self.notes.append(f"{slot}: the active set the QP found does not hold for the exact problem; the QP's "
                          "answer is kept")
        self.met = False
        return reduction.x0 + reduction.B @ fallback

    def _note_met(self, levels: list[Level], solution: EqualitySolution) -> None:
        with np.errstate(over="ignore", invalid="ignore"):
            for level, residual in zip(levels, solution.residuals, strict=True):
                if not residual <= LEVEL_MET * (1.0 + float(np.linalg.norm(level.e))):
                    self.met = False

    def _working_set(self, reduction: Reduction, levels: list[Level], unconstrained: EqualitySolution, C: Array,
                     lo: Array, hi: Array, slot: str) -> tuple[Sides, Array]:
        """The inequality rows (in ``z``: ``lo <= C z <= hi``) the QP backend puts the answer on: the levels the
        unconstrained answer meets are held at their targets, and one strictly convex QP per other level, in
        order, gives its least-squares value under those above it (held at theirs); then the tie-break QP,
        ``min ||z||`` with every level held at its value, whose active set is returned with its answer (the
        fallback). The working set is every row whose multiplier pushes on its bound in one of these QPs (beyond
        :data:`~wbc.tolerances.ACTIVE_MULTIPLIER` of that QP's largest: not a push of the regularisation
        alone): by complementary slackness such a row is at its bound at every minimiser of that level, the
        final answer among them. Should holding the met levels make a QP infeasible (the inequalities keep one
        of them from its target), every level gets its QP, from the first whose unconstrained answer breaks
        an inequality."""
        met = [_met(lv, unconstrained.x) for lv in levels]
        if any(met) and not all(met):
            try:
                return self._search(reduction, levels, met, C, lo, hi, slot, soften=False)
            except _Failed:
                pass
        first = next(j for j, x in enumerate(unconstrained.prefixes) if not _within(self.hierarchy.inequality, x))
        return self._search(reduction, levels, [j < first for j in range(len(levels))], C, lo, hi, slot,
                            unconstrained.prefixes[first - 1] if first else None)

    def _search(self, reduction: Reduction, levels: list[Level], keep: list[bool], C: Array, lo: Array, hi: Array,
                slot: str, at: Array | None = None, soften: bool = True) -> tuple[Sides, Array]:
        """:meth:`_working_set` with the levels of ``keep`` held at their values at ``at`` (default: their
        targets) and the others searched by QPs; ``soften``: see :meth:`_qp`."""
        held: list[Rows] = []
        d = reduction.B.shape[1]
        working = np.zeros(C.shape[0], dtype=np.int8)
        for j, lv in enumerate(levels):
            D, r = reduction.rows(lv.E, lv.e)
            if keep[j]:
                held.append((D, r if at is None else lv.E @ (at - reduction.x0)))
                continue
            self.check_time()
            H = _least_squares_hessian(D)
            z, pushing = self._qp(H, -D.T @ r, held, C, lo, hi, f"{slot}:{j}", soften)
            working = np.where(working != 0, working, pushing)
            # every level so far held at its value at this answer: one point meets them all (the backend met
            # the earlier ones only to its tolerance; rows of several levels over-determine z)
            held = [(rows, rows @ z) for rows, _ in held] + [(D, D @ z)]
        self.check_time()
        z, pushing = self._qp(np.eye(d), np.zeros(d), held, C, lo, hi, f"{slot}:tie", soften)
        return np.where(working != 0, working, pushing).astype(np.int8), z

    def _qp(self, H: Array, g: Array, held: list[Rows], C: Array, lo: Array, hi: Array, key: str,
            soften: bool = True) -> tuple[Array, Sides]:
        """``min 1/2 z^T H z + g^T z`` s.t. the ``held`` rows (their independent ones) and ``lo <= C z <= hi``,
        normalised, by the backend; its answer and the rows pushing on a bound there (:func:`_pushing`). With
        ``soften``, held rows the backend calls infeasible are held by a penalty instead."""
        assert self.backend is not None
        A, b = _independent_rows(held, H.shape[0])
        problem = _normalised(QPProblem(H, g, A, b, C, lo, hi))
        solution = self.backend.solve(problem, key, None)
        self.qp_count += 1
        if not solution.found and A.shape[0] and soften:
            # held values at a face of the inequalities the backend calls infeasible (a degenerate vertex, or
            # values a tolerance outside): hold them by a penalty instead, HELD_PENALTY times the cost
            weight = HELD_PENALTY * max(float(H.diagonal().max()), float(np.abs(g).max(initial=0.0)), 1.0)
            scale = weight / max(float(np.einsum("ij,ij->i", A, A).max()), 1e-300)
            soft = _normalised(QPProblem(H + scale * A.T @ A, g - scale * A.T @ b, A[:0], b[:0], C, lo, hi))
            solution = self.backend.solve(soft, key + ":soft", None)
            self.qp_count += 1
            problem = soft
        if not solution.found:
            raise _Failed(f"{key}: {self.backend.name} returned {solution.status}")
        return solution.x, _pushing(problem, solution.x, solution.z)


def _met(level: Level, x: Array) -> bool:
    """The level's residual at ``x`` is within :data:`~wbc.tolerances.LEVEL_MET` of its size."""
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.linalg.norm(level.E @ x - level.e)) <= LEVEL_MET * (1.0 + float(np.linalg.norm(level.e)))


def _independent_rows(blocks: list[tuple[Array, Array]], n: int) -> tuple[Array, Array]:
    """The stacked rows of ``blocks``, reduced to a linearly independent subset (pivoted QR, pivots above
    :data:`~wbc.tolerances.PINV_RCOND` of the largest): a QP backend takes no dependent equalities."""
    if not blocks:
        return np.zeros((0, n)), np.zeros(0)
    A = np.vstack([a for a, _ in blocks])
    b = np.concatenate([c for _, c in blocks])
    if A.shape[0] == 0:
        return A, b
    qr, jpvt, _, _, _ = lapack.dgeqp3(np.array(A.T, order="F"))
    pivots = np.abs(np.diagonal(qr))
    rank = int(np.count_nonzero(pivots > PINV_RCOND * pivots[0])) if pivots.size and pivots[0] > 0 else 0
    keep = np.sort(jpvt[:rank] - 1)
    return A[keep], b[keep]


def _normalised(problem: QPProblem) -> QPProblem:
    """The same minimiser, with the cost scaled to a largest curvature of 1 and every constraint row to unit
    norm (the backends' absolute tolerances then read as relative ones; scaling by the slope instead would
    leave a far target's curvature below a backend's singularity test)."""
    H, g, A, b, C, lo, hi = problem
    scale = 1.0 / max(float(H.diagonal().max(initial=0.0)), 1e-300)
    a_norm = _row_norms(A)
    c_norm = _row_norms(C)
    return QPProblem(scale * H, scale * g, A / a_norm[:, None], b / a_norm, C / c_norm[:, None], lo / c_norm,
                     hi / c_norm)


def _row_norms(E: Array) -> Array:
    """Euclidean norm of each row, zero rows counted as 1."""
    norms: Array = np.sqrt(np.einsum("ij,ij->i", E, E))
    norms[norms == 0] = 1.0
    return norms


def _least_squares_hessian(D: Array) -> Array:
    """``D^T D``, made strictly convex on the null space of ``D`` only: ``+ rho (I - V V^T)``, ``V`` the row
    space of ``D``, ``rho`` :data:`~wbc.tolerances.ACTIVE_SET_REGULARIZATION` of its largest curvature. The
    level's own curvature is left as it is (a level mixing weights of 1 and 1e-4 keeps both), and the QP's
    least-squares value is biased only where the constraints couple the two spaces."""
    H = D.T @ D
    d = H.shape[0]
    V = row_space(D)
    if V.shape[1] == d:
        return H
    rho = ACTIVE_SET_REGULARIZATION * max(float(H.diagonal().max(initial=0.0)), 1.0)
    H -= rho * (V @ V.T)
    H.flat[:: d + 1] += rho
    return H


def _pushing(problem: QPProblem, z: Array, multipliers: Array | None) -> Sides:
    """The rows of a QP's answer ``z`` at a bound whose multiplier pushes on it by more than
    :data:`~wbc.tolerances.ACTIVE_MULTIPLIER` of the largest multiplier (+1 upper, -1 lower); without
    multipliers from the backend, the rows at a bound (:func:`_at_bounds`)."""
    at = _at_bounds(problem.C, problem.l, problem.u, z)
    if multipliers is None or multipliers.shape != at.shape:
        return at
    floor = ACTIVE_MULTIPLIER * float(np.max(np.abs(multipliers), initial=0.0))
    return np.asarray(np.where((at > 0) & (multipliers > floor), 1, 0)
                      - np.where((at < 0) & (multipliers < -floor), 1, 0), dtype=np.int8)


def _at_bounds(C: Array, lo: Array, hi: Array, z: Array) -> Sides:
    """The rows of ``C z`` at a finite bound, to 10 :data:`~wbc.tolerances.FEASIBILITY` of ``1 + |C z|``: +1 at
    the upper, -1 at the lower."""
    cz = C @ z
    tol = 10 * FEASIBILITY * (1.0 + np.abs(cz))
    upper = (hi - cz <= tol) & (np.abs(hi) < INF)
    lower = (cz - lo <= tol) & (np.abs(lo) < INF) & ~upper
    return np.asarray(upper.astype(np.int8) - lower.astype(np.int8))


def _hard_rows(h: Hierarchy, active: Sides | None) -> tuple[Array, Array] | None:
    """The hard equality, and the rows of the working set ``active`` held at their bounds."""
    rows, rhs = [], []
    if h.equality is not None:
        rows.append(h.equality.E)
        rhs.append(h.equality.e)
    if active is not None and h.inequality is not None and active.any():
        C, lo, hi = h.inequality
        held = active != 0
        rows.append(C[held])
        rhs.append(np.where(active[held] > 0, hi[held], lo[held]))
    if not rows:
        return None
    return (np.vstack(rows), np.concatenate(rhs)) if len(rows) > 1 else (rows[0], rhs[0])


def _within(inequality: tuple[Array, Array, Array] | None, x: Array) -> bool:
    """``l <= C x <= u`` to :data:`~wbc.tolerances.FEASIBILITY` of ``|C x|`` (True without inequalities)."""
    if inequality is None:
        return True
    C, lo, hi = inequality
    cx = C @ x
    tol = FEASIBILITY * (1.0 + np.abs(cx))
    return not bool(np.any(cx < lo - tol) or np.any(cx > hi + tol))


def solve_cascade(hierarchy: Hierarchy, semantics: str, backend: Backend | None,
                  memory: ActiveSets | None = None, deadline: float | None = None) -> CascadeResult:
    """Solve ``hierarchy`` by the cascade ``semantics`` (``"gauss"`` or ``"lexicographic"``); ``backend``
    finds active sets where the inequalities bind (None: none may bind); ``memory`` keeps each step's working
    set from tick to tick; ``deadline`` an absolute ``time.perf_counter()`` time."""
    check_choice("cascade", semantics, CASCADE_NAMES)
    run = _Run(hierarchy, backend, memory if memory is not None else ActiveSets(), deadline)
    h = hierarchy
    try:
        if semantics == "lexicographic":
            x = run.step(list(h.levels), h.reference, True, "lex")
        else:
            x = h.reference
            for i in reversed(range(len(h.levels))):
                x = run.step([h.levels[i]], x, i == 0 or h.bound_every_level, f"gauss{i}")
            if not h.levels:
                x = run.step([], x, True, "gauss")
    except _Deadline:
        return _failed(h, CascadeStatus.DEADLINE, run, "the time budget ran out")
    except _Failed as exc:
        return _failed(h, CascadeStatus.FAILED, run, str(exc))
    if not np.all(np.isfinite(x)) or float(np.max(np.abs(x), initial=0.0)) > DIVERGED:
        return _failed(h, CascadeStatus.FAILED, run, "non-finite solution")
    with np.errstate(over="ignore", invalid="ignore"):
        residuals = np.array([math.sqrt(float(r @ r)) for r in (lv.E @ x - lv.e for lv in h.levels)])
    status = CascadeStatus.SOLVED if run.met else CascadeStatus.LEAST_SQUARES
    return CascadeResult(x, status, residuals, run.qp_count, "; ".join(run.notes))


def _failed(h: Hierarchy, status: CascadeStatus, run: _Run, message: str) -> CascadeResult:
    return CascadeResult(np.full(h.n, np.nan), status, np.full(len(h.levels), np.nan), run.qp_count, message)
