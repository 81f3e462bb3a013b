"""The central test: with no inequality active the QP's command equals the closed form."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHIPPED, build_stack, random_chain, shipped_robot
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc

METRICS = ("M^-2", "M^-1", "I", "torque")
CASCADES = ("gauss", "lexicographic")
N_STATES = 200


def relative_error(u: np.ndarray, u_ref: np.ndarray) -> float:
    return float(np.max(np.abs(u - u_ref)) / max(1.0, float(np.max(np.abs(u_ref)))))


def worst_mismatch(robot: wbc.Robot, metric: str, cascade: str, n_levels: int, solver: str, n_states: int,
                   seed: int) -> tuple[float, set[wbc.TickStatus]]:
    rng = np.random.default_rng(seed)
    ctrl = build_stack(robot, n_levels, rng, metric=metric, solver=solver, cascade=cascade)
    worst, statuses = 0.0, set()
    for _ in range(n_states):
        q, qd = robot.random_state(rng)
        t = float(rng.uniform(0, 10))
        result = ctrl.solve(q, qd, t)
        statuses.add(result.status)
        worst = max(worst, relative_error(result.u, ctrl.oracle(q, qd, t)))
    return worst, statuses


@pytest.mark.parametrize("robot_name", SHIPPED)
@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("cascade", CASCADES)
@pytest.mark.parametrize("n_levels", (1, 2, 3))
def test_the_qp_equals_the_oracle_on_shipped_robots(robot_name: str, metric: str, cascade: str, n_levels: int) -> None:
    robot = shipped_robot(robot_name)
    worst, statuses = worst_mismatch(robot, metric, cascade, n_levels, "daqp", N_STATES, seed=n_levels)
    assert wbc.TickStatus.FALLBACK not in statuses
    assert worst <= 1e-8


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("cascade", CASCADES)
@pytest.mark.parametrize("n_levels", (1, 2, 3))
def test_the_qp_equals_the_oracle_on_random_chains(metric: str, cascade: str, n_levels: int) -> None:
    worst = 0.0
    for seed in range(20):  # 20 chains x 10 states = 200 states
        robot = random_chain(seed)
        w, statuses = worst_mismatch(robot, metric, cascade, n_levels, "daqp", 10, seed=100 + seed)
        assert wbc.TickStatus.FALLBACK not in statuses
        worst = max(worst, w)
    assert worst <= 1e-8


BACKENDS = [("proxsuite", 1e-8), ("osqp", 1e-6), ("qpsolvers:daqp", 1e-8), ("qpsolvers:proxqp", 2e-5)]
# OSQP's ADMM does not converge on the ill-conditioned least-squares stage that a conflicting lower level
# (3 levels, lexicographic) needs: that combination is left out here and shown in the next test
BACKEND_CASES = [(s, tol, c, n) for s, tol in BACKENDS for c in CASCADES for n in (1, 2, 3)
                 if not (s == "osqp" and c == "lexicographic" and n == 3)]


@pytest.mark.parametrize("solver, tolerance, cascade, n_levels", BACKEND_CASES)
def test_other_backends_equal_oracle(solver: str, tolerance: float, cascade: str, n_levels: int) -> None:
    """OSQP (polished, eps 1e-7), DAQP (exact active set) and qpsolvers' ProxQP to their tolerance. ProxQP
    runs at qpsolvers' default eps_abs 1e-5 on the normalised QP, so its error in u is of that order (seen
    up to 1.02e-5): 2e-5 is its stated tolerance, not a loosening."""
    for robot_name in SHIPPED:
        worst, statuses = worst_mismatch(shipped_robot(robot_name), "M^-1", cascade, n_levels, solver, 30, seed=7)
        assert wbc.TickStatus.FALLBACK not in statuses
        assert worst <= tolerance


def test_osqp_on_conflicting_lexicographic_levels_falls_back_cleanly() -> None:
    """The known OSQP limitation above: where it fails, the tick says so and returns the fallback command."""
    robot = shipped_robot("panda")
    rng = np.random.default_rng(7)
    ctrl = build_stack(robot, 3, rng, metric="M^-1", solver="osqp", cascade="lexicographic")
    for _ in range(10):
        q, qd = robot.random_state(rng)
        result = ctrl.solve(q, qd, 0.0)
        assert np.all(np.isfinite(result.u))
        if result.status is wbc.TickStatus.FALLBACK:
            assert "osqp" in result.message
            assert np.allclose(result.u, ctrl.fallback_command(robot.terms(q, qd)))
        else:
            assert relative_error(result.u, ctrl.oracle(q, qd, 0.0)) <= 1e-6


@given(seed=st.integers(0, 10**6), metric=st.sampled_from(METRICS), cascade=st.sampled_from(CASCADES),
       n_levels=st.integers(1, 3))
@settings(max_examples=60, deadline=None)
def test_property_random_chain_and_state(seed: int, metric: str, cascade: str, n_levels: int) -> None:
    robot = random_chain(seed)
    worst, _ = worst_mismatch(robot, metric, cascade, n_levels, "daqp", 3, seed=seed)
    assert worst <= 1e-8


def test_oracle_solver_returns_the_closed_form(arm: wbc.Robot) -> None:
    rng = np.random.default_rng(3)
    ctrl = build_stack(arm, 3, rng, solver="oracle", cascade="lexicographic")
    q, qd = arm.random_state(rng)
    assert np.array_equal(ctrl.tick(q, qd, 0.5), ctrl.oracle(q, qd, 0.5))
