"""What "a run failed" means, in one place: the named reasons, and the exceptions that carry the record.

A closed loop (:func:`wbc.sim.run_closed_loop`) ends early for one of these :class:`Reason`\\ s:

============  ==========================================================================================
reason        when
============  ==========================================================================================
diverged      the plant's state is NaN or inf, or beyond :data:`~wbc.tolerances.DIVERGED`, after a step
rejected      the controller rejected the plant's state (:class:`~wbc.errors.InvalidState`)
fell          floating base: the base dropped more than :data:`FALL_DROP` below its start height
stopped       a stop predicate of the caller returned a reason (a sole slid, a joint left its range, ...)
interrupted   the user pressed Ctrl-C
============  ==========================================================================================

Each raises a :class:`RunFailure` subclass whose ``record`` holds every tick done so far, so that a
failed run still has its log and its plot. Ticks that fell back to the safety command do not end a
run by themselves: they are counted in the record's statuses.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from wbc.errors import WbcError
from wbc.tolerances import DIVERGED

if TYPE_CHECKING:
    from wbc.sim.record import Record

Array = npt.NDArray[np.float64]

FALL_DROP = 0.1
"""[m] a floating base whose base origin drops this far below its start height has fallen"""


class Reason(enum.Enum):
    """Why a run ended early (see the module docstring)."""

    DIVERGED = "diverged"
    REJECTED = "rejected"
    FELL = "fell"
    STOPPED = "stopped"
    INTERRUPTED = "interrupted"


class RunFailure(WbcError, RuntimeError):
    """A closed loop ended early: ``reason``, the ``record`` of the ticks done, the ``tick`` index at which it
    stopped and the plant time ``t`` [s]."""

    def __init__(self, reason: Reason, message: str, record: Record, tick: int, t: float) -> None:
        super().__init__(message)
        self.reason = reason
        self.record = record
        self.tick = tick
        self.t = t


class PlantDiverged(RunFailure):
    """The plant's state became non-finite (or huge), or the controller rejected it."""


class RobotFell(RunFailure):
    """A floating-base robot fell (:data:`FALL_DROP`)."""


class RunStopped(RunFailure):
    """A stop predicate of the caller ended the run."""


class RunInterrupted(RunFailure):
    """Ctrl-C ended the run."""


EXCEPTIONS: dict[Reason, type[RunFailure]] = {
    Reason.DIVERGED: PlantDiverged, Reason.REJECTED: PlantDiverged, Reason.FELL: RobotFell,
    Reason.STOPPED: RunStopped, Reason.INTERRUPTED: RunInterrupted,
}


def diverged(q: Array, qd: Array) -> bool:
    """The state is NaN, inf or beyond :data:`~wbc.tolerances.DIVERGED` (whose square would overflow)."""
    return not (float(np.max(np.abs(q))) < DIVERGED and float(np.max(np.abs(qd))) < DIVERGED)  # NaN: True


def fell(base_height: float, start_height: float, drop: float = FALL_DROP) -> bool:
    """The base origin is more than ``drop`` [m] below where it started."""
    return start_height - base_height > drop
