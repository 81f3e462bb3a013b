"""What priority means: gauss (Prop. 4) versus lexicographic, on compatible and conflicting tasks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import build_stack, end_effector
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc.cascade import Hierarchy, Level, solve_cascade
from wbc.qp.active_set import _multipliers
from wbc.qp.backends import ProxsuiteBackend
from wbc.qp.nullspace import min_norm, row_scale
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


def test_after_a_frozen_polish_the_next_tick_starts_from_its_bound_rows_without_a_cycle() -> None:
    """Under gauss, Example 2's left sole unloads to f_min about t = 1.1-1.4 s, where many of its wrench-cone rows
    meet at one vertex and the active-set steps freeze a stage. The working set they end with pins the answer
    only with the frozen rows, so the next tick keeps the rows at their bound instead: most such ticks then
    start from the exact solve with them held, not from a QP (every one of them took a QP start before), and
    the steps from there end proved optimal (a working set met twice once made them cycle to their step
    limit)."""
    import wbc.cascade as cascade_module

    ctrl = wbc.load_stack("talos_balance", {"cascade": "gauss"})
    with np.load("tests/reference/talos_balance.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    polish, qp_start = cascade_module.polish, cascade_module._Run._qp_start
    frozen_ticks: set[int] = set()
    qp_ticks: set[int] = set()
    tick = 0

    def checked(*args, **kwargs):  # type: ignore[no-untyped-def]
        result = polish(*args, **kwargs)
        assert result.optimal, f"tick {tick}: the active-set steps did not prove the answer optimal"
        if result.frozen:
            frozen_ticks.add(tick)
        return result

    def counted(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        qp_ticks.add(tick)
        return qp_start(self, *args, **kwargs)

    cascade_module.polish, cascade_module._Run._qp_start = checked, counted  # type: ignore[method-assign]
    try:
        for tick in range(1400):
            assert ctrl.solve(q[tick], qd[tick], float(t[tick])).status is not wbc.TickStatus.FALLBACK
    finally:
        cascade_module.polish, cascade_module._Run._qp_start = polish, qp_start  # type: ignore[method-assign]
    after_frozen = {k + 1 for k in frozen_ticks} - {1400}
    assert len(after_frozen) > 100  # the stretch is there
    assert len(after_frozen & qp_ticks) < 0.5 * len(after_frozen)
