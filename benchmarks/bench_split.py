"""Where a closed-loop tick's time goes: its pieces timed inside the loop, not one by one.

Usage::

    python benchmarks/bench_split.py [--work talos example2 ...] [--ticks 3000] [--json out.json]

``timeit`` of a piece on one captured state flatters it: in the loop every piece runs after the others have
pushed its code and data out of the caches, and a small numpy call costs two to four times its ``timeit``. Here
the works of ``bench_ab.py`` run their closed loop (1 ms: a floating base's own ``qdd`` integrated, a fixed
base's torques through pinocchio's ABA) and each piece of the tick is wrapped in a timer where it is looked up
(a module's function, a class's method): the pinocchio pass (``Robot.terms``), the tasks' rows, the joint-space
command, a fixed base's direct solve, the floating base's hierarchy and its compiled assembly, the hard rows'
reduction, the cascade's step and its compiled calls. The table gives each piece's time a tick [µs] (inclusive:
a piece's time holds the pieces it calls, so the rows do not add up) and its calls a tick, after 300 ticks of
warm-up; ``build`` and ``solve`` are the two halves of the tick. Each timer adds some 0.3 µs a call.

A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.progress import track

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_ab import WORKS, Loop  # noqa: E402
from common import describe_environment, environment, print_table, write_json  # noqa: E402

import wbc  # noqa: E402
from wbc import cascade, controller, floating, robot, stack_plan  # noqa: E402
from wbc.qp import active_set, nullspace  # noqa: E402
from wbc.qp.kernels import floating_kernels  # noqa: E402

WARMUP = 300
PIECES: list[tuple[str, str, str]] = [
    ("controller.Controller", "build", "build"),
    ("controller.Controller", "solve_problem", "solve"),
    ("robot.Robot", "terms", "pinocchio pass (Robot.terms)"),
    ("stack_plan.StackPlan", "motion_rows", "tasks' rows"),
    ("stack_plan.StackPlan", "task_levels", "tasks' rows (fixed base)"),
    ("controller.Controller", "joint_space_command", "joint-space command"),
    ("controller", "floating_hierarchy", "floating hierarchy"),
    ("floating", "assembly", "  assembly"),
    ("floating", "padded_level", "  levels padded"),
    ("floating", "_inequality", "  inequality rows"),
    ("floating.Support", "of", "  support"),
    ("controller.Controller", "_direct", "direct solve (fixed base)"),
    ("controller", "solve_cascade", "cascade"),
    ("nullspace.Reducer", "__init__", "  hard rows reduced"),
    ("cascade._Run", "step", "  cascade step"),
    ("cascade", "polish", "    active-set polish"),
    ("active_set", "_sign_feasible", "      sign test"),
]
"""(where it is looked up, its name, its label): the pieces timed"""
KERNELS = ("assemble", "inequality", "reduce_hard", "held_step", "free_step", "level_start", "held_start", "steps",
           "residual_norm", "level_met", "sign_problem", "pad_rows")
"""the compiled calls timed (``wbc.qp.compiled_floating``), where numba runs"""

MODULES = {"controller": controller, "floating": floating, "robot": robot, "stack_plan": stack_plan,
           "cascade": cascade, "nullspace": nullspace, "active_set": active_set}


def _owner(path: str) -> Any:
    module, *attributes = path.split(".")
    owner: Any = MODULES[module]
    for attribute in attributes:
        owner = getattr(owner, attribute)
    return owner


class Timers:
    """The wrapped pieces' accumulated time [s] and calls."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._undo: list[tuple[Any, str, Any]] = []

    def wrap(self, owner: Any, name: str, label: str) -> None:
        original = getattr(owner, name)
        seconds, calls = self.seconds, self.calls
        seconds[label], calls[label] = 0.0, 0

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                seconds[label] += time.perf_counter() - start
                calls[label] += 1

        self._undo.append((owner, name, owner.__dict__[name] if isinstance(owner, type) else original))
        setattr(owner, name, timed)

    def reset(self) -> None:
        for label in self.seconds:
            self.seconds[label], self.calls[label] = 0.0, 0

    def restore(self) -> None:
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)
        self._undo.clear()


def split(make: Callable[[], dict[str, Any]], ticks: int, label: str) -> list[tuple[str, float, float]]:
    """Each piece's time [µs] and calls a tick over ``ticks`` ticks of the work after the warm-up."""
    timers = Timers()
    for path, name, piece in PIECES:
        timers.wrap(_owner(path), name, piece)
    kernels = floating_kernels()
    for name in KERNELS if kernels is not None else ():
        timers.wrap(kernels, name, f"compiled {name}")
    try:
        loop = Loop(wbc, make())  # (bench_ab's closed loop: the tick's build and solve, then the plant's step)
        for k in track(range(WARMUP + ticks), description=f"{label:15s}", transient=True):
            if k == WARMUP:
                timers.reset()
            loop.run(1)
    finally:
        timers.restore()
    return [(piece, timers.seconds[piece] / ticks * 1e6, timers.calls[piece] / ticks)
            for piece in timers.seconds if timers.calls[piece]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", nargs="+", choices=sorted(WORKS), default=["talos", "example2"])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--json", help="write every figure to this file")
    args = parser.parse_args(argv)
    env = environment()
    print(describe_environment(env))
    figures = {}
    for work in args.work:
        pieces = split(WORKS[work], args.ticks, work)
        figures[work] = [{"piece": piece, "us_per_tick": us, "calls_per_tick": calls} for piece, us, calls in pieces]
        tick = sum(us for piece, us, _ in pieces if piece in ("build", "solve"))
        print_table(f"{work}: where a tick's time goes, in the loop ({args.ticks} ticks, µs a tick, inclusive)",
                    ["piece", "µs a tick", "share of the tick", "calls a tick"],
                    [[piece, f"{us:.1f}", f"{us / tick:.0%}", f"{calls:.2f}"] for piece, us, calls in pieces])
    write_json(args.json, env, ticks=args.ticks, works=figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
