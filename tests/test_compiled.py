"""The direct tick compiled by numba (wbc.qp.compiled) is the numpy path's: the same answers to round-off, declined
where the numpy path declines, on random chains and the shipped arms, every metric and cascade, with the limits on;
and the same closed loop. Its joint limits' bounds, its minimum-norm solve (every exact solve's, a floating
base's included) and the proof's multipliers are numpy's bit for bit, and so is the proof's decision at a stage.
WBC_NUMBA=0 turns them all off."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import SHIPPED, build_stack, end_effector, random_chain, shipped_robot
from hypothesis import given, settings
from hypothesis import strategies as st
from service_util import serve

import wbc
from wbc import joint_limits
from wbc.joint_limits import JointLimits
from wbc.qp import active_set, kernels, nullspace
from wbc.qp.direct import DIRECT_RCOND, M_INVERSE, compiled_tick, solve_direct
from wbc.qp.kernels import NONE, compiled_module, floating_kernels
from wbc.service.log import read_log
from wbc.tasks import FrameOrientation, FramePosition, Posture, RestPosture

pytest.importorskip("numba")

METRICS = ["M^-1", "M^-2", "I", "torque", "matrix", "callable"]


def metric_of(name: str, robot: wbc.Robot, rng: np.random.Generator) -> object:
    if name == "matrix":
        root = rng.normal(size=(robot.nu, robot.nu))
        return root @ root.T + robot.nu * np.eye(robot.nu)
    if name == "callable":
        return lambda terms: np.diag(1.0 / np.diag(terms.M))
    return name


def forget_the_kernels() -> None:
    """Drop the looked-up kernels' modules (the direct tick's and the joint limits' read them), so that the next
    look-up reads ``WBC_NUMBA`` and imports anew."""
    kernels.forget()


def numpy_twin(ctrl: wbc.Controller) -> wbc.Controller:
    """The same controller on the numpy path."""
    ctrl._direct_kernel = None
    return ctrl


def gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b), initial=0.0) / max(1.0, float(np.max(np.abs(b), initial=0.0))))


def test_the_controllers_of_a_fixed_base_have_it_and_a_floating_base_does_not() -> None:
    assert compiled_tick() is not None
    assert wbc.Controller(shipped_robot("panda"))._direct_kernel is not None
    assert wbc.load_stack("talos_stand")._direct_kernel is None


def test_wbc_numba_0_turns_it_off(monkeypatch: pytest.MonkeyPatch) -> None:
    forget_the_kernels()
    monkeypatch.setenv("WBC_NUMBA", "0")
    try:
        assert compiled_tick() is None
        assert wbc.Controller(shipped_robot("panda"))._direct_kernel is None
    finally:
        monkeypatch.delenv("WBC_NUMBA")
        forget_the_kernels()
    assert compiled_tick() is not None


def test_numpys_own_blas_is_found_where_numpy_is_a_wheel() -> None:
    """numpy's wheels bundle scipy-openblas (64-bit integers): there the kernel must find it, or it never runs."""
    blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]  # type: ignore[func-returns-value]
    if blas.get("name") != "scipy-openblas" or "USE64BITINT" not in blas.get("openblas configuration", ""):
        pytest.skip(f"numpy is built on {blas.get('name')}: the numpy path runs")
    from wbc.qp import numpy_blas  # (raises where it is not found)

    assert numpy_blas.library() is not None
    assert kernels.floating_kernels() is not None


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("terminal", [True, False])
@pytest.mark.parametrize("cached", [True, False])
def test_a_first_compile_says_so_on_a_terminal(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, terminal: bool,
                                               cached: bool) -> None:
    """The one line before numba's first compile of a module's kernels: on a terminal, where its cache has none of
    them; never on a pipe or a file (a test's, a log's)."""
    module = compiled_module()
    if cached:
        (tmp_path / "qp_x").mkdir()
        (tmp_path / "qp_x" / "compiled._cholesky-121.py311.nbi").write_bytes(b"")
    err = _Terminal() if terminal else io.StringIO()
    monkeypatch.setattr(module, "_CACHE", str(tmp_path))
    monkeypatch.setattr(sys, "stderr", err)
    module.announce_compile("compiled", "the kernels")
    said = err.getvalue()
    assert (said != "") is (terminal and not cached)
    if said:
        assert said.count("\n") == 1 and "numba compiles the kernels once" in said and str(tmp_path) in said


