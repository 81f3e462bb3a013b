"""Task rows ``A qdd = b`` checked against independent pinocchio finite differences.

Every reference here is computed from scratch with pinocchio in a fresh ``model.createData()``
(``framesForwardKinematics``, ``centerOfMass``, ``integrate``, ``difference``, ``log3``) and
with closed forms of the targets written in this file; nothing reuses the tasks' own code.

* ``A`` is compared, column by column, with the central finite difference of the task
  quantity along ``q (+) eps e_i`` on the configuration manifold.
* ``b`` is checked dynamically: with ``qdd`` solving ``A qdd = b`` (least squares), the
  second time derivative of the task quantity along ``q(tau) = q (+) (qd tau + qdd tau^2 / 2)``
  must equal the attractor ``xdd_d + Kd (xd_d - xd) + Kp (x_d (-) x)``.
* The trajectories are checked against finite differences in ``t``.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc.errors import ConfigurationError, FrameNotFound, JointNotFound, ShapeError, TaskError
from wbc.tasks import CoM, FrameOrientation, FramePose, FramePosition, JointTrajectory, Posture
from wbc.tasks.base import index_view
from wbc.trajectories import ConstantRotation, FigureEight, MinimumJerk, Sinusoid

Array = np.ndarray
N_STATES = 20
EPS = 1e-6  # configuration step of the Jacobian finite differences
TAU = 1e-3  # time step of the 5-point stencils along the curve q(tau)
H = 1e-4  # half step of the central angular-velocity estimate log3(R(tau + H) R(tau - H)^T) / 2H

ROBOTS = ("panda", "talos_arm", "sample_manipulator", "random_chain")
END_EFFECTOR = {
    "panda": "panda_hand",
    "talos_arm": "gripper_left_base_link",
    "sample_manipulator": "effector_body",
    "random_chain": "j_rz_body",
}
TASK_KINDS = (
    "joint_trajectory_sinusoid",
    "joint_trajectory_minimum_jerk",
    "posture",
    "frame_position_constant",
    "frame_position_sinusoid",
    "frame_position_figure8_yz",
    "frame_position_figure8_xz",
    "frame_orientation",
    "frame_pose",
    "com_constant",
    "com_figure8",
    "com_axes_faded_sinusoid",
)


# -- robots ----------------------------------------------------------------------------------------------------
def random_chain_model(seed: int) -> pin.Model:
    """A free-flyer chain with random placements and inertias mixing joint types, some with nq != nv."""
    rng = np.random.default_rng(seed)

    def se3() -> pin.SE3:
        return pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.3, 0.3, 3))

    def inertia() -> pin.Inertia:
        L = 0.1 * rng.normal(size=(3, 3))
        return pin.Inertia(rng.uniform(0.5, 2.0), rng.uniform(-0.1, 0.1, 3), L @ L.T + 0.01 * np.eye(3))

    def axis() -> Array:
        a = rng.normal(size=3)
        return a / np.linalg.norm(a)

    joints = [
        ("root", pin.JointModelFreeFlyer()),
        ("j_rev", pin.JointModelRevoluteUnaligned(axis())),
        ("j_pri", pin.JointModelPrismaticUnaligned(axis())),
        ("j_rub", pin.JointModelRUBY()),  # unbounded revolute: nq = 2, nv = 1
        ("j_rx", pin.JointModelRX()),
        ("j_sph", pin.JointModelSpherical()),  # nq = 4, nv = 3
        ("j_rz", pin.JointModelRZ()),
    ]
    model = pin.Model()
    parent, previous = 0, 0
    for name, joint in joints:
        jid = model.addJoint(parent, joint, se3() if parent else pin.SE3.Identity(), name)
        model.appendBodyToJoint(jid, inertia(), pin.SE3.Identity())
        fj = model.addJointFrame(jid, previous)
        previous = model.addBodyFrame(f"{name}_body", jid, se3(), fj)  # offset from the joint: omega x v matters
        parent = jid
    return model


@cache
def get_robot(name: str) -> wbc.Robot:
    if name == "sample_manipulator":
        return wbc.Robot.from_pinocchio(pin.buildSampleModelManipulator(), name=name)
    if name == "random_chain":
        return wbc.Robot.from_pinocchio(random_chain_model(7), name=name)
    return wbc.load_robot(name)


def euclidean_joints(model: pin.Model) -> list[str]:
    """Non-root joints with nq == nv (revolute, prismatic), decided from the model only."""
    first = 2 if model.joints[1].shortname() == "JointModelFreeFlyer" else 1
    return [model.names[j] for j in range(first, model.njoints) if model.nqs[j] == model.nvs[j]]


def joint_indices(model: pin.Model, joints: list[str]) -> tuple[Array, Array]:
    q_idx = np.array([model.idx_qs[model.getJointId(j)] for j in joints], dtype=int)
    v_idx = np.array([model.idx_vs[model.getJointId(j)] for j in joints], dtype=int)
    return q_idx, v_idx


def states(robot: wbc.Robot, seed: int, n: int = N_STATES) -> list[tuple[Array, Array]]:
    rng = np.random.default_rng(seed)
    return [robot.random_state(rng) for _ in range(n)]


# -- independent references ------------------------------------------------------------------------------------
def frame_placement(model: pin.Model, q: Array, frame: int) -> pin.SE3:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[frame].copy()


def center_of_mass(model: pin.Model, q: Array) -> Array:
    return np.array(pin.centerOfMass(model, model.createData(), q))


def sinusoid_ref(center: Array, amplitude: Array, frequency: float, phase: Array) -> Callable:
    w = 2 * math.pi * frequency

    def ref(t: float) -> tuple[Array, Array, Array]:
        arg = w * t + phase
        return center + amplitude * np.sin(arg), amplitude * w * np.cos(arg), -amplitude * w**2 * np.sin(arg)

    return ref


def faded_sinusoid_ref(center: Array, amplitude: Array, frequency: float, phase: Array, fade: float,
                       rows: list[int]) -> Callable:
    """The sinusoid times the smoothstep ``10 s^3 - 15 s^4 + 6 s^5`` (``s = t / fade``, clipped), its
    derivatives by central differences (an independent check of the product rule), on ``rows``."""

    def position(t: float) -> Array:
        s = min(max(t / fade, 0.0), 1.0)
        e = 10 * s**3 - 15 * s**4 + 6 * s**5
        return (center + e * amplitude * np.sin(2 * math.pi * frequency * t + phase))[rows]

    def ref(t: float) -> tuple[Array, Array, Array]:
        h = 1e-4
        p0, pp, pm = position(t), position(t + h), position(t - h)
        return p0, (pp - pm) / (2 * h), (pp - 2 * p0 + pm) / h**2

    return ref


def figure8_ref(center: Array, width: float, height: float, period: float, plane: str) -> Callable:
    """The docstring's 8: ``center + e1 (width/2) sin(2 w t) + e2 (height/2) sin(w t)``, ``w = 2 pi / period``."""
    axes = {"x": 0, "y": 1, "z": 2}
    e1, e2 = np.zeros(3), np.zeros(3)
    e1[axes[plane[0]]], e2[axes[plane[1]]] = 1.0, 1.0
    w, a, b = 2 * math.pi / period, width / 2, height / 2

    def ref(t: float) -> tuple[Array, Array, Array]:
        pos = center + e1 * a * math.sin(2 * w * t) + e2 * b * math.sin(w * t)
        vel = e1 * 2 * w * a * math.cos(2 * w * t) + e2 * w * b * math.cos(w * t)
        acc = -e1 * 4 * w * w * a * math.sin(2 * w * t) - e2 * w * w * b * math.sin(w * t)
        return pos, vel, acc

    return ref


