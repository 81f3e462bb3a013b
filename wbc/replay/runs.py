"""The runs of a replay: a record checked against its robot and sampled at the display rate.

A replay shows the record's rows at ``fps`` frames per second of run time: frame ``i`` is the first row at
or after ``t_0 + i / fps`` (and the last row is always a frame), so every embedded value is a logged value
(``q`` in float32), never an interpolation. What a run carries per frame: ``t`` [s], ``q``, the tick
status, each task's error norm [its unit], the value and target [m] of the tasks that have a point in space
(a frame origin, the CoM) and the contact forces in their contact frames [N, N m].

Which traces are points: the record's ``meta["tasks"]`` (``{entry: task type}``, written by
:func:`wbc.sim.run_closed_loop`) names the task types; a record without it (a CSV log keeps no meta) has a
3-wide trace taken as a point when its first value is the CoM or a frame origin of the robot at that row's
``q``. Contacts are drawn on the frames of ``meta["contacts"]`` (``{contact: frame}``), or on the frame of
the contact's own name.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import RecordError, check_number
from wbc.robot import Robot
from wbc.sim.record import Record, coordinate_names

Array = npt.NDArray[np.float64]

POINT_TASKS = {"frame_position": "frame", "frame_pose": "frame", "com": "com"}
"""task types whose trace is a point in space [m], and how it is drawn"""

POINT_MATCH = 1e-6
"""[m] how close a 3-wide trace must be to the CoM or a frame origin to be drawn as that point"""


@dataclass
class Run:
    """One run, sampled: ``rows`` of the record, their ``t`` [s] and ``q`` (float32); ``status`` codes into
    ``statuses``; ``errors[name]`` and ``units[name]``; ``points[name] = (kind, values, targets)`` with kind
    ``"frame"`` or ``"com"``; ``forces[contact] = (frame, forces)``; ``notes`` what could not be drawn."""

    label: str
    rows: npt.NDArray[np.int64]
    t: Array
    q: npt.NDArray[np.float32]
    statuses: list[str]
    status: npt.NDArray[np.uint8]
    errors: dict[str, npt.NDArray[np.float32]]
    units: dict[str, str]
    points: dict[str, tuple[str, npt.NDArray[np.float32], npt.NDArray[np.float32]]]
    forces: dict[str, tuple[str, npt.NDArray[np.float32]]]
    meta: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        """``t_last - t_first`` of the record [s]: the slider's range."""
        return float(self.t[-1] - self.t[0])


def check_record(record: Record, robot: Robot, label: str = "the log") -> None:
    """Raise :class:`~wbc.errors.RecordError` unless ``record`` is a non-empty log of ``robot`` with a finite,
    increasing ``t`` and a finite ``q`` on every row (task errors, traces and forces may be NaN: a task was
    disabled, a contact not in force)."""
    logged = record.meta.get("robot")
    if logged and logged != robot.name:
        raise RecordError(f"{label} is a log of robot {logged!r}, not of {robot.name!r}; replay it with its own "
                          f"robot (wbc.load_robot({logged!r}))")
    if len(record) == 0:
        raise RecordError(f"{label} is empty (0 ticks): there is nothing to replay")
    if record.q.ndim != 2 or record.q.shape[1] != robot.nq:
        raise RecordError(f"{label} has {record.q.shape[-1]} configuration coordinates per row, robot "
                          f"{robot.name!r} has nq = {robot.nq}: it is a log of another robot")
    if record.names is not None:
        expected = coordinate_names(robot).q
        wrong = [(a, b) for a, b in zip(record.names.q, expected, strict=True) if a != b]
        if wrong:
            raise RecordError(f"{label} is a log of another robot: its coordinate {wrong[0][0]!r} is "
                              f"{wrong[0][1]!r} on robot {robot.name!r} ({len(wrong)} of {robot.nq} names differ)")
    bad = np.flatnonzero(~(np.isfinite(record.t) & np.isfinite(record.q).all(axis=1)))
    if bad.size:
        shown = ", ".join(str(int(i)) for i in bad[:5]) + (", ..." if bad.size > 5 else "")
        raise RecordError(f"{label} has {bad.size} row(s) of {len(record)} whose t or q is NaN or inf (rows "
                          f"{shown}); a replay needs a finite state on every row (record.head(k) keeps the first "
                          "k rows)")
    if np.any(np.diff(record.t) <= 0):
        k = int(np.flatnonzero(np.diff(record.t) <= 0)[0])
        raise RecordError(f"{label}: t must increase from row to row; row {k + 1} (t = {record.t[k + 1]:.6g} s) "
                          f"does not come after row {k} (t = {record.t[k]:.6g} s)")


