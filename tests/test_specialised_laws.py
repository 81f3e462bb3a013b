"""The generic law (eq. 6 / 12) reproduces the paper's specialised laws, and the controller
reproduces both; the tasks are achieved in the forward dynamics (ABA) of the returned command."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import SHIPPED, build_stack, end_effector, random_chain, shipped_robot

import wbc
from wbc import oracle
from wbc.tasks import FramePosition, JointTrajectory, Posture, RestPosture
from wbc.trajectories import Sinusoid


def dynamics(robot: wbc.Robot, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M and h = C + G straight from pinocchio (crba / nonLinearEffects), independent of Robot.terms."""
    data = robot.model.createData()
    M = pin.crba(robot.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    return M, pin.nonLinearEffects(robot.model, data, q, qd)


def robots() -> list[wbc.Robot]:
    return [shipped_robot(n) for n in SHIPPED] + [random_chain(s) for s in range(5)]


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_eq6_and_eq12_reproduce_eq18_29_30_31(robot: wbc.Robot) -> None:
    rng = np.random.default_rng(0)
    n = robot.nv
    for _ in range(30):
        q, qd = robot.random_state(rng)
        M, h = dynamics(robot, q, qd)
        F = -h
        J = rng.normal(size=(3, n))  # any full-row-rank task Jacobian
        b = rng.normal(size=3) * 5
        u0 = rng.normal(size=n) * 3
        u1 = u0 + h
        Minv = np.linalg.inv(M)
        # eq. (18): A = I, any metric, any u1
        bq = rng.normal(size=n)
        for N in (Minv @ Minv, Minv, np.eye(n), np.diag(rng.uniform(0.1, 2, n))):
            assert np.allclose(oracle.prop3(M, F, np.eye(n), bq, N, u1), oracle.inverse_dynamics(M, h, bq),
                               rtol=1e-9, atol=1e-9)
        scale = max(1.0, float(np.max(np.abs(oracle.resolved_acceleration(M, h, J, b, u0)))))
        generic = oracle.prop3(M, F, J, b, Minv @ Minv, u1)
        assert np.max(np.abs(generic - oracle.resolved_acceleration(M, h, J, b, u0))) <= 1e-9 * scale
        assert np.allclose(oracle.prop3(M, F, J, b, Minv, u1), oracle.operational_space(M, h, J, b, u0),
                           rtol=1e-9, atol=1e-9)
        assert np.allclose(oracle.prop3(M, F, J, b, np.eye(n), u1), oracle.identity_metric_law(M, h, J, b, u1),
                           rtol=1e-9, atol=1e-9)
        # eq. (14): u1 = C + G removes these forces from the task part; checked here with another
        # square root of N = M^-1 (Cholesky M = L L^T, so N = R^T R with R = L^-1): u = h + L (J M^-1 L)^+ b
        assert np.allclose(oracle.prop3(M, F, J, b, Minv, h),
                           h + np.linalg.cholesky(M) @ np.linalg.pinv(J @ np.linalg.inv(np.linalg.cholesky(M).T)) @ b,
                           rtol=1e-8, atol=1e-8)


def test_eq22_overactuated_is_the_minimum_norm_actuator_solution() -> None:
    """Eq. (20)-(22): two joints, four antagonistic muscles of moment arm l."""
    rng = np.random.default_rng(1)
    l = 0.05
    D = np.array([[-l, l, 0, 0], [0, 0, -l, l]])
    for _ in range(20):
        A = rng.normal(size=(2, 2))
        M = A @ A.T + 2 * np.eye(2)
        h, b = rng.normal(size=2), rng.normal(size=2)
        u = oracle.overactuated_inverse_dynamics(M, h, D, b)
        assert np.allclose(D @ u, M @ b + h)  # the trajectory's torques are produced
        # and u is the minimum-norm such actuation (any other solution differs by a null vector of D)
        null = np.array([1.0, 1.0, 0.0, 0.0])
        assert np.linalg.norm(u) < np.linalg.norm(u + 0.1 * null)


@pytest.mark.parametrize("metric", ["M^-2", "M^-1", "I"])
def test_controller_is_the_specialised_end_effector_law(arm: wbc.Robot, metric: str) -> None:
    """Sect. 4's setup: hand position + rest-posture PD + C + G compensation is eq. (29), (30), (31)."""
    rng = np.random.default_rng(2)
    ctrl = wbc.Controller(arm, metric=metric, solver="proxsuite")
    task = FramePosition(end_effector(arm), kp=300.0, kd=35.0)
    task.set_target(np.array([0.4, 0.1, 0.6]))
    ctrl.add_task(task)
    rest = RestPosture(arm.q_rest, kp=10.0, kd=6.0)
    ctrl.set_joint_space(rest, compensate=True)
    for _ in range(50):
        q, qd = arm.random_state(rng)
        terms = arm.terms(q, qd)
        A, b = task.compute(terms, 0.0)
        u0 = rest.compute(terms, 0.0)
        M, h = terms.M.copy(), terms.h.copy()
        if metric == "M^-2":
            law = oracle.resolved_acceleration(M, h, A, b, u0)
        elif metric == "M^-1":
            law = oracle.operational_space(M, h, A, b, u0)
        else:
            law = oracle.identity_metric_law(M, h, A, b, u0 + h)
        u = ctrl.tick(q, qd, 0.0)
        assert np.max(np.abs(u - law)) <= 1e-8 * max(1.0, float(np.max(np.abs(law))))


def test_joint_trajectory_is_inverse_dynamics(arm: wbc.Robot) -> None:
    rng = np.random.default_rng(3)
    traj = Sinusoid(arm.q_rest, 0.3, frequency=0.5)
    for metric in ("M^-2", "I", "torque"):
        ctrl = wbc.Controller(arm, metric=metric)
        ctrl.add_task(JointTrajectory(traj, kp=100.0, kd=20.0))
        ctrl.set_joint_space(RestPosture(arm.q_rest, kp=10.0, kd=6.0), compensate=True)
        q, qd = arm.random_state(rng)
        t = 0.7
        ref = traj.sample(t)
        M, h = dynamics(arm, q, qd)
        b = ref.acceleration + 20.0 * (ref.velocity - qd) + 100.0 * (ref.position - q)
        expected = oracle.inverse_dynamics(M, h, b)
        assert np.allclose(ctrl.tick(q, qd, t), expected, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("cascade", ["gauss", "lexicographic"])
@pytest.mark.parametrize("metric", ["M^-2", "M^-1", "I", "torque"])
def test_top_level_is_achieved_in_the_forward_dynamics(arm: wbc.Robot, cascade: str, metric: str) -> None:
    rng = np.random.default_rng(4)
    ctrl = build_stack(arm, 3, rng, metric=metric, cascade=cascade)
    data = arm.model.createData()
    for _ in range(30):
        q, qd = arm.random_state(rng)
        problem = ctrl.build(q, qd, 0.0)
        A, b = problem.task_levels[0]
        A, b = A.copy(), b.copy()
        u = ctrl.tick(q, qd, 0.0)
        qdd = pin.aba(arm.model, data, q, qd, u)
        assert np.linalg.norm(A @ qdd - b) <= 1e-7 * max(1.0, float(np.linalg.norm(b)))


def test_lexicographic_achieves_compatible_lower_levels_in_forward_dynamics(arm: wbc.Robot) -> None:
    """Hand position (3) > elbow joint (1) > wrist joint (1): 5 rows on 7 DOF, all compatible."""
    rng = np.random.default_rng(5)
    ctrl = wbc.Controller(arm, metric="M^-1", cascade="lexicographic")
    hand = FramePosition(end_effector(arm), kp=200.0, kd=30.0)
    hand.set_target(np.array([0.4, 0.2, 0.5]))
    ctrl.add_task(hand, level=0)
    ctrl.add_task(Posture([0.3], kp=50.0, kd=10.0, joints=[arm.joint_names[3]]), level=1)
    ctrl.add_task(Posture([0.1], kp=50.0, kd=10.0, joints=[arm.joint_names[5]]), level=2)
    ctrl.set_joint_space(RestPosture(arm.q_rest, kp=10.0, kd=6.0), compensate=True)
    data = arm.model.createData()
    for _ in range(30):
        q, qd = arm.random_state(rng)
        levels = [(A.copy(), b.copy()) for A, b in ctrl.build(q, qd, 0.0).task_levels]
        qdd = pin.aba(arm.model, data, q, qd, ctrl.tick(q, qd, 0.0))
        for A, b in levels:
            assert np.linalg.norm(A @ qdd - b) <= 1e-7 * max(1.0, float(np.linalg.norm(b)))
