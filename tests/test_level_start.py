"""The held start of one level from the level's own factorisation (wbc.qp.level_start): its kernel is its numpy
path bit for bit on random levels, held rows and bounds; where it proves an answer, that answer is the general
held start's (the held rows' QR, the level's in their null space, the proof's of the level: another road to the
same optimum); and in closed loop, on the stacks whose steps it answers, the ticks are the general path's to
round-off, status for status."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc import cascade
from wbc.config import read_file, resolve_stack
from wbc.qp import active_set, kernels, level_start, nullspace

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks" / "vs_tsid"))
import wbc_talos


def problem(seed: int, n: int, d: int, k: int, rank: int, m: int, held: int, push: float):
    """A step of one level of rank ``rank`` (``k`` rows over ``x``, ``x = x0 + B z`` with ``d`` unknowns), and
    ``m`` bound rows of which ``held`` are the working set, each bound set ``push`` inside the level's free answer
    on the side it passes (the others far): ``(E, e, B, x0, C, lo, hi, C_norms, working)``."""
    rng = np.random.default_rng(seed)
    d = min(d, n)
    B, x0 = rng.standard_normal((n, d)), rng.standard_normal(n)
    E = rng.standard_normal((k, rank)) @ rng.standard_normal((rank, n)) * rng.uniform(0.1, 10.0)
    e = rng.standard_normal(k)
    C = rng.standard_normal((m, n)) * rng.uniform(0.1, 10.0, (m, 1))
    D, r = E @ B, e - E @ x0
    z_free = nullspace.min_norm(D, r, nullspace.row_scale(D), null=False)[0]
    cx = C @ (x0 + B @ z_free)
    working = np.zeros(m, dtype=np.int8)
    working[rng.permutation(m)[:held]] = rng.choice([-1, 1], min(held, m))
    lo, hi = cx - rng.uniform(0.5, 5.0, m), cx + rng.uniform(0.5, 5.0, m)
    inside = push * rng.uniform(0.0, 1.0, m)
    hi = np.where(working > 0, cx - inside, hi)
    lo = np.where(working < 0, cx + inside, lo)
    return E, e, B, x0, C, lo, hi, nullspace.row_norms(C), working


SHAPES = dict(seed=st.integers(0, 10**6), n=st.integers(3, 40), d=st.integers(2, 30), k=st.integers(2, 20),
              rank=st.integers(1, 20), m=st.integers(1, 30), held=st.integers(1, 6), push=st.floats(0.0, 2.0))


@given(**SHAPES)
@settings(max_examples=400, deadline=None)
def test_the_compiled_level_start_is_numpys_bit_for_bit(seed: int, n: int, d: int, k: int, rank: int, m: int,
                                                        held: int, push: float) -> None:
    """``compiled_floating.level_start`` proves where ``numpy_level_start`` does, holding the same rows after the
    same solves; where it proves, its ``z``, ``x`` and level in ``z`` are the numpy path's as bytes; the null
    space it hands over is the proof's own (``null_space``, C-ordered)."""
    pytest.importorskip("numba")
    compiled = kernels.floating_kernels()
    if compiled is None or not compiled.EINSUM_ROWS:
        pytest.skip("the floating base's kernels do not run here")
    E, e, B, x0, C, lo, hi, C_norms, working = problem(seed, n, d, k, rank, m, held, push)
    status, z, x, rows, D, r, solves, null = compiled.level_start(E, e, B, x0, C, lo, hi, C_norms, working,
                                                                  active_set.CLEAR_RANK, level_start.TRIES)
    want = level_start.numpy_level_start(E, e, B, x0, C, lo, hi, C_norms, working)
    assert status in (compiled.PROVED, compiled.DECLINED)
    assert (status == compiled.PROVED) == want.proved
    assert rows.tobytes() == want.working.tobytes() and solves == want.solves <= level_start.TRIES
    if want.proved:
        assert solves >= 1
        for got, made in zip((z, x, D, r), (want.z, want.x, want.D, want.r), strict=True):
            assert got.dtype == made.dtype and got.tobytes() == made.tobytes()
    if null.shape[0]:  # (made: the level's null space, as the proof's own)
        D0 = E @ B
        assert null.tobytes() == np.ascontiguousarray(nullspace.null_space(D0, nullspace.row_scale(D0))).tobytes()


