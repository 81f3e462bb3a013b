"""Reliability (#16): least-squares levels at their true minimum, the same answer every time and whatever the
order of the rows, and bad input a wbc error with nothing changed."""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from conftest import bounded_least_squares
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import wbc
from wbc.cascade import Hierarchy, Level, solve_cascade
from wbc.cli import main
from wbc.config import shipped_stacks, tasks_dir

REFERENCE = Path(__file__).parent / "reference"


def relative_gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))


def recorded_states(name: str, n: int, noise: float = 0.0, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """``n`` states of the stack's recorded closed loop (tests/reference; joint speeds below 20 rad/s), joints
    perturbed by ``noise`` [rad] and speeds by ``5 noise`` [rad/s] (a start away from rest)."""
    with np.load(REFERENCE / f"{name}.npz") as ref:
        t, q, qd = ref["t"], ref["q"], ref["qd"]
    calm = np.max(np.abs(qd), axis=1) < 20.0  # talos_arm_eight_I's recorded loop diverges at its end
    t, q, qd = t[calm], q[calm], qd[calm]
    rng = np.random.default_rng(seed)
    out = []
    for k in np.linspace(0, t.size - 1, n).astype(int):
        qk, qdk = q[k].copy(), qd[k].copy()
        first = 7 if qk.size != qdk.size else 0
        qk[first:] += rng.uniform(-noise, noise, qk.size - first)
        qdk += rng.normal(size=qdk.size) * 5 * noise
        out.append((qk, qdk, float(t[k])))
    return out


# -- the same answer every time ----------------------------------------------------------------------------------

DETERMINISM = [("talos_balance", "lexicographic"), ("talos_balance", "gauss"), ("talos_stand", "gauss"),
               ("talos_stand", "lexicographic"), ("panda_three_levels", "lexicographic"),
               ("panda_eight_M-1", "gauss"), ("talos_arm_eight_I", "gauss")]


@pytest.mark.parametrize("run", range(3))
@pytest.mark.parametrize("name, cascade", DETERMINISM)
def test_fresh_controllers_agree_on_the_same_state_sequence(name: str, cascade: str, run: int) -> None:
    """5 fresh controllers fed the same sequence of states (the recorded loop, perturbed: 0.02 rad, 0.1 rad/s)
    give torques equal to 1e-9 relative, at solved and least-squares ticks alike (3 runs: a flaky answer shows)."""
    states = recorded_states(name, 200 if name.startswith("talos_b") or name == "talos_stand" else 400, 0.02,
                             seed=run)
    controllers = [wbc.load_stack(name, overrides={"cascade": cascade}) for _ in range(5)]
    worst, least_squares = 0.0, 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wbc.errors.FallbackWarning)
        for q, qd, t in states:
            results = [c.solve(q, qd, t) for c in controllers]
            least_squares += results[0].status is wbc.TickStatus.LEAST_SQUARES
            for r in results[1:]:
                assert r.status is results[0].status
                worst = max(worst, relative_gap(r.u, results[0].u))
    assert worst <= 1e-9, (worst, least_squares)


def _permuted(name: str, seed: int) -> wbc.Controller:
    """The stack with its contacts listed in the other order and the tasks of every level shuffled."""
    spec = wbc.dump_stack(wbc.load_stack(name))
    rng = np.random.default_rng(seed)
    spec["contacts"] = list(reversed(spec.get("contacts", [])))
    spec["stack"] = [[level[i] for i in rng.permutation(len(level))] for level in spec["stack"]]
    return wbc.load_stack(spec)


