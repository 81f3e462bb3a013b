"""QP backends behind one interface: ``Backend.solve(problem, slot) -> QPSolution``.

``slot`` names the place of the QP in the per-tick sequence (e.g. ``"level0"``):
backends that keep state (proxsuite, osqp) keep one solver object per slot
and problem shape, built once and warm-started from the previous tick.

=======================  ==================================  =========================
solver name              backend                             tolerance (absolute)
=======================  ==================================  =========================
``proxsuite``            the previous tick's active set      round-off where the KKT
                         (or one a row away) if the KKT      conditions prove an active set;
                         conditions prove it optimal; else   else ``1e-12``, ``1e-9`` accepted
                         proxsuite dense ProxQP (warm        at the iteration limit; a failed
                         start), refined on its active set   QP is retried cold, then by daqp
``proxsuite-raw``        proxsuite's iterations alone        as above, without the KKT steps
``osqp``                 OSQP (sparse ADMM), polished        ``1e-7`` then polishing
``qpsolvers:<name>``     any qpsolvers backend, e.g. daqp    the backend's own (proxqp:
                                                             none set in ``QPSOLVERS_DEFAULTS``)
=======================  ==================================  =========================

The KKT steps of ``proxsuite`` (:mod:`wbc.qp.active_set`) run on QPs of 16 variables or more;
the first also tries the bounds active at a ``start`` point the caller passes (the cascade does
for its tie-break QPs). ``proxsuite-polish``, the former name of the refinement, is accepted
with a warning.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import sys
import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import Any

import numpy as np

from wbc.errors import BackendNotInstalled, UnknownChoiceError
from wbc.qp import active_set
from wbc.qp.active_set import ActiveSet
from wbc.qp.problem import Array, QPProblem, QPSolution

INSTALL_HINTS = {
    "proxsuite": "pip install proxsuite",
    "osqp": "pip install osqp",
    "qpsolvers": "pip install qpsolvers",
}


#: the status of a QP solved by the slot's previous active set (:mod:`wbc.qp.active_set`)
GUESSED = "solved on the previous active set"


PROXSUITE_BUILD_VARIABLE = "WBC_PROXSUITE_BUILD"
"""The environment variable that, set to ``portable``, makes wbc load proxsuite's portable build
(:func:`use_portable_proxsuite`); unset (or ``native``) proxsuite chooses its own."""


def use_portable_proxsuite() -> bool:
    """Load proxsuite's portable build, unless this process has loaded proxsuite already; True if
    the portable build is the one loaded. Call it before anything imports proxsuite (qpsolvers does).

    proxsuite's package loader picks its AVX2 or AVX-512 build on a CPU that has them. Their answers
    depend on the heap alignment of the QP object's buffers: two QP objects given the same problem
    differ in the last bits (on ``panda_eight_M-1``, 4 of 5 identical controllers built one after the
    other in one process gave torques differing by 1 ulp from the first), so two processes, e.g. the
    control service and its replay, do not give the same torques bit for bit. The portable build has
    no such dependence (0 of 5), at the same speed on wbc's QPs within this VM's noise (248-259
    against 264-268 µs a panda tick, 1259-1329 against 1226-1232 µs a Talos Example 2 tick). Its
    answers differ from the AVX2 build's within proxsuite's tolerance (up to 1.3e-11 relative on
    ``talos_arm_eight_I``), so it is not the default: ``tests/reference`` was recorded with AVX2.
    ``wbc serve`` and ``wbc replay`` use it; ``WBC_PROXSUITE_BUILD=portable`` makes any process do.
    """
    if "proxsuite" not in sys.modules:
        machine = platform.machine
        # proxsuite/__init__.py loads the vector builds unless platform.machine() names a CPU without
        # x86 vector instructions ("arm", ...): say so for the time of that import only
        platform.machine = lambda: "arm (wbc: proxsuite's portable build)"
        try:
            import proxsuite  # noqa: F401 -- loaded for its side effect, the build choice
        finally:
            platform.machine = machine
    return proxsuite_build() == "proxsuite.proxsuite_pywrap"


def proxsuite_build() -> str:
    """The proxsuite build this process has loaded (``proxsuite.proxsuite_pywrap`` is the portable
    one), or ``""`` if none yet."""
    module = sys.modules.get("proxsuite")
    return str(getattr(getattr(module, "_submodule", None), "__name__", "")) if module is not None else ""


def import_proxsuite() -> Any:
    """The ``proxsuite`` module (its portable build first if ``WBC_PROXSUITE_BUILD=portable``)."""
    if os.environ.get(PROXSUITE_BUILD_VARIABLE, "") == "portable":
        use_portable_proxsuite()
    import proxsuite

    return proxsuite


def _require(module: str, install: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise BackendNotInstalled(f"QP backend {module!r} is not installed; install it with: {install}")


class Backend(ABC):
    """A QP solver. Subclasses convert :class:`QPProblem` to their API and back."""

    name: str
    #: True when the backend cannot take a positive semi-definite (singular) Hessian
    needs_strictly_convex: bool = False

    #: True when :meth:`solve` takes ``start=``: a point known to be feasible and near the answer
    accepts_start: bool = False

    @abstractmethod
    def solve(self, problem: QPProblem, slot: str = "") -> QPSolution:
        """Solve ``problem``; never raises on a failed solve (``found`` is False instead)."""


def _finish(problem: QPProblem, x: Any, ok: bool, status: str, iterations: int) -> QPSolution:
    x = np.array(x, dtype=float) if x is not None else np.full(problem.n, np.nan)
    found = bool(ok and x.shape == (problem.n,) and np.all(np.isfinite(x)))
    return QPSolution(x, found, status, iterations)


class ProxsuiteBackend(Backend):
    """proxsuite's dense ProxQP; one QP object per (slot, shape), warm-started across ticks."""

    name = "proxsuite"
    accepts_start = True

    def __init__(
        self, eps_abs: float = 1e-12, accept_abs: float = 1e-9, max_iter: int = 200, max_iter_in: int = 50,
        rescue: bool = True, guess_active_set: bool = True, refine: bool = True, kkt_min_variables: int = 16,
    ) -> None:
        _require("proxsuite", INSTALL_HINTS["proxsuite"])
        proxsuite = import_proxsuite()
        self._proxqp = proxsuite.proxqp
        self.eps_abs = eps_abs
        self.accept_abs = accept_abs
        # before proxsuite, the slot's previous active set; after it, proxsuite's own: each
        # searched by wbc.qp.active_set.solve_from, kept only when the KKT conditions prove it
        self.guess_active_set = guess_active_set
        self.refine = refine
        # ... on QPs of at least this many variables: below it proxsuite's warm solve is the cheaper
        # (the 7-DOF arm: ~20 us against ~30 us for the KKT steps; Talos, 50 variables: ~150-400 us
        # against ~110 us), and its 1e-12 tolerance is met on such small problems anyway
        self.kkt_min_variables = kkt_min_variables
        #: KKT solves spent on each such search
        self.active_set_solves = 3
        self._active: dict[tuple[str, int, int, int], ActiveSet] = {}
        # the last resort of a QP proxsuite cannot solve: an active-set solver, exact on the nearly
        # singular, LP-like cost of a least-squares stage under inequalities (slow: ~10 ms on Talos)
        available = all(importlib.util.find_spec(m) is not None for m in ("daqp", "qpsolvers"))
        self.rescue: Backend | None = QpsolversBackend("daqp") if rescue and available else None
        # outer x inner iterations bound the time of a hard (degenerate or infeasible) QP to a
        # few milliseconds; a well-posed tick takes 2-10 outer iterations
        self.max_iter = max_iter
        self.max_iter_in = max_iter_in
        self._solved = proxsuite.proxqp.PROXQP_SOLVED
        self._max_iter = proxsuite.proxqp.PROXQP_MAX_ITER_REACHED
        self._qps: dict[tuple[str, int, int, int], Any] = {}

    def _new_qp(self, problem: QPProblem) -> Any:
        """A QP object for ``problem``'s shape, initialised on it (its preconditioner computed)."""
        n, n_eq, n_in = problem.n, problem.A.shape[0], problem.C.shape[0]
        qp = self._proxqp.dense.QP(n, n_eq, n_in)
        qp.settings.eps_abs = self.eps_abs
        qp.settings.eps_rel = 0.0
        qp.settings.max_iter = self.max_iter
        qp.settings.max_iter_in = self.max_iter_in
        # our QPs are bounded below (convex, least-squares or SPD cost): a "dual infeasible"
        # verdict can only be a false positive of a cost whose eigenvalues span many decades
        qp.settings.eps_dual_inf = 1e-30
        # proxsuite's primal-infeasibility test (default 1e-4) fires at the first iteration on
        # feasible floating-base QPs; a genuinely infeasible QP runs into the iteration caps
        qp.settings.eps_primal_inf = 1e-12
        qp.settings.verbose = False
        qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        qp.init(problem.H, problem.g, *self._constraints(problem))
        return qp

    @staticmethod
    def _constraints(problem: QPProblem) -> tuple[Any, ...]:
        A, b = (problem.A, problem.b) if problem.A.shape[0] else (None, None)
        C, lo, hi = (problem.C, problem.l, problem.u) if problem.C.shape[0] else (None, None, None)
        return A, b, C, lo, hi

    def solve(self, problem: QPProblem, slot: str = "", start: Array | None = None) -> QPSolution:
        """1. When ``guess_active_set``: the slot's previous active set, then the rows at a bound at
        ``start`` (if given), each searched a row either way (:func:`wbc.qp.active_set.solve_from`);
        a set the KKT conditions prove optimal is the answer, at round-off (status
        ``"solved on the previous active set"``).
        2. Otherwise proxsuite, warm-started from the slot's previous solution with the
        preconditioner of its first QP; should that fail, once more from scratch (a cold start and
        a fresh preconditioner), which then becomes the slot's QP; should that fail too (or a fresh
        QP fail at once), the rescue backend (daqp), and the status says so.
        3. When ``refine``: proxsuite's answer (good to its tolerances, ~1e-10 on a normalised
        problem) is replaced by the KKT point of its active set, searched as in 1, where that is
        proved optimal (status ``"...; refined"``). The slot keeps the active set for the next tick.

        Steps 1 and 3 are taken on QPs of at least ``kkt_min_variables`` variables only."""
        key = (slot, problem.n, problem.A.shape[0], problem.C.shape[0])
        kkt = problem.n >= self.kkt_min_variables
        if self.guess_active_set and kkt:
            for guess in self._guesses(problem, key, start):
                found = active_set.solve_from(problem, guess, self.active_set_solves)
                if found is not None:
                    point, self._active[key] = found
                    return _finish(problem, point.x, True, GUESSED, 0)
        solution = self._solve_proxsuite(problem, key)
        qp = self._qps.get(key)  # gone after a rescue
        if not (solution.found and qp is not None and kkt):
            self._active.pop(key, None)
            return solution
        active = ActiveSet.of_solution(problem, solution.x, np.asarray(qp.results.z, dtype=float))
        self._active[key] = active
        if self.refine:
            found = active_set.solve_from(problem, active, self.active_set_solves)
            if found is not None:
                point, self._active[key] = found
                return _finish(problem, point.x, True, f"{solution.status}; refined", solution.iterations)
        return solution

    def _guesses(self, problem: QPProblem, key: tuple[str, int, int, int], start: Array | None) -> Iterator[ActiveSet]:
        """The slot's previous active set, then the bounds active at ``start``, each made only when
        the one before it failed."""
        previous = self._active.get(key)
        if previous is not None:
            yield previous
        if start is not None:
            yield ActiveSet.at_point(problem, start)

    def _solve_proxsuite(self, problem: QPProblem, key: tuple[str, int, int, int]) -> QPSolution:
        qp = self._qps.get(key)
        fresh = qp is None
        if qp is None:
            qp = self._qps[key] = self._new_qp(problem)
        else:
            A, b, C, lo, hi = self._constraints(problem)
            qp.update(H=problem.H, g=problem.g, A=A, b=b, C=C, l=lo, u=hi, update_preconditioner=False)
        qp.solve()
        solution = self._result(problem, qp)
        if solution.found:
            return solution
        if not fresh:
            qp = self._qps[key] = self._new_qp(problem)
            qp.solve()
            solution = self._result(problem, qp)
            if solution.found:
                return solution
        if self.rescue is None:
            return solution
        del self._qps[key]  # a failed iterate is no warm start
        rescued = self.rescue.solve(problem, key[0])
        if not rescued.found:
            return solution
        return rescued._replace(status=f"{solution.status}; rescued by {self.rescue.name}")

    def _result(self, problem: QPProblem, qp: Any) -> QPSolution:
        info = qp.results.info
        code = info.status
        if code == self._solved:
            return _finish(problem, qp.results.x, True, "PROXQP_SOLVED", info.iter)
        status = str(code).rsplit(".", 1)[-1]
        ok = code == self._max_iter and max(info.pri_res, info.dua_res) <= self.accept_abs
        if ok:
            status = f"{status} (accepted: residuals {info.pri_res:.1e}, {info.dua_res:.1e})"
        return _finish(problem, qp.results.x, ok, status, info.iter)


