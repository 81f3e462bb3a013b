"""Table 1's figures (the paper's Figs. 3, 4 and 5), with matplotlib."""

from __future__ import annotations

from pathlib import Path

from wbc.experiments.table1.config import LABELS, MINK
from wbc.experiments.table1.runs import Table1Result

COLOURS = {"M^-2": "tab:blue", "M^-1": "tab:orange", "I": "tab:green", MINK: "tab:purple"}
FIGURES = ("fig3_paths_slow.png", "fig4_paths_fast.png", "fig5_joints_fast.png")
"""the figures :func:`write_figures` writes (imperfect model): Fig. 3, Fig. 4, Fig. 5 of the paper"""


def write_figures(result: Table1Result, out: Path) -> list[Path]:
    """Write :data:`FIGURES` into ``out``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    c = result.config
    slow, fast = c.periods
    model = (f"model_error {result.main.model_error:g}, friction {result.main.friction:g} N m s/rad"
             if result.main.name == "imperfect" else "perfect model")
    where = f"{result.robot} on {c.plant}, {model}"
    figures = [out / name for name in FIGURES]
    _plot_paths(result, slow, figures[0], f"Fig. 3: end-point paths, {slow:g} s per cycle ({where})")
    _plot_paths(result, fast, figures[1], f"Fig. 4: end-point paths, {fast:g} s per cycle ({where})")
    _plot_joints(result, fast, figures[2], f"Fig. 5: the first four joints, {fast:g} s per cycle ({where})")
    return figures


def _plot_paths(result: Table1Result, period: float, path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    section = result.main
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j, xlabel) in zip(axes, ((0, 2, "x [m]"), (1, 2, "y [m]")), strict=True):
        first = section.runs[(section.keys[0], period)]
        for key in section.keys:
            run = section.runs[(key, period)]
            ax.plot(run.x[:, i], run.x[:, j], color=COLOURS[key], lw=1.2, label=LABELS[key])
        ax.plot(first.x_desired[:, i], first.x_desired[:, j], color="black", lw=0.6, label="desired")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("z [m]")
        ax.grid(True, lw=0.3)
    axes[0].set_title("x-z plane (x axis stretched: the offset from the plane)")
    axes[1].set_title("y-z plane")
    axes[1].set_aspect("equal", adjustable="datalim")
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small", frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_joints(result: Table1Result, period: float, path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    section = result.main
    joints = min(4, len(result.joint_names))
    fig, axes = plt.subplots(joints, 1, figsize=(9, 2.2 * joints + 0.8), sharex=True, squeeze=False)
    for row in range(joints):
        ax = axes[row, 0]
        for key in section.keys:
            run = section.runs[(key, period)]
            ax.plot(run.t, run.q[:, row], color=COLOURS[key], lw=1.0, label=LABELS[key])
        ax.set_ylabel(f"{result.joint_names[row]}\n[rad]", fontsize="small")
        ax.grid(True, lw=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize="small", frameon=False)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.04, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)


