"""The stack-file forms outside a file: ``load_stack_text``, ``StackTask.set_target_from_spec`` and
``read_contact`` (what the control service's ``load_stack``, ``set_target`` and ``add_contact`` read),
through wbc.spec and the registries as a stack file is read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import wbc
from wbc.config import StackError, build_context, dump_stack, load_stack_text, read_contact, tasks_dir
from wbc.contacts import Contact6D, PointContact
from wbc.errors import ConfigurationError
from wbc.spec import Node, Source
from wbc.trajectories import Constant, MinimumJerk


def test_load_stack_text_builds_what_the_file_builds() -> None:
    text = (tasks_dir() / "panda_eight_M-1.yaml").read_text()
    a, b = load_stack_text(text, "live"), wbc.load_stack("panda_eight_M-1")
    assert dump_stack(a) == dump_stack(b)
    q, qd = a.robot.q_rest + 0.1, np.zeros(7)
    np.testing.assert_array_equal(a.solve(q, qd, 0.3).u, b.solve(q, qd, 0.3).u)


def test_load_stack_text_errors_name_the_source_and_line() -> None:
    bad = Path(__file__).parent / "data" / "bad_stacks" / "04_missing_frame.yaml"
    with pytest.raises(StackError, match=r"^live: stack\[0\]\[0\]\.frame \(line \d+\): frame 'panda_palm' not found"):
        load_stack_text(bad.read_text(), "live")
    with pytest.raises(StackError, match=r"^live \(line 3\): not valid YAML"):
        load_stack_text("robot: panda\nstack: [[\n", "live")


def target(spec: object) -> Node:
    return Source("<target>", Path.cwd()).root({"target": spec}, ["target"])


def test_every_task_of_the_shipped_stacks_reads_its_own_target_back() -> None:
    """``set_target_from_spec`` of each task's own ``to_spec()`` target leaves the stack as it was."""
    for name in ("panda_three_levels", "panda_joint_trajectory", "talos_balance_M-1", "g1_balance"):
        ctrl = wbc.load_stack(name)
        before = dump_stack(ctrl)
        context = build_context(ctrl.robot)
        for entry in ctrl.entries:
            entry.task.set_target_from_spec(target(entry.task.to_spec()["target"]), context)
        assert dump_stack(ctrl) == before, name


def test_targets_of_every_form() -> None:
    ctrl = wbc.load_stack("panda_three_levels")
    context = build_context(ctrl.robot)
    kinds = {e.task.type_name: e.task for e in ctrl.entries}
    hand = kinds["frame_position"]
    hand.set_target_from_spec(target([0.4, 0.1, 0.5]), context)
    assert isinstance(hand.target, Constant) and hand.target.value.tolist() == [0.4, 0.1, 0.5]
    hand.set_target_from_spec(target({"type": "minimum_jerk", "start": "initial", "goal": [0.4, 0.1, 0.5],
                                      "duration": 1.0, "t0": 2.0}), context)
    assert isinstance(hand.target, MinimumJerk) and hand.target.goal.tolist() == [0.4, 0.1, 0.5]
    orientation = kinds["frame_orientation"]
    orientation.set_target_from_spec(target({"rpy": [0.0, 0.0, 0.1]}), context)
    assert abs(orientation.target.rotation[0, 1] + np.sin(0.1)) < 1e-15
    posture = kinds["posture"]
    posture.set_target_from_spec(target([0.5]), context)
    assert posture.trajectory.sample(0.0).position.tolist() == [0.5]
    posture.set_target_from_spec(target("rest"), context)
    robot = ctrl.robot
    rest = robot.q_rest[robot.configuration_indices(list(posture.joints))]
    np.testing.assert_array_equal(posture.trajectory.sample(0.0).position, rest)


@pytest.mark.parametrize(("spec", "match"), [
    ([0.4, 0.1], r"<target>: target: must have 3 values, got 2"),
    ([0.4, float("nan"), 0.5], "must be a list of finite numbers"),
    ("rest", "the word for this target is 'initial', not 'rest'"),
    ({"type": "spiral"}, "a mapping with a type in 'constant', 'sinusoid', 'minimum_jerk', 'figure_eight'"),
    ({"type": "figure_eight", "center": "initial", "width": 0.2, "height": -0.1, "period": 4.0},
     r"target\.height: must be > 0"),
])
def test_a_bad_target_raises_and_the_task_keeps_its_own(spec: object, match: str) -> None:
    ctrl = wbc.load_stack("panda_eight_M-1")
    hand = ctrl.task("hand")
    before = hand.target
    with pytest.raises(StackError, match=match):
        hand.set_target_from_spec(target(spec), build_context(ctrl.robot))
    assert hand.target is before


def test_a_contact_force_target_must_fit_its_contact() -> None:
    """A wrench of the wrong size is refused when set, and in a stack file where the task joins the stack
    (not at the first tick)."""
    ctrl = wbc.load_stack("talos_balance_M-1")
    force = next(e.task for e in ctrl.entries if e.task.type_name == "contact_force")
    with pytest.raises(ConfigurationError, match="has 6 force components; the target has 3"):
        force.set_target_from_spec(target([0.0, 0.0, 400.0]), build_context(ctrl.robot))
    assert force.target is None
    spec = dump_stack(ctrl)
    spec["stack"][2][1]["target"] = [0.0, 0.0, 400.0]
    with pytest.raises(StackError, match=r"stack\[2\]\[1\]\.target: contact 'left_foot' has 6 force components"):
        wbc.load_stack(spec)


def read(spec: object) -> tuple[object, str | None]:
    return read_contact(Source("add_contact", Path.cwd()), ("contact",), spec, build_context(wbc.load_robot("talos")))


def test_contacts_by_the_registry() -> None:
    sole, name = read({"type": "contact_6d", "frame": "left_sole_link", "lx": 0.1, "ly": 0.05, "name": "left"})
    assert isinstance(sole, Contact6D) and name == "left"
    point, name = read({"type": "point", "frame": "hand", "mu": 0.5})
    assert isinstance(point, PointContact) and name is None and point.mu == 0.5
    with pytest.raises(StackError, match=r"contact.lx: a 6D contact needs the sole's half sizes lx and ly"):
        read({"type": "contact_6d", "frame": "left_sole_link"})
    with pytest.raises(StackError, match="unknown key 'size'"):
        read({"type": "point", "frame": "x", "size": 1})
    with pytest.raises(StackError, match=r"contact\.mu: must be > 0"):
        read({"type": "point", "frame": "x", "mu": -1})
    with pytest.raises(StackError, match=r"unknown contact type 'wheel'; valid types are 'point', 'contact_6d'"):
        read({"type": "wheel", "frame": "x"})

