"""The picture of a run (``wbc run --plot``): task errors by unit, paths, contact forces, torques by limb.

:func:`run_figure` draws a :class:`~wbc.sim.Record` as one matplotlib figure, a panel per kind of quantity,
and :func:`plot_record` writes it to a PNG:

- the task errors, one panel per unit (m, rad, N, ...), each axis labelled with its unit; on a log scale
  where the panel's errors span more than :data:`LOG_SPAN` (a 0.18 rad posture error and a 4e-5 m sway are in
  panels of their own, and both can be read), its floor just below the smallest error measured (a run that
  starts on its target has an error of 0 at t = 0, which a log axis cannot show);
- the path of every task with a 3D trace (a frame's origin, the CoM) and its target, in the plane the two
  move most in (a figure eight shows as an eight); on a floating base the CoM from above (the x-y plane),
  with the contact frames where they start; tasks that trace the same point (a CoM height and a CoM sway)
  share one line;
- on a floating base, each contact's normal force with their sum against the robot's weight, and the centre
  of pressure of each sole in its own frame;
- the torques, one panel per limb (joints grouped by their names' side and limb), with the effort limits where
  the torques come near them.

Every legend sits outside its panel, to the right, so that no legend covers data; past ten lines in a panel
the colours repeat with another line style. The title names the stack, the robot, the plant, the metric, the
cascade and the solver, and says where a run ended early. matplotlib is an optional dependency
(``pip install 'wbc[experiments]'``).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import BackendNotInstalled
from wbc.robot import Robot
from wbc.sim.record import Record

Array = npt.NDArray[np.float64]

LOG_SPAN = 30.0
"""an error panel whose largest error is this many times its smallest non-zero one is drawn on a log scale"""

SMALL_PATH = 0.01
"""[m] a path panel whose points all lie within this span is drawn in mm, from its first point"""

NEAR_LIMIT = 0.5
"""a torque panel draws an effort limit when its largest |u| reaches this fraction of it (else its title gives
the limit, off the scale)"""

_LIMBS = {"hip": "leg", "knee": "leg", "ankle": "leg", "leg": "leg", "shoulder": "arm", "elbow": "arm",
          "wrist": "arm", "arm": "arm", "gripper": "arm", "hand": "arm", "torso": "torso", "waist": "torso",
          "head": "head", "neck": "head"}
_SIDES = ("left", "right")
_STYLES = ("-", "--", ":", "-.")
_AXES = "xyz"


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
    """The two axes along which ``values (n, 3)`` spread most, in x, y, z order."""
    finite = values[np.all(np.isfinite(values), axis=1)]
    spread = np.ptp(finite, axis=0) if len(finite) else np.zeros(3)
    i, j = sorted(np.argsort(-spread, kind="stable")[:2])
    return int(i), int(j)


def _style(k: int) -> dict[str, Any]:
    """Line ``k`` of a panel: the ten colours of the default cycle, then again with another line style."""
    return {"color": f"C{k % 10}", "ls": _STYLES[(k // 10) % len(_STYLES)]}


def _legend(ax: Any, **options: Any) -> None:
    """The panel's legend outside it, on the right (it never covers data)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="x-small", **options)


def _json(text: str | None) -> dict[str, str]:
    try:
        value = json.loads(text or "{}")
    except json.JSONDecodeError:
        return {}
    return value if isinstance(value, dict) else {}


def _error_panel(ax: Any, t: Array, record: Record, unit: str, names: list[str]) -> None:
    series = [(name, record.errors[name]) for name in names]
    measured = np.concatenate([e[np.isfinite(e)] for _, e in series]) if series else np.zeros(0)
    positive = measured[measured > 0]
    log = positive.size > 0 and float(positive.max()) > LOG_SPAN * float(positive.min())
    floor = float(np.percentile(positive, 0.5)) / 2.0 if log else 0.0
    for k, (name, err) in enumerate(series):
        if not np.any(np.isfinite(err)):
            ax.plot([], [], label=f"{name} (never measured)", **_style(k))
            continue
        ax.plot(t, np.maximum(err, floor) if log else err, label=name, lw=1.0, **_style(k))
    if log:
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor)
    ax.set(title=f"task errors [{unit}]" + (" (log scale)" if log else ""), xlabel="t [s]",
           ylabel=f"|error| [{unit}]")
    ax.grid(True, which="major", lw=0.3)
    _legend(ax)


