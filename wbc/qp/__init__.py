"""QP problems and the backends that solve them."""

from wbc.qp.backends import SOLVER_NAMES, Backend, OsqpBackend, ProxsuiteBackend, QpsolversBackend, make_backend
from wbc.qp.problem import QPProblem, QPSolution

__all__ = [
    "SOLVER_NAMES",
    "Backend",
    "OsqpBackend",
    "ProxsuiteBackend",
    "QPProblem",
    "QPSolution",
    "QpsolversBackend",
    "make_backend",
]
