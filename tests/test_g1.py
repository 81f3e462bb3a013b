"""Unitree G1 (29 DOF) on a floating base: the robot file (sole frames, MuJoCo contact boxes, a standing
rest posture with the soles on the floor), a rest tick that commands no motion, and tasks/g1_balance.yaml
standing 5 s on MuJoCo at 1 kHz."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import wbc
from wbc import errors
from wbc.robots import declared_contact_boxes
from wbc.sim import make_plant

FEET = ("left_sole_link", "right_sole_link")
URDF = "g1_description/urdf/g1_29dof_rev_1_0.urdf"
SOLE_BOX = (0.085, 0.025, 0.005)


@functools.cache
def g1() -> wbc.Robot:
    return wbc.load_robot("g1")


def test_g1_loads_with_29_actuated_joints_and_finite_torque_limits() -> None:
    robot = g1()
    assert robot.floating_base
    assert (robot.nq, robot.nv, robot.nu) == (36, 35, 29)
    assert len(robot.joint_names) == 29
    assert np.all(np.isfinite(robot.effort_limit)) and np.all(robot.effort_limit > 0)
    assert math.isclose(pin.computeTotalMass(robot.model), 33.34, abs_tol=0.01)
    assert "g1" in wbc.robots.shipped_robots()


def test_g1_soles_lie_flat_on_the_floor_at_q_rest() -> None:
    """The robot file's sole frames: 35 mm below the ankle roll joint, flat and at z = 0 at ``q_rest``
    (the base height in ``q_rest`` puts them there, so a run from ``q_rest`` starts standing)."""
    robot = g1()
    terms = robot.terms(robot.q_rest, np.zeros(robot.nv))
    soles = [terms.frame_placement(robot.frame_id(f)) for f in FEET]
    for sole in soles:
        assert np.allclose(sole.rotation, np.eye(3), atol=1e-12)
        assert abs(sole.translation[2]) < 1e-9
    assert np.isclose(soles[0].translation[1], -soles[1].translation[1], atol=1e-4)
    com = terms.com()
    for sole in soles:  # the CoM is above the soles' x range, inside the CoP margin of the stack
        assert abs(com[0] - sole.translation[0]) < 0.07
    ankle = robot.model.frames[robot.frame_id("left_ankle_roll_link")]
    left = robot.model.frames[robot.frame_id("left_sole_link")]
    assert left.parentJoint == ankle.parentJoint and left.type == pin.FrameType.OP_FRAME
    offset = ankle.placement.actInv(left.placement)
    assert np.allclose(offset.translation, [0.035, 0.0, -0.035])


def test_the_mujoco_plant_takes_g1s_sole_boxes_from_its_robot_file() -> None:
    robot = g1()
    assert declared_contact_boxes(robot) == dict.fromkeys(FEET, SOLE_BOX)
    plant = make_plant("mujoco", robot, dt=1e-3)
    assert plant.contact_boxes == dict.fromkeys(FEET, SOLE_BOX)
    plant.reset(robot.q_rest, np.zeros(robot.nv))
    assert declared_contact_boxes(wbc.load_robot("talos")) is None  # talos keeps the default boxes


def test_a_rest_tick_of_g1_balance_commands_no_motion() -> None:
    """At ``q_rest``, at rest, with the stack's targets there: ``M qdd = 0`` and the feet carry the weight."""
    ctrl = wbc.load_stack("g1_balance")
    robot = ctrl.robot
    result = ctrl.solve(robot.q_rest, np.zeros(robot.nv), 0.0)
    assert result.status is wbc.TickStatus.SOLVED
    M = pin.crba(robot.model, robot.model.createData(), robot.q_rest)
    assert np.max(np.abs(M @ result.qdd)) < 1e-6
    weight = pin.computeTotalMass(robot.model) * 9.81
    assert math.isclose(sum(f[2] for f in result.forces.values()), weight, rel_tol=1e-3)
    assert np.all(np.abs(result.u) <= robot.effort_limit)


def test_g1_balance_stands_5_s_on_mujoco() -> None:
    """From ``q_rest`` on MuJoCo at 1 kHz for 5 s: the base stays within 1 cm of its start, the soles move
    less than 1 mm, no tick falls back, and both feet carry load at the end."""
    ctrl = wbc.load_stack("g1_balance")
    robot = ctrl.robot
    dt = 1.0 / ctrl.rate
    assert dt == 1e-3
    plant = make_plant("mujoco", robot, dt=dt)
    q0 = robot.q_rest.copy()
    q, qd = q0.copy(), np.zeros(robot.nv)
    plant.reset(q, qd)
    start = robot.terms(q, qd)
    feet0 = [start.frame_placement(robot.frame_id(f)).translation.copy() for f in FEET]
    worst_base = worst_foot = 0.0
    fallbacks = 0
    for k in range(5000):
        result = ctrl.solve(q, qd, k * dt)
        fallbacks += result.status is wbc.TickStatus.FALLBACK
        q, qd = plant.step(result.u)
        if k % 20 == 0 or k == 4999:
            terms = robot.terms(q, qd)
            worst_base = max(worst_base, float(np.linalg.norm(q[:3] - q0[:3])))
            for f, p0 in zip(FEET, feet0, strict=True):
                moved = terms.frame_placement(robot.frame_id(f)).translation - p0
                worst_foot = max(worst_foot, float(np.linalg.norm(moved)))
    assert fallbacks == 0
    assert worst_base < 0.01, worst_base
    assert worst_foot < 0.001, worst_foot
    assert all(force[2] > 100.0 for force in plant.contact_forces().values())