def test_the_numpy_bounds_of_a_joint_without_a_velocity_limit_do_not_warn() -> None:
    """A random chain's joints have no velocity limit (the largest float): ``(v_max - v) / dt`` is inf, as meant,
    and the numpy path says nothing of it (as the kernel does not); the bounds stay what the kernel gives."""
    robot = random_chain(3)
    limits = JointLimits.of(robot)
    assert limits is not None and float(limits._mirrored[0].max()) == np.finfo(float).max
    q, qd = robot.q_rest.copy(), np.full(robot.nv, 0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = limits.numpy_bounds(q, qd, 1e-3)
    for a, b in zip(got, limits.bounds(q, qd, 1e-3), strict=True):
        assert a.tobytes() == b.tobytes()


def test_wbc_numba_0_leaves_the_joint_limits_bounds_to_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    limits = JointLimits.of(shipped_robot("panda"))
    assert limits is not None and joint_limits._compiled_bounds() is not None
    forget_the_kernels()
    monkeypatch.setenv("WBC_NUMBA", "0")
    try:
        assert joint_limits._compiled_bounds() is None
        q, qd = shipped_robot("panda").q_rest, np.zeros(7)
        for got, want in zip(limits.bounds(q, qd, 1e-3), limits.numpy_bounds(q, qd, 1e-3), strict=True):
            assert np.array_equal(got, want)
    finally:
        monkeypatch.delenv("WBC_NUMBA")
        forget_the_kernels()
    assert joint_limits._compiled_bounds() is not None


@given(seed=st.integers(0, 10**6), robot_name=st.sampled_from(["panda", "talos", "g1", "chain"]),
       dt=st.sampled_from([1e-3, 2e-3, 1e-2]), speed=st.sampled_from([0.0, 0.1, 2.0, 50.0]))
@settings(max_examples=200, deadline=None)
def test_the_compiled_joint_limits_bounds_are_numpys_bit_for_bit(seed: int, robot_name: str, dt: float,
                                                                   speed: float) -> None:
    """The kernel runs the numpy path's operations in its order: the same floats, zeros' signs included (a floating
    base's ticks are then the same on either path), on states inside, at and past the ranges, at rest, slow and
    past the velocity limits (both sides crossed: their midpoint)."""
    rng = np.random.default_rng(seed)
    robot = random_chain(seed) if robot_name == "chain" else shipped_robot(robot_name)
    limits = JointLimits.of(robot)
    assert limits is not None
    q = robot.standing_start() if robot.floating_base else robot.q_rest.copy()
    span = limits.q_max - limits.q_min
    where = rng.uniform(-0.1, 1.1, size=span.size)  # in the range or past it; some at its ends
    ends = rng.integers(0, 3, size=span.size)
    where[ends == 1], where[ends == 2] = 0.0, 1.0
    q[limits.q] = limits.q_min + where * span
    qd = rng.normal(scale=speed, size=robot.nv)
    got, want = limits.bounds(q, qd, dt), limits.numpy_bounds(q, qd, dt)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))


