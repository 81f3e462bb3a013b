"""What priority means: gauss (Prop. 4) versus lexicographic, on compatible and conflicting tasks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bounded_least_squares, build_stack, end_effector
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc.cascade import Hierarchy, Level, solve_cascade
from wbc.qp.active_set import _multipliers, polish
from wbc.qp.backends import ProxsuiteBackend
from wbc.qp.nullspace import Reduction, min_norm, row_norms, row_scale
from wbc.tasks import FramePosition, Posture, RestPosture


def compatible_stack(robot: wbc.Robot, cascade: str) -> wbc.Controller:
    """Hand position (3 rows) above one elbow joint (1 row): 4 rows on 7 DOF, always compatible."""
    ctrl = wbc.Controller(robot, metric="M^-1", cascade=cascade)
    hand = FramePosition(end_effector(robot), kp=200.0, kd=30.0)
    hand.set_target(np.array([0.4, 0.2, 0.5]))
    ctrl.add_task(hand, level=0, name="hand")
    ctrl.add_task(Posture([0.3], kp=50.0, kd=10.0, joints=[robot.joint_names[3]]), level=1, name="elbow")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl


def test_gauss_disturbs_a_compatible_lower_task_lexicographic_does_not(arm: wbc.Robot) -> None:
    rng = np.random.default_rng(0)
    gauss, lex = compatible_stack(arm, "gauss"), compatible_stack(arm, "lexicographic")
    disturbed = 0
    for _ in range(50):
        q, qd = arm.random_state(rng)
        rg, rl = gauss.solve(q, qd, 0.0), lex.solve(q, qd, 0.0)
        scale = max(1.0, float(np.linalg.norm(gauss.build(q, qd, 0.0).task_levels[1][1])))
        assert rg.residuals[0] <= 1e-7 * scale and rl.residuals[0] <= 1e-7 * scale  # both achieve the top
        assert rl.residuals[1] <= 1e-7 * scale  # lexicographic achieves the compatible lower task
        disturbed += rg.residuals[1] > 1e-3 * scale  # Prop. 4: the top correction disturbs it
    assert disturbed >= 45


def test_lower_level_never_degrades_a_higher_one(arm: wbc.Robot) -> None:
    """Lexicographic: adding a conflicting lower level leaves the higher residuals as they were."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        seed = int(rng.integers(0, 2**31))
        two = build_stack(arm, 3, np.random.default_rng(seed), cascade="lexicographic")
        q, qd = arm.random_state(rng)
        full = two.solve(q, qd, 0.0)
        two.disable("posture")
        top_two = two.solve(q, qd, 0.0)
        assert np.allclose(full.residuals[:2], top_two.residuals[:2], rtol=1e-6, atol=1e-7)


def test_conflicting_level_is_met_in_least_squares() -> None:
    """Two 1-D levels asking x0 = 1 then x0 = 2 on a 2-D problem: the second one gets residual 1."""
    H = np.eye(2)
    levels = [Level(np.array([[1.0, 0.0]]), np.array([1.0])), Level(np.array([[1.0, 0.0], [0.0, 1.0]]),
                                                                     np.array([2.0, 3.0]))]
    h = Hierarchy(levels, H, np.zeros(2))
    lex = solve_cascade(h, "lexicographic", ProxsuiteBackend())
    assert lex.status is wbc.cascade.CascadeStatus.LEAST_SQUARES
    assert np.allclose(lex.x, [1.0, 3.0], atol=1e-9)
    gauss = solve_cascade(h, "gauss", ProxsuiteBackend())
    # Prop. 4: level 1 first gives (2, 3); level 0 then moves x0 to 1 at least N-cost: (1, 3)
    assert np.allclose(gauss.x, [1.0, 3.0], atol=1e-9)


def test_unknown_cascade_lists_the_valid_ones() -> None:
    h = Hierarchy([], np.eye(2), np.zeros(2))
    with pytest.raises(wbc.errors.UnknownChoiceError, match=r"gauss.*lexicographic"):
        solve_cascade(h, "strict", ProxsuiteBackend())


