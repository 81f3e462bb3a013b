"""Simulated plants and the closed-loop runner.

=============  ===========================================  =========================
name           plant                                        notes
=============  ===========================================  =========================
``pinocchio``  :class:`PinocchioPlant`: ABA, semi-implicit   model error, friction
``mujoco``     :class:`MujocoPlant`: MuJoCo from ``MjSpec``  sole boxes if floating
=============  ===========================================  =========================

:func:`make_plant` builds one by name; :func:`run_closed_loop` closes the loop
and returns a :class:`Record` (:mod:`wbc.sim.failure` says when a run fails).
MuJoCo is imported only when a MuJoCo plant is made.
"""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, Any

from wbc.errors import ConfigurationError, UnknownChoiceError
from wbc.robot import Robot
from wbc.sim.failure import PlantDiverged, Reason, RobotFell, RunFailure, RunInterrupted, RunStopped
from wbc.sim.plant import PinocchioPlant, Plant, perturbed_model
from wbc.sim.record import Record
from wbc.sim.runner import Event, Tick, run_closed_loop

if TYPE_CHECKING:
    from wbc.replay import write_replay
    from wbc.sim.mujoco_plant import MujocoPlant

PLANT_NAMES = ("pinocchio", "mujoco")


def default_plant(robot: Robot) -> str:
    """The plant a run of ``robot`` takes unless told otherwise: ``"mujoco"`` for a floating base (it has a floor
    and contacts; pinocchio's ABA has neither, so a humanoid would free-fall), ``"pinocchio"`` for a fixed one."""
    return "mujoco" if robot.floating_base else "pinocchio"


def make_plant(name: str, robot: Robot, dt: float = 1e-3, **options: Any) -> Plant:
    """The plant called ``name`` (``"pinocchio"`` or ``"mujoco"``) for ``robot`` at period ``dt`` [s].

    ``options`` go to the plant's constructor: ``model_error``, ``friction``,
    ``seed`` for pinocchio; ``integrator``, ``contact_boxes``, ``floor_friction`` and
    ``contact_solref`` for MuJoCo. An unknown name raises
    :class:`~wbc.errors.UnknownChoiceError`, an unknown option :class:`~wbc.errors.ConfigurationError`.
    """
    cls: type[Any]
    if name == "pinocchio":
        cls = PinocchioPlant
    elif name == "mujoco":
        from wbc.sim.mujoco_plant import MujocoPlant

        cls = MujocoPlant
    else:
        raise UnknownChoiceError("plant", name, PLANT_NAMES)
    valid = [p for p in inspect.signature(cls).parameters if p not in ("robot", "dt")]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ConfigurationError(f"unknown option(s) {unknown} for plant {name!r}; valid options are: "
                                 f"{', '.join(valid) or 'none'}")
    plant: Plant = cls(robot, dt=dt, **options)
    return plant


def __getattr__(attr: str) -> Any:
    """``wbc.sim.MujocoPlant`` and ``wbc.sim.write_replay`` (:mod:`wbc.replay`) on first use, so that importing
    wbc.sim imports neither mujoco nor the replay."""
    if attr == "MujocoPlant":
        from wbc.sim.mujoco_plant import MujocoPlant

        return MujocoPlant
    if attr == "write_replay":
        from wbc.replay import write_replay

        return write_replay
    raise AttributeError(f"module 'wbc.sim' has no attribute {attr!r}")


__all__ = [
    "PLANT_NAMES",
    "Event",
    "MujocoPlant",
    "PinocchioPlant",
    "Plant",
    "PlantDiverged",
    "Reason",
    "Record",
    "RobotFell",
    "RunFailure",
    "RunInterrupted",
    "RunStopped",
    "Tick",
    "default_plant",
    "make_plant",
    "perturbed_model",
    "run_closed_loop",
    "write_replay",
]