@given(**SHAPES)
@settings(max_examples=400, deadline=None)
def test_a_proved_level_start_is_the_general_held_starts_optimum(seed: int, n: int, d: int, k: int, rank: int,
                                                                 m: int, held: int, push: float) -> None:
    """Where the level start proves its answer, it is the lexicographic optimum of the step: the general held
    start (the held rows' minimum-norm solve, the level's least squares in their null space, the least ``|z|``)
    from the same rows gives the same ``z`` to round-off, the held rows are at their bounds, and ``x`` is within
    every bound."""
    E, e, B, x0, C, lo, hi, C_norms, working = problem(seed, n, d, k, rank, m, held, push)
    found = level_start.level_start(E, e, B, x0, C, lo, hi, C_norms, working)
    if not found.proved:
        return
    reduction = nullspace.Reduction(x0, B)
    H, h = active_set.held_rows(C @ B, lo - C @ x0, hi - C @ x0, found.working)
    general = nullspace.solve_equalities(reduction, (), "lexicographic", (H, h), blocks=[(found.D, found.r)])
    size = 1.0 + float(np.max(np.abs(general.z)))
    assert np.max(np.abs(found.z - general.z)) <= 1e-8 * size
    assert np.max(np.abs(H @ found.z - h) / nullspace.divisor_norms(H)) <= 1e-8 * size
    assert not cascade._passed((C, lo, hi), found.x, C_norms).any()
    assert found.x.tobytes() == (x0 + B.dot(found.z)).tobytes()


def test_the_level_start_proves_where_the_held_rows_leave_the_level_alone() -> None:
    """A level that does not see two of four unknowns, and a bound on one of those: the start holds it with them
    alone (``z_D`` unchanged where the level sees, the bound met) and proves it; a bound on what the level sees
    (``A N = 0``) is declined."""
    E, e = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]), np.array([1.0, 2.0])
    B, x0 = np.eye(4), np.zeros(4)
    C = np.array([[0.0, 0.0, 1.0, 1.0], [1.0, 0.0, 0.0, 0.0]])
    lo, hi = np.array([0.5, -10.0]), np.array([10.0, 10.0])  # z_D = (1, 2, 0, 0) passes the first lower bound
    working = np.array([-1, 0], dtype=np.int8)
    found = level_start.level_start(E, e, B, x0, C, lo, hi, nullspace.row_norms(C), working)
    assert found.proved
    np.testing.assert_allclose(found.z, [1.0, 2.0, 0.25, 0.25], atol=1e-14)
    assert found.working.tolist() == [-1, 0]
    on_seen = np.array([0, 1], dtype=np.int8)  # the second row bounds what the level sees
    hi_seen = np.array([10.0, 0.5])
    assert not level_start.level_start(E, e, B, x0, C, lo, hi_seen, nullspace.row_norms(C), on_seen).proved


