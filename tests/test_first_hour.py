"""What a new user meets in the first hour (#15): every shipped stack on its default plant, Ctrl-C and failed runs
that keep their log and plot, one effort-limit warning per run, the plot's panels, the README's names and
commands, and the README's "Use" block run as written."""

from __future__ import annotations

import json
import re
import shlex
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import wbc
from wbc import cli, config
from wbc.errors import EffortLimitWarning
from wbc.qp.backends import SOLVER_NAMES
from wbc.registry import CONTACTS, JOINT_SPACES, TASKS, TRAJECTORIES
from wbc.sim import RunFailure, default_plant, make_plant, run_closed_loop
from wbc.sim.failure import FALL_DROP

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PANDA = wbc.load_robot("panda")


def readme_block(language: str, after: str) -> str:
    """The first fenced ``language`` block of the README after the line ``after``."""
    start = README.index(after)
    match = re.search(rf"^```{language}\n(.*?)^```", README[start:], re.S | re.M)
    assert match, f"no {language} block after {after!r}"
    return match.group(1)


# -- every shipped stack, 2 s on its default plant -------------------------------------------------------------


@pytest.mark.parametrize("name", config.shipped_stacks())
def test_every_shipped_stack_runs_2_s_on_its_default_plant(name: str) -> None:
    """MuJoCo for a floating base, pinocchio for a fixed one, from the start ``wbc run`` takes: the run ends (no
    RunFailure: it neither diverged nor fell), no tick fell back, the state stays finite, a floating base stays
    within FALL_DROP of its start height and its top task ends near its target."""
    ctrl = wbc.load_stack(name)
    robot = ctrl.robot
    plant = make_plant(default_plant(robot), robot, dt=1.0 / ctrl.rate)
    assert plant.__class__.__name__.lower().startswith("mujoco" if robot.floating_base else "pinocchio")
    q0 = robot.standing_start()
    with warnings.catch_warnings():
        warnings.simplefilter("error", wbc.errors.FallbackWarning)
        record = run_closed_loop(ctrl, plant, 2.0, q0, progress=None)
    assert len(record) == round(2.0 * ctrl.rate)
    assert np.all(np.isfinite(record.q)) and np.all(np.isfinite(record.u))
    assert "fallback" not in record.status_counts()
    if robot.floating_base:
        assert float(record.q[:, 2].min()) > float(q0[2]) - FALL_DROP
    top = next(entry.name for entry in ctrl.entries if entry.enabled and np.all(np.isfinite(record.errors[entry.name])))
    assert float(record.errors[top][-1]) < 0.05, (top, record.errors[top][-1])


def test_the_default_plant_is_mujoco_for_a_floating_base_only() -> None:
    assert default_plant(wbc.load_robot("talos")) == "mujoco"
    assert default_plant(PANDA) == "pinocchio"


# -- Ctrl-C and diverged runs ------------------------------------------------------------------------------------


