"""The stacking API: names, levels, weights, live retargeting, enabling and disabling."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shipped_robot

import wbc
from wbc.tasks import FramePosition, Posture, RestPosture


@pytest.fixture
def panda() -> wbc.Robot:
    return shipped_robot("panda")


def test_names_levels_and_entries(panda: wbc.Robot) -> None:
    ctrl = wbc.Controller(panda)
    hand = ctrl.add_task(FramePosition("panda_hand", 100.0, 20.0), level=2)
    elbow = ctrl.add_task(Posture([0.2], 10.0, 5.0, joints=["panda_joint4"]), level=0, name="elbow")
    ctrl.add_task(Posture(panda.q_rest, 1.0, 1.0), level=2, weight=0.5)
    assert [e.name for e in ctrl.entries] == ["elbow", "frame_position:panda_hand", "posture"]
    assert ctrl.task("elbow") is elbow and ctrl.task("frame_position:panda_hand") is hand
    assert ctrl.remove_task("posture").type_name == "posture"
    assert [e.name for e in ctrl.entries] == ["elbow", "frame_position:panda_hand"]
    second = ctrl.add_task(FramePosition("panda_link7", 1.0, 1.0))
    assert second is ctrl.task("frame_position:panda_link7")


def test_sparse_levels_keep_their_order(panda: wbc.Robot) -> None:
    """Levels 0 and 5 are the first and second level; a missing level number means nothing."""
    ctrl = wbc.Controller(panda, cascade="lexicographic")
    hand = FramePosition("panda_hand", 100.0, 20.0)
    hand.set_target([0.4, 0.0, 0.5])
    ctrl.add_task(hand, level=5)
    ctrl.add_task(Posture(panda.q_rest, 10.0, 5.0), level=0)
    q, qd = panda.q_rest + 0.1, np.zeros(7)
    levels = ctrl.build(q, qd, 0.0).task_levels
    assert [A.shape[0] for A, _ in levels] == [7, 3]


def test_retarget_live_changes_the_command(panda: wbc.Robot) -> None:
    ctrl = wbc.Controller(panda)
    hand = FramePosition("panda_hand", 100.0, 20.0)
    hand.set_target([0.4, 0.0, 0.5])
    ctrl.add_task(hand, name="hand")
    ctrl.set_joint_space(RestPosture(panda.q_rest, 10.0, 6.0))
    q, qd = panda.q_rest, np.zeros(7)
    u1 = ctrl.tick(q, qd, 0.0)
    ctrl.task("hand").set_target([0.3, 0.2, 0.6])  # type: ignore[attr-defined]
    u2 = ctrl.tick(q, qd, 0.0)
    assert not np.allclose(u1, u2)
    # and the new command achieves the new target's attractor
    A, b = ctrl.build(q, qd, 0.0).task_levels[0]
    assert np.allclose(A @ ctrl.solve(q, qd, 0.0).qdd, b, atol=1e-7)


def test_disable_and_enable(panda: wbc.Robot) -> None:
    ctrl = wbc.Controller(panda)
    hand = FramePosition("panda_hand", 100.0, 20.0)
    hand.set_target([0.4, 0.0, 0.5])
    ctrl.add_task(hand, name="hand")
    ctrl.set_joint_space(None, compensate=True)
    q, qd = panda.q_rest, np.full(7, 0.2)
    with_hand = ctrl.tick(q, qd, 0.0)
    ctrl.disable("hand")
    assert ctrl.build(q, qd, 0.0).task_levels == []
    assert np.allclose(ctrl.tick(q, qd, 0.0), panda.terms(q, qd).h)  # only u1 = C + G is left
    ctrl.enable("hand")
    assert np.allclose(ctrl.tick(q, qd, 0.0), with_hand)


def test_weights_only_matter_when_a_level_conflicts(panda: wbc.Robot) -> None:
    """Two postures of the same joint in one level, targets 0 and 1: the weighted mean wins."""
    ctrl = wbc.Controller(panda, metric="I")
    joint = ["panda_joint1"]
    ctrl.add_task(Posture([0.0], kp=10.0, kd=0.0, joints=joint), weight=1.0, name="a")
    ctrl.add_task(Posture([1.0], kp=10.0, kd=0.0, joints=joint), weight=3.0, name="b")
    q = panda.q_rest.copy()
    q[0] = 0.0
    result = ctrl.solve(q, np.zeros(7), 0.0)
    assert result.status is wbc.TickStatus.LEAST_SQUARES
    # minimise 1 (qdd - 0)^2 + 3 (qdd - 10)^2 -> qdd = 7.5
    assert result.qdd[0] == pytest.approx(7.5, abs=1e-7)


def test_no_joint_space_means_u1_zero(panda: wbc.Robot) -> None:
    ctrl = wbc.Controller(panda)
    q, qd = panda.q_rest, np.zeros(7)
    assert np.allclose(ctrl.tick(q, qd, 0.0), 0.0)  # no task, u1 = 0: nothing to do


@pytest.mark.parametrize("shape", [((2, 8), (2,)), ((2, 7), (3,)), ((1, 7), ()), ((7,), (7,))])
def test_a_task_whose_rows_do_not_fit_the_robot_is_told_by_name_at_its_start(shape: tuple[tuple[int, ...],
                                                                                           tuple[int, ...]]) -> None:
    """A task of one's own whose rows are not ``A (k, nv)`` and ``b (k,)`` is refused at the first build with a
    TaskError naming it and the shapes, whatever its level (the direct tick's, the stacked levels'), and the
    controller keeps no half-started entry: removed, the stack ticks as before."""
    from wbc.tasks.base import Task, TaskRows

    class Misfit(Task):
        def __init__(self) -> None:
            super().__init__(1.0, 1.0, 2)

        def compute(self, terms: wbc.robot.Terms, t: float) -> TaskRows:
            return TaskRows(np.ones(shape[0]), np.zeros(shape[1]))

        def error(self, terms: wbc.robot.Terms, t: float) -> np.ndarray:
            return np.zeros(2)

    for level in (0, 3):
        ctrl = wbc.load_stack("panda_three_levels")
        q, qd = ctrl.robot.q_rest, np.zeros(ctrl.robot.nv)
        before = ctrl.solve(q, qd, 0.0).u
        ctrl.add_task(Misfit(), level=level, name="misfit")
        with pytest.raises(wbc.errors.TaskError, match=r"'misfit' \(Misfit\).*shape \(k, 7\)"):
            ctrl.solve(q, qd, 0.0)
        ctrl.remove_task("misfit")
        assert ctrl.solve(q, qd, 0.0).u.tobytes() == before.tobytes()
