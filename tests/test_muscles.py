"""Over-actuation by muscles: the model D and its checks, the robot file and its round trip, the plants'
muscles, and the scenario on MuJoCo (tasks/muscle_arm_track.yaml): no muscle pushes on any tick, the joints
track, and eq. (22) for contrast asks antagonists to push."""

from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

import wbc
from wbc.cascade import solve_cascade
from wbc.errors import ConfigurationError, MetricError, ShapeError
from wbc.muscles import Muscles
from wbc.robots import dump_robot
from wbc.sim import make_plant, run_closed_loop
from wbc.spec import SpecError
from wbc.tolerances import FEASIBILITY

L = 0.05
EQ20 = np.array([[-L, L, 0, 0], [0, 0, -L, L]])  # the paper's eq. (20)
NAMES = ("a", "b", "c", "d")


@functools.cache
def arm() -> wbc.Robot:
    return wbc.load_robot("muscle_arm")


def test_the_paper_s_antagonistic_pairs_are_a_valid_muscle_model() -> None:
    muscles = Muscles(NAMES, EQ20, np.full(4, 100.0))
    assert muscles.count == 4
    assert np.allclose(muscles.torques([1, 2, 3, 5]), [L, 2 * L])
    assert np.array_equal(muscles.pull([-1.0, 50.0, 200.0, 0.0]), [0.0, 50.0, 100.0, 0.0])
    f = muscles.forces_for(np.array([2.0, -1.0]))  # within reach: exact, with pulling muscles only
    assert np.all(f >= 0) and np.allclose(muscles.torques(f), [2.0, -1.0])


@pytest.mark.parametrize("D, f_max, message", [
    (np.ones((2, 2)), np.ones(2), "more columns (muscles) than rows (joints)"),
    (np.ones(4), np.ones(4), "finite (nv, nm) matrix"),
    (np.array([[-L, L, 0, 0], [0, 0, -L, np.nan]]), np.ones(4), "non-finite"),
    (np.array([[-L, L, -L, L], [0, 0, 0, 0]]), np.ones(4), "rank 1; it needs rank nv = 2"),
    (np.array([[L, L, 0, 0], [0, 0, -L, L]]), np.ones(4), "cannot make every joint torque by pulling"),
    (EQ20, np.ones(3), "f_max must be 4 finite maximum forces > 0"),
    (EQ20, np.array([1.0, 1.0, 0.0, 1.0]), "f_max must be 4 finite maximum forces > 0"),
])
def test_a_bad_muscle_matrix_is_refused_with_what_is_wrong(D: np.ndarray, f_max: np.ndarray, message: str) -> None:
    with pytest.raises((ShapeError, ConfigurationError), match=message.replace("(", r"\(").replace(")", r"\)")):
        Muscles(NAMES, D, f_max)


def test_a_muscle_matrix_must_fit_the_robot() -> None:
    model = arm().model
    three = np.kron(np.eye(3), [[-L, L]])  # three joints, a pair each: a valid model of another robot
    with pytest.raises(ConfigurationError, match="D has 3 rows"):
        wbc.Robot(model, muscles=Muscles(tuple("abcdef"), three, np.ones(6)))


def test_the_muscle_arm_file_declares_its_actuation() -> None:
    robot = arm()
    assert robot.muscles is not None
    assert (robot.nv, robot.nu, robot.nj) == (2, 6, 2)
    assert robot.actuator_space is wbc.robot.ActuatorSpace.MUSCLE
    assert robot.actuator_names == robot.muscles.names and len(set(robot.muscles.names)) == 6
    assert np.all(robot.effort_limit == robot.muscles.f_max)
    D = robot.muscles.D
    # two antagonistic pairs (one joint each) and one biarticular pair, constant moment arms
    assert np.count_nonzero(D[:, :4], axis=0).tolist() == [1, 1, 1, 1]
    assert np.count_nonzero(D[:, 4:], axis=0).tolist() == [2, 2]
    assert np.allclose(D @ np.ones(6), 0.0)  # every muscle has an antagonist of the same arm
    assert "muscles=6" in repr(robot)


def write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "arm.urdf").write_text((wbc.robots.robots_dir() / "muscle_arm.urdf").read_text())
    path = tmp_path / "arm.yaml"
    path.write_text(text)
    return path


BASE = "urdf: arm.urdf\nmuscles:\n"


@pytest.mark.parametrize("muscles, message", [
    ("  - {name: a, f_max: 100, moment_arms: {shoulder: 0.04}}\n  - {name: b, f_max: 100, moment_arms: "
     "{shoulder: -0.04}}\n  - {name: c, f_max: 100, moment_arms: {shoulder: 0.03}}\n",
     "rank 1; it needs rank nv = 2"),
    ("  - {name: a, f_max: 100, moment_arms: {knee: 0.04}}\n", "unknown joint 'knee'; the joints are"),
    ("  - {name: a, f_max: -1, moment_arms: {shoulder: 0.04}}\n", "must be > 0"),
    ("  - {name: a, f_max: 100, moment_arms: 0.04}\n", "must be a mapping {joint: moment arm [m]}"),
    ("  - {name: a, f_max: 100, moment_arms: {shoulder: 0.04}, pennation: 0.1}\n", "unknown key 'pennation'"),
    ("  - {name: a, f_max: 100, moment_arms: {shoulder: 0.04}}\n  - {name: b, f_max: 100, moment_arms: "
     "{elbow: 0.04}}\n  - {name: c, f_max: 100, moment_arms: {shoulder: 0.03, elbow: 0.02}}\n",
     "cannot make every joint torque by pulling"),
])
def test_a_bad_muscle_list_in_a_robot_file_names_the_key_and_line(tmp_path: Path, muscles: str, message: str) -> None:
    with pytest.raises(SpecError, match=message if "|" in message else re.escape(message)) as info:
        wbc.load_robot(write(tmp_path, BASE + muscles))
    assert "arm.yaml" in str(info.value) and "muscles" in str(info.value) and "line" in str(info.value)


