"""Record the reference torques of every shipped stack (``tests/test_reference_torques.py`` reads them).

For each stack in ``tasks/``: a 2 s closed loop on its plant (MuJoCo for a floating base, pinocchio's ABA
for a fixed one) from ``q_rest``, recording each tick's state ``(t, q, qd)``, torques ``u`` and status.
Then the same states are fed again to fresh controllers, in this process and in three more processes whose
memory has a different history (arrays of other sizes allocated first: BLAS kernels round differently on
differently aligned data), and the largest torque difference from the first replay on least-squares ticks
is stored as ``ls_spread``: what runs of the same code already differ by, the tolerance of the comparison
on those ticks.

Run from the repository root, only when the torques are meant to change (say why in the commit):
``python tests/reference/make_reference.py [STACK ...]``.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

import wbc
from wbc.config import shipped_stacks
from wbc.sim import PlantDiverged, make_plant, run_closed_loop

HERE = Path(__file__).parent
DURATION = 2.0


def replay(name: str, t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, list[str]]:
    ctrl = wbc.load_stack(name)
    u, status = [], []
    for k in range(t.size):
        result = ctrl.solve(q[k], qd[k], float(t[k]))
        u.append(result.u)
        status.append(result.status.value)
    return np.array(u), status


def record(name: str) -> None:
    ctrl = wbc.load_stack(name)
    plant = make_plant("mujoco" if ctrl.robot.floating_base else "pinocchio", ctrl.robot, dt=1.0 / ctrl.rate)
    try:
        rec = run_closed_loop(ctrl, plant, DURATION)
    except PlantDiverged as exc:
        rec = exc.record
        print(f"{name}: diverged after {len(rec)} ticks; kept those")
    t, q, qd = rec.t, rec.q, rec.qd
    u, status = replay(name, t, q, qd)
    path = HERE / f"{name}.npz"
    np.savez_compressed(path, t=t, q=q, qd=qd, u=u, status=np.array(status), ls_spread=0.0)
    ls = np.array([s != "solved" for s in status])
    gaps = [gap(u, *replay(name, t, q, qd))]
    for shift in (1, 3, 7):
        out = subprocess.run([sys.executable, __file__, "--gap", name, str(shift)], capture_output=True, text=True,
                             check=True)
        gaps.append(np.array([float(x) for x in out.stdout.split()]))
    worst = np.max(gaps, axis=0)
    spread = float(worst[ls].max()) if ls.any() else 0.0
    np.savez_compressed(path, t=t, q=q, qd=qd, u=u, status=np.array(status), ls_spread=spread)
    print(f"{name}: {t.size} ticks, {int(ls.sum())} least-squares, spread of the runs on those {spread:.2e}, "
          f"on solved ticks {float(worst[~ls].max()) if (~ls).any() else 0.0:.2e}")


def gap(u: np.ndarray, u2: np.ndarray, _: object = None) -> np.ndarray:
    """``max |u - u2| / max(1, max |u|)`` per tick."""
    return np.asarray(np.max(np.abs(u - u2), axis=1) / np.maximum(1.0, np.max(np.abs(u), axis=1)))


def replay_gap(name: str, shift: int) -> None:
    """Print the per-tick gap of a replay from the stored torques, after ``shift`` odd-sized allocations."""
    keep = [np.ones(17 * k + shift) for k in range(1, 40)]
    with np.load(HERE / f"{name}.npz") as ref:
        u, _ = replay(name, ref["t"], ref["q"], ref["qd"])
        print(" ".join(repr(float(g)) for g in gap(ref["u"], u)))
    del keep


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    if sys.argv[1:2] == ["--gap"]:
        replay_gap(sys.argv[2], int(sys.argv[3]))
    else:
        for stack in sys.argv[1:] or shipped_stacks():
            record(stack)
