"""The stack-file forms outside a file: ``load_stack_text``, ``target_from_spec``, ``contact_from_spec``
(what the control service's ``load_stack``, ``set_target`` and ``add_contact`` read)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import wbc
from wbc.config import StackError, contact_from_spec, load_stack_text, target_from_spec, tasks_dir
from wbc.contacts import Contact6D, PointContact
from wbc.trajectories import Constant, MinimumJerk


def test_load_stack_text_builds_what_the_file_builds() -> None:
    text = (tasks_dir() / "panda_eight_M-1.yaml").read_text()
    a, b = load_stack_text(text, "live"), wbc.load_stack("panda_eight_M-1")
    assert a.to_dict() == b.to_dict()
    q, qd = a.robot.q_rest + 0.1, np.zeros(7)
    pa, pb = a.build(q, qd, 0.3), b.build(q, qd, 0.3)  # the same problem, bit for bit (its solve is proxsuite's)
    for (A, b_), (B, c) in zip(pa.task_levels, pb.task_levels, strict=True):
        np.testing.assert_array_equal(A, B)
        np.testing.assert_array_equal(b_, c)
    np.testing.assert_array_equal(pa.u1, pb.u1)
    np.testing.assert_array_equal(pa.metric, pb.metric)


def test_load_stack_text_errors_name_the_source_and_line() -> None:
    bad = Path(__file__).parent / "data" / "bad_stacks" / "04_missing_frame.yaml"
    with pytest.raises(StackError, match=r"^live: stack\[0\]\[0\]\.frame \(line \d+\): frame 'panda_palm' not found"):
        load_stack_text(bad.read_text(), "live")
    with pytest.raises(StackError, match=r"^live \(line 3\): not valid YAML"):
        load_stack_text("robot: panda\nstack: [[\n", "live")


def test_targets_of_every_kind() -> None:
    ctrl = wbc.load_stack("panda_three_levels")
    kinds = {e.task.type_name: e.task for e in ctrl.entries}
    hand = kinds["frame_position"]
    target = target_from_spec(hand, [0.4, 0.1, 0.5])
    assert isinstance(target, Constant) and target.value.tolist() == [0.4, 0.1, 0.5]
    jerk = target_from_spec(hand, {"type": "minimum_jerk", "start": "initial", "goal": [0.4, 0.1, 0.5],
                                   "duration": 1.0, "t0": 2.0})
    assert isinstance(jerk, MinimumJerk) and jerk.goal.tolist() == [0.4, 0.1, 0.5]
    hand.set_target(jerk)
    rotation = target_from_spec(kinds["frame_orientation"], {"rpy": [0.0, 0.0, 0.1]})
    assert abs(rotation.rotation[0, 1] + np.sin(0.1)) < 1e-15
    posture = next(e.task for e in ctrl.entries if e.task.type_name == "posture")
    assert target_from_spec(posture, "rest").dim == posture.dim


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
        target_from_spec(hand, spec)
    assert hand.target is before


def test_contact_specs() -> None:
    sole, name = contact_from_spec({"type": "contact_6d", "frame": "left_sole_link", "lx": 0.1, "ly": 0.05,
                                    "name": "left"})
    assert isinstance(sole, Contact6D) and name == "left"
    point, name = contact_from_spec({"type": "point", "frame": "hand", "mu": 0.5})
    assert isinstance(point, PointContact) and name is None and point.mu == 0.5
    with pytest.raises(StackError, match="a 6D contact needs the sole's half sizes lx and ly"):
        contact_from_spec({"type": "contact_6d", "frame": "left_sole_link"})
    with pytest.raises(StackError, match="unknown key 'size'"):
        contact_from_spec({"type": "point", "frame": "x", "size": 1})
    with pytest.raises(StackError, match=r"mu: must be > 0"):
        contact_from_spec({"type": "point", "frame": "x", "mu": -1})