def _paths(record: Record, robot: Robot) -> list[tuple[list[str], Array, list[tuple[str, Array]], bool]]:
    """The 3D traces to draw: ``(names, values, [(name, target)], top view)``, tasks tracing the same point
    merged (a CoM height task and a CoM sway task are one CoM)."""
    types = _json(record.meta.get("tasks"))
    out: list[tuple[list[str], Array, list[tuple[str, Array]], bool]] = []
    for name, (values, targets) in record.traces.items():
        if values.shape[1] != 3:
            continue
        top = robot.floating_base and types.get(name) == "com"
        for names, seen, goals, _ in out:
            if seen.shape == values.shape and np.allclose(seen, values, equal_nan=True):
                names.append(name)
                goals.append((name, targets))
                break
        else:
            out.append(([name], values, [(name, targets)], top))
    return out


def _path_panel(ax: Any, names: list[str], values: Array, goals: list[tuple[str, Array]], top: bool,
                feet: dict[str, Array]) -> None:
    i, j = (0, 1) if top else _plane(np.vstack([values, *(g for _, g in goals)]))
    everything = np.vstack([values, *(g for _, g in goals), *feet.values()])[:, [i, j]]
    everything = everything[np.all(np.isfinite(everything), axis=1)]
    small = len(everything) > 0 and float(np.ptp(everything, axis=0).max()) < SMALL_PATH
    origin = everything[0] if small else np.zeros(2)
    scale, unit = (1e3, "mm") if small else (1.0, "m")

    def xy(points: Array) -> tuple[Array, Array]:
        return scale * (points[..., i] - origin[0]), scale * (points[..., j] - origin[1])

    label = ", ".join(names)
    ax.plot(*xy(values), lw=1.2, color="C0", label=label)
    if len(values):
        ax.plot(*xy(values[0]), "o", ms=4, color="C0", label="start")
    for k, (name, target) in enumerate(goals):
        style = {"color": f"C{k + 1}", "label": f"{name} target"}
        finite = target[np.all(np.isfinite(target[:, [i, j]]), axis=1)]
        if len(finite) and float(np.ptp(finite[:, [i, j]], axis=0).max()) < 1e-9:
            ax.plot(*xy(finite[0]), "x", ms=7, **style)  # a target that does not move in this plane
        else:
            ax.plot(*xy(target), "--", lw=0.9, **style)
    for k, (contact, where) in enumerate(feet.items()):
        ax.plot(*xy(where), "s", ms=6, color="grey", alpha=0.6, label="contact frames" if k == 0 else None)
        ax.annotate(contact, xy(where), fontsize="x-small", xytext=(3, 3), textcoords="offset points")
    view = "from above (x-y)" if top else f"in the {_AXES[i]}-{_AXES[j]} plane"
    shift = " (from its start)" if small else ""
    ax.set(title=f"path of {label} {view}{shift}", xlabel=f"{_AXES[i]} [{unit}]", ylabel=f"{_AXES[j]} [{unit}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    _legend(ax)


def _contact_frames(record: Record, robot: Robot) -> dict[str, Array]:
    """Where the contact frames (``meta["contacts"]``) are at the first tick [m] (a pinocchio data of its own)."""
    frames = _json(record.meta.get("contacts"))
    if not len(record) or not frames or not np.all(np.isfinite(record.q[0])):
        return {}
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, record.q[0])
    out = {}
    for contact, frame in frames.items():
        if isinstance(frame, str) and frame in robot.frame_names:
            out[contact] = np.array(data.oMf[robot.frame_id(frame)].translation)
    return out


def _contact_panels(ax_f: Any, ax_p: Any, t: Array, record: Record, contacts: list[str], robot: Robot) -> None:
    total = np.zeros(len(t))
    for k, name in enumerate(contacts):
        force = record.forces[name]
        normal = force[:, 2]
        total += np.nan_to_num(normal)
        ax_f.plot(t, normal, lw=1.0, label=name, **_style(k))
        if force.shape[1] == 6:
            with np.errstate(divide="ignore", invalid="ignore"):
                cop_x = np.where(normal > 1e-6, -force[:, 4] / normal, np.nan)
                cop_y = np.where(normal > 1e-6, force[:, 3] / normal, np.nan)
            ax_p.plot(t, 1e3 * cop_x, lw=1.0, color=f"C{k}", ls="-", label=f"{name} x")
            ax_p.plot(t, 1e3 * cop_y, lw=1.0, color=f"C{k}", ls="--", label=f"{name} y")
    if len(contacts) > 1:
        ax_f.plot(t, total, lw=0.8, color="black", label="sum")
    ax_f.axhline(robot.weight, color="grey", lw=0.6, ls=":", label=f"weight m g = {robot.weight:.0f} N")
    ax_f.set(title="contact normal forces [N]", xlabel="t [s]", ylabel="f_z [N]")
    ax_p.set(title="centres of pressure, each in its sole's frame [mm]", xlabel="t [s]", ylabel="CoP [mm]")
    for ax in (ax_f, ax_p):
        ax.grid(True, lw=0.3)
        _legend(ax)


