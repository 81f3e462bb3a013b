"""Over-actuation by muscles (the paper's Sect. 3.1.2, eqs. 19-22): ``tau = D f``, its checks, a tick's problem.

A muscle robot's actuators are not its joints: ``nm`` muscles pull with forces ``f`` [N],
``0 <= f_i <= f_max,i``, on constant moment arms, and the joints feel

.. math:: M \\ddot q + h = D f, \\qquad D \\in \\mathbb{R}^{n_v \\times n_m}

(eq. 19 with ``u = f``), ``D[j, i]`` [m] the moment arm of muscle ``i`` about joint ``j``: ``> 0`` where
it flexes the joint (the paper's agonist), ``< 0`` where it extends it (antagonist), 0 where it does not
cross it; eq. (20) is two joints with one antagonistic pair each, ``D = [[-l, l, 0, 0], [0, 0, -l, l]]``.

:class:`Muscles` checks ``D``: finite, of shape ``(nv, nm)`` with ``nm > nv`` (more muscles than joints), of
rank ``nv`` (every joint direction can be actuated), and able to reach every torque by pulling: its columns
positively span ``R^nv``, which holds exactly when ``D`` has rank ``nv`` and some strictly positive ``f`` has
``D f = 0`` (co-contraction without torque: each muscle has an antagonist, alone or in a group) -- checked by a
linear program.

:func:`muscle_hierarchy` is a tick of such a robot, over the muscle forces ``x = f``:

- each level ``A qdd = b`` reads ``A M^-1 D f = b + A M^-1 h`` (``h`` the model's ``C + G - sum J^T f_ext``);
- cost ``(f - f_1)^T N (f - f_1)``, ``N`` a metric of the muscle forces (``nm x nm``: ``I``, ``diag(f_max^-2)``
  or a matrix), and ``f_1 = D_N^+ u_1 + (I - D_N^+ D) t``: the joint-space command ``u_1`` (joint torques)
  made by the muscles with the least ``N``-norm, ``D_N^+ = N^-1 D^T (D N^-1 D^T)^-1``, plus the *tone*
  ``t`` [N] projected on the null space of ``D`` (co-contraction: it makes no torque);
- bounds ``0 <= f <= f_max``, always: a muscle cannot push.

With no bound active, ``A = I`` (a joint trajectory, eq. 17) and ``N = I`` this is eq. (22) plus the tone,
``f = D^+ (M b + C + G) + (I - D^+ D) t`` (:func:`wbc.oracle.overactuated_inverse_dynamics`). The closed form
has no bounds: for antagonistic pairs its ``D^+ tau`` always asks one muscle of a pair to push. The QP adds what
it cannot: ``f >= 0``, which for a torque means pulling with the agonist (and co-contracting where the tone
asks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import scipy.optimize

from wbc.cascade import Hierarchy, Level
from wbc.errors import ConfigurationError, ShapeError, as_array
from wbc.spec import Node, is_number, kind_text
from wbc.tolerances import PINV_RCOND

if TYPE_CHECKING:
    from wbc.robot import Terms

Array = npt.NDArray[np.float64]

MUSCLE_KEYS = ("name", "f_max", "moment_arms")
"""keys of one muscle in a robot file's ``muscles`` list"""


