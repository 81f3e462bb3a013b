"""This checkout's tick against another commit's, in one process, in alternate chunks (A B A B).

Usage::

    python benchmarks/bench_ab.py REV [--work panda panda3 panda3-one talos talos-lex talos-limits example2
                                             example2-gauss talos-stand]
                                      [--ticks 8000]
                                      [--chunk 250] [--runs 1] [--json out.json]

The machine is shared and drifts by 30 % within minutes: two processes run one after the other compare the
machine as much as the code. Here commit ``REV``'s ``wbc`` (``git archive REV wbc robots tasks``) is imported
under another name, ``wbc_ab``, beside this checkout's, and the two controllers run the same closed loop in
alternate chunks of ``--chunk`` ticks (the first chunk of each pair alternating too), so that whatever the machine
does, it does to both. Each tick is timed by ``vs_tsid/loop.py``'s ``timed_tick`` (``build`` and
``solve_problem``), and the median and p99 are taken after 200 ticks of warm-up.

Works, the stacks of ``vs_tsid/``: ``panda`` the hand on a figure eight (one level, closed on pinocchio's ABA),
``panda3`` the same as three strict levels, ``panda3-one`` those three levels' tasks in one level, ``talos``
both soles with the CoM and a 1e-3 posture in one level (gauss, its own ``qdd`` integrated, the actuation bounds as
TSID's), ``talos-lex`` the same under the
lexicographic cascade, ``talos-limits`` the same (gauss) with wbc's joint limits too; ``example2`` the
paper's Example 2 (``tasks/talos_balance.yaml``: balance > CoM sway > rest posture, lexicographic, torque and
joint limits, its own ``qdd`` integrated), ``example2-gauss`` the same under the cascade ``gauss``, and
``talos-stand`` the shipped ``tasks/talos_stand.yaml`` (CoM and pelvis at level 0, rest posture, torque metric, its
own ``qdd`` integrated).

A benchmark, not a test: nothing is asserted. ``REV``'s numba kernel, where numba is installed, is compiled in
the snapshot's folder (14-23 s on this VM, once per run).
"""

from __future__ import annotations

import argparse
import importlib
import io
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pinocchio as pin
from rich.progress import track

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE / "vs_tsid"))
import wbc_panda  # noqa: E402
import wbc_talos  # noqa: E402
from common import describe_environment, environment, print_table, stats, write_json  # noqa: E402
from loop import timed_tick  # noqa: E402

import wbc  # noqa: E402
from wbc.config import read_file, resolve_stack  # noqa: E402

OTHER = "wbc_ab"
"""the name the other commit's package is imported under"""


def _shipped(name: str, **overrides: Any) -> dict[str, Any]:
    """A shipped stack's dict as this checkout reads it (both controllers then build the same one)."""
    _, data = read_file(resolve_stack(name))
    return {**data, **overrides}


WORKS = {
    "panda": lambda: wbc_panda.stack(1),
    "panda3": lambda: wbc_panda.stack(3),
    "panda3-one": lambda: wbc_panda.stack(1, tasks=3),
    "talos": lambda: wbc_talos.stack("gauss"),
    "talos-lex": lambda: wbc_talos.stack("lexicographic"),
    "talos-limits": lambda: wbc_talos.stack("gauss", joint_limits=True),
    "example2": lambda: _shipped("talos_balance"),
    "example2-gauss": lambda: _shipped("talos_balance", cascade="gauss"),
    "talos-stand": lambda: _shipped("talos_stand"),
}
WARMUP = 200

_IMPORTS = ((re.compile(r"\bfrom wbc([. ])"), rf"from {OTHER}\1"),
            (re.compile(r"\bimport wbc\b"), f"import {OTHER} as wbc"),
            (re.compile(r"([\"'])wbc\."), rf"\1{OTHER}."))
"""the rewrites that make the snapshot's modules import each other, not this checkout's (``from wbc.x``,
``import wbc``, and module names in strings such as ``importlib.import_module("wbc.qp.compiled")``)"""
_LEFT = re.compile(r"^\s*(from|import) wbc\b", re.MULTILINE)
"""an import of ``wbc`` that the rewrites missed"""