class _DenseCsc:
    """The CSC layout of a dense ``rows x cols`` matrix storing every entry (zeros included; only
    the upper triangle if ``upper``), so that the sparsity pattern OSQP sees never changes; built
    once per shape, after which :meth:`data` is one fancy-indexing gather."""

    def __init__(self, rows: int, cols: int, upper: bool) -> None:
        if upper:
            r = [i for j in range(cols) for i in range(j + 1)]
            c = [j for j in range(cols) for _ in range(j + 1)]
            indptr = np.concatenate([[0], np.cumsum(np.arange(1, cols + 1))])
        else:
            r = [i for _ in range(cols) for i in range(rows)]
            c = [j for j in range(cols) for _ in range(rows)]
            indptr = np.arange(cols + 1) * rows
        self.rows, self.cols = np.array(r, dtype=np.int64), np.array(c, dtype=np.int64)
        self.indptr = indptr.astype(np.int64)
        self.shape = (rows, cols)

    def data(self, M: Array) -> Array:
        return np.asarray(M[self.rows, self.cols], dtype=float)

    def matrix(self, M: Array) -> Any:
        import scipy.sparse as sp

        return sp.csc_matrix((self.data(M), self.rows.copy(), self.indptr), shape=self.shape)


class OsqpBackend(Backend):
    """OSQP (ADMM on the sparse KKT system) with solution polishing, one solver per (slot, shape)."""

    name = "osqp"

    def __init__(self, eps_abs: float = 1e-7, max_iter: int = 20000) -> None:
        _require("osqp", INSTALL_HINTS["osqp"])
        import osqp

        self._osqp = osqp
        self.settings = dict(
            eps_abs=eps_abs, eps_rel=0.0, max_iter=max_iter, polishing=True, verbose=False,
            polish_refine_iter=10, warm_starting=True,
        )
        self._solvers: dict[tuple[str, int, int], tuple[Any, _DenseCsc, _DenseCsc]] = {}

    def solve(self, problem: QPProblem, slot: str = "") -> QPSolution:
        K = np.vstack([problem.A, problem.C])
        lo = np.concatenate([problem.b, problem.l])
        hi = np.concatenate([problem.b, problem.u])
        key = (slot, problem.n, K.shape[0])
        entry = self._solvers.get(key)
        if entry is None:
            layout_P, layout_K = _DenseCsc(problem.n, problem.n, True), _DenseCsc(K.shape[0], problem.n, False)
            solver = self._osqp.OSQP()
            solver.setup(layout_P.matrix(problem.H), problem.g, layout_K.matrix(K), lo, hi, **self.settings)
            self._solvers[key] = (solver, layout_P, layout_K)
        else:
            solver, layout_P, layout_K = entry
            solver.update(Px=layout_P.data(problem.H), Ax=layout_K.data(K), q=problem.g, l=lo, u=hi)
        res = solver.solve(raise_error=False)
        status = str(res.info.status)
        ok = status.lower().startswith("solved") and "inaccurate" not in status.lower()
        return _finish(problem, res.x, ok, status, int(res.info.iter))