def minimum_jerk_ref(start: Array, goal: Array, duration: float, t0: float) -> Callable:
    def ref(t: float) -> tuple[Array, Array, Array]:
        s = (t - t0) / duration
        assert 0 < s < 1
        d = goal - start
        return (
            start + d * (10 * s**3 - 15 * s**4 + 6 * s**5),
            d * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration,
            d * (60 * s - 180 * s**2 + 120 * s**3) / duration**2,
        )

    return ref


def constant_ref(value: Array) -> Callable:
    zero = np.zeros_like(value)
    return lambda t: (value, zero, zero)


@dataclass
class Case:
    """A bound task with an independent description of its task quantity and target.

    ``lin(q)`` is the vector part (rows first), ``rot(q)`` the world rotation of the angular part.
    """

    task: wbc.tasks.Task
    kp: Array
    kd: Array
    lin: Callable[[Array], Array] | None = None
    lin_ref: Callable[[float], tuple[Array, Array, Array]] | None = None
    rot: Callable[[Array], Array] | None = None
    rot_ref: Array | None = None


def make_case(
    kind: str, robot: wbc.Robot, frame: str, rng: np.random.Generator, q: Array, bind: bool = True
) -> Case:
    """Task ``kind`` on ``robot``, random gains, a target near the state ``q``; bound unless ``bind`` is false."""
    model = robot.model
    fid = model.getFrameId(frame)

    def gains(n: int) -> tuple[Array, Array]:
        return rng.uniform(5.0, 30.0, n), rng.uniform(1.0, 10.0, n)

    def position(qq: Array) -> Array:
        return np.array(frame_placement(model, qq, fid).translation)

    def rotation(qq: Array) -> Array:
        return np.array(frame_placement(model, qq, fid).rotation)

    def random_rotation() -> Array:
        return np.array(pin.exp3(rng.uniform(-2.5, 2.5, 3) / math.sqrt(3)))

    if kind.startswith(("joint_trajectory", "posture")):
        joints = euclidean_joints(model)
        if kind == "posture":
            joints = [j for j in joints if rng.random() < 0.6] or joints[:1]
        q_idx, v_idx = joint_indices(model, joints)
        anchor = pin.neutral(model)
        n = len(joints)
        kp, kd = gains(n)
        if kind == "joint_trajectory_sinusoid":
            center, amp, phase = q[q_idx] + rng.normal(0, 0.3, n), rng.uniform(0, 0.5, n), rng.normal(0, 1, n)
            freq = 0.7
            task: wbc.tasks.Task = JointTrajectory(Sinusoid(center, amp, freq, phase), kp, kd, joints=joints)
            ref = sinusoid_ref(center, amp, freq, phase)
        elif kind == "joint_trajectory_minimum_jerk":
            start, goal = q[q_idx] + rng.normal(0, 0.3, n), q[q_idx] + rng.normal(0, 0.3, n)
            task = JointTrajectory(MinimumJerk(start, goal, duration=5.0, t0=-1.0), kp, kd, joints=joints)
            ref = minimum_jerk_ref(start, goal, 5.0, -1.0)
        else:
            target = q[q_idx] + rng.normal(0, 0.5, n)
            task = Posture(target, kp, kd, joints=joints)
            ref = constant_ref(target)

        def coords(qq: Array) -> Array:  # the tracked joint coordinates, through the manifold difference
            return anchor[q_idx] + pin.difference(model, anchor, qq)[v_idx]

        case = Case(task, kp, kd, lin=coords, lin_ref=ref)
    elif kind.startswith("frame_position"):
        kp, kd = gains(3)
        x = position(q)
        task = FramePosition(frame, kp, kd)
        if kind.endswith("constant"):
            target = x + rng.normal(0, 0.1, 3)
            task.set_target(target)
            ref = constant_ref(target)
        elif kind.endswith("sinusoid"):
            center, amp, phase = x + rng.normal(0, 0.1, 3), rng.uniform(0, 0.2, 3), rng.normal(0, 1, 3)
            task.set_target(Sinusoid(center, amp, 0.5, phase))
            ref = sinusoid_ref(center, amp, 0.5, phase)
        else:
            plane = kind[-2:]
            center = x + rng.normal(0, 0.1, 3)
            task.set_target(FigureEight(center, 0.3, 0.2, 4.0, plane=plane))
            ref = figure8_ref(center, 0.3, 0.2, 4.0, plane)
        case = Case(task, kp, kd, lin=position, lin_ref=ref)
    elif kind == "frame_orientation":
        kp, kd = gains(3)
        Rd = random_rotation()
        task = FrameOrientation(frame, kp, kd)
        task.set_target(Rd if rng.random() < 0.5 else ConstantRotation(Rd))
        case = Case(task, kp, kd, rot=rotation, rot_ref=Rd)
    elif kind == "frame_pose":
        kp, kd = gains(6)
        Rd = random_rotation()
        center, amp, phase = position(q) + rng.normal(0, 0.1, 3), rng.uniform(0, 0.2, 3), rng.normal(0, 1, 3)
        task = FramePose(frame, kp, kd)
        task.set_target((Sinusoid(center, amp, 0.3, phase), Rd))
        case = Case(task, kp, kd, lin=position, lin_ref=sinusoid_ref(center, amp, 0.3, phase), rot=rotation,
                    rot_ref=Rd)
    elif kind == "com_axes_faded_sinusoid":
        axes = str(rng.choice(["xy", "z", "xz", "y"]))
        rows = ["xyz".index(a) for a in axes]
        kp, kd = gains(len(axes))
        c = center_of_mass(model, q) + rng.normal(0, 0.05, 3)
        amp, phase, fade = rng.uniform(0, 0.1, 3), rng.normal(0, 1, 3), 2.0
        task = CoM(kp, kd, axes=axes)
        task.set_target(Sinusoid(c, amp, 0.5, phase, fade_in=fade))
        case = Case(task, kp, kd, lin=lambda qq: center_of_mass(model, qq)[rows],
                    lin_ref=faded_sinusoid_ref(c, amp, 0.5, phase, fade, rows))
    elif kind.startswith("com"):
        kp, kd = gains(3)
        c = center_of_mass(model, q) + rng.normal(0, 0.05, 3)
        task = CoM(kp, kd)
        if kind == "com_constant":
            task.set_target(c)
            ref = constant_ref(c)
        else:
            task.set_target(FigureEight(c, 0.1, 0.05, 2.0, plane="xz"))
            ref = figure8_ref(c, 0.1, 0.05, 2.0, "xz")
        case = Case(task, kp, kd, lin=lambda qq: center_of_mass(model, qq), lin_ref=ref)
    else:  # pragma: no cover
        raise AssertionError(kind)
    if bind:
        task.bind(robot)
    return case


