"""A 6D contact's force bounds are the sole's contact wrench cone: the wrenches that four corner forces,
each inside its friction pyramid, can make. The reference is that definition, checked by non-negative
least squares on the cone's 16 generating rays (4 corners x 4 pyramid edges)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls

from wbc.contacts import Contact6D


def generators(lx: float, ly: float, mu: float) -> np.ndarray:
    """Columns ``(f, p x f)`` for each corner ``p`` and each edge ``f = (+-mu, +-mu, 1)`` of its pyramid."""
    rays = []
    for x, y in itertools.product((lx, -lx), (ly, -ly)):
        for a, b in itertools.product((mu, -mu), (mu, -mu)):
            f = np.array([a, b, 1.0])
            rays.append(np.concatenate([f, np.cross([x, y, 0.0], f)]))
    return np.array(rays).T


def in_bounds(contact: Contact6D, w: np.ndarray, slack: float = 0.0) -> bool:
    C, lo, hi = contact.force_bounds(1.0)
    Cw = C @ w
    return bool(np.all(Cw <= hi + slack) and np.all(Cw >= lo - slack))


sizes = st.tuples(st.floats(0.02, 0.2), st.floats(0.01, 0.1), st.floats(0.1, 1.2))


@settings(max_examples=60, deadline=None)
@given(sizes, st.integers(0, 2**32 - 1))
def test_the_bounds_are_the_corner_forces_wrench_cone(size: tuple[float, float, float], seed: int) -> None:
    """Random wrenches (normal force 100 N; everything else over and beyond the cone): a wrench is within the
    bounds exactly when non-negative corner forces in their pyramids make it. Wrenches within 1e-6 of the
    cone's boundary, where the two tests may round either way, are left out."""
    lx, ly, mu = size
    contact = Contact6D("sole", lx=lx, ly=ly, mu=mu, f_max=1e4)
    G = generators(lx, ly, mu)
    rng = np.random.default_rng(seed)
    fz = 100.0
    scale = fz * np.array([mu, mu, 1.0, ly, lx, mu * (lx + ly)])
    checked = 0
    for _ in range(50):
        w = rng.uniform(-1.0, 1.0, 6) * scale
        w[2] = fz
        residual = nnls(G, w)[1]
        inside, outside = in_bounds(contact, w, slack=-1e-6 * fz), not in_bounds(contact, w, slack=1e-6 * fz)
        if inside:
            assert residual < 1e-6 * fz
        elif outside:
            assert residual > 1e-9 * fz
        checked += inside or outside
    assert checked >= 45


def test_the_yaw_moment_left_shrinks_with_the_tangential_force() -> None:
    """With no tangential force and the centre of pressure centred the sole resists mu (lx + ly) f_z about its
    normal; with f_x at the friction limit the corners' x friction is used up and mu lx f_z is left (the y
    friction, on the lever arm lx)."""
    lx, ly, mu, fz = 0.1, 0.05, 0.5, 100.0
    contact = Contact6D("sole", lx=lx, ly=ly, mu=mu)
    for fx, most in ((0.0, mu * (lx + ly) * fz), (mu * fz, mu * lx * fz)):
        for sign in (1.0, -1.0):
            assert in_bounds(contact, np.array([fx, 0.0, fz, 0.0, 0.0, sign * 0.99 * most]))
            assert not in_bounds(contact, np.array([fx, 0.0, fz, 0.0, 0.0, sign * 1.01 * most]))