#: tolerances wbc asks of qpsolvers backends whose defaults are loose (the others keep theirs)
QPSOLVERS_DEFAULTS: dict[str, dict[str, float]] = {}


class QpsolversBackend(Backend):
    """Any backend of the ``qpsolvers`` package, by name (``qpsolvers:daqp``, ``qpsolvers:proxqp``, ...)."""

    def __init__(self, solver: str, **options: Any) -> None:
        _require("qpsolvers", INSTALL_HINTS["qpsolvers"])
        if importlib.util.find_spec("proxsuite") is not None:
            import_proxsuite()  # before qpsolvers imports it (see use_portable_proxsuite)
        import qpsolvers

        self._qpsolvers = qpsolvers
        if solver not in qpsolvers.available_solvers:
            raise BackendNotInstalled(
                f"qpsolvers backend {solver!r} is not installed; installed: "
                f"{', '.join(qpsolvers.available_solvers)}; install it with: pip install qpsolvers[{solver}] "
                f"(or pip install {solver})"
            )
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        options = {**QPSOLVERS_DEFAULTS.get(solver, {}), **options}
        self.needs_strictly_convex = solver not in ("proxqp", "osqp", "clarabel", "piqp", "scs")
        self.options = options

    def solve(self, problem: QPProblem, slot: str = "") -> QPSolution:
        finite_hi, finite_lo = np.isfinite(problem.u), np.isfinite(problem.l)
        G = np.vstack([problem.C[finite_hi], -problem.C[finite_lo]])
        h = np.concatenate([problem.u[finite_hi], -problem.l[finite_lo]])
        qp = self._qpsolvers.Problem(
            problem.H, problem.g,
            G if G.shape[0] else None, h if h.size else None,
            problem.A if problem.A.shape[0] else None, problem.b if problem.b.size else None,
        )
        try:
            sol = self._qpsolvers.solve_problem(qp, solver=self.solver, **self.options)
        except Exception as exc:  # a backend error becomes a failed solve, reported in the status
            return _finish(problem, None, False, f"{type(exc).__name__}: {exc}", 0)
        return _finish(problem, sol.x, bool(sol.found), "found" if sol.found else "not found", 0)


SOLVER_NAMES = ("oracle", "proxsuite", "proxsuite-raw", "osqp", "qpsolvers:<backend>")


def make_backend(name: str) -> Backend:
    """The backend for a solver name (not ``"oracle"``, which needs no QP)."""
    if name == "proxsuite":
        return ProxsuiteBackend()
    if name == "proxsuite-raw":
        return ProxsuiteBackend(guess_active_set=False, refine=False)
    if name == "proxsuite-polish":  # its KKT step on the active set is now part of "proxsuite"
        warnings.warn("solver 'proxsuite-polish' is now 'proxsuite' (which refines on the active set)",
                      DeprecationWarning, stacklevel=2)
        return ProxsuiteBackend()
    if name == "osqp":
        return OsqpBackend()
    if name.startswith("qpsolvers:") and len(name) > len("qpsolvers:"):
        return QpsolversBackend(name.split(":", 1)[1])
    raise UnknownChoiceError("solver", name, SOLVER_NAMES)
