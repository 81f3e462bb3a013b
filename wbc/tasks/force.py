"""Contact-force regularisation: bring a contact's force toward a reference (floating base).

Unlike the motion tasks, its rows act on the contact's force ``f_c`` (the QP's force variables,
see :mod:`wbc.floating`), not on ``qdd``:

.. math:: f_c = f_{c,ref}

with ``f_ref`` a fixed wrench (the contact frame's ``(f, tau)`` [N, N m], or ``f`` [N] for a point
contact), or, by default, the contact's *static share* ``f_0``: the least-norm forces that carry
the robot at rest (:func:`wbc.floating.static_share`). Placed in a level with a small weight
beside other tasks (e.g. the rest posture), it regularises the force distribution, e.g. keeps
the centre of pressure away from the sole's edges where a metric would put it. A contact that is
not active at a tick (ramped out) contributes no rows.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from wbc.errors import ShapeError, TaskError
from wbc.robot import Robot, Terms
from wbc.tasks.base import Array, Task, TaskRows


class ContactForce(Task):
    """``f_c = f_ref`` on the contact named ``contact`` (``target=None``: its static share)."""

    type_name = "contact_force"

    def __init__(self, contact: str, target: npt.ArrayLike | None = None) -> None:
        super().__init__(0.0, 0.0, 0)  # no gains: the rows are ``I f_c = f_ref``
        self.contact = contact
        self.target: Array | None = None
        if target is not None:
            self.set_target(target)

    def bind(self, robot: Robot) -> None:
        if not robot.floating_base:
            raise TaskError(f"a contact force task needs a floating base with contacts; {robot.name} has a fixed base")
        super().bind(robot)

    def set_target(self, target: npt.ArrayLike | None) -> None:
        """A wrench in the contact frame (6 values for a 6D contact, 3 for a point), or ``None``: the static share."""
        if target is None:
            self.target = None
            return
        arr = np.asarray(target, dtype=float)
        if arr.ndim != 1 or arr.size not in (3, 6) or not np.all(np.isfinite(arr)):
            raise ShapeError(f"a contact force target is 3 (point) or 6 (6D) finite numbers, got {target!r}")
        self.target = arr

    def reference(self, static: Array) -> Array:
        """``f_ref`` given the contact's static share; checks the target's size against it."""
        if self.target is None:
            return static
        if self.target.size != static.size:
            raise ShapeError(f"contact {self.contact!r} has {static.size} force components; the target has "
                             f"{self.target.size}")
        return self.target

    def compute(self, terms: Terms, t: float) -> TaskRows:
        raise TaskError("a contact force task acts on the QP's force variables, not on qdd; the controller "
                        "assembles its rows (see wbc.floating)")

    def error(self, terms: Terms, t: float) -> Array:
        """Not a function of the state (the force is the QP's): NaN; the forces are in ``TickResult.forces``."""
        return np.full(self.dim if self.target is None else self.target.size, np.nan)