def test_the_robot_file_round_trip(tmp_path: Path) -> None:
    """muscle_arm.yaml -> dump_robot -> a file -> load_robot: the same model, rest posture and muscles; and the
    dump of that is the same mapping. The same holds for the panda (frames) and talos_arm (SRDF, locked joints)."""
    for name in ("muscle_arm", "panda", "talos_arm"):
        first = wbc.load_robot(name)
        spec = dump_robot(first)
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(spec, sort_keys=False))
        again = wbc.load_robot(path)
        assert dump_robot(again) == {**spec, "name": first.name}
        assert (again.nq, again.nv, again.nu, again.joint_names) == (first.nq, first.nv, first.nu, first.joint_names)
        assert again.frame_names == first.frame_names and np.array_equal(again.q_rest, first.q_rest)
        q, qd = first.random_state(np.random.default_rng(0))
        a, b = first.terms(q, qd), again.terms(q, qd)
        assert np.allclose(a.M, b.M, rtol=1e-14, atol=1e-14) and np.allclose(a.h, b.h, rtol=1e-14, atol=1e-14)
        if first.muscles is not None:
            assert again.muscles is not None and again.muscles.names == first.muscles.names
            assert np.array_equal(again.muscles.D, first.muscles.D)
            assert np.array_equal(again.muscles.f_max, first.muscles.f_max)


def test_muscle_stack_round_trip_and_its_metric() -> None:
    ctrl = wbc.load_stack("muscle_arm_track")
    assert ctrl.metric.name == "I" and np.all(ctrl.tone == 5.0)
    again = wbc.load_stack(wbc.dump_stack(ctrl))
    q, qd = arm().q_rest + 0.1, np.array([0.2, -0.3])
    assert np.array_equal(again.tick(q, qd, 0.4), wbc.load_stack("muscle_arm_track").tick(q, qd, 0.4))
    assert np.array_equal(again.tone, ctrl.tone)
    with pytest.raises(MetricError, match="weighs joint torques by the inertia; muscle_arm's command is its 6 muscle"):
        wbc.Controller(arm(), metric="M^-1")
    with pytest.raises(ConfigurationError, match="tone must be one force >= 0"):
        wbc.Controller(arm(), tone=[1.0, 2.0])
    with pytest.raises(ConfigurationError, match="always imposed"):
        wbc.Controller(arm(), torque_limits=True)
    with pytest.raises(ConfigurationError, match="joint motors"):
        wbc.Controller(wbc.load_robot("panda"), tone=3.0)
    torque = wbc.Controller(arm(), metric="torque")  # diag(f_max^-2): the load shared by strength
    assert np.allclose(np.diag(torque.metric.matrix(arm().terms(q, qd))), arm().effort_limit ** -2.0)


def test_both_plants_give_the_joints_d_f_of_pulling_muscles() -> None:
    """MuJoCo's fixed tendons (coefficients: D's columns) and pinocchio's D f agree; a push is clamped to 0."""
    robot = arm()
    assert robot.muscles is not None
    mujoco_plant, pin_plant = make_plant("mujoco", robot), make_plant("pinocchio", robot)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q, qd = robot.q_rest + rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
        f = rng.uniform(-200, 900, 6)
        a = mujoco_plant.acceleration(q, qd, f)  # type: ignore[attr-defined]
        b = pin_plant.acceleration(q, qd, f)  # type: ignore[attr-defined]
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9)
        terms = robot.terms(q, qd)
        assert np.allclose(terms.M @ b + terms.h, robot.muscles.D @ robot.muscles.pull(f), rtol=1e-9, atol=1e-9)


def test_on_mujoco_no_muscle_pushes_and_the_joints_track() -> None:
    """tasks/muscle_arm_track.yaml, 1.5 s on MuJoCo (the fade-in and half a period): no negative (or above
    f_max) muscle force on any tick, and the joints track (RMS below 2 mrad); the stack's closed form (eq. 22,
    tone 0) commands a pushing muscle on every tick, which the plant's muscles cannot follow (the arm misses by
    0.1 rad and more)."""
    ctrl = wbc.load_stack("muscle_arm_track")
    robot = ctrl.robot
    record = run_closed_loop(ctrl, make_plant("mujoco", robot), 1.5)
    assert set(record.status_counts()) == {"solved"}
    assert np.all(record.u >= 0.0) and np.all(record.u <= robot.effort_limit)
    for k in range(0, record.t.size, 25):  # the QP's own forces, before the command's clip to round-off
        problem = ctrl.build(record.q[k], record.qd[k], float(record.t[k]))
        raw = solve_cascade(problem.hierarchy, ctrl.cascade, ctrl.backend).x
        slack = FEASIBILITY * (1.0 + float(np.abs(raw).max()))
        assert raw.min() >= -slack and np.all(raw <= robot.effort_limit + slack), (record.t[k], raw)
    values, targets = record.traces["joints"]
    assert np.sqrt(np.mean(np.sum((targets - values) ** 2, axis=1))) < 2e-3
    closed = wbc.load_stack("muscle_arm_track", overrides={"solver": "oracle", "tone": 0.0,
                                                               "limits": {"joints": False}})
    contrast = run_closed_loop(closed, make_plant("mujoco", robot), 1.0)
    assert np.all(np.any(contrast.u < 0.0, axis=1))
    values, targets = contrast.traces["joints"]
    assert np.sqrt(np.mean(np.sum((targets - values)[contrast.t >= 0.5] ** 2, axis=1))) > 0.1
