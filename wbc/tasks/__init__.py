"""Tasks ``A qdd = b`` and joint-space commands ``u0``."""

from wbc.tasks.base import JointCommand, Task, TaskRows
from wbc.tasks.com import CoM
from wbc.tasks.force import ContactForce
from wbc.tasks.frame import FrameOrientation, FramePose, FramePosition
from wbc.tasks.joint import JointTrajectory, Posture, RestPosture
from wbc.tasks.momentum import AngularMomentum

TASK_TYPES: dict[str, type[Task]] = {
    cls.type_name: cls
    for cls in (JointTrajectory, Posture, FramePosition, FrameOrientation, FramePose, CoM, AngularMomentum,
                ContactForce)
}
JOINT_COMMAND_TYPES: dict[str, type[JointCommand]] = {RestPosture.type_name: RestPosture}

__all__ = [
    "JOINT_COMMAND_TYPES",
    "TASK_TYPES",
    "AngularMomentum",
    "CoM",
    "ContactForce",
    "FrameOrientation",
    "FramePose",
    "FramePosition",
    "JointCommand",
    "JointTrajectory",
    "Posture",
    "RestPosture",
    "Task",
    "TaskRows",
]
