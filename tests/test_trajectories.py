"""The trajectories' samples (``wbc.trajectories``) against their formulas."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wbc.trajectories import Sinusoid


@given(t=st.floats(0.0, 20.0), phase=st.floats(-4.0, 4.0), fade_in=st.sampled_from([0.0, 1.5]),
       frequency=st.floats(0.05, 5.0))
@settings(max_examples=300, deadline=None)
def test_a_sinusoid_of_one_phase_samples_as_its_arrays_do(t: float, phase: float, fade_in: float,
                                                          frequency: float) -> None:
    """A sinusoid whose components share their phase takes one sine and cosine of floats a sample: the values of the
    arrays' formula (``np.sin`` of the phases), to the last bit where numpy's sine is libm's (an AVX-512 numpy's own
    may differ by an ulp), in and after the fade-in; one of several phases takes the arrays' path."""
    center, amplitude = np.array([0.1, -0.2, 0.3]), np.array([0.0, 0.05, -0.02])
    one = Sinusoid(center, amplitude, frequency, phase, fade_in)
    several = Sinusoid(center, amplitude, frequency, [phase, phase, phase + 1e-9], fade_in)
    assert one._one_phase == phase and several._one_phase is None
    w = 2.0 * np.pi * frequency
    arg = w * t + np.full(3, phase)
    s, c = np.sin(arg), np.cos(arg)
    e, de, dde = one.envelope(t)
    want = (center + e * amplitude * s, amplitude * (de * s + e * w * c),
            amplitude * (dde * s + 2.0 * de * w * c - e * w * w * s))
    for got, expected in zip(one.sample(t), want, strict=True):
        np.testing.assert_allclose(got, expected, rtol=4e-16, atol=1e-300)
    with pytest.raises(ValueError, match="read-only"):
        one.phase[0] = 1.0
    one.phase = [0.0, 0.5, 1.0]
    assert one._one_phase is None
