"""Robots load by name, robot YAML or URDF; the one-pass terms match pinocchio's separate algorithms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_chain, shipped_robot

import wbc
from wbc import errors
from wbc.robots import example_robot_data_dir


def test_shipped_robots() -> None:
    assert {"panda", "talos_arm", "talos"} <= set(wbc.shipped_robots())
    panda = shipped_robot("panda")
    assert (panda.nq, panda.nv, panda.nu, panda.floating_base) == (7, 7, 7, False)
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert np.allclose(panda.effort_limit, [87, 87, 87, 87, 12, 12, 12])
    arm = shipped_robot("talos_arm")
    assert arm.joint_names == tuple(f"arm_left_{i}_joint" for i in range(1, 8))
    assert (arm.nv, arm.floating_base) == (7, False)
    talos = shipped_robot("talos")
    assert (talos.nq, talos.nv, talos.nu, talos.floating_base) == (39, 38, 32, True)
    assert talos.q_rest[2] > 1.0  # half-sitting: the base is about 1 m up


def test_load_by_urdf_and_yaml_path(tmp_path: Path) -> None:
    urdf = example_robot_data_dir() / "panda_description" / "urdf" / "panda.urdf"
    full = wbc.load_robot(urdf)
    assert full.nv == 9  # fingers not locked
    spec = tmp_path / "my_panda.yaml"
    spec.write_text(f"urdf: {urdf}\njoints: [panda_joint1, panda_joint2]\nq_rest: {{panda_joint2: 0.5}}\n")
    two = wbc.load_robot(spec)
    assert two.nv == 2 and two.q_rest[1] == 0.5


def test_from_pinocchio() -> None:
    robot = wbc.Robot.from_pinocchio(pin.buildSampleModelManipulator(), name="sample")
    assert robot.nv == 6 and not robot.floating_base
    assert "effector_body" in robot.frame_names


def test_terms_keep_their_own_configuration() -> None:
    """M^-1 is computed on first use: from the configuration the tick was built at, not from the caller's
    array changed in place afterwards."""
    robot = wbc.load_robot("panda")
    q = robot.q_rest.copy()
    terms = robot.terms(q, np.zeros(robot.nv))
    M = terms.M.copy()
    q += 0.5
    np.testing.assert_allclose(terms.Minv @ M, np.eye(robot.nv), atol=1e-9)


def test_a_live_placement_is_the_ticks_until_the_next_pass_and_a_copy_stays() -> None:
    """``Terms.live_placement`` (what a task reads within its tick) is the frame's placement of that tick, the copy
    ``frame_placement`` makes the same; after the robot's next pass the live one is the new state's, the copy not."""
    robot = wbc.load_robot("panda")
    frame = robot.frame_id("panda_hand")
    first = robot.terms(robot.q_rest, np.zeros(7))
    kept = first.frame_placement(frame)
    live = first.live_placement(frame)
    assert np.array_equal(live.translation, kept.translation) and np.array_equal(live.rotation, kept.rotation)
    q = robot.q_rest + 0.3
    second = robot.terms(q, np.zeros(7))
    assert np.array_equal(first.live_placement(frame).translation, second.frame_placement(frame).translation)
    assert not np.allclose(kept.translation, second.frame_placement(frame).translation)


@pytest.mark.parametrize("bad, what", [
    ("pandas", "unknown robot 'pandas'; shipped robots are: .*panda.*talos_arm"),
    ("nowhere.urdf", "does not exist"),
    ("nowhere.yaml", "does not exist"),
])
def test_unknown_robot(bad: str, what: str) -> None:
    with pytest.raises(errors.RobotNotFound, match=what):
        wbc.load_robot(bad)


@pytest.mark.parametrize("text, what", [
    ("urdf: x.urdf\ncolour: red\n", r"colour \(line 2\): unknown key 'colour'; valid keys are"),
    ("name: nothing\n", "missing key 'urdf'"),
    ("urdf: panda_description/urdf/panda.urdf\nbase: flying\n", "base .*'flying'; valid choices are 'fixed'"),
    ("urdf: panda_description/urdf/panda.urdf\njoints: [elbow]\n", "joint 'elbow' not found"),
    ("urdf: [unclosed\n", "not valid YAML"),
    ("- a\n- b\n", "must be a mapping"),
])
def test_bad_robot_file(tmp_path: Path, text: str, what: str) -> None:
    spec = tmp_path / "bad.yaml"
    spec.write_text(text)
    with pytest.raises(errors.WbcError, match=what):
        wbc.load_robot(spec)


@pytest.mark.parametrize("robot", [shipped_robot("panda"), shipped_robot("talos_arm"), shipped_robot("talos"),
                                   random_chain(3)], ids=lambda r: r.name)
def test_terms_match_separate_pinocchio_algorithms(robot: wbc.Robot) -> None:
    """Ten states in a row on one robot: every term is that state's (the views of the robot's data that ``Terms``
    reads are made once and must follow each pass)."""
    rng = np.random.default_rng(0)
    data = robot.model.createData()
    for _ in range(10):
        q, qd = robot.random_state(rng)
        terms = robot.terms(q, qd)
        M = pin.crba(robot.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.allclose(terms.M, M, atol=1e-10)
        assert np.allclose(terms.Minv @ M, np.eye(robot.nv), atol=1e-8)
        assert np.allclose(terms.h, pin.nonLinearEffects(robot.model, data, q, qd), atol=1e-9)
        assert np.allclose(terms.g, pin.computeGeneralizedGravity(robot.model, data, q), atol=1e-9)
        assert np.allclose(terms.com(), pin.centerOfMass(robot.model, data, q), atol=1e-12)
        assert np.allclose(terms.com_jacobian(), pin.jacobianCenterOfMass(robot.model, data, q), atol=1e-12)
        # CoM drift: acceleration of the CoM at qdd = 0
        pin.centerOfMass(robot.model, data, q, qd, np.zeros(robot.nv))
        assert np.allclose(terms.com_drift(), data.acom[0], atol=1e-9)
        frame = robot.frame_id(robot.info.end_effector) if robot.info.end_effector else len(robot.frame_names) - 1
        pin.forwardKinematics(robot.model, data, q, qd, np.zeros(robot.nv))
        pin.updateFramePlacements(robot.model, data)
        acc = pin.getFrameClassicalAcceleration(robot.model, data, frame, pin.LOCAL_WORLD_ALIGNED).vector
        assert np.allclose(terms.frame_drift(frame), acc, atol=1e-9)
        # the views made once (the robot's data, written anew by each pass) read this state's frame
        position, rotation = terms.live_frame(frame)
        assert np.allclose(position, data.oMf[frame].translation, atol=1e-12)
        assert np.allclose(rotation, data.oMf[frame].rotation, atol=1e-12)


def test_random_state_is_reproducible_and_within_limits() -> None:
    robot = shipped_robot("panda")
    q1, v1 = robot.random_state(np.random.default_rng(5))
    q2, v2 = robot.random_state(np.random.default_rng(5))
    assert np.array_equal(q1, q2) and np.array_equal(v1, v2)
    assert np.all(q1 >= robot.lower_position_limit) and np.all(q1 <= robot.upper_position_limit)
