"""The picture of a run (``wbc run --plot``): task errors by unit, paths, contact forces, torques by limb.

:func:`plot_record` draws a :class:`~wbc.sim.Record` into one PNG, a panel per kind of quantity:

- the task errors, one panel per unit (m, rad, N, ...), on a log scale (a 0.18 rad posture error and a
  4e-5 m sway can both be read);
- the path of every task with a 3D trace (a frame's origin, the CoM) and its target, in the plane the
  target moves most in (a figure eight shows as an eight);
- on a floating base, each contact's normal force and its centre of pressure in the sole frame;
- the torques, one panel per limb (joints grouped by their names' side and limb), each legend small
  enough to leave the data visible.

The title names the stack, the robot, the plant, the metric, the cascade and the solver. matplotlib is
an optional dependency (``pip install 'wbc[experiments]'``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from wbc.errors import BackendNotInstalled
from wbc.robot import Robot
from wbc.sim.record import Record

Array = npt.NDArray[np.float64]

_LIMBS = {"hip": "leg", "knee": "leg", "ankle": "leg", "leg": "leg", "shoulder": "arm", "elbow": "arm",
          "wrist": "arm", "arm": "arm", "gripper": "arm", "hand": "arm", "torso": "torso", "waist": "torso",
          "head": "head", "neck": "head"}
_SIDES = ("left", "right")


def limb_groups(joints: Sequence[str]) -> dict[str, list[int]]:
    """Joint indices grouped by limb: a side (``left``/``right``) and a limb word (leg, arm, torso, head) read
    off each name, else the name's first word (``panda_joint1`` -> ``panda``)."""
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(joints):
        words = [w for w in re.split(r"[_\W]+", name.lower()) if w and not w.isdigit() and w != "joint"]
        side = next((w for w in words if w in _SIDES), "")
        limb = next((_LIMBS[w] for w in words if w in _LIMBS), words[0] if words else "joints")
        groups.setdefault(f"{side} {limb}".strip(), []).append(i)
    return groups


def _matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise BackendNotInstalled("plots need matplotlib; install it with: pip install 'wbc[experiments]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plane(values: Array) -> tuple[int, int]:
    """The two axes along which ``values (n, 3)`` spread most."""
    spread = np.nanmax(values, axis=0) - np.nanmin(values, axis=0)
    i, j = sorted(np.argsort(-np.nan_to_num(spread))[:2])
    return int(i), int(j)


def plot_record(record: Record, path: str | Path, robot: Robot) -> Path:
    """Draw ``record`` of a run of ``robot`` into the PNG ``path`` (see the module docstring); returns it."""
    plt = _matplotlib()
    t = record.t
    units: dict[str, list[str]] = {}
    for name in record.errors:
        units.setdefault(record.units.get(name, "") or "task units", []).append(name)
    paths = [name for name, (values, _) in record.traces.items() if values.shape[1] == 3]
    contacts = [name for name, f in record.forces.items() if np.any(np.isfinite(f))]
    groups = limb_groups(record.joint_names)
    panels = len(units) + (1 if paths else 0) + (2 if contacts else 0) + len(groups)
    columns = 2 if panels > 3 else 1
    rows = math.ceil(panels / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(7 * columns, 2.6 * rows + 0.8), squeeze=False)
    cells = iter(axes.flat)
    for unit, names in units.items():
        ax = next(cells)
        for name in names:
            err = record.errors[name]
            if np.any(np.isfinite(err)):
                ax.semilogy(t, np.maximum(err, 1e-12), label=name)
        ax.set(title=f"task error [{unit}]", xlabel="t [s]", ylabel=f"|error| [{unit}]")
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, which="both", lw=0.3)
    if paths:
        ax = next(cells)
        for name in paths:
            values, targets = record.traces[name]
            i, j = _plane(np.vstack([values, targets]))
            line = ax.plot(values[:, i], values[:, j], lw=1.2, label=f"{name}")[0]
            ax.plot(targets[:, i], targets[:, j], "--", lw=0.8, color=line.get_color(), label=f"{name} target")
            ax.set(xlabel=f"{'xyz'[i]} [m]", ylabel=f"{'xyz'[j]} [m]")
        ax.set_title("paths in their plane (dashed: targets)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="upper right", fontsize="x-small")
    if contacts:
        ax_f, ax_p = next(cells), next(cells)
        for name in contacts:
            force = record.forces[name]
            normal = force[:, 2]
            ax_f.plot(t, normal, label=name)
            if force.shape[1] == 6:
                with np.errstate(divide="ignore", invalid="ignore"):
                    cop_x = np.where(normal > 1e-6, -force[:, 4] / normal, np.nan)
                    cop_y = np.where(normal > 1e-6, force[:, 3] / normal, np.nan)
                ax_p.plot(t, 1e3 * cop_x, label=f"{name} x")
                ax_p.plot(t, 1e3 * cop_y, "--", label=f"{name} y")
        ax_f.set(title="contact normal forces", xlabel="t [s]", ylabel="f_z [N]")
        ax_p.set(title="centres of pressure in the sole frames", xlabel="t [s]", ylabel="CoP [mm]")
        for ax in (ax_f, ax_p):
            ax.legend(loc="upper right", fontsize="x-small")
            ax.grid(True, lw=0.3)
    limits = robot.effort_limit
    for group, index in groups.items():
        ax = next(cells)
        for i in index:
            ax.plot(t, record.u[:, i], lw=0.9, label=record.joint_names[i])
        bound = float(np.max(limits[index])) if np.all(np.isfinite(limits[index])) else math.nan
        if math.isfinite(bound):
            ax.axhline(bound, color="grey", lw=0.5, ls=":")
            ax.axhline(-bound, color="grey", lw=0.5, ls=":")
        ax.set(title=f"torques: {group}", xlabel="t [s]", ylabel="u [N m]")
        ax.legend(loc="upper left", fontsize="xx-small", ncol=2, framealpha=0.5)
        ax.grid(True, lw=0.3)
    for ax in cells:
        ax.set_visible(False)
    meta = record.meta
    fig.suptitle(f"{meta.get('stack', robot.name)}: {robot.name} on {meta.get('plant', '?')}, metric "
                 f"{meta.get('metric', '?')}, cascade {meta.get('cascade', '?')}, solver {meta.get('solver', '?')}")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
