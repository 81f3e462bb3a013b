"""A run in the browser: one self-contained HTML file that replays a record in 3D.

:func:`write_replay` writes the page; ``wbc run STACK --html out.html``, ``wbc experiment table1 --html``
and ``wbc view LOG`` (:mod:`wbc.replay.serve`, loopback by default) use it. The page shows the robot's
visual meshes moving through the logged ``q`` at real time (play/pause, a time slider over the run's
duration, a speed), the targets and actual positions of the point tasks (a frame origin: the target path as
a line and the hand's trace; the CoM and its target), the contact frames with their forces as arrows, a
panel with the time, the tick status and each task's error at the current frame, and other runs of the same
robot overlaid as ghosts. Nothing is fetched when it is viewed: the viewer's JavaScript (meshcat's bundled
three.js viewer, from the installed ``meshcat`` package, and ``viewer.js``), the meshes and the runs are in
the file.

Modules: :mod:`.scene` (the robot: joint tree, meshes, marked frames), :mod:`.runs` (a record checked and
sampled at the display rate), :mod:`.page` (the HTML and its embedded data), :mod:`.serve` (``wbc view``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from wbc.errors import ConfigurationError
from wbc.replay.page import load_replay, page_html, payload, write_text_atomic
from wbc.replay.runs import Run, check_record, frame_rows, sample_run
from wbc.replay.scene import Scene, robot_scene
from wbc.robot import Robot
from wbc.sim.record import Record

DEFAULT_FPS = 50.0
"""frames per second of run time embedded in a replay (20 ticks apart at 1 kHz)"""


def run_label(record: Record) -> str:
    """A record's default label: its stack, else its metric, else ``"run"``."""
    return record.meta.get("stack") or record.meta.get("metric") or "run"


def replay_html(runs: Sequence[tuple[str, Record]], robot: Robot, *, fps: float = DEFAULT_FPS,
                title: str | None = None) -> str:
    """The replay page of ``runs`` (``(label, record)``, the first drawn solid, the others as ghosts) of
    ``robot`` at ``fps`` frames per second of run time.

    Raises :class:`~wbc.errors.RecordError` for an empty record, a record of another robot or one with
    non-finite rows, and :class:`~wbc.errors.ConfigurationError` for no runs or repeated labels.
    """
    if not runs:
        raise ConfigurationError("a replay needs at least one run")
    labels = [label for label, _ in runs]
    if len(set(labels)) != len(labels):
        raise ConfigurationError(f"the runs of a replay need distinct labels, got {labels}")
    sampled = [sample_run(record, robot, label, fps) for label, record in runs]
    contact_frames = tuple(sorted({frame for run in sampled for frame, _ in run.forces.values()}))
    scene = robot_scene(robot, contact_frames)
    heading = title or f"{labels[0]} on {robot.name}" + (f" (+ {len(runs) - 1} ghost(s))" if len(runs) > 1 else "")
    spec, data = payload(scene, sampled, heading, robot.name, robot.weight, fps)
    return page_html(spec, data)


def write_replay(record: Record, robot: Robot, path: str | Path, *, ghosts: Mapping[str, Record] | None = None,
                 label: str | None = None, fps: float = DEFAULT_FPS, title: str | None = None) -> Path:
    """Write the replay of ``record`` (a run of ``robot``) to the HTML file ``path`` and return the path.

    ``ghosts`` are more runs of the same robot, ``{label: record}``, drawn as translucent robots beside the
    first (e.g. the three metrics of Table 1); ``label`` names the first run (default: its stack or metric);
    ``fps`` is the display rate in frames per second of run time (the slider moves through the rows
    sampled at that rate; each embedded ``q`` is a logged row, in float32). Every record is checked before
    anything is written (:func:`~wbc.replay.runs.check_record`): a bad one raises
    :class:`~wbc.errors.RecordError` and leaves no file.
    """
    if Path(path).suffix.lower() not in (".html", ".htm"):
        raise ConfigurationError(f"a replay is an HTML file: give a path ending in .html, got {str(path)!r}")
    runs = [(label or run_label(record), record), *(ghosts or {}).items()]
    return write_text_atomic(Path(path), replay_html(runs, robot, fps=fps, title=title))


__all__ = [
    "DEFAULT_FPS",
    "Run",
    "Scene",
    "check_record",
    "frame_rows",
    "load_replay",
    "replay_html",
    "robot_scene",
    "run_label",
    "sample_run",
    "write_replay",
]