def fd_jacobian(case: Case, model: pin.Model, q: Array) -> Array:
    """Central differences of the task quantity along ``q (+) (+-eps e_i)``; world-axes angular rows."""
    cols = []
    for i in range(model.nv):
        dq = np.zeros(model.nv)
        dq[i] = EPS
        qp, qm = pin.integrate(model, q, dq), pin.integrate(model, q, -dq)
        col = []
        if case.lin is not None:
            col.append((case.lin(qp) - case.lin(qm)) / (2 * EPS))
        if case.rot is not None:
            col.append(pin.log3(case.rot(qp) @ case.rot(qm).T) / (2 * EPS))
        cols.append(np.concatenate(col))
    return np.array(cols).T


def fd_acceleration(case: Case, model: pin.Model, q: Array, qd: Array, qdd: Array, t: float) -> tuple[Array, Array]:
    """(second time derivative of the task quantity along the curve, independent attractor value)."""

    def at(tau: float) -> Array:
        return pin.integrate(model, q, qd * tau + 0.5 * qdd * tau**2)

    # time steps scaled to the curve's own time scale, so that a large qdd does not spoil the stencils
    speed = max(1.0, np.abs(qd).max(), math.sqrt(np.abs(qdd).max()))
    tau_, h_ = TAU / speed, H / speed

    measured, attractor = [], []
    n_lin = 0
    if case.lin is not None:
        assert case.lin_ref is not None
        f = [case.lin(at(k * tau_)) for k in (-2, -1, 0, 1, 2)]
        x = f[2]
        xd = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * tau_)
        xdd = (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * tau_**2)
        pos_d, vel_d, acc_d = case.lin_ref(t)
        n_lin = x.size
        measured.append(xdd)
        attractor.append(acc_d + case.kd[:n_lin] * (vel_d - xd) + case.kp[:n_lin] * (pos_d - x))
    if case.rot is not None:
        assert case.rot_ref is not None

        def omega(tau: float) -> Array:
            return pin.log3(case.rot(at(tau + h_)) @ case.rot(at(tau - h_)).T) / (2 * h_)

        w = [omega(k * tau_) for k in (-2, -1, 1, 2)]
        wd = (w[0] - 8 * w[1] + 8 * w[2] - w[3]) / (12 * tau_)
        err = pin.log3(case.rot_ref @ case.rot(q).T)
        measured.append(wd)
        attractor.append(case.kp[n_lin:] * err - case.kd[n_lin:] * omega(0.0))
    return np.concatenate(measured), np.concatenate(attractor)


