"""The laws of constrained and over-actuated robots: the QP equals the closed forms of :mod:`wbc.oracle`.

Eq. (36) and eq. (38) (impedance, with the measured wrench in the model, eq. 32), eq. (42) (hybrid
position/force, the model with and without the surface's reaction) and eq. (22) (muscles), each on random
states (hypothesis) with no inequality active, to 1e-8 relative. Every reference quantity (pose error,
velocity error, drift, the surface's normal row, the joint-space command) is computed here from pinocchio
directly, not by the task; the closed forms are checked against the generic law (eq. 12) too.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc import oracle
from wbc.surfaces import Plane, Sphere
from wbc.tasks import HybridForce, Impedance, JointTrajectory, RestPosture
from wbc.trajectories import Sinusoid

TOLERANCE = 1e-8
ROBOTS = ("panda", "talos_arm")
FRAMES = {"panda": "panda_hand", "talos_arm": "gripper_left_base_link"}


@functools.cache
def robot(name: str) -> wbc.Robot:
    return wbc.load_robot(name)


def relative(u: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(u - ref)) / max(1.0, float(np.max(np.abs(ref)))))


def pinocchio_terms(arm: wbc.Robot, q: np.ndarray, qd: np.ndarray, frame: str) -> dict[str, np.ndarray]:
    """M, h, the frame's pose, Jacobian (world axes at its origin) and drift, from a fresh pinocchio data."""
    model = arm.model
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(model, data, q, qd)
    fid = model.getFrameId(frame)
    pin.forwardKinematics(model, data, q, qd, np.zeros(model.nv))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    drift = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector
    placement = data.oMf[fid]
    return {"M": M, "h": h, "J": np.array(J), "drift": np.array(drift), "p": np.array(placement.translation),
            "R": np.array(placement.rotation)}


