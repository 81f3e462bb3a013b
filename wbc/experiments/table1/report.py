"""Table 1's report: ``table1.md`` and ``table1.json`` (the figures are :mod:`.plots`)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from wbc.experiments.table1.config import LABELS, METRICS, MINK, PAPER_RMS, REACH_TOLERANCE, SHORT, Table1Config
from wbc.experiments.table1.plots import write_figures
from wbc.experiments.table1.runs import Section, Table1Result


def _num(value: float) -> str:
    if not math.isfinite(value):
        return "diverged" if math.isnan(value) else str(value)
    return f"{value:.3g}" if abs(value) >= 1e-3 else f"{value:.2e}"


def _ordering(section: Section, period: float) -> str:
    rms = {k: section.runs[(k, period)].rms for k, _ in METRICS if (k, period) in section.runs}
    finite = {k: v for k, v in rms.items() if math.isfinite(v)}
    order = sorted(finite, key=finite.__getitem__)
    text = " < ".join(f"{SHORT[k]}" for k in order)
    missing = [SHORT[k] for k in rms if k not in finite]
    if missing:
        text += f" ({', '.join(missing)} diverged)"
    verdict = "the paper's ordering" if order == ["M^-2", "M^-1", "I"] else "not the paper's M^-2 < M^-1 < I"
    return f"{text}: {verdict}"


def _window_text(config: Table1Config) -> str:
    slow, fast = config.periods
    if config.window_start(slow) > 0 and config.window_start(fast) > 0:
        return ("RMS over cycles 2 and later of each run (the first cycle, the start-up transient, is in its own "
                "columns)")
    return ("RMS over the whole run (a run shorter than two cycles: no transient skipped; the first-cycle columns "
            "then hold the same numbers)")


def format_markdown(result: Table1Result) -> str:
    """``table1.md``: the setup, then per section the RMS table, the ordering and the joint-space distances."""
    c = result.config
    slow, fast = c.periods
    x, y, z = result.center
    lines = [
        f"# Table 1: figure-eight tracking with three metrics ({result.robot}, {c.plant} plant)",
        "",
        f"- path: `FigureEight` {c.width:g} m wide x {c.height:g} m high in the {c.plane} plane, centred at the "
        f"end-effector position at q_rest ({x:.4f}, {y:.4f}, {z:.4f}) m; frame `{result.frame}`",
        f"- speeds: {slow:g} s (slow) and {fast:g} s (fast) per cycle, "
        + (f"{c.duration:g} s per run" if c.duration is not None else f"{c.cycles:g} cycles per run")
        + f", control and plant at {1 / c.dt:g} Hz, solver `{c.solver}`",
        f"- gains, the same for every law: FramePosition kp {c.kp:g} 1/s², kd {c.task_kd:g} 1/s; "
        f"RestPosture(q_rest, kp {c.rest_kp:g}, kd {c.rest_kd:g}) with C + G compensation (u1 = u0 + C + G); "
        f"mink baseline: JointTrajectory kp {c.kp:g}, kd {c.task_kd:g} on every joint",
        f"- armature {c.armature:g} kg m² on every joint, controller and plant alike (Talos' SRDF gives 0.1: rotor "
        "inertia 1e-5 kg m² x gear ratio 100²; 0 is the bare URDF)",
        f"- start at q_rest with qd = J^+ xd_d(0); {_window_text(c)}",
        "- the error is |x_d(t) - x(q)| [m] at every tick; tick = the controller's solve time (for mink: IK step "
        "+ control); no torque limits",
        "",
    ]
    for section in result.sections:
        title = ("Imperfect model" if section.name == "imperfect" else "Perfect model")
        lines += [f"## {title}: model_error {section.model_error:g}"
                  + (f" (seed {c.seed})" if section.model_error else "")
                  + f", viscous friction {section.friction:g} N m s/rad", ""]
        lines += ["| Controller | Slow RMS error [m] | Fast RMS error [m] | Slow, 1st cycle [m] | Fast, 1st cycle [m] "
                  "| Median tick [µs] | Paper slow / fast [m] |",
                  "|---|---|---|---|---|---|---|"]
        for key in section.keys:
            rs, rf = section.runs[(key, slow)], section.runs[(key, fast)]
            ticks = np.concatenate([rs.tick_us, rf.tick_us])
            tick = f"{np.median(ticks):.0f}"
            if key == MINK:
                ik = np.median([rs.extra.get("ik_median_us", math.nan), rf.extra.get("ik_median_us", math.nan)])
                tick += f" (IK {ik:.0f})"
            paper = PAPER_RMS.get(key)
            paper_text = f"{paper[0]:.4f} / {paper[1]:.4f}" if paper else "-"
            cells = [_num(rs.rms) if not rs.diverged else rs.diverged, _num(rf.rms) if not rf.diverged else rf.diverged,
                     _num(rs.rms_first_cycle), _num(rf.rms_first_cycle)]
            lines.append(f"| {LABELS[key]} | " + " | ".join(cells) + f" | {tick} | {paper_text} |")
        lines += ["", f"Ordering, slow: {_ordering(section, slow)}.  ",
                  f"Ordering, fast: {_ordering(section, fast)}.", ""]
        if section.name == "perfect":
            lines += ["With a perfect model what is left is the discretisation (the command is held over each "
                      "1/rate s tick), so the ordering here says nothing about the metrics.", ""]
        if MINK in section.keys and result.ik_kinematic_rms:
            ik = ", ".join(f"{_num(v)} m at {p:g} s" for p, v in result.ik_kinematic_rms.items())
            lines += [f"The mink plan itself (kinematics only) follows the path with RMS {ik}."]
            if max(result.ik_kinematic_rms.values()) > REACH_TOLERANCE:
                lines += [f"That is more than {REACH_TOLERANCE:g} m: the path leaves the arm's reach; choose a "
                          "smaller --width / --height."]
            lines.append("")
        peaks = {LABELS[r.key]: r.peak_torque_ratio for r in section.runs.values()
                 if r.diverged is None and math.isfinite(r.peak_torque_ratio)}
        if peaks:
            worst = max(peaks, key=peaks.__getitem__)
            lines += [f"Largest |u| / effort limit of the runs that did not diverge: {_num(peaks[worst])} ({worst}).",
                      ""]
        lines += ["Joint-space RMS distance between the joint trajectories [rad] (same window):", "",
                  "| Pair | Slow | Fast |", "|---|---|---|"]
        for a, b in section.pairs():
            lines.append(f"| {SHORT[a]} vs {SHORT[b]} | {_num(section.joint_distance(a, b, slow))} | "
                         f"{_num(section.joint_distance(a, b, fast))} |")
        lines.append("")
    lines += [f"Wall time of the whole table: {result.wall_s:.1f} s.", ""]
    return "\n".join(lines)


def to_json(result: Table1Result) -> dict[str, Any]:
    """``table1.json``: the configuration and every run's numbers (NaN written as null)."""
    c = result.config
    slow, fast = c.periods

    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        if isinstance(value, np.generic):
            return clean(value.item())
        return value

    sections = {}
    for s in result.sections:
        sections[s.name] = {
            "model_error": s.model_error, "friction": s.friction,
            "rms_m": {k: {"slow": s.runs[(k, slow)].rms, "fast": s.runs[(k, fast)].rms} for k in s.keys},
            "ordering": {"slow": _ordering(s, slow), "fast": _ordering(s, fast)},
            "joint_distance_rad": {f"{a} vs {b}": {"slow": s.joint_distance(a, b, slow),
                                                   "fast": s.joint_distance(a, b, fast)} for a, b in s.pairs()},
            "runs": [r.to_dict() for r in s.runs.values()],
        }
    data = {
        "robot": result.robot, "frame": result.frame, "center_m": result.center.tolist(),
        "config": dataclasses.asdict(c), "rms_window": _window_text(c),
        "paper_rms_m": {k: {"slow": v[0], "fast": v[1]} for k, v in PAPER_RMS.items()},
        "ik_kinematic_rms_m": {f"{p:g}": v for p, v in result.ik_kinematic_rms.items()},
        "sections": sections, "wall_s": result.wall_s, "failed": result.failed,
    }
    cleaned: dict[str, Any] = clean(data)
    return cleaned



def write_outputs(result: Table1Result, out: str | Path) -> list[Path]:
    """Write ``table1.md``, ``table1.json`` and :data:`FIGURES` into ``out`` (created); returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = out / "table1.md"
    md.write_text(format_markdown(result))
    js = out / "table1.json"
    js.write_text(json.dumps(to_json(result), indent=2, allow_nan=False) + "\n")
    return [md, js, *write_figures(result, out)]


