"""QP backends behind one interface: ``Backend.solve(problem, slot, start) -> QPSolution``.

The cascade (:mod:`wbc.cascade`) solves every tick exactly by nested null spaces; a QP backend is asked only
where inequalities bind, to find the active set (the answer is then the exact solve on it). ``slot`` names
the place of the QP in the tick: backends that keep state (proxsuite, osqp) keep one solver object per slot
and problem shape, warm-started from the previous tick.

=======================  ==========================================  ==============================
solver name              backend                                     tolerance
=======================  ==========================================  ==============================
``daqp`` (default)       DAQP, a dual active-set solver in C          exact on its active set
``proxsuite``            proxsuite's dense ProxQP, warm-started       ``1e-12`` absolute (``1e-9``
                         (a failed QP retried cold, then by DAQP)     accepted at the iteration cap)
``osqp``                 OSQP (sparse ADMM), polished                 ``1e-7`` then polishing
``qpsolvers:<name>``     any qpsolvers backend                        the backend's own
=======================  ==========================================  ==============================

``proxsuite-raw`` and ``proxsuite-polish``, former names, are read as ``proxsuite`` with a warning.
"""

from __future__ import annotations

import importlib.util
import inspect
import platform
import sys
import warnings
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from wbc.errors import BackendNotInstalled, UnknownChoiceError
from wbc.qp.problem import Array, QPProblem, QPSolution

INSTALL_HINTS = {
    "proxsuite": "pip install proxsuite",
    "osqp": "pip install osqp",
    "qpsolvers": "pip install qpsolvers",
}


def use_portable_proxsuite() -> bool:
    """Load proxsuite's portable build, unless this process has loaded proxsuite already; True if the portable
    build is the one loaded. Call it before anything imports proxsuite (``wbc serve`` and ``wbc replay`` do).

    proxsuite's package loader picks its AVX2 or AVX-512 build on a CPU that has them, and their answers depend
    on where the QP object's buffers lie on the heap. Where proxsuite is the backend (``solver: proxsuite``) that
    reaches the torques: on the 2000 states of ``talos_balance``'s recorded loop with the joint speeds perturbed
    (0.05 rad/s), 3 identical controllers in one process gave different torques on 45-49 of them (by up to
    1.1e-7 relative), so a session and its replay would not agree bit for bit; with the portable build, on none.
    The default backend, DAQP, does not depend on the build; the library keeps proxsuite's own choice: only the
    service's processes load this one.
    """
    if "proxsuite" not in sys.modules:
        machine = platform.machine
        # proxsuite/__init__.py loads the vector builds unless platform.machine() names a CPU without x86
        # vector instructions ("arm", ...): say so for the time of that import only
        platform.machine = lambda: "arm (wbc: proxsuite's portable build)"
        try:
            import proxsuite  # noqa: F401 -- imported for its side effect, the build's choice
        finally:
            platform.machine = machine
    return proxsuite_build() == "proxsuite.proxsuite_pywrap"


def proxsuite_build() -> str:
    """The proxsuite build this process has loaded (``proxsuite.proxsuite_pywrap`` is the portable one), or
    ``""`` if none yet."""
    module = sys.modules.get("proxsuite")
    return str(getattr(getattr(module, "_submodule", None), "__name__", "")) if module is not None else ""