@given(k=st.integers(2, 40), d=st.integers(2, 60), seed=st.integers(0, 10**6), dependent=st.integers(0, 3),
       scale=st.sampled_from(["rows", "zero", "past every row", "a thousandth"]), fortran=st.booleans(),
       strided=st.booleans(), null=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_min_norm_and_null_space_are_numpys_bit_for_bit(k: int, d: int, seed: int, dependent: int,
                                                                     scale: str, fortran: bool, strided: bool,
                                                                     null: bool) -> None:
    """The exact solve's workhorse (every level, held set and hard equality of a floating-base tick): the kernel
    makes scipy's LAPACK calls with its workspaces on the same arrays, so the same answer, rank and null space to
    the bit and in the same (Fortran) order, for rows tall and wide, of full rank, with dependent and zero rows
    (the least-squares branch), a scale that leaves no row and one that leaves some, any layout of ``A`` and
    ``b``. A floating-base tick is then the same on either path (its replay below)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, d)) * 10.0 ** rng.uniform(-3, 3, size=(k, 1))
    for i in range(min(dependent, k - 1)):  # a multiple of another row, or a zero row
        A[k - 1 - i] = rng.normal() * A[i] if i % 2 == 0 else 0.0
    b = rng.normal(size=k)
    if fortran:
        A = np.asfortranarray(A)
    if strided:
        A, b = np.repeat(A, 2, axis=1)[:, ::2], np.repeat(b, 2)[::2]
    rows = nullspace.row_scale(A)
    s = {"rows": rows, "zero": 0.0, "past every row": 1e12 * rows, "a thousandth": 1e7 * rows}[scale]
    want = nullspace.numpy_min_norm(A, b, s, null)
    got = compiled_module().min_norm(A, b, s, null)
    assert got[1] == want[1]
    assert got[0].tobytes() == want[0].tobytes()
    if null:
        assert got[2] is not None and want[2] is not None and got[2].flags.f_contiguous
        assert got[2].shape == want[2].shape and got[2].tobytes(order="F") == want[2].tobytes(order="F")
    else:
        assert got[2] is None and want[2] is None
    basis, reference = compiled_module().null_space(A, s), nullspace.numpy_null_space(A, s)  # (without the solve)
    assert basis.flags.f_contiguous and basis.shape == reference.shape
    assert basis.tobytes(order="F") == reference.tobytes(order="F")


@given(h=st.integers(2, 20), extra=st.integers(0, 30), seed=st.integers(0, 10**6), dependent=st.booleans(),
       fortran=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_multipliers_are_numpys_bit_for_bit(h: int, extra: int, seed: int, dependent: bool,
                                                        fortran: bool) -> None:
    """The held rows' multipliers in the proof of optimality: where every pivot is clear, the kernel's
    ``P R^-1 Q^T b`` is the numpy path's bit for bit; where one is not (a dependent row), both decline and leave it
    to min_norm."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(h + extra, h)) * rng.uniform(0.1, 10.0, h)
    if dependent:
        A[:, -1] = A[:, 0]
    if fortran:
        A = np.asfortranarray(A)
    b = rng.normal(size=h + extra)
    scale = nullspace.row_scale(A.T)
    threshold = active_set.CLEAR_RANK * scale
    got = compiled_module().clear_multipliers(A, b, threshold)
    want = active_set.numpy_clear_multipliers(A, b, threshold)
    assert (got is None) is dependent and (want is None) is dependent
    if want is None:
        want = nullspace.numpy_min_norm(A, b, scale, null=False)[0]
    else:
        assert got is not None and got.tobytes() == want.tobytes()
    assert active_set._multipliers(A, b, scale).tobytes() == want.tobytes()


@given(h=st.integers(2, 20), extra=st.integers(0, 30), seed=st.integers(0, 10**6), dependent=st.booleans(),
       holding=st.floats(0.0, 1.0), settled=st.floats(0.0, 1.0))
@settings(max_examples=300, deadline=None)
def test_the_compiled_pulling_row_is_numpys(h: int, extra: int, seed: int, dependent: bool, holding: float,
                                            settled: float) -> None:
    """The proof's decision at a stage: which held row's multiplier pulls it off its bound, if any. The kernel's
    row is the numpy path's (its multipliers bit for bit, then the same products and comparisons), with rows that
    pull and rows held by their multipliers (a share ``holding`` of them), settled rows, and, with a dependent
    row, the kernel's decline to the numpy path's min_norm."""
    rng = np.random.default_rng(seed)
    A = np.asfortranarray(rng.normal(size=(h + extra, h)) * rng.uniform(0.1, 10.0, h))  # (a transposed view's order)
    if dependent:
        A[:, -1] = A[:, 0]
    b = rng.normal(size=h + extra)
    parts = nullspace.row_norms(A.T)
    scale = float(parts.max())
    mu = active_set.numpy_clear_multipliers(A, b, active_set.CLEAR_RANK * scale)
    if mu is None:
        mu = nullspace.numpy_min_norm(A, b, scale, null=False)[0]
    held = rng.uniform(size=h) < holding  # each side chosen so that its multiplier keeps the row on its bound
    sides = np.where(held, np.where(mu > 0, 1.0, -1.0), rng.choice([-1.0, 1.0], h))
    quiet = rng.uniform(size=h) < settled
    g_norm = float(rng.uniform(0.0, 10.0))
    want = active_set.numpy_pulled_row(mu, parts, sides, quiet, g_norm)
    got = compiled_module().pulled_row(A, b, parts, sides, quiet, g_norm, active_set.CLEAR_RANK * scale,
                                       active_set.DUAL_TOLERANCE)
    assert (got == compiled_module().UNCLEAR) is dependent
    if not dependent:
        assert got == want
    assert active_set._pulled_row(A, b, sides, quiet, g_norm) == want
    if holding == 1.0 or settled == 1.0:
        assert want == -1  # every row held by its multiplier, or settled: none pulls


@given(k=st.integers(1, 40), seed=st.integers(0, 10**6), size=st.sampled_from([0.0, 1e-300, 1e-3, 1.0, 1e6]),
       side=st.sampled_from([-1.0, 1.0]), settled=st.booleans(), g_norm=st.floats(0.0, 10.0),
       nan=st.booleans())
@settings(max_examples=300, deadline=None)
def test_one_held_rows_pull_is_the_numpy_paths(k: int, seed: int, size: float, side: float, settled: bool,
                                               g_norm: float, nan: bool) -> None:
    """The proof's decision where one row is held (most often so): in floats, the numpy path's decision on its
    one multiplier, with a row of no size (no multiplier), settled, and a NaN stationarity."""
    rng = np.random.default_rng(seed)
    A, b = rng.normal(size=(k, 1)) * size, rng.normal(size=k) * rng.uniform(0.0, 10.0)
    if nan:
        b[0] = np.nan
    parts = nullspace.row_norms(A.T)
    mu = nullspace.min_norm(A, b, float(parts.max()), null=False)[0]
    quiet = np.array([settled])
    want = active_set.numpy_pulled_row(mu, parts, np.array([side]), quiet, g_norm)
    assert active_set._pulled_row(A, b, np.array([side]), quiet, g_norm) == want
    if nan and size > 0.0:
        assert want == -1


def test_a_tick_reaches_the_compiled_min_norm_and_wbc_numba_0_the_numpy_one(monkeypatch: pytest.MonkeyPatch
                                                                             ) -> None:
    """A floating-base tick's exact solves run the kernel (``min_norm``, or a cascade step's own kernel that solves
    the level in one call with the rest); with ``WBC_NUMBA=0`` they do not, and the tick's torques are the same bit
    for bit."""
    ctrl = wbc.load_stack("talos_stand")
    start = (ctrl.robot.standing_start(), np.zeros(ctrl.robot.nv), 0.0)
    compiled_u = ctrl.solve(*start).u
    calls: list[int] = []
    for module, name in ((compiled_module(), "min_norm"), (floating_kernels(), "free_step"),
                         (floating_kernels(), "held_step")):
        kernel = getattr(module, name)
        monkeypatch.setattr(module, name, lambda *args, kernel=kernel: calls.append(1) or kernel(*args))
    assert np.array_equal(wbc.load_stack("talos_stand").solve(*start).u, compiled_u)
    assert calls
    forget_the_kernels()
    monkeypatch.setenv("WBC_NUMBA", "0")
    try:
        assert compiled_module() is None
        made = len(calls)
        numpy_u = wbc.load_stack("talos_stand").solve(*start).u
        assert len(calls) == made and np.array_equal(numpy_u, compiled_u)
    finally:
        monkeypatch.delenv("WBC_NUMBA")
        forget_the_kernels()
    assert compiled_module() is not None


def near_stack(robot: wbc.Robot, levels: int, q: np.ndarray, rng: np.random.Generator,
               **controller_args: object) -> wbc.Controller:
    """Targets a few mm and mrad from the state's own (moderate gains): ticks the limits leave alone. Level 0 the
    hand position; with 2 levels, a posture of one joint below it; with 3, the hand's orientation between (3, 4
    or 7 rows: strict levels that fit a 7-DOF arm)."""
    ctrl = wbc.Controller(robot, **controller_args)  # type: ignore[arg-type]
    frame = end_effector(robot)
    robot.terms(q, np.zeros(robot.nv))
    placement = robot.data.oMf[robot.frame_id(frame)]
    hand = FramePosition(frame, kp=rng.uniform(20, 100), kd=rng.uniform(5, 20))
    hand.set_target(placement.translation + rng.normal(scale=0.005, size=3))
    ctrl.add_task(hand, level=0)
    if levels == 3:
        turn = FrameOrientation(frame, kp=rng.uniform(20, 100), kd=rng.uniform(5, 20))
        turn.set_target(pin.exp3(rng.normal(scale=0.005, size=3)) @ placement.rotation)
        ctrl.add_task(turn, level=1)
    if levels >= 2:
        joint = robot.model.names[int(rng.integers(1, robot.model.njoints))]
        index = robot.model.joints[robot.model.getJointId(joint)].idx_q
        ctrl.add_task(Posture([q[index] + 0.002], kp=10, kd=6, joints=[joint]), level=levels - 1)
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl


def both_paths(make: Callable[[], wbc.Controller], q: np.ndarray, qd: np.ndarray) -> bool:
    """The compiled and the numpy direct tick of two controllers ``make`` builds, on one state: both decline, or
    both answer the same ``u``, ``qdd`` and residuals to 1e-10 of their size. Whether they answered."""
    compiled, plain = make(), numpy_twin(make())
    fast, slow = compiled._direct(compiled.build(q, qd, 0.1)), plain._direct(problem := plain.build(q, qd, 0.1))
    assert (fast is None) == (slow is None), (fast, slow)
    if fast is None or slow is None:
        return False
    assert gap(fast.u, slow.u) <= 1e-10
    assert gap(fast.qdd, slow.qdd) <= 1e-10
    residuals = [float(np.linalg.norm(A @ slow.qdd - b)) for A, b in problem.task_levels]
    assert fast.residuals is not None
    assert gap(fast.residuals, np.array(residuals)) <= 1e-10
    return True


@given(seed=st.integers(0, 10**6), robot_name=st.sampled_from([*SHIPPED, "chain"]), metric=st.sampled_from(METRICS),
       cascade=st.sampled_from(["gauss", "lexicographic"]), levels=st.sampled_from([1, 2, 3]),
       speed=st.sampled_from([0.1, 1.0, 5.0]), limits=st.booleans())
@settings(max_examples=200, deadline=None)
def test_the_compiled_tick_is_the_numpy_path_far_from_the_targets(
        seed: int, robot_name: str, metric: str, cascade: str, levels: int, speed: float, limits: bool) -> None:
    """A random state and stack (tests/conftest.py's: targets far away, a posture of every joint), with or without
    torque and joint limits: the compiled tick answers exactly where the numpy path does (a callable metric never;
    with the limits, fast states leave the joint limits' bounds and far targets the torque limits; a lexicographic
    stack of more rows than joints never), with the same answer."""
    rng = np.random.default_rng(seed)
    robot = random_chain(seed) if robot_name == "chain" else shipped_robot(robot_name)
    args = {"metric": metric_of(metric, robot, rng), "cascade": cascade, "torque_limits": limits,
            "joint_limits": limits}
    q, qd = robot.random_state(rng, speed)
    both_paths(lambda: build_stack(robot, levels, np.random.default_rng(seed), **args), q, qd)


def near_case(seed: int, robot_name: str, metric: str, cascade: str, levels: int) -> bool:
    """:func:`both_paths` on a slow random state near its targets, torque and joint limits on (:func:`near_stack`)."""
    rng = np.random.default_rng(seed)
    robot = random_chain(seed) if robot_name == "chain" else shipped_robot(robot_name)
    args = {"metric": metric_of(metric, robot, rng), "cascade": cascade, "torque_limits": True, "joint_limits": True}
    q, qd = robot.random_state(rng, 0.1)
    within = np.clip(q, robot.lower_position_limit + 0.2, robot.upper_position_limit - 0.2)  # off the range's ends
    q = np.where(np.isfinite(within), within, q)
    return both_paths(lambda: near_stack(robot, levels, q, np.random.default_rng(seed), **args), q, qd)


@given(seed=st.integers(0, 10**6), robot_name=st.sampled_from([*SHIPPED, "chain"]), metric=st.sampled_from(METRICS),
       cascade=st.sampled_from(["gauss", "lexicographic"]), levels=st.sampled_from([1, 2, 3]))
@settings(max_examples=200, deadline=None)
def test_the_compiled_tick_is_the_numpy_path_near_the_targets(
        seed: int, robot_name: str, metric: str, cascade: str, levels: int) -> None:
    """Near the targets, limits on: the compiled tick declines where the numpy path does, and else gives its answer."""
    near_case(seed, robot_name, metric, cascade, levels)


def test_near_the_targets_most_ticks_are_answered_and_the_same() -> None:
    """The same on 180 fixed cases (every robot, metric but the callable, cascade and level count, two seeds each):
    most are answered, so that the answers are compared, not only the declines."""
    answered = [near_case(seed, robot_name, metric, cascade, levels)
                for seed in (1, 2) for robot_name in (*SHIPPED, "chain") for metric in METRICS[:-1]
                for cascade in ("gauss", "lexicographic") for levels in (1, 2, 3)]
    assert len(answered) == 2 * 3 * 5 * 2 * 3
    assert np.mean(answered) >= 0.6, np.mean(answered)


@given(seed=st.integers(0, 10**6), log_eps=st.floats(-12.0, -2.0))
@settings(max_examples=60, deadline=None)
def test_a_level_nearly_dependent_on_the_levels_above_is_declined_as_by_the_numpy_path(
        seed: int, log_eps: float) -> None:
    """Lexicographic, level 1 = level 0's first two rows tilted by ``eps`` (tests/test_tick.py's case): declined
    at ``eps <= 1e-9``, and as the numpy direct solve declines wherever level 1's pivot ratio is not within 10 % of
    the threshold :data:`DIRECT_RCOND`; where both answer, the same answer, up to the conditioning the tilt gives."""
    rng = np.random.default_rng(seed)
    robot = random_chain(seed)
    terms = robot.terms(*robot.random_state(rng))
    A1, eps = rng.normal(size=(3, robot.nv)), 10.0**log_eps
    levels = [(A1, rng.normal(size=3)), (A1[:2] + eps * rng.normal(size=(2, robot.nv)), rng.normal(size=2))]
    u1 = rng.normal(size=robot.nv)
    kernel = compiled_tick()
    assert kernel is not None
    none = np.zeros(0)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), none, none, none, none)
    A = np.concatenate([a for a, _ in levels])
    answer = kernel(terms.M, terms.h, u1, levels, M_INVERSE, terms.M, True, DIRECT_RCOND, none, terms.q, terms.qd,
                    1e-3, empty)
    if eps <= 1e-9:
        assert answer is None, eps
    reference = solve_direct(terms.M, terms.h, u1, levels, wbc.metrics.Metric("M^-1", robot).factor(terms), "M^-1",
                             "lexicographic")
    if A.shape[0] > robot.nv:  # five rows on a chain of three or four joints: no direct solve
        assert answer is None and reference is None
        return
    L = np.linalg.cholesky(terms.M)
    R = np.linalg.qr(np.linalg.solve(L, A.T), mode="r")  # D^T = L^-1 A^T, in priority order
    ratio = np.abs(np.diag(R))[3:].min() / np.sqrt(np.max(np.sum(np.linalg.solve(L, A[3:].T) ** 2, axis=0)))
    if abs(ratio / DIRECT_RCOND - 1.0) > 0.1:
        assert (answer is None) == (reference is None), (eps, ratio)
    if answer is not None and reference is not None:
        assert gap(answer[0], reference.u) <= max(1e-8, 1e-14 / eps**2), eps


