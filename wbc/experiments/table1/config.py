"""Table 1's configuration: :class:`Table1Config`, from the command line or a YAML file."""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wbc.errors import ConfigurationError, check_choice, check_number, check_range
from wbc.spec import read_file
from wbc.trajectories import PLANES

METRICS: tuple[tuple[str, str], ...] = (
    ("M^-2", "N = M^-2 (eq. 29)"),
    ("M^-1", "N = M^-1 (eq. 30)"),
    ("I", "N = I (eq. 31)"),
)
"""the three laws of Table 1: metric name and label"""
MINK = "mink"
MINK_LABEL = "mink IK + inverse dynamics (eq. 18)"
LABELS = {**dict(METRICS), MINK: MINK_LABEL}
SHORT = {"M^-2": "M^-2", "M^-1": "M^-1", "I": "I", MINK: "mink"}

PAPER_RMS = {"M^-2": (0.0122, 0.0130), "M^-1": (0.0126, 0.0136), "I": (0.0130, 0.0140)}
"""Table 1 of the paper (Sarcos Master Arm, hydraulic): slow (8 s) and fast (4 s) RMS error [m]"""

REACH_TOLERANCE = 1e-4
"""[m] a kinematic RMS of the IK plan above this means the path is out of reach (0.1 x 0.1 m on talos_arm: 1e-7 m;
0.2 x 0.2 m: 0.11 m, and every controller diverges)"""
QUICK_DURATION = 1.0
"""seconds per run with ``quick``"""
PLANTS = ("pinocchio", "mujoco")



@dataclass(frozen=True)
class Table1Config:
    """Everything that defines a Table 1 experiment (units: m, s, rad, kg m^2, N m s/rad).

    ``duration`` (s per run) overrides ``cycles`` (per speed); ``kd`` defaults to
    ``2 sqrt(kp)``; ``frame`` to the robot's end effector. See the module docstring.
    """

    robot: str = "talos_arm"
    plant: str = "pinocchio"
    model_error: float = 0.2
    friction: float = 0.5
    seed: int = 0
    armature: float = 0.1
    width: float = 0.1
    height: float = 0.1
    plane: str = "yz"
    slow_period: float = 8.0
    fast_period: float = 4.0
    cycles: float = 2.0
    duration: float | None = None
    kp: float = 400.0
    kd: float | None = None
    rest_kp: float = 10.0
    rest_kd: float = 6.0
    solver: str = "proxsuite"
    dt: float = 1e-3
    frame: str | None = None
    mink: bool = True
    perfect: bool = True

    def validated(self) -> Table1Config:
        """This configuration with its numbers checked; raises :class:`~wbc.errors.ConfigurationError`."""
        for name in ("width", "height", "slow_period", "fast_period", "cycles", "kp", "dt"):
            check_number(name, getattr(self, name))
        if self.duration is not None:
            check_number("duration", self.duration)
        if self.kd is not None:
            check_number("kd", self.kd, allow_zero=True)
        for name in ("rest_kp", "rest_kd", "friction", "armature"):
            check_number(name, getattr(self, name), allow_zero=True)
        check_range("model_error", self.model_error, 0.0, 1.0, high_included=False)
        check_choice("plant", self.plant, PLANTS)
        check_choice("plane", self.plane, PLANES)
        return self

    @staticmethod
    def from_file(path: str | Path) -> Table1Config:
        """The configuration of a YAML file whose keys are this class's fields (any subset; the rest keep
        their defaults); errors name the file, the key and its line."""
        source, data = read_file(path)
        fields = dataclasses.fields(Table1Config)
        node = source.root(data, [f.name for f in fields])
        values: dict[str, Any] = {}
        for f in fields:
            if node.has(f.name):
                kind = str(f.type)
                if kind.startswith("bool"):
                    values[f.name] = node.boolean(f.name, False)
                elif kind.startswith("int"):
                    values[f.name] = node.integer(f.name)
                elif kind.startswith("float"):
                    values[f.name] = node.number(f.name)
                else:
                    values[f.name] = node.string(f.name)
        for name in values:  # the semantic checks, each at its own line
            try:
                dataclasses.replace(Table1Config(), **{name: values[name]}).validated()
            except ConfigurationError as exc:
                raise node.error(name, str(exc)) from None
        return Table1Config(**values).validated()

    @property
    def periods(self) -> tuple[float, float]:
        return (float(self.slow_period), float(self.fast_period))

    @property
    def task_kd(self) -> float:
        return 2.0 * math.sqrt(self.kp) if self.kd is None else float(self.kd)

    def run_duration(self, period: float) -> float:
        """Simulated seconds of one run at ``period`` s per cycle."""
        return float(self.duration) if self.duration is not None else float(self.cycles) * period

    def window_start(self, period: float) -> float:
        """Start of the RMS window [s]: one period (skip the first cycle) if the run has two or more."""
        return period if self.run_duration(period) >= 2 * period - 1e-9 else 0.0

    @property
    def imperfect(self) -> bool:
        return self.model_error > 0 or self.friction > 0


