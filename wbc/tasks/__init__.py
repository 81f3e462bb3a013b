"""Tasks: motion tasks ``A qdd = b``, force tasks on the contact forces, and joint-space commands ``u0``.

Importing this package registers every shipped type in :mod:`wbc.registry` (``TASKS``, ``JOINT_SPACES``).
"""

from wbc.tasks.base import ForceTask, JointCommand, Task, TaskRows
from wbc.tasks.com import CoM
from wbc.tasks.force import ContactForce
from wbc.tasks.frame import FrameOrientation, FramePose, FramePosition
from wbc.tasks.hybrid import HybridForce
from wbc.tasks.impedance import Impedance
from wbc.tasks.joint import GravityCompensation, JointTrajectory, Posture, RestPosture
from wbc.tasks.momentum import AngularMomentum

__all__ = [
    "AngularMomentum",
    "CoM",
    "ContactForce",
    "ForceTask",
    "FrameOrientation",
    "FramePose",
    "FramePosition",
    "GravityCompensation",
    "HybridForce",
    "Impedance",
    "JointCommand",
    "JointTrajectory",
    "Posture",
    "RestPosture",
    "Task",
    "TaskRows",
]
