"""The active-set guess (wbc.qp.active_set): a KKT point is accepted exactly when it is the QP's minimiser.
Reference: daqp (an exact active-set solver, via qpsolvers) on random strictly convex QPs."""

from __future__ import annotations

import numpy as np
import qpsolvers
from hypothesis import given, settings
from hypothesis import strategies as st

from wbc.qp import active_set
from wbc.qp.active_set import ActiveSet
from wbc.qp.backends import GUESSED, ProxsuiteBackend
from wbc.qp.problem import QPProblem


def random_qp(seed: int, n: int = 12, n_eq: int = 3, n_in: int = 16, pull: float = 5.0) -> QPProblem:
    """A strictly convex QP whose unconstrained minimiser lies outside the box, so that bounds bind (about
    half of them with the default ``pull``, the gradient's scale; 1-4 with ``pull = 1``)."""
    rng = np.random.default_rng(seed)
    R = rng.normal(size=(n, n))
    H = R @ R.T / n + 0.1 * np.eye(n)
    g = rng.normal(size=n) * pull
    A, b = rng.normal(size=(n_eq, n)), rng.normal(size=n_eq)
    C = rng.normal(size=(n_in, n))
    x_feasible = np.linalg.lstsq(A, b, rcond=None)[0]
    centre = C @ x_feasible
    lo, hi = centre - rng.uniform(0.1, 1.0, n_in), centre + rng.uniform(0.1, 1.0, n_in)
    return QPProblem(H, g, A, b, C, lo, hi)


def reference(problem: QPProblem) -> np.ndarray:
    G = np.vstack([problem.C, -problem.C])
    h = np.concatenate([problem.u, -problem.l])
    x = qpsolvers.solve_qp(problem.H, problem.g, G, h, problem.A, problem.b, solver="daqp")
    assert x is not None
    return np.asarray(x)