def test_a_held_row_in_the_levels_own_rows_is_declined_and_a_held_row_on_its_bound_is_numpys() -> None:
    """A held row that is a row of the level (in ``z`` under a random ``B``: ``A N`` is round-off) is declined on
    both paths, not met by a huge excursion along ``N``; a held row exactly on its bound at ``z_D``
    (``b - A z_D`` a zero) gives the kernel the numpy path's floats, signed zeros too."""
    rng = np.random.default_rng(7)
    n, d, k = 12, 9, 4
    B, x0 = rng.standard_normal((n, d)), np.zeros(n)
    E = rng.standard_normal((k, 3)) @ rng.standard_normal((3, n))  # (rank 3 of 9 unknowns: N has 6 columns)
    e = rng.standard_normal(k)
    D, r = E @ B, e - E @ x0
    x_free = x0 + B @ nullspace.min_norm(D, r, nullspace.row_scale(D), null=False)[0]
    C = np.vstack([E[0], rng.standard_normal((3, n))])
    cx = C @ x_free
    lo, hi = cx - 1.0, cx + 1.0
    hi[0] = cx[0] - 1e-3  # the level's own row, held at a bound it passes by a little
    working = np.array([1, 0, 0, 0], dtype=np.int8)
    norms = nullspace.row_norms(C)
    assert not level_start.numpy_level_start(E, e, B, x0, C, lo, hi, norms, working).proved
    assert not level_start.level_start(E, e, B, x0, C, lo, hi, norms, working).proved
    E2, e2 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]), np.array([1.0, 2.0])
    C2 = np.array([[0.0, 0.0, 1.0, 1.0], [1.0, 0.0, 0.0, 0.0]])
    lo2, hi2 = np.array([0.0, -10.0]), np.array([10.0, 10.0])  # z_D = (1, 2, 0, 0): the first row on its bound
    held = np.array([-1, 0], dtype=np.int8)
    got = level_start.level_start(E2, e2, np.eye(4), np.zeros(4), C2, lo2, hi2, nullspace.row_norms(C2), held)
    want = level_start.numpy_level_start(E2, e2, np.eye(4), np.zeros(4), C2, lo2, hi2, nullspace.row_norms(C2), held)
    assert got.proved and want.proved
    assert got.z.tobytes() == want.z.tobytes() and got.x.tobytes() == want.x.tobytes()


def test_random_levels_prove_some_starts_and_decline_others() -> None:
    """The random problems of the property tests reach both answers (so those tests compare proved starts, not
    only declines): of 200 draws, some proved (some on the second try) and some declined."""
    rng = np.random.default_rng(11)
    proved = second = declined = 0
    for _ in range(200):
        n, d, k, rank, m = (int(rng.integers(a, b)) for a, b in ((3, 41), (2, 31), (2, 21), (1, 21), (1, 31)))
        tried = level_start.level_start(*problem(int(rng.integers(10**6)), n, d, k, rank, m, int(rng.integers(1, 7)),
                                                 float(rng.uniform(0.0, 2.0))))
        proved += tried.proved
        second += tried.proved and tried.solves == 2
        declined += not tried.proved
    assert proved >= 20 and second >= 1 and declined >= 20, (proved, second, declined)


class Counted:
    """The cascade's level start (the one in place when made), counting the tries ``which`` holds of."""

    def __init__(self, which: Callable[[level_start.LevelStart], bool]) -> None:
        self.which, self.count, self.original = which, 0, cascade.level_start

    def __call__(self, *args: object) -> level_start.LevelStart:
        tried = self.original(*args)  # type: ignore[arg-type]
        self.count += bool(self.which(tried))
        return tried


def paired(spec: Callable[[], dict[str, object]], ticks: int, first: Callable[..., level_start.LevelStart],
           second: Callable[..., level_start.LevelStart]) -> Iterator[tuple[int, wbc.TickResult, wbc.TickResult]]:
    """Two controllers of ``spec`` fed the same states, the first's closed loop (its own ``qdd`` integrated), the
    cascade's level start ``first`` for the one and ``second`` for the other: each tick and the two results."""
    one, other = wbc.load_stack(spec()), wbc.load_stack(spec())
    robot, dt = one.robot, 1.0 / one.rate
    q, qd = robot.standing_start(), np.zeros(robot.nv)
    for tick in range(ticks):
        results = []
        for ctrl, start in ((one, first), (other, second)):
            with pytest.MonkeyPatch.context() as patch:
                patch.setattr(cascade, "level_start", start)
                results.append(ctrl.solve(q, qd, tick * dt))
        yield tick, results[0], results[1]
        qd_next = qd + dt * results[0].qdd
        q, qd = pin.integrate(robot.model, q, dt * 0.5 * (qd + qd_next)), qd_next


def _shipped(name: str, **overrides: object) -> dict[str, object]:
    _, data = read_file(resolve_stack(name))
    return {**data, **overrides}