def check_jacobian(case: Case, robot: wbc.Robot, q: Array, qd: Array, t: float) -> None:
    A, b = case.task.compute(robot.terms(q, qd), t)
    J = fd_jacobian(case, robot.model, q)
    assert A.shape == J.shape == (case.task.dim, robot.nv)
    assert b.shape == (case.task.dim,)
    np.testing.assert_allclose(A, J, rtol=0, atol=1e-6 * max(1.0, np.abs(J).max()))


def check_drift(case: Case, robot: wbc.Robot, q: Array, qd: Array, t: float) -> bool:
    """Check ``b``; returns whether ``A qdd = b`` was solved exactly (the plain form of the check)."""
    A, b = (np.array(m) for m in case.task.compute(robot.terms(q, qd), t))
    # A qdd = b exactly when A has full row rank and is not close to singular (rcond): the usual case
    qdd = np.linalg.lstsq(A, b, rcond=1e-2)[0]
    measured, attractor = fd_acceleration(case, robot.model, q, qd, qdd, t)
    # xdd = A qdd + Jdot qd holds for any qdd, so with A qdd = b it is the attractor. The residual term
    # only matters for a rank-deficient or near-singular A (a frame on the base, a singular pose), where
    # the check still pins b down: b = attractor - Jdot qd.
    expected = attractor + (A @ qdd - b)
    scale = max(1.0, np.abs(attractor).max(), np.abs(b).max())
    np.testing.assert_allclose(measured, expected, rtol=0, atol=1e-6 * scale)
    return bool(np.abs(A @ qdd - b).max() <= 1e-9 * scale)


def frames_for(robot: wbc.Robot, rng: np.random.Generator, k: int) -> str:
    """The end effector on even states, a random frame (any: universe, joint, body, fixed) on odd ones."""
    return END_EFFECTOR[robot.name] if k % 2 == 0 else str(rng.choice(robot.frame_names))


# -- 1. A is the manifold derivative of the task function ------------------------------------------------------
@pytest.mark.parametrize("kind", TASK_KINDS)
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_task_matrix_is_finite_difference_jacobian(robot_name: str, kind: str) -> None:
    robot = get_robot(robot_name)
    rng = np.random.default_rng(zlib.crc32(f"{robot_name}/{kind}".encode()))
    for k, (q, qd) in enumerate(states(robot, 11)):
        case = make_case(kind, robot, frames_for(robot, rng, k), rng, q)
        check_jacobian(case, robot, q, qd, t=rng.uniform(0.0, 3.0))


# -- 2. b: the commanded task acceleration is the attractor ----------------------------------------------------
@pytest.mark.parametrize("kind", TASK_KINDS)
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_task_acceleration_is_attractor(robot_name: str, kind: str) -> None:
    robot = get_robot(robot_name)
    rng = np.random.default_rng(zlib.crc32(f"{kind}/{robot_name}/b".encode()))
    exact = 0
    for k, (q, qd) in enumerate(states(robot, 23)):
        case = make_case(kind, robot, frames_for(robot, rng, k), rng, q)
        exact += check_drift(case, robot, q, qd, t=rng.uniform(0.0, 3.0))
    assert exact >= N_STATES // 4  # mostly A qdd = b exactly, so xdd is the attractor itself


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6))
def test_random_chains_pose_and_com(seed: int) -> None:
    """A fresh random free-flyer chain per example: FramePose and CoM rows against finite differences."""
    robot = wbc.Robot.from_pinocchio(random_chain_model(seed), name="random_chain")
    rng = np.random.default_rng(seed)
    q, qd = states(robot, seed, n=1)[0]
    frame = str(rng.choice(robot.frame_names[1:]))
    for kind in ("frame_pose", "com_figure8", "joint_trajectory_sinusoid"):
        case = make_case(kind, robot, frame, rng, q)
        t = rng.uniform(0.0, 3.0)
        check_jacobian(case, robot, q, qd, t)
        check_drift(case, robot, q, qd, t)


