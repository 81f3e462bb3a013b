"""Contact-force regularisation: bring a contact's force toward a reference (floating base).

A :class:`~wbc.tasks.ForceTask`: its rows act on the contact's force ``f_c`` (the QP's force variables,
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

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from wbc.errors import ShapeError
from wbc.registry import TASKS, BuildContext, Param
from wbc.spec import Node, kind_text
from wbc.tasks.base import Array, ForceTask

if TYPE_CHECKING:
    from wbc.controller import Controller


@TASKS.register
class ContactForce(ForceTask):
    """``f_c = f_ref`` on the contact named ``contact`` (``target=None``: its static share)."""

    type_name = "contact_force"
    summary = "a contact's force toward a wrench, or its static share of the weight (floating base)"
    parameters = (Param("contact", "contact name"),
                  Param("target", "static, or 3 (point) / 6 (6D) numbers", "N, N m", "static"))

    def __init__(self, contact: str, target: npt.ArrayLike | None = None) -> None:
        super().__init__(contact)
        self.target: Array | None = None
        self.size: int | None = None
        """the contact's number of force components, known once the task is in a controller"""
        if target is not None:
            self.set_target(target)

    def attach(self, controller: Controller) -> None:
        """The contact must be in ``controller``, and a wrench target have its number of components."""
        super().attach(controller)
        size = controller.contacts[self.contact].dim
        if self.target is not None and self.target.size != size:
            raise ShapeError(self._wrong_size(size, self.target.size))
        self.size = size

    def set_target(self, target: npt.ArrayLike | None) -> None:
        """A wrench in the contact frame (6 values for a 6D contact, 3 for a point), or ``None``: the static share."""
        if target is None:
            self.target = None
            return
        try:
            arr = np.asarray(target, dtype=float)
        except (TypeError, ValueError):
            arr = np.full(1, np.nan)
        if arr.ndim != 1 or arr.size not in (3, 6) or not np.all(np.isfinite(arr)):
            raise ShapeError(f"a contact force target is 3 (point) or 6 (6D) finite numbers, got {target!r}")
        if self.size is not None and arr.size != self.size:
            raise ShapeError(self._wrong_size(self.size, arr.size))
        self.target = arr

    def _wrong_size(self, size: int, given: int) -> str:
        return f"contact {self.contact!r} has {size} force components; the target has {given}"

    def reference(self, static: Array) -> Array:
        """``f_ref`` given the contact's static share; checks the target's size against it."""
        if self.target is None:
            return static
        if self.target.size != static.size:
            raise ShapeError(self._wrong_size(static.size, self.target.size))
        return self.target

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> ContactForce:
        return cls(node.string("contact", required=True), _read_target(node))

    def set_target_from_spec(self, node: Node, context: BuildContext) -> None:
        self.set_target(_read_target(node))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "contact": self.contact,
                "target": "static" if self.target is None else self.target.tolist()}


def _read_target(node: Node) -> Array | None:
    """The ``target`` of a contact force task: ``static`` (None) or a wrench."""
    target = node.raw("target", "static")
    if target == "static":
        return None
    if not isinstance(target, list):
        raise node.error("target", f"a contact force target is 'static' (the contact's share of the weight) "
                         f"or a list of 3 or 6 numbers, got {kind_text(target)}")
    return node.vector("target", len(target))