@pytest.mark.parametrize("name", ["panda_three_levels", "panda_eight_M-2", "panda_eight_I", "talos_arm_eight_M-1"])
def test_the_closed_loop_is_the_numpy_paths(name: str) -> None:
    """600 ticks on pinocchio's ABA, each controller in its own loop: the same statuses, torques equal to 1e-9."""
    runs = []
    for controller in (wbc.load_stack(name), numpy_twin(wbc.load_stack(name))):
        robot = controller.robot
        model, data = robot.model, robot.model.createData()
        q, qd, dt = robot.q_rest.copy(), np.zeros(robot.nv), 1.0 / controller.rate
        torques, statuses = [], []
        for k in range(600):
            result = controller.solve(q, qd, k * dt)
            torques.append(result.u)
            statuses.append(result.status)
            qd = qd + dt * pin.aba(model, data, q, qd, result.u)
            q = pin.integrate(model, q, dt * qd)
        runs.append((np.array(torques), statuses))
    (fast, fast_statuses), (slow, slow_statuses) = runs
    assert fast_statuses == slow_statuses
    assert gap(fast, slow) <= 1e-9



def test_rows_of_integers_and_read_only_arrays_are_taken_as_numpy_takes_them() -> None:
    """A task's rows of integers (the signature is float64's) and read-only arrays: the answer of their float64,
    writeable copies."""
    robot = shipped_robot("panda")
    terms = robot.terms(robot.q_rest, np.zeros(robot.nv))
    kernel = compiled_tick()
    assert kernel is not None
    A = np.zeros((2, robot.nv), dtype=np.int64)
    A[0, 1], A[1, 3] = 1, 2
    b = np.array([3, -1])
    none = np.zeros(0)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), none, none, none, none)
    frozen = terms.M.copy()
    frozen.flags.writeable = False
    answers = [kernel(M, terms.h, terms.h, [(rows, rhs)], M_INVERSE, M, False, DIRECT_RCOND, none, terms.q,
                      terms.qd, 1e-3, empty)
               for M, rows, rhs in ((frozen, A, b), (terms.M.copy(), A.astype(float), b.astype(float)))]
    assert answers[0] is not None and answers[1] is not None
    for got, want in zip(answers[0], answers[1], strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(A @ answers[0][1], b, atol=1e-12)


def test_a_numba_that_cannot_make_the_kernel_is_warned_of_and_the_numpy_path_runs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """numba installed but broken (here: its import fails): one warning, and a controller that solves on the numpy
    path."""
    real_import = kernels.importlib.import_module

    def broken(name: str) -> object:
        if name == "wbc.qp.compiled":
            raise ImportError("Numba needs NumPy 2.3 or less")
        return real_import(name)

    forget_the_kernels()
    monkeypatch.setattr(kernels.importlib, "import_module", broken)
    try:
        with pytest.warns(RuntimeWarning, match="compiled tick could not be made.*Numba needs NumPy"):
            ctrl = wbc.load_stack("panda_eight_M-1")
        assert ctrl._direct_kernel is None
        assert ctrl.solve(ctrl.robot.q_rest, np.zeros(ctrl.robot.nv), 0.0).status is wbc.TickStatus.SOLVED
    finally:
        monkeypatch.undo()
        forget_the_kernels()
    assert compiled_tick() is not None


def test_a_session_logged_on_the_numpy_path_replays_bit_for_bit_there_and_says_so_elsewhere(
        tmp_path: Path) -> None:
    """The log's header names the direct tick's path; ``wbc replay`` on the same path is bit for bit, and on the
    other (numba here, the session on numpy) says that the answers differ in the last bits."""
    log = tmp_path / "numpy.wbclog"
    robot = shipped_robot("panda")
    q, qd = robot.q_rest.copy(), np.zeros(robot.nv)
    with serve("panda_eight_M-1", "--log", str(log), "--watchdog-ms", "10000", env={"WBC_NUMBA": "0"}) as server, \
            wbc.Client(server.endpoint, timeout=10) as client:
        assert client.hello()["server"]["direct_tick"] == "numpy"  # the welcome says which path serves
        for k in range(200):
            command = client.step(q, qd, k * 1e-3)
            assert command.ok
            qd = qd + 1e-3 * pin.aba(robot.model, robot.data, q, qd, command.u)
            q = pin.integrate(robot.model, q, 1e-3 * qd)
    header, _ = read_log(log)
    assert header["direct_tick"] == "numpy"
    same = subprocess.run([sys.executable, "-m", "wbc.cli", "replay", str(log)], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "WBC_NUMBA": "0"})
    assert same.returncode == 0 and "every command equal bit for bit" in same.stdout, same.stdout + same.stderr
    assert "direct tick" not in same.stdout
    other = subprocess.run([sys.executable, "-m", "wbc.cli", "replay", str(log)], capture_output=True, text=True,
                           timeout=300)
    assert "the session's fixed-base direct tick ran on numpy, this replay's on numba" in other.stdout, other.stdout