def round_off_floor(ctrl: wbc.Controller, q: np.ndarray, qd: np.ndarray, t: float, rng: np.random.Generator) -> float:
    """How far the torques of one tick move when only the rows of its hierarchy are shuffled (the same problem,
    the same bases): the round-off of this problem's answer, largest of three shuffles."""
    problem = ctrl.build(q, qd, t)
    h = problem.hierarchy

    def torques(x: np.ndarray) -> np.ndarray:
        return x if problem.layout is None else problem.layout.tau(x)

    base = torques(solve_cascade(h, ctrl.cascade, ctrl.backend).x)
    gap = 0.0
    for _ in range(3):
        levels = [Level(lv.E[p], lv.e[p]) for lv in h.levels for p in [rng.permutation(lv.e.size)]]
        inequality = None
        if h.inequality is not None:
            p = rng.permutation(h.inequality[1].size)
            inequality = (h.inequality[0][p], h.inequality[1][p], h.inequality[2][p])
        shuffled = dataclasses.replace(h, levels=levels, inequality=inequality)
        gap = max(gap, relative_gap(torques(solve_cascade(shuffled, ctrl.cascade, ctrl.backend).x), base))
    return gap


@pytest.mark.parametrize("name", ["talos_stand", "talos_balance", "talos_balance_M-1", "panda_three_levels"])
def test_the_order_of_contacts_and_tasks_changes_nothing(name: str) -> None:
    """Contacts in the other order, the tasks of each level shuffled: no torque moves by more than 1e-8
    relative, at solved and least-squares ticks (#16 saw 5.6 % on talos_stand). Every Talos stack here has
    least-squares ticks on these states; the arm's are all solved.

    1e-8 is beyond float64 on an ill-conditioned tick: on Example 2 at t = 1.761 a posture level keeps a
    direction of 2e-8 of its size, and shuffling the rows of the same problem alone moves the torques by up
    to 2.7e-9 (the contacts' order: 1.2e-8). Where that round-off floor exceeds 1e-9, the order may move the
    torques by 10 floors, no more; at most 2 % of the ticks may be such."""
    plain, permuted = wbc.load_stack(name), _permuted(name, 1)
    rng = np.random.default_rng(5)
    statuses: set[str] = set()
    ticks = ill_conditioned = 0
    for q, qd, t in recorded_states(name, 60, 0.02):
        a, b = plain.solve(q, qd, t), permuted.solve(q, qd, t)
        statuses.add(a.status.value)
        ticks += 1
        gap = relative_gap(b.u, a.u)
        if gap <= 1e-8:
            continue
        floor = round_off_floor(plain, q, qd, t, rng)
        assert floor > 1e-9 and gap <= 10 * floor, (t, gap, floor, a.status, a.message, b.message)
        ill_conditioned += 1
    assert ill_conditioned <= 0.02 * ticks, ill_conditioned
    assert ("least_squares" in statuses) == name.startswith("talos"), statuses


# -- least-squares levels at their minimum ----------------------------------------------------------------------

def assert_feasible(h: Hierarchy, x: np.ndarray) -> None:
    """``x`` meets the hard equality and the inequalities of ``h``, each row to 1e-9 of ``1 +`` the size of its
    terms ``|C_i| |x|`` (round-off in evaluating the row reaches that)."""
    C, lo, hi = h.inequality  # type: ignore[misc]
    cx = C @ x
    tol = 1e-9 * (1.0 + np.linalg.norm(C, axis=1) * np.linalg.norm(x))
    assert np.all(cx >= lo - tol) and np.all(cx <= hi + tol)
    if h.equality is not None:
        E, e = h.equality
        assert np.all(np.abs(E @ x - e) <= 1e-9 * (1.0 + np.linalg.norm(E, axis=1) * np.linalg.norm(x)))