@dataclass(frozen=True, eq=False)
class Muscles:
    """The muscles of a robot: ``names`` (nm), moment arms ``D`` (nv, nm) [m], maximum forces ``f_max`` (nm,)
    [N], each ``> 0``. Checked when made (see the module docstring); raises :class:`~wbc.errors.ShapeError`
    for a shape, :class:`~wbc.errors.ConfigurationError` for a rank or a torque the muscles cannot reach."""

    names: tuple[str, ...]
    D: Array
    f_max: Array

    def __post_init__(self) -> None:
        D = as_array("the muscle matrix D", self.D, ShapeError)
        f_max = as_array("the muscles' f_max", self.f_max, ShapeError)
        names = tuple(self.names)
        if D.ndim != 2 or not np.all(np.isfinite(D)):
            raise ShapeError(f"the muscle matrix D must be a finite (nv, nm) matrix of moment arms [m], got "
                             f"{'shape ' + str(D.shape) if D.ndim != 2 else 'non-finite entries'}")
        nv, nm = D.shape
        if nm <= nv:
            raise ShapeError(f"the muscle matrix D must have more columns (muscles) than rows (joints), shape (nv, nm) "
                             f"with nm > nv; got shape {D.shape}: an over-actuated robot has more muscles than joints")
        if len(names) != nm or len(set(names)) != nm or not all(isinstance(n, str) and n for n in names):
            raise ShapeError(f"the muscles need {nm} distinct names (one per column of D), got {list(names)}")
        if f_max.shape != (nm,) or not np.all(np.isfinite(f_max)) or np.any(f_max <= 0):
            raise ShapeError(f"f_max must be {nm} finite maximum forces > 0 [N], one per muscle, got {f_max}")
        s = np.linalg.svd(D, compute_uv=False)
        rank = int(np.sum(s > PINV_RCOND * s[0])) if s[0] > 0 else 0
        if rank < nv:
            _, _, Vt = np.linalg.svd(D.T)
            direction = np.round(Vt[-1], 3).tolist()
            raise ConfigurationError(f"the muscle matrix D has rank {rank}; it needs rank nv = {nv} (every joint "
                                     f"direction actuated): no muscle acts along the joint direction {direction}")
        if not _pulls_every_way(D):
            raise ConfigurationError(
                f"the muscles {list(names)} cannot make every joint torque by pulling (f >= 0): no strictly positive "
                "co-contraction of them makes zero torque; give each muscle an antagonist (a moment arm of the other "
                "sign on the same joints)")
        object.__setattr__(self, "D", np.array(D))
        object.__setattr__(self, "f_max", np.array(f_max))
        object.__setattr__(self, "names", names)

    @property
    def count(self) -> int:
        """``nm``, the number of muscles."""
        return int(self.D.shape[1])

    def torques(self, f: npt.ArrayLike) -> Array:
        """``D f`` [N m]: the joint torques of the muscle forces ``f`` [N]."""
        return np.asarray(self.D @ np.asarray(f, dtype=float))

    def pull(self, f: npt.ArrayLike) -> Array:
        """``f`` clipped to ``[0, f_max]``: what muscles commanded ``f`` make (a plant's muscles)."""
        return np.asarray(np.clip(np.asarray(f, dtype=float), 0.0, self.f_max), dtype=float)

    def forces_for(self, tau: Array) -> Array:
        """The muscle forces in ``[0, f_max]`` whose torque ``D f`` is nearest ``tau`` (a bounded least squares;
        exact where the muscles reach ``tau``): the fallback's muscle command."""
        result = scipy.optimize.lsq_linear(self.D, tau, bounds=(np.zeros(self.count), self.f_max), method="bvls")
        return np.asarray(result.x, dtype=float)


def _pulls_every_way(D: Array) -> bool:
    """True when the columns of ``D`` (of full row rank) positively span: some ``f >= 1`` has ``D f = 0``."""
    nm = D.shape[1]
    result = scipy.optimize.linprog(np.zeros(nm), A_eq=D, b_eq=np.zeros(D.shape[0]), bounds=[(1.0, None)] * nm,
                                    method="highs")
    return bool(result.status == 0)


