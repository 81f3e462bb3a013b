"""Strict priorities by a cascade, in the two semantics of DESIGN §1, solved exactly.

A :class:`Hierarchy` is what one tick hands to the solver: over a decision vector ``x`` (the motor command
``u`` on a fixed base, ``(qdd, f)`` on a floating one),

- ``levels``: equalities ``E_i x = e_i``, highest priority FIRST, each the stacked
  (``sqrt(weight)``-scaled) rows of the tasks of that level;
- ``cost, reference``: the metric part ``(x - x1)^T W (x - x1)``, ``W = cost`` SPD (``x1`` given, or as the
  linear term ``W x1``); ``cost_factor`` an ``S``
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

**How it is solved.** Every step is the exact solve of :mod:`wbc.qp.nullspace` (the hard equality eliminated,
the metric factored on its solutions, nested null spaces by pivoted QR; no iteration), first without the
inequalities: when its answer meets them it is the answer (a convex problem's unconstrained optimum that is
feasible is its optimum), and no QP runs. Where they bind, the primal active-set steps of
:mod:`wbc.qp.active_set` (exact solves with a working set of rows held at their bounds, a ratio test, and
each stage's multipliers, the stages proved optimal frozen) go from a feasible point to the lexicographic
optimum, proved by the KKT conditions of every stage. Where the previous tick's step ended on a working set,
the exact answer with it held is tried first, before the unconstrained one: for a step of one level first from
the level's own factorisation, where its null space alone meets the held rows (:mod:`wbc.qp.level_start`:
proved there, it is the step's answer, one QR of the level where the general held start makes three), and
otherwise in general, starting the steps where it is feasible (they release the rows that no longer bind);
else, where the unconstrained answer leaves the bounds,
one QP of the backend (DAQP by default) of the step's levels, weighted and regularised, in the coordinates
where the metric is the identity, is the start: a guess of the working set, which the steps prove or
correct. The answer is thus a function of the problem alone, whatever the order of its rows, the start and
the backend, up to round-off (the last stage, the metric, is strictly convex).

The status is :attr:`CascadeStatus.SOLVED` when every level is met: under ``lexicographic`` each level's
residual in the final answer, under ``gauss`` each step's residual of its own level, is within
:data:`~wbc.tolerances.LEVEL_MET` of the level's size; else :attr:`CascadeStatus.LEAST_SQUARES` (a conflict,
a singularity, an active bound that keeps a level from its target). A time budget (``deadline``: a tick's
:class:`~wbc.budget.TickClock`, or an absolute ``time.perf_counter`` time) stops the cascade before a step,
a QP start or an active-set step that would pass it (:mod:`wbc.budget`): :attr:`CascadeStatus.DEADLINE`.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from itertools import accumulate, pairwise
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from wbc.budget import TickClock, WorkClock
from wbc.errors import check_choice
from wbc.qp.active_set import CLEAR_RANK, NO_NULL, Reading, Sides, at_bounds, held_rows, independent, polish
from wbc.qp.backends import Backend
from wbc.qp.kernels import NO_ROWS, NONE, floating_kernels
from wbc.qp.level_start import level_start
from wbc.qp.nullspace import (
    EqualitySolution,
    Inconsistent,
    Reducer,
    Reduction,
    Rows,
    StackedRows,
    divisor_norms,
    identity,
    norm,
    row_norms,
    row_scale,
    solve_equalities,
    stack_rows,
)
from wbc.qp.problem import QPProblem
from wbc.tolerances import ACTIVE_SET_STEPS, DIVERGED, FEASIBILITY, LEVEL_MET, START_REGULARIZATION

Array = npt.NDArray[np.float64]

Start = tuple[Array, Sides, bool, bool, Reading | None]
"""a start of the active-set steps: ``z``, the rows held, whether ``z`` is the exact answer with them held (they are
independent), whether it is proved optimal, and where a held row pulls there, that reading (made with it)"""

CASCADE_NAMES = ("gauss", "lexicographic")


class Level(NamedTuple):
    """One priority level: ``E x = e``, ``E`` of shape ``(k, n)``."""

    E: Array
    e: Array


@dataclass
class Hierarchy:
    """The per-tick prioritised problem (see the module docstring). The reference ``x1`` is given, or (None)
    solved from :attr:`linear` when it is first read: the cascade reads only ``W x1`` where there is a hard
    equality, and then solves nothing with ``W`` (:meth:`~wbc.qp.nullspace.Reducer.minimising`)."""

    levels: list[Level]
    cost: Array
    given_reference: Array | None
    """``x1``, or None: ``W^-1`` :attr:`linear`"""
    equality: Level | None = None
    inequality: tuple[Array, Array, Array] | None = None
    cost_factor: Array | None = None
    bound_every_level: bool = False
    """``gauss``: impose the inequalities at every step, not at the last one only (a floating base:
    its contact cones are physics, and sums with impossible contact forces leave the last step a
    QP far outside its feasible set)"""
    linear: Array | None = None
    """``W x1``, the cost's linear term, where the builder has it (it must, without :attr:`given_reference`)"""

    @property
    def n(self) -> int:
        return int(self.cost.shape[0])

    @property
    def reference(self) -> Array:
        """``x1`` [units of ``x``], solved from ``W x1 = linear`` (Cholesky) the first time, if not given."""
        reference = self.given_reference
        if reference is None:
            assert self.linear is not None, "a hierarchy needs its reference or the cost's linear term"
            _, x, info = lapack.dposv(self.cost, self.linear)  # W is SPD
            reference = self.given_reference = np.asarray(x if info == 0 else np.linalg.solve(self.cost, self.linear))
        return reference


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
    """Each step's final working set of the previous tick (by slot): the next tick's first start; and the working
    set whose level start (:mod:`wbc.qp.level_start`) was declined last (by slot): while the step starts from the
    same one, the general held start runs at once (a level start declined is most often declined again on the
    next tick with the same rows: on the Talos work 752 of 785 times)."""

    rows: dict[str, Sides] = field(default_factory=dict)
    declined: dict[str, bytes] = field(default_factory=dict)

    def clear(self) -> None:
        self.rows.clear()
        self.declined.clear()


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
    clock: TickClock | None
    qp_count: int = 0
    met: bool = True
    notes: list[str] = field(default_factory=list)
    reducer: Reducer | None = None
    bounds_in_z: Array | None = None
    """``C B``: the inequality rows in the reduction's ``z`` (``B`` is the tick's, whatever the step's reference)"""
    row_norms: Array | None = None
    """``|C_i|`` of the inequality rows in ``x`` (the feasibility test's scale), once a tick"""
    row_norms_in_z: Array | None = None
    """``|(C B)_i|``, once a tick"""

    def check_time(self, site: str) -> None:
        """Checkpoint ``site`` of the tick's budget (:mod:`wbc.budget`): stop where the work after it would pass."""
        if self.clock is not None and not self.clock.go_on(site):
            raise _Deadline

    def _check_active_set_step(self) -> None:
        self.check_time("active-set step")

    def allow(self, most: int) -> int:
        """The checkpoint before up to ``most`` active-set steps in one compiled call
        (:class:`~wbc.qp.active_set.StepBudget`): how many fit in the tick's budget, each as long as the longest
        of the last such calls' steps (a checkpoint of its own: a step in Python, with its glue, is longer);
        stops where none does."""
        if self.clock is None:
            return most
        fits = self.clock.steps("compiled active-set steps", most)
        if not fits:
            raise _Deadline
        return fits

    def ran(self, steps: int) -> None:
        if self.clock is not None:
            self.clock.ran(steps)

    def reduction(self, x_ref: Array | None) -> Reduction:
        """The hard equality eliminated (once per tick) and the metric around ``x_ref`` (None: the hierarchy's
        reference, read as ``W x1`` where it has that and a hard equality)."""
        h = self.hierarchy
        if self.reducer is None:
            hard = None if h.equality is None else (h.equality.E, h.equality.e)
            try:
                self.reducer = Reducer(h.cost, hard, h.cost_factor, h.linear)
            except Inconsistent as exc:
                raise _Failed(str(exc)) from None
        if x_ref is None:
            if h.linear is not None and self.reducer.hard:
                return self.reducer.minimising(h.linear)
            x_ref = h.reference
        return self.reducer.around(x_ref)

    def step(self, levels: list[Level], x_ref: Array | None, bounded: bool, slot: str) -> Array:
        """One step of the cascade: ``levels`` (lexicographic among themselves) with the metric around ``x_ref``
        (None: the hierarchy's reference), under the hard rows and, if ``bounded``, the inequalities (see the
        module docstring).

        Where the previous tick left a working set, the exact answer with it held comes first: for one level,
        from the level's own factorisation where the held rows leave the level alone (:mod:`wbc.qp.level_start`:
        proved optimal there, it is the step's answer); else if it is within the bounds it starts the active-set
        steps (which release what no longer binds, down to the unconstrained answer); else, and without a working
        set, the unconstrained answer, and a QP start where that is outside the bounds."""
        self.check_time("cascade step")
        h = self.hierarchy
        reduction = self.reduction(x_ref)
        rows = [(lv.E, lv.e) for lv in levels]
        inequality = h.inequality if bounded else None
        previous = self.memory.rows.get(slot) if inequality is not None else None
        start: Start | None = None
        nulls: tuple[Array, ...] = ()
        stacked = None  # the blocks for the compiled kernels, once the bounds bind
        blocks: list[Rows] | None = None  # in z, once for every solve of the step
        held_first = inequality is not None and previous is not None and previous.shape == inequality[1].shape \
            and np.count_nonzero(previous) > 0  # (a quarter of ndarray.any's time)
        met: bool | None = None  # whether the levels are met at the start's z, where the compiled call says
        level_null = NO_NULL  # the level's null space, where a declined level start made it
        if held_first and len(rows) == 1:  # (one level: its own factorisation first, where the held rows allow)
            assert inequality is not None and previous is not None
            rows_held = previous.tobytes()
            if self.memory.declined.get(slot) != rows_held:
                tried = level_start(*rows[0], reduction.B, reduction.x0, *inequality, self._x_norms(), previous)
                if tried.proved:
                    self.memory.rows[slot] = tried.working
                    self._note_met(levels, [(tried.D, tried.r)], tried.z)
                    return tried.x
                self.memory.declined[slot] = rows_held
                previous, level_null = tried.working, tried.null  # (with the rows its answers passed held)
        if held_first:  # (the step's work in z and the first try in one compiled call, where it runs)
            assert inequality is not None and previous is not None
            prepared = self._held_step(rows, reduction, inequality, previous, level_null)
            if prepared is not None:
                blocks, (C, lo, hi), stacked, start, met = prepared
        if blocks is None and held_first:
            assert inequality is not None and previous is not None
            blocks = [reduction.rows(E, e) for E, e in rows]
            C, lo, hi = self._in_z(inequality, reduction)
            stacked = _stacked(blocks)
            start = self._held_start(reduction, blocks, C, lo, hi, previous, self._z_norms(), stacked)
        if start is None:
            free = self._free_step(rows, reduction, inequality) if blocks is None else None
            if free is not None:  # (the unconstrained answer and its tests in one compiled call)
                solution, blocks, within, met = free
            else:
                if blocks is None:
                    blocks = [reduction.rows(E, e) for E, e in rows]
                try:
                    solution = solve_equalities(reduction, rows, "lexicographic", blocks=blocks)
                except Inconsistent as exc:
                    raise _Failed(str(exc)) from None
                within = inequality is None or _within(inequality, solution.x, self._x_norms())
                met = None
            if within:
                self.memory.rows.pop(slot, None)
                if met is None:
                    self._note_met(levels, blocks, solution.z)
                else:
                    self.met = self.met and met
                return solution.x
            assert inequality is not None
            met = None  # (the unconstrained answer's: not the start's)
            C, lo, hi = self._in_z(inequality, reduction)
            nulls = solution.nulls  # (the levels' own null spaces, whatever the start: the steps read them)
            if stacked is None:
                stacked = _stacked(blocks)
            if previous is None or not previous.any():  # before a QP: the rows the answer passes, held
                passed = _passed((C, lo, hi), solution.z, self._z_norms())
                start = self._held_start(reduction, blocks, C, lo, hi, passed, self._z_norms(), stacked, tries=1)
            if start is None:
                start = (*self._qp_start(reduction, blocks, C, lo, hi, slot), False, None)
        z, working, exact, proved, read = start
        assert blocks is not None
        steps = ACTIVE_SET_STEPS + 2 * lo.size
        try:
            polished = polish(reduction, blocks, C, lo, hi, z, working, steps, self._check_active_set_step, exact,
                              nulls, self._z_norms(), stacked, proved, self, read, level_null)
        except Inconsistent as exc:
            raise _Failed(f"{slot}: {exc}") from None
        # the next tick's held start. Where a stage was frozen, the working set pins z only with the frozen rows;
        # the rows at their bound at z (the dependent ones left out) pin it by themselves (at the optimum every
        # stage is stationary on them), unless two are nearly dependent: then that held start fails, and a QP
        # start follows as without it
        self.memory.rows[slot] = independent(C, at_bounds(C, lo, hi, polished.z)) if polished.frozen \
            else polished.working
        x: Array = reduction.x0 + reduction.B.dot(polished.z)
        if not polished.optimal:
            self.notes.append(f"{slot}: {steps} active-set steps did not prove the answer optimal; the last "
                              "feasible point is kept")
            self.met = False
        if met is not None and start is not None and polished.z is start[0]:  # (read with the start)
            self.met = self.met and met
        else:
            self._note_met(levels, blocks, polished.z)
        return x

    def _held_step(self, rows: list[Rows], reduction: Reduction, inequality: tuple[Array, Array, Array],
                   previous: Sides, level_null: Array) -> tuple[list[Rows], tuple[Array, Array, Array], StackedRows,
                                                                Start | None, bool | None] | None:
        """The levels ``rows`` in ``z``, the bounds in ``z``, the levels stacked and :meth:`_held_start` from the
        rows ``previous``, its first try in one compiled call with the rest
        (:func:`wbc.qp.compiled_floating.held_step`, the same floats), and whether the levels are met at the first
        try's answer (:meth:`_note_met`; None where a later try answers); None where that call does not run (no
        kernels or no levels, an operand numpy would copy): the caller's steps then make them. ``level_null``: the
        level's null space where a declined level start made it (the proof reads it: the same floats), else no
        rows."""
        compiled = floating_kernels()
        if compiled is None or not compiled.EINSUM_ROWS or not rows:
            return None
        at = [0, *accumulate(E.shape[0] for E, _ in rows)]
        ends = np.array(at, dtype=np.int64)
        if len(rows) == 1:
            E, e = rows[0]
        else:
            E, e = np.concatenate([E for E, _ in rows]), np.concatenate([e for _, e in rows])
        C, lo, hi = inequality
        known = self.bounds_in_z is not None and self.row_norms_in_z is not None
        status, rank, z, passed, D, r, scales, CB, norms, low, high, met, stage, row, N = compiled.held_step(
            E, e, ends, reduction.B, reduction.x0, C, lo, hi, self.bounds_in_z if known else NO_ROWS,
            self.row_norms_in_z if known else NONE, previous, CLEAR_RANK, level_null)
        if status == compiled.NOT_BLASABLE:
            return None
        if not known:
            self.bounds_in_z, self.row_norms_in_z = CB, norms
        blocks = [(D, r)] if len(rows) == 1 else [(D[a:b], r[a:b]) for a, b in pairwise(at)]
        bounds, stacked = (CB, low, high), StackedRows(D, r, ends, scales)
        start: Start | None = None
        if status in (compiled.SOLVED, compiled.PROVED):  # (as _held_start's first try answers)
            start = (z, previous.copy(), rank == np.count_nonzero(previous), status == compiled.PROVED,
                     (stage, row, N) if stage >= 0 else None)
            return blocks, bounds, stacked, start, met
        if status == compiled.PASSED:
            start = self._held_start(reduction, blocks, CB, low, high, np.where(previous != 0, previous, passed),
                                     norms, stacked, tries=1, level_null=level_null)
        elif status != compiled.INCONSISTENT:  # (shapes held_start leaves to numpy: its tries from the start)
            start = self._held_start(reduction, blocks, CB, low, high, previous, norms, stacked, level_null=level_null)
        return blocks, bounds, stacked, start, None

    def _free_step(self, rows: list[Rows], reduction: Reduction, inequality: tuple[Array, Array, Array] | None
                   ) -> tuple[EqualitySolution, list[Rows], bool, bool] | None:
        """The unconstrained answer of one level ``rows`` (:func:`solve_equalities`), the level in ``z``, whether the
        answer is within the bounds (:func:`_within`) and whether it meets the level (:meth:`_note_met`), in one
        compiled call (:func:`wbc.qp.compiled_floating.free_step`, the same floats); None where that call does not
        run (no kernels, no bounds, several levels, shapes it leaves to numpy)."""
        compiled = floating_kernels()
        if compiled is None or not compiled.EINSUM_ROWS or inequality is None or len(rows) != 1:
            return None
        C, lo, hi = inequality
        if self.row_norms is None and not C.flags.c_contiguous:
            self.row_norms = row_norms(C)
        E, e = rows[0]
        status, x, z, D, r, _, norms, within, met = compiled.free_step(
            E, e, reduction.B, reduction.x0, C, lo, hi, NONE if self.row_norms is None else self.row_norms)
        if status != compiled.SOLVED:
            return None
        if self.row_norms is None:
            self.row_norms = norms
        return EqualitySolution(x, z, (identity(z.size),)), [(D, r)], within, met

    def _in_z(self, inequality: tuple[Array, Array, Array], reduction: Reduction) -> tuple[Array, Array, Array]:
        """``lo <= C x <= hi`` in the reduction's ``z``: ``lo - C x0 <= C B z <= hi - C x0`` (``C B`` once a tick)."""
        C, lo, hi = inequality
        if self.bounds_in_z is None:
            self.bounds_in_z = C @ reduction.B
        cx = C @ reduction.x0
        return self.bounds_in_z, lo - cx, hi - cx

    def _x_norms(self) -> Array:
        if self.row_norms is None:
            inequality = self.hierarchy.inequality
            assert inequality is not None
            self.row_norms = row_norms(inequality[0])
        return self.row_norms

    def _z_norms(self) -> Array:
        if self.row_norms_in_z is None:
            assert self.bounds_in_z is not None
            self.row_norms_in_z = row_norms(self.bounds_in_z)
        return self.row_norms_in_z

    @staticmethod
    def _held_start(reduction: Reduction, blocks: list[Rows], C: Array, lo: Array, hi: Array,
                    previous: Sides, norms: Array, stacked: StackedRows | None, tries: int = 2,
                    level_null: Array = NO_NULL) -> Start | None:
        """The exact answer with the rows ``previous`` held (the previous tick's working set), where it is within
        the bounds (no QP at all); else the same with the rows it passes held too, at the bound they pass, up to
        ``tries`` solves in all (a bound that came to bind since the last tick is most often the one that is
        missing); None when none is within them. Answers the :data:`Start`: ``z``, the rows held, whether they
        are independent (the answer is then exact), whether it is proved optimal already (the compiled kernel reads
        the stages' multipliers at once, as :func:`~wbc.qp.active_set.polish` would) and that reading where a held
        row pulls. ``stacked``: ``blocks`` for the compiled kernels (None: numpy's path); ``level_null``: the first
        level's null space where a declined level start made it (the compiled proof reads it: the same floats)."""
        held = previous
        compiled = floating_kernels() if stacked is not None else None
        for _ in range(tries):
            fused = compiled is not None and compiled.EINSUM_ROWS
            if fused:  # the try and the proof in one call (the same floats)
                assert compiled is not None and stacked is not None
                status, rank, z, passed, stage, row, N = compiled.held_start(C, lo, hi, held, norms, *stacked,
                                                                             CLEAR_RANK, level_null)
                if status == compiled.INCONSISTENT:
                    return None
                if status in (compiled.SOLVED, compiled.PROVED):
                    return (z, held.copy(), rank == np.count_nonzero(held), status == compiled.PROVED,
                            (stage, row, N) if stage >= 0 else None)
                if status == compiled.PASSED:
                    held = np.where(held != 0, held, passed)
                    continue
            H, h = held_rows(C, lo, hi, held)
            solved = False
            if compiled is not None and not fused:  # the solve and the test in one compiled call (the same floats)
                assert stacked is not None
                status, rank, z, passed = compiled.held_solve(H, h, divisor_norms(H), *stacked, C, lo, hi, norms)
                if status == compiled.INCONSISTENT:
                    return None
                solved = status == compiled.SOLVED
            if not solved:  # (no kernel, or shapes it leaves to numpy)
                try:
                    again = solve_equalities(reduction, (), "lexicographic", (H, h), blocks=blocks)
                except Inconsistent:
                    return None
                z, rank, passed = again.z, again.held_rank, _passed((C, lo, hi), again.z, norms)
            if not passed.any():
                return z, held.copy(), rank == np.count_nonzero(held), False, None  # exact if independent
            held = np.where(held != 0, held, passed)
        return None

    def _qp_start(self, reduction: Reduction, blocks: list[Rows], C: Array, lo: Array, hi: Array,
                  slot: str) -> tuple[Array, Sides, bool]:
        """A feasible point and working set to start the active-set steps from: the QP backend's answer to the
        step's levels weighted ``1, 1e-3, 1e-6, ...`` (each scaled to unit size) plus ``1e-9 ||z||^2``, with the
        rows at a bound there. A guess only: the steps prove or correct it."""
        if self.backend is None:
            raise _Failed("the inequalities bind and there is no QP backend to find a feasible point")
        self.check_time("QP start")
        d = reduction.B.shape[1]
        H, g = np.zeros((d, d)), np.zeros(d)
        for k, (D, r) in enumerate(blocks):
            w = 1e-3**k / max(row_scale(D) ** 2, 1e-300)
            H += w * (D.T @ D)
            g -= w * (D.T @ r)
        H += START_REGULARIZATION * max(float(H.diagonal().max(initial=0.0)), 1.0) * np.eye(d)
        problem = _normalised(QPProblem(H, g, np.zeros((0, d)), np.zeros(0), C, lo, hi))
        solution = self.backend.solve(problem, f"{slot}:start", None)
        self.qp_count += 1
        if not solution.found:
            raise _Failed(f"{slot}: {self.backend.name} returned {solution.status}")
        return solution.x, at_bounds(C, lo, hi, solution.x), False

    def _note_met(self, levels: list[Level], blocks: list[Rows], z: Array) -> None:
        """Whether each level is met at the step's answer ``z``: its residual ``||D z - r||`` (``||E x - e||`` in
        ``z``) within :data:`~wbc.tolerances.LEVEL_MET` of ``1 + ||e||`` (a level a compiled call where the kernels
        run and the rows are C-ordered, as the tick's: :func:`wbc.qp.compiled_floating.level_met`, the same floats,
        without ``np.errstate``)."""
        compiled = floating_kernels()
        if compiled is not None and all(D.flags.c_contiguous for D, _ in blocks):  # (@ is .dot there)
            try:
                for level, (D, r) in zip(levels, blocks, strict=True):
                    if not compiled.level_met(D, r, z, level.e):
                        self.met = False
                return
            except (TypeError, ValueError):  # (numpy's, below, for other arrays; a level found not met stays so)
                pass
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged state: inf residuals, no warning
            for level, (D, r) in zip(levels, blocks, strict=True):
                if not norm(D.dot(z) - r) <= LEVEL_MET * (1.0 + norm(level.e)):
                    self.met = False