# -- the robot-file keys G1 uses: frames, contact_boxes, the base pose in q_rest ----------------------


def write_robot(tmp_path: Path, extra: str) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(f"urdf: {URDF}\nbase: floating\n{extra}")
    return path


def test_frames_are_added_where_the_robot_file_says(tmp_path: Path) -> None:
    path = write_robot(tmp_path, "frames: {toe: {parent: left_ankle_roll_link, translation: [0.12, 0, -0.035], "
                                 "rpy: [0, 0, 1.5707963267948966]}}\n")
    robot = wbc.load_robot(path)
    ankle = robot.model.frames[robot.frame_id("left_ankle_roll_link")]
    toe = robot.model.frames[robot.frame_id("toe")]
    offset = ankle.placement.actInv(toe.placement)
    assert np.allclose(offset.translation, [0.12, 0.0, -0.035])
    assert np.allclose(offset.rotation, pin.rpy.rpyToMatrix(0.0, 0.0, math.pi / 2))
    assert declared_contact_boxes(robot) is None


@pytest.mark.parametrize(
    ("extra", "error", "message"),
    [
        ("frames: {s: {parent: no_such_link, translation: [0, 0, 0]}}\n", errors.ConfigurationError,
         "frame 'no_such_link' not found; the robot has frames: .*'left_ankle_roll_link'"),
        ("frames: {pelvis: {parent: pelvis, translation: [0, 0, 0]}}\n", errors.ConfigurationError,
         "already has a frame 'pelvis'"),
        ("frames: {s: {parent: pelvis}}\n", errors.ConfigurationError, "missing key 'translation'"),
        ("frames: {s: {parent: pelvis, translation: [0, 0]}}\n", errors.ConfigurationError,
         "translation .*must be 3 finite numbers"),
        ("frames: {s: {parent: pelvis, translation: [0, 0, 0], rotation: [0, 0, 0]}}\n", errors.ConfigurationError,
         r"unknown key 'rotation'; valid keys are 'parent', 'translation', 'rpy'"),
        ("frames: [pelvis]\n", errors.ConfigurationError, "frames .*must be a mapping"),
        ("contact_boxes: {no_such_frame: [0.1, 0.05, 0.005]}\n", errors.ConfigurationError,
         "frame 'no_such_frame' not found; the robot has frames: .*'pelvis'"),
        ("contact_boxes: {left_ankle_roll_link: [0.1, 0.05]}\n", errors.ConfigurationError,
         r"contact_boxes.left_ankle_roll_link .*must be 3 half sizes"),
        ("contact_boxes: {left_ankle_roll_link: [0.1, -0.05, 0.005]}\n", errors.ConfigurationError,
         "must be 3 half sizes"),
        ("q_rest: {root_joint: [0, 0, 0.8, 0, 0, 0, 2]}\n", errors.ConfigurationError,
         "must be 7 finite numbers .* unit quaternion"),
        ("q_rest: {left_knee_joint: fast}\n", errors.ConfigurationError,
         r"q_rest.left_knee_joint .*must be 1 finite number"),
        ("q_rest: {no_such_joint: 0.1}\n", errors.ConfigurationError, "joint 'no_such_joint' not found"),
    ],
)
def test_bad_robot_file_keys_name_the_fix(tmp_path: Path, extra: str, error: type[Exception], message: str) -> None:
    with pytest.raises(error, match=message):
        wbc.load_robot(write_robot(tmp_path, extra))


def test_the_base_pose_in_q_rest_sets_the_free_flyer(tmp_path: Path) -> None:
    robot = wbc.load_robot(write_robot(tmp_path, "q_rest: {root_joint: [0.1, 0.2, 0.8, 0, 0, 0.6, 0.8]}\n"))
    assert np.allclose(robot.q_rest[:7], [0.1, 0.2, 0.8, 0.0, 0.0, 0.6, 0.8])


def test_declared_contact_boxes_reach_the_plant(tmp_path: Path) -> None:
    path = write_robot(tmp_path, "contact_boxes: {left_ankle_roll_link: [0.05, 0.02, 0.01]}\n")
    robot = wbc.load_robot(path)
    plant = make_plant("mujoco", robot, dt=1e-3)
    assert plant.contact_boxes == {"left_ankle_roll_link": (0.05, 0.02, 0.01)}
    assert make_plant("mujoco", robot, dt=1e-3, contact_boxes={}).contact_boxes == {}