def _torque_panel(ax: Any, t: Array, record: Record, group: str, index: list[int], limits: Array) -> None:
    for k, i in enumerate(index):
        ax.plot(t, record.u[:, i], lw=0.9, label=record.joint_names[i], **_style(k))
    bound = limits[index]
    title = f"torques: {group} [N m]"
    finite = np.unique(bound[np.isfinite(bound) & (bound > 0)])
    if finite.size and len(t):
        peak = float(np.nanmax(np.abs(record.u[:, index])))
        near = finite[peak >= NEAR_LIMIT * finite]
        for value in near:
            ax.axhline(value, color="grey", lw=0.6, ls=":")
            ax.axhline(-value, color="grey", lw=0.6, ls=":")
        far = finite[peak < NEAR_LIMIT * finite]
        notes = ["dotted: effort limits"] if near.size else []
        if far.size:
            span = f"{far[0]:.3g}" + (f"-{far[-1]:.3g}" if far.size > 1 else "")
            notes.append(f"{'other ' if near.size else ''}effort limits ±{span} N m off the scale")
        title += f" ({'; '.join(notes)})"
    ax.set(title=title, xlabel="t [s]", ylabel="u [N m]")
    ax.grid(True, lw=0.3)
    _legend(ax, ncol=1 if len(index) <= 8 else 2)


def title_of(record: Record, robot: Robot, note: str | None = None) -> str:
    """The figure's title: the stack, the robot, the plant, the metric, the cascade, the solver (from the record's
    meta) and the run's length, with ``note`` (why it ended early) on a line of its own."""
    meta, t = record.meta, record.t
    span = f"{t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0):.3g} s" if len(t) else "none"
    lines = [f"{meta.get('stack', robot.name)}: {robot.name} on {meta.get('plant', '?')}, {len(t)} ticks ({span})",
             f"metric {meta.get('metric', '?')}, cascade {meta.get('cascade', '?')}, solver {meta.get('solver', '?')}"]
    if note:
        lines.append(note)
    return "\n".join(lines)


def run_figure(record: Record, robot: Robot, note: str | None = None) -> Any:
    """The figure of ``record``, a run of ``robot`` (see the module docstring; ``note``: a line of the title, such
    as why the run ended early). The caller closes it (``matplotlib.pyplot.close(fig)``)."""
    plt = _matplotlib()
    t = record.t
    units: dict[str, list[str]] = {}
    for name in record.errors:
        units.setdefault(record.units.get(name, "") or "task units", []).append(name)
    paths = _paths(record, robot)
    contacts = [name for name, f in record.forces.items() if np.any(np.isfinite(f))]
    groups = limb_groups(record.joint_names)
    panels = len(units) + len(paths) + (2 if contacts else 0) + len(groups)
    columns = 2 if panels > 3 else 1
    rows = math.ceil(panels / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(8.5 * columns, 2.9 * rows + 1.0), squeeze=False,
                             layout="constrained")
    cells = iter(axes.flat)
    for unit, names in units.items():
        _error_panel(next(cells), t, record, unit, names)
    feet = _contact_frames(record, robot) if any(top for *_, top in paths) else {}
    for names, values, goals, top in paths:
        _path_panel(next(cells), names, values, goals, top, feet if top else {})
    if contacts:
        _contact_panels(next(cells), next(cells), t, record, contacts, robot)
    for group, index in groups.items():
        _torque_panel(next(cells), t, record, group, index, robot.effort_limit)
    for ax in cells:
        ax.set_visible(False)
    fig.suptitle(title_of(record, robot, note))
    return fig


def plot_record(record: Record, path: str | Path, robot: Robot, note: str | None = None) -> Path:
    """Draw ``record`` of a run of ``robot`` into the PNG ``path`` (:func:`run_figure`); returns the path."""
    plt = _matplotlib()
    fig = run_figure(record, robot, note)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, dpi=90)
    finally:
        plt.close(fig)
    return out
