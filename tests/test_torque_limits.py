"""Hard torque limits: respected exactly when active, the top task then best achieved; when
inactive the QP equals the closed form."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from conftest import end_effector

import wbc
from wbc.tasks import FramePosition, Posture, RestPosture


def demanding_stack(robot: wbc.Robot, cascade: str, solver: str = "proxsuite") -> wbc.Controller:
    """A far target with stiff gains: the unconstrained command exceeds the effort limits."""
    ctrl = wbc.Controller(robot, metric="M^-1", cascade=cascade, solver=solver, torque_limits=True)
    hand = FramePosition(end_effector(robot), kp=3000.0, kd=100.0)
    hand.set_target(np.array([0.8, 0.8, 1.2]))
    ctrl.add_task(hand, level=0)
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl


@pytest.mark.parametrize("cascade", ["gauss", "lexicographic"])
@pytest.mark.parametrize("solver", ["proxsuite", "qpsolvers:daqp"])
def test_active_limits_are_respected_and_the_top_task_best_achieved(arm: wbc.Robot, cascade: str,
                                                                     solver: str) -> None:
    rng = np.random.default_rng(0)
    ctrl = demanding_stack(arm, cascade, solver)
    tau = arm.effort_limit
    active = 0
    for _ in range(30):
        q, qd = arm.random_state(rng, speed=2.0)
        unconstrained = ctrl.oracle(q, qd, 0.0)
        result = ctrl.solve(q, qd, 0.0)
        assert result.status is not wbc.TickStatus.FALLBACK
        assert np.all(np.abs(result.u) <= tau * (1 + 1e-9))
        if np.any(np.abs(unconstrained) > tau):
            active += 1
            # independent reference: bounded least squares on the top level, min ||E u - e|| s.t. |u| <= tau
            level = ctrl.build(q, qd, 0.0).hierarchy.levels[0]
            best = scipy.optimize.lsq_linear(level.E, level.e, bounds=(-tau, tau), tol=1e-12, lsmr_tol="auto")
            best_residual = float(np.linalg.norm(level.E @ best.x - level.e))
            ours = float(np.linalg.norm(level.E @ result.u - level.e))
            assert ours <= best_residual * (1 + 1e-6) + 1e-8
            assert result.status is wbc.TickStatus.LEAST_SQUARES
    assert active >= 10  # the test really exercised active limits


@pytest.mark.parametrize("cascade", ["gauss", "lexicographic"])
def test_inactive_limits_give_the_oracle(arm: wbc.Robot, cascade: str) -> None:
    rng = np.random.default_rng(1)
    ctrl = wbc.Controller(arm, metric="M^-1", cascade=cascade, torque_limits=True)
    hand = FramePosition(end_effector(arm), kp=20.0, kd=5.0)
    ctrl.add_task(hand, level=0)
    ctrl.add_task(Posture(arm.q_rest, kp=5.0, kd=2.0), level=1)
    ctrl.set_joint_space(RestPosture(arm.q_rest, kp=1.0, kd=1.0), compensate=True)
    checked = 0
    for _ in range(100):
        q, qd = arm.random_state(rng, speed=0.3)
        hand.set_target(arm.terms(q, qd).frame_placement(hand.frame_index).translation + rng.uniform(-0.05, 0.05, 3))
        u_ref = ctrl.oracle(q, qd, 0.0)
        if np.all(np.abs(u_ref) < 0.99 * arm.effort_limit):
            checked += 1
            u = ctrl.tick(q, qd, 0.0)
            assert np.max(np.abs(u - u_ref)) <= 1e-8 * max(1.0, float(np.max(np.abs(u_ref))))
    assert checked >= 10


def test_oracle_solver_refuses_torque_limits(arm: wbc.Robot) -> None:
    with pytest.raises(wbc.errors.ConfigurationError, match="cannot express torque limits"):
        wbc.Controller(arm, solver="oracle", torque_limits=True)
