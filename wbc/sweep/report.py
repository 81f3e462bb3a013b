"""``wbc sweep report DIR``: a sweep's table as box plots, survival maps and a markdown summary (``report.md``).

- **Box plots** (``box_<task>.png``, one per task's RMS error), when the sweep has replicates (a
  ``seed`` axis, or any axis left out below, giving two or more runs a box): the runs that completed, one box per
  level of the x parameter (``model_error`` if it is an axis, else the first numeric axis other than
  ``seed``) and per value of the colour parameter (``metric`` if it is an axis, else the first other
  axis of at most 6 values), in one panel per combination of the other axes (``seed`` is what a box
  spreads over). Runs that failed are counted beside each box in the summary, not drawn: their error
  is over the ticks before they failed.
- **Survival maps** (``survival.png``), when ``push.direction`` and ``push.impulse`` are axes: the share
  of runs that survived (ran to their end: no sole lifted or slid past the stop thresholds, no fall, no
  divergence; see :mod:`wbc.sweep.bases`) per direction and impulse, one panel per combination of the
  other axes; the summary gives, per direction, the largest impulse below which every run survived.

The timing columns (tick time, wall time) are summarised once: they are this machine's speed while it
ran, not results. Plots need matplotlib (``pip install 'wbc[experiments]'``); without it the summary
is written alone, and says so.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wbc.errors import ConfigurationError
from wbc.sweep.table import read_rows

REPORT = "report.md"
MAX_PANELS = 12
MAX_COLOURS = 6
Row = dict[str, Any]


def _meta(folder: Path) -> dict[str, Any]:
    path = folder / "sweep.json"
    if not path.is_file():
        raise ConfigurationError(f"{folder} is not the folder of a sweep (no sweep.json; 'wbc sweep FILE --out "
                                 f"{folder}' writes one)")
    meta: dict[str, Any] = json.loads(path.read_text())
    return meta


def _numeric(rows: Sequence[Row], key: str) -> bool:
    values = [r[key] for r in rows if r.get(key) is not None]
    return bool(values) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _distinct(rows: Sequence[Row], key: str) -> list[Any]:
    """The values of ``key`` in the order of the rows (run order: the sweep file's order)."""
    return list(dict.fromkeys(r.get(key) for r in rows))


def _text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _panels(rows: Sequence[Row], keys: Sequence[str]) -> list[tuple[Any, ...]]:
    """The combinations of ``keys``' values that occur in ``rows`` (a linked axis gives only its own)."""
    return list(dict.fromkeys(tuple(r.get(k) for k in keys) for r in rows))


def _panel_title(keys: Sequence[str], values: Sequence[Any]) -> str:
    return ", ".join(f"{k} = {_text(v)}" for k, v in zip(keys, values, strict=True)) or "all runs"


def _roles(rows: Sequence[Row], parameters: Sequence[str]) -> tuple[str | None, str | None, list[str]]:
    """The box plots' x parameter, colour parameter and panel parameters (see the module docstring)."""
    varied = [p for p in parameters if p != "seed" and len(_distinct(rows, p)) > 1]
    x = "model_error" if "model_error" in varied else next((p for p in varied if _numeric(rows, p)), None)
    rest = [p for p in varied if p != x]
    colour = "metric" if "metric" in rest else next((p for p in rest if len(_distinct(rows, p)) <= MAX_COLOURS), None)
    return x, colour, [p for p in rest if p != colour]


def _stats(values: Sequence[float]) -> str:
    if not values:
        return "| - | - | - | - |"
    q = np.percentile(values, [25, 50, 75])
    return f"| {q[1]:.3g} | {q[0]:.3g} | {q[2]:.3g} | {max(values):.3g} |"


def _box_section(rows: Sequence[Row], meta: dict[str, Any], column: str, plt: Any, folder: Path) -> list[str]:
    """The summary table (and the PNG, if ``plt``) of one RMS column."""
    x, colour, panel_keys = _roles(rows, meta["parameters"])
    unit = meta["units"].get(column, "")
    panels = _panels(rows, panel_keys)
    xs = _distinct(rows, x) if x else [None]
    colours = _distinct(rows, colour) if colour else [None]
    lines = [f"## {column} [{unit}]", ""]
    header = [*panel_keys, *(k for k in (colour, x) if k)]
    lines += ["| " + " | ".join([*header, "ok / runs", "median", "p25", "p75", "max"]) + " |",
              "|" + "---|" * (len(header) + 5)]
    sizes = [sum(1 for r in rows if tuple(r.get(k) for k in (*panel_keys, colour, x) if k) == key)
             for key in _panels(rows, [k for k in (*panel_keys, colour, x) if k])]
    if max(sizes) < 2:
        return []  # one run per box: nothing to spread (the table has them all)
    groups: dict[tuple[Any, ...], list[float]] = {}
    for panel in panels:
        for c in colours:
            for xv in xs:
                members = [r for r in rows if tuple(r.get(k) for k in panel_keys) == panel
                           and (colour is None or r.get(colour) == c) and (x is None or r.get(x) == xv)]
                if not members:
                    continue
                values = [float(r[column]) for r in members if r["ok"] and r.get(column) is not None]
                groups[(panel, c, xv)] = values
                cells = [*(_text(v) for v in panel), *(_text(v) for v, k in ((c, colour), (xv, x)) if k)]
                ok = sum(1 for r in members if r["ok"])
                lines.append("| " + " | ".join(cells) + f" | {ok} / {len(members)} " + _stats(values))
    if plt is not None and len(panels) <= MAX_PANELS and any(groups.values()):
        name = f"box_{column.split(':', 1)[-1]}.png"
        _draw_boxes(plt, groups, panels, panel_keys, xs, x, colours, colour, f"{column} [{unit}]",
                    meta["units"].get(x or "", ""), folder / name)
        lines = [*lines[:2], f"![{column}]({name})", "", *lines[2:]]
    elif len(panels) > MAX_PANELS:
        lines.append(f"\n({len(panels)} combinations of {', '.join(panel_keys)}: too many panels to plot)")
    return [*lines, ""]


def _draw_boxes(plt: Any, groups: dict[tuple[Any, ...], list[float]], panels: Sequence[tuple[Any, ...]],
                panel_keys: Sequence[str], xs: Sequence[Any], x: str | None, colours: Sequence[Any],
                colour: str | None, ylabel: str, xunit: str, path: Path) -> None:
    ncols = min(len(panels), 3)
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.5 * ncols, 4 * nrows), squeeze=False, sharey=True)
    palette = plt.get_cmap("tab10")
    width = 0.8 / len(colours)
    values_all = [v for vs in groups.values() for v in vs]
    log = min(values_all) > 0 and max(values_all) / min(values_all) > 100
    for ax, panel in zip(axes.flat, panels, strict=False):
        for j, c in enumerate(colours):
            data, positions = [], []
            for i, xv in enumerate(xs):
                values = groups.get((panel, c, xv), [])
                if values:
                    data.append(values)
                    positions.append(i + (j - (len(colours) - 1) / 2) * width)
            if data:
                parts = ax.boxplot(data, positions=positions, widths=0.9 * width, patch_artist=True,
                                   manage_ticks=False, medianprops={"color": "black"})
                for box in parts["boxes"]:
                    box.set_facecolor(palette(j % 10))
                    box.set_alpha(0.7)
            ax.plot([], [], "s", color=palette(j % 10), label=_text(c) if colour else "runs")
        ax.set_xticks(range(len(xs)), [_text(v) for v in xs])
        ax.set_xlabel(f"{x} [{xunit}]" if x and xunit else (x or ""))
        ax.set_title(_panel_title(panel_keys, panel), fontsize=9)
        ax.grid(alpha=0.3)
        if log:
            ax.set_yscale("log")
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    axes[0][0].set_ylabel(ylabel)
    axes[0][0].legend(title=colour, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def survived(row: Row) -> bool:
    """A run survived: it ran to its end (no stop, fall, divergence or error)."""
    return bool(row["ok"])


def _survival_section(rows: Sequence[Row], meta: dict[str, Any], plt: Any, folder: Path) -> list[str]:
    others = [p for p in meta["parameters"] if p not in ("push.direction", "push.impulse", "seed")
              and len(_distinct(rows, p)) > 1]
    panels = _panels(rows, others)
    directions, impulses = _distinct(rows, "push.direction"), _distinct(rows, "push.impulse")
    lines = ["## Survival: push direction [deg] x impulse [N s]", "",
             "A run survives when it runs to its end: no sole lifted or slid past the stop thresholds, no fall, no "
             "divergence. 'Survives up to' is the largest impulse below which every run in that direction survived; "
             "'first failure' the smallest impulse at which one did not.", ""]
    share = np.full((len(panels), len(impulses), len(directions)), np.nan)
    for p, panel in enumerate(panels):
        lines += [f"### {_panel_title(others, panel)}", "", "| direction [deg] | survives up to [N s] | first failure "
                  "[N s] | why |", "|---:|---:|---:|---|"]
        for d, direction in enumerate(directions):
            first_failure: Row | None = None
            best = None
            for i, impulse in enumerate(impulses):
                members = [r for r in rows if tuple(r.get(k) for k in others) == panel
                           and r["push.direction"] == direction and r["push.impulse"] == impulse]
                if not members:
                    continue
                share[p, i, d] = sum(survived(r) for r in members) / len(members)
                failed = [r for r in members if not survived(r)]
                if failed and first_failure is None:
                    first_failure = failed[0]
                if first_failure is None:
                    best = impulse
            why = "-" if first_failure is None else f"{first_failure['failure']} at t = {first_failure['t_end']:.4g}"
            lines.append(f"| {_text(direction)} | {'-' if best is None else _text(best)} | "
                         f"{'-' if first_failure is None else _text(first_failure['push.impulse'])} | {why} |")
        lines.append("")
    if plt is not None and len(panels) <= MAX_PANELS:
        ncols = min(len(panels), 3)
        nrows = math.ceil(len(panels) / ncols)
        fig, axes = plt.subplots(nrows, ncols, figsize=(5 * ncols, 4 * nrows), squeeze=False)
        for p, (ax, panel) in enumerate(zip(axes.flat, panels, strict=False)):
            image = ax.imshow(share[p], origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
            ax.set_xticks(range(len(directions)), [_text(v) for v in directions])
            ax.set_yticks(range(len(impulses)), [_text(v) for v in impulses])
            ax.set_xlabel("push direction [deg] (0 forward, 90 left)")
            ax.set_ylabel("impulse [N s]")
            ax.set_title(_panel_title(others, panel), fontsize=9)
        for ax in axes.flat[len(panels):]:
            ax.set_visible(False)
        fig.colorbar(image, ax=axes, label="share of runs that survived", shrink=0.8)
        fig.savefig(folder / "survival.png", dpi=110)
        plt.close(fig)
        lines = [*lines[:2], "![survival](survival.png)", "", *lines[2:]]
    return lines


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_report(folder: Path) -> Path:
    """Write ``report.md`` and its PNGs into ``folder`` (a sweep's ``--out``); returns the markdown's path."""
    meta = _meta(folder)
    rows = read_rows(folder)
    if not rows:
        raise ConfigurationError(f"{folder}: the sweep's table has no rows yet")
    plt = _pyplot()
    failures: dict[str, int] = {}
    for r in rows:
        if not r["ok"]:
            failures[str(r["failure"])] = failures.get(str(r["failure"]), 0) + 1
    ok = sum(1 for r in rows if r["ok"])
    walls = [float(r["wall_s"]) for r in rows if r.get("wall_s") is not None]
    ticks = [float(r["tick_median_us"]) for r in rows if r.get("tick_median_us") is not None]
    lines = [f"# Sweep {meta['sweep']}", ""]
    if meta.get("description"):
        lines += [meta["description"], ""]
    lines += [f"- base: {meta['base']} ({meta['stack_file']}); axes: "
              + ", ".join(f"{a['name']} ({a['size']})" for a in meta["axes"]),
              f"- {len(rows)} of {meta['runs']} runs in the table: {ok} ok"
              + "".join(f", {n} {kind}" for kind, n in sorted(failures.items())),
              f"- timing (this machine's speed while it ran, not a result): {sum(walls) / 60:.1f} min of runs, "
              f"median {np.median(walls) if walls else math.nan:.2f} s a run, median tick "
              f"{np.median(ticks) if ticks else math.nan:.0f} µs", ""]
    if plt is None:
        lines += ["(no plots: matplotlib is not installed; pip install 'wbc[experiments]')", ""]
    for task in meta["tasks"]:
        column = f"rms:{task}"
        if any(r.get(column) is not None for r in rows):
            lines += _box_section(rows, meta, column, plt, folder)
    if {"push.direction", "push.impulse"} <= set(meta["parameters"]):
        lines += _survival_section(rows, meta, plt, folder)
    failed = [r for r in rows if not r["ok"]]
    if failed:
        lines += ["## Failed runs", "", "| run | " + " | ".join(meta["parameters"]) + " | failure | reason |",
                  "|---:|" + "---|" * (len(meta["parameters"]) + 2)]
        for r in failed[:20]:
            reason = str(r["reason"]).replace("|", "/")[:160]
            lines.append(f"| {r['index']} | " + " | ".join(_text(r.get(p)) for p in meta["parameters"])
                         + f" | {r['failure']} | {reason} |")
        if len(failed) > 20:
            lines.append(f"\n({len(failed) - 20} more in the table)")
        lines.append("")
    path = folder / REPORT
    path.write_text("\n".join(lines) + "\n")
    return path
