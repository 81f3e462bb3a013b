"""External wrenches in the model (eq. 32): the form a measured wrench takes, its checks, and its joint torque.

Contact with the environment changes the dynamics (the paper's eq. 32, ``u = M qdd + C + G + J^T F_C`` with
``F_C`` the wrench the robot exerts on the environment). wbc states it from the robot's side:

.. math:: M \\ddot q + h = u + \\sum_k J_k^T f_k, \\qquad F = -h + \\sum_k J_k^T f_k,

``f_k = -F_{C,k}`` the wrench the environment exerts ON the robot at frame ``k``, and ``F`` the model force
of every law (:mod:`wbc.oracle`). The form of ``f_ext`` everywhere (``Controller.tick(q, qd, t, f_ext=...)``,
``build``, ``solve``, a plant's ``external_wrenches``):

- a mapping ``{frame name: wrench}``, the wrench a 6-vector ``(f_x, f_y, f_z, tau_x, tau_y, tau_z)``:
  the force [N] and the moment [N m] about the frame's ORIGIN, both in WORLD axes (pinocchio's
  ``LOCAL_WORLD_ALIGNED``, the axes of :meth:`wbc.robot.Terms.frame_jacobian`, so that ``J^T f`` is its
  joint torque [N m]);
- what a force-torque sensor at the frame reads of the environment, e.g. a table pushing the hand up with
  10 N: ``{"panda_pad": [0, 0, 10, 0, 0, 0]}``;
- a frame that is not in the mapping has no measured wrench (zero).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from wbc.errors import ShapeError, as_array

if TYPE_CHECKING:
    from wbc.robot import Robot, Terms

Array = npt.NDArray[np.float64]

WrenchReadings = Mapping[str, npt.ArrayLike]
"""``f_ext`` as callers give it: ``{frame name: (f [N], tau [N m])}``, world axes, at the frame's origin"""

WRENCH_FORM = ("a mapping {frame name: [f_x, f_y, f_z, tau_x, tau_y, tau_z]}: the wrench the environment exerts on "
               "the robot at the frame's origin, world axes [N, N m]")


def check_wrenches(robot: Robot, f_ext: WrenchReadings | None) -> dict[int, Array]:
    """``f_ext`` checked (see the module docstring) as ``{frame index: wrench copy}``; ``{}`` for None.

    Raises :class:`~wbc.errors.ShapeError` (not a mapping; a wrench not 6 finite numbers, naming the frame and
    the entries) or :class:`~wbc.errors.FrameNotFound` (listing the frames), before anything is changed.
    """
    if f_ext is None:
        return {}
    if not isinstance(f_ext, Mapping):
        raise ShapeError(f"f_ext must be {WRENCH_FORM}; got {type(f_ext).__name__} {f_ext!r:.80}")
    out: dict[int, Array] = {}
    for frame, value in f_ext.items():
        if not isinstance(frame, str):
            raise ShapeError(f"f_ext: the keys are frame names (strings), got {frame!r}; f_ext must be {WRENCH_FORM}")
        index = robot.frame_id(frame)
        wrench = as_array(f"f_ext[{frame!r}]", value, ShapeError)
        if wrench.shape != (6,):
            raise ShapeError(f"f_ext[{frame!r}] must be 6 numbers (f_x, f_y, f_z [N], tau_x, tau_y, tau_z [N m], world "
                             f"axes, at the frame's origin), got shape {wrench.shape}")
        if not np.all(np.isfinite(wrench)):
            bad = np.flatnonzero(~np.isfinite(wrench)).tolist()
            raise ShapeError(f"f_ext[{frame!r}] must be finite; entries {bad} are NaN or inf: {wrench}")
        out[index] = np.array(wrench)
    return out


def joint_torque(terms: Terms, wrenches: Iterable[tuple[int, Array]]) -> Array | None:
    """``sum_k J_k^T f_k`` [N m], shape ``(nv,)``, of ``(frame index, wrench)`` pairs; None when there is none."""
    total: Array | None = None
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is the caller's to report (StateOverflow)
        for frame, wrench in wrenches:
            torque = terms.frame_jacobian(frame).T @ wrench
            total = torque if total is None else total + torque
    return total