def reference_residuals(h: Hierarchy) -> np.ndarray:
    """Each level's minimal residual, stage by stage, by Clarabel (an interior-point solver, independent of the
    active-set path under test) at tight tolerance: a level met is held at its target, one that is not at its
    value (its independent rows)."""
    kept_rows, kept_values, residuals = [], [], []
    C, lo, hi = h.inequality  # type: ignore[misc]
    for level in h.levels:
        A = [h.equality.E, *kept_rows] if h.equality is not None else kept_rows
        b = [h.equality.e, *kept_values] if h.equality is not None else kept_values
        solved = False
        for tol in (1e-10, 1e-9, 1e-8):
            for extra in ({"equilibrate_enable": False}, {"static_regularization_constant": 1e-7}, {}):
                x, solved = bounded_least_squares(level.E, level.e, C, lo, hi,
                                                  (np.vstack(A), np.concatenate(b)) if A else None, tol, **extra)
                if solved:
                    break
            if solved:
                break
        assert solved, "the reference solver failed"
        residual = float(np.linalg.norm(level.E @ x - level.e))
        residuals.append(residual)
        _, R, pivots = scipy.linalg.qr(level.E.T, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
        keep = np.sort(pivots[: int(np.sum(diag > 1e-9 * diag[0]))]) if diag.size and diag[0] > 0 else []
        met = residual < 1e-7 * (1.0 + float(np.linalg.norm(level.e)))
        kept_rows.append(level.E[keep])
        kept_values.append(level.e[keep] if met else level.E[keep] @ x)
    return np.array(residuals)


@pytest.mark.parametrize("name, noise, states, least_squares", [
    ("talos_stand", 0.02, 400, 80), ("talos_balance", 0.0, 70, 65), ("talos_balance", 0.01, 70, 65)])
def test_least_squares_levels_are_at_their_minimum(name: str, noise: float, states: int, least_squares: int) -> None:
    """On least-squares ticks of talos_stand from perturbed starts (#16: the level-0 residual was 0.2570 or
    0.2655 by the order of the contacts, OSQP reached 0.2365) and of Example 2, every level's residual is
    within 1e-6 relative of the reference's (a level met: within 1e-6 of its size), level by level. Where the
    answer beats the reference on a level by more than that (an interior-point solver on these ill-conditioned
    problems stops short), the answer must be feasible, and the levels below are not compared (the
    reference's are conditional on its worse level)."""
    ctrl = wbc.load_stack(name)
    checked = beaten = 0
    for q, qd, t in recorded_states(name, states, noise, seed=3):
        problem = ctrl.build(q, qd, t)
        result = ctrl.solve_problem(problem)
        h = problem.hierarchy
        if result.status is not wbc.TickStatus.LEAST_SQUARES or h.inequality is None:
            continue
        checked += 1
        reference = reference_residuals(h)
        for level, ours, theirs in zip(h.levels, result.residuals, reference, strict=True):
            tol = max(1e-6 * theirs, 1e-6 * (1.0 + float(np.linalg.norm(level.e))))
            assert ours <= theirs + tol, (t, result.residuals, reference, result.message)
            if ours < theirs - tol:
                beaten += 1
                again = solve_cascade(h, ctrl.cascade, ctrl.backend)
                np.testing.assert_allclose(again.residuals, result.residuals, rtol=1e-9, atol=1e-12)
                assert_feasible(h, again.x)
                break
    assert checked >= least_squares, checked  # 210 least-squares ticks in all


# -- never NaN, and a rejected call changes nothing --------------------------------------------------------------

@pytest.mark.parametrize("where", ["base position", "joint speeds"])
def test_a_state_whose_dynamics_overflow_is_rejected_not_nan(where: str) -> None:
    """A far-off position, or speeds whose C qd overflows in its square (a diverged simulation's state): the
    error, and no RuntimeWarning before it."""
    ctrl = wbc.load_stack("talos_stand")
    q, qd = ctrl.robot.q_rest.copy(), np.zeros(ctrl.robot.nv)
    if where == "base position":
        q[:3] = 1e200
    else:
        qd[6:] = 1e100  # (C qd ~ 1e200: finite, its square not)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(wbc.errors.StateOverflow, match="overflow"):
            ctrl.tick(q, qd, 0.0)


@pytest.mark.parametrize("norm", [0.0, 1e-300, 2.0, 1.001])
def test_a_quaternion_that_is_not_unit_is_rejected(norm: float) -> None:
    ctrl = wbc.load_stack("talos_stand")
    q = ctrl.robot.q_rest.copy()
    q[3:7] *= norm
    with pytest.raises(wbc.errors.InvalidState, match=r"q\[3:7\], the base quaternion"):
        ctrl.tick(q, np.zeros(ctrl.robot.nv), 0.0)
    q = ctrl.robot.q_rest.copy()
    q[3:7] *= 1 + 1e-9  # a state estimator's round-off: normalised
    np.testing.assert_allclose(ctrl.tick(q, np.zeros(ctrl.robot.nv), 0.0),
                               wbc.load_stack("talos_stand").tick(ctrl.robot.q_rest, np.zeros(ctrl.robot.nv), 0.0),
                               rtol=1e-7, atol=1e-7)


def test_a_rejected_pose_target_keeps_the_old_one() -> None:
    """#16: a rejected set_target((position, bad_rotation)) still applied the position."""
    ctrl, fresh = wbc.load_stack("talos_stand"), wbc.load_stack("talos_stand")
    pose = ctrl.task("pelvis")
    with pytest.raises(wbc.errors.WbcError):
        pose.set_target((np.array([0.3, 0.0, 1.0]), np.ones((3, 3))))  # type: ignore[attr-defined]
    q, qd = ctrl.robot.standing_start(), np.zeros(ctrl.robot.nv)
    np.testing.assert_array_equal(ctrl.tick(q, qd, 0.0), fresh.tick(q, qd, 0.0))


BAD_CALLS = {
    "q as text": lambda c: c.tick("q", c.robot.q_rest, 0.0),
    "ragged q": lambda c: c.tick([[1.0, 2.0], [3.0]], np.zeros(c.robot.nv), 0.0),
    "q as a mapping": lambda c: c.tick({"q": 1}, np.zeros(c.robot.nv), 0.0),
    "object q": lambda c: c.tick(np.array([object()] * c.robot.nq), np.zeros(c.robot.nv), 0.0),
    "t None": lambda c: c.tick(c.robot.q_rest, np.zeros(c.robot.nv), None),
    "t text": lambda c: c.tick(c.robot.q_rest, np.zeros(c.robot.nv), "0"),
    "t array": lambda c: c.tick(c.robot.q_rest, np.zeros(c.robot.nv), np.zeros(3)),
    "t inf": lambda c: c.tick(c.robot.q_rest, np.zeros(c.robot.nv), math.inf),
    "target text": lambda c: c.task(c.entries[0].name).set_target("high"),
    "target mapping": lambda c: c.task(c.entries[0].name).set_target({"x": 1.0}),
    "target too short": lambda c: c.task(c.entries[0].name).set_target([1.0]),
    "unknown task": lambda c: c.disable("nothing"),
    "weight zero": lambda c: c.add_task(wbc.tasks.Posture(c.robot.q_rest[-c.robot.nu:], 1.0, 1.0), weight=0.0),
    "level negative": lambda c: c.add_task(wbc.tasks.Posture(c.robot.q_rest[-c.robot.nu:], 1.0, 1.0), level=-1),
    "joint twice": lambda c: c.add_task(wbc.tasks.Posture([0.1, 0.1], 1.0, 1.0,
                                                          joints=[c.robot.joint_names[0]] * 2)),
    "ramp at NaN": lambda c: c.remove_contact(next(iter(c.contacts)), t=math.nan, duration=0.1),
    "ramp at inf": lambda c: c.remove_contact(next(iter(c.contacts)), t=math.inf, duration=0.1),
    "ramp time text": lambda c: c.remove_contact(next(iter(c.contacts)), t="soon", duration=0.1),
    "contact twice": lambda c: c.add_contact(next(iter(c.contacts.values())), name=next(iter(c.contacts))),
}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stack=st.sampled_from(["talos_stand", "panda_three_levels", "talos_balance"]),
       calls=st.lists(st.sampled_from(sorted(BAD_CALLS)), min_size=1, max_size=4),
       k=st.integers(0, 40), scale=st.sampled_from([0.0, 0.02, 0.1, 1.0]))
