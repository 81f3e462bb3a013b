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
    frames:                                   # optional, frames added to the model (OP_FRAME)
      left_sole_link: {parent: left_ankle_roll_link, translation: [0.035, 0.0, -0.035]}  # [m], rpy [rad] optional
    contact_boxes: {left_sole_link: [0.085, 0.025, 0.005]}  # optional, MuJoCo sole boxes (hx, hy, hz) [m]

Relative ``urdf``/``srdf`` paths are looked up next to the YAML file first,
then in example-robot-data's ``share/example-robot-data/robots`` folder.

Without ``srdf`` the reference configuration is ``pin.neutral`` (base at the
origin, every joint at 0). On a floating base, ``q_rest`` may set the base
pose under the free flyer's name (``root_joint`` from the URDF parser) as 7
numbers ``[x, y, z, qx, qy, qz, qw]`` (a unit quaternion), pinocchio's order.
Each entry of ``frames`` is placed at ``translation`` (and ``rpy``, roll-pitch-yaw)
in the frame ``parent`` (any frame of the model, usually a link). The
``contact_boxes`` are what :class:`~wbc.sim.MujocoPlant` puts under those
frames when it is given no ``contact_boxes`` (see
:func:`wbc.sim.mujoco_plant.resolve_contact_boxes`); they are read back from
the robot file by :func:`declared_contact_boxes`.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import yaml

from wbc.errors import ConfigurationError, FrameNotFound, JointNotFound, RobotNotFound
from wbc.robot import Robot, RobotInfo

ROBOT_KEYS = (
    "name", "description", "urdf", "base", "joints", "srdf", "reference", "q_rest", "end_effector", "frames",
    "contact_boxes",
)
FRAME_KEYS = ("parent", "translation", "rpy")
"""Keys of an entry of a robot file's ``frames``: ``parent`` and ``translation`` required, ``rpy`` optional."""

HalfSizes = tuple[float, float, float]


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
    if "frames" in spec:
        _add_frames(full, spec["frames"], path)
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
    _apply_q_rest(robot, spec.get("q_rest") or {}, path)
    if info.end_effector is not None:
        robot.frame_id(info.end_effector)
    if "contact_boxes" in spec:
        _contact_boxes(spec["contact_boxes"], robot, path)
    return robot


def declared_contact_boxes(robot: Robot) -> dict[str, HalfSizes] | None:
    """The ``contact_boxes`` of the robot file ``robot`` was loaded from, ``{frame: (hx, hy, hz)}`` [m].

    ``None`` when the robot has no robot file (built in code or from a URDF)
    or its file declares no ``contact_boxes``. The file is read again (it
    was validated when the robot was loaded, and is validated again here).
    """
    source = robot.info.source
    if source is None or source.suffix.lower() not in (".yaml", ".yml") or not source.is_file():
        return None
    try:
        spec: Any = yaml.safe_load(source.read_text())
    except yaml.YAMLError as exc:
        raise ConfigurationError(f"{source}: not valid YAML: {exc}") from None
    if not isinstance(spec, dict) or "contact_boxes" not in spec:
        return None
    return _contact_boxes(spec["contact_boxes"], robot, source)


def _numbers(value: object, size: int) -> npt.NDArray[np.float64] | None:
    """``value`` as ``size`` finite floats, or ``None`` when it is not that."""
    if isinstance(value, (bool, str)) or (isinstance(value, list) and any(isinstance(v, (bool, str)) for v in value)):
        return None
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        return None
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        return None
    return arr


