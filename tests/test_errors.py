"""Bad input gets a clear wbc.errors exception naming what is wrong and what would be valid;
a singular or infeasible tick never yields NaN."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import build_stack, end_effector, shipped_robot
from hypothesis import given
from hypothesis import strategies as st

import wbc
from wbc import errors
from wbc.qp.backends import Backend, make_backend
from wbc.qp.problem import QPProblem, QPSolution
from wbc.tasks import FramePose, FramePosition, Posture, RestPosture


@pytest.fixture
def panda() -> wbc.Robot:
    return shipped_robot("panda")


def hand_controller(robot: wbc.Robot, **kwargs: object) -> wbc.Controller:
    ctrl = wbc.Controller(robot, **kwargs)  # type: ignore[arg-type]
    task = FramePosition("panda_hand", kp=100.0, kd=20.0)
    task.set_target([0.4, 0.0, 0.5])
    ctrl.add_task(task)
    return ctrl


@pytest.mark.parametrize("q, qd, what", [
    (np.zeros(6), np.zeros(7), r"q must have shape \(7,\)"),
    (np.zeros(7), np.zeros((7, 1)), r"qd must have shape \(7,\)"),
    (np.array([np.nan] + [0.0] * 6), np.zeros(7), r"q must be finite; entries \[0\]"),
    (np.zeros(7), np.array([0.0] * 6 + [np.inf]), r"qd must be finite; entries \[6\]"),
])
def test_bad_state_is_rejected(panda: wbc.Robot, q: np.ndarray, qd: np.ndarray, what: str) -> None:
    ctrl = hand_controller(panda)
    with pytest.raises(errors.InvalidState, match=what):
        ctrl.tick(q, qd, 0.0)


@given(values=st.lists(st.sampled_from([0.0, -1.5, 1e300, -1e300, 1.7e308, np.inf, -np.inf, np.nan]), min_size=0,
                        max_size=40))
def test_a_state_vector_is_finite_exactly_when_numpy_says_so(values: list[float]) -> None:
    """The state checks' fast finite test (the sum of the entries' squares by BLAS, then numpy's test where that sum
    is not finite) agrees with ``np.isfinite`` on every mix of NaN, infinities and entries whose squares overflow."""
    from wbc.robot import _all_finite

    vector = np.array(values, dtype=float)
    assert _all_finite(vector) == bool(np.isfinite(vector).all())


def test_non_finite_time_is_rejected(panda: wbc.Robot) -> None:
    with pytest.raises(errors.ConfigurationError, match="t must be finite"):
        hand_controller(panda).tick(panda.q_rest, np.zeros(7), float("nan"))


def test_unknown_frame_lists_the_frames(panda: wbc.Robot) -> None:
    ctrl = wbc.Controller(panda)
    with pytest.raises(errors.FrameNotFound) as info:
        ctrl.add_task(FramePosition("panda_hnd", kp=1.0, kd=1.0))
    assert "panda_hand" in str(info.value) and "panda_link7" in str(info.value)
    assert isinstance(info.value, KeyError)


def test_unknown_joint_lists_the_joints(panda: wbc.Robot) -> None:
    with pytest.raises(errors.JointNotFound, match="panda_joint4"):
        wbc.Controller(panda).add_task(Posture([0.0], kp=1.0, kd=1.0, joints=["elbow"]))


@pytest.mark.parametrize("kwargs, valid", [
    ({"metric": "M^-3"}, "'M^-2', 'M\\^-1', 'I', 'torque'"),
    ({"solver": "cplex"}, "'oracle', 'daqp', 'proxsuite', 'osqp', 'qpsolvers:<backend>'"),
    ({"cascade": "strict"}, "'gauss', 'lexicographic'"),
])
def test_unknown_names_list_the_valid_ones(panda: wbc.Robot, kwargs: dict[str, str], valid: str) -> None:
    with pytest.raises(errors.UnknownChoiceError) as info:
        wbc.Controller(panda, **kwargs)  # type: ignore[arg-type]
    for name in valid.replace("\\", "").split(", "):
        assert name in str(info.value)


@pytest.mark.parametrize("matrix, what", [
    (np.diag([1.0] * 6 + [-1.0]), "positive definite"),
    (np.eye(7) + np.triu(np.ones((7, 7)), 1), "symmetric"),
    (np.eye(6), r"shape \(7, 7\)"),
    (np.full((7, 7), np.nan), "finite"),
])
def test_bad_custom_metric(panda: wbc.Robot, matrix: np.ndarray, what: str) -> None:
    with pytest.raises(errors.MetricError, match=what):
        wbc.Controller(panda, metric=matrix)


def test_bad_callable_metric_is_caught_at_the_tick(panda: wbc.Robot) -> None:
    ctrl = hand_controller(panda, metric=lambda terms: -terms.M)
    with pytest.raises(errors.MetricError, match="positive definite"):
        ctrl.tick(panda.q_rest, np.zeros(7), 0.0)


def test_callable_metric_equals_the_named_one(panda: wbc.Robot) -> None:
    rng = np.random.default_rng(0)
    named = hand_controller(panda, metric="M^-1")
    custom = hand_controller(panda, metric=lambda terms: terms.Minv.copy())
    for _ in range(5):
        q, qd = panda.random_state(rng)
        assert np.allclose(named.tick(q, qd, 0.0), custom.tick(q, qd, 0.0), rtol=1e-9, atol=1e-9)


def test_missing_backend_says_how_to_install() -> None:
    with pytest.raises(errors.BackendNotInstalled, match="pip install"):
        make_backend("qpsolvers:not_a_solver")


@pytest.mark.parametrize("kwargs, what", [
    ({"level": -1}, "level must be an integer >= 0"),
    ({"level": 1.5}, "level must be an integer >= 0"),
    ({"weight": 0.0}, "weight must be a finite number > 0"),
    ({"weight": float("nan")}, "weight must be a finite number > 0"),
])
def test_bad_stack_entry(panda: wbc.Robot, kwargs: dict[str, float], what: str) -> None:
    with pytest.raises(errors.ConfigurationError, match=what):
        wbc.Controller(panda).add_task(FramePosition("panda_hand", 1.0, 1.0), **kwargs)  # type: ignore[arg-type]


def test_bad_gains_and_targets() -> None:
    with pytest.raises(errors.ConfigurationError, match="gain kp must be finite and >= 0"):
        FramePosition("panda_hand", kp=-1.0, kd=1.0)
    with pytest.raises(errors.ConfigurationError, match=r"gain kd must be a scalar or have shape \(3,\)"):
        FramePosition("panda_hand", kp=1.0, kd=[1.0, 2.0])
    with pytest.raises(errors.ShapeError, match="3 components"):
        FramePosition("panda_hand", kp=1.0, kd=1.0).set_target([0.0, 1.0])
    with pytest.raises(errors.ShapeError, match="orthonormal"):
        FramePose("panda_hand", kp=1.0, kd=1.0).set_target(2 * np.eye(4))


def test_task_without_target(panda: wbc.Robot) -> None:
    ctrl = wbc.Controller(panda)
    ctrl.add_task(FramePosition("panda_hand", kp=1.0, kd=1.0))
    with pytest.raises(errors.TaskError, match="no target; call set_target"):
        ctrl.tick(panda.q_rest, np.zeros(7), 0.0)


def test_duplicate_and_unknown_task_names(panda: wbc.Robot) -> None:
    ctrl = hand_controller(panda)
    with pytest.raises(errors.ConfigurationError, match="already in the stack"):
        ctrl.add_task(FramePosition("panda_hand", 1.0, 1.0), name="frame_position:panda_hand")
    with pytest.raises(errors.TaskError, match=r"no task named 'elbow'.*frame_position:panda_hand"):
        ctrl.task("elbow")


def test_contacts_need_a_floating_base(panda: wbc.Robot) -> None:
    from wbc.contacts import PointContact

    with pytest.raises(errors.ConfigurationError, match="contacts are for floating-base robots"):
        wbc.Controller(panda).add_contact(PointContact("panda_hand"))


def test_singular_level_gives_a_finite_least_squares_command(panda: wbc.Robot) -> None:
    """Position and pose of the same frame in one level: the stacked rows are rank deficient;
    at q = 0 the panda is also at a kinematic singularity."""
    ctrl = wbc.Controller(panda, metric="M^-1")
    pos, pose = FramePosition("panda_hand", 100.0, 20.0), FramePose("panda_hand", 100.0, 20.0)
    pos.set_target([0.5, 0.1, 0.4])
    pose.set_target((np.array([0.3, 0.0, 0.6]), np.eye(3)))
    ctrl.add_task(pos, level=0)
    ctrl.add_task(pose, level=0, weight=2.0)
    ctrl.set_joint_space(RestPosture(panda.q_rest, 10.0, 6.0))
    for q in (np.zeros(7), panda.q_rest):
        result = ctrl.solve(q, np.zeros(7), 0.0)
        assert result.status is wbc.TickStatus.LEAST_SQUARES
        assert np.all(np.isfinite(result.u))
        # the level's residual is the least-squares optimum: no u does better
        A, b = ctrl.build(q, np.zeros(7), 0.0).task_levels[0]
        best = np.linalg.lstsq(A, b, rcond=None)[0]
        assert result.residuals[0] <= np.linalg.norm(A @ best - b) * (1 + 1e-6) + 1e-9


class FailingBackend(Backend):
    name = "failing"

    def solve(self, problem: QPProblem, slot: str = "") -> QPSolution:
        return QPSolution(np.full(problem.n, np.nan), False, "made to fail", 0)


def test_failed_solve_returns_the_documented_fallback(panda: wbc.Robot) -> None:
    ctrl = build_stack(panda, 2, np.random.default_rng(0), torque_limits=True)
    ctrl.backend = FailingBackend()
    q, qd = panda.q_rest, np.full(7, 0.5)
    result = ctrl.solve(q, qd, 0.0)
    assert result.status is wbc.TickStatus.FALLBACK and "made to fail" in result.message
    terms = panda.terms(q, qd)
    expected = np.clip(terms.g - 10.0 * terms.M @ qd, -panda.effort_limit, panda.effort_limit)
    assert np.allclose(result.u, expected)
    with pytest.warns(errors.FallbackWarning, match="fell back"):
        u = ctrl.tick(q, qd, 0.0)
    assert np.all(np.isfinite(u))


def test_infeasible_top_level_under_limits_is_least_squares_not_nan(panda: wbc.Robot) -> None:
    ctrl = wbc.Controller(panda, torque_limits=True)
    task = FramePosition(end_effector(panda), kp=1e5, kd=1e3)
    task.set_target([2.0, 2.0, 2.0])
    ctrl.add_task(task)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = ctrl.solve(panda.q_rest, np.zeros(7), 0.0)
    assert result.status is wbc.TickStatus.LEAST_SQUARES
    assert np.all(np.isfinite(result.u)) and np.all(np.abs(result.u) <= panda.effort_limit * (1 + 1e-9))


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), "fast", None])
def test_a_number_that_must_be_positive_is_checked_with_its_name(value: object) -> None:
    """wbc.errors.check_number, behind contact, trajectory and experiment parameters."""
    with pytest.raises(errors.ConfigurationError, match=r"frequency must be a finite number > 0, got"):
        wbc.trajectories.Sinusoid(np.zeros(3), np.ones(3), value)  # type: ignore[arg-type]
    if value != 0.0:
        with pytest.raises(errors.ConfigurationError, match=r"fade_in \(seconds\) must be a finite number >= 0"):
            wbc.trajectories.Sinusoid(np.zeros(3), np.ones(3), 1.0, fade_in=value)  # type: ignore[arg-type]
    assert wbc.errors.check_number("f_min", 0.0, allow_zero=True) == 0.0
