"""A stack's entries and its plan: the enabled tasks grouped by level, made when the stack changes.

A tick reads the stack through a :class:`StackPlan`: the enabled entries' ``(task, weight)`` by level, highest
priority first (insertion order inside a level), whether every one of them is a plain motion task (its rows
``A qdd = b`` are all it hands its level: :meth:`wbc.tasks.base.Task.contribute`), and whether some entry has
not started yet (its start checks are due at the next build). The plan is made again after any change of an
entry (a field of a :class:`StackEntry` set, through the controller's methods or directly) or of the entries
themselves (added, removed): every change counts in :attr:`StackEntry.edits`, which a plan remembers. A
change of a task itself (its target, its gains) needs no new plan: the tick calls the task.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from wbc.robot import Terms
from wbc.tasks.base import StackTask, Task, TaskRows

Array = npt.NDArray[np.float64]


@dataclass
class StackEntry:
    """A task's place in a stack: its name, priority level, weight within the level, and switch."""

    name: str
    task: StackTask
    level: int
    weight: float
    enabled: bool = True
    started: bool = False
    """the entry has acted in a build since it was added or last enabled (its start checks passed)"""

    edits: ClassVar[int] = 0
    """the changes of every entry so far (a field set, ``started`` aside, or an entry removed), in this process"""

    def __setattr__(self, name: str, value: object) -> None:
        super().__setattr__(name, value)
        if name != "started":
            StackEntry.edits += 1


class StackPlan:
    """The enabled entries of a stack by level (module docstring), as of :attr:`StackEntry.edits` ``edits``."""

    __slots__ = ("edits", "entries", "levels", "motion", "motion_only", "needs_start")

    def __init__(self, entries: Iterable[StackEntry], edits: int) -> None:
        by_level: dict[int, list[StackEntry]] = {}
        for entry in entries:
            if entry.enabled:
                by_level.setdefault(entry.level, []).append(entry)
        self.edits = edits
        self.entries = [entry for level in sorted(by_level) for entry in by_level[level]]
        """the enabled entries, by level then insertion order"""
        self.levels = [tuple((entry.task, entry.weight) for entry in by_level[level]) for level in sorted(by_level)]
        """each non-empty level's ``(task, weight)``, highest priority first"""
        self.motion = [tuple((task, weight) for task, weight in level if isinstance(task, Task))
                       for level in self.levels]
        """:attr:`levels`' motion tasks"""
        self.motion_only = all(isinstance(entry.task, Task) and type(entry.task).contribute is Task.contribute
                               for entry in self.entries)
        """every enabled task hands its level motion rows only, as :meth:`Task.contribute` (no force rows, no
        press): :meth:`motion_rows` and :meth:`task_levels` are then the levels' rows"""
        self.needs_start = any(not entry.started for entry in self.entries)
        """some enabled entry has not started: the next build runs the start checks"""

    def motion_rows(self, terms: Terms, t: float) -> list[list[tuple[TaskRows, float]]]:
        """Each level's ``(rows, weight)`` at this tick, where :attr:`motion_only` (as :meth:`Task.contribute`
        hands them over)."""
        return [[(task.compute(terms, t), weight) for task, weight in level] for level in self.motion]

    def task_levels(self, terms: Terms, t: float) -> list[tuple[Array, Array]]:
        """Each level's ``(A_i, b_i)`` at this tick (:func:`stacked`), where :attr:`motion_only`."""
        out: list[tuple[Array, Array]] = []
        for level in self.motion:
            if len(level) == 1 and level[0][1] == 1.0:
                A, b = level[0][0].compute(terms, t)
                out.append((A, b))
            else:
                out.append(stacked([(task.compute(terms, t), weight) for task, weight in level], terms.M.shape[0]))
        return out


def stacked(rows: list[tuple[TaskRows, float]], nv: int) -> tuple[Array, Array]:
    """One level's ``(A, b)``: its tasks' rows stacked, each scaled by ``sqrt(weight)`` (one task of weight 1
    as it is; no rows: shape ``(0, nv)``)."""
    if len(rows) == 1 and rows[0][1] == 1.0:
        return rows[0][0].A, rows[0][0].b
    if not rows:
        return np.zeros((0, nv)), np.zeros(0)
    scale = [math.sqrt(w) for _, w in rows]  # a weight of 1 leaves its rows as they are (1.0 * x is x)
    return (np.vstack([r.A if s == 1.0 else s * r.A for (r, _), s in zip(rows, scale, strict=True)]),
            np.concatenate([r.b if s == 1.0 else s * r.b for (r, _), s in zip(rows, scale, strict=True)]))
