"""wbc and TSID side by side on the same two works, in turns (A B, then B A), with the ratios (issue #9).

Usage::

    python benchmarks/bench_vs_tsid.py [--rounds 3] [--tsid-python PATH] [--json out.json]

Works (each side a script of its own, run in a process of its own, from ``/``):

``panda``
    the hand position on a 0.2 x 0.1 m figure eight (4 s), kp 400 / kd 40, 8000 ticks at 1 kHz.
    TSID: ``tsid_panda.py`` (the posture a 1e-3-weighted task on the same level, no limits).
    wbc: ``vs_tsid/wbc_panda.py`` (the rest posture as the joint-space command, ``M^-1``, torque and joint
    limits on); ``--levels 3`` (three strict levels, lexicographic) is run too, for the cost of levels, and
    ``--tasks 3`` (those three levels' tasks in one level), to tell the levels' own cost from their tasks'. Where
    numba is installed, the panda's direct tick is compiled (``wbc.qp.compiled``), and both panda sides are run
    on the numpy path too (``WBC_NUMBA=0``), in the same turns.
``talos``
    both soles 6D, one level: CoM on a 5 cm lateral sinusoid at 0.5 Hz (weight 1, kp 20) + posture
    (weight 1e-3, kp 10), actuation bounds, each side integrating its own ``qdd``, 3000 ticks.
    TSID: ``tsid_talos.py``; wbc: ``vs_tsid/wbc_talos.py`` under both cascades, and under gauss with wbc's joint
    limits too (``--joint-limits``: more work than TSID's, which bounds nothing but the torques; the ratio says
    what the limits cost).

Each side times the task references and the solve of every tick (``time.perf_counter``) and prints its
median and p99 after 100 ticks of warm-up. The rounds alternate the order of each work's sides (TSID first,
then last: A B, B A), and each ratio is a round's figure over the same round's TSID run; the table gives their
range and their median. TSID lives in its own venv (its pinocchio differs from ours):
``../shared/anchors/setup_tsid.sh DIR`` builds it; this script looks for ``DIR/bin/python`` at
``--tsid-python`` (default ``$WBC_TSID_PYTHON``, else ``/tmp/tsidenv/bin/python``) and the anchors at
``--anchors`` (default ``$WBC_TSID_ANCHORS``, else ``../shared/anchors`` next to the checkout). Without
them it says so and runs the wbc sides only. A benchmark, not a test: nothing is asserted. The machine is
shared: only the ratios of one run, taken in turns, mean much.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import describe_environment, environment, print_table, write_json

HERE = Path(__file__).resolve().parent
LINE = re.compile(r"median (?P<median>[\d.]+) us\s+p99 (?P<p99>[\d.]+) us")


@dataclass(frozen=True)
class Side:
    """One script of a work: ``python`` runs ``script ARGS`` from ``/``."""

    work: str
    label: str
    python: str
    script: Path
    args: tuple[str, ...] = ()
    env: tuple[tuple[str, str], ...] = ()
    """variables added to the environment of its process"""

    def run(self) -> tuple[float, float, str]:
        """Median and p99 [µs] of the script's ticks, and its output line."""
        out = subprocess.run([self.python, str(self.script), *self.args], cwd="/", capture_output=True, text=True,
                             timeout=1800, env={**os.environ, **dict(self.env)})
        lines = [line for line in out.stdout.splitlines() if "tick:" in line]
        match = LINE.search(lines[-1]) if lines else None
        if out.returncode != 0 or match is None:
            raise RuntimeError(f"{self.label} failed (exit {out.returncode}): {out.stdout[-500:]} {out.stderr[-1500:]}")
        return float(match["median"]), float(match["p99"]), lines[-1]


def sides(tsid_python: str | None, anchors: Path) -> list[Side]:
    wbc_python = sys.executable
    found = [Side("panda", "wbc panda", wbc_python, HERE / "vs_tsid" / "wbc_panda.py", ("8000",)),
             Side("panda", "wbc panda 3 levels", wbc_python, HERE / "vs_tsid" / "wbc_panda.py",
                  ("8000", "--levels", "3")),
             Side("panda", "wbc panda, the 3 levels' tasks in 1 level", wbc_python, HERE / "vs_tsid" / "wbc_panda.py",
                  ("8000", "--tasks", "3")),
             Side("talos", "wbc talos gauss", wbc_python, HERE / "vs_tsid" / "wbc_talos.py", ("3000",)),
             Side("talos", "wbc talos lexicographic", wbc_python, HERE / "vs_tsid" / "wbc_talos.py",
                  ("3000", "--cascade", "lexicographic")),
             Side("talos", "wbc talos gauss, joint limits too", wbc_python, HERE / "vs_tsid" / "wbc_talos.py",
                  ("3000", "--joint-limits"))]
    if importlib.util.find_spec("numba") is not None:  # the panda's direct tick compiled: the numpy path too
        numpy_path = (("WBC_NUMBA", "0"),)
        found[2:2] = [Side("panda", "wbc panda, numpy path", wbc_python, found[0].script, found[0].args, numpy_path),
                      Side("panda", "wbc panda 3 levels, numpy path", wbc_python, found[1].script, found[1].args,
                           numpy_path)]
    if tsid_python is not None:
        found.insert(0, Side("panda", "TSID panda", tsid_python, anchors / "tsid_panda.py", ("8000",)))
        found.insert(len(found) - 3, Side("talos", "TSID talos", tsid_python, anchors / "tsid_talos.py", ("3000",)))
    return found


