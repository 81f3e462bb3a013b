"""What the benchmarks share: the machine and package versions, a rich table, per-tick statistics and the result
file."""

from __future__ import annotations

import json
import platform
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

PACKAGES = ("wbc", "numpy", "scipy", "pin", "proxsuite", "osqp", "qpsolvers", "daqp", "mujoco")


def environment() -> dict[str, Any]:
    """Python, the platform, the CPU and the versions of the packages a tick uses."""
    versions: dict[str, str] = {}
    for package in PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return {"python": platform.python_version(), "platform": platform.platform(), "cpu": cpu, "versions": versions}


def write_json(path: str | Path | None, env: dict[str, Any], **figures: Any) -> None:
    """Every figure of a run and the machine it ran on (:func:`environment`) to the JSON file ``path`` (nothing
    without one)."""
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"environment": env, **figures}, indent=2))
    print(f"wrote {path}")


def describe_environment(env: dict[str, Any]) -> str:
    return (f"python {env['python']} on {env['platform']} ({env['cpu']}); "
            + ", ".join(f"{k} {v}" for k, v in env["versions"].items()))


def stats(us: npt.ArrayLike) -> dict[str, float]:
    """Median, p99, mean and max of per-tick times [µs]."""
    arr = np.asarray(us, dtype=float)
    arr = arr[np.isfinite(arr)]
    if not arr.size:
        return {"median_us": float("nan"), "p99_us": float("nan"), "mean_us": float("nan"), "max_us": float("nan")}
    return {"median_us": float(np.median(arr)), "p99_us": float(np.percentile(arr, 99)), "mean_us": float(np.mean(arr)),
            "max_us": float(np.max(arr))}


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
    """A table on stdout (rich; numbers right-aligned)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for i, column in enumerate(columns):
        numeric = rows and isinstance(rows[0][i], (int, float))
        table.add_column(column, justify="right" if numeric else "left")
    for row in rows:
        table.add_row(*(f"{v:.1f}" if isinstance(v, float) else str(v) for v in row))
    Console(width=200).print(table)
