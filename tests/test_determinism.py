"""Where proxsuite is the backend, identical controllers give the same torques bit for bit with proxsuite's
portable build (:func:`wbc.qp.backends.use_portable_proxsuite`, what ``wbc serve`` and ``wbc replay`` load;
its vector builds' answers depend on where their buffers lie). Run in processes of their own: this one may
have loaded another build. (The default backend, DAQP, needs none of this: tests/test_service.py.)"""

from __future__ import annotations

import os
import subprocess
import sys

CHECK = """
import sys, warnings
import numpy as np
from wbc.qp.backends import proxsuite_build, use_portable_proxsuite
assert use_portable_proxsuite(), proxsuite_build()
assert use_portable_proxsuite()  # a second call finds it loaded
import wbc
name, ticks = sys.argv[1], int(sys.argv[2])
with np.load(f"tests/reference/{name}.npz") as ref:
    t, q, qd = ref["t"][:ticks], ref["q"][:ticks], ref["qd"][:ticks]
qd = qd + np.random.default_rng(0).normal(size=qd.shape) * 0.05  # more ticks where the inequalities bind
controllers, spacers = [], []
for k in range(3):  # each QP object's buffers somewhere else on the heap
    spacers.append(np.empty(3 * k + 1))
    controllers.append(wbc.load_stack(name, overrides={"solver": "proxsuite"}))
warnings.simplefilter("ignore")
torques = [np.array([c.solve(q[k], qd[k], float(t[k])).u for k in range(ticks)]) for c in controllers]
print(sum(int(np.sum(np.any(other != torques[0], axis=1))) for other in torques[1:]))
"""


def test_identical_proxsuite_controllers_are_bitwise_identical_with_the_portable_build() -> None:
    """The AVX2 build, on the same states: 6 ticks of 400 differed from the first controller's (and 45-49 of the
    whole 2 s loop's 2000, by up to 1.1e-7 relative); the portable build, none."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", CHECK, "talos_balance", "400"], capture_output=True, text=True,
                         timeout=600, cwd=root)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "0", f"{out.stdout.strip()} ticks differ from the first controller's"


def test_the_portable_build_is_refused_once_another_is_loaded() -> None:
    code = ("import proxsuite; from wbc.qp.backends import proxsuite_build, use_portable_proxsuite; "
            "print(use_portable_proxsuite(), proxsuite_build())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    loaded, build = out.stdout.split()
    assert build.startswith("proxsuite.proxsuite_pywrap") and loaded == str(build == "proxsuite.proxsuite_pywrap")
