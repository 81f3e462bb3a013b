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
    feet: [left_sole_link, right_sole_link]   # optional (floating base), the sole frames experiments stand on
    frames:                                   # optional, frames added to the model (OP_FRAME)
      left_sole_link: {parent: left_ankle_roll_link, translation: [0.035, 0.0, -0.035]}  # [m], rpy [rad] optional
    contact_boxes: {left_sole_link: [0.085, 0.025, 0.005]}  # optional, MuJoCo sole boxes (hx, hy, hz) [m]
    muscles:                                  # optional (fixed base): the actuators are muscles, not the joints
      - {name: shoulder_flexor, f_max: 800, moment_arms: {shoulder: 0.04}}   # [N], {joint: arm [m]}
    acceleration_limit: 10                    # optional, [rad/s^2]: a number, or {joint: number} (others 10)
    armature: srdf                            # optional, [kg m^2]: srdf (rotor_params), a number or {joint: number}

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
:func:`wbc.sim.mujoco_plant.resolve_contact_boxes`); without them it puts a default box under each
of the ``feet``. Both are kept in :attr:`Robot.info <wbc.robot.RobotInfo>`. Errors name the file,
the key and its line (the reader of :mod:`wbc.spec`). ``acceleration_limit`` is the braking the joint limits
assume (:mod:`wbc.joint_limits`; the position and velocity limits themselves are the URDF's). ``armature`` is
each joint's reflected rotor inertia, added to the diagonal of ``M`` (controller and simulators alike): ``srdf``
reads the SRDF's ``rotor_params`` (rotor inertia times gear ratio squared; Talos' give 0.1 kg m^2), which the
URDF does not carry; without the key the URDF's (none).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import ConfigurationError, FrameNotFound, JointNotFound, RobotNotFound
from wbc.joint_limits import DEFAULT_ACCELERATION
from wbc.muscles import muscles_spec, read_muscles
from wbc.robot import HalfSizes, Robot, RobotInfo
from wbc.spec import Node, is_number, kind_text, read_file
from wbc.tolerances import UNIT_QUATERNION

ROBOT_KEYS = (
    "name", "description", "urdf", "base", "joints", "srdf", "reference", "q_rest", "end_effector", "feet",
    "frames", "contact_boxes", "muscles", "acceleration_limit", "armature",
)
FRAME_KEYS = ("parent", "translation", "rpy")
"""Keys of an entry of a robot file's ``frames``: ``parent`` and ``translation`` required, ``rpy`` optional."""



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
        return Robot(model, name=path.stem, info=RobotInfo(urdf=path.resolve()))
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


def _resolve(node: Node, key: str) -> Path:
    """The file named by ``key``: next to the robot file first, then in example-robot-data's robots folder."""
    rel = node.string(key)
    local = (node.source.base / rel).resolve()
    if local.is_file():
        return local
    erd = example_robot_data_dir() / rel
    if erd.is_file():
        return erd
    raise node.error(key, f"file {rel!r} found neither next to the robot file nor in {example_robot_data_dir()}")