def rest_command(arm: wbc.Robot, M: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``u0 = M (10 (q_rest - q) - 6 qd)``: the RestPosture of these tests, written out."""
    return M @ (10.0 * (arm.q_rest - q) - 6.0 * qd)


def random_spd(rng: np.random.Generator, scale: float) -> np.ndarray:
    A = rng.normal(size=(6, 6))
    return scale * (A @ A.T / 6 + 0.5 * np.eye(6))


@given(seed=st.integers(0, 10**6), name=st.sampled_from(ROBOTS), metric=st.sampled_from(("M^-2", "M^-1")))
@settings(max_examples=40, deadline=None)
def test_impedance_qp_equals_eq36_and_eq38(seed: int, name: str, metric: str) -> None:
    """Full 6x6 M_d, D_d, P_d, a moving target, a measured wrench at the hand: QP = eq. (36) / (38)."""
    rng = np.random.default_rng(seed)
    arm = robot(name)
    frame = FRAMES[name]
    M_d, D_d, P_d = random_spd(rng, 2.0), random_spd(rng, 30.0), random_spd(rng, 400.0)
    task = Impedance(frame, M_d, D_d, P_d)
    start = arm.terms(arm.q_rest, np.zeros(arm.nv)).frame_placement(arm.frame_id(frame))
    R_d = pin.exp3(rng.normal(size=3) * 0.3) @ start.rotation
    task.set_target((Sinusoid(start.translation.copy(), [0.05, 0.03, 0.04], 0.5), R_d))
    ctrl = wbc.Controller(arm, metric=metric)
    ctrl.add_task(task)
    ctrl.set_joint_space(RestPosture(arm.q_rest, kp=10.0, kd=6.0), compensate=True)
    law = oracle.impedance_separation if metric == "M^-2" else oracle.impedance_consistent
    for _ in range(3):
        q, qd = arm.random_state(rng)
        t = float(rng.uniform(0, 4))
        f = rng.normal(size=6) * np.array([20, 20, 20, 2, 2, 2])
        result = ctrl.solve(q, qd, t, f_ext={frame: f})
        assert result.status is wbc.TickStatus.SOLVED
        d = pinocchio_terms(arm, q, qd, frame)
        w = 2 * np.pi * 0.5
        position = start.translation + np.array([0.05, 0.03, 0.04]) * np.sin(w * t)
        velocity = np.array([0.05, 0.03, 0.04]) * w * np.cos(w * t)
        acceleration = -np.array([0.05, 0.03, 0.04]) * w * w * np.sin(w * t)
        error = np.concatenate([position - d["p"], pin.log3(R_d @ d["R"].T)])
        velocity_error = np.concatenate([velocity, np.zeros(3)]) - d["J"] @ qd
        ref = law(d["M"], d["h"], d["J"], d["drift"], M_d, D_d, P_d, error, velocity_error,
                  np.concatenate([acceleration, np.zeros(3)]), f, rest_command(arm, d["M"], q, qd))
        assert relative(result.u, ref) <= TOLERANCE
        # the closed form is eq. (12) with the model force F = -h + J^T f and the task of eq. (34)
        Minv = np.linalg.inv(d["M"])
        N = Minv @ Minv if metric == "M^-2" else Minv
        A = M_d @ d["J"]
        b = f + M_d @ (np.concatenate([acceleration, np.zeros(3)]) - d["drift"]) + D_d @ velocity_error + P_d @ error
        generic = oracle.prop3(d["M"], -d["h"] + d["J"].T @ f, A, b, N, d["h"] + rest_command(arm, d["M"], q, qd))
        assert relative(generic, ref) <= TOLERANCE


def normal_row(surface: Plane | Sphere, x: np.ndarray, v: np.ndarray, kp: float, kd: float) -> tuple[np.ndarray,
                                                                                                   float]:
    """The surface's unit normal and the right side of its row, written out (plane and sphere)."""
    if isinstance(surface, Plane):
        n = surface.normal
        return n, -(kd * float(n @ v) + kp * float(n @ (x - surface.point)))
    d = x - surface.center
    r = float(np.linalg.norm(d))
    n = d / r
    curvature = float(v @ v - (n @ v) ** 2) / r
    return n, -(curvature + kd * float(n @ v) + kp * (r - surface.radius))


@given(seed=st.integers(0, 10**6), name=st.sampled_from(ROBOTS), metric=st.sampled_from(("M^-2", "M^-1", "I")),
       sphere=st.booleans(), reaction=st.booleans())
@settings(max_examples=40, deadline=None)
def test_hybrid_qp_equals_eq42(seed: int, name: str, metric: str, sphere: bool, reaction: bool) -> None:
    """Tangential tracking + the surface's row + the press through the joint space: QP = eq. (42), with the
    surface's reaction in the model (wbc's default) and without it (eq. 42 as printed)."""
    rng = np.random.default_rng(seed)
    arm = robot(name)
    frame = FRAMES[name]
    start = arm.terms(arm.q_rest, np.zeros(arm.nv)).frame_placement(arm.frame_id(frame)).translation.copy()
    if sphere:
        surface: Plane | Sphere = Sphere(start - [0.0, 0.0, 0.3], 0.3)
    else:
        surface = Plane(rng.normal(size=3), start)
    force, kp, kd, kp_n, kd_n = (float(x) for x in rng.uniform([1, 50, 5, 0, 1], [30, 500, 40, 100, 30]))
    task = HybridForce(frame, surface, force, kp, kd, kp_normal=kp_n, kd_normal=kd_n, max_distance=10.0,
                       reaction=reaction)
    task.set_target(start + rng.uniform(-0.05, 0.05, 3))
    ctrl = wbc.Controller(arm, metric=metric)
    ctrl.add_task(task)
    ctrl.set_joint_space(RestPosture(arm.q_rest, kp=10.0, kd=6.0), compensate=True)
    for _ in range(3):
        q, qd = arm.random_state(rng)
        result = ctrl.solve(q, qd, 0.0)
        assert result.status is wbc.TickStatus.SOLVED
        d = pinocchio_terms(arm, q, qd, frame)
        J, drift = d["J"][:3], d["drift"][:3]
        v = J @ qd
        n, r = normal_row(surface, d["p"], v, kp_n, kd_n)
        wanted = kd * (0.0 - v) + kp * (task.target.sample(0.0).position - d["p"]) - drift  # type: ignore[union-attr]
        tangent = np.linalg.svd(n.reshape(1, 3))[2][1:]  # any orthonormal basis of the plane orthogonal to n
        A = np.vstack([tangent @ J, n @ J])
        b = np.concatenate([tangent @ wanted, [r - n @ drift]])
        Minv = np.linalg.inv(d["M"])
        N = {"M^-2": Minv @ Minv, "M^-1": Minv, "I": np.eye(arm.nv)}[metric]
        ref = oracle.hybrid_position_force(d["M"], d["h"], A, b, N, (n @ J).reshape(1, -1), np.array([-force]),
                                           rest_command(arm, d["M"], q, qd), reaction)
        assert relative(result.u, ref) <= TOLERANCE
        # eq. (41) with the model force of each variant
        u1 = d["h"] + rest_command(arm, d["M"], q, qd) - J.T @ n * force
        F = -d["h"] + (J.T @ n * force if reaction else 0.0)
        assert relative(oracle.prop3(d["M"], F, A, b, N, u1), ref) <= TOLERANCE


def test_eq42_as_printed_presses_nothing_under_the_inverse_inertia() -> None:
    """With the constraint among the rows and N = M^-1, the printed eq. (42) projects the whole press away:
    the command does not depend on F_d. With the reaction in the model it presses J_phi^T lam in full."""
    rng = np.random.default_rng(3)
    arm = robot("panda")
    for _ in range(20):
        q, qd = arm.random_state(rng)
        d = pinocchio_terms(arm, q, qd, "panda_hand")
        J = d["J"][:3]
        A, b = J, rng.normal(size=3)
        n = np.array([0.0, 0.0, 1.0])
        N = np.linalg.inv(d["M"])
        u0 = rng.normal(size=arm.nv)
        printed = [oracle.hybrid_position_force(d["M"], d["h"], A, b, N, (n @ J).reshape(1, -1), np.array([lam]), u0,
                                                reaction=False) for lam in (0.0, -10.0)]
        assert relative(printed[1], printed[0]) <= 1e-10
        modelled = [oracle.hybrid_position_force(d["M"], d["h"], A, b, N, (n @ J).reshape(1, -1), np.array([lam]), u0)
                    for lam in (0.0, -10.0)]
        assert np.allclose(modelled[1] - modelled[0], J.T @ n * -10.0, rtol=1e-9, atol=1e-9)


def muscle_controller(arm: wbc.Robot, tone: float, solver: str = "daqp") -> tuple[wbc.Controller, JointTrajectory]:
    task = JointTrajectory(Sinusoid(arm.q_rest, [0.4, 0.6], 0.5, [0.0, 1.0]), kp=100.0, kd=20.0)
    ctrl = wbc.Controller(arm, metric="I", solver=solver, tone=tone)
    ctrl.add_task(task)
    ctrl.set_joint_space(RestPosture(arm.q_rest, kp=5.0, kd=2.0), compensate=True)
    return ctrl, task


@given(seed=st.integers(0, 10**6))
@settings(max_examples=40, deadline=None)
def test_muscle_qp_equals_eq22_where_no_bound_is_active(seed: int) -> None:
    """A tone of 200 N keeps every muscle inside 0 < f < f_max on these states (near the trajectory): the QP's
    muscle forces are eq. (22) plus the tone's part in the null space of D (eq. 22 itself: D^+ (M b + C + G))."""
    rng = np.random.default_rng(seed)
    arm = robot("muscle_arm")
    assert arm.muscles is not None
    ctrl, task = muscle_controller(arm, 200.0)
    D = arm.muscles.D
    for _ in range(3):
        t = float(rng.uniform(0, 4))
        ref_point = task.trajectory.sample(t)
        q = ref_point.position + rng.uniform(-0.1, 0.1, 2)  # near the trajectory: moderate torques
        qd = ref_point.velocity + rng.uniform(-0.3, 0.3, 2)
        result = ctrl.solve(q, qd, t)
        d = pinocchio_terms(arm, q, qd, "hand")
        b = ref_point.acceleration + 20.0 * (ref_point.velocity - qd) + 100.0 * (ref_point.position - q)
        ref = oracle.overactuated_inverse_dynamics(d["M"], d["h"], D, b, np.full(6, 200.0))
        assert np.all((ref > 0) & (ref < arm.effort_limit)), "the bounds must be inactive in this test"
        assert result.status is wbc.TickStatus.SOLVED
        assert result.space is wbc.robot.ActuatorSpace.MUSCLE
        assert relative(result.u, ref) <= TOLERANCE
        literal = np.linalg.pinv(D) @ (d["M"] @ b + d["h"])  # eq. (22) as printed: no tone
        assert relative(ref - (np.eye(6) - np.linalg.pinv(D) @ D) @ np.full(6, 200.0), literal) <= 1e-10


def test_without_bounds_the_muscle_qp_is_eq22_itself() -> None:
    """Tone 0: the closed form (solver oracle) of the muscle stack is eq. (22) to round-off, and it asks for
    negative (pushing) forces; the QP meets the same torques D f = M b + C + G with 0 <= f <= f_max."""
    rng = np.random.default_rng(5)
    arm = robot("muscle_arm")
    assert arm.muscles is not None
    qp, task = muscle_controller(arm, 0.0)
    closed, _ = muscle_controller(arm, 0.0, solver="oracle")
    for _ in range(20):
        q = arm.q_rest + rng.uniform(-0.5, 0.5, 2)
        qd = rng.uniform(-1.0, 1.0, 2)
        d = pinocchio_terms(arm, q, qd, "hand")
        point = task.trajectory.sample(0.5)
        b = point.acceleration + 20.0 * (point.velocity - qd) + 100.0 * (point.position - q)
        eq22 = oracle.overactuated_inverse_dynamics(d["M"], d["h"], arm.muscles.D, b)
        f_closed = closed.tick(q, qd, 0.5)
        assert relative(f_closed, eq22) <= TOLERANCE
        assert np.any(f_closed < 0)
        f = qp.tick(q, qd, 0.5)
        assert np.all(f >= 0) and np.all(f <= arm.effort_limit)
        assert np.allclose(arm.muscles.D @ f, d["M"] @ b + d["h"], rtol=1e-8, atol=1e-8)
