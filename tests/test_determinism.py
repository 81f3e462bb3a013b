"""Identical controllers give the same torques bit for bit, wherever their buffers lie in memory,
with proxsuite's portable build (what the control service and its replay rest on; see
:func:`wbc.qp.backends.use_portable_proxsuite`). Run in processes of their own: this one may have
loaded another build."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CHECK = """
import sys, warnings
import numpy as np
from wbc.qp.backends import proxsuite_build, use_portable_proxsuite
assert use_portable_proxsuite(), proxsuite_build()
import wbc
name, ticks = sys.argv[1], int(sys.argv[2])
with np.load(f"tests/reference/{name}.npz") as ref:
    t, q, qd = ref["t"][:ticks], ref["q"][:ticks], ref["qd"][:ticks]
controllers, spacers = [], []
for k in range(5):  # each QP object's buffers somewhere else on the heap
    spacers.append(np.empty(3 * k + 1))
    controllers.append(wbc.load_stack(name))
warnings.simplefilter("ignore")
torques = [np.array([c.solve(q[k], qd[k], float(t[k])).u for k in range(ticks)]) for c in controllers]
differ = sum(not np.array_equal(other, torques[0]) for other in torques[1:])
print(differ)
"""


@pytest.mark.parametrize(("name", "ticks"), [("panda_eight_M-1", 300), ("panda_three_levels", 300),
                                             ("talos_balance", 40)])
def test_identical_controllers_are_bitwise_identical_with_the_portable_build(name: str, ticks: int) -> None:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", CHECK, name, str(ticks)], capture_output=True, text=True,
                         timeout=300, cwd=root)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "0", f"{out.stdout.strip()} of 4 controllers differ from the first"


def test_the_portable_build_on_request() -> None:
    code = "import wbc; wbc.load_stack('panda_eight_M-1'); import proxsuite; print(proxsuite._submodule.__name__)"
    env = {**os.environ, "WBC_PROXSUITE_BUILD": "portable"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                         env=env)
    assert out.stdout.strip() == "proxsuite.proxsuite_pywrap"