def robot_from_yaml(path: Path) -> Robot:
    """Build a :class:`Robot` from a robot YAML file (format in the module docstring); every error is a
    :class:`~wbc.spec.SpecError` naming the file, the key and its line."""
    source, data = read_file(path)
    spec = source.root(data, ROBOT_KEYS)
    spec.raw("urdf", required=True)
    base = spec.choice("base", ("fixed", "floating"), "fixed")
    urdf = _resolve(spec, "urdf")
    try:
        if base == "floating":
            full = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        else:
            full = pin.buildModelFromUrdf(str(urdf))
    except (RuntimeError, ValueError) as exc:
        raise spec.error("urdf", f"pinocchio cannot read {urdf}: {exc}") from None
    q_ref = pin.neutral(full)
    srdf, reference = None, None
    if spec.has("srdf"):
        srdf = _resolve(spec, "srdf")
        pin.loadReferenceConfigurations(full, str(srdf), False)
        if spec.has("reference"):
            refs = {e.key(): np.array(e.data()) for e in full.referenceConfigurations}
            reference = spec.choice("reference", sorted(refs), what="SRDF reference configuration")
            q_ref = refs[reference]
    frames = _add_frames(full, spec) if spec.has("frames") else {}
    model = full
    first = 2 if base == "floating" else 1
    all_joints = [str(full.names[i]) for i in range(first, full.njoints)]
    keep = spec.strings("joints")
    if keep is not None:
        for joint in keep:
            if joint not in all_joints:
                raise spec.error("joints", str(JointNotFound(joint, all_joints)))
        lock = [full.getJointId(j) for j in all_joints if j not in keep]
        model = pin.buildReducedModel(full, lock, q_ref)
        q_ref = _restrict(full, model, q_ref)
    name = spec.string("name", path.stem)
    muscles = None
    if spec.has("muscles"):
        if base == "floating":
            raise spec.error("muscles", "muscles act on a fixed-base robot's joints; this robot has base: floating")
        muscles = read_muscles(spec, [str(model.names[j]) for j in range(1, model.njoints)], model.nv)
    robot = Robot(model, name=name, q_rest=q_ref, muscles=muscles)
    _apply_q_rest(robot, spec)
    if spec.has("armature"):
        _apply_armature(robot, spec)
    info = RobotInfo(
        description=spec.string("description", ""),
        end_effector=_frame(spec, "end_effector", robot) if spec.has("end_effector") else None,
        source=path,
        urdf=urdf,
        feet=tuple(_frame(spec, "feet", robot, name) for name in spec.strings("feet") or ()),
        contact_boxes=_contact_boxes(spec, robot) if spec.has("contact_boxes") else None,
        joints=tuple(keep) if keep is not None else None,
        srdf=srdf,
        reference=reference,
        frames=frames,
        acceleration_limit=_acceleration_limit(spec, robot) if spec.has("acceleration_limit") else None,
    )
    robot.info = info
    return robot


def declared_contact_boxes(robot: Robot) -> dict[str, HalfSizes] | None:
    """The ``contact_boxes`` of the robot's file, ``{frame: (hx, hy, hz)}`` [m]; ``None`` when the robot has
    no robot file (built in code or from a URDF) or its file declares none."""
    return None if robot.info.contact_boxes is None else dict(robot.info.contact_boxes)


def _frame(node: Node, key: str, robot: Robot, name: str | None = None) -> str:
    """``name`` (default: the key's string) when it is a frame of ``robot``; else an error at ``key``."""
    frame = node.string(key) if name is None else name
    if frame not in robot.frame_names:
        raise node.error(key, str(FrameNotFound(frame, robot.frame_names)))
    return frame


def _numbers(node: Node, key: str, value: object, size: int, what: str) -> npt.NDArray[np.float64]:
    """``value`` as ``size`` finite numbers, or an error at ``key`` saying it must be ``what``."""
    if not (isinstance(value, list) and len(value) == size and all(is_number(v) for v in value)) and not (
            size == 1 and is_number(value)):
        raise node.error(key, f"must be {what}, got {kind_text(value)}")
    return np.atleast_1d(np.asarray(value, dtype=float))


def _add_frames(model: pin.Model, spec: Node) -> dict[str, dict[str, object]]:
    """Add the robot file's ``frames`` to ``model`` as operational frames (format in the module docstring);
    returns them, ``{name: {parent, translation, rpy}}``."""
    added: dict[str, dict[str, object]] = {}
    frames = spec.raw("frames")
    if not isinstance(frames, dict):
        raise spec.error("frames", f"must be a mapping {{name: {{parent: frame, translation: [x, y, z]}}}}, got "
                         f"{kind_text(frames)}")
    for name in frames:
        entry = Node(spec.source, frames[name], ("frames", str(name)), FRAME_KEYS)
        names = [str(f.name) for f in model.frames]
        if str(name) in names:
            raise entry.source.error(entry.path, f"the model already has a frame {name!r}; choose another name")
        parent = entry.string("parent", required=True)
        entry.raw("translation", required=True)
        if parent not in names:
            raise entry.error("parent", str(FrameNotFound(parent, names)))
        translation = _numbers(entry, "translation", entry.raw("translation"), 3, "3 finite numbers [m]")
        rpy = _numbers(entry, "rpy", entry.raw("rpy", [0.0, 0.0, 0.0]), 3, "3 finite angles [rad]")
        parent_id = model.getFrameId(parent)
        placement = model.frames[parent_id].placement * pin.SE3(pin.rpy.rpyToMatrix(rpy), translation)
        model.addFrame(pin.Frame(str(name), model.frames[parent_id].parentJoint, parent_id, placement,
                                 pin.FrameType.OP_FRAME))
        added[str(name)] = {"parent": parent, "translation": translation.tolist(), "rpy": rpy.tolist()}
    return added