def test_rejected_calls_are_wbc_errors_and_change_nothing(stack: str, calls: list[str], k: int, scale: float) -> None:
    """Random sequences of bad live calls (the #16 list) on random shipped stacks, from states near their
    recorded loop: every call raises a wbc.errors class, and the next tick equals a fresh controller's on the
    same state to 1e-12, its torques finite."""
    ctrl = wbc.load_stack(stack)
    if not ctrl.contacts:
        calls = [c for c in calls if "ramp" not in c and "contact" not in c] or ["unknown task"]
    for call in calls:
        with pytest.raises(wbc.errors.WbcError):
            BAD_CALLS[call](ctrl)
    q, qd, t = recorded_states(stack, 41, scale, seed=k)[k]
    u = ctrl.tick(q, qd, t)
    assert np.all(np.isfinite(u))
    np.testing.assert_allclose(u, wbc.load_stack(stack).tick(q, qd, t), rtol=1e-12, atol=1e-12)


def test_native_code_prints_nothing(capfd: pytest.CaptureFixture[str]) -> None:
    """A stack through hard ticks (binding limits, a contact ramp at an odd time, far targets): nothing on
    stdout or stderr, native code included."""
    ctrl = wbc.load_stack("talos_balance")
    ctrl.task("sway").set_target(np.array([0.0, 0.5, 0.9]))  # type: ignore[attr-defined]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wbc.errors.FallbackWarning)
        for q, qd, t in recorded_states("talos_balance", 30, 0.05):
            ctrl.solve(q, qd, t)
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