def quick(config: Table1Config) -> Table1Config:
    """The short version of ``config`` (:data:`QUICK_DURATION` s per run) that tests use."""
    return dataclasses.replace(config, duration=QUICK_DURATION)



def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``wbc experiment table1`` (each given one overrides ``--config``'s value)."""
    d = Table1Config()
    parser.add_argument("--config", type=Path, help="a YAML file of Table1Config fields (see wbc.experiments.table1)")
    parser.add_argument("--robot", default=d.robot, help=f"a shipped robot or a robot file (default {d.robot})")
    parser.add_argument("--plant", choices=PLANTS, default=d.plant, help="the simulator (default pinocchio)")
    parser.add_argument("--model-error", type=float, default=d.model_error,
                        help=f"the plant's mass and inertia error, a fraction in [0, 1) (default {d.model_error:g})")
    parser.add_argument("--friction", type=float, default=d.friction,
                        help=f"the plant's viscous joint friction [N m s/rad] (default {d.friction:g})")
    parser.add_argument("--seed", type=int, default=d.seed, help="seed of the model-error draw (default 0)")
    parser.add_argument("--armature", type=float, default=d.armature,
                        help=f"armature on every joint, controller and plant [kg m^2] (default {d.armature:g}, "
                        "Talos' SRDF rotor inertia x gear ratio^2; 0 = the bare URDF)")
    parser.add_argument("--width", type=float, default=d.width, help=f"figure-eight width [m] (default {d.width:g})")
    parser.add_argument("--height", type=float, default=d.height,
                        help=f"figure-eight height [m] (default {d.height:g})")
    parser.add_argument("--plane", default=d.plane, help=f"plane of the figure-eight (default {d.plane})")
    parser.add_argument("--periods", type=float, nargs=2, metavar=("SLOW", "FAST"),
                        default=[d.slow_period, d.fast_period], help="seconds per cycle (default 8 4)")
    parser.add_argument("--cycles", type=float, default=d.cycles, help="cycles per run (default 2)")
    parser.add_argument("--duration", type=float, help="seconds per run (overrides --cycles)")
    parser.add_argument("--kp", type=float, default=d.kp, help=f"task stiffness [1/s^2] (default {d.kp:g})")
    parser.add_argument("--kd", type=float, help="task damping [1/s] (default 2 sqrt(kp))")
    parser.add_argument("--solver", default=d.solver, help=f"wbc solver (default {d.solver})")
    parser.add_argument("--out", type=Path, default=Path("table1"), help="output directory (default ./table1)")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_DURATION:g} s per run (a smoke test)")
    parser.add_argument("--no-mink", action="store_true", help="leave out the mink baseline")
    parser.add_argument("--no-perfect", action="store_true", help="leave out the perfect-model section")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def config_from_args(args: argparse.Namespace, argv: list[str]) -> Table1Config:
    """The configuration of the command line: ``--config``'s file (or the defaults), then every option given
    on the command line (``argv``) over it."""
    base = Table1Config.from_file(args.config) if args.config is not None else Table1Config()
    given = {a.split("=", 1)[0] for a in argv if a.startswith("--")}
    options = {"--robot": ("robot", args.robot), "--plant": ("plant", args.plant),
               "--model-error": ("model_error", args.model_error), "--friction": ("friction", args.friction),
               "--seed": ("seed", args.seed), "--armature": ("armature", args.armature),
               "--width": ("width", args.width), "--height": ("height", args.height), "--plane": ("plane", args.plane),
               "--cycles": ("cycles", args.cycles), "--duration": ("duration", args.duration),
               "--kp": ("kp", args.kp), "--kd": ("kd", args.kd), "--solver": ("solver", args.solver)}
    changes = {field: value for flag, (field, value) in options.items() if flag in given}
    if "--periods" in given:
        changes.update(slow_period=args.periods[0], fast_period=args.periods[1])
    if args.no_mink:
        changes["mink"] = False
    if args.no_perfect:
        changes["perfect"] = False
    config = dataclasses.replace(base, **changes)
    return (quick(config) if args.quick else config).validated()