def _apply_armature(robot: Robot, spec: Node) -> None:
    """The robot file's ``armature`` on the actuated joints' diagonal of ``M`` [kg m^2] (module docstring)."""
    model, k = robot.model, robot.n_unactuated
    value = spec.raw("armature")
    if value == "srdf":
        if not spec.has("srdf"):
            raise spec.error("armature", "'srdf' reads the SRDF's rotor_params, and this file names no srdf")
        rotors = model.copy()
        pin.loadRotorParameters(rotors, str(_resolve(spec, "srdf")), False)
        armature = np.asarray(rotors.rotorInertia * rotors.rotorGearRatio**2, dtype=float)[k:]
    elif isinstance(value, dict):
        node = Node(spec.source, value, ("armature",), tuple(str(name) for name in value))
        armature = np.asarray(model.armature, dtype=float)[k:].copy()
        for name in value:
            if name not in robot.joint_names:
                raise node.error(str(name), str(JointNotFound(str(name), robot.joint_names)))
            armature[robot.joint_names.index(name)] = node.number(str(name), nonnegative=True)
    else:
        armature = np.full(robot.nj, spec.number("armature", nonnegative=True))
    model.armature[k:] = armature


def _apply_q_rest(robot: Robot, spec: Node) -> None:
    """Set ``robot.q_rest`` from the robot file's ``q_rest``: a number per 1-DOF joint [rad or m]; on a
    floating base, the free flyer's name with ``[x, y, z, qx, qy, qz, qw]`` for the base pose."""
    q_rest = spec.raw("q_rest", {}) or {}
    if not isinstance(q_rest, dict):
        raise spec.error("q_rest", f"must be a mapping {{joint: value}}, got {kind_text(q_rest)}")
    node = Node(spec.source, q_rest, ("q_rest",), tuple(str(k) for k in q_rest))
    base = str(robot.model.names[1]) if robot.floating_base else None
    for joint, value in q_rest.items():
        if joint == base:
            what = "7 finite numbers [x, y, z, qx, qy, qz, qw] with a unit quaternion (the floating base)"
            pose = _numbers(node, joint, value, 7, what)
            if abs(float(np.linalg.norm(pose[3:])) - 1.0) > UNIT_QUATERNION:
                raise node.error(joint, f"must be {what}, got {kind_text(value)}")
            robot.q_rest[:7] = pose
            continue
        if joint not in robot.joint_names:
            raise node.error(joint, str(JointNotFound(str(joint), robot.joint_names)))
        idx = robot.configuration_indices([joint])
        robot.q_rest[idx] = _numbers(node, joint, value, len(idx), f"{len(idx)} finite number(s) [rad or m]")


def _acceleration_limit(spec: Node, robot: Robot) -> npt.NDArray[np.float64]:
    """The robot file's ``acceleration_limit`` per actuated joint [rad/s^2]: a number > 0 for all, or
    ``{joint: number}`` (the others :data:`~wbc.joint_limits.DEFAULT_ACCELERATION`)."""
    value = spec.raw("acceleration_limit")
    if not isinstance(value, dict):
        return np.full(robot.nj, spec.number("acceleration_limit", positive=True))
    node = Node(spec.source, value, ("acceleration_limit",), tuple(str(k) for k in value))
    out = np.full(robot.nj, DEFAULT_ACCELERATION)
    joints = robot.joint_names
    for name in value:
        if name not in joints:
            raise node.error(str(name), str(JointNotFound(str(name), joints)))
        out[joints.index(name)] = node.number(str(name), positive=True)
    return out