def _require(module: str, install: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise BackendNotInstalled(f"QP backend {module!r} is not installed; install it with: {install}")


class Backend(ABC):
    """A QP solver. Subclasses convert :class:`QPProblem` to their API and back."""

    name: str
    #: True when the backend cannot take a positive semi-definite (singular) Hessian
    needs_strictly_convex: bool = False

    @abstractmethod
    def solve(self, problem: QPProblem, slot: str = "", start: Array | None = None) -> QPSolution:
        """Solve ``problem``; never raises on a failed solve (``found`` is False instead).

        ``slot`` names the QP's place in the tick (a backend may keep state per slot); ``start`` is a point
        known to be feasible and near the answer, which a backend may use or ignore."""


class _WithoutStart(Backend):
    """A backend written before ``start`` existed (``solve(problem, slot)``), adapted: ``start`` is dropped."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self.needs_strictly_convex = bool(getattr(inner, "needs_strictly_convex", False))

    def solve(self, problem: QPProblem, slot: str = "", start: Array | None = None) -> QPSolution:
        solution: QPSolution = self.inner.solve(problem, slot)
        return solution


def adapt_backend(backend: Backend) -> Backend:
    """``backend`` itself when its ``solve`` takes ``start``, else an adapter that drops it."""
    try:
        parameters = inspect.signature(backend.solve).parameters
    except (TypeError, ValueError):
        return backend
    takes_start = "start" in parameters or any(p.kind is p.VAR_KEYWORD for p in parameters.values())
    return backend if takes_start else _WithoutStart(backend)


def _finish(problem: QPProblem, x: Any, ok: bool, status: str, iterations: int, z: Any = None) -> QPSolution:
    x = np.array(x, dtype=float) if x is not None else np.full(problem.n, np.nan)
    found = bool(ok and x.shape == (problem.n,) and np.all(np.isfinite(x)))
    multipliers = None if z is None else np.array(z, dtype=float).reshape(-1)[-problem.C.shape[0]:] \
        if problem.C.shape[0] else np.zeros(0)
    return QPSolution(x, found, status, iterations, multipliers)


class DaqpBackend(Backend):
    """DAQP (Arnstroem, Bemporad, Axehill 2022), a dual active-set solver in C: exact on its final active set,
    no iteration tolerance to tune, and a time limit it honours. The QPs the cascade hands it are strictly
    convex (see :mod:`wbc.cascade`). ``time_limit`` [s], when set, bounds each solve."""

    name = "daqp"

    def __init__(self, iter_limit: int = 2000) -> None:
        _require("daqp", "pip install daqp")
        import daqp

        self._daqp = daqp
        self.iter_limit = iter_limit
        self.time_limit: float | None = None

    def solve(self, problem: QPProblem, slot: str = "", start: Array | None = None) -> QPSolution:
        m_eq, m_in = problem.A.shape[0], problem.C.shape[0]
        A = np.vstack([problem.A, problem.C]) if m_eq else problem.C
        upper = np.concatenate([problem.b, np.minimum(problem.u, _DAQP_INF)])
        lower = np.concatenate([problem.b, np.maximum(problem.l, -_DAQP_INF)])
        sense = np.zeros(m_eq + m_in, dtype=np.int32)
        sense[:m_eq] = 5  # equality
        settings: dict[str, Any] = {"iter_limit": self.iter_limit, "eq_reduction": -1, "eps_prox": 0.0}
        if self.time_limit is not None:
            settings["time_limit"] = max(self.time_limit, 1e-6)
        try:
            x, _, exitflag, info = self._daqp.solve(problem.H, problem.g, np.ascontiguousarray(A), upper, lower,
                                                    sense, **settings)
        except Exception as exc:  # a backend error becomes a failed solve, reported in the status
            return _finish(problem, None, False, f"{type(exc).__name__}: {exc}", 0)
        status = _DAQP_EXIT.get(int(exitflag), f"exit flag {int(exitflag)}")
        return _finish(problem, x, int(exitflag) > 0, status, int(info.get("iterations", 0)), info.get("lam"))


#: DAQP's infinite bound
_DAQP_INF = 1e30
_DAQP_EXIT = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
              -4: "iteration limit", -5: "not convex", -6: "initial working set overdetermined", -7: "time limit"}


class ProxsuiteBackend(Backend):
    """proxsuite's dense ProxQP; one QP object per (slot, shape), warm-started across ticks; a QP it cannot
    solve is retried cold, then handed to DAQP (the status says so)."""

    name = "proxsuite"

    def __init__(self, eps_abs: float = 1e-12, accept_abs: float = 1e-9, max_iter: int = 200, max_iter_in: int = 50,
                 rescue: bool = True) -> None:
        _require("proxsuite", INSTALL_HINTS["proxsuite"])
        import proxsuite

        self._proxqp = proxsuite.proxqp
        self.eps_abs = eps_abs
        self.accept_abs = accept_abs
        self.rescue: Backend | None = DaqpBackend() if rescue and importlib.util.find_spec("daqp") else None
        # outer x inner iterations bound the time of a hard (degenerate or infeasible) QP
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
        # our QPs are bounded below (strictly convex): a "dual infeasible" verdict is a false positive
        qp.settings.eps_dual_inf = 1e-30
        # proxsuite's primal-infeasibility test (default 1e-4) fires at the first iteration on feasible
        # floating-base QPs; a genuinely infeasible QP runs into the iteration caps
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
        """proxsuite, warm-started from the slot's previous solution with the preconditioner of its first QP;
        should that fail, once more from scratch (which then becomes the slot's QP); should that fail too,
        the rescue backend (DAQP), and the status says so."""
        key = (slot, problem.n, problem.A.shape[0], problem.C.shape[0])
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
        z = qp.results.z if problem.C.shape[0] else None
        if code == self._solved:
            return _finish(problem, qp.results.x, True, "PROXQP_SOLVED", info.iter, z)
        status = str(code).rsplit(".", 1)[-1]
        ok = code == self._max_iter and max(info.pri_res, info.dua_res) <= self.accept_abs
        if ok:
            status = f"{status} (accepted: residuals {info.pri_res:.1e}, {info.dua_res:.1e})"
        return _finish(problem, qp.results.x, ok, status, info.iter, z)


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

    def solve(self, problem: QPProblem, slot: str = "", start: Array | None = None) -> QPSolution:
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
        return _finish(problem, res.x, ok, status, int(res.info.iter), res.y)


#: tolerances wbc asks of qpsolvers backends whose defaults are loose (the others keep theirs)
QPSOLVERS_DEFAULTS: dict[str, dict[str, float]] = {}


class QpsolversBackend(Backend):
    """Any backend of the ``qpsolvers`` package, by name (``qpsolvers:daqp``, ``qpsolvers:proxqp``, ...)."""

    def __init__(self, solver: str, **options: Any) -> None:
        _require("qpsolvers", INSTALL_HINTS["qpsolvers"])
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

    def solve(self, problem: QPProblem, slot: str = "", start: Array | None = None) -> QPSolution:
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


SOLVER_NAMES = ("oracle", "daqp", "proxsuite", "osqp", "qpsolvers:<backend>")
"""the solver names a stack or a :class:`~wbc.Controller` takes (``<backend>``: any qpsolvers backend)"""


def check_solver(name: object) -> str:
    """``name`` when it is a solver name of :data:`SOLVER_NAMES` (``qpsolvers:`` followed by a backend name
    counts); raises :class:`~wbc.errors.UnknownChoiceError` listing them otherwise. Whether the backend is
    installed is checked when it is made (:func:`make_backend`)."""
    if isinstance(name, str) and (name in SOLVER_NAMES[:-1] or name in RENAMED
                                  or (name.startswith("qpsolvers:") and len(name) > len("qpsolvers:"))):
        return name
    raise UnknownChoiceError("solver", name, SOLVER_NAMES)


RENAMED = {"proxsuite-raw": "proxsuite", "proxsuite-polish": "proxsuite"}
"""former solver names: every answer is now the exact solve on the active set the QP finds, whichever QP"""


def make_backend(name: str) -> Backend:
    """The backend for a solver name (not ``"oracle"``, which needs no QP)."""
    if name in RENAMED:
        warnings.warn(f"solver {name!r} is now {RENAMED[name]!r}: every QP's active set is solved exactly",
                      DeprecationWarning, stacklevel=2)
        name = RENAMED[name]
    if name == "daqp":
        return DaqpBackend()
    if name == "proxsuite":
        return ProxsuiteBackend()
    if name == "osqp":
        return OsqpBackend()
    if name.startswith("qpsolvers:") and len(name) > len("qpsolvers:"):
        return QpsolversBackend(name.split(":", 1)[1])
    raise UnknownChoiceError("solver", name, SOLVER_NAMES)
