"""What a replay draws of a robot: its kinematic tree, its visual meshes (each once) and the frames it marks.

The browser computes the forward kinematics itself from the logged ``q`` (``viewer.js``), so a replay holds
the joint tree once and one configuration per frame. Pinocchio's conventions: joint ``j`` is placed at
``M_j = M_parent(j) * placement_j * motion_j(q)``, joint 0 is the world (the universe), a placement is
``[x, y, z, qx, qy, qz, qw]`` [m] (a translation and a unit quaternion) in the parent joint's frame.

Geometry, in order of preference, per link:

1. the URDF's visual meshes (``Robot.info.urdf``, loaded by pinocchio; a mesh file used by several links is
   embedded once); a visual primitive (box, cylinder, sphere) becomes its bounding box;
2. where a link has collision geometry but no visual one, or the visual meshes cannot be read at all, the
   bounding boxes of its collision geometry;
3. a robot without a URDF (built in code): for each body, the box of the same mass and rotational
   inertia.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import ConfigurationError, RobotNotFound
from wbc.robot import Robot
from wbc.robots import example_robot_data_dir

Array = npt.NDArray[np.float64]

JOINT_KINDS = ("revolute", "revolute_unbounded", "prismatic", "free_flyer")
"""the joint kinds the browser's forward kinematics knows (every shipped robot has only these)"""

BOX_GRAY = (0.7, 0.7, 0.7, 1.0)
"""RGBA of inertia boxes and collision boxes"""


@dataclass(frozen=True)
class Joint:
    """Joint of the tree (pinocchio index ``index``, >= 1): its ``parent`` (0 = the world), its ``placement``
    in the parent's frame, ``kind`` (one of :data:`JOINT_KINDS`), its unit ``axis`` (revolute, prismatic) and
    the index ``iq`` of its first coordinate in ``q``."""

    index: int
    name: str
    parent: int
    placement: tuple[float, ...]
    kind: str
    axis: tuple[float, ...]
    iq: int


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in its own frame: ``vertices (n, 3)`` [m] (scale applied), ``triangles (m, 3)``."""

    key: str
    vertices: npt.NDArray[np.float32]
    triangles: npt.NDArray[np.uint32]


@dataclass(frozen=True)
class Shape:
    """One drawn piece of a link: mesh ``mesh`` (an index into :attr:`Scene.meshes`) or, for ``mesh = -1``, the
    box of half sizes ``box`` [m]; at ``placement`` in joint ``joint``'s frame; ``color`` RGBA in [0, 1]."""

    name: str
    joint: int
    placement: tuple[float, ...]
    color: tuple[float, ...]
    mesh: int = -1
    box: tuple[float, ...] = (0.0, 0.0, 0.0)


@dataclass
class Scene:
    """A robot as the replay draws it; ``source`` says where its geometry came from (for the page's notes)."""

    joints: list[Joint]
    shapes: list[Shape]
    meshes: list[Mesh]
    frames: dict[str, tuple[int, tuple[float, ...]]] = field(default_factory=dict)
    """marked frames (contacts): ``{name: (joint, placement)}``"""
    source: str = ""


def placement_list(placement: pin.SE3) -> tuple[float, ...]:
    """``[x, y, z, qx, qy, qz, qw]`` of an SE3 (pinocchio's quaternion order)."""
    quat = pin.Quaternion(placement.rotation).coeffs()
    return _floats(np.concatenate([placement.translation, quat]))


def _floats(values: npt.ArrayLike) -> tuple[float, ...]:
    return tuple(float(x) for x in np.asarray(values, dtype=float).ravel())


def robot_scene(robot: Robot, frames: tuple[str, ...] = ()) -> Scene:
    """The :class:`Scene` of ``robot`` with the named ``frames`` marked (each must be a frame of the robot)."""
    model = robot.model
    joints = [_joint(model, j) for j in range(1, model.njoints)]
    marked = {}
    for name in frames:
        frame = model.frames[robot.frame_id(name)]
        marked[name] = (int(frame.parentJoint), placement_list(frame.placement))
    urdf = robot.info.urdf
    if urdf is None:
        return Scene(joints, _inertia_boxes(model), [], marked, "inertia boxes (the robot has no URDF)")
    meshes: list[Mesh] = []
    visual, note = _geometry(robot, urdf, pin.VISUAL)
    collision, _ = _geometry(robot, urdf, pin.COLLISION)
    shapes = _shapes(visual, meshes, boxes_only=False) if visual is not None else []
    drawn = {int(g.parentFrame) for g in visual.geometryObjects} if visual is not None else set()
    if collision is not None:
        missing = [g for g in collision.geometryObjects if int(g.parentFrame) not in drawn]
        shapes += _boxes(missing)
    source = f"visual meshes of {urdf.name}" + (f"; {note}" if note else "")
    if not shapes:
        return Scene(joints, _inertia_boxes(model), [], marked, f"inertia boxes ({urdf.name} has no geometry)")
    return Scene(joints, shapes, meshes, marked, source)


