"""Loading robots: a name from ``robots/*.yaml``, a robot YAML file, or a URDF.

A robot YAML file says which URDF to load and how::

    name: panda
    description: Franka Emika Panda, fingers locked
    urdf: panda_description/urdf/panda.urdf   # under example-robot-data's robots/, or a path
    base: fixed                               # fixed | floating (adds a free flyer)
    joints: [panda_joint1, ..., panda_joint7] # joints kept; every other joint is locked
    srdf: talos_data/srdf/talos.srdf          # optional, for a reference configuration
    reference: half_sitting                   # optional, locked joints and q_rest default to it
    q_rest: {panda_joint4: -2.356}            # optional, rest posture per joint [rad]
    end_effector: panda_hand                  # optional, the frame examples use

Relative ``urdf``/``srdf`` paths are looked up next to the YAML file first,
then in example-robot-data's ``share/example-robot-data/robots`` folder.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import yaml

from wbc.errors import ConfigurationError, JointNotFound, RobotNotFound
from wbc.robot import Robot, RobotInfo

ROBOT_KEYS = ("name", "description", "urdf", "base", "joints", "srdf", "reference", "q_rest", "end_effector")


def robots_dir() -> Path:
    """The folder of shipped robot YAML files (package data, or the repository's ``robots/``)."""
    packaged = Path(__file__).parent / "_data" / "robots"
    return packaged if packaged.is_dir() else Path(__file__).resolve().parents[1] / "robots"


def example_robot_data_dir() -> Path:
    """``share/example-robot-data/robots`` of the installed example-robot-data wheel."""
    for entry in [sys.prefix, *sys.path]:
        for candidate in (
            Path(entry) / "cmeel.prefix" / "share" / "example-robot-data" / "robots",
            Path(entry) / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
            / "cmeel.prefix" / "share" / "example-robot-data" / "robots",
        ):
            if candidate.is_dir():
                return candidate
    raise RobotNotFound("example-robot-data is not installed; install it with: pip install example-robot-data")


def shipped_robots() -> list[str]:
    """Names of the robots shipped in ``robots/``."""
    return sorted(p.stem for p in robots_dir().glob("*.yaml"))


def load_robot(name_or_path: str | Path) -> Robot:
    """Load a robot by shipped name (``"panda"``), robot YAML path, or URDF path.

    Raises :class:`RobotNotFound` listing the shipped robots when nothing matches.
    """
    text = str(name_or_path)
    path = Path(text)
    if path.suffix.lower() == ".urdf":
        if not path.is_file():
            raise RobotNotFound(f"URDF file {text!r} does not exist")
        model = pin.buildModelFromUrdf(str(path))
        return Robot(model, name=path.stem)
    if path.suffix.lower() in (".yaml", ".yml"):
        if not path.is_file():
            raise RobotNotFound(f"robot file {text!r} does not exist")
        return robot_from_yaml(path)
    shipped = robots_dir() / f"{text}.yaml"
    if shipped.is_file():
        return robot_from_yaml(shipped)
    raise RobotNotFound(
        f"unknown robot {text!r}; shipped robots are: {', '.join(shipped_robots())}; "
        "or give a path to a robot .yaml or a .urdf file"
    )


def _resolve(rel: str, yaml_file: Path) -> Path:
    local = (yaml_file.parent / rel).resolve()
    if local.is_file():
        return local
    erd = example_robot_data_dir() / rel
    if erd.is_file():
        return erd
    raise RobotNotFound(f"{yaml_file}: file {rel!r} found neither next to it nor in {example_robot_data_dir()}")


def robot_from_yaml(path: Path) -> Robot:
    """Build a :class:`Robot` from a robot YAML file (format in the module docstring)."""
    try:
        spec: Any = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigurationError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(spec, dict):
        raise ConfigurationError(f"{path}: a robot file must be a mapping with keys {', '.join(ROBOT_KEYS)}")
    unknown = sorted(set(spec) - set(ROBOT_KEYS))
    if unknown:
        raise ConfigurationError(f"{path}: unknown key(s) {unknown}; valid keys are: {', '.join(ROBOT_KEYS)}")
    if "urdf" not in spec:
        raise ConfigurationError(f"{path}: missing key 'urdf'")
    base = spec.get("base", "fixed")
    if base not in ("fixed", "floating"):
        raise ConfigurationError(f"{path}: base must be 'fixed' or 'floating', got {base!r}")
    urdf = _resolve(str(spec["urdf"]), path)
    if base == "floating":
        full = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    else:
        full = pin.buildModelFromUrdf(str(urdf))
    q_ref = pin.neutral(full)
    if "srdf" in spec:
        pin.loadReferenceConfigurations(full, str(_resolve(str(spec["srdf"]), path)), False)
        ref_name = spec.get("reference")
        if ref_name is not None:
            refs = {e.key(): np.array(e.data()) for e in full.referenceConfigurations}
            if ref_name not in refs:
                raise ConfigurationError(f"{path}: reference {ref_name!r} not in the SRDF; it has {sorted(refs)}")
            q_ref = refs[ref_name]
    model = full
    first = 2 if base == "floating" else 1
    all_joints = [full.names[i] for i in range(first, full.njoints)]
    if "joints" in spec:
        keep = list(spec["joints"])
        for joint in keep:
            if joint not in all_joints:
                raise JointNotFound(joint, all_joints)
        lock = [full.getJointId(j) for j in all_joints if j not in keep]
        model = pin.buildReducedModel(full, lock, q_ref)
        q_ref = _restrict(full, model, q_ref)
    info = RobotInfo(
        description=str(spec.get("description", "")),
        end_effector=spec.get("end_effector"),
        source=path,
    )
    robot = Robot(model, name=str(spec.get("name", path.stem)), q_rest=q_ref, info=info)
    for joint, value in (spec.get("q_rest") or {}).items():
        idx = robot.configuration_indices([joint])
        robot.q_rest[idx] = value
    if info.end_effector is not None:
        robot.frame_id(info.end_effector)
    return robot


def _restrict(full: pin.Model, reduced: pin.Model, q_full: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The part of a full-model configuration that belongs to the reduced model's joints."""
    q = pin.neutral(reduced)
    for j in range(1, reduced.njoints):
        jf = full.getJointId(reduced.names[j])
        i, k = reduced.idx_qs[j], full.idx_qs[jf]
        q[i : i + reduced.nqs[j]] = q_full[k : k + full.nqs[jf]]
    return np.asarray(q, dtype=float)