def frame_rows(t: Array, fps: float) -> npt.NDArray[np.int64]:
    """The rows shown at ``fps`` frames per second: the first row at or after each ``t_0 + i / fps``, and the
    last row (distinct, increasing)."""
    rate = check_number("fps (frames per second)", fps)
    times = t[0] + np.arange(0.0, float(t[-1] - t[0]), 1.0 / rate)
    rows = np.searchsorted(t, times - 1e-9 * max(1.0, abs(float(t[-1]))), side="left")
    return np.unique(np.concatenate([[0], np.minimum(rows, t.size - 1), [t.size - 1]])).astype(np.int64)


def sample_run(record: Record, robot: Robot, label: str, fps: float) -> Run:
    """``record`` checked (:func:`check_record`) and sampled at ``fps`` (a :class:`Run`)."""
    check_record(record, robot, repr(label))
    rows = frame_rows(record.t, fps)
    statuses = sorted({str(s) for s in record.status[rows]})
    codes = {s: i for i, s in enumerate(statuses)}
    run = Run(label=label, rows=rows, t=np.asarray(record.t[rows], dtype=float),
              q=np.asarray(record.q[rows], dtype=np.float32), statuses=statuses,
              status=np.array([codes[str(s)] for s in record.status[rows]], dtype=np.uint8),
              errors={name: np.asarray(err[rows], dtype=np.float32) for name, err in record.errors.items()},
              units={name: record.units.get(name, "") for name in record.errors}, points={}, forces={},
              meta=dict(record.meta))
    types = _json(record.meta.get("tasks"))
    for name, (values, targets) in record.traces.items():
        kind = POINT_TASKS.get(types[name], "") if name in types else _point_kind(record, robot, values)
        if kind and values.shape[1] == 3 and targets.shape[1] == 3:
            run.points[name] = (kind, np.asarray(values[rows], dtype=np.float32),
                                np.asarray(targets[rows], dtype=np.float32))
    frames = _json(record.meta.get("contacts"))
    for name, force in record.forces.items():
        frame = frames.get(name, name)
        if frame not in robot.frame_names or force.shape[1] not in (3, 6):
            run.notes.append(f"contact {name!r}: no frame {frame!r} on the robot, its force is not drawn")
            continue
        run.forces[name] = (frame, np.asarray(force[rows], dtype=np.float32))
    return run


def _json(text: str | None) -> dict[str, str]:
    """A meta entry holding a JSON mapping (empty for None or anything else)."""
    if not text:
        return {}
    try:
        data = json.loads(text)
    except ValueError:
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def _point_kind(record: Record, robot: Robot, values: Array) -> str:
    """``"com"`` or ``"frame"`` when the first finite value of a 3-wide trace is the CoM or a frame origin at
    that row's ``q`` (within :data:`POINT_MATCH`), else ``""``."""
    if values.shape[1] != 3:
        return ""
    finite = np.flatnonzero(np.isfinite(values).all(axis=1))
    if not finite.size:
        return ""
    k = int(finite[0])
    model, data = robot.model, robot.model.createData()
    q = np.asarray(record.q[k], dtype=float)
    if np.linalg.norm(pin.centerOfMass(model, data, q) - values[k]) < POINT_MATCH:
        return "com"
    pin.framesForwardKinematics(model, data, q)
    origins = np.array([data.oMf[i].translation for i in range(model.nframes)])
    return "frame" if np.min(np.linalg.norm(origins - values[k], axis=1)) < POINT_MATCH else ""