def active_at(problem: QPProblem, x: np.ndarray) -> ActiveSet:
    cx = problem.C @ x
    return ActiveSet(np.abs(cx - problem.u) < 1e-9, np.abs(cx - problem.l) < 1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_the_true_active_set_gives_the_minimiser_and_others_are_refused(seed: int) -> None:
    problem = random_qp(seed)
    x_star = reference(problem)
    true = active_at(problem, x_star)
    point = active_set.solve_if_optimal(problem, true)
    assert point is not None
    np.testing.assert_allclose(point.x, x_star, atol=1e-7 * (1.0 + np.max(np.abs(x_star))))
    n_active = int(true.upper.sum() + true.lower.sum())
    if n_active:  # leaving the bounds out: the KKT point violates one of them
        none = ActiveSet(np.zeros_like(true.upper), np.zeros_like(true.lower))
        assert active_set.solve_if_optimal(problem, none) is None
    inactive = np.flatnonzero(~(true.upper | true.lower))
    if inactive.size:  # one row held at a bound it does not touch: its multiplier has the wrong sign
        wrong = ActiveSet(true.upper.copy(), true.lower.copy())
        wrong.upper[inactive[0]] = True
        point = active_set.solve_if_optimal(problem, wrong)
        assert point is None or np.allclose(point.x, x_star, atol=1e-7)


def test_dependent_active_rows_are_solved_when_consistent_and_refused_when_not() -> None:
    """An active row twice in the active set (a singular KKT matrix without its -delta I block): the
    minimiser, to round-off. The copy moved to another bound, both held: no point meets both, no answer."""
    problem = random_qp(3)
    x_star = reference(problem)
    true = active_at(problem, x_star)
    r = int(np.flatnonzero(true.upper | true.lower)[0])
    C = np.vstack([problem.C, problem.C[r : r + 1]])
    doubled = problem._replace(C=C, l=np.append(problem.l, problem.l[r]), u=np.append(problem.u, problem.u[r]))
    both = ActiveSet(np.append(true.upper, true.upper[r]), np.append(true.lower, true.lower[r]))
    point = active_set.solve_if_optimal(doubled, both)
    assert point is not None
    np.testing.assert_allclose(point.x, x_star, atol=1e-8 * (1.0 + np.max(np.abs(x_star))))
    shift = 0.1 if true.upper[r] else -0.1
    moved = doubled._replace(l=np.append(problem.l, problem.l[r] + shift), u=np.append(problem.u, problem.u[r] + shift))
    assert active_set.solve_on(moved, both) is None


def test_proxsuite_reuses_the_previous_active_set_only_while_it_is_optimal() -> None:
    """The same QP twice: the second is the KKT point of the first's active set (no iteration), equal to the
    reference. A QP whose bounds moved so that the set changes: proxsuite again, still the reference."""
    backend = ProxsuiteBackend(kkt_min_variables=0)
    problem = random_qp(7)
    x_star = reference(problem)
    first = backend.solve(problem, "slot")
    again = backend.solve(problem, "slot")
    assert first.status != GUESSED and again.status == GUESSED and again.iterations == 0
    np.testing.assert_allclose(again.x, x_star, atol=1e-8)
    moved = problem._replace(g=-problem.g)
    x_moved = reference(moved)
    before, after = active_at(problem, x_star), active_at(moved, x_moved)
    assert not (np.array_equal(before.upper, after.upper) and np.array_equal(before.lower, after.lower))
    solved = backend.solve(moved, "slot")
    assert solved.found and solved.status != GUESSED
    np.testing.assert_allclose(solved.x, x_moved, atol=1e-7)
    off = ProxsuiteBackend(guess_active_set=False, kkt_min_variables=0)
    off.solve(problem, "slot")
    assert off.solve(problem, "slot").status != GUESSED


def test_a_guess_a_row_away_is_corrected_and_never_answered_wrongly() -> None:
    """From the true active set with one row dropped, or one inactive row added, ``solve_from`` returns the
    minimiser (checked against daqp) or None, never another point; over 40 QPs with a few bounds active it
    recovers most of them (a row away from a vertex, where most rows are active, it may not)."""
    recovered = tried = 0
    for seed in range(40):
        problem = random_qp(seed, pull=1.0)
        x_star = reference(problem)
        true = active_at(problem, x_star)
        rows = np.flatnonzero(true.upper | true.lower)
        free = np.flatnonzero(~(true.upper | true.lower))
        guesses = []
        if rows.size:
            dropped = ActiveSet(true.upper.copy(), true.lower.copy())
            dropped.upper[rows[0]] = dropped.lower[rows[0]] = False
            guesses.append(dropped)
        if free.size:
            added = ActiveSet(true.upper.copy(), true.lower.copy())
            added.upper[free[0]] = True
            guesses.append(added)
        for guess in guesses:
            tried += 1
            found = active_set.solve_from(problem, guess)
            if found is not None:
                recovered += 1
                np.testing.assert_allclose(found[0].x, x_star, atol=1e-7 * (1.0 + np.max(np.abs(x_star))))
    assert tried >= 60 and recovered >= 0.75 * tried, (recovered, tried)  # measured: 65 of 80


def test_infinite_bounds_are_never_active_and_never_hide_a_violation() -> None:
    """One-sided rows (the other side +-inf, as QPProblem.make leaves them): the masks never hold an infinite
    side, and a point returned from any guess is the minimiser (daqp on the finite sides)."""
    for seed in range(30):
        base = random_qp(seed, pull=1.0)
        rng = np.random.default_rng(seed)
        upper_open = rng.random(base.C.shape[0]) < 0.4
        problem = base._replace(u=np.where(upper_open, np.inf, base.u), l=np.where(~upper_open, -np.inf, base.l))
        finite_up, finite_lo = np.isfinite(problem.u), np.isfinite(problem.l)
        G = np.vstack([problem.C[finite_up], -problem.C[finite_lo]])
        h = np.concatenate([problem.u[finite_up], -problem.l[finite_lo]])
        x_star = qpsolvers.solve_qp(problem.H, problem.g, G, h, problem.A, problem.b, solver="daqp")
        at = ActiveSet.at_point(problem, x_star)
        assert not np.any(at.upper & upper_open) and not np.any(at.lower & ~upper_open)
        empty = ActiveSet(np.zeros_like(upper_open), np.zeros_like(upper_open))
        for guess in (empty, at):
            found = active_set.solve_from(problem, guess, solves=5)
            if found is not None:
                assert active_set.feasible(problem, found[0].x)
                np.testing.assert_allclose(found[0].x, x_star, atol=1e-7 * (1.0 + np.max(np.abs(x_star))))
        assert active_set.solve_from(problem, at) is not None