def test_drift_check_detects_a_wrong_drift() -> None:
    """The dynamic check is sensitive: dropping Jdot qd from b (a plausible bug) is caught."""
    robot = get_robot("panda")
    rng = np.random.default_rng(0)
    q, qd = states(robot, 5, n=1)[0]
    qd = 2.0 * qd
    case = make_case("frame_position_constant", robot, "panda_hand", rng, q)
    terms = robot.terms(q, qd)
    A, b = (np.array(m) for m in case.task.compute(terms, 0.0))
    b_wrong = b + terms.frame_drift(robot.frame_id("panda_hand"))[:3]
    qdd = np.linalg.lstsq(A, b_wrong, rcond=None)[0]
    measured, attractor = fd_acceleration(case, robot.model, q, qd, qdd, 0.0)
    assert np.abs(measured - attractor).max() > 1e-2


def test_tasks_bound_by_a_controller_give_the_same_rows() -> None:
    robot = get_robot("panda")
    q, qd = states(robot, 3, n=1)[0]
    rng = np.random.default_rng(3)
    controller = wbc.Controller(robot, solver="oracle")
    for kind in ("posture", "frame_pose", "com_figure8"):
        case = make_case(kind, robot, "panda_hand", rng, q, bind=False)
        controller.add_task(case.task)
        assert case.task.robot is robot
        check_jacobian(case, robot, q, qd, 0.4)
        check_drift(case, robot, q, qd, 0.4)


def test_every_com_task_of_a_tick_reads_the_same_com_whatever_the_order() -> None:
    """The CoM drift's pinocchio pass writes the robot's CoM again, in other round-off (most states here): a CoM
    task read after another's drift (Example 2's sway after the height) reads the tick's CoM all the same, as a
    task read alone; and the tick's CoM stays after the robot's next pass."""
    robot = get_robot("talos")
    rng = np.random.default_rng(4)
    rewritten = 0
    for _ in range(20):
        terms = robot.terms(*robot.random_state(rng))
        q, qd = terms.q, terms.qd  # (the quaternion normalised)
        data = robot.model.createData()
        pin.computeAllTerms(robot.model, data, q, qd)
        com = data.com[0].copy()
        height, sway = CoM(50.0, 14.0, axes="z"), CoM(50.0, 14.0, axes="xy")
        for task in (height, sway):
            task.bind(robot)
            task.set_target(com + 0.01)
        first = height.compute(terms, 0.0)  # (reads the drift: pinocchio's CoM is written again)
        rewritten += int(not np.array_equal(robot.data.com[0], com))
        after = sway.compute(terms, 0.0)
        alone = sway.compute(robot.terms(q, qd), 0.0)
        assert np.array_equal(terms.com(), com)
        assert np.array_equal(after.b, alone.b) and np.array_equal(after.A, alone.A)
        assert first.b.shape == (1,)
        robot.terms(*robot.random_state(rng))
        assert np.array_equal(terms.com(), com)  # (the tick's own copy)
    assert rewritten >= 10  # (the case the test is about happens)


def test_an_index_view_is_a_slice_only_where_it_reads_the_same_entries() -> None:
    """Indices from 0 up, increasing by one, become a slice (a view); any other list stays as it is; either way
    the entries read are those of the indices."""
    x = np.arange(10.0) * 1.5
    for indices, sliced in (([2, 3, 4], True), ([0], True), ([7, 8, 9], True), ([2, 4], False), ([3, 2], False),
                            ([-2, -1], False), ([-1], False), ([], False), ([1, 1], False)):
        view = index_view(np.array(indices, dtype=np.intp))
        assert isinstance(view, slice) == sliced, indices
        assert np.array_equal(x[view], x[np.array(indices, dtype=np.intp)]), indices


# -- 3. joint selection and errors -----------------------------------------------------------------------------
def test_posture_on_one_joint_selects_that_joint() -> None:
    robot = get_robot("panda")
    task = Posture([-1.2], kp=9.0, kd=4.0, joints=["panda_joint4"])
    task.bind(robot)
    for q, qd in states(robot, 4, n=5):
        A, b = task.compute(robot.terms(q, qd), 0.0)
        assert A.shape == (1, robot.nv)
        expected = np.zeros((1, robot.nv))
        expected[0, robot.model.idx_vs[robot.model.getJointId("panda_joint4")]] = 1.0
        np.testing.assert_array_equal(A, expected)
        q_target = q.copy()
        q_target[3] = -1.2
        err = pin.difference(robot.model, q, q_target)[3]
        np.testing.assert_allclose(b, [9.0 * err - 4.0 * qd[3]], rtol=1e-12, atol=1e-12)


def test_posture_of_all_joints_on_panda_is_identity() -> None:
    robot = get_robot("panda")
    target = robot.q_rest + 0.1
    task = Posture(target, kp=np.arange(1.0, 8.0), kd=2.0)
    task.bind(robot)
    q, qd = states(robot, 8, n=1)[0]
    A, b = task.compute(robot.terms(q, qd), 1.0)
    np.testing.assert_array_equal(A, np.eye(7))
    np.testing.assert_allclose(b, np.arange(1.0, 8.0) * pin.difference(robot.model, q, target) - 2.0 * qd, atol=1e-12)


