"""The held start of one level from the level's own factorisation, where the held rows leave the level alone.

A cascade step of one level ``D z = r`` (in the coordinates ``z`` of :mod:`wbc.qp.nullspace`, where the metric
is ``||z||``) with the previous tick's working set ``W`` held (``A z = b``, each row divided by its norm) answers
the lexicographic problem: the level's least squares on ``A z = b``, then the least ``||z||``. Where ``A N`` has
full row rank, ``N`` the null space of ``D`` (directions no task of the level sees: on a robot standing on two
feet the internal forces, with which the torque bounds are met), the held rows cost the level nothing and the
answer is

    ``z = z_D + N y``,  ``y`` the minimum-norm answer of ``A N y = b - A z_D``,

``z_D`` the level's minimum-norm least squares (``z_D`` is orthogonal to ``N``, and ``N`` orthonormal, so
``||z||^2 = ||z_D||^2 + ||y||^2``). ``A N`` counts as of full row rank where every pivot of its QR is above
:data:`~wbc.qp.active_set.CLEAR_RANK` (``A``'s rows are unit and ``N`` orthonormal: a held row that lies in the
level's own rows, ``A N`` round-off, is declined). It needs one pivoted QR of the level (and one of the small
``A N``), where the general held start
(:func:`wbc.qp.compiled_floating.held_step`, ``wbc.cascade._Run._held_start``) makes three: the held rows',
the level's in their null space, and the proof's of the level itself. The proof reads the same ``N`` for its
stage past the level (:func:`wbc.qp.active_set._pulling`): where no held row pulls, ``z`` is the step's answer.
The bounds are tested on ``x`` (to :data:`~wbc.tolerances.FEASIBILITY` of ``1 + |C_i| |x|``, as the
unconstrained answer's test), where the general held start tests them in ``z``. Where rows of ``W`` cannot be met
so, ``x = x0 + B z`` passes a bound again after a second try, or a held row pulls, the start is declined and the
general held start runs.

:func:`level_start` runs the compiled kernel where numba runs (:func:`wbc.qp.compiled_floating.level_start`),
else :func:`numpy_level_start`: the same floats, bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from wbc.qp.active_set import CLEAR_RANK, NO_NULL, Sides, _pulling
from wbc.qp.kernels import floating_kernels
from wbc.qp.nullspace import divisor_norms, min_norm, norm, row_scale
from wbc.tolerances import FEASIBILITY, PINV_RCOND

Array = npt.NDArray[np.float64]

TRIES = 2
"""solves of a start in all: the working set, then with the rows its answer passes held too (as the general held
start's first two tries)"""


class LevelStart(NamedTuple):
    """A try of the level start. Where ``proved``: the step's answer ``z`` and ``x = x0 + B z``, the rows held (the
    next tick's working set), the level in ``z`` (``D``, ``r``) and the exact solves made (one a try). Where
    declined: ``working`` the rows its last try held (the given ones and those its answers passed: the general held
    start starts from them). Either way, where the kernel made it, the level's null space ``null`` (C-ordered;
    else no rows): where declined, the general held start's proof and steps read it
    (:func:`wbc.qp.compiled_floating.held_step`'s ``known``, the same floats as their own)."""

    proved: bool
    z: Array
    x: Array
    working: Sides
    D: Array
    r: Array
    solves: int
    null: Array


def level_start(E: Array, e: Array, B: Array, x0: Array, C: Array, lo: Array, hi: Array, C_norms: Array,
                working: Sides) -> LevelStart:
    """The held start of the level ``E x = e`` (``x = x0 + B z``) with the rows ``working`` of
    ``lo <= C x <= hi`` held (``C_norms`` the ``|C_i|``): proved optimal, or declined (module docstring). In one
    compiled call where numba runs (:func:`wbc.qp.compiled_floating.level_start`, the same floats as
    :func:`numpy_level_start`, which makes no ``null``)."""
    compiled = floating_kernels()
    if compiled is not None and compiled.EINSUM_ROWS:
        status, z, x, held, D, r, solves, null = compiled.level_start(E, e, B, x0, C, lo, hi, C_norms, working,
                                                                      CLEAR_RANK, TRIES)
        if status != compiled.NOT_BLASABLE:
            return LevelStart(status == compiled.PROVED, z, x, held, D, r, solves, null)
    return numpy_level_start(E, e, B, x0, C, lo, hi, C_norms, working)


def numpy_level_start(E: Array, e: Array, B: Array, x0: Array, C: Array, lo: Array, hi: Array, C_norms: Array,
                      working: Sides) -> LevelStart:
    """:func:`level_start` by numpy and scipy (the path without numba, and the reference of the kernel)."""
    held = working.copy()
    D, r = E @ B, e - E @ x0
    k, d = D.shape
    declined = LevelStart(False, np.zeros(0), np.zeros(0), held, D, r, 0, NO_NULL)
    if k < 2 or d < 2:
        return declined
    z_level, rank, N = min_norm(D, r, row_scale(D), null=True)
    assert N is not None
    free = d - rank
    if free < 2:
        return declined
    for solve in range(TRIES):
        rows = np.flatnonzero(held)
        if not 0 < rows.size <= free:
            return declined._replace(working=held)
        Ch = C[rows]
        H = Ch @ B
        divisors = divisor_norms(H)
        A = H / divisors[:, None]
        b = (np.where(held > 0, hi, lo)[rows] - Ch @ x0) / divisors
        G = A @ N
        y, rank_G, _ = min_norm(G, b - A @ z_level, CLEAR_RANK / PINV_RCOND, null=False)
        if rank_G != rows.size:
            return declined._replace(working=held)
        z = z_level + N @ y
        if not float(np.maximum.reduce(np.abs(A @ z - b), initial=0.0)) <= FEASIBILITY * (
                1.0 + float(np.maximum.reduce(np.abs(b), initial=0.0))):
            return declined._replace(working=held)
        x = x0 + B.dot(z)
        cx = C @ x
        tol = C_norms * norm(x)
        tol += 1.0
        tol *= FEASIBILITY
        passed = (cx > hi + tol).astype(np.int8) - (cx < lo - tol).astype(np.int8)
        if passed.any():
            held = np.where(held != 0, held, passed)
            continue
        sides = held[rows].astype(float)
        stage, _, _ = _pulling([(D, r)], 0, H, sides, z, np.zeros(rows.size, dtype=bool),
                               [None, np.ascontiguousarray(N)])
        return LevelStart(stage < 0, z, x, held, D, r, solve + 1, NO_NULL)
    return declined._replace(working=held)