def snapshot(rev: str, folder: Path) -> ModuleType:
    """Commit ``rev``'s package, extracted under ``folder`` as :data:`OTHER` (its ``robots/`` and ``tasks/`` beside
    it, where it finds them), imported."""
    repo = HERE.parent
    archive = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", rev, "wbc", "robots", "tasks"],
                             capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    package = folder / OTHER
    (folder / "wbc").rename(package)
    for source in package.rglob("*.py"):
        text = source.read_text()
        for pattern, replacement in _IMPORTS:
            text = pattern.sub(replacement, text)
        if _LEFT.search(text):
            raise RuntimeError(f"{source.relative_to(folder)} of {rev} still imports this checkout's wbc")
        source.write_text(text)
    sys.path.insert(0, str(folder))
    module = importlib.import_module(OTHER)
    importlib.import_module(f"{OTHER}.config")  # (the stack loader and everything it imports)
    strays = sorted(name for name, loaded in sys.modules.items() if name.split(".")[0] == OTHER
                    and not str(getattr(loaded, "__file__", None) or folder).startswith(str(folder)))
    if strays or wbc.Controller is getattr(module, "Controller", None):
        raise RuntimeError(f"the snapshot of {rev} is not apart from this checkout: {strays}")
    return module


class Loop:
    """One controller's closed loop of a work, run a chunk at a time; its tick times [s] kept."""

    def __init__(self, package: Any, spec: dict[str, Any]) -> None:
        self.ctrl = package.load_stack(spec)
        robot = self.ctrl.robot
        self.model, self.data = robot.model, robot.model.createData()
        self.q = robot.standing_start() if robot.floating_base else robot.q_rest.copy()
        self.qd = np.zeros(robot.nv)
        self.dt = 1.0 / self.ctrl.rate
        self.k = 0
        self.times: list[float] = []
        self.statuses: dict[str, int] = {}

    def run(self, ticks: int) -> None:
        ctrl, model, dt = self.ctrl, self.model, self.dt
        q, qd = self.q, self.qd
        floating = ctrl.robot.floating_base
        for _ in range(ticks):
            _, result, seconds = timed_tick(ctrl, q, qd, self.k * dt)
            self.times.append(seconds)
            self.statuses[result.status.value] = self.statuses.get(result.status.value, 0) + 1
            qdd = result.qdd if floating else pin.aba(model, self.data, q, qd, result.u)
            qd_next = qd + dt * qdd
            q, qd = pin.integrate(model, q, dt * 0.5 * (qd + qd_next)), qd_next
            self.k += 1
        self.q, self.qd = q, qd

    def figures(self) -> dict[str, float]:
        return stats(np.asarray(self.times[WARMUP:]) * 1e6)


def compare(other: ModuleType, work: str, ticks: int, chunk: int) -> tuple[dict[str, float], dict[str, float], str]:
    """One run of ``work``: this checkout's figures, ``other``'s, and their statuses."""
    spec = WORKS[work]()
    mine, theirs = Loop(wbc, spec), Loop(other, spec)
    for i in track(range(max(1, ticks // chunk)), description=f"{work:9s}", transient=True):
        for loop in ((mine, theirs) if i % 2 == 0 else (theirs, mine)):
            loop.run(chunk)
    statuses = "; ".join(", ".join(f"{k} {v}" for k, v in sorted(loop.statuses.items())) for loop in (mine, theirs))
    return mine.figures(), theirs.figures(), statuses


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the commit to compare with (any git revision: HEAD~1, a sha, a tag)")
    parser.add_argument("--work", nargs="+", choices=sorted(WORKS), default=["panda", "panda3", "talos"])
    parser.add_argument("--ticks", type=int, default=8000,
                        help="ticks per controller and run (rounded down to whole chunks)")
    parser.add_argument("--chunk", type=int, default=250, help="ticks run by one controller before the other's turn")
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--json", help="write every figure to this file")
    args = parser.parse_args(argv)
    env = environment()
    print(describe_environment(env))
    with tempfile.TemporaryDirectory(prefix="wbc-ab-") as folder:
        other = snapshot(args.rev, Path(folder))
        rows, figures = [], []
        for work in args.work:
            for run in range(args.runs):
                mine, theirs, statuses = compare(other, work, args.ticks, args.chunk)
                rows.append([work, run + 1, mine["median_us"], theirs["median_us"],
                             mine["median_us"] / theirs["median_us"], mine["p99_us"], theirs["p99_us"],
                             mine["p99_us"] / theirs["p99_us"], statuses])
                figures.append({"work": work, "run": run + 1, "this": mine, "other": theirs, "statuses": statuses})
    columns = ["work", "run", "median", f"{args.rev} median", "ratio", "p99", f"{args.rev} p99", "p99 ratio",
               f"statuses (this; {args.rev})"]
    print_table(f"this checkout against {args.rev}, in one process, alternate chunks of {args.chunk} ticks [µs]",
                columns, [[f"{v:.3f}" if isinstance(v, float) and c.endswith("ratio") else v
                           for c, v in zip(columns, row, strict=True)] for row in rows])
    write_json(args.json, env, rev=args.rev, ticks=args.ticks, chunk=args.chunk, runs=figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