def test_a_floating_base_session_has_no_direct_tick_to_note_in_its_replay(tmp_path: Path) -> None:
    """A floating base never runs the direct tick: its session logged on the numpy path replays bit for bit with
    numba, and the replay notes no other path."""
    log = tmp_path / "floating.wbclog"
    robot = shipped_robot("talos")
    q, qd = robot.standing_start(), np.zeros(robot.nv)
    with serve("talos_stand", "--log", str(log), "--watchdog-ms", "10000", env={"WBC_NUMBA": "0"}) as server, \
            wbc.Client(server.endpoint, timeout=10) as client:
        for k in range(30):
            assert client.step(q, qd, k * 1e-3).ok
    assert read_log(log)[0]["direct_tick"] == "numpy"  # (the process's path, as for any session)
    other = subprocess.run([sys.executable, "-m", "wbc.cli", "replay", str(log)], capture_output=True, text=True,
                           timeout=300)
    assert other.returncode == 0 and "every command equal bit for bit" in other.stdout, other.stdout + other.stderr
    assert "direct tick" not in other.stdout


def test_a_tick_that_overflows_is_declined_by_both_paths_and_falls_back() -> None:
    """A hand gain of 1e305: the direct answer is not finite; both paths decline it, and the tick is the general
    path's (which says it overflowed: the fallback), the same on both."""
    results = []
    for plain in (False, True):
        ctrl = wbc.Controller(shipped_robot("panda"))
        hand = FramePosition("panda_hand", kp=1e305, kd=1.0)
        hand.set_target([0.5, 0.2, 0.3])
        ctrl.add_task(hand)
        if plain:
            numpy_twin(ctrl)
        q, qd = ctrl.robot.q_rest, np.zeros(ctrl.robot.nv)
        assert ctrl._direct(ctrl.build(q, qd, 0.0)) is None
        results.append(ctrl.solve(q, qd, 0.0))
    assert results[0].status is results[1].status is wbc.TickStatus.FALLBACK
    np.testing.assert_array_equal(results[0].u, results[1].u)


