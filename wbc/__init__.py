"""wbc: QP-based whole-body control on the Gauss-principle framework.

Every task is an acceleration-level equality ``A qdd = b``; each tick solves a
QP whose Hessian is the metric ``N``, with strict priorities by a cascade of
levels. The paper's closed forms (:mod:`wbc.oracle`) are the reference the QP
must match.
"""

from wbc import errors, oracle, tasks, trajectories
from wbc.cascade import Hierarchy, Level, solve_cascade
from wbc.config import StackError, dump_stack, load_stack, write_stack
from wbc.controller import Controller, TickResult, TickStatus
from wbc.metrics import Metric
from wbc.robot import Robot, RobotInfo, Terms
from wbc.robots import load_robot, shipped_robots
from wbc.stack_plan import StackEntry

__version__ = "0.1.0"


def __getattr__(name: str) -> object:
    """``wbc.Client`` (the control service's client, :mod:`wbc.service`) on first use, so that
    ``import wbc`` does not import ZeroMQ."""
    if name == "Client":
        from wbc.service.client import Client

        return Client
    raise AttributeError(f"module 'wbc' has no attribute {name!r}")


__all__ = [
    "Client",
    "Controller",
    "Hierarchy",
    "Level",
    "Metric",
    "Robot",
    "RobotInfo",
    "StackEntry",
    "StackError",
    "Terms",
    "TickResult",
    "TickStatus",
    "dump_stack",
    "errors",
    "load_robot",
    "load_stack",
    "oracle",
    "shipped_robots",
    "solve_cascade",
    "tasks",
    "trajectories",
    "write_stack",
]