def _add_frames(model: pin.Model, frames: object, path: Path) -> None:
    """Add the robot file's ``frames`` to ``model`` as operational frames (format in the module docstring)."""
    if not isinstance(frames, dict):
        raise ConfigurationError(
            f"{path}: frames must be a mapping {{name: {{parent: frame, translation: [x, y, z]}}}}, got {frames!r}"
        )
    for name, entry in frames.items():
        where = f"{path}: frames[{name!r}]"
        if not isinstance(entry, dict):
            raise ConfigurationError(f"{where} must be a mapping with keys {', '.join(FRAME_KEYS)}, got {entry!r}")
        unknown = sorted(set(entry) - set(FRAME_KEYS))
        if unknown:
            raise ConfigurationError(f"{where}: unknown key(s) {unknown}; valid keys are: {', '.join(FRAME_KEYS)}")
        names = [str(f.name) for f in model.frames]
        if str(name) in names:
            raise ConfigurationError(f"{where}: the model already has a frame {name!r}; choose another name")
        for key in ("parent", "translation"):
            if key not in entry:
                raise ConfigurationError(f"{where}: missing key {key!r}")
        parent = str(entry["parent"])
        if parent not in names:
            raise FrameNotFound(parent, names)
        translation = _numbers(entry["translation"], 3)
        if translation is None:
            raise ConfigurationError(f"{where}: translation must be 3 finite numbers [m], got {entry['translation']!r}")
        rpy = _numbers(entry.get("rpy", [0.0, 0.0, 0.0]), 3)
        if rpy is None:
            raise ConfigurationError(f"{where}: rpy must be 3 finite angles [rad], got {entry['rpy']!r}")
        parent_id = model.getFrameId(parent)
        placement = model.frames[parent_id].placement * pin.SE3(pin.rpy.rpyToMatrix(rpy), translation)
        model.addFrame(pin.Frame(str(name), model.frames[parent_id].parentJoint, parent_id, placement,
                                 pin.FrameType.OP_FRAME))


def _apply_q_rest(robot: Robot, q_rest: object, path: Path) -> None:
    """Set ``robot.q_rest`` from the robot file's ``q_rest``: a number per 1-DOF joint [rad or m]; on a
    floating base, the free flyer's name with ``[x, y, z, qx, qy, qz, qw]`` for the base pose."""
    if not isinstance(q_rest, dict):
        raise ConfigurationError(f"{path}: q_rest must be a mapping {{joint: value}}, got {q_rest!r}")
    base = str(robot.model.names[1]) if robot.floating_base else None
    for joint, value in q_rest.items():
        if joint == base:
            pose = _numbers(value, 7)
            if pose is None or abs(float(np.linalg.norm(pose[3:])) - 1.0) > 1e-6:
                raise ConfigurationError(
                    f"{path}: q_rest[{joint!r}] (the floating base) must be 7 finite numbers "
                    f"[x, y, z, qx, qy, qz, qw] with a unit quaternion, got {value!r}"
                )
            robot.q_rest[:7] = pose
            continue
        idx = robot.configuration_indices([joint])
        number = _numbers(value, len(idx))
        if number is None:
            raise ConfigurationError(
                f"{path}: q_rest[{joint!r}] must be {len(idx)} finite number(s) [rad or m], got {value!r}"
            )
        robot.q_rest[idx] = number


def _contact_boxes(boxes: object, robot: Robot, path: Path) -> dict[str, HalfSizes]:
    """The robot file's ``contact_boxes``, checked: known frames, 3 finite half sizes > 0 [m] each."""
    if not isinstance(boxes, dict):
        raise ConfigurationError(f"{path}: contact_boxes must be a mapping {{frame: [hx, hy, hz]}}, got {boxes!r}")
    out: dict[str, HalfSizes] = {}
    for name, sizes in boxes.items():
        robot.frame_id(str(name))
        arr = _numbers(sizes, 3)
        if arr is None or np.any(arr <= 0):
            raise ConfigurationError(
                f"{path}: contact_boxes[{name!r}] must be 3 half sizes (hx, hy, hz) > 0 [m], got {sizes!r}"
            )
        out[str(name)] = (float(arr[0]), float(arr[1]), float(arr[2]))
    return out


def _restrict(full: pin.Model, reduced: pin.Model, q_full: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The part of a full-model configuration that belongs to the reduced model's joints."""
    q = pin.neutral(reduced)
    for j in range(1, reduced.njoints):
        jf = full.getJointId(reduced.names[j])
        i, k = reduced.idx_qs[j], full.idx_qs[jf]
        q[i : i + reduced.nqs[j]] = q_full[k : k + full.nqs[jf]]
    return np.asarray(q, dtype=float)
