"""The Table 1 experiment (Sect. 4): the runs, the report, the command line, the mink baseline."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wbc.cli import main as cli_main
from wbc.errors import ConfigurationError, RobotNotFound, ShapeError, UnknownChoiceError
from wbc.experiments import table1
from wbc.experiments.mink_baseline import SampledTrajectory, build_mink_model, differentiate
from wbc.experiments.table1 import METRICS, MINK, Table1Config, Table1Result, quick, run_table1

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick_result() -> Table1Result:
    """The default experiment, quick (1 s per run): imperfect and perfect model, with the mink row."""
    return run_table1(quick(Table1Config()), progress=False)


def test_perfect_model_every_law_tracks_to_near_zero(quick_result: Table1Result) -> None:
    """Perfect model (model_error 0, friction 0), 1 s of the 8 s and 4 s figure-eights: every metric's RMS
    error is below 1 mm, over the WHOLE run: no start-up transient is skipped, because each run starts
    with qd = J^+ xd_d(0). Measured: 4e-6 m (slow) and 2e-5 m (fast), the 1 kHz zero-order hold."""
    perfect = quick_result.sections[1]
    assert perfect.name == "perfect" and perfect.model_error == 0 and perfect.friction == 0
    for key, _ in METRICS:
        for period in (8.0, 4.0):
            run = perfect.runs[(key, period)]
            assert run.window_start == 0.0  # the whole run counts
            assert run.diverged is None
            assert run.rms < 1e-3, (key, period, run.rms)
            assert run.rms < 1e-4, (key, period, run.rms)  # far below: a real tracking law, not luck
    assert perfect.runs[(MINK, 4.0)].rms < 1e-4


def test_model_error_gives_a_finite_table_worse_than_the_perfect_one(quick_result: Table1Result) -> None:
    imperfect, perfect = quick_result.sections
    assert imperfect.name == "imperfect" and imperfect.model_error == 0.2 and imperfect.friction > 0
    assert imperfect.keys == ["M^-2", "M^-1", "I", MINK]
    for key in imperfect.keys:
        for period in (8.0, 4.0):
            run, ideal = imperfect.runs[(key, period)], perfect.runs[(key, period)]
            assert math.isfinite(run.rms) and run.rms > 0
            assert run.rms > 5 * ideal.rms  # the model error is felt
            assert run.rms < 0.05  # and still tracked (the path is 0.1 m wide)
            assert np.all(np.isfinite(run.tick_us)) and np.median(run.tick_us) > 0
    for a, b in imperfect.pairs():
        assert math.isfinite(imperfect.joint_distance(a, b, 4.0))
    assert imperfect.joint_distance("M^-2", "I", 4.0) > 1e-3  # Fig. 5: same path, other joint motion
    data = table1.to_json(quick_result)
    json.dumps(data, allow_nan=False)
    assert set(data["sections"]) == {"imperfect", "perfect"}
    md = table1.format_markdown(quick_result)
    for label in ("N = M^-2 (eq. 29)", "N = M^-1 (eq. 30)", "N = I (eq. 31)", "mink IK", "Perfect model",
                  "Imperfect model", "Joint-space RMS distance", "M^-2 vs M^-1"):
        assert label in md
    assert "nan" not in md.lower() and "diverged" not in md.lower()


def test_cli_quick_writes_the_table_and_the_figures(tmp_path: Path) -> None:
    out = tmp_path / "t1"
    proc = subprocess.run([sys.executable, "-m", "wbc.cli", "experiment", "table1", "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "wbc experiment table1" in proc.stderr and "18/18 runs" in proc.stderr  # progress on stderr
    assert "mink IK plan, 8 s per cycle: kinematic RMS" in proc.stderr  # and a line per run
    assert "| N = M^-2 (eq. 29) |" in proc.stdout
    assert (out / "table1.md").read_text().startswith("# Table 1")
    data = json.loads((out / "table1.json").read_text())
    assert data["robot"] == "talos_arm" and data["config"]["duration"] == 1.0
    for key in ("M^-2", "M^-1", "I", "mink"):
        assert data["sections"]["imperfect"]["rms_m"][key]["fast"] > 0
    for name in table1.FIGURES:
        png = out / name
        assert png.is_file(), name
        assert png.read_bytes()[:8] == PNG, name


def test_unknown_robot_exits_2(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "wbc.cli", "experiment", "table1", "--quick", "--robot",
                           "no_such_robot", "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "no_such_robot" in proc.stderr and "talos_arm" in proc.stderr  # names the valid robots
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "table1.md").exists()
    with pytest.raises(RobotNotFound):
        run_table1(quick(Table1Config(robot="no_such_robot")), progress=False)


@pytest.mark.parametrize("args", [["--periods", "0", "4"], ["--periods", "8", "-4"], ["--duration", "0"],
                                  ["--duration", "-1"], ["--cycles", "0"], ["--width", "0"], ["--model-error", "1"],
                                  ["--friction", "-0.1"], ["--kp", "nan"]])
def test_bad_numbers_exit_2(args: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli_main(["experiment", "table1", "--quiet", "--out", str(tmp_path), *args])
    assert code == 2
    assert "must be" in capsys.readouterr().err
    assert not (tmp_path / "table1.md").exists()


@pytest.mark.parametrize("change", [{"slow_period": 0.0}, {"fast_period": -4.0}, {"duration": 0.0},
                                    {"duration": -1.0}, {"duration": math.inf}, {"cycles": 0.0}])
def test_non_positive_period_or_duration_raises(change: dict[str, float]) -> None:
    with pytest.raises(ConfigurationError, match="must be a finite number"):
        run_table1(Table1Config(**change), progress=False)  # type: ignore[arg-type]


def test_unknown_plant_raises() -> None:
    with pytest.raises(UnknownChoiceError, match="'pinocchio', 'mujoco'"):
        Table1Config(plant="bullet").validated()


def test_rms_window_skips_the_first_cycle_only_with_two_cycles() -> None:
    config = Table1Config()
    assert config.run_duration(8.0) == 16.0 and config.window_start(8.0) == 8.0
    assert quick(config).window_start(4.0) == 0.0
    assert Table1Config(cycles=1.5).window_start(4.0) == 0.0


def test_mujoco_plant_is_the_same_imperfect_robot() -> None:
    """The MuJoCo plant of the experiment has the pinocchio plant's perturbed inertias and friction."""
    config = Table1Config()
    robot = table1.prepare_robot(config)
    assert np.all(robot.model.armature == 0.1)
    rng = np.random.default_rng(2)
    q, qd = robot.random_state(rng)
    u = rng.uniform(-2, 2, robot.nu)
    plants = [table1.make_experiment_plant(name, robot, 1e-3, 0.2, 0.5, 0) for name in ("pinocchio", "mujoco")]
    a_pin, a_mj = (p.acceleration(q, qd, u) for p in plants)
    np.testing.assert_allclose(a_mj, a_pin, rtol=1e-9, atol=1e-9)
    nominal = table1.make_experiment_plant("mujoco", robot, 1e-3, 0.0, 0.0, 0).acceleration(q, qd, u)
    assert np.max(np.abs(nominal - a_mj)) > 1e-3  # the error is there