@pytest.mark.parametrize("name, spec, ticks", [
    ("talos work, joint limits", lambda: wbc_talos.stack("gauss", joint_limits=True), 1500),
    ("talos_stand", lambda: _shipped("talos_stand"), 600),
    ("Example 2, gauss", lambda: _shipped("talos_balance", cascade="gauss"), 1500),
])
def test_in_closed_loop_the_level_start_is_the_general_held_start(name: str, spec, ticks: int) -> None:
    """A closed loop (its own ``qdd`` integrated) with the level start and, fed the same states, one without it
    (the general held start on every step): at every tick the same status and the torques to 1e-10 of
    ``1 + |u|``; and the level start answered some steps (counted)."""
    answered = Counted(lambda tried: tried.proved)

    def declined(*args: object) -> level_start.LevelStart:
        return level_start.LevelStart(False, np.zeros(0), np.zeros(0), args[-1], np.zeros((0, 0)),  # type: ignore
                                      np.zeros(0), 0, active_set.NO_NULL)

    largest = 0.0
    for tick, a, b in paired(spec, ticks, answered, declined):
        assert a.status == b.status, (name, tick)
        largest = max(largest, float(np.max(np.abs(a.u - b.u) / (1.0 + np.abs(a.u)))))
    assert largest <= 1e-10, largest
    assert answered.count > 0 and math.isfinite(largest)


@pytest.mark.parametrize("name, spec, ticks", [
    ("talos work, joint limits", lambda: wbc_talos.stack("gauss", joint_limits=True), 1500),
    ("Example 2, gauss", lambda: _shipped("talos_balance", cascade="gauss"), 1500),
])
def test_a_declined_level_starts_null_space_changes_no_float(name: str, spec, ticks: int) -> None:
    """Where a level start is declined, the general held start's proof and the active-set steps read the level's
    null space it made (``held_step``, ``held_start``, ``steps``: ``known``) in place of making it again: fed the
    same states, a controller that hands it over and one that does not give the same torques and status as bytes
    at every tick, and some declined starts handed one over (counted)."""
    handed = Counted(lambda tried: not tried.proved and tried.null.shape[0] > 0)

    def withheld(*args: object) -> level_start.LevelStart:
        return handed.original(*args)._replace(null=active_set.NO_NULL)

    for tick, a, b in paired(spec, ticks, handed, withheld):
        assert (a.status, a.u.tobytes(), a.qdd.tobytes()) == (b.status, b.u.tobytes(), b.qdd.tobytes()), (name, tick)
    assert handed.count > 0


def test_the_numpy_paths_level_start_gives_the_compiled_ticks(monkeypatch: pytest.MonkeyPatch) -> None:
    """The Talos work in closed loop on the numpy path (``WBC_NUMBA=0``: ``numpy_level_start`` inside the cascade)
    and compiled: the same torques and status as bytes at every tick, the level start proving on both."""
    def run() -> tuple[list[tuple[str, bytes]], int]:
        counted = Counted(lambda tried: tried.proved)
        ctrl = wbc.load_stack(wbc_talos.stack("gauss", joint_limits=True))
        robot, dt = ctrl.robot, 1.0 / ctrl.rate
        q, qd = robot.standing_start(), np.zeros(robot.nv)
        ticks = []
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(cascade, "level_start", counted)
            for tick in range(700):
                result = ctrl.solve(q, qd, tick * dt)
                ticks.append((result.status.value, result.u.tobytes()))
                qd_next = qd + dt * result.qdd
                q, qd = pin.integrate(robot.model, q, dt * 0.5 * (qd + qd_next)), qd_next
        return ticks, counted.count

    compiled, proved_compiled = run()
    kernels.forget()
    monkeypatch.setenv("WBC_NUMBA", "0")
    try:
        assert kernels.floating_kernels() is None
        numpy_path, proved_numpy = run()
    finally:
        monkeypatch.delenv("WBC_NUMBA")
        kernels.forget()
    assert numpy_path == compiled
    assert proved_numpy == proved_compiled > 0