def test_a_callable_metric_named_like_an_inertia_metric_is_a_callable() -> None:
    """A function named ``M^-1`` is the user's metric, evaluated every tick (the general path), not ``M^-1``."""
    robot = shipped_robot("panda")

    def metric(terms: wbc.robot.Terms) -> np.ndarray:
        return 4.0 * np.eye(robot.nu)

    metric.__name__ = "M^-1"
    answers = []
    for plain in (False, True):
        ctrl = wbc.Controller(robot, metric=metric)
        hand = FramePosition("panda_hand", kp=100.0, kd=20.0)
        hand.set_target([0.4, 0.1, 0.5])
        ctrl.add_task(hand)
        if plain:
            numpy_twin(ctrl)
        assert ctrl._direct(ctrl.build(robot.q_rest, np.zeros(robot.nv), 0.0)) is None
        answers.append(ctrl.solve(robot.q_rest, np.zeros(robot.nv), 0.0).u)
    assert gap(answers[0], answers[1]) <= 1e-10


def test_a_problem_is_solved_with_the_metric_it_was_built_with() -> None:
    """``ctrl.metric`` changed between ``build`` and ``solve_problem``: the problem's metric, on both paths and on
    the general path (the cascade on its hierarchy)."""
    robot = shipped_robot("panda")
    answers = []
    for plain in (False, True):
        ctrl = wbc.Controller(robot, metric="M^-1")
        hand = FramePosition("panda_hand", kp=100.0, kd=20.0)
        hand.set_target([0.4, 0.1, 0.5])
        ctrl.add_task(hand)
        if plain:
            numpy_twin(ctrl)
        problem = ctrl.build(robot.q_rest, np.full(robot.nv, 0.1), 0.0)
        ctrl.metric = wbc.metrics.Metric("I", robot)
        answers.append(ctrl.solve_problem(problem).u)
    general = wbc.cascade.solve_cascade(problem.hierarchy, "gauss", None).x
    assert gap(answers[0], general) <= 1e-10 and gap(answers[1], general) <= 1e-10