def test_mink_site_is_the_end_effector_frame() -> None:
    import mujoco

    robot = table1.prepare_robot(Table1Config())
    frame = robot.info.end_effector
    assert frame is not None
    mm = build_mink_model(robot, frame, 1e-3)
    data = mujoco.MjData(mm.mj_model)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = robot.random_state(rng)
        data.qpos[:] = mm.to_qpos(q)
        mujoco.mj_kinematics(mm.mj_model, data)
        placement = robot.terms(q, qd).frame_placement(robot.frame_id(frame))
        np.testing.assert_allclose(data.site(mm.site).xpos, placement.translation, atol=1e-12)
        np.testing.assert_allclose(data.site(mm.site).xmat.reshape(3, 3), placement.rotation, atol=1e-12)
        np.testing.assert_array_equal(mm.to_q(data.qpos), q)


def test_sampled_trajectory_and_differences() -> None:
    dt = 0.01
    t = np.arange(50) * dt
    x = np.column_stack([1 + 2 * t - 3 * t**2, 0.5 * t**2])  # quadratic: the differences are exact
    v, a = differentiate(x, dt)
    np.testing.assert_allclose(v, np.column_stack([2 - 6 * t, t]), atol=1e-10)
    np.testing.assert_allclose(a, np.column_stack([np.full(50, -6.0), np.ones(50)]), atol=1e-6)
    traj = SampledTrajectory(0.0, dt, x, v, a)
    for k in (0, 7, 49):
        np.testing.assert_array_equal(traj.sample(k * dt).position, x[k])
    np.testing.assert_allclose(traj.sample(0.075).velocity, 0.5 * (v[7] + v[8]), atol=1e-14)
    np.testing.assert_array_equal(traj.sample(10.0).position, x[-1])  # held after the end
    with pytest.raises(ShapeError):
        SampledTrajectory(0.0, dt, x, v[:10], a)
    with pytest.raises(ConfigurationError):
        SampledTrajectory(0.0, 0.0, x, v, a)


def test_mujoco_plant_gives_the_same_table(quick_result: Table1Result) -> None:
    """The same experiment on MuJoCo (quick, imperfect model, no mink): within 2 % of pinocchio's RMS
    (the friction is MuJoCo's implicit joint damping there, pinocchio's explicit torque)."""
    result = run_table1(quick(Table1Config(plant="mujoco", mink=False, perfect=False)), progress=False)
    section = result.main
    assert section.name == "imperfect"
    for key, _ in METRICS:
        for period in (8.0, 4.0):
            rms, ref = section.runs[(key, period)].rms, quick_result.main.runs[(key, period)].rms
            assert abs(rms - ref) < 0.02 * ref, (key, period, rms, ref)