def read_muscles(node: Node, joints: Sequence[str], nv: int) -> Muscles:
    """A robot file's ``muscles`` (a list of ``{name, f_max [N], moment_arms: {joint: arm [m]}}``) as
    :class:`Muscles` over the robot's ``joints`` (one DOF each); errors name the file, the key and the line."""
    items = node.items("muscles", required=True, non_empty=True, what="list of muscles {name, f_max, moment_arms}")
    if len(joints) != nv:
        raise node.error("muscles", f"muscles act on joints of one DOF each; this robot has {len(joints)} joints and "
                         f"{nv} DOF")
    names, columns, limits = [], [], []
    for path, spec in items:
        muscle = Node(node.source, spec, path, MUSCLE_KEYS)
        names.append(muscle.string("name", required=True))
        limits.append(muscle.number("f_max", positive=True))
        arms = muscle.raw("moment_arms", required=True)
        if not isinstance(arms, dict) or not arms:
            raise muscle.error("moment_arms", f"must be a mapping {{joint: moment arm [m]}} (> 0 flexes, < 0 extends), "
                               f"got {kind_text(arms)}")
        column = np.zeros(nv)
        for joint, arm in arms.items():
            if joint not in joints:
                raise muscle.error("moment_arms", f"unknown joint {joint!r}; the joints are {list(joints)}")
            if not is_number(arm):
                raise muscle.error("moment_arms", f"the moment arm about {joint!r} must be a finite number [m], got "
                                   f"{kind_text(arm)}")
            column[list(joints).index(joint)] = float(arm)
        columns.append(column)
    try:
        return Muscles(tuple(names), np.column_stack(columns), np.array(limits))
    except (ShapeError, ConfigurationError) as exc:
        raise node.error("muscles", str(exc)) from None


def muscles_spec(muscles: Muscles, joints: Sequence[str]) -> list[dict[str, object]]:
    """The robot file's ``muscles`` list that :func:`read_muscles` reads back."""
    return [{"name": name, "f_max": float(muscles.f_max[i]),
             "moment_arms": {joint: float(muscles.D[j, i]) for j, joint in enumerate(joints) if muscles.D[j, i] != 0}}
            for i, name in enumerate(muscles.names)]


def muscle_pinv(D: Array, N_inv: Array) -> Array:
    """``D_N^+ = N^-1 D^T (D N^-1 D^T)^-1``: the least-``N``-norm muscle forces of a torque (``N_inv = N^-1``)."""
    ND = N_inv @ D.T
    return np.asarray(ND @ np.linalg.solve(D @ ND, np.eye(D.shape[0])))


def muscle_hierarchy(terms: Terms, task_levels: list[tuple[Array, Array]], h: Array, N: Array, factor: Array | None,
                     u1: Array, tone: Array,
                     joint_bounds: tuple[npt.NDArray[np.intp], Array, Array] | None = None) -> Hierarchy:
    """The hierarchy of one tick of a muscle robot over its muscle forces (see the module docstring): ``h`` the
    model's ``C + G - sum J^T f_ext``, ``N`` the metric of the forces, ``factor`` an ``S`` with ``S S^T = N^-1``
    (or None), ``u1`` the joint-space command [N m], ``tone`` [N]. ``joint_bounds`` ``(v, lo, hi)``, the joint
    limits' ``lo <= qdd[v] <= hi`` (:mod:`wbc.joint_limits`), are rows ``lo + (M^-1 h)[v] <= (M^-1 D)[v] f <= hi
    + (M^-1 h)[v]`` under the muscles' own bounds."""
    muscles = terms.robot.muscles
    if muscles is None:
        raise ConfigurationError(f"{terms.robot.name} has no muscles")
    D = muscles.D
    Minv = terms.Minv
    MD = Minv @ D
    levels = [Level(A @ MD, b + A @ (Minv @ h)) for A, b in task_levels]
    N_inv: Array = factor @ factor.T if factor is not None else np.asarray(np.linalg.inv(N), dtype=float)
    Dp = muscle_pinv(D, N_inv)
    reference = Dp @ u1 + tone - Dp @ (D @ tone)
    nm = muscles.count
    bounds = (np.eye(nm), np.zeros(nm), muscles.f_max.copy())
    if joint_bounds is not None:
        v, lo, hi = joint_bounds
        shift = (Minv @ h)[v]
        bounds = (np.vstack([bounds[0], MD[v]]), np.concatenate([bounds[1], lo + shift]),
                  np.concatenate([bounds[2], hi + shift]))
    return Hierarchy(levels, N, reference, None, bounds, factor)
