"""The tick's two paths and its time budget (issue #9): the direct solve of a fixed base (wbc.qp.direct) equals
the cascade's general path; a stack changed between ticks is solved as a fresh controller would; a tick past
its deadline returns the fallback with status deadline, and the next tick solves normally."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_chain
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc.budget import WINDOW, Stretches, WorkClock
from wbc.cascade import Hierarchy, Level, solve_cascade
from wbc.config import shipped_stacks
from wbc.qp.backends import DaqpBackend
from wbc.qp.direct import solve_direct
from wbc.qp.problem import QPProblem, QPSolution

REFERENCE = Path(__file__).parent / "reference"
FIXED = [name for name in shipped_stacks()
         if not (robot := wbc.load_stack(name).robot).floating_base and robot.muscles is None]
"""fixed-base stacks on joint motors (a muscle robot's tick is over its muscle forces: never the direct solve)"""


def relative_gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("name", FIXED)
def test_the_direct_solve_is_the_cascade(name: str, compiled: bool) -> None:
    """Over the recorded closed loop of every fixed-base shipped stack: where the direct solve answers (compiled by
    numba, or on the numpy path), its torques equal the general path's (the cascade on the tick's hierarchy) to
    1e-10; where it declines, the bounds moved the general path's answer off the unbounded one (it never declines
    a tick it had right)."""
    ctrl = wbc.load_stack(name)
    if compiled and ctrl._direct_kernel is None:
        pytest.skip("numba is not installed")
    if not compiled:
        ctrl._direct_kernel = None
    with np.load(REFERENCE / f"{name}.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    answered_ticks = 0
    for k in range(0, t.size, 4):
        problem = ctrl.build(q[k], qd[k], float(t[k]))
        general = solve_cascade(problem.hierarchy, ctrl.cascade, ctrl.backend)
        assert general.status.value in ("solved", "least_squares")
        answered = ctrl._direct(problem)
        if answered is not None:
            answered_ticks += 1
            assert relative_gap(answered.u, general.x) <= 1e-10, (name, t[k])
            continue
        terms = problem.terms
        unbounded = solve_direct(terms.M, -problem.model_force, problem.u1, problem.task_levels,
                                 ctrl.metric.factor(terms), ctrl.metric.name, ctrl.cascade)
        assert unbounded is not None, (name, t[k])  # the shipped stacks are all of full rank
        assert relative_gap(unbounded.u, general.x) > 1e-8, (name, t[k])
    assert answered_ticks > 0


@given(seed=st.integers(0, 10**6), log_eps=st.floats(-12.0, -2.0), metric=st.sampled_from(["M^-1", "M^-2", "I"]))
@settings(max_examples=60, deadline=None)
def test_a_level_nearly_dependent_on_the_levels_above_is_left_to_the_general_path(
        seed: int, log_eps: float, metric: str) -> None:
    """Lexicographic, level 1 = level 0's first two rows tilted by ``eps``: the direct solve answers only where
    the level's projected pivot is a fair share of its own size (not of its projection, which a near-dependent
    level makes tiny: its answer then ran to 1e3-1e9 times the cascade's), and its answer is then the
    cascade's, up to the conditioning the tilt gives (1e-16 / eps^2)."""
    rng = np.random.default_rng(seed)
    robot = random_chain(seed)
    terms = robot.terms(*robot.random_state(rng))
    ctrl = wbc.Controller(robot, metric=metric, cascade="lexicographic")
    A1, eps = rng.normal(size=(3, robot.nv)), 10.0**log_eps
    levels = [(A1, rng.normal(size=3)), (A1[:2] + eps * rng.normal(size=(2, robot.nv)), rng.normal(size=2))]
    u1 = rng.normal(size=robot.nv)
    factor = ctrl.metric.factor(terms)
    direct = solve_direct(terms.M, terms.h, u1, levels, factor, metric, "lexicographic")
    Minv = np.linalg.inv(terms.M)
    hierarchy = Hierarchy([Level(A @ Minv, b + A @ Minv @ terms.h) for A, b in levels], ctrl.metric.matrix(terms),
                          u1, None, None, factor)
    general = solve_cascade(hierarchy, "lexicographic", ctrl.backend)
    if eps <= 1e-9:
        assert direct is None, eps
    if direct is not None:
        assert relative_gap(direct.u, general.x) <= max(1e-8, 1e-14 / eps**2), (eps, general.status)


def test_a_stack_changed_between_ticks_is_solved_as_a_fresh_one() -> None:
    """Disable, enable, remove and add tasks between ticks: each tick equals a fresh controller's on that stack."""
    rng = np.random.default_rng(4)
    ctrl = wbc.load_stack("panda_three_levels")
    robot = ctrl.robot
    changes = [
        lambda c: c.disable("swivel"),
        lambda c: c.enable("swivel"),
        lambda c: c.disable("point_down"),
        lambda c: c.remove_task("swivel"),
    ]
    fresh = wbc.load_stack("panda_three_levels")
    for change in changes:
        change(ctrl)
        change(fresh)
        q, qd = robot.random_state(rng, speed=0.3)
        again = wbc.load_stack(wbc.dump_stack(fresh))
        a, b = ctrl.solve(q, qd, 0.5), again.solve(q, qd, 0.5)
        assert relative_gap(a.u, b.u) <= 1e-12
        assert a.status is b.status


def test_a_contact_switched_between_ticks_is_solved_as_a_fresh_stack() -> None:
    """Talos standing: remove a sole's contact, then add it back, between ticks (the working sets of the
    previous ticks are then stale): each tick equals a fresh controller's on the changed stack."""
    ctrl = wbc.load_stack("talos_stand")
    q, qd = ctrl.robot.standing_start(), np.zeros(ctrl.robot.nv)
    for k in range(3):
        ctrl.solve(q, qd, k * 1e-3)
    left = ctrl.contacts["left_foot"]
    for change in (lambda c: c.remove_contact("left_foot"), lambda c: c.add_contact(left, name="left_foot")):
        change(ctrl)
        fresh = wbc.load_stack(wbc.dump_stack(ctrl))
        a, b = ctrl.solve(q, qd, 0.01), fresh.solve(q, qd, 0.01)
        assert a.status is b.status
        assert relative_gap(a.u, b.u) <= 1e-9


class SlowBackend(DaqpBackend):
    """DAQP that first sleeps ``delay`` seconds (a QP that takes too long)."""

    def __init__(self, delay: float) -> None:
        super().__init__()
        self.delay = delay

    def solve(self, problem: QPProblem, slot: str = "", start: np.ndarray | None = None) -> QPSolution:
        time.sleep(self.delay)
        return super().solve(problem, slot, start)


def binding_panda() -> tuple[wbc.Controller, np.ndarray, np.ndarray]:
    """The panda with a hand task so stiff that the torque limits bind at once (the backend must run)."""
    ctrl = wbc.load_stack({"robot": "panda", "stack": [[{"name": "hand", "type": "frame_position",
                                                          "frame": "panda_hand", "kp": 1e6, "kd": 2e3,
                                                          "target": [0.6, 0.3, 0.2]}]]})
    return ctrl, ctrl.robot.q_rest.copy(), np.zeros(ctrl.robot.nv)


def test_a_tick_past_its_deadline_returns_the_fallback_and_the_next_one_solves() -> None:
    ctrl, q, qd = binding_panda()
    assert ctrl.solve(q, qd, 0.0).status is wbc.TickStatus.LEAST_SQUARES  # the bounds bind: a QP runs
    slow = wbc.load_stack(wbc.dump_stack(ctrl))
    slow.backend = SlowBackend(0.05)
    slow.deadline = 0.01
    start = time.perf_counter()
    result = slow.solve(q, qd, 0.0)
    elapsed = time.perf_counter() - start
    assert result.status is wbc.TickStatus.DEADLINE and slow.deadline_misses == 1
    np.testing.assert_array_equal(result.u, slow.fallback_command(slow.robot.terms(q, qd)))
    # the bound: the budget plus the one step that was running (here the backend's 50 ms sleep), no more
    assert elapsed < 0.05 + 0.04, elapsed
    with pytest.warns(wbc.errors.FallbackWarning, match="deadline"):
        slow.tick(q, qd, 0.001)
    slow.backend, slow.deadline = DaqpBackend(), 1.0  # a budget no solve of this QP nears, on a loaded machine too
    after = slow.solve(q, qd, 0.002)
    assert after.status is wbc.TickStatus.LEAST_SQUARES
    assert relative_gap(after.u, ctrl.solve(q, qd, 0.002).u) <= 1e-9


def test_a_tick_does_not_start_a_qp_that_would_pass_its_budget() -> None:
    """The budget holds before the fact (wbc.budget): once a QP start has been seen to take 50 ms, a tick with
    a 20 ms budget stops at that checkpoint instead of calling the backend, and returns the fallback."""
    ctrl, q, qd = binding_panda()
    slow = wbc.load_stack(wbc.dump_stack(ctrl))
    backend = SlowBackend(0.05)
    calls: list[str] = []
    solve = backend.solve
    backend.solve = lambda *args: calls.append("qp") or solve(*args)  # type: ignore[method-assign]
    slow.backend, slow.deadline = backend, 1.0
    assert slow.solve(q, qd, 0.0).status is wbc.TickStatus.LEAST_SQUARES and calls  # seen: a QP start, 50 ms
    slow._active_sets.clear()  # the next tick needs its QP start again
    calls.clear()
    slow.deadline = 0.02
    result = slow.solve(q, qd, 0.0)
    assert result.status is wbc.TickStatus.DEADLINE and not calls  # stopped before the backend
    np.testing.assert_array_equal(result.u, slow.fallback_command(slow.robot.terms(q, qd)))


def test_a_budget_removed_leaves_no_time_limit_on_daqp() -> None:
    """DAQP is given the time left under a budget; once the budget is removed (``deadline = None``) its QPs run
    without a limit again, not under the last tick's."""
    ctrl, q, qd = binding_panda()
    assert isinstance(ctrl.backend, DaqpBackend)
    ctrl.deadline = 1.0
    ctrl.solve(q, qd, 0.0)
    assert ctrl.backend.time_limit is not None and 0.0 < ctrl.backend.time_limit <= 1.0
    ctrl.deadline = None
    ctrl.solve(q, qd, 0.001)
    assert ctrl.backend.time_limit is None


def test_the_clock_measures_the_ticks_under_a_budget_only() -> None:
    """A tick without a budget runs no checkpoint (on the panda's tick the clock took 7 % of the tick): its stretches
    are not measured; the first tick under a budget measures them (from the tick's start to its first checkpoint,
    and on), and its answer is the same."""
    ctrl, q, qd = binding_panda()
    free = ctrl.solve(q, qd, 0.0)
    clock = ctrl._work_clock
    assert clock.estimate("start") == 0.0 and clock.estimate("build") == 0.0
    ctrl.deadline = 1.0
    timed = ctrl.solve(q, qd, 0.0)
    assert clock.estimate("start") > 0.0 and clock.estimate("build") > 0.0
    assert timed.status is free.status and timed.u.tobytes() == free.u.tobytes()


def test_a_checkpoints_estimate_is_the_longest_of_its_last_stretches() -> None:
    clock = WorkClock()
    assert clock.estimate("step") == 0.0  # never seen: no estimate
    for stretch in [3.0, 1.0, *([2.0] * (WINDOW - 2))]:
        clock.record("step", stretch)
    assert clock.estimate("step") == 3.0
    clock.record("step", 0.5)  # the 3.0 leaves the window
    assert clock.estimate("step") == 2.0
    clock.record("step", 4.0)
    assert clock.estimate("step") == 4.0 and clock.estimate("other") == 0.0


def test_a_stopped_checkpoint_forgets_a_spike_first_else_its_oldest_stretch() -> None:
    """The work after a checkpoint that stopped a tick is not measured: the checkpoint forgets one stretch per such
    tick, a spike (more than SPIKE times the window's median) at once, else the oldest, down to no estimate."""
    stretches = Stretches()
    for stretch in [*([1.0] * (WINDOW - 1)), 10.0]:
        stretches.add(stretch)
    assert stretches.longest == 10.0
    stretches.forget()  # the spike, at once
    assert stretches.longest == 1.0 and len(stretches.seen) == WINDOW - 1
    steady = Stretches()
    for stretch in [2.0, *([1.5] * (WINDOW - 1))]:  # a longest that is no spike: the oldest goes, in turn
        steady.add(stretch)
    steady.forget()
    assert steady.longest == 1.5
    for _ in range(WINDOW):
        steady.forget()
    assert steady.longest == 0.0 and not steady.seen  # measured again at the next tick


def test_a_checkpoint_before_several_steps_lets_run_as_many_as_fit_and_shares_their_stretch(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``TickClock.steps``: before up to ``most`` stretches of one site's work in one call (the compiled active-set
    steps), as many as fit in the budget with the fallback's after them (none: the tick stops, as ``go_on``); the
    stretch to the next checkpoint is then recorded as the steps ``ran`` says, in equal parts."""
    import wbc.budget

    now = [0.0]
    monkeypatch.setattr(wbc.budget.time, "perf_counter", lambda: now[0])
    clock = WorkClock()
    clock.record("step", 2.0)
    clock.record("fallback", 1.0)
    tick = clock.tick(0.0, 10.0)
    now[0] = 1.0
    assert tick.steps("step", 8) == 4  # 1 + 4 * 2 + 1 <= 10 < 1 + 5 * 2 + 1
    assert tick.steps("step", 3) == 3  # (a stretch of 0 recorded: the step's window holds 2.0 and 0.0)
    tick.ran(3)
    now[0] = 7.0
    assert tick.steps("step", 5) == 1  # 7 + 2 + 1 <= 10
    assert list(clock.site("step").seen) == [2.0, 0.0, 2.0, 2.0, 2.0]  # the 6 s of three steps, each 2
    now[0] = 9.0
    assert tick.steps("step", 5) == 0  # 9 + 2 + 1 > 10: stop; the one step that ran recorded, the oldest forgotten
    assert list(clock.site("step").seen) == [0.0, 2.0, 2.0, 2.0, 2.0]
    endless = clock.tick(9.0, math.inf)
    assert endless.steps("step", 250) == 250


def test_one_stalled_tick_does_not_stop_the_ticks_after_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """A cascade step stalled once (60 ms, the OS taking the CPU, say) under a 20 ms budget: that tick and at most one
    after it return the fallback (status deadline); the ticks after them solve again (before, the stall's stretch
    stayed the step's estimate, and every later tick stopped at it)."""
    import wbc.cascade

    ctrl = wbc.load_stack("talos_balance")
    ctrl.deadline = 0.02
    step = wbc.cascade._Run.step
    tick = [0]

    def stalled(self: object, *args: object) -> object:
        if tick[0] == 10:
            time.sleep(0.06)
        return step(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(wbc.cascade._Run, "step", stalled)
    robot = ctrl.robot
    q, qd = robot.standing_start(), np.zeros(robot.nv)
    statuses = []
    for k in range(40):
        tick[0] = k
        result = ctrl.solve(q, qd, k * 1e-3)
        statuses.append(result.status)
        if result.status is not wbc.TickStatus.DEADLINE:
            qd = qd + 1e-3 * result.qdd
            q = pin.integrate(robot.model, q, 1e-3 * qd)
    assert statuses[10] is wbc.TickStatus.DEADLINE
    assert ctrl.deadline_misses <= 2
    assert all(status is not wbc.TickStatus.DEADLINE for status in statuses[12:])


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_a_direct_tick_past_its_deadline_is_not_sent(monkeypatch: pytest.MonkeyPatch, compiled: bool) -> None:
    """The direct path keeps the budget too (compiled by numba or not): a direct solve that ends past it returns
    the fallback."""
    import wbc.controller

    ctrl = wbc.load_stack("panda_eight_M-1")
    kernel = ctrl._direct_kernel
    if compiled and kernel is None:
        pytest.skip("numba is not installed")
    q, qd = ctrl.robot.q_rest + 0.1, np.full(7, 0.2)
    assert ctrl._direct(ctrl.build(q, qd, 0.0)) is not None  # the direct path answers this tick
    calls = []

    def slowly(solve: Callable[..., object]) -> Callable[..., object]:
        def slow(*args: object) -> object:
            calls.append(1)
            time.sleep(0.02)
            return solve(*args)

        return slow

    if compiled:
        assert kernel is not None
        ctrl._direct_kernel = slowly(kernel)  # type: ignore[assignment]
    else:
        ctrl._direct_kernel = None
        monkeypatch.setattr(wbc.controller, "solve_direct", slowly(solve_direct))
    ctrl.deadline = 0.01
    result = ctrl.solve_problem(ctrl.build(q, qd, 0.0))  # the budget starts after the build
    assert calls and result.status is wbc.TickStatus.DEADLINE and result.message == "the time budget ran out"
    np.testing.assert_array_equal(result.u, ctrl.fallback_command(ctrl.robot.terms(q, qd)))


def test_a_deadline_in_a_stack_file() -> None:
    hand = {"name": "hand", "type": "frame_position", "frame": "panda_hand", "kp": 100, "kd": 20, "target": "initial"}
    ctrl = wbc.load_stack({"robot": "panda", "deadline_us": 800, "stack": [[hand]]})
    assert ctrl.deadline == pytest.approx(8e-4)
    assert wbc.dump_stack(ctrl)["deadline_us"] == pytest.approx(800)
    with pytest.raises(wbc.StackError, match="deadline_us"):
        wbc.load_stack({"robot": "panda", "deadline_us": -1, "stack": []})


def test_a_controller_runs_blas_on_one_thread_unless_told_not_to() -> None:
    """Building a controller sets the process's BLAS to one thread (wbc.blas); blas_threads=None leaves it."""
    from wbc.blas import blas_threads, limit_blas_threads

    robot = wbc.load_robot("panda")
    limit_blas_threads(2)
    before = blas_threads()
    assert before  # numpy's and scipy's OpenBLAS are loaded
    wbc.Controller(robot, blas_threads=None)
    assert blas_threads() == before
    wbc.Controller(robot)
    assert set(blas_threads()) == {1}
    with pytest.raises(wbc.errors.ConfigurationError, match="blas_threads must be an integer >= 1"):
        wbc.Controller(robot, blas_threads=0)


def test_the_degenerate_ticks_of_example_2_under_gauss_are_proved_optimal() -> None:
    """Example 2 under gauss at t = 1.10-1.16 s (its recorded states, in order): the active-set steps of
    degenerate ticks cycled through their whole step limit and returned an unproved point (ticks 1133, 1141,
    1145, 1146, 1149, 60 ms each); a row released since the last move is not released again before the next
    one, and every tick is proved."""
    ctrl = wbc.load_stack("talos_balance", {"cascade": "gauss"})
    with np.load(REFERENCE / "talos_balance.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    for k in range(1100, 1160):
        result = ctrl.solve(q[k], qd[k], float(t[k]))
        assert result.status is wbc.TickStatus.LEAST_SQUARES, (k, result.message)
        assert "did not prove" not in result.message, (k, result.message)


def test_a_wrench_that_overflows_the_model_is_rejected_not_solved() -> None:
    """f_ext finite but so large that J^T f overflows: StateOverflow (an InvalidState), never a 'solved' inf."""
    ctrl = wbc.load_stack("panda_eight_M-1", {"limits": {"torque": False, "joints": False}})
    q, qd = ctrl.robot.q_rest, np.zeros(7)
    with pytest.raises(wbc.errors.StateOverflow, match="f_ext"):
        ctrl.solve(q, qd, 0.0, f_ext={"panda_hand": [1.7e308] * 6})
    assert np.isfinite(ctrl.solve(q, qd, 0.0, f_ext={"panda_hand": [1.0] * 6}).u).all()


COM_AND_MOMENTUM = {"robot": "panda", "stack": [[{"name": "c", "type": "com", "kp": 10, "kd": 6, "target": "initial"}],
                                                  [{"name": "m", "type": "angular_momentum", "kd": 5}]]}
"""tasks whose rows are the CoM Jacobian and the centroidal matrix, all their rows (not copied by a selection)"""


def test_a_problem_built_before_another_build_is_still_its_own() -> None:
    """build(s1), build(s2), solve_problem(first): the first state's answer (the tick keeps its own M, h, q, qd, and
    its own task rows: the CoM Jacobian and the centroidal matrix are copied, not views of pinocchio's data)."""
    for name in ("panda_eight_M-1", "panda_eight_I", COM_AND_MOMENTUM):
        ctrl, fresh = wbc.load_stack(name), wbc.load_stack(name)
        q, qd = ctrl.robot.q_rest, np.zeros(7)
        first = ctrl.build(q + 0.1, qd + 0.2, 0.3)
        ctrl.build(q - 0.2, qd - 0.3, 0.4)
        np.testing.assert_array_equal(ctrl.solve_problem(first).u, fresh.solve(q + 0.1, qd + 0.2, 0.3).u)


def test_the_stack_plan_follows_every_change_of_an_entry() -> None:
    """The enabled entries by level (wbc.stack_plan) are planned again after any change: a weight set, an entry's
    level, weight or switch set directly, a task removed and added back elsewhere; each tick then equals a fresh
    controller's on the changed stack."""
    rng = np.random.default_rng(6)
    ctrl = wbc.load_stack("panda_three_levels")
    robot = ctrl.robot

    def entry(c: wbc.Controller, name: str) -> wbc.StackEntry:
        return next(e for e in c.entries if e.name == name)

    def move(c: wbc.Controller) -> None:
        c.add_task(c.remove_task("swivel"), level=0, weight=3.0, name="swivel")

    changes: list[Callable[[wbc.Controller], None]] = [
        lambda c: c.set_weight("swivel", 4.0),
        lambda c: setattr(entry(c, "point_down"), "level", 0),
        lambda c: setattr(entry(c, "point_down"), "weight", 0.25),
        lambda c: setattr(entry(c, "point_down"), "enabled", False),
        move,
    ]
    for change in changes:
        q, qd = robot.random_state(rng, speed=0.3)
        ctrl.solve(q, qd, 0.2)
        before = ctrl.stack_plan()
        change(ctrl)
        assert ctrl.stack_plan() is not before
        fresh = wbc.load_stack(wbc.dump_stack(ctrl))
        a, b = ctrl.solve(q, qd, 0.5), fresh.solve(q, qd, 0.5)
        assert a.status is b.status
        np.testing.assert_array_equal(a.u, b.u)
    assert ctrl.stack_plan() is ctrl.stack_plan()  # (no change: the same plan)


PLANNED = [name for name in shipped_stacks() if wbc.load_stack(name).stack_plan().motion_only]
"""the shipped stacks of motion tasks only: their build reads the tasks' rows straight from the plan"""


@pytest.mark.parametrize("name", PLANNED)
def test_a_planned_build_is_the_levels_rows_bit_for_bit(name: str) -> None:
    """A stack of motion tasks only is built from its plan (each task's rows, no level collecting them): over 30
    closed-loop ticks its levels, torques and statuses equal, as bytes, those of the same stack built through
    every task's ``contribute`` (the path of stacks with force tasks or presses); every other entry weighs 0.3."""
    planned, collected = wbc.load_stack(name), wbc.load_stack(name)
    for ctrl in (planned, collected):
        for i, entry in enumerate(ctrl.entries):
            ctrl.set_weight(entry.name, 1.0 if i % 2 == 0 else 0.3)
    collected.stack_plan().motion_only = False
    robot = planned.robot
    q = robot.standing_start() if robot.floating_base else robot.q_rest.copy()
    qd = np.zeros(robot.nv)
    for k in range(30):
        a, b = planned.build(q, qd, 0.01 * k), collected.build(q, qd, 0.01 * k)
        assert len(a.task_levels) == len(b.task_levels) > 0
        for (A1, b1), (A2, b2) in zip(a.task_levels, b.task_levels, strict=True):
            assert A1.tobytes() == A2.tobytes() and b1.tobytes() == b2.tobytes()
        first, second = planned.solve_problem(a), collected.solve_problem(b)
        assert first.status is second.status and first.u.tobytes() == second.u.tobytes()
        if np.all(np.isfinite(first.qdd)):  # (a fallback's qdd on a floating base is not known)
            qd = qd + 0.01 * first.qdd
        q = pin.integrate(robot.model, q, 0.01 * qd)
    assert len(PLANNED) >= 10