def test_ctrl_c_mid_run_ends_with_one_line_exit_1_and_the_partial_log_and_plot(tmp_path: Path) -> None:
    """SIGINT to a ``wbc run`` in its closed loop (a 60 s run; the signal comes 3 s after the imports are done)."""
    log, plot = tmp_path / "run.csv", tmp_path / "run.png"
    argv = ["run", "panda_eight_M-1", "--duration", "60", "--log", str(log), "--plot", str(plot), "--json"]
    script = ("import sys, wbc.cli, wbc.sim, wbc.plots, matplotlib.pyplot\n"
              "print('ready', flush=True)\n"
              f"sys.exit(wbc.cli.main({argv!r}))\n")
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "ready"
        time.sleep(3.0)
        assert child.poll() is None, "the run ended before the signal"
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=120)
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate()
    assert child.returncode == cli.EXIT_FAILED, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "interrupted" in lines[0] and "Ctrl-C" in lines[0], err
    summary = json.loads(out)
    ticks = summary["ticks"]
    assert 0 < ticks < 60_000 and summary["failure"]
    rows = log.read_text().splitlines()
    assert len(rows) == ticks + 1  # the header and every tick done
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_diverged_run_writes_its_plot_too(tmp_path: Path) -> None:
    """20 Hz and stiff gains: the loop blows up; ``--plot`` still draws the ticks before it, titled as ended."""
    stack = tmp_path / "diverge.yaml"
    stack.write_text("robot: panda\nrate: 20\nsolver: oracle\nstack:\n  - - {name: hand, type: frame_position, "
                     "frame: panda_hand, kp: 100000, kd: 1000, target: [0.5, 0.3, 0.3]}\n")
    plot = tmp_path / "diverge.png"
    out = subprocess.run([sys.executable, "-m", "wbc.cli", "run", str(stack), "--duration", "5", "--plot", str(plot)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == cli.EXIT_FAILED and "diverged" in out.stderr and "Traceback" not in out.stderr
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_diverged_runs_figure_says_when_it_ended() -> None:
    ctrl = wbc.load_stack({"robot": "panda", "rate": 20, "solver": "oracle", "stack": [[
        {"name": "hand", "type": "frame_position", "frame": "panda_hand", "kp": 1e5, "kd": 1e3,
         "target": [0.5, 0.3, 0.3]}]]})
    with pytest.raises(RunFailure) as failure, warnings.catch_warnings():
        warnings.simplefilter("ignore", EffortLimitWarning)
        run_closed_loop(ctrl, make_plant("pinocchio", PANDA, 1.0 / 20), 5.0, PANDA.q_rest, progress=None)
    import matplotlib.pyplot as plt

    from wbc.plots import run_figure

    note = f"ended early: {failure.value.reason.value} at t = {failure.value.t:.4g} s"
    fig = run_figure(failure.value.record, PANDA, note)
    try:
        assert fig.get_suptitle().endswith(note) and "diverged" in note
    finally:
        plt.close(fig)


# -- one effort-limit warning per run ------------------------------------------------------------------------------


def effort_controller(torque_limits: bool) -> wbc.Controller:
    """A far target: a few hundred of the first 500 ticks command joints past their URDF effort limits."""
    ctrl = wbc.Controller(PANDA, metric="M^-1", solver="daqp", torque_limits=torque_limits)
    hand = wbc.tasks.FramePosition("panda_hand", kp=400.0, kd=40.0)
    hand.set_target(wbc.trajectories.Constant(np.array([0.6, 0.3, 0.3])))
    ctrl.add_task(hand, level=0)
    ctrl.set_joint_space(wbc.tasks.RestPosture(PANDA.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl


def test_a_command_past_the_effort_limit_warns_once_per_run() -> None:
    ctrl = effort_controller(torque_limits=False)
    for _ in range(2):  # a second run of the same controller warns again, once
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            record = run_closed_loop(ctrl, make_plant("pinocchio", PANDA, 1e-3), 0.5, PANDA.q_rest, progress=None)
        past = np.any(np.abs(record.u) > PANDA.effort_limit, axis=1)
        assert np.count_nonzero(past) > 100  # many ticks past the limit ...
        effort = [w for w in caught if issubclass(w.category, EffortLimitWarning)]
        assert len(effort) == 1  # ... one warning
        first = int(np.argmax(past))
        assert f"t = {record.t[first]:.6g} s" in str(effort[0].message)
        assert "N m, past its URDF effort limit" in str(effort[0].message)


def test_no_effort_warning_with_torque_limits_on() -> None:
    ctrl = effort_controller(torque_limits=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        record = run_closed_loop(ctrl, make_plant("pinocchio", PANDA, 1e-3), 0.5, PANDA.q_rest, progress=None)
    assert np.all(np.abs(record.u) <= PANDA.effort_limit * (1 + 1e-9))
    assert not [w for w in caught if issubclass(w.category, EffortLimitWarning)]


def test_wbc_run_prints_the_effort_warning_once(tmp_path: Path) -> None:
    stack = tmp_path / "effort.yaml"
    stack.write_text("robot: panda\nlimits: {torque: false}\nstack:\n  - - {name: hand, type: frame_position, "
                     "frame: panda_hand, kp: 400, kd: 40, target: [0.6, 0.3, 0.3]}\n"
                     "joint_space: {type: rest_posture, kp: 10, kd: 6, compensate: true}\n")
    out = subprocess.run([sys.executable, "-m", "wbc.cli", "run", str(stack), "--duration", "0.5"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("past its URDF effort limit") == 1 and "EffortLimitWarning" not in out.stderr


# -- the plot ---------------------------------------------------------------------------------------------------


def figure_of(stack: str, duration: float) -> tuple[object, wbc.Robot, dict[str, object]]:
    ctrl = wbc.load_stack(stack)
    robot, plant = ctrl.robot, default_plant(ctrl.robot)
    record = run_closed_loop(ctrl, make_plant(plant, robot, 1.0 / ctrl.rate), duration, robot.standing_start(),
                             progress=None, meta={"stack": stack, "plant": plant})
    from wbc.plots import run_figure

    fig = run_figure(record, robot)
    fig.canvas.draw()
    panels = {ax.get_title(): ax for ax in fig.axes if ax.get_visible()}
    return fig, robot, panels


def legends_outside(fig: object, panels: dict[str, object]) -> None:
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    for title, ax in panels.items():
        legend = ax.get_legend()  # type: ignore[attr-defined]
        if legend is not None:
            box, frame = legend.get_window_extent(renderer), ax.get_window_extent(renderer)  # type: ignore[attr-defined]
            assert box.x0 >= frame.x1, f"the legend of {title!r} overlaps its data"


def test_the_plot_of_a_panda_eight() -> None:
    import matplotlib.pyplot as plt

    fig, _, panels = figure_of("panda_eight_I", 1.0)
    try:
        title = fig.get_suptitle()  # type: ignore[attr-defined]
        for words in ("panda_eight_I", "on pinocchio", "metric I", "cascade gauss", "solver daqp"):
            assert words in title, (words, title)
        errors = panels["task errors [m] (log scale)"]
        assert errors.get_yscale() == "log" and errors.get_ylabel() == "|error| [m]"
        path = next(ax for name, ax in panels.items() if name.startswith("path of hand in the y-z plane"))
        assert path.get_xlabel() in ("y [m]", "y [mm]") and path.get_ylabel() in ("z [m]", "z [mm]")
        torques = panels[next(name for name in panels if name.startswith("torques: "))]
        assert torques.get_ylabel() == "u [N m]" and len(torques.get_lines()) >= 7
        legends_outside(fig, panels)
    finally:
        plt.close(fig)  # type: ignore[arg-type]


def test_the_plot_of_a_talos_balance_has_forces_cop_and_limbs() -> None:
    import matplotlib.pyplot as plt

    fig, robot, panels = figure_of("talos_balance", 0.3)
    try:
        assert "on mujoco" in fig.get_suptitle() and "cascade lexicographic" in fig.get_suptitle()  # type: ignore[attr-defined]
        assert {"task errors [m] (log scale)", "task errors [rad] (log scale)"} <= set(panels), list(panels)
        forces = panels["contact normal forces [N]"]
        labels = [line.get_label() for line in forces.get_lines()]
        assert {"left_foot", "right_foot", "sum"} <= set(labels)
        total = next(line for line in forces.get_lines() if line.get_label() == "sum").get_ydata()
        assert abs(float(np.mean(total)) - robot.weight) < 0.05 * robot.weight  # the feet carry the robot
        assert panels["centres of pressure, each in its sole's frame [mm]"].get_ylabel() == "CoP [mm]"
        assert "path of com_height, sway from above (x-y)" in panels
        for limb in ("left leg", "right leg", "left arm", "right arm", "torso"):
            assert any(name.startswith(f"torques: {limb} [N m]") for name in panels), limb
        legends_outside(fig, panels)
    finally:
        plt.close(fig)  # type: ignore[arg-type]


# -- README and CLI ------------------------------------------------------------------------------------------------


def names_row(kind: str) -> str:
    row = next((line for line in README.splitlines() if line.startswith(f"| {kind} ")), None)
    assert row is not None, f"the README has no names row for {kind}"
    return row


@pytest.mark.parametrize(("kind", "registry"), [("tasks", TASKS), ("trajectories", TRAJECTORIES),
                                                ("contacts", CONTACTS), ("joint space", JOINT_SPACES)])
def test_readme_and_cli_name_the_same_types_and_classes(kind: str, registry: object) -> None:
    """Each type of a registry is in the README's row as ``type`` ``Class``; each pair in the row is registered;
    ``wbc tasks`` names the same pairs."""
    row = names_row(kind)
    listed = dict(re.findall(r"`([a-z_0-9]+)` `([A-Z][A-Za-z0-9]+)`", row))
    registered = {name: cls.__name__ for name, cls in registry.items()}  # type: ignore[attr-defined]
    assert listed == registered
    tasks = subprocess.run([sys.executable, "-m", "wbc.cli", "tasks"], capture_output=True, text=True, timeout=120)
    for name, cls in registered.items():
        assert re.search(rf"^  {name} +{cls}: ", tasks.stdout, re.M), (name, cls)


def test_readme_names_the_solvers_the_code_has() -> None:
    row = names_row("solvers")
    for name in SOLVER_NAMES:
        assert f'"{name.replace("<backend>", "")}' in row, name
    assert '"daqp"` (default)' in row and '"proxsuite-raw"` is deprecated' in row
    assert wbc.Controller(PANDA).solver == "daqp"
    yaml_comment = next(line for line in README.splitlines() if line.startswith("solver: daqp"))
    assert yaml_comment.split("#")[1].split() == ["oracle", "|", "daqp", "|", "proxsuite", "|", "osqp", "|",
                                                  "qpsolvers:<backend>"]


def test_readme_points_only_inside_the_repository() -> None:
    """Every link and every named file of the repository exists; no issue notes, no outside addresses but the
    local replay server."""
    for target in re.findall(r"\]\(([^)]+)\)", README):
        assert (ROOT / target).exists(), target
    for path in re.findall(r"`((?:tests|examples|benchmarks|tasks|robots|sweeps|wbc|docs)/[\w./-]+)`", README):
        assert (ROOT / path).exists(), path
    assert re.findall(r"https?://[^\s)`]+", README) == ["http://127.0.0.1:8000/"]
    assert "issue" not in README.lower().replace("an issue", "")


def test_readme_wbc_commands_parse_and_name_shipped_stacks() -> None:
    """Every ``wbc ...`` line the README shows parses as the CLI does, and names a shipped stack or a file the
    README itself writes; ``--plant pinocchio`` is never shown on a floating-base stack."""
    parser = cli.build_parser()
    stacks = set(config.shipped_stacks())
    joined = README.replace("\\\n", " ")  # a command continued on the next line, as the shell reads it
    shown = [line.split("#")[0].strip() for line in joined.splitlines() if line.startswith("wbc ")]
    assert len(shown) >= 15
    for line in shown:
        for command in line.split(" ; "):
            words = shlex.split(command.replace("[", "").replace("]", "").replace("|mujoco", ""))[1:]
            if words[0] in ("sweep", "experiment", "view"):
                continue  # their own parsers: their files come from the sweep and run lines
            args = parser.parse_args(words)
            stack = getattr(args, "stack", None)
            if stack is not None:
                assert stack in stacks or stack == "my_stack.yaml", line
                if stack in stacks and wbc.load_stack(stack).robot.floating_base:
                    assert getattr(args, "plant", None) != "pinocchio", line


def test_readme_yaml_validates_as_wbc_validate_shows(tmp_path: Path) -> None:
    """``wbc validate my_stack.yaml``, the README's YAML saved: exit 0, with its limits and joint space."""
    path = tmp_path / "my_stack.yaml"
    path.write_text(readme_block("yaml", "## Stacks in YAML"))
    out = subprocess.run([sys.executable, "-m", "wbc.cli", "validate", str(path)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "solver daqp" in out.stdout and "torque limits on" in out.stdout and "joint limits on" in out.stdout
    assert "joint space: rest_posture" in out.stdout


def test_readme_yaml_names_every_top_level_key() -> None:
    """The README's stack file shows every top-level key the loader takes (the optional ones as comments)."""
    block = readme_block("yaml", "## Stacks in YAML")
    shown = re.findall(r"^(?:# )?([a-z_]+):", block, re.M)
    assert shown == list(config.TOP_KEYS)


def test_readme_use_block_runs_as_written_and_its_elbow_stops_at_the_limit() -> None:
    """The "Use" block, executed as is; then its closed loop, as the text below it says: the hand reaches its
    target within 3 s, every joint stays in its range, the elbow (target 0.3 rad, out of range) stops near
    -1.78 rad with panda_joint2 at its upper limit."""
    code = readme_block("python", "## Use")
    scope: dict[str, object] = {}
    exec(compile(code, "README.md (Use)", "exec"), scope)
    ctrl = scope["ctrl"]
    assert isinstance(ctrl, wbc.Controller)
    assert ctrl.solver == "daqp" and ctrl.joint_limits and ctrl.torque_limits
    u = scope["u"]
    assert isinstance(u, np.ndarray) and u.shape == (PANDA.nu,) and np.all(np.isfinite(u))
    ctrl.task("elbow").set_target([0.3])
    ctrl.enable("elbow")
    record = run_closed_loop(ctrl, make_plant("pinocchio", PANDA), 3.0, progress=None)
    lo, hi = PANDA.lower_position_limit, PANDA.upper_position_limit
    assert np.all(record.q >= lo - 1e-3) and np.all(record.q <= hi + 1e-3)
    assert float(record.errors["frame_position:panda_hand"][-1]) < 1e-3
    assert record.q[-1, 3] < -0.07 and abs(record.q[-1, 3] - (-1.78)) < 0.01
    assert abs(record.q[-1, 1] - hi[1]) < 5e-3
    assert "-1.78 rad" in code and f"{hi[1]:.2f}" in code


# -- what a tick's status means --------------------------------------------------------------------------------------


def test_solved_means_every_level_met_and_an_active_bound_alone_does_not_make_least_squares() -> None:
    """The README's definition, under lexicographic, tick by tick in a closed loop with both limits: ``solved``
    exactly where every level's residual in the command returned is within LEVEL_MET of ``1 + |e|``; ticks of
    both kinds occur, and some ``solved`` ticks have a torque or joint bound active (it changed no level)."""
    from wbc.tolerances import LEVEL_MET

    ctrl = wbc.Controller(PANDA, metric="M^-1", solver="daqp", cascade="lexicographic", torque_limits=True,
                          joint_limits=True)
    hand = wbc.tasks.FramePosition("panda_hand", kp=400.0, kd=40.0)
    hand.set_target(wbc.trajectories.Constant(np.array([0.4, 0.0, 0.5])))
    ctrl.add_task(hand, level=0)
    ctrl.add_task(wbc.tasks.Posture([-1.5], kp=20, kd=9, joints=["panda_joint4"]), level=1, name="elbow")
    ctrl.set_joint_space(wbc.tasks.RestPosture(PANDA.q_rest, kp=10.0, kd=6.0), compensate=True)
    seen: dict[tuple[str, bool], int] = {}

    def check(tick: wbc.sim.Tick) -> None:
        hierarchy, result = tick.problem.hierarchy, tick.result
        met = all(np.linalg.norm(level.E @ result.u - level.e) <= LEVEL_MET * (1 + np.linalg.norm(level.e))
                  for level in hierarchy.levels)
        assert (result.status is wbc.TickStatus.SOLVED) == met, (tick.k, result.status)
        assert hierarchy.inequality is not None
        C, lo, hi = hierarchy.inequality
        cx = C @ result.u
        active = bool(np.any((cx - lo <= 1e-9 * (1 + np.abs(lo))) | (hi - cx <= 1e-9 * (1 + np.abs(hi)))))
        key = (result.status.value, active)
        seen[key] = seen.get(key, 0) + 1

    run_closed_loop(ctrl, make_plant("pinocchio", PANDA), 0.25, progress=None, observers=[check])
    assert seen.get(("least_squares", True), 0) > 0 and seen.get(("solved", False), 0) > 0
    assert seen.get(("solved", True), 0) > 0, seen
