"""Behaviour is kept: every shipped stack gives the torques recorded in ``tests/reference/`` (by
``tests/reference/make_reference.py``) on the recorded 2 s closed-loop states, fed in order to a fresh
controller: to 1e-12 on solved ticks, and on least-squares ticks to the spread two runs of the recording
code showed (``ls_spread``, at least 1e-12)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import wbc

REFERENCE = Path(__file__).parent / "reference"
STACKS = sorted(p.stem for p in REFERENCE.glob("*.npz"))


def test_every_shipped_stack_has_a_reference() -> None:
    from wbc.config import shipped_stacks

    assert set(shipped_stacks()) <= set(STACKS), "run tests/reference/make_reference.py for the new stacks"


@pytest.mark.parametrize("name", STACKS)
def test_the_torques_of_a_shipped_stack_equal_the_recorded_ones(name: str) -> None:
    with np.load(REFERENCE / f"{name}.npz") as ref:
        t, q, qd, u_ref, status, spread = (ref[k] for k in ("t", "q", "qd", "u", "status", "ls_spread"))
    ctrl = wbc.load_stack(name)
    worst_solved, worst_ls = 0.0, 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wbc.errors.FallbackWarning)
        for k in range(t.size):
            result = ctrl.solve(q[k], qd[k], float(t[k]))
            assert result.status.value == status[k], f"tick {k}: status {result.status.value}, recorded {status[k]}"
            gap = float(np.max(np.abs(result.u - u_ref[k]))) / max(1.0, float(np.max(np.abs(u_ref[k]))))
            if status[k] == "solved":
                worst_solved = max(worst_solved, gap)
            else:
                worst_ls = max(worst_ls, gap)
    assert worst_solved <= 1e-12
    assert worst_ls <= max(float(spread), 1e-12)