# -- mutated stack files ------------------------------------------------------------------------------------------

def _mutations(text: str, rng: np.random.Generator) -> list[str]:
    lines = text.splitlines(keepends=True)
    i = int(rng.integers(0, len(lines)))
    numbers = [(m.start(), m.end()) for m in __import__("re").finditer(r"\b\d+(\.\d+)?\b", text)]
    out = [
        "".join(lines[: len(lines) // 2]),  # truncated
        text.replace("  ", "\t", 1),  # a tab
        text.replace(": ", ": null\n#", 1),  # a null
        "".join([*lines[:i], lines[i], lines[i], *lines[i + 1:]]),  # a duplicated line
        __import__("re").sub(r"type: (\w+)", r"type: [\1]", text, count=1),  # a type as a list
        __import__("re").sub(r"type: (\w+)", r"type: {\1: 1}", text, count=1),  # a type as a mapping
        text.replace("\n", "\x00\n", 1),  # a NUL byte
    ]
    if numbers:
        a, b = numbers[int(rng.integers(0, len(numbers)))]
        out.append(text[:a] + "1" + "0" * 400 + text[b:])  # an integer too large for a float
        out.append(text[:a] + "-" + text[a:b] + text[b:])  # a sign flipped
        out.append(text[:a] + "nan" + text[b:])
    return out


@pytest.mark.parametrize("name", shipped_stacks())
def test_mutated_stack_files_exit_0_or_2_never_a_traceback(name: str, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """At least 200 mutations over the shipped files (truncation, tabs, nulls, duplicated lines, types as lists
    or mappings, NUL bytes, 400-digit integers, flipped signs, NaN): wbc validate exits 0 or 2 with at most one
    paragraph, never a traceback."""
    text = (tasks_dir() / f"{name}.yaml").read_text()
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    mutants = _mutations(text, rng) + _mutations(text, rng)
    assert len(mutants) * len(shipped_stacks()) >= 200
    for i, mutant in enumerate(mutants):
        path = tmp_path / f"m{i}.yaml"
        path.write_bytes(mutant.encode("utf-8", "replace"))
        code = main(["validate", str(path)])
        err = capsys.readouterr().err
        assert code in (0, 2), (mutant, err)
        assert "Traceback" not in err and err.count("\n") <= 1, err