def _contact_boxes(spec: Node, robot: Robot) -> dict[str, HalfSizes]:
    """The robot file's ``contact_boxes``, checked: known frames, 3 finite half sizes > 0 [m] each."""
    boxes = spec.raw("contact_boxes")
    if not isinstance(boxes, dict):
        raise spec.error("contact_boxes", f"must be a mapping {{frame: [hx, hy, hz]}}, got {kind_text(boxes)}")
    node = Node(spec.source, boxes, ("contact_boxes",), tuple(str(k) for k in boxes))
    out: dict[str, HalfSizes] = {}
    for name, sizes in boxes.items():
        frame = _frame(node, str(name), robot, str(name))
        arr = _numbers(node, frame, sizes, 3, "3 half sizes (hx, hy, hz) > 0 [m]")
        if np.any(arr <= 0):
            raise node.error(frame, f"must be 3 half sizes (hx, hy, hz) > 0 [m], got {kind_text(sizes)}")
        out[frame] = (float(arr[0]), float(arr[1]), float(arr[2]))
    return out


def _restrict(full: pin.Model, reduced: pin.Model, q_full: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The part of a full-model configuration that belongs to the reduced model's joints."""
    q = pin.neutral(reduced)
    for j in range(1, reduced.njoints):
        jf = full.getJointId(reduced.names[j])
        i, k = reduced.idx_qs[j], full.idx_qs[jf]
        q[i : i + reduced.nqs[j]] = q_full[k : k + full.nqs[jf]]
    return np.asarray(q, dtype=float)


def dump_robot(robot: Robot) -> dict[str, object]:
    """The robot file of ``robot`` as a mapping (the format of the module docstring) that :func:`load_robot` of
    a file of it reads back into the same model, rest posture, frames, contact boxes, muscles, braking accelerations
    and armature. Paths are
    absolute. Only a robot loaded from a robot file can be written (:attr:`RobotInfo.urdf` and the rest)."""
    info = robot.info
    if info.urdf is None or info.source is None:
        raise ConfigurationError(f"robot {robot.name!r} was not loaded from a robot file; only those can be written "
                                 "back to one")
    out: dict[str, object] = {"name": robot.name}
    if info.description:
        out["description"] = info.description
    out["urdf"] = str(info.urdf)
    out["base"] = "floating" if robot.floating_base else "fixed"
    if info.joints is not None:
        out["joints"] = list(info.joints)
    if info.srdf is not None:
        out["srdf"] = str(info.srdf)
        if info.reference is not None:
            out["reference"] = info.reference
    if info.frames:
        out["frames"] = {name: dict(frame) for name, frame in info.frames.items()}
    model = robot.model
    q_rest: dict[str, object] = {}
    for j in range(1, model.njoints):
        i, n = int(model.idx_qs[j]), int(model.nqs[j])
        values = [float(v) for v in robot.q_rest[i : i + n]]
        q_rest[str(model.names[j])] = values[0] if n == 1 else values
    out["q_rest"] = q_rest
    if info.end_effector is not None:
        out["end_effector"] = info.end_effector
    if info.feet:
        out["feet"] = list(info.feet)
    if info.contact_boxes is not None:
        out["contact_boxes"] = {name: list(sizes) for name, sizes in info.contact_boxes.items()}
    if robot.muscles is not None:
        out["muscles"] = muscles_spec(robot.muscles, robot.joint_names)
    if info.acceleration_limit is not None:
        out["acceleration_limit"] = dict(zip(robot.joint_names, info.acceleration_limit.tolist(), strict=True))
    armature = np.asarray(model.armature, dtype=float)[robot.n_unactuated:]
    if np.any(armature != 0.0):  # as loaded (srdf, a number or per joint): written per joint [kg m^2]
        out["armature"] = dict(zip(robot.joint_names, armature.tolist(), strict=True))
    return out
