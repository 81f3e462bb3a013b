"""The QP handed to a backend, and its solution: typed, shapes normalised once.

.. math:: \\min_x \\tfrac12 x^T H x + g^T x \\quad \\text{s.t.}\\quad
          A x = b, \\qquad l \\le C x \\le u

A problem can be saved to ``.npz`` and loaded again, to replay a failing tick.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from wbc.errors import ShapeError

Array = npt.NDArray[np.float64]


class QPProblem(NamedTuple):
    """``H (n, n)``, ``g (n,)``, ``A (m_eq, n)``, ``b (m_eq,)``, ``C (m_in, n)``, ``l, u (m_in,)``."""

    H: Array
    g: Array
    A: Array
    b: Array
    C: Array
    l: Array
    u: Array

    @property
    def n(self) -> int:
        return int(self.g.size)

    @staticmethod
    def make(
        H: Array,
        g: Array,
        A: Array | None = None,
        b: Array | None = None,
        C: Array | None = None,
        l: Array | None = None,
        u: Array | None = None,
    ) -> QPProblem:
        """Build a problem, turning missing constraints into ``(0, n)`` blocks and checking shapes."""
        n = g.size
        A = np.zeros((0, n)) if A is None else A
        b = np.zeros(0) if b is None else b
        C = np.zeros((0, n)) if C is None else C
        l = np.full(C.shape[0], -np.inf) if l is None else l
        u = np.full(C.shape[0], np.inf) if u is None else u
        if H.shape != (n, n) or A.shape[1:] != (n,) or C.shape[1:] != (n,):
            raise ShapeError(f"QP shapes do not agree: H {H.shape}, g {g.shape}, A {A.shape}, C {C.shape}")
        if b.shape != (A.shape[0],) or l.shape != (C.shape[0],) or u.shape != (C.shape[0],):
            raise ShapeError(f"QP right-hand sides do not agree: b {b.shape}, l {l.shape}, u {u.shape}")
        return QPProblem(H, g, A, b, C, l, u)

    def objective(self, x: Array) -> float:
        return float(0.5 * x @ self.H @ x + self.g @ x)

    def primal_residual(self, x: Array) -> float:
        """Largest violation of the equalities and inequalities at ``x``."""
        eq = float(np.max(np.abs(self.A @ x - self.b), initial=0.0))
        cx = self.C @ x
        ineq = float(np.max(np.maximum(self.l - cx, cx - self.u), initial=0.0))
        return max(eq, ineq)

    def save(self, path: str | Path) -> None:
        np.savez(path, **self._asdict())

    @staticmethod
    def load(path: str | Path) -> QPProblem:
        with np.load(path) as f:
            return QPProblem(*(np.array(f[k]) for k in QPProblem._fields))


class QPSolution(NamedTuple):
    """``x`` (finite only when ``found``), the backend's status text, its iteration count, and the inequality
    rows' multipliers ``z`` where the backend gives them (``> 0`` pushing on the upper bound, ``< 0`` on the
    lower, 0 off the active set; None otherwise). ``QPProblem.primal_residual(x)`` gives the constraint
    violation on demand."""

    x: Array
    found: bool
    status: str
    iterations: int
    z: Array | None = None
