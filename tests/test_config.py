"""YAML stacks: the shipped ones load and run; Python and YAML build identical controllers;
load -> dump -> load gives the same torques; every malformed file gets a clear error."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

import wbc
from wbc.cli import main
from wbc.config import shipped_stacks, tasks_dir
from wbc.sim import make_plant
from wbc.tasks import FrameOrientation, FramePosition, Posture, RestPosture
from wbc.tasks.base import StackTask
from wbc.trajectories import FigureEight

BAD = sorted((Path(__file__).parent / "data" / "bad_stacks").glob("*.yaml"))


def assert_same_controller(a: wbc.Controller, b: wbc.Controller, q: np.ndarray, qd: np.ndarray, t: float) -> None:
    """Identical controllers build identical problems (to 1e-12) and give the same torques: to 1e-12 where
    every level is met exactly; to 1e-8 where a level is met in least squares (its residuals too), the
    command among the minimisers being picked by the cascade's tie-break QP (before it, on a floating base
    with a 32-row posture level in least squares under the contact and torque limits, the torques of two
    such controllers differed by up to ~5e-5 relative on these states, up to 280 % along a run)."""
    pa, pb = a.build(q, qd, t), b.build(q, qd, t)
    assert len(pa.task_levels) == len(pb.task_levels)
    for (A1, b1), (A2, b2) in zip(pa.task_levels, pb.task_levels, strict=True):
        assert np.allclose(A1, A2, rtol=1e-12, atol=1e-12) and np.allclose(b1, b2, rtol=1e-12, atol=1e-12)
    assert np.allclose(pa.metric, pb.metric, rtol=1e-12, atol=1e-12)
    assert np.allclose(pa.u1, pb.u1, rtol=1e-12, atol=1e-12)
    ra, rb = a.solve(q, qd, t), b.solve(q, qd, t)
    assert ra.status is rb.status
    if ra.status is wbc.TickStatus.SOLVED:
        assert np.max(np.abs(ra.u - rb.u)) <= 1e-12 * max(1.0, float(np.max(np.abs(ra.u))))
        return
    assert np.allclose(ra.residuals, rb.residuals, rtol=1e-8, atol=1e-8)
    assert np.max(np.abs(ra.u - rb.u)) <= 1e-8 * max(1.0, float(np.max(np.abs(ra.u))))


def states(robot: wbc.Robot, n: int, seed: int = 0, near_rest: bool = False) -> list[tuple[np.ndarray, np.ndarray,
                                                                                            float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q, qd = robot.random_state(rng, speed=0.5)
        if robot.floating_base:  # standing on its feet, as the stack's contacts say; not tumbling in the air
            q = robot.q_rest.copy()
            q[7:] += rng.uniform(-0.02, 0.02, robot.nu)
            qd = rng.normal(size=robot.nv) * 0.01
        elif near_rest:  # a stack that starts only in some states (pressing on a surface): about its start
            q = robot.q_rest + rng.uniform(-0.002, 0.002, robot.nq)
            qd = rng.normal(size=robot.nv) * 0.05
        out.append((q, qd, float(rng.uniform(0, 8))))
    return out


def starts_anywhere(ctrl: wbc.Controller) -> bool:
    """False for a stack with a task that checks the state it starts in (force control near its surface)."""
    return all(type(e.task).check_start is StackTask.check_start for e in ctrl.entries)


@pytest.mark.parametrize("name", shipped_stacks())
def test_shipped_stack_validates_and_runs_a_short_closed_loop(name: str) -> None:
    ctrl = wbc.load_stack(name)
    robot = ctrl.robot
    dt = 1.0 / ctrl.rate
    plant = make_plant("mujoco" if robot.floating_base else "pinocchio", robot, dt=dt)  # contacts need MuJoCo
    q, qd = robot.q_rest.copy(), np.zeros(robot.nv)
    plant.reset(q, qd)
    for k in range(300):
        result = ctrl.solve(q, qd, k * dt)
        assert result.status is not wbc.TickStatus.FALLBACK
        q, qd = plant.step(result.u)
    top = ctrl.entries[0]
    assert np.linalg.norm(top.task.error(robot.terms(q, qd), 300 * dt)) < 0.05


@pytest.mark.parametrize("name", shipped_stacks())
def test_load_dump_load_gives_the_same_torques(name: str, tmp_path: Path) -> None:
    first = wbc.load_stack(name)
    path = tmp_path / "again.yaml"
    wbc.write_stack(first, path)
    second = wbc.load_stack(path)
    third = wbc.load_stack(wbc.dump_stack(first))
    # each pair sees the same states in the same order: a solver's warm start and its previous active set
    # are part of a controller's state
    for again in (second, third):
        first = wbc.load_stack(name)
        for q, qd, t in states(first.robot, 10, near_rest=not starts_anywhere(first)):
            assert_same_controller(first, again, q, qd, t)


def test_python_and_yaml_build_identical_controllers() -> None:
    """tasks/panda_three_levels.yaml rebuilt by hand with the Python API."""
    robot = wbc.load_robot("panda")
    ctrl = wbc.Controller(robot, metric="M^-1", cascade="lexicographic", torque_limits=True, joint_limits=True)
    start = robot.terms(robot.q_rest, np.zeros(7))
    hand_frame = robot.frame_id("panda_hand")
    hand = FramePosition("panda_hand", kp=300, kd=35)
    hand.set_target(wbc.trajectories.Sinusoid(start.frame_placement(hand_frame).translation.copy(),
                                              [0.0, 0.1, 0.05], frequency=0.25))
    ctrl.add_task(hand, level=0, name="hand")
    down = FrameOrientation("panda_hand", kp=100, kd=20)
    down.set_target(start.frame_placement(hand_frame).rotation.copy())
    ctrl.add_task(down, level=1, name="point_down")
    ctrl.add_task(Posture([0.3], kp=20, kd=9, joints=["panda_joint1"]), level=2, name="swivel")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10, kd=6), compensate=True)
    from_yaml = wbc.load_stack("panda_three_levels")
    for q, qd, t in states(robot, 20, seed=1):
        assert_same_controller(ctrl, from_yaml, q, qd, t)


def test_python_and_yaml_figure_eight() -> None:
    robot = wbc.load_robot("talos_arm")
    for metric, tag in (("M^-2", "M-2"), ("M^-1", "M-1"), ("I", "I")):
        ctrl = wbc.Controller(robot, metric=metric, torque_limits=True, joint_limits=True)
        frame = "gripper_left_base_link"
        center = robot.terms(robot.q_rest, np.zeros(7)).frame_placement(robot.frame_id(frame)).translation.copy()
        hand = FramePosition(frame, kp=400, kd=40)
        hand.set_target(FigureEight(center, 0.1, 0.1, 8.0, "yz"))
        ctrl.add_task(hand, name="hand")
        ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10, kd=6), compensate=True)
        from_yaml = wbc.load_stack(f"talos_arm_eight_{tag}")
        for q, qd, t in states(robot, 10, seed=2):
            assert_same_controller(ctrl, from_yaml, q, qd, t)


def test_live_retarget_and_switches_by_name() -> None:
    ctrl = wbc.load_stack("panda_three_levels")
    q, qd = ctrl.robot.q_rest, np.zeros(7)
    before = ctrl.tick(q, qd, 0.0)
    ctrl.task("swivel").set_target([0.5])  # type: ignore[attr-defined]
    assert not np.allclose(ctrl.tick(q, qd, 0.0), before)
    ctrl.disable("point_down")
    assert len(ctrl.build(q, qd, 0.0).task_levels) == 2
    assert wbc.dump_stack(ctrl)["stack"][1][0]["enabled"] is False


def test_dict_source_and_relative_robot_path(tmp_path: Path) -> None:
    robot_file = tmp_path / "arm.yaml"
    robot_file.write_text((wbc.robots.robots_dir() / "panda.yaml").read_text())
    stack = tmp_path / "stack.yaml"
    stack.write_text("robot: arm.yaml\nstack:\n  - - {type: posture, kp: 10, kd: 5}\n")
    ctrl = wbc.load_stack(stack)
    assert ctrl.robot.nv == 7
    assert wbc.load_stack({"robot": "panda", "stack": [[{"type": "com", "kp": 1, "kd": 1}]]}).entries[0].task.dim == 3


def test_stacks_are_packaged_data() -> None:
    assert (tasks_dir() / "panda_eight_M-1.yaml").is_file()
    assert len(shipped_stacks()) >= 9


def test_the_bad_corpus_is_large() -> None:
    assert len(BAD) >= 20


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.stem)
def test_malformed_stack_gives_exit_2_and_one_clear_paragraph(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    expected = path.read_text().splitlines()[0].removeprefix("# expect: ")
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("\n") == 1, err  # one paragraph
    assert str(path) in err
    assert re.search(expected, err), err


@pytest.mark.parametrize("path", BAD[:6], ids=lambda p: p.stem)
def test_malformed_stack_raises_stack_error_from_python(path: Path) -> None:
    with pytest.raises(wbc.StackError):
        wbc.load_stack(path)


def test_dump_refuses_what_it_cannot_write() -> None:
    ctrl = wbc.Controller(wbc.Robot.from_pinocchio(pin.buildSampleModelManipulator()))
    with pytest.raises(wbc.errors.ConfigurationError, match="built in code"):
        wbc.dump_stack(ctrl)
    robot = wbc.load_robot("panda")
    with pytest.raises(wbc.errors.ConfigurationError, match="callable metric"):
        wbc.dump_stack(wbc.Controller(robot, metric=lambda terms: terms.Minv))


def test_yaml_round_trip_is_plain_yaml(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    wbc.write_stack(wbc.load_stack("panda_eight_M-2"), path)
    data = yaml.safe_load(path.read_text())
    assert data["metric"] == "M^-2" and data["stack"][0][0]["target"]["type"] == "figure_eight"


def test_contacts_in_yaml(tmp_path: Path) -> None:
    ctrl = wbc.load_stack("talos_stand")
    assert sorted(ctrl.contacts) == ["left_foot", "right_foot"]
    assert wbc.dump_stack(ctrl)["contacts"][0]["type"] == "contact_6d"
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: talos\ncontacts:\n  - {type: contact_6d, frame: left_sole_link, lx: 0.1}\n"
                   "stack:\n  - - {type: com, kp: 1, kd: 1}\n")
    with pytest.raises(wbc.StackError, match=r"contacts\[0\]\.ly .*half sizes lx and ly"):
        wbc.load_stack(bad)
    bad.write_text("robot: panda\ncontacts:\n  - {type: point, frame: panda_hand}\nstack:\n  - - {type: com, kp: 1, "
                   "kd: 1}\n")
    with pytest.raises(wbc.StackError, match="contacts are for floating-base robots"):
        wbc.load_stack(bad)
