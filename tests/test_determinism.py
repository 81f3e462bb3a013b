"""Identical controllers give the same torques bit for bit, wherever their buffers lie in memory
(what the control service's replay rests on): proxsuite's portable build is loaded, see
:func:`wbc.qp.backends.import_proxsuite`."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import wbc

REFERENCE = Path(__file__).parent / "reference"


@pytest.mark.parametrize(("name", "ticks"), [("panda_eight_M-1", 300), ("panda_three_levels", 300),
                                             ("talos_balance", 40)])
def test_identical_controllers_are_bitwise_identical(name: str, ticks: int) -> None:
    with np.load(REFERENCE / f"{name}.npz") as ref:
        t, q, qd = ref["t"][:ticks], ref["q"][:ticks], ref["qd"][:ticks]
    controllers, spacers = [], []
    for k in range(5):  # each QP object's buffers somewhere else on the heap
        spacers.append(np.empty(3 * k + 1))
        controllers.append(wbc.load_stack(name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", wbc.errors.FallbackWarning)
        torques = [np.array([c.solve(q[k], qd[k], float(t[k])).u for k in range(ticks)]) for c in controllers]
    for other in torques[1:]:
        np.testing.assert_array_equal(other, torques[0])


def test_proxsuite_portable_build_unless_asked_otherwise() -> None:
    code = "import wbc; wbc.load_stack('panda_eight_M-1'); import proxsuite; print(proxsuite._submodule.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "proxsuite.proxsuite_pywrap"