def test_hierarchy_saves_and_replays(tmp_path: object, arm: wbc.Robot) -> None:
    rng = np.random.default_rng(2)
    ctrl = build_stack(arm, 3, rng, torque_limits=True)
    q, qd = arm.random_state(rng)
    problem = ctrl.build(q, qd, 0.0)
    path = f"{tmp_path}/tick.npz"
    problem.hierarchy.save(path)
    replay = solve_cascade(Hierarchy.load(path), "gauss", ProxsuiteBackend())
    assert np.allclose(replay.x, ctrl.solve(q, qd, 0.0).u, rtol=1e-9, atol=1e-9)


class _Blurred(wbc.qp.backends.DaqpBackend):
    """DAQP whose answers are moved by 1e-9 (within the tolerance at which a row counts as at its bound)."""

    def solve(self, problem, slot="", start=None):  # type: ignore[no-untyped-def]
        solution = super().solve(problem, slot, start)
        return solution._replace(x=solution.x + 1e-9)


class _OldSignature(wbc.qp.backends.Backend):
    """A user backend written before ``start`` existed: ``solve(problem, slot)`` only."""

    name = "old"

    def __init__(self) -> None:
        self.inner = wbc.qp.backends.DaqpBackend()

    def solve(self, problem, slot=""):  # type: ignore[no-untyped-def]
        return self.inner.solve(problem, slot)