def _joint(model: pin.Model, j: int) -> Joint:
    joint = model.joints[j]
    name, kind = str(model.names[j]), joint.shortname()
    axis: tuple[float, ...] = (0.0, 0.0, 0.0)
    if kind == "JointModelFreeFlyer":
        kind = "free_flyer"
    elif joint.nv == 1:
        data = joint.createData()
        joint.calc(data, pin.neutral(model))
        motion = np.asarray(data.S).reshape(6)
        linear, angular = motion[:3], motion[3:]
        revolute = bool(np.linalg.norm(angular) > 0.5)
        vector = angular if revolute else linear
        axis = _floats(vector / np.linalg.norm(vector))
        kind = ("revolute_unbounded" if joint.nq == 2 else "revolute") if revolute else "prismatic"
    else:
        raise ConfigurationError(f"joint {name!r} is a {kind}; a replay draws joints of the kinds "
                                 f"{', '.join(JOINT_KINDS)} (revolute and prismatic of any axis, unbounded revolute, "
                                 "free flyer)")
    return Joint(j, name, int(model.parents[j]), placement_list(model.jointPlacements[j]), kind, axis,
                 int(model.idx_qs[j]))


def _geometry(robot: Robot, urdf: Path, kind: pin.GeometryType) -> tuple[pin.GeometryModel | None, str]:
    """Pinocchio's geometry model of ``kind`` from ``urdf`` (package:// paths resolved in example-robot-data),
    or None and why not (a mesh file that cannot be read)."""
    dirs = [str(urdf.parent)]
    with contextlib.suppress(RobotNotFound):  # no example-robot-data: the URDF's own folder only
        dirs.append(str(example_robot_data_dir().parent.parent))
    try:
        return pin.buildGeomFromUrdf(robot.model, str(urdf), kind, package_dirs=dirs), ""
    except (RuntimeError, ValueError, OSError) as exc:
        what = "visual" if kind == pin.VISUAL else "collision"
        return None, f"its {what} meshes could not be read ({str(exc).splitlines()[0][:160]}), collision boxes drawn"


def _shapes(geometry: pin.GeometryModel, meshes: list[Mesh], boxes_only: bool) -> list[Shape]:
    """A :class:`Shape` per geometry object: meshes added to ``meshes`` once per (file, scale)."""
    index: dict[str, int] = {}
    shapes = []
    for obj in geometry.geometryObjects:
        geo = obj.geometry
        color = _floats(obj.meshColor)
        if boxes_only or not hasattr(geo, "tri_indices") or geo.num_tris == 0:
            shapes += _boxes([obj], color)
            continue
        key = f"{obj.meshPath}|{' '.join(f'{s:.6g}' for s in obj.meshScale)}"
        if key not in index:
            triangles = np.array([[t[0], t[1], t[2]] for t in (geo.tri_indices(i) for i in range(geo.num_tris))],
                                 dtype=np.uint32)
            index[key] = len(meshes)
            meshes.append(Mesh(key, np.asarray(geo.vertices(), dtype=np.float32), triangles))
        shapes.append(Shape(str(obj.name), int(obj.parentJoint), placement_list(obj.placement), color,
                            mesh=index[key]))
    return shapes


def _boxes(objects: list[pin.GeometryObject], color: tuple[float, ...] = BOX_GRAY) -> list[Shape]:
    """The local bounding box of each geometry object, as a box shape (centred where the box is)."""
    out = []
    for obj in objects:
        geo = obj.geometry
        geo.computeLocalAABB()
        lo, hi = np.asarray(geo.aabb_local.min_), np.asarray(geo.aabb_local.max_)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            continue
        centre = obj.placement * pin.SE3(np.eye(3), (lo + hi) / 2)
        half = _floats(np.maximum((hi - lo) / 2, 1e-3))
        out.append(Shape(str(obj.name), int(obj.parentJoint), placement_list(centre), color, box=half))
    return out


def _inertia_boxes(model: pin.Model) -> list[Shape]:
    """For each body of positive mass, the uniform box of the same mass and principal inertia, at its CoM along
    its principal axes (half sizes from ``I_x = m (b^2 + c^2) / 3`` with half sizes ``a, b, c``)."""
    out = []
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        mass = float(inertia.mass)
        if mass <= 0:
            continue
        moments, axes = np.linalg.eigh(np.asarray(inertia.inertia))
        if np.linalg.det(axes) < 0:
            axes[:, 0] *= -1
        total = moments.sum() / 2
        half = np.sqrt(np.maximum(3.0 * (total - moments) / mass, 1e-6))
        placement = pin.SE3(axes, np.asarray(inertia.lever))
        out.append(Shape(f"{model.names[j]}_inertia", j, placement_list(placement), BOX_GRAY,
                         box=_floats(half)))
    return out