def _normalised(problem: QPProblem) -> QPProblem:
    """The same minimiser, with the cost scaled to a largest curvature of 1 and every constraint row to unit
    norm (the backends' absolute tolerances then read as relative ones)."""
    H, g, A, b, C, lo, hi = problem
    scale = 1.0 / max(float(H.diagonal().max(initial=0.0)), 1e-300)
    a_norm = divisor_norms(A)
    c_norm = divisor_norms(C)
    return QPProblem(scale * H, scale * g, A / a_norm[:, None], b / a_norm, C / c_norm[:, None], lo / c_norm,
                     hi / c_norm)


def _stacked(blocks: list[Rows]) -> StackedRows | None:
    """``blocks`` stacked for the compiled kernels (:func:`~wbc.qp.nullspace.stack_rows`), None where they do not
    run or there are no levels."""
    return stack_rows(blocks) if blocks and floating_kernels() is not None else None


def _passed(inequality: tuple[Array, Array, Array], x: Array, norms: Array) -> Sides:
    """The rows whose bound ``x`` passes, by more than :data:`~wbc.tolerances.FEASIBILITY` of ``1 + |C_i| |x|``
    (``norms`` the ``|C_i|``): +1 the upper one, -1 the lower one, 0 within both."""
    C, lo, hi = inequality
    cx = C @ x
    tol = norms * norm(x)
    tol += 1.0
    tol *= FEASIBILITY  # FEASIBILITY (1 + |C_i| |x|), in place
    return np.asarray((cx > hi + tol).astype(np.int8) - (cx < lo - tol).astype(np.int8))