def test_the_answer_is_the_exact_solve_on_the_active_set_not_the_qps(arm: wbc.Robot) -> None:
    """Lexicographic with torque limits, levels in conflict, the limits binding: a QP backend only finds the
    active set, and the answer is the exact solve on it. A backend whose answers are off by 1e-9 (the same
    active set) gives the same torques to 1e-12, and the same residuals; a backend without the ``start``
    argument runs these ticks too."""
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(10):
        seed = int(rng.integers(0, 2**31))
        ctrl = build_stack(arm, 3, np.random.default_rng(seed), cascade="lexicographic", torque_limits=True)
        q, qd = arm.random_state(rng)
        plain = ctrl.solve(q, qd, 0.0)
        if plain.status is not wbc.TickStatus.LEAST_SQUARES or plain.qp_count == 0 or plain.message:
            continue
        checked += 1
        for backend in (_Blurred(), _OldSignature()):
            ctrl.backend = backend
            other = ctrl.solve(q, qd, 0.0)
            assert other.status is wbc.TickStatus.LEAST_SQUARES
            assert np.max(np.abs(other.u - plain.u)) <= 1e-12 * max(1.0, float(np.max(np.abs(plain.u))))
            np.testing.assert_allclose(other.residuals, plain.residuals, rtol=1e-10, atol=1e-10)
        ctrl.backend = wbc.qp.backends.DaqpBackend()
    assert checked >= 3


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 12), st.integers(0, 20), st.integers(0, 2**31 - 1), st.booleans())
def test_the_multipliers_read_off_one_qr_are_min_norms(held: int, extra: int, seed: int, dependent: bool) -> None:
    """The held rows' multipliers: where their system is tall and of full column rank, the one least-squares
    solution by the QR equals :func:`min_norm`'s (to round-off); a dependent row makes it min_norm's own answer."""
    rng = np.random.default_rng(seed)
    k = held + extra
    A = rng.standard_normal((k, held)) * rng.uniform(0.1, 10.0, held)
    if dependent:
        A[:, -1] = A[:, 0]  # two held rows with the same normal: no unique multipliers
    b = rng.standard_normal(k)
    scale = row_scale(A.T)
    reference = min_norm(A, b, scale, null=False)[0]
    mu = _multipliers(A, b, scale)
    if dependent:
        assert np.array_equal(mu, reference)
    else:
        assert np.abs(mu - reference).max() <= 1e-10 * (1.0 + np.abs(reference).max())


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 50), st.integers(0, 2**31 - 1), st.floats(-8.0, 4.0), st.booleans())
def test_one_row_is_solved_in_closed_form_as_the_pseudo_inverse_does(d: int, seed: int, log_size: float,
                                                                    first_zero: bool) -> None:
    """One row ``a . w = b`` (a held row, most ticks): ``w = a^+ b``, and an orthonormal basis of the ``d - 1``
    directions orthogonal to ``a``; a row below ``PINV_RCOND`` of the scale counts as none (rank 0)."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((1, d)) * 10.0**log_size
    if first_zero:
        a[0, 0] = 0.0  # (the reflector's sign at a zero pivot)
    b = rng.standard_normal(1)
    w, rank, N = min_norm(a, b, float(np.abs(a).max()))
    assert rank == 1 and N is not None and N.shape == (d, d - 1)
    want = np.linalg.pinv(a) @ b
    assert np.abs(w - want).max() <= 1e-13 * (1.0 + np.abs(want).max())
    assert np.abs(N.T @ N - np.eye(d - 1)).max() <= 1e-14
    assert np.abs(a @ N).max() <= 1e-14 * np.abs(a).max()
    w, rank, N = min_norm(a, b, 1e12 * float(np.abs(a).max()))  # the row is round-off of the scale
    assert rank == 0 and not w.any() and N is not None and np.array_equal(N, np.eye(d))


def test_on_example_2s_degenerate_stretch_the_steps_end_optimal_in_few_solves_and_rarely_restart() -> None:
    """Under gauss, Example 2's left sole unloads to f_min about t = 1.1-1.4 s, where many of its wrench-cone rows
    meet at one vertex. There every step ends proved optimal (a working set met twice once made the steps
    cycle to their step limit), in fewer than two exact solves per step on average (a released row blocked at
    once by a row outside the working set cost two solves per swap, 3.3 per step, until the multipliers of
    every row at its bound were read at such a vertex, :func:`wbc.qp.active_set._sign_feasible`). Where the
    steps froze a stage, the working set they end with pins the answer only with the frozen rows, so the next
    tick keeps the rows at their bound instead: most such ticks then start from the exact solve with them
    held, not from a QP."""
    import wbc.cascade as cascade_module

    ctrl = wbc.load_stack("talos_balance", {"cascade": "gauss"})
    with np.load("tests/reference/talos_balance.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    frozen_ticks: set[int] = set()
    qp_ticks: set[int] = set()
    stretch_steps = stretch_solves = 0
    tick = 0

    def checked(*args, **kwargs):  # type: ignore[no-untyped-def]
        nonlocal stretch_steps, stretch_solves
        result = polish(*args, **kwargs)
        assert result.optimal, f"tick {tick}: the active-set steps did not prove the answer optimal"
        if result.frozen:
            frozen_ticks.add(tick)
        if tick >= 1100:
            stretch_steps += 1
            stretch_solves += result.solves
        return result

    def counted(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        qp_ticks.add(tick)
        return qp_start(self, *args, **kwargs)

    def started(*args, **kwargs):  # type: ignore[no-untyped-def]  # (a step the level's own start answers)
        nonlocal stretch_steps, stretch_solves
        tried = level_start(*args, **kwargs)
        if tried.proved and tick >= 1100:
            stretch_steps += 1
            stretch_solves += tried.solves
        return tried

    polish, qp_start, level_start = cascade_module.polish, cascade_module._Run._qp_start, cascade_module.level_start
    cascade_module.polish, cascade_module._Run._qp_start = checked, counted  # type: ignore[method-assign]
    cascade_module.level_start = started
    try:
        for tick in range(1400):
            assert ctrl.solve(q[tick], qd[tick], float(t[tick])).status is not wbc.TickStatus.FALLBACK
    finally:
        cascade_module.polish, cascade_module._Run._qp_start = polish, qp_start  # type: ignore[method-assign]
        cascade_module.level_start = level_start
    assert stretch_steps > 600  # the stretch is there: three bounded steps a tick (polished, or the level's start)
    assert stretch_solves < 2 * stretch_steps
    after_frozen = {k + 1 for k in frozen_ticks} - {1400}
    assert len(after_frozen) >= 5  # (313 ticks froze a stage when rows swapped at the vertex, 9 now)
    assert len(after_frozen & qp_ticks) < 0.5 * len(after_frozen)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 6), st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_at_a_degenerate_optimal_vertex_the_steps_prove_it_without_swapping_rows(d: int, extra: int, seed: int) -> None:
    """``d + extra`` rows meet at the optimum ``z*`` of a least-squares stage, more than its ``d`` dimensions, and
    its gradient is a random non-negative combination of their normals (the KKT conditions, by construction). The
    working set starts with ``d`` of them, whose own multipliers may pull one off its bound: released, it would
    be blocked at once by a row outside the set, one exact solve per swap. The steps must prove ``z*`` optimal
    from the multipliers of every row at its bound, in the first solve, and return it."""
    rng = np.random.default_rng(seed)
    m = d + extra
    z_star = rng.standard_normal(d)
    A = rng.standard_normal((m, d))  # upper bounds A z <= A z*, all at their bound at z*
    lam = rng.uniform(0.1, 2.0, m) * (rng.random(m) < 0.6)
    g = -A.T @ lam  # stationarity: g + A^T lam = 0, lam >= 0
    D = rng.standard_normal((d + 3, d))  # full column rank: one minimiser
    r = D @ z_star - D @ np.linalg.solve(D.T @ D, g)  # D^T (D z* - r) = g
    lo, hi = np.full(m, -1e20), A @ z_star
    working = np.zeros(m, dtype=np.int8)
    working[rng.permutation(m)[:d]] = 1  # (independent with probability 1)
    result = polish(Reduction(np.zeros(d), np.eye(d)), [(D, r)], A, lo, hi, z_star.copy(), working, 50,
                    lambda: None, False, (), row_norms(A))
    assert result.optimal
    assert np.abs(result.z - z_star).max() <= 1e-9 * (1.0 + np.abs(z_star).max())
    assert result.solves == 1


@settings(max_examples=80, deadline=None)
@given(st.integers(2, 6), st.integers(2, 10), st.integers(0, 2**31 - 1))
def test_the_steps_answer_does_not_depend_on_the_scale_of_a_bound_row(d: int, m: int, seed: int) -> None:
    """``s_i lo_i <= s_i C_i z <= s_i hi_i`` is the same set for any ``s_i > 0``, so the steps must end at the
    same point whatever the rows' scales (here 1 to 1e6, as the rows of a floating base's wrench cones and
    torque limits differ: a multiplier then shrinks by as much, and a pull measured in the row's own units
    would be taken for round-off on a large row). (Not below 1: the feasibility tests are relative to
    ``1 + |C_i z|``, absolute for a tiny row.)"""
    rng = np.random.default_rng(seed)
    z0 = rng.standard_normal(d)
    C = rng.standard_normal((m, d))
    lo, hi = C @ z0 - rng.uniform(0.05, 1.0, m), C @ z0 + rng.uniform(0.05, 1.0, m)
    D = rng.standard_normal((d + 2, d))
    r = D @ (z0 + 3.0 * rng.standard_normal(d))  # its unconstrained minimum lies outside the bounds
    answers = []
    for scale in (np.ones(m), 10.0 ** rng.uniform(0, 6, m)):
        Cs, los, his = C * scale[:, None], lo * scale, hi * scale
        result = polish(Reduction(np.zeros(d), np.eye(d)), [(D, r)], Cs, los, his, z0.copy(),
                        np.zeros(m, dtype=np.int8), 100, lambda: None, False, (), row_norms(Cs))
        assert result.optimal
        answers.append(result.z)
    assert np.abs(answers[0] - answers[1]).max() <= 1e-8 * (1.0 + np.abs(answers[0]).max())


def test_on_example_2s_degenerate_stretch_every_step_is_at_its_first_stages_minimum() -> None:
    """Where many wrench-cone rows meet at one vertex (gauss Example 2, t = 1.1-1.4 s), every cascade step's first
    stage ends at the minimum an interior-point solve of it finds (to 1e-10). A held row of a large norm (the
    rows' norms differ 14x here) has a small multiplier: measured in its row's units, a real pull was once taken
    for round-off there, and steps stopped up to 9e-9 above the minimum, their answers 0.07 N m apart by the
    start."""
    import wbc.cascade as cascade_module

    ctrl = wbc.load_stack("talos_balance", {"cascade": "gauss"})
    with np.load("tests/reference/talos_balance.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    polish_steps = cascade_module.polish
    excess: list[float] = []
    tick = 0

    def compared(reduction, stages, C, lo, hi, *args):  # type: ignore[no-untyped-def]
        result = polish_steps(reduction, stages, C, lo, hi, *args)
        if tick >= 1100 and tick % 2 == 0 and stages:
            D, r = stages[0]
            x, _ = bounded_least_squares(D, r, C, lo, hi, regularization=1e-14)  # (its last x, solved or not)
            minimum = float(np.linalg.norm(D @ x - r))
            excess.append((float(np.linalg.norm(D @ result.z - r)) - minimum) / (1.0 + minimum))
        return result

    def started(E, e, B, x0, C, lo, hi, *args):  # type: ignore[no-untyped-def]  # (a step the level's start answers)
        tried = level_start(E, e, B, x0, C, lo, hi, *args)
        if tried.proved and tick >= 1100 and tick % 2 == 0:
            cx = C @ x0
            x, _ = bounded_least_squares(tried.D, tried.r, C @ B, lo - cx, hi - cx, regularization=1e-14)
            minimum = float(np.linalg.norm(tried.D @ x - tried.r))
            excess.append((float(np.linalg.norm(tried.D @ tried.z - tried.r)) - minimum) / (1.0 + minimum))
        return tried

    level_start = cascade_module.level_start
    cascade_module.polish, cascade_module.level_start = compared, started
    try:
        for tick in range(1400):
            ctrl.solve(q[tick], qd[tick], float(t[tick]))
    finally:
        cascade_module.polish, cascade_module.level_start = polish_steps, level_start
    assert len(excess) > 300  # three bounded steps on every other tick (polished, or the level's start)
    assert max(excess) <= 1e-10, sorted(excess)[-3:]


@pytest.mark.parametrize("cascade", ["lexicographic", "gauss"])
def test_a_bound_that_comes_to_bind_joins_the_held_start_instead_of_a_qp_start(cascade: str) -> None:
    """A tick's exact answer with the last tick's working set held most often passes one bound that has come to
    bind since (on Example 2's stretch at f_min, one row by 5e-4); held too, it gives the start at the cost of one
    exact solve, where a QP start (and the active-set steps from its guess, up to 16 solves) followed before. So
    does the unconstrained answer's with the rows it passes held, where no working set was kept. Of Example 2's
    2000 recorded ticks, 61 (lexicographic) and 84 (gauss) took a QP start; no more than 10 may now."""
    import wbc.cascade as cascade_module

    ctrl = wbc.load_stack("talos_balance", {"cascade": cascade})
    with np.load("tests/reference/talos_balance.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    qp_start = cascade_module._Run._qp_start
    starts = 0

    def counted(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        nonlocal starts
        starts += 1
        return qp_start(self, *args, **kwargs)

    cascade_module._Run._qp_start = counted  # type: ignore[method-assign]
    try:
        for k in range(t.size):
            assert ctrl.solve(q[k], qd[k], float(t[k])).status is not wbc.TickStatus.FALLBACK
    finally:
        cascade_module._Run._qp_start = qp_start  # type: ignore[method-assign]
    assert t.size == 2000
    assert starts <= 10, starts


@pytest.mark.parametrize("cascade", ["lexicographic", "gauss"])
def test_a_floating_tick_read_through_its_linear_term_solves_as_with_its_reference(cascade: str) -> None:
    """A floating-base tick hands the cascade ``W x1`` (:attr:`Hierarchy.linear`), not ``x1``: the hard set's
    ``x0`` is then read without a solve with ``W`` (conditioned as ``1 / REGULARIZATION``). On Example 2's
    recorded states, that answer equals the one from the reference solved as before (``W x1 = linear`` by
    Cholesky) to 1e-10 of its size; the reference, read later, solves ``W x1 = linear`` once."""
    ctrl = wbc.load_stack("talos_balance", {"cascade": cascade})
    with np.load("tests/reference/talos_balance.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    for k in range(0, t.size, 97):
        h = ctrl.build(q[k], qd[k], float(t[k])).hierarchy
        assert h.given_reference is None and h.linear is not None
        x = solve_cascade(h, cascade, ctrl.backend).x
        given = Hierarchy(h.levels, h.cost, np.linalg.solve(h.cost, h.linear), h.equality, h.inequality,
                          h.cost_factor, h.bound_every_level)
        x_given = solve_cascade(given, cascade, ctrl.backend).x
        assert np.abs(x - x_given).max() <= 1e-10 * (1.0 + np.abs(x_given).max()), k
        assert np.abs(h.cost @ h.reference - h.linear).max() <= 1e-9 * (1.0 + np.abs(h.linear).max())
        assert h.given_reference is h.reference  # solved once