def test_posture_skips_the_free_flyer_and_rejects_multi_dof_configuration_joints() -> None:
    robot = get_robot("random_chain")
    joints = euclidean_joints(robot.model)
    task = Posture(np.zeros(len(joints)), 1.0, 1.0, joints=joints)
    task.bind(robot)
    A, _ = task.compute(robot.terms(*states(robot, 1, n=1)[0]), 0.0)
    assert not A[:, :6].any()  # the unactuated base is never a posture row
    with pytest.raises(TaskError):  # j_rub and j_sph have nq != nv
        Posture(np.zeros(robot.nq - 7), 1.0, 1.0).bind(robot)


def test_unknown_joint_lists_the_joints() -> None:
    robot = get_robot("panda")
    task = Posture([0.0], 1.0, 1.0, joints=["elbow"])
    with pytest.raises(JointNotFound) as info:
        task.bind(robot)
    message = str(info.value)
    assert "'elbow'" in message
    for joint in robot.joint_names:
        assert repr(joint) in message
    with pytest.raises(JointNotFound):
        wbc.Controller(robot, solver="oracle").add_task(Posture([0.0], 1.0, 1.0, joints=["elbow"]))


@pytest.mark.parametrize(
    "make",
    [
        lambda: FramePosition("no_such_frame", 1.0, 1.0),
        lambda: FrameOrientation("no_such_frame", 1.0, 1.0),
        lambda: FramePose("no_such_frame", 1.0, 1.0),
    ],
)
def test_unknown_frame_lists_the_frames(make: Callable[[], wbc.tasks.Task]) -> None:
    robot = get_robot("panda")
    with pytest.raises(FrameNotFound) as info:
        make().bind(robot)
    message = str(info.value)
    assert "'no_such_frame'" in message
    for frame in robot.frame_names:
        assert repr(frame) in message
    assert isinstance(info.value, KeyError)


@pytest.mark.parametrize(
    "make",
    [
        lambda kp, kd: Posture(np.zeros(7), kp, kd),
        lambda kp, kd: JointTrajectory(Sinusoid(np.zeros(7), 0.1, 1.0), kp, kd),
        lambda kp, kd: FramePosition("panda_hand", kp, kd),
        lambda kp, kd: FrameOrientation("panda_hand", kp, kd),
        lambda kp, kd: FramePose("panda_hand", kp, kd),
        lambda kp, kd: CoM(kp, kd),
    ],
)
def test_bad_gains_are_configuration_errors(make: Callable) -> None:
    make(1.0, 0.0)  # zero is allowed
    for kp, kd in [(-1.0, 1.0), (1.0, -0.5), (np.nan, 1.0), (1.0, np.inf), ([1.0, 2.0], 1.0), (1.0, [-1.0] * 7)]:
        with pytest.raises(ConfigurationError):
            make(kp, kd)


def test_negative_gain_component_of_a_vector_gain() -> None:
    with pytest.raises(ConfigurationError):
        FramePose("panda_hand", [1.0, 1.0, 1.0, 1.0, -1e-9, 1.0], 1.0)


@pytest.mark.parametrize(
    "make",
    [
        lambda: FramePosition("panda_hand", 1.0, 1.0),
        lambda: FrameOrientation("panda_hand", 1.0, 1.0),
        lambda: FramePose("panda_hand", 1.0, 1.0),
        lambda: CoM(1.0, 1.0),
    ],
)
def test_compute_without_target_is_a_task_error(make: Callable[[], wbc.tasks.Task]) -> None:
    robot = get_robot("panda")
    task = make()
    task.bind(robot)
    with pytest.raises(TaskError):
        task.compute(robot.terms(robot.q_rest, np.zeros(robot.nv)), 0.0)


TASKS_WITH_TARGET = [
    lambda: _with_target(FramePosition("panda_hand", 1.0, 1.0), [0.3, 0.0, 0.5]),
    lambda: _with_target(FrameOrientation("panda_hand", 1.0, 1.0), np.eye(3)),
    lambda: _with_target(FramePose("panda_hand", 1.0, 1.0), pin.SE3.Identity()),
    lambda: Posture(np.zeros(7), 1.0, 1.0),
]


def _with_target(task: FramePosition | FrameOrientation | FramePose, target: object) -> wbc.tasks.Task:
    task.set_target(target)  # type: ignore[arg-type]
    return task


@pytest.mark.parametrize("make", TASKS_WITH_TARGET)
def test_unbound_task_is_a_task_error(make: Callable[[], wbc.tasks.Task]) -> None:
    robot = get_robot("panda")
    with pytest.raises(TaskError, match="not bound"):
        make().compute(robot.terms(robot.q_rest, np.zeros(robot.nv)), 0.0)


@pytest.mark.parametrize("make", TASKS_WITH_TARGET)
def test_terms_of_another_robot_are_a_task_error(make: Callable[[], wbc.tasks.Task]) -> None:
    panda, other = get_robot("panda"), wbc.load_robot("panda")  # same model, another Robot object
    task = make()
    task.bind(panda)
    task.compute(panda.terms(panda.q_rest, np.zeros(7)), 0.0)
    with pytest.raises(TaskError):
        task.compute(other.terms(other.q_rest, np.zeros(7)), 0.0)