def _within(inequality: tuple[Array, Array, Array], x: Array, norms: Array) -> bool:
    """``l <= C x <= u`` to the tolerance of :func:`_passed`."""
    return not _passed(inequality, x, norms).any()


def solve_cascade(hierarchy: Hierarchy, semantics: str, backend: Backend | None,
                  memory: ActiveSets | None = None, deadline: TickClock | float | None = None) -> CascadeResult:
    """Solve ``hierarchy`` by the cascade ``semantics`` (``"gauss"`` or ``"lexicographic"``); ``backend``
    finds a feasible start where the inequalities bind (None: none may bind); ``memory`` keeps each step's
    working set from tick to tick; ``deadline`` the tick's :class:`~wbc.budget.TickClock`, or an absolute
    ``time.perf_counter()`` time (a clock without estimates: the cascade stops once it has passed)."""
    check_choice("cascade", semantics, CASCADE_NAMES)
    if deadline is not None and not isinstance(deadline, TickClock):
        now = time.perf_counter()
        deadline = WorkClock().tick(now, deadline - now)
    run = _Run(hierarchy, backend, memory if memory is not None else ActiveSets(), deadline)
    h = hierarchy
    x: Array | None = None  # (a step's None: around the hierarchy's reference)
    try:
        if semantics == "lexicographic":
            x = run.step(list(h.levels), None, True, "lex")
        else:
            for i in reversed(range(len(h.levels))):
                x = run.step([h.levels[i]], x, i == 0 or h.bound_every_level, f"gauss{i}")
            if x is None:  # no levels
                x = run.step([], None, True, "gauss")
    except _Deadline:
        return _failed(h, CascadeStatus.DEADLINE, run, "the time budget ran out")
    except _Failed as exc:
        return _failed(h, CascadeStatus.FAILED, run, str(exc))
    compiled = floating_kernels()
    largest = (compiled.largest_abs(x) if compiled is not None  # (the same choice at each step, in one call)
               else float(np.maximum.reduce(np.abs(x), initial=0.0)))
    if not largest <= DIVERGED:  # (NaN propagates: not <=)
        return _failed(h, CascadeStatus.FAILED, run, "non-finite solution")
    residuals = _residuals(h.levels, x)
    status = CascadeStatus.SOLVED if run.met else CascadeStatus.LEAST_SQUARES
    return CascadeResult(x, status, residuals, run.qp_count, "; ".join(run.notes))


