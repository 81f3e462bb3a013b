"""The floating base's kernels (wbc.qp.compiled_floating: the assembly and the inequality rows, the hard rows'
reduction and its minimiser, the held start of one level or several, the proof of its answer, the two in one call,
with a step's work in z before it, a step without a held start, the active-set steps' ratio test, held answer,
reading of the pull, rows at their bounds, independent rows and a null space's complement) are the numpy path's
bit for bit, on random floating bases, random hard rows, held rows and levels, and in closed loop on Talos; and so
is every product they make with numpy's own BLAS (wbc.qp.numpy_blas), whatever the shapes (zeros and ones among
them) and the operands' layouts, and every row norm (numpy's einsum's sums, emulated). Bit for bit is compared as
bytes (signed zeros too)."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
import wbc.floating as floating
from wbc.cascade import _passed, _within
from wbc.qp import active_set, kernels, nullspace
from wbc.qp.active_set import held_rows
from wbc.tasks import RestPosture
from wbc.tolerances import LEVEL_MET

pytest.importorskip("numba")
numpy_blas = pytest.importorskip("wbc.qp.numpy_blas", reason="numpy's own BLAS is not a wheel's here")

LAYOUTS = ["C", "F", "block", "transposed block", "every other"]
"""how an operand lies in memory: its own C or Fortran array, a block of a larger C array (rows of a larger
stride), the transpose of such a block, and every other entry of a larger array (neither axis contiguous)"""


def laid_out(X: np.ndarray, layout: str, rng: np.random.Generator) -> np.ndarray:
    """``X`` (2-D) as ``layout`` lays it out (the same values)."""
    m, n = X.shape
    if layout == "C":
        return X.copy()
    if layout == "F":
        return np.asfortranarray(X)
    if layout == "block":
        big = rng.standard_normal((m + 3, n + 5))
        big[1 : 1 + m, 2 : 2 + n] = X
        return big[1 : 1 + m, 2 : 2 + n]
    if layout == "transposed block":
        big = rng.standard_normal((n + 4, m + 2))
        big[:n, 1 : 1 + m] = X.T
        return big[:n, 1 : 1 + m].T
    big = rng.standard_normal((2 * m, 2 * n))
    big[::2, ::2] = X
    return big[::2, ::2]


def readable(A: np.ndarray) -> bool:
    """Whether BLAS reads ``A`` as it lies (numpy's ``is_blasable2d``, by rows or by columns)."""
    def along(s1: int, s2: int, d2: int) -> bool:
        return s2 == 8 and s1 % 8 == 0 and s1 // 8 >= d2
    return along(A.strides[0], A.strides[1], A.shape[1]) or along(A.strides[1], A.strides[0], A.shape[0])


DIMENSIONS = st.sampled_from([0, 1, 2, 3, 7, 32, 50])


@given(seed=st.integers(0, 10**6), m=DIMENSIONS, n=DIMENSIONS, p=DIMENSIONS, a=st.sampled_from(LAYOUTS),
       b=st.sampled_from(LAYOUTS))
@settings(max_examples=300, deadline=None)
def test_the_products_are_numpys_bit_for_bit(seed: int, m: int, n: int, p: int, a: str, b: str) -> None:
    rng = np.random.default_rng(seed)
    A, B = laid_out(rng.standard_normal((m, n)), a, rng), laid_out(rng.standard_normal((n, p)), b, rng)
    C = np.full((m, p), np.nan)
    if numpy_blas.matmul(A, B, C):
        assert C.tobytes() == (A @ B).tobytes()
    else:  # numpy's own copy first: left to numpy, and only there
        assert m > 1 and n > 1 and p > 1 and not (readable(A) and readable(B))
    for X, Y in ((A, A.T), (A.T, A)):  # dsyrk, where the two are one memory
        out = np.full((X.shape[0], Y.shape[1]), np.nan)
        if numpy_blas.matmul(X, Y, out):
            assert out.tobytes() == (X @ Y).tobytes()
    for x in (rng.standard_normal(n), rng.standard_normal(2 * n)[::2], rng.standard_normal(n)[::-1]):
        y = np.full(m, np.nan)
        numpy_blas.matvec(A, x, y)
        assert y.tobytes() == (A @ x).tobytes()
        assert numpy_blas.dot(x, x[::-1]) == x @ x[::-1]


def random_base(seed: int, nu: int, points: int, soles: int, metric: str, carry: bool, resting: int
                ) -> tuple[tuple[object, ...], np.ndarray]:
    """The arguments of :func:`wbc.floating.numpy_assembly` for a random base of ``nu`` joints on ``points`` point
    contacts (3 forces each) and ``soles`` soles (6 each), ``resting`` of them ramped out (weight 0), and the metric
    ``metric`` (its layout, or "strided": every other entry of a larger array, which numpy copies)."""
    rng = np.random.default_rng(seed)
    nv = 6 + nu
    root = rng.standard_normal((nv, nv))
    M = root @ root.T + nv * np.eye(nv)
    nf = 3 * points + 6 * soles
    Jc = rng.standard_normal((nf, nv))
    Jc[rng.random((nf, nv)) < 0.3] = 0.0  # (as a Jacobian's joints off the chain: -0.0 in the torque map T)
    weights = rng.uniform(0.1, 1.0, nf)
    if nf:
        weights[: min(resting * 3, nf)] = 0.0
    root_u = rng.standard_normal((nu, nu))
    N = root_u @ root_u.T + np.eye(nu)
    if metric == "diagonal":
        N = np.diag(rng.uniform(0.1, 2.0, nu))
    elif metric == "F":
        N = np.asfortranarray(N)
    elif metric == "block":
        N = laid_out(N, "block", rng)
    elif metric == "strided":
        N = laid_out(N, "every other", rng)
    h = rng.standard_normal(nv) * 50.0
    return (M, h, Jc, rng.standard_normal(nf), N, rng.standard_normal(nu) * 10.0, weights, nu, carry), N


@given(seed=st.integers(0, 10**6), nu=st.sampled_from([1, 2, 7, 12, 32]), points=st.integers(0, 4),
       soles=st.integers(0, 2), metric=st.sampled_from(["C", "F", "diagonal", "block", "strided"]),
       carry=st.booleans(), resting=st.integers(0, 2))
@settings(max_examples=300, deadline=None)
def test_the_compiled_assembly_is_numpys_bit_for_bit(seed: int, nu: int, points: int, soles: int, metric: str,
                                                     carry: bool, resting: int) -> None:
    """Every output equal (``f_0``, ``T``, ``t_0``, ``E``, ``e``, the cost and its linear term), with the support's
    least-squares share (one or two points cannot carry a base's wrench), ramped-out contacts, no contact at all,
    and a metric numpy copies before its product (the numpy path runs there: the kernel says so)."""
    args, N = random_base(seed, nu, points, soles, metric, carry, resting)
    compiled = kernels.floating_kernels()
    assert compiled is not None
    M, h, Jc, drift, _, tau1, weights, _, _ = args
    nv, nf = M.shape[0], Jc.shape[0]
    n = nv + nf
    out = floating.Assembly(np.empty(nf), np.empty((nu, n)), np.empty(nu), np.empty((6 + nf, n)), np.empty(6 + nf),
                            np.empty((n, n)), np.empty(n))
    answer = compiled.assemble(M, h, Jc, drift, N, tau1, weights, nu, carry, False, *out)
    if answer == compiled.LEAST_SQUARES:
        out.static_forces[:] = floating.static_share(Jc[:, :6], h[:6], weights)
        answer = compiled.assemble(M, h, Jc, drift, N, tau1, weights, nu, carry, True, *out)
    assert (answer == compiled.NOT_BLASABLE) is (metric == "strided" and nu > 1)
    got, want = floating.assembly(*args), floating.numpy_assembly(*args)
    for name, a, b in zip(floating.Assembly._fields, got, want, strict=True):
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name


@given(seed=st.integers(0, 10**6), sizes=st.lists(st.integers(1, 12), min_size=1, max_size=4),
       weights=st.lists(st.sampled_from([1.0, 1e-3, 0.5, 4.0, 1e-8]), min_size=4, max_size=4),
       layout=st.sampled_from(["C", "F", "view"]))
@settings(max_examples=200, deadline=None)
def test_a_level_is_padded_as_numpy_pads_it_bit_for_bit(seed: int, sizes: list[int], weights: list[float],
                                                        layout: str) -> None:
    """``padded_level``'s rows of each task written by the kernel (``pad_rows``) are numpy's, with exact zeros and
    signed zeros in the rows, any layout of ``A`` (C, Fortran, a row view of a larger Jacobian) and weights of 1
    and not; the numpy path is the same function without the kernels."""
    rng = np.random.default_rng(seed)
    nv, n = 9, 15
    tasks = []
    for size, weight in zip(sizes, weights, strict=False):
        A = rng.standard_normal((size + 2, nv))
        A[rng.random(A.shape) < 0.3] = -0.0
        A = np.asfortranarray(A) if layout == "F" else A
        A = A[1:-1] if layout == "view" else A[:size]
        tasks.append(((A, rng.standard_normal(size)), weight))
    got = floating.padded_level(tasks, nv, n)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(floating, "floating_kernels", lambda: None)
        want = floating.padded_level(tasks, nv, n)
    assert got[0].tobytes() == want[0].tobytes() and got[1].tobytes() == want[1].tobytes()
    assert np.signbit(got[0]).sum() == np.signbit(want[0]).sum()


def test_a_task_whose_rows_do_not_fit_its_level_is_told_by_numpy() -> None:
    """Rows of another width than the robot's ``nv`` are not written by the kernel (which checks every shape): numpy's
    assignment raises, as without the kernels."""
    good = ((np.ones((2, 9)), np.ones(2)), 1e-3)
    with pytest.raises(ValueError, match="broadcast"):
        floating.padded_level([good, ((np.ones((3, 8)), np.ones(3)), 0.5)], 9, 15)
    with pytest.raises(ValueError, match="broadcast"):
        floating.padded_level([good, ((np.ones((3, 9)), np.ones(4)), 0.5)], 9, 15)


@pytest.mark.parametrize("name", ["talos", "panda", "g1"])
def test_the_compiled_state_check_and_copies_are_numpys_bit_for_bit(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """``Robot.terms``' checks and copies in two compiled calls (``checked_state``, ``copied_dynamics``) give the
    numpy path's ``q`` (its quaternion normalised), ``qd``, ``M`` (its layout too), ``C + G`` and ``G``, bytes
    compared, on random states with quaternions off unit norm by a state estimator's round-off; the tick's arrays
    are its own, not the caller's."""
    import wbc.robot

    robot = wbc.load_robot(name)
    rng = np.random.default_rng(7)
    for _ in range(20):
        q, qd = robot.random_state(rng)
        if robot.floating_base:
            q[3:7] *= 1.0 + rng.uniform(-1e-6, 1e-6)
        got = robot.terms(q, qd)
        got_arrays = [a.copy(order="K") for a in (got.q, got.qd, got.M, got.h, got.g)]
        assert not np.shares_memory(got.q, q) and not np.shares_memory(got.qd, qd)
        with monkeypatch.context() as patch:
            patch.setattr(wbc.robot, "floating_kernels", lambda: None)
            want = robot.terms(q, qd)
        for a, b in zip(got_arrays, (want.q, want.qd, want.M, want.h, want.g), strict=True):
            assert a.tobytes() == b.tobytes() and a.flags.f_contiguous == b.flags.f_contiguous


@pytest.mark.parametrize("name", ["talos", "panda", "g1"])
def test_the_compiled_rest_command_is_numpys_bit_for_bit(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """``RestPosture``'s ``u0 = M (kp (q_rest - q) - kd qd)`` in one compiled call (``rest_command``: on a floating
    base the error pinocchio's ``difference`` and the base's accelerations zero) is the numpy path's, bytes compared,
    on random states."""
    import wbc.tasks.joint

    robot = wbc.load_robot(name)
    command = RestPosture(robot.q_rest, kp=10.0, kd=6.0)
    command.bind(robot)
    rng = np.random.default_rng(11)
    for _ in range(20):
        terms = robot.terms(*robot.random_state(rng))
        got = command.compute(terms, 0.0)
        with monkeypatch.context() as patch:
            patch.setattr(wbc.tasks.joint, "floating_kernels", lambda: None)
            want = command.compute(terms, 0.0)
        assert got.shape == (robot.nu,) and got.tobytes() == want.tobytes()


@pytest.mark.parametrize("bad", ["short q", "long qd", "integers", "list", "matrix"])
def test_a_state_the_compiled_check_refuses_is_told_by_check_q(bad: str) -> None:
    """A state that is not two float vectors of the state's sizes is refused by the compiled check (its size code,
    or numba's TypeError) and told by ``check_q`` / ``check_v``; a list of the right size is taken as numpy takes
    it, the same terms."""
    robot = wbc.load_robot("panda")
    q, qd = robot.q_rest.copy(), np.zeros(robot.nv)
    if bad == "list":
        assert robot.terms(q.tolist(), qd.tolist()).M.tobytes() == robot.terms(q, qd).M.tobytes()
        return
    cases = {"short q": (q[:-1], qd), "long qd": (q, np.zeros(robot.nv + 1)),
             "integers": (q, np.zeros(robot.nv, dtype=np.int64) + 1), "matrix": (q[None, :], qd)}
    state = cases[bad]
    if bad == "integers":  # numpy takes integers as their floats
        assert robot.terms(*state).qd.tobytes() == np.ones(robot.nv).tobytes()
        return
    with pytest.raises(wbc.errors.InvalidState, match="shape"):
        robot.terms(*state)


def balance_loop(cascade: str, ticks: int) -> list[wbc.TickResult]:
    """``ticks`` ticks of Talos balancing (``talos_balance``, Example 2) under ``cascade`` from its standing start,
    closed on each tick's own ``qdd``; the results."""
    ctrl = wbc.load_stack("talos_balance")
    ctrl.cascade = cascade
    robot, dt = ctrl.robot, 1.0 / ctrl.rate
    q, qd = robot.standing_start(), np.zeros(robot.nv)
    results = []
    for k in range(ticks):
        result = ctrl.solve(q, qd, k * dt)
        results.append(result)
        qd_next = qd + dt * result.qdd
        q, qd = pin.integrate(robot.model, q, dt * 0.5 * (qd + qd_next)), qd_next
    return results


def test_a_talos_closed_loop_assembles_as_numpy_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each tick of Talos balancing (both cascades, 300 ticks on its own ``qdd``) runs the kernel, whose assembly is
    the numpy path's on that tick's state, output for output."""
    kernel, made = floating.assembly, []

    def compared(*args: object) -> floating.Assembly:
        got = kernel(*args)  # type: ignore[arg-type]
        made.append(all(a.tobytes() == b.tobytes() for a, b in zip(got, floating.numpy_assembly(*args),  # type: ignore
                                                                  strict=True)))
        return got

    monkeypatch.setattr(floating, "assembly", compared)
    calls: list[int] = []
    compiled = kernels.floating_kernels()
    assemble = compiled.assemble
    monkeypatch.setattr(compiled, "assemble", lambda *args: calls.append(1) or assemble(*args))
    for cascade in ("gauss", "lexicographic"):
        balance_loop(cascade, 300)
    assert len(made) == 600 and all(made) and len(calls) >= 600


def test_a_talos_closed_loop_bounds_its_rows_as_numpy_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each tick of Talos balancing (300 ticks on its own ``qdd``, torque and joint limits on) writes its inequality
    in one compiled call (the support's rows, the torque rows, the joint limits' bounds at the tick's state), the
    numpy path's on that tick, output for output."""
    inequality, made = floating._inequality, []

    def compared(*args: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        got = inequality(*args)  # type: ignore[arg-type]
        with monkeypatch.context() as numpy_only:
            numpy_only.setattr(floating, "floating_kernels", lambda: None)
            expected = inequality(*args)  # type: ignore[arg-type]
        made.append(all(a.tobytes() == b.tobytes() for a, b in zip(got, expected, strict=True)))
        return got

    monkeypatch.setattr(floating, "_inequality", compared)
    ctrl = wbc.load_stack("talos_balance")
    assert ctrl.torque_limits and ctrl.joint_limits
    balance_loop("lexicographic", 300)
    assert len(made) == 300 and all(made)


def test_wbc_numba_0_assembles_on_numpy_with_the_same_torques(monkeypatch: pytest.MonkeyPatch) -> None:
    start_of = wbc.load_stack("talos_stand")
    start = (start_of.robot.standing_start(), np.zeros(start_of.robot.nv), 0.0)
    compiled_u = start_of.solve(*start).u
    kernels.forget()
    monkeypatch.setenv("WBC_NUMBA", "0")
    try:
        assert kernels.floating_kernels() is None
        assert wbc.load_stack("talos_stand").solve(*start).u.tobytes() == compiled_u.tobytes()
    finally:
        monkeypatch.delenv("WBC_NUMBA")
        kernels.forget()
    assert kernels.floating_kernels() is not None


@given(seed=st.integers(0, 10**6), k=st.integers(2, 20), n=st.integers(2, 50), dependent=st.booleans(),
       consistent=st.booleans(), definite=st.booleans(), layout=st.sampled_from(LAYOUTS),
       rows_layout=st.sampled_from(LAYOUTS))
@settings(max_examples=300, deadline=None)
def test_the_compiled_reduction_is_numpys_bit_for_bit(seed: int, k: int, n: int, dependent: bool,
                                                      consistent: bool, definite: bool, layout: str,
                                                      rows_layout: str) -> None:
    """The hard rows' reduction (``x_p``, ``Z``, ``L``, ``B``) equal to the numpy path's, or the same error: with
    dependent rows, consistent or not, a metric positive definite on their solutions or singular there (a floating
    base's ``T^T N T`` without its regularisation), the metric and the rows in every layout (numpy's copy: the
    numpy path runs; the rows' scale the kernel's own on C-ordered rows only, where its sums are einsum's)."""
    rng = np.random.default_rng(seed)
    E = rng.standard_normal((k, n)) * rng.uniform(0.1, 10.0, (k, 1))
    e = rng.standard_normal(k)
    if dependent:
        E[-1] = 2.0 * E[0]
        e[-1] = 2.0 * e[0] + (0.0 if consistent else 1.0)
    root = rng.standard_normal((n, n if definite else max(1, n // 3)))
    W = laid_out(root @ root.T + (1e-3 * np.eye(n) if definite else 0.0), layout, rng)
    E = laid_out(E, rows_layout, rng)

    def reduced() -> tuple[np.ndarray, ...] | str:
        try:
            r = nullspace.Reducer(W, (E, e))
        except nullspace.Inconsistent as exc:
            return str(exc)
        return r.x_p, r.Z, r.L, r.B

    got = reduced()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(nullspace, "floating_kernels", lambda: None)
        want = reduced()
    if isinstance(want, str):
        assert got == want
    else:
        assert not isinstance(got, str)
        for a, b in zip(got, want, strict=True):
            assert a.shape == b.shape and a.flags.f_contiguous == b.flags.f_contiguous and a.tobytes() == b.tobytes()


@given(seed=st.integers(0, 10**6), k=st.integers(1, 20), n=st.integers(2, 50), linear=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_minimiser_on_the_hard_set_is_numpys_bit_for_bit(seed: int, k: int, n: int,
                                                                       linear: bool) -> None:
    """The reduction's ``x0`` about a reference or from the cost's linear term (``Reducer.around`` /
    ``minimising``) in one compiled call, equal to the numpy steps bit for bit (hard rows that leave no freedom
    too); from the linear term, also made with the reduction itself (the cascade's first step: given the term)."""
    rng = np.random.default_rng(seed)
    k = min(k, n)
    E, e = rng.standard_normal((k, n)), rng.standard_normal(k)
    root = rng.standard_normal((n, n))
    W = root @ root.T + 0.1 * np.eye(n)
    reducer = nullspace.Reducer(W, (E, e))
    v = rng.standard_normal(n) * 10.0
    got = reducer.minimising(v) if linear else reducer.around(v)
    want = reducer._on_hard_set(v - W @ reducer.x_p if linear else W @ (v - reducer.x_p))
    assert reducer._compiled(v)
    assert got.x0.tobytes() == want.x0.tobytes() and got.B is want.B
    if linear:
        fused = nullspace.Reducer(W, (E, e), None, v)
        assert (fused._minimum is not None) == (k > 1)  # (one hard row: the numpy reduction, x0 asked later)
        made = fused.minimising(v)
        assert made.x0.tobytes() == want.x0.tobytes() and made.B.tobytes() == want.B.tobytes()
        assert fused.minimising(v).x0.tobytes() == want.x0.tobytes()  # (asked again: made again, the same)


def assert_held_solve_is_numpys(answer: tuple, H: np.ndarray, h: np.ndarray, blocks: list, bounds: tuple,
                                norms: np.ndarray) -> None:
    """``held_solve``'s ``answer`` (status, rank, z, rows passed) is the numpy path's for the held rows ``H z = h``
    and the levels ``blocks`` in ``z`` (the identity reduction): the same verdict on contradictory held rows, else
    ``z`` as bytes, the held rows' rank and the rows of ``bounds`` passed."""
    compiled = kernels.floating_kernels()
    status, rank, z, passed = answer
    d = H.shape[1]
    try:
        want = nullspace.solve_equalities(nullspace.Reduction(np.zeros(d), np.eye(d)), (), "lexicographic", (H, h),
                                          blocks=blocks)
    except nullspace.Inconsistent:
        assert status == compiled.INCONSISTENT
        return
    assert status == compiled.SOLVED
    assert z.tobytes() == want.z.tobytes() and rank == want.held_rank
    assert np.array_equal(passed, _passed(bounds, want.z, norms))


@given(seed=st.integers(0, 10**6), d=st.integers(2, 40), held=st.integers(1, 10), rows=st.integers(1, 40),
       kind=st.sampled_from(["independent", "dependent", "contradictory", "zero row", "pinned", "one free"]))
@settings(max_examples=400, deadline=None)
def test_the_compiled_held_solve_is_numpys_bit_for_bit(seed: int, d: int, held: int, rows: int, kind: str) -> None:
    """The held start's solve (a level in the null space of the held rows) and its test of the bounds, equal to
    the numpy path's bit for bit (``z`` to its signed zeros, the held rows' rank, the rows passed); the same
    verdict on contradictory held rows; the shapes it leaves to numpy (one free direction, a one-row level) only."""
    rng = np.random.default_rng(seed)
    if kind == "pinned":
        held = d
    elif kind == "one free":
        held = d - 1
    held = min(held, d)
    C = rng.standard_normal((held + 6, d)) * rng.uniform(0.1, 10.0, (held + 6, 1))
    lo, hi = -rng.uniform(0.0, 2.0, held + 6), rng.uniform(0.0, 2.0, held + 6)
    sides = np.zeros(held + 6, dtype=np.int8)
    sides[rng.permutation(held + 6)[:held]] = rng.choice([-1, 1], held).astype(np.int8)
    first = int(np.flatnonzero(sides)[0])
    if kind in ("dependent", "contradictory") and held > 1:
        second = int(np.flatnonzero(sides)[1])
        C[second] = 3.0 * C[first]
        sides[second] = sides[first]
        bound = hi if sides[first] > 0 else lo
        bound[second] = 3.0 * bound[first] + (0.5 if kind == "contradictory" else 0.0)
    if kind == "zero row":
        C[first] = 0.0
    D, r = rng.standard_normal((rows, d)), rng.standard_normal(rows)
    norms = nullspace.row_norms(C)
    H, h = held_rows(C, lo, hi, sides)
    compiled = kernels.floating_kernels()
    status, rank, z, passed = compiled.held_solve(H, h, nullspace.divisor_norms(H), D, r, np.array([0, rows]),
                                                  np.array([nullspace.row_scale(D)]), C, lo, hi, norms)
    if status == compiled.UNSUPPORTED:  # (the numpy path then runs)
        assert rows < 2 or d - rank == 1
        return
    assert_held_solve_is_numpys((status, rank, z, passed), H, h, [(D, r)], (C, lo, hi), norms)


@given(seed=st.integers(0, 10**6), d=st.integers(2, 40), held=st.integers(0, 8),
       sizes=st.lists(st.integers(1, 30), min_size=2, max_size=4),
       kind=st.sampled_from(["independent", "dependent level", "filling level", "one left", "contradictory"]))
@settings(max_examples=400, deadline=None)
def test_the_compiled_held_solve_of_several_levels_is_numpys_bit_for_bit(seed: int, d: int, held: int,
                                                                         sizes: list[int], kind: str) -> None:
    """The held start's lexicographic solve of several levels (each in the null space of the held rows and the
    levels above it) and its test of the bounds, equal to the numpy path's bit for bit: rank-deficient levels, a
    level that leaves no freedom to those below, one free direction left (left to numpy), contradictory held rows,
    no row held (the levels alone)."""
    rng = np.random.default_rng(seed)
    held = min(held, d - 1)
    C = rng.standard_normal((held + 6, d)) * rng.uniform(0.1, 10.0, (held + 6, 1))
    lo, hi = -rng.uniform(0.0, 2.0, held + 6), rng.uniform(0.0, 2.0, held + 6)
    sides = np.zeros(held + 6, dtype=np.int8)
    sides[rng.permutation(held + 6)[:held]] = rng.choice([-1, 1], held).astype(np.int8)
    if kind == "contradictory" and held > 1:
        first, second = np.flatnonzero(sides)[:2]
        C[second], sides[second] = 3.0 * C[first], sides[first]
        bound = hi if sides[first] > 0 else lo
        bound[second] = 3.0 * bound[first] + 0.5
    if kind == "filling level":
        sizes[0] = d
    if kind == "one left":
        sizes[0] = max(d - held - 1, 1)
    blocks = []
    for size in sizes:
        D = rng.standard_normal((size, d)) * rng.uniform(0.01, 100.0)
        if kind == "dependent level" and size > 2:
            D[1] = 2.0 * D[0]
            D[2] = D[0] - D[1]
        blocks.append((D, rng.standard_normal(size)))
    norms = nullspace.row_norms(C)
    H, h = held_rows(C, lo, hi, sides)
    compiled = kernels.floating_kernels()
    D, r = np.concatenate([D for D, _ in blocks]), np.concatenate([r for _, r in blocks])
    ends = np.cumsum([0, *sizes])
    scales = np.array([nullspace.row_scale(D) for D, _ in blocks])
    status, rank, z, passed = compiled.held_solve(H, h, nullspace.divisor_norms(H), D, r, ends, scales, C, lo, hi,
                                                  norms)
    if status == compiled.UNSUPPORTED:  # (the numpy path then runs): a one-row level, or one free direction left
        above = [np.linalg.matrix_rank(np.vstack([H, *(D for D, _ in blocks[:i])])) for i in range(len(blocks))]
        assert min(sizes) < 2 or 1 in [d - a for a in above]
        return
    assert_held_solve_is_numpys((status, rank, z, passed), H, h, blocks, (C, lo, hi), norms)


@given(seed=st.integers(0, 10**6), h=st.integers(0, 8), n=st.integers(0, 70), spread=st.floats(0.0, 300.0))
@settings(max_examples=300, deadline=None)
def test_the_compiled_row_norms_are_einsums_bit_for_bit(seed: int, h: int, n: int, spread: float) -> None:
    """The kernels' row norms (``np.einsum("ij,ij->i")``'s sums, emulated lane by lane) are
    :func:`wbc.qp.nullspace.row_norms`' bit for bit, over lengths across the SIMD blocks and the rest, rows of
    widely different sizes and a product's rows; on an x86-64 numpy wheel that einsum is the one emulated."""
    import platform

    compiled = kernels.floating_kernels()
    if platform.machine() in ("x86_64", "AMD64"):
        assert compiled.EINSUM_ROWS
    if not compiled.EINSUM_ROWS:
        pytest.skip("this numpy's einsum sums in another order: the kernels that need it are not used")
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((h, n)) * np.exp(rng.uniform(-spread, spread, (h, 1)) / 10.0)
    for rows in (X, X @ rng.standard_normal((n, n))):
        mine = np.empty(h)
        compiled._row_norms(rows, mine)
        assert mine.tobytes() == nullspace.row_norms(rows).tobytes()
    cut = sorted(rng.integers(0, h + 1, 2))  # three levels of these rows (some without any)
    levels = [X[: cut[0]], X[cut[0] : cut[1]], X[cut[1] :]]
    scales = np.empty(3)
    compiled.level_scales(X, np.array([0, *cut, h]), scales)
    assert scales.tobytes() == np.array([nullspace.row_scale(level) for level in levels]).tobytes()


@given(seed=st.integers(0, 10**6), d=st.integers(2, 30), sizes=st.lists(st.integers(0, 12), min_size=1, max_size=3),
       held=st.integers(0, 6), settle=st.booleans(),
       kind=st.sampled_from(["random", "dependent held", "dependent level", "optimal"]))
@settings(max_examples=500, deadline=None)
def test_the_compiled_proof_is_the_stage_readings_verdict(seed: int, d: int, sizes: list[int], held: int,
                                                           settle: bool, kind: str) -> None:
    """The exact start's proof in one call (``compiled_floating.pulling`` from the first stage, as
    ``compiled_floating.held_start`` reads it) says "no row pulls" only where
    ``active_set._pulling`` from the first stage finds none, and, where every level has two rows or more and no
    stage is left one free direction, says it wherever that is so: the same gradients, multipliers, pulls and
    null spaces, bit for bit (rank-deficient levels and held rows, settled rows, starts that are optimal); where
    a row pulls, ``compiled_floating.pulling`` names the stage, the row and the null space above it as
    ``_pulling`` does, from the first stage and from each later one (the stages above it frozen)."""
    from wbc.qp import active_set

    rng = np.random.default_rng(seed)
    blocks = []
    for size in sizes:
        D = rng.standard_normal((size, d)) * rng.uniform(0.01, 100.0)
        if kind == "dependent level" and size > 2:
            D[2] = D[0] - 2.0 * D[1]
        blocks.append((D, rng.standard_normal(size)))
    H = rng.standard_normal((held, d)) * rng.uniform(0.1, 10.0, (held, 1))
    if kind == "dependent held" and held > 1:
        H[1] = -3.0 * H[0]
    sides = rng.choice([-1.0, 1.0], held)
    z = rng.standard_normal(d)
    if kind == "optimal":  # the metric's minimiser on the held rows alone: the last stage's multipliers are exact
        z = np.linalg.lstsq(H, rng.standard_normal(held), rcond=None)[0] if held else np.zeros(d)
        blocks = [(D, D @ z) for D, _ in blocks]  # every level met at z: its gradient is zero
        mu = np.linalg.lstsq(H.T, -z, rcond=None)[0] if held else np.zeros(0)
        sides = np.where(mu > 0, -1.0, 1.0)  # the sides at which these multipliers hold their rows
    settled = rng.random(held) < 0.3 if settle else np.zeros(held, dtype=bool)
    stage, row, N = active_set._pulling(blocks, 0, H, sides, z, settled, [None])
    compiled = kernels.floating_kernels()
    stacked = nullspace.stack_rows(blocks)
    reading, pull_stage, pull_row, pull_N = compiled.pulling(*stacked, z, H, sides, settled, active_set.CLEAR_RANK,
                                                             0, np.zeros((0, 0)))
    assert reading in (compiled.NO_PULL, compiled.DECLINED, compiled.PULLS)
    verdict = reading
    if reading == compiled.PULLS:  # the pull _pulling finds: its stage, its row, the null space above, as bytes
        assert (pull_stage, pull_row) == (stage, row) and pull_N.shape == N.shape
        assert np.ascontiguousarray(pull_N).tobytes() == np.ascontiguousarray(N).tobytes()
        assert pull_N.flags.c_contiguous == N.flags.c_contiguous
    nulls: list[np.ndarray | None] = [None]
    for first in range(1, len(blocks) + 1):  # from a later stage, the stages above it frozen (as polish reads them)
        frozen = active_set._above(blocks, first, nulls)  # (None: the stages above have no rows, not read)
        later = active_set._pulling(blocks, first, H, sides, z, settled, nulls)
        reading, pull_stage, pull_row, pull_N = compiled.pulling(*stacked, z, H, sides, settled, active_set.CLEAR_RANK,
                                                                 first, np.zeros((0, 0)) if frozen is None else frozen)
        if reading == compiled.NO_PULL:
            assert later[0] == -1
        if reading == compiled.PULLS:
            assert (pull_stage, pull_row) == later[:2] and pull_N.shape == later[2].shape
            assert np.ascontiguousarray(pull_N).tobytes() == np.ascontiguousarray(later[2]).tobytes()
    if verdict == compiled.NO_PULL:
        assert stage == -1
    elif stage == -1:  # declined without a pull: only for the shapes it leaves to numpy
        above = [np.linalg.matrix_rank(np.vstack([np.zeros((0, d)), *(D for D, _ in blocks[:i])]))
                 for i in range(len(blocks) + 1)]
        assert min(sizes) < 2 or 1 in [d - a for a in above] or held > min(d - a for a in above if a < d)


@given(seed=st.integers(0, 10**6), d=st.integers(2, 30), held=st.integers(1, 6),
       sizes=st.lists(st.integers(2, 20), min_size=1, max_size=3), wide=st.booleans(),
       kind=st.sampled_from(["random", "dependent held", "contradictory", "optimal"]))
@settings(max_examples=400, deadline=None)
def test_the_compiled_held_start_is_the_numpy_try_and_proof(seed: int, d: int, held: int, sizes: list[int],
                                                            wide: bool, kind: str) -> None:
    """One try of the held start with its proof in one call (``compiled_floating.held_start``) is the numpy path's:
    the same verdict on contradictory held rows, the same rows passed, else the same ``z`` bit for bit, and
    "proved" only where the held rows are independent and ``active_set._pulling`` finds no row pulling (wide
    bounds make answers within them, where the proof is read)."""
    from wbc.qp import active_set

    rng = np.random.default_rng(seed)
    held = min(held, d - 1)
    C = rng.standard_normal((held + 6, d)) * rng.uniform(0.1, 10.0, (held + 6, 1))
    width = 100.0 if wide else 2.0
    lo, hi = -rng.uniform(0.0, width, held + 6), rng.uniform(0.0, width, held + 6)
    sides = np.zeros(held + 6, dtype=np.int8)
    sides[rng.permutation(held + 6)[:held]] = rng.choice([-1, 1], held).astype(np.int8)
    if kind in ("dependent held", "contradictory") and held > 1:
        first, second = np.flatnonzero(sides)[:2]
        C[second], sides[second] = 3.0 * C[first], sides[first]
        bound = hi if sides[first] > 0 else lo
        bound[second] = 3.0 * bound[first] + (0.5 if kind == "contradictory" else 0.0)
    blocks = [(rng.standard_normal((size, d)), rng.standard_normal(size)) for size in sizes]
    kept = sides != 0
    if kind == "optimal":  # held rows with equal bounds (the same z whatever their sides), each side turned until
        lo[kept] = hi[kept]  # no multiplier pulls it, the other rows far: an answer the proof reads to the end
        lo[~kept], hi[~kept] = -1e6, 1e6
        H, h = held_rows(C, lo, hi, sides)
        answer = nullspace.solve_equalities(nullspace.Reduction(np.zeros(d), np.eye(d)), (), "lexicographic",
                                            (H, h), blocks=blocks).z
        for _ in range(2 * held):
            stage, k, _ = active_set._pulling(blocks, 0, H, sides[kept].astype(float), answer,
                                              np.zeros(held, dtype=bool), [None])
            if stage < 0:
                break
            sides[np.flatnonzero(kept)[k]] *= -1
    norms = nullspace.row_norms(C)
    compiled = kernels.floating_kernels()
    got = compiled.held_start(C, lo, hi, sides, norms, *nullspace.stack_rows(blocks), active_set.CLEAR_RANK,
                              np.zeros((0, 0)))
    status, rank, z, passed, read_stage, read_row, read_null = got
    first = next((D for D, _ in blocks if D.shape[0]), None)
    if first is not None and first is blocks[0][0] and min(first.shape) >= 2:  # (the first level's null space given:
        known = np.ascontiguousarray(nullspace.null_space(first, nullspace.row_scale(first)))  # the same answer)
        again = compiled.held_start(C, lo, hi, sides, norms, *nullspace.stack_rows(blocks), active_set.CLEAR_RANK,
                                    known)
        assert again[0:2] == got[0:2] and again[4:6] == got[4:6]
        assert all(a.tobytes() == b.tobytes() for a, b in zip(again[2:4] + again[6:], got[2:4] + got[6:], strict=True))
    if status == compiled.UNSUPPORTED:  # (the numpy path then tries)
        return
    H, h = held_rows(C, lo, hi, sides)
    try:
        want = nullspace.solve_equalities(nullspace.Reduction(np.zeros(d), np.eye(d)), (), "lexicographic", (H, h),
                                          blocks=blocks)
    except nullspace.Inconsistent:
        assert status == compiled.INCONSISTENT
        return
    assert z.tobytes() == want.z.tobytes() and rank == want.held_rank
    want_passed = _passed((C, lo, hi), want.z, norms)
    assert np.array_equal(passed, want_passed)
    assert (status == compiled.PASSED) == bool(want_passed.any())
    if status == compiled.PASSED:
        return
    stage, row, N = active_set._pulling(blocks, 0, C[kept], sides[kept].astype(float), want.z,
                                        np.zeros(held, dtype=bool), [None])
    if read_stage >= 0:  # the proof's pull, handed to the steps: _pulling's stage, row and null space, as bytes
        assert status == compiled.SOLVED and rank == held and (read_stage, read_row) == (stage, row)
        assert read_null.shape == N.shape
        assert np.ascontiguousarray(read_null).tobytes() == np.ascontiguousarray(N).tobytes()
    if status == compiled.PROVED:
        assert rank == held and stage == -1
    else:  # not read, a row pulls, or a shape the proof leaves to numpy (the levels leave one free direction)
        above = [np.linalg.matrix_rank(np.vstack([np.zeros((0, d)), *(D for D, _ in blocks[:i])]))
                 for i in range(len(blocks) + 1)]
        assert status == compiled.SOLVED and (rank < held or stage >= 0 or 1 in [d - a for a in above]
                                              or held > min(d - a for a in above if a < d))


@pytest.mark.parametrize("robot", ["panda", "talos"])
def test_a_controller_makes_the_kernels_its_ticks_may_run(robot: str) -> None:
    """A fixed base's tick reaches the held start's kernel too, where a bound binds: the controller imports it when
    it is made (a served session's tick must not wait for an import: the watchdog would trip)."""
    kernels.forget()
    try:
        wbc.Controller(wbc.load_robot(robot))
        assert kernels.floating_kernels.cache_info().currsize == 1
        assert kernels.floating_kernels() is not None
    finally:
        kernels.forget()


@given(seed=st.integers(0, 10**6), m=st.integers(1, 40), d=st.integers(1, 12),
       kind=st.sampled_from(["inside", "touching", "unbounded", "along the rows"]))
@settings(max_examples=400, deadline=None)
def test_the_compiled_ratio_test_is_numpys(seed: int, m: int, d: int, kind: str) -> None:
    """The active-set step's ratio test (how far ``z`` moves along ``step`` before a row outside the working set
    blocks, which row and which side) is the numpy path's, the step length as bytes: rows at their bound, rows
    without a finite bound, rows the step does not move (round-off changes), rows in the working set."""
    rng = np.random.default_rng(seed)
    C = rng.standard_normal((m, d)) * rng.uniform(0.01, 100.0, (m, 1))
    z, step = rng.standard_normal(d), rng.standard_normal(d) * rng.uniform(0.01, 10.0)
    cz = C @ z
    lo, hi = cz - rng.uniform(0.0, 3.0, m), cz + rng.uniform(0.0, 3.0, m)
    if kind == "touching":  # some rows at a bound, some a round-off away
        at = rng.random(m) < 0.5
        hi[at] = cz[at] + rng.choice([0.0, 1e-12, -1e-12], int(at.sum()))
    if kind == "unbounded":
        lo[rng.random(m) < 0.4], hi[rng.random(m) < 0.4] = -2e19, 2e19
    if kind == "along the rows" and d > 1:  # a step the rows barely see
        step = np.linalg.svd(C)[2][-1] * 5.0 if m < d else step * 1e-12
    working = np.where(rng.random(m) < 0.3, rng.choice([-1, 1], m), 0).astype(np.int8)
    norms = nullspace.row_norms(C)
    got = active_set._ratio(C, lo, hi, z, step, working, norms)
    with pytest.MonkeyPatch.context() as numpy_only:
        numpy_only.setattr(active_set, "floating_kernels", lambda: None)
        want = active_set._ratio(C, lo, hi, z, step, working, norms)
    assert got[1:] == want[1:] and np.float64(got[0]).tobytes() == np.float64(want[0]).tobytes()


@given(seed=st.integers(0, 10**6), m=st.integers(1, 40), d=st.integers(1, 30), touching=st.booleans(),
       unbounded=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_rows_at_their_bounds_are_numpys(seed: int, m: int, d: int, touching: bool,
                                                        unbounded: bool) -> None:
    """The rows at (or past) a bound, and their sides, are the numpy path's: rows exactly at a bound, a round-off
    inside or outside it, at both bounds (an equality), past one, and rows without a finite bound."""
    rng = np.random.default_rng(seed)
    C = rng.standard_normal((m, d)) * rng.uniform(0.01, 100.0, (m, 1))
    z = rng.standard_normal(d)
    cz = C @ z
    lo, hi = cz - rng.uniform(0.0, 2.0, m), cz + rng.uniform(0.0, 2.0, m)
    if touching:
        at = rng.random(m) < 0.6
        shift = rng.choice([0.0, 1e-12, -1e-12, 1e-7, -1e-3], m) * (1.0 + np.abs(cz))
        hi[at] = (cz + shift)[at]
        both = at & (rng.random(m) < 0.5)
        lo[both] = hi[both]
        below = rng.random(m) < 0.2
        lo[below] = (cz - shift)[below]
    if unbounded:
        lo[rng.random(m) < 0.4], hi[rng.random(m) < 0.4] = -2e19, 2e19
    compiled = kernels.floating_kernels()
    got = compiled.at_bounds(C, lo, hi, z)
    assert got.tobytes() == active_set.numpy_at_bounds(C, lo, hi, z).tobytes()
    assert got.dtype == np.int8


@given(seed=st.integers(0, 10**6), m=st.integers(2, 30), d=st.integers(1, 30), projected=st.booleans(),
       kind=st.sampled_from(["random", "dependent", "zero row", "nearly dependent"]))
@settings(max_examples=300, deadline=None)
def test_the_compiled_independent_rows_are_numpys(seed: int, m: int, d: int, projected: bool, kind: str) -> None:
    """The held rows kept as independent (of each other, and of the frozen rows whose null space is ``N``) are the
    numpy path's: rows dependent on others, zero rows, rows dependent to round-off, more held rows than
    directions, and a null space of no direction."""
    rng = np.random.default_rng(seed)
    C = rng.standard_normal((m, d)) * rng.uniform(0.01, 100.0, (m, 1))
    if kind == "dependent" and m > 2:
        C[2] = 2.0 * C[0] - C[1]
    if kind == "zero row":
        C[rng.integers(m)] = 0.0
    if kind == "nearly dependent" and m > 2:
        C[2] = C[0] - 3.0 * C[1] + 1e-11 * rng.standard_normal(d)
    working = np.where(rng.random(m) < 0.7, rng.choice([-1, 1], m), 0).astype(np.int8)
    working[:2] = (1, -1)  # (two held rows at least: fewer never reach the kernel unprojected)
    N = None
    if projected:
        N = np.linalg.qr(rng.standard_normal((d, rng.integers(0, d + 1))))[0]
        if rng.random() < 0.3:  # a null space as the stage reading leaves it: a view of a larger array
            N = np.asfortranarray(np.hstack([N, rng.standard_normal((d, 2))]))[:, : N.shape[1]]
    compiled = kernels.floating_kernels()
    status, kept = compiled.independent(C, working, np.zeros((0, 0)) if N is None else N, N is not None)
    want = active_set.numpy_independent(C, working, N)
    if status == compiled.SOLVED:
        assert kept.tobytes() == want.tobytes()
    else:  # an N numpy copies for its product: the numpy path answers
        assert status == compiled.NOT_BLASABLE and N is not None
    assert active_set.independent(C, working, N).tobytes() == want.tobytes()


@given(seed=st.integers(0, 10**6), d=st.integers(1, 45), free=st.integers(0, 45), view=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_complement_is_numpys(seed: int, d: int, free: int, view: bool) -> None:
    """The rows spanning the complement of a null space (the frozen stages' rows of the active-set steps) are the
    numpy path's, as bytes and in its layout (the held rows stacked on them are laid out from it): null spaces of
    every size up to the whole space, as arrays of their own or views of a larger one."""
    rng = np.random.default_rng(seed)
    k = min(free, d)
    N = np.linalg.qr(rng.standard_normal((d, k)))[0]
    if view:
        N = np.asfortranarray(np.hstack([N, rng.standard_normal((d, 2))]))[:, :k]
    got = active_set._complement(N)
    with pytest.MonkeyPatch.context() as numpy_only:
        numpy_only.setattr(active_set, "floating_kernels", lambda: None)
        want = active_set._complement(N)
    assert got.shape == want.shape == (d - k, d) and got.tobytes() == want.tobytes()
    assert got.strides == want.strides or d - k <= 1


@given(seed=st.integers(0, 10**6), d=st.integers(2, 30), held=st.integers(0, 8),
       sizes=st.lists(st.integers(1, 20), min_size=1, max_size=4), first=st.integers(0, 3),
       frozen=st.integers(0, 4))
@settings(max_examples=300, deadline=None)
def test_the_active_set_steps_held_answer_is_numpys(seed: int, d: int, held: int, sizes: list[int], first: int,
                                                     frozen: int) -> None:
    """An active-set step's answer with its working set held (and the frozen stages' orthonormal rows ``F``), over
    the stages from ``first`` on, is numpy's ``solve_equalities`` of them, bit for bit, in the compiled call or the
    numpy path it leaves to (no row held and none frozen too); the same verdict on held rows that contradict each
    other."""
    rng = np.random.default_rng(seed)
    first = min(first, len(sizes) - 1)
    stages = [(rng.standard_normal((size, d)) * rng.uniform(0.01, 100.0), rng.standard_normal(size))
              for size in sizes]
    stacked = nullspace.stack_rows(stages)
    m = min(held, d) + 3  # (the bounds: the held rows among rows outside the working set)
    C = rng.standard_normal((m, d)) * rng.uniform(0.1, 10.0, (m, 1))
    C[rng.integers(m)] = 0.0  # (a zero row, held or not: its norm counts as 1)
    cz = C @ rng.standard_normal(d)
    lo, hi = cz - rng.uniform(0.0, 1.0, m), cz + rng.uniform(0.0, 1.0, m)
    working = np.zeros(m, dtype=np.int8)
    working[rng.permutation(m)[: min(held, d)]] = rng.choice([-1, 1], min(held, d))
    F, f = np.zeros((0, d)), np.zeros(0)
    if frozen:  # (the complement of the free stages' null space, as polish makes it)
        F = active_set._complement(np.linalg.qr(rng.standard_normal((d, d - min(frozen, d))))[0])
        f = F @ rng.standard_normal(d)
    H, h = held_rows(C, lo, hi, working)
    H, h = np.concatenate([H, F]), np.concatenate([h, f])
    reduction = nullspace.Reduction(np.zeros(d), np.eye(d))
    try:
        want = nullspace.solve_equalities(reduction, (), "lexicographic", (H, h), blocks=stages[first:]).z
    except nullspace.Inconsistent:
        with pytest.raises(nullspace.Inconsistent):
            active_set._held_answer(reduction, stages, first, C, lo, hi, working, F, f, stacked)
        return
    got = active_set._held_answer(reduction, stages, first, C, lo, hi, working, F, f, stacked)
    assert got.tobytes() == want.tobytes()
    compiled = kernels.floating_kernels()
    status, _, z, _ = compiled.held_answer(C, lo, hi, working, F, f, *stacked, first)
    assert status in (compiled.SOLVED, compiled.UNSUPPORTED, compiled.INCONSISTENT)
    if status == compiled.SOLVED:  # (the kernel's own answer, not the numpy path's after it)
        assert z.tobytes() == want.tobytes()


class CappedSteps:
    """A budget (``active_set.StepBudget``) that lets at most ``cap`` active-set steps run in one compiled call."""

    def __init__(self, cap: int) -> None:
        self.cap, self.calls, self.ran_steps = cap, 0, 0

    def allow(self, most: int) -> int:
        self.calls += 1
        return min(most, self.cap)

    def ran(self, steps: int) -> None:
        self.ran_steps += steps


@given(seed=st.integers(0, 10**6), d=st.integers(3, 14), m=st.integers(2, 20),
       sizes=st.lists(st.integers(1, 8), min_size=1, max_size=3), held=st.integers(1, 5), touching=st.booleans(),
       cap=st.sampled_from([1, 2, 1000]))
@settings(max_examples=400, deadline=None)
def test_the_compiled_active_set_steps_are_polishs_bit_for_bit(seed: int, d: int, m: int, sizes: list[int],
                                                               held: int, touching: bool, cap: int) -> None:
    """``polish`` with its steps in compiled calls (``compiled_floating.steps``, a budget letting ``cap`` run in
    each) ends where its Python loop ends, bit for bit: the same ``z``, working set, step count, verdict and
    frozen stages, whatever the kernel hands back to Python (a held answer or a reading it leaves to numpy, a
    degenerate vertex, a cycle) and wherever the budget cuts its run. Starts: some rows held at their bound
    (the exact answer with them held where it is within the bounds), the stages' unconstrained minimum outside
    them; ``touching``: more rows at their bound at the start (degenerate vertices)."""
    rng = np.random.default_rng(seed)
    z0 = rng.standard_normal(d)
    C = rng.standard_normal((m, d)) * rng.uniform(0.1, 10.0, (m, 1))
    cz = C @ z0
    lo, hi = cz - rng.uniform(0.05, 1.0, m), cz + rng.uniform(0.05, 1.0, m)
    lo[rng.random(m) < 0.2] = -1e20  # (some rows bounded on one side only)
    working = np.zeros(m, dtype=np.int8)
    for i in rng.permutation(m)[: held + (3 if touching else 0)]:
        side = 1 if rng.random() < 0.5 or lo[i] < -1e19 else -1
        if side > 0:
            hi[i] = cz[i]
        else:
            lo[i] = cz[i]
        if np.count_nonzero(working) < held:
            working[i] = side
    stages = [(rng.standard_normal((size, d)) * rng.uniform(0.1, 10.0), rng.standard_normal(size)) for size in sizes]
    stages = [(D, D @ (z0 + 3.0 * rng.standard_normal(d))) for D, _ in stages]
    stacked = nullspace.stack_rows(stages)
    reduction, norms = nullspace.Reduction(np.zeros(d), np.eye(d)), nullspace.row_norms(C)
    z, exact = z0, False
    if working.any():  # the answer with the rows held, where it is a feasible start (independent rows: exact)
        F, f = np.zeros((0, d)), np.zeros(0)
        try:
            answer = active_set._held_answer(reduction, stages, 0, C, lo, hi, working, F, f, stacked)
        except nullspace.Inconsistent:
            answer = None
        if answer is not None and _within((C, lo, hi), answer, norms):
            z = answer
            exact = bool(np.array_equal(active_set.independent(C, working), working))
    steps = 20 + 2 * m

    def run(budget: CappedSteps | None) -> active_set.Polished | None:
        try:
            return active_set.polish(reduction, stages, C, lo, hi, z.copy(), working.copy(), steps, lambda: None,
                                     exact, (), norms, stacked, False, budget)
        except nullspace.Inconsistent:  # (held rows that contradict each other: both must say so)
            return None

    python, budget = run(None), CappedSteps(cap)
    compiled = run(budget)
    if python is None:
        assert compiled is None
        return
    assert compiled is not None
    assert (compiled.optimal, compiled.solves, compiled.frozen) == (python.optimal, python.solves, python.frozen)
    assert compiled.z.tobytes() == python.z.tobytes()
    assert compiled.working.tobytes() == python.working.tobytes()
    assert budget.calls >= 1 and budget.ran_steps >= budget.calls  # (each call ran a step, or began one)


def test_the_compiled_active_set_steps_change_no_tick() -> None:
    """Example 2 under gauss in closed loop (3000 ticks; some 800 cascade steps start where a held row pulls), its
    active-set steps in compiled calls and in polish's Python loop: the same torques as bytes and the same status
    at every tick; the compiled calls prove most answers themselves (more than five times as many as the steps
    they hand back)."""
    import collections

    from wbc import cascade as cascade_module

    compiled = kernels.floating_kernels()
    answers: collections.Counter[int] = collections.Counter()
    steps = compiled.steps

    def counted(*args: object) -> tuple:  # type: ignore[type-arg]
        answer = steps(*args)
        answers[answer[0]] += 1
        return answer  # type: ignore[no-any-return]

    def run(in_kernel: bool) -> list[tuple[str, bytes]]:
        with pytest.MonkeyPatch.context() as patch:
            polish = cascade_module.polish
            if in_kernel:
                patch.setattr(compiled, "steps", counted)
            else:  # (no budget given: polish's own loop, each step its own calls)
                patch.setattr(cascade_module, "polish", lambda *args: polish(*args[:14]))
            return [(result.status.value, result.u.tobytes()) for result in balance_loop("gauss", 3000)]

    in_kernel, in_python = run(True), run(False)
    assert in_kernel == in_python
    handed_back = answers[compiled.HANDED_OVER] + answers[compiled.ANSWERED] + answers[compiled.READ]
    assert answers[compiled.OPTIMAL] > 5 * handed_back


@given(seed=st.integers(0, 10**6), n=st.integers(3, 40), d=st.integers(2, 30),
       sizes=st.lists(st.integers(0, 12), min_size=1, max_size=3), m=st.integers(1, 30), known=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_held_step_is_the_steps_bit_for_bit(seed: int, n: int, d: int, sizes: list[int], m: int,
                                                         known: bool) -> None:
    """A cascade step's work in ``z`` and its first held start in one call (``compiled_floating.held_step``) are the
    steps it replaces, output for output: each level's rows in ``z`` and their scales (``Reduction.rows``,
    ``stack_rows``), the bounds in ``z`` and their norms (given, as a later step of the tick has them, or made),
    the held start's try (``compiled_floating.held_start``) from the same working set, and whether its answer
    meets every level."""
    rng = np.random.default_rng(seed)
    d = min(d, n)
    reduction = nullspace.Reduction(rng.standard_normal(n), rng.standard_normal((n, d)))
    levels = [(rng.standard_normal((size, n)) * rng.uniform(0.01, 100.0), rng.standard_normal(size))
              for size in sizes]
    C = rng.standard_normal((m, n)) * rng.uniform(0.1, 10.0, (m, 1))
    cx = C @ reduction.x0
    lo, hi = cx - rng.uniform(0.0, 2.0, m), cx + rng.uniform(0.0, 2.0, m)
    working = np.where(rng.random(m) < 0.3, rng.choice([-1, 1], m), 0).astype(np.int8)
    blocks = [reduction.rows(E, e) for E, e in levels]
    stacked = nullspace.stack_rows(blocks)
    CB = C @ reduction.B
    norms = nullspace.row_norms(CB)
    compiled = kernels.floating_kernels()
    E, e = np.concatenate([E for E, _ in levels]), np.concatenate([e for _, e in levels])
    got = compiled.held_step(E, e, stacked.ends, reduction.B, reduction.x0, C, lo, hi,
                             CB if known else np.zeros((0, d)), norms if known else np.zeros(0), working,
                             active_set.CLEAR_RANK, np.zeros((0, 0)))
    want = compiled.held_start(CB, lo - cx, hi - cx, working, norms, *stacked, active_set.CLEAR_RANK,
                               np.zeros((0, 0)))
    assert got[0] == want[0] and got[1] == want[1]
    for a, b in zip(got[2:4], want[2:4], strict=True):
        assert a.tobytes() == b.tobytes()
    assert got[12:14] == want[4:6] and got[14].tobytes() == want[6].tobytes()  # (the start's reading of a pull)
    for a, b in zip(got[4:11], (stacked.D, stacked.r, stacked.scales, CB, norms, lo - cx, hi - cx), strict=True):
        assert a.shape == b.shape and a.tobytes() == b.tobytes()
    if got[0] in (compiled.SOLVED, compiled.PROVED):  # each level met at the answer, as the cascade tests it
        met = all(nullspace.norm(D @ got[2] - r) <= LEVEL_MET * (1.0 + nullspace.norm(e))
                  for (D, r), (_, e) in zip(blocks, levels, strict=True))
        assert got[11] == met


@given(seed=st.integers(0, 10**6), n=st.integers(3, 40), d=st.integers(2, 30), k=st.integers(1, 20),
       m=st.integers(1, 30), wide=st.booleans(), known=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_free_step_is_the_steps_bit_for_bit(seed: int, n: int, d: int, k: int, m: int, wide: bool,
                                                         known: bool) -> None:
    """A cascade step of one level without a held start in one call (``compiled_floating.free_step``) is the steps
    it replaces: the level in ``z`` and its scale, ``solve_equalities``' ``z`` and ``x`` as bytes, ``_within``'s
    verdict on the bounds (their norms given or made) and ``_note_met``'s on the level; shapes left to numpy only
    where the level has fewer than two rows."""
    rng = np.random.default_rng(seed)
    d = min(d, n)
    reduction = nullspace.Reduction(rng.standard_normal(n), rng.standard_normal((n, d)))
    E, e = rng.standard_normal((k, n)) * rng.uniform(0.01, 100.0), rng.standard_normal(k)
    C = rng.standard_normal((m, n)) * rng.uniform(0.1, 10.0, (m, 1))
    width = rng.uniform(0.0, 50.0 if wide else 0.5, m)
    lo, hi = -width, width
    compiled = kernels.floating_kernels()
    C_norms = nullspace.row_norms(C)
    status, x, z, D, r, scales, norms, within, met = compiled.free_step(
        E, e, reduction.B, reduction.x0, C, lo, hi, C_norms if known else np.zeros(0))
    if status == compiled.UNSUPPORTED:
        assert k < 2
        return
    D0, r0 = reduction.rows(E, e)
    want = nullspace.solve_equalities(reduction, [(E, e)], "lexicographic", blocks=[(D0, r0)])
    assert D.tobytes() == D0.tobytes() and r.tobytes() == r0.tobytes()
    assert scales[0] == nullspace.row_scale(D0) and norms.tobytes() == C_norms.tobytes()
    assert z.tobytes() == want.z.tobytes() and x.tobytes() == want.x.tobytes()
    assert within == _within((C, lo, hi), want.x, C_norms)
    assert met == (nullspace.norm(D0 @ want.z - r0) <= LEVEL_MET * (1.0 + nullspace.norm(e)))


@pytest.mark.parametrize("cascade, ticks", [("gauss", 3000), ("lexicographic", 1000)])
def test_the_fused_steps_change_no_tick(cascade: str, ticks: int) -> None:
    """Example 2 (talos_balance) in closed loop on its own ``qdd``, with a cascade step's work fused into one call
    (``held_step``, ``free_step``) and without (the steps they replace, each its own call): the same torques as
    bytes and the same status at every tick (under gauss, its three steps: a level met or not is read where the
    step's answer is, not at an answer the step left behind)."""
    from wbc import cascade as cascade_module

    def run(fused: bool) -> list[tuple[str, bytes]]:
        with pytest.MonkeyPatch.context() as patch:
            if not fused:
                patch.setattr(cascade_module._Run, "_held_step", lambda *args: None)
                patch.setattr(cascade_module._Run, "_free_step", lambda *args: None)
            return [(result.status.value, result.u.tobytes()) for result in balance_loop(cascade, ticks)]

    fused, apart = run(True), run(False)
    assert fused == apart
    assert len({status for status, _ in fused}) == (2 if cascade == "gauss" else 1)  # (both statuses are met)


SIZES = st.sampled_from([0.0, 1.0, 1e150, 1e200, np.inf, np.nan])


@given(seed=st.integers(0, 10**6), m=DIMENSIONS, n=DIMENSIONS, layout=st.sampled_from(LAYOUTS), size=SIZES,
       strided=st.booleans())
@settings(max_examples=300, deadline=None)
def test_the_compiled_residual_and_size_of_an_answer_are_numpys_without_a_warning(
        seed: int, m: int, n: int, layout: str, size: float, strided: bool) -> None:
    """A level's residual ``|E x - e|`` at the cascade's answer and the answer's size (its test against DIVERGED)
    are numpy's bit for bit, whatever the rows' layout, also where an entry is huge, infinite or NaN (an overflow
    then: inf or NaN, as numpy's under its errstate), and with no floating-point warning; and so is the test of a
    step's level against its residual (``_note_met``)."""
    rng = np.random.default_rng(seed)
    E = laid_out(rng.standard_normal((m, n)), layout, rng)
    x = rng.standard_normal(2 * n)[::2] if strided else rng.standard_normal(n)
    if n:
        x[rng.integers(n)] = size
    e = rng.standard_normal(m)
    compiled = kernels.floating_kernels()
    with np.errstate(over="ignore", invalid="ignore"):
        r = E @ x - e
        expected = np.float64(np.sqrt(r.dot(r)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = compiled.residual_norm(E, e, x)
        largest = compiled.largest_abs(x)
    assert np.float64(got).tobytes() == expected.tobytes()
    assert np.float64(largest).tobytes() == np.float64(np.maximum.reduce(np.abs(x), initial=0.0)).tobytes()
    for scale in (0.0, expected / LEVEL_MET - 1.0, 1e300):  # (a level met, met at its residual, and not)
        target = np.zeros(m)
        if m:
            target[0] = scale
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            met = compiled.level_met(E, e, x, target)
        with np.errstate(over="ignore", invalid="ignore"):
            assert met == bool(nullspace.norm(E @ x - e) <= LEVEL_MET * (1.0 + nullspace.norm(target)))


@given(seed=st.integers(0, 10**6), layout=st.sampled_from(LAYOUTS), rows=st.integers(1, 6), n=st.integers(1, 9))
@settings(max_examples=200, deadline=None)
def test_a_hand_made_hierarchys_residuals_are_numpys_in_any_layout(seed: int, layout: str, rows: int, n: int) -> None:
    """The cascade's residuals of levels a user made (rows in any layout: a row slice of a Fortran-ordered Jacobian,
    say; a right-hand side of one entry that numpy broadcasts; integers) are ``|E.dot(x) - e|`` bit for bit, as
    before the compiled residual (which takes C-ordered float rows of matching sizes only)."""
    from wbc.cascade import Level, _residuals

    rng = np.random.default_rng(seed)
    levels = [Level(laid_out(rng.standard_normal((rows, n)), layout, rng), rng.standard_normal(rows)),
              Level(np.asfortranarray(rng.standard_normal((6, n)))[:3], rng.standard_normal(3)),
              Level(rng.standard_normal((3, n)), rng.standard_normal(1)),
              Level(rng.integers(-3, 3, (2, n)), rng.integers(-3, 3, 2))]
    x = rng.standard_normal(n)
    for i in range(len(levels)):
        expected = [np.sqrt(r.dot(r)) for r in (lv.E.dot(x) - lv.e for lv in levels[i:])]
        assert _residuals(levels[i:], x).tobytes() == np.array(expected).tobytes()


@given(seed=st.integers(0, 10**6), d=st.integers(1, 30), sizes=st.lists(st.integers(0, 12), min_size=1, max_size=3),
       m=st.integers(1, 40), free=st.integers(1, 30), identity=st.booleans(), layout=st.sampled_from(["C", "F"]),
       last=st.booleans())
@settings(max_examples=400, deadline=None)
def test_the_compiled_sign_problem_and_its_verdict_are_numpys(seed: int, d: int, sizes: list[int], m: int,
                                                              free: int, identity: bool, layout: str,
                                                              last: bool) -> None:
    """At a degenerate vertex the sign test's non-negative least squares (``_sign_feasible``) is made in one
    compiled call (``compiled_floating.sign_problem``) bit for bit as numpy makes it: the stage's gradient, the
    rows at a bound in the null space above, signed by their sides, laid out as numpy's product lays them out,
    ``b = -(N^T g)`` and ``|g|``; so the verdict is the numpy path's, on levels of any rank, the metric's stage
    included, and with ``N`` the identity or a basis in either layout (of one column or more, as the stages' reading
    hands it; the levels C-ordered, as the tick's are)."""
    rng = np.random.default_rng(seed)
    blocks = [(rng.standard_normal((size, d)) * rng.uniform(0.01, 100.0), rng.standard_normal(size))
              for size in sizes]
    stacked = nullspace.stack_rows(blocks)
    stage = len(blocks) if last else int(rng.integers(len(blocks)))
    if identity:
        N = nullspace.identity(d)
    else:
        N = np.linalg.qr(rng.standard_normal((d, d)))[0][:, : min(free, d)]
        N = np.asfortranarray(N) if layout == "F" else np.ascontiguousarray(N)
    C = rng.standard_normal((m, d)) * rng.uniform(0.1, 10.0, (m, 1))
    sides = rng.choice(np.array([-1, 0, 1], dtype=np.int8), m)
    sides[rng.integers(m)] = rng.choice(np.array([-1, 1], dtype=np.int8))
    working, at = np.where(rng.random(m) < 0.5, sides, 0).astype(np.int8), np.zeros(m, dtype=np.int8)
    at[working == 0] = sides[working == 0]
    z = rng.standard_normal(d)
    compiled = kernels.floating_kernels()
    made, At, b, g_norm = compiled.sign_problem(*stacked[:3], stage, N, C, working + at, z)
    rows = np.flatnonzero(working + at)
    g = active_set._gradient(blocks, stage, z)
    A = (C[rows] @ N).T * (working + at)[rows].astype(float)
    if made:
        assert At.T.tobytes() == np.ascontiguousarray(A).tobytes()
        assert (At.T.flags.c_contiguous, At.T.flags.f_contiguous) == (A.flags.c_contiguous, A.flags.f_contiguous)
        assert b.tobytes() == (-(N.T @ g)).tobytes() and g_norm == nullspace.norm(g)
    assert active_set._sign_feasible(blocks, stage, N, C, working, at, z, stacked) == active_set._sign_feasible(
        blocks, stage, N, C, working, at, z)


@given(seed=st.integers(0, 10**6), m=st.integers(1, 30), n=st.integers(1, 20), bad=st.sampled_from([None, np.nan,
                                                                                                      np.inf]))
@settings(max_examples=300, deadline=None)
def test_the_nnls_routine_answers_as_scipys_nnls(seed: int, m: int, n: int, bad: float | None) -> None:
    """The sign test's NNLS (scipy's routine without its wrapper's checks) answers as ``scipy.optimize.nnls`` bit
    for bit, and where the problem is not finite raises ValueError as it does."""
    from scipy.optimize import nnls

    if active_set._NNLS_ROUTINE is None:
        pytest.skip("this scipy's NNLS routine is not the one wbc knows: its public nnls runs (nothing to compare)")
    rng = np.random.default_rng(seed)
    A, b = rng.standard_normal((m, n)), rng.standard_normal(m)
    A = np.asfortranarray(A) if seed % 2 else A
    if bad is not None:
        A[rng.integers(m), rng.integers(n)] = bad
        with pytest.raises(ValueError):
            active_set._nnls(A, b, False)
        return
    try:
        expected = nnls(A, b)
    except RuntimeError:
        with pytest.raises(RuntimeError):
            active_set._nnls(A, b, True)
        return
    x, rnorm = active_set._nnls(A, b, True)
    assert x.tobytes() == expected[0].tobytes() and rnorm == expected[1]