def turn(order: list[Side], round_: int) -> list[Side]:
    """The sides of round ``round_``: ``order`` in even rounds, each work's sides reversed in odd ones (A B, then
    B A: a VM that slows down or speeds up within a round favours neither side over two rounds)."""
    if round_ % 2 == 0:
        return order
    works = list(dict.fromkeys(side.work for side in order))
    return [side for work in works for side in reversed([s for s in order if s.work == work])]


def find_tsid(python: str | None, anchors: Path) -> str | None:
    """The TSID venv's python if it and the anchors are there, else None (and why, on stdout)."""
    path = python or os.environ.get("WBC_TSID_PYTHON") or "/tmp/tsidenv/bin/python"
    missing = [str(p) for p in (Path(path), anchors / "tsid_panda.py", anchors / "tsid_talos.py") if not p.exists()]
    if missing:
        print(f"TSID is not here ({', '.join(missing)} missing): build it with ../shared/anchors/setup_tsid.sh DIR "
              "and pass --tsid-python DIR/bin/python; running the wbc sides only.")
        return None
    code = "import tsid; from importlib.metadata import version; print(version('tsid'))"
    check = subprocess.run([path, "-c", code], cwd="/", capture_output=True, text=True, timeout=120)
    if check.returncode != 0:
        print(f"{path} cannot import tsid ({check.stderr.strip()[-200:]}); running the wbc sides only.")
        return None
    print(f"TSID {check.stdout.strip()} from {path}")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3, help="turns of every side (A B A B ...)")
    parser.add_argument("--tsid-python", default=None, help="the python of the TSID venv")
    default_anchors = os.environ.get("WBC_TSID_ANCHORS") or str(HERE.parent.parent / "shared" / "anchors")
    parser.add_argument("--anchors", default=default_anchors, help="the folder of tsid_panda.py and tsid_talos.py")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    env = environment()
    print(describe_environment(env))
    anchors = Path(args.anchors)
    order = sides(find_tsid(args.tsid_python, anchors), anchors)
    figures: dict[str, list[tuple[float, float]]] = {side.label: [] for side in order}
    for round_ in range(args.rounds):
        for side in turn(order, round_):
            median, p99, line = side.run()
            figures[side.label].append((median, p99))
            print(f"round {round_ + 1}/{args.rounds}: {line}", flush=True)
    rows = []
    for side in order:
        runs = np.array(figures[side.label])
        tsid = figures.get(f"TSID {side.work}")
        ratio = ratio_p99 = ""
        if tsid is not None and not side.label.startswith("TSID"):
            per_round = runs / np.array(tsid)  # each round against the TSID run next to it
            ratio = f"{per_round[:, 0].min():.2f}-{per_round[:, 0].max():.2f} ({np.median(per_round[:, 0]):.2f})"
            ratio_p99 = f"{per_round[:, 1].min():.2f}-{per_round[:, 1].max():.2f} ({np.median(per_round[:, 1]):.2f})"
        rows.append((side.label, " ".join(f"{m:.0f}" for m in runs[:, 0]), " ".join(f"{p:.0f}" for p in runs[:, 1]),
                     ratio, ratio_p99))
    print_table(f"per tick [µs], {args.rounds} rounds in turns; ratios per round against TSID (their median)",
                ("side", "median per round", "p99 per round", "median / TSID", "p99 / TSID"), rows)
    one, three = np.array(figures["wbc panda"])[:, 0], np.array(figures["wbc panda 3 levels"])[:, 0]
    levels = three / one  # each round's 3-level median against its 1-level one (the aim: <= 1.5)
    print("panda, 3 strict levels / 1 level, median, per round: " + " ".join(f"{r:.2f}" for r in levels))
    together = three / np.array(figures["wbc panda, the 3 levels' tasks in 1 level"])[:, 0]
    print("panda, 3 strict levels / their 3 tasks in 1 level (the levels' own cost), median, per round: "
          + " ".join(f"{r:.2f}" for r in together))
    if "wbc panda, numpy path" in figures:
        compiled = one / np.array(figures["wbc panda, numpy path"])[:, 0]
        print("panda, compiled / numpy path, median, per round: " + " ".join(f"{r:.2f}" for r in compiled))
    write_json(args.json, env, rounds=args.rounds, figures=figures, three_levels_over_one=levels.tolist(),
               three_levels_over_their_tasks_in_one=together.tolist())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