def test_target_shapes_are_checked() -> None:
    robot = get_robot("panda")
    with pytest.raises(ShapeError):
        Posture(np.zeros(3), 1.0, 1.0).bind(robot)
    with pytest.raises(ShapeError):
        FramePosition("panda_hand", 1.0, 1.0).set_target([0.0, 0.0])
    with pytest.raises(ShapeError):
        CoM(1.0, 1.0).set_target(Sinusoid(np.zeros(2), 0.1, 1.0))
    with pytest.raises(ShapeError):
        FrameOrientation("panda_hand", 1.0, 1.0).set_target(np.diag([1.0, 1.0, -1.0]))


@pytest.mark.parametrize("robot_name", ["panda", "random_chain"])
def test_random_state_is_reproducible_from_the_generator(robot_name: str) -> None:
    """The tests above rely on it: same seed, same states (also through pinocchio's sampler)."""
    robot = get_robot(robot_name)
    first = states(robot, 42, n=3)
    pin.seed(1234)  # pinocchio's global generator must not matter
    np.random.seed(99)
    for (q1, qd1), (q2, qd2) in zip(first, states(robot, 42, n=3), strict=True):
        np.testing.assert_array_equal(q1, q2)
        np.testing.assert_array_equal(qd1, qd2)
    assert not np.array_equal(first[0][0], states(robot, 43, n=1)[0][0])
    for q, _ in first:
        if robot.floating_base:
            assert np.isclose(np.linalg.norm(q[3:7]), 1.0)
        assert np.all(q >= robot.lower_position_limit) and np.all(q <= robot.upper_position_limit)


# -- 4. trajectories -------------------------------------------------------------------------------------------
def assert_derivatives_match(traj: wbc.trajectories.Trajectory, times: Array, dt: float = 1e-5) -> None:
    for t in times:
        p, v, a = traj.sample(t)
        pp, vp, _ = traj.sample(t + dt)
        pm, vm, _ = traj.sample(t - dt)
        scale = max(1.0, np.abs(a).max())
        np.testing.assert_allclose(v, (pp - pm) / (2 * dt), rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(a, (vp - vm) / (2 * dt), rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(a, (pp - 2 * p + pm) / dt**2, rtol=0, atol=1e-3 * scale)


def test_sinusoid_derivatives_and_formula() -> None:
    traj = Sinusoid([0.1, -0.2, 0.3], [0.5, 0.0, 2.0], frequency=1.3, phase=[0.0, 1.0, -2.0])
    assert traj.dim == 3
    times = np.linspace(-2.0, 3.0, 41)
    assert_derivatives_match(traj, times)
    ref = sinusoid_ref(np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.0, 2.0]), 1.3, np.array([0.0, 1.0, -2.0]))
    for t in times:
        for got, want in zip(traj.sample(t), ref(t), strict=True):
            np.testing.assert_allclose(got, want, atol=1e-12)


def test_a_sinusoid_without_fade_in_is_the_faded_formula_past_its_fade() -> None:
    """``fade_in = 0`` takes a shorter sum (``e = 1``, no envelope derivatives): the same values as the envelope's
    formula once a fade-in is over."""
    center, amplitude, phase = [0.1, -0.2, 0.3], [0.5, 0.0, 2.0], [0.0, 1.0, -2.0]
    plain = Sinusoid(center, amplitude, frequency=1.3, phase=phase)
    faded = Sinusoid(center, amplitude, frequency=1.3, phase=phase, fade_in=1e-6)
    for t in np.linspace(0.01, 3.0, 37):
        for got, want in zip(plain.sample(t), faded.sample(t), strict=True):
            assert np.array_equal(got, want)


def test_minimum_jerk_derivatives_and_end_points() -> None:
    start, goal = np.array([0.2, -1.0, 0.0]), np.array([1.0, 0.5, 0.0])
    traj = MinimumJerk(start, goal, duration=2.5, t0=0.5)
    assert_derivatives_match(traj, np.linspace(0.5 + 1e-3, 3.0 - 1e-3, 40))
    for t, where in ((0.5, start), (-3.0, start), (3.0, goal), (10.0, goal)):
        p, v, a = traj.sample(t)
        np.testing.assert_allclose(p, where, atol=1e-12)
        np.testing.assert_allclose(v, 0.0, atol=1e-12)
        np.testing.assert_allclose(a, 0.0, atol=1e-12)
    # the velocity and acceleration vanish continuously at both ends
    for t in (0.5 + 1e-6, 3.0 - 1e-6):
        p, v, a = traj.sample(t)
        assert np.abs(v).max() < 1e-9 and np.abs(a).max() < 1e-4
    # bell-shaped speed: maximal at mid-time, 15/8 of the mean speed
    _, v_mid, a_mid = traj.sample(1.75)
    np.testing.assert_allclose(v_mid, 1.875 * (goal - start) / 2.5, rtol=1e-12)
    np.testing.assert_allclose(a_mid, 0.0, atol=1e-12)
    p_mid = traj.sample(1.75).position
    np.testing.assert_allclose(p_mid, 0.5 * (start + goal), atol=1e-12)