def test_the_kernels_cache_is_kept_per_digest_of_the_sources_it_compiles_in(monkeypatch: pytest.MonkeyPatch) -> None:
    """numba would not see an edit to ``joint_limits.admitted`` or a tolerance: the cache folder is named by a
    digest of those sources too, so that an edit compiles anew."""
    from wbc.qp import compiled

    assert Path(compiled._CACHE).name.startswith("numba-")
    read = Path.read_bytes

    def edited(path: Path) -> bytes:
        return read(path) + (b"# an edit" if path.name == "joint_limits.py" else b"")

    monkeypatch.setattr(Path, "read_bytes", edited)
    made = compiled._cache_folder()
    monkeypatch.undo()
    assert made != compiled._CACHE
    if made and not any(Path(made).iterdir()):
        Path(made).rmdir()  # (the edited sources' folder, made empty: not left behind)
    assert compiled._cache_folder() == compiled._CACHE


def test_the_cache_folders_of_earlier_sources_are_swept_once_unused(tmp_path: Path) -> None:
    """Each edit or upgrade of the kernels' sources makes a new cache folder (some MB): the others beside it that no
    import has marked for an hour are removed, a recent one and the current one are kept (and marked)."""
    import os
    import time

    from wbc.qp import compiled

    current, recent, stale = (tmp_path / f"numba-{name}" for name in ("current", "recent", "stale"))
    for folder in (current, recent, stale):
        (folder / "wbc_x").mkdir(parents=True)
        (folder / "wbc_x" / "kernel.nbi").write_bytes(b"index")
    long_ago = time.time() - 2 * compiled.STALE_AFTER
    for folder in (current, stale):
        os.utime(folder, (long_ago, long_ago))
    (tmp_path / "other").mkdir()
    os.utime(tmp_path / "other", (long_ago, long_ago))
    compiled._sweep(str(current), tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["numba-current", "numba-recent", "other"]
    assert time.time() - current.stat().st_mtime < compiled.STALE_AFTER  # marked in use
    compiled._sweep(str(tmp_path / "elsewhere" / "numba-x"), tmp_path)  # a folder not under root sweeps nothing
    assert recent.exists()


@given(seed=st.integers(0, 10**6), dim=st.sampled_from([1, 2, 3, 6, 32]), scale=st.sampled_from([1e-3, 1.0, 1e3]))
@settings(max_examples=200, deadline=None)
def test_the_compiled_attractor_is_numpys_bit_for_bit(seed: int, dim: int, scale: float) -> None:
    """A task's ``b = xdd_d + Kd (xd_d - xd) + Kp error - drift`` in one compiled call is numpy's seven operations'
    bit for bit (signed zeros too), with the error given or made as ``x_d - x`` (:meth:`Task.tracking`), and a
    task's attractor takes what the kernel does not (a number for the drift, vectors of other sizes that numpy
    broadcasts) to numpy."""
    rng = np.random.default_rng(seed)
    vectors = [rng.standard_normal(dim) * scale for _ in range(7)]
    vectors[rng.integers(7)][0] = -0.0
    kp, kd = rng.uniform(0, 500, dim), rng.uniform(0, 50, dim)
    xdd, xd_d, xd, error, drift, target, value = vectors
    expected = xdd + kd * (xd_d - xd) + kp * error - drift
    out = np.full(dim, np.nan)
    compiled_module().attractor(xdd, xd_d, xd, error, NONE, drift, kp, kd, out)
    assert out.tobytes() == expected.tobytes()
    task = FramePosition("panda_hand", 1.0, 1.0)
    task.dim, task.kp, task.kd = dim, kp, kd
    assert task.attractor(xdd, xd_d, xd, error, drift).tobytes() == expected.tobytes()
    tracked = xdd + kd * (xd_d - xd) + kp * (target - value) - drift
    assert task.tracking(xdd, xd_d, xd, target, value, drift).tobytes() == tracked.tobytes()
    assert task.attractor(xdd, xd_d, xd, error, 0.0).tobytes() == (xdd + kd * (xd_d - xd) + kp * error).tobytes()
    one = np.ones(1)
    assert task.attractor(xdd, xd_d, xd, error, one).tobytes() == (xdd + kd * (xd_d - xd) + kp * error - one).tobytes()
    assert task.tracking(xdd, xd_d, xd, target, value, 0.0).tobytes() == (
        xdd + kd * (xd_d - xd) + kp * (target - value)).tobytes()
    with pytest.raises(ValueError, match="differ in size"):
        compiled_module().attractor(xdd, xd_d, xd, error, np.ones(dim + 1), drift, kp, kd, out)


@given(seed=st.integers(0, 10**6), count=st.integers(0, 5), lexicographic=st.booleans())
@settings(max_examples=150, deadline=None)
def test_levels_handed_over_as_they_are_are_the_stacked_levels_bit_for_bit(seed: int, count: int,
                                                                           lexicographic: bool) -> None:
    """Up to ``LEVEL_SLOTS`` levels reach the kernel as they are (strided views too), more stacked by numpy first:
    the same answer, bytes compared, as the levels stacked and handed over with their ends; and the same as the
    numpy direct solve to round-off."""
    compiled = compiled_module()
    rng = np.random.default_rng(seed)
    robot = random_chain(seed)
    terms = robot.terms(*robot.random_state(rng))
    sizes = rng.integers(1, 3, size=count)
    if sizes.sum() > robot.nv:
        sizes = np.ones(count, dtype=int)[: robot.nv]
    levels = [(np.asfortranarray(rng.normal(size=(6, robot.nv)))[:k], rng.normal(size=k))  # (strided rows, as a
              for k in sizes]  # frame Jacobian's)
    u1, none = rng.normal(size=robot.nv), np.zeros(0)
    limits = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), none, none, none, none)
    u, qdd, res = np.empty(robot.nv), np.empty(robot.nv), np.empty(len(levels))
    ends = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    A = np.concatenate([a for a, _ in levels]) if levels else np.zeros((0, robot.nv))
    b = np.concatenate([e for _, e in levels]) if levels else none
    stacked = compiled._direct_tick(terms.M, terms.h, u1, A, b, kernels.NO_ROWS, NONE, kernels.NO_ROWS, NONE, ends,
                                    M_INVERSE, terms.M, lexicographic, DIRECT_RCOND, none, terms.q, terms.qd, 1e-3,
                                    *limits, u, qdd, res)
    answer = compiled.direct_tick(terms.M, terms.h, u1, levels, M_INVERSE, terms.M, lexicographic, DIRECT_RCOND, none,
                                  terms.q, terms.qd, 1e-3, limits)
    assert (answer is not None) == stacked
    if answer is None:
        return
    for got, want in zip(answer, (u, qdd, res), strict=True):
        assert got.tobytes() == want.tobytes()
    reference = solve_direct(terms.M, terms.h, u1, levels, wbc.metrics.Metric("M^-1", robot).factor(terms), "M^-1",
                             "lexicographic" if lexicographic else "gauss")
    if reference is not None:
        assert gap(answer[0], reference.u) <= 1e-8