def _residuals(levels: list[Level], x: Array) -> Array:
    """``|E_i x - e_i|`` of each level, quietly (a diverged state's overflow is inf, with no warning): in a compiled
    call a level (:func:`wbc.qp.compiled_floating.residual_norm`, the same floats: ``E_i @ x`` as numpy's matmul
    makes it, which ``ndarray.dot`` is on C-ordered rows, the tick's) where the kernels run and every level's rows
    are C-ordered, else numpy under ``np.errstate`` (which alone costs as much as a level's call)."""
    compiled = floating_kernels()
    if compiled is not None and all(lv.E.flags.c_contiguous for lv in levels):
        try:
            return np.array([compiled.residual_norm(lv.E, lv.e, x) for lv in levels])
        except (TypeError, ValueError):  # (not float arrays, or an e numpy broadcasts: a hand-made hierarchy's)
            pass
    with np.errstate(over="ignore", invalid="ignore"):
        return np.array([math.sqrt(r.dot(r)) for r in (lv.E.dot(x) - lv.e for lv in levels)])


def _failed(h: Hierarchy, status: CascadeStatus, run: _Run, message: str) -> CascadeResult:
    return CascadeResult(np.full(h.n, np.nan), status, np.full(len(h.levels), np.nan), run.qp_count, message)