@pytest.mark.parametrize("plane", ["yz", "xz", "xy"])
def test_figure_eight_derivatives_center_and_extent(plane: str) -> None:
    center, width, height, period = np.array([0.4, -0.1, 0.6]), 0.3, 0.2, 4.0
    traj = FigureEight(center, width, height, period, plane=plane)
    assert_derivatives_match(traj, np.linspace(-1.0, 5.0, 37))
    p0, v0, _ = traj.sample(0.0)
    np.testing.assert_allclose(p0, center, atol=1e-15)
    i, j = ("xyz".index(plane[0]), "xyz".index(plane[1]))
    (k,) = {0, 1, 2} - {i, j}
    samples = np.array([traj.sample(t).position for t in np.linspace(0.0, period, 4001)])
    np.testing.assert_allclose(samples[:, k], center[k], atol=1e-15)  # planar
    np.testing.assert_allclose(np.ptp(samples[:, i]), width, rtol=1e-6)
    np.testing.assert_allclose(np.ptp(samples[:, j]), height, rtol=1e-6)
    np.testing.assert_allclose(samples.mean(axis=0)[[i, j]], center[[i, j]], atol=1e-3)
    # periodic, crossing itself at the center half a period later with a different direction
    np.testing.assert_allclose(traj.sample(period).position, center, atol=1e-12)
    p_half, v_half, _ = traj.sample(period / 2)
    np.testing.assert_allclose(p_half, center, atol=1e-12)
    assert abs(np.dot(v0, v_half)) < 0.99 * np.linalg.norm(v0) * np.linalg.norm(v_half)
    ref = figure8_ref(center, width, height, period, plane)
    for t in np.linspace(0.0, period, 17):
        for got, want in zip(traj.sample(t), ref(t), strict=True):
            np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_non_positive_period_frequency_duration_are_configuration_errors(bad: float) -> None:
    with pytest.raises(ConfigurationError):
        FigureEight([0.0, 0.0, 0.0], 0.3, 0.2, bad)
    with pytest.raises(ConfigurationError):
        FigureEight([0.0, 0.0, 0.0], bad, 0.2, 1.0)
    with pytest.raises(ConfigurationError):
        FigureEight([0.0, 0.0, 0.0], 0.3, bad, 1.0)
    with pytest.raises(ConfigurationError):
        Sinusoid([0.0], 1.0, bad)
    with pytest.raises(ConfigurationError):
        MinimumJerk([0.0], [1.0], bad)


def test_unknown_plane_is_a_configuration_error() -> None:
    with pytest.raises(ConfigurationError, match="yz"):
        FigureEight([0.0, 0.0, 0.0], 0.3, 0.2, 1.0, plane="ab")


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6))
def test_trajectory_derivatives_property(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5))
    times = rng.uniform(-3.0, 3.0, 5)
    assert_derivatives_match(Sinusoid(rng.normal(size=n), rng.uniform(0, 2, n), rng.uniform(0.1, 2.0),
                                      rng.normal(size=n)), times)
    t0, T = rng.uniform(-1, 1), rng.uniform(0.5, 3.0)
    assert_derivatives_match(MinimumJerk(rng.normal(size=n), rng.normal(size=n), T, t0),
                             t0 + T * rng.uniform(0.01, 0.99, 5))
    plane = str(rng.choice(["xy", "xz", "yz", "yx", "zx", "zy"]))
    assert_derivatives_match(FigureEight(rng.normal(size=3), rng.uniform(0.05, 1), rng.uniform(0.05, 1),
                                         rng.uniform(0.5, 5), plane=plane), times)


def test_the_joint_tasks_error_is_pinocchios_difference_on_every_vector_joint() -> None:
    """The joint tasks (joint_trajectory, posture, rest_posture) take ``q_d - q`` as the subtraction where the joints'
    configurations are vectors (``nq == nv``): for every joint type of pinocchio with ``nq == nv``, its
    ``difference`` between random configurations is that subtraction, bit for bit (else the tasks would be wrong
    on it). Types with ``nq != nv`` (free flyer, spherical, planar, unbounded revolute) keep ``difference``."""
    pin.seed(7)  # (randomConfiguration's generator)
    seen = []
    for name in dir(pin):
        if not name.startswith("JointModel") or any(part in name for part in ("Composite", "Mimic", "Vector")):
            continue
        try:
            joint = getattr(pin, name)()
            model = pin.Model()
            model.addJoint(0, joint, pin.SE3.Identity(), "joint")
        except Exception:  # (a joint type that needs arguments, or not a joint type)
            continue
        if model.nq != model.nv or model.nq == 0:
            continue
        seen.append(name)
        for _ in range(50):
            q0 = pin.randomConfiguration(model, -3.0 * np.ones(model.nq), 3.0 * np.ones(model.nq))
            q1 = pin.randomConfiguration(model, -3.0 * np.ones(model.nq), 3.0 * np.ones(model.nq))
            assert pin.difference(model, q0, q1).tobytes() == (q1 - q0).tobytes(), name
    assert {"JointModelRX", "JointModelPZ", "JointModelRevoluteUnaligned", "JointModelTranslation"} <= set(seen)