def test_levels_whose_rows_do_not_fit_are_declined_by_the_kernel() -> None:
    """A level of another width than the robot's, or whose right-hand side has another size than its rows, is
    declined (None: the numpy path then says what is wrong), as one level and in the slots; more levels than the
    slots are stacked by numpy, which refuses rows of another width."""
    compiled = compiled_module()
    robot = shipped_robot("panda")
    terms = robot.terms(robot.q_rest, np.zeros(robot.nv))
    none = np.zeros(0)
    limits = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), none, none, none, none)
    good = (np.eye(robot.nv)[:3], np.zeros(3))
    for bad in ((np.ones((2, robot.nv + 1)), np.zeros(2)), (np.ones((2, robot.nv)), np.zeros(3))):
        for levels in ([bad], [good, bad], [good, good, bad], [good, good, good, bad]):
            if len(levels) > compiled.LEVEL_SLOTS and bad[0].shape[1] != robot.nv:
                with pytest.raises(ValueError, match="dimensions"):
                    compiled.direct_tick(terms.M, terms.h, terms.h, levels, M_INVERSE, terms.M, False, DIRECT_RCOND,
                                         none, terms.q, terms.qd, 1e-3, limits)
                continue
            assert compiled.direct_tick(terms.M, terms.h, terms.h, levels, M_INVERSE, terms.M, False, DIRECT_RCOND,
                                        none, terms.q, terms.qd, 1e-3, limits) is None
