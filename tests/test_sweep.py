"""Sweeps (wbc.sweep, ``wbc sweep``): the file, the runs, both engines, resume after a kill, failing runs, report.

Every sweep here is tiny: at most 12 runs of at most 0.5 s simulated on the panda.

Tables are compared with :func:`wbc.sweep.table.differences`, which leaves out the timing columns (tick
and wall times: this machine's speed, which differs between any two runs) and takes numbers as equal to
1e-9 relative. The tolerance is not the engines': with the proxsuite solver, two runs of one spec in two
fresh processes can differ in the last bit (on panda_eight_M-1, u differs by 2e-21 N m at tick 1 in 2 of
6 processes whose inputs to that solve are bitwise equal, and by 2e-13 N m later), whatever the engine
and the number of BLAS threads; with the oracle or osqp, 6 of 6 processes agree to the bit. So a figure
such as an RMS error can differ in its last digit, and a run that diverges, whose state blows up,
differs in its figures altogether: it is compared on how and when it ended. The oracle's rows are
compared to the bit.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from wbc import cli
from wbc.errors import ConfigurationError
from wbc.sim import Record
from wbc.sweep import expand, load_sweep, run_one, run_sweep, write_report
from wbc.sweep.engines import LocalEngine
from wbc.sweep.runs import TIMING_COLUMNS, Outcome, RunSpec
from wbc.sweep.table import ResultTable, differences, read_rows

DATA = Path(__file__).parent / "data"
SWEEPS, BAD = DATA / "sweeps", DATA / "bad_sweeps"
SHIPPED = Path(__file__).parents[1] / "sweeps"
MIXED, GRID = SWEEPS / "mixed.yaml", SWEEPS / "grid.yaml"


def same(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> list[str]:
    return differences(a, b, ignore=TIMING_COLUMNS)


@pytest.fixture(scope="module")
def mixed_local(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    """mixed.yaml (8 runs, 4 of which fail) on the local engine with 2 workers."""
    out = tmp_path_factory.mktemp("mixed") / "local"
    result = run_sweep(load_sweep(MIXED), out, engine="local", workers=2, progress=False)
    assert result.complete and result.ran == 8
    return read_rows(out)


@pytest.fixture(scope="module")
def grid_reference(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    """grid.yaml (12 runs), uninterrupted."""
    out = tmp_path_factory.mktemp("grid") / "reference"
    assert run_sweep(load_sweep(GRID), out, workers=2, progress=False).complete
    return read_rows(out)


# -- the file ------------------------------------------------------------------------------------------------------
def test_shipped_sweeps_expand_to_their_grids() -> None:
    table1 = load_sweep(SHIPPED / "table1_model_error.yaml")
    assert table1.size == 3 * 2 * 5 * 50
    assert table1.columns == ["metric", "stack.0.hand.target.period", "duration", "model_error", "seed"]
    assert [p[0] for p in table1.axes[2].points] == [0.0, 0.1, 0.2, 0.3, 0.4]
    assert [p[0] for p in table1.axes[3].points] == list(range(50))
    specs = expand(table1)
    assert len({s.run_id for s in specs}) == len(specs)
    fast = next(s for s in specs if s.params["duration"] == 8.0)
    assert fast.stack["stack"][0][0]["target"]["period"] == 4.0 and fast.duration == 8.0
    assert fast.plant == "pinocchio" and fast.plant_options["friction"] == 0.5 and fast.start_on_path == "hand"
    assert fast.armature == 0.1
    assert fast.stack["limits"] == {"torque": False, "joints": False}
    push = load_sweep(SHIPPED / "push_map.yaml")
    assert push.size == 2 * 8 * 10
    specs = expand(push)
    assert [p[0] for p in push.axes[1].points] == [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0]
    assert specs[0].plant == "mujoco" and specs[0].push is not None and specs[0].push.frame == "base_link"
    assert specs[0].foot_lift == specs[0].foot_slip == 0.005 and specs[0].fall_drop == 0.1
    assert specs[0].stack["cascade"] == "lexicographic" and specs[0].stack["stack"][1][0]["name"] == "sway"
    assert [s.run_id for s in expand(push)] == [s.run_id for s in specs]  # a run's id is a function of it


@pytest.mark.parametrize(("name", "line", "words"), [
    ("01_unknown_task.yaml", 4, "stack.0 has no item named 'foot'; its items are 'hand'"),
    ("02_unknown_parameter.yaml", 4, "unknown parameter 'mass'"),
    ("03_unknown_task_key.yaml", 3, "unknown key 'kpp'"),
    ("04_empty_axis.yaml", 4, "an axis must be a non-empty list of values or a range"),
    ("05_bad_range.yaml", 3, "a range must have to >= from"),
    ("06_range_without_step.yaml", 3, "exactly one of 'step'"),
    ("07_unknown_engine.yaml", 4, "unknown engine 'spark'; valid choices are 'local', 'ray'"),
    ("08_bad_value.yaml", 3, "stack.0.hand.kp = -5 does not build"),
    ("09_floating_on_pinocchio.yaml", 3, "a floating-base robot needs plant mujoco"),
    ("10_unknown_metric.yaml", 5, "unknown metric 'M-1'"),
])
def test_malformed_sweep_files_exit_2_naming_the_line(name: str, line: int, words: str, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["sweep", str(BAD / name), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"{name}: " in err and f"(line {line})" in err and words in err, err
    assert not (tmp_path / "out").exists()


def test_bad_command_lines_exit_2_without_a_traceback(tmp_path: Path) -> None:
    for args in (["sweep", str(GRID), "--engine", "spark"], ["sweep", str(GRID), "--workers", "0"],
                 ["sweep", str(tmp_path / "missing.yaml")], ["sweep", "report", str(tmp_path)]):
        out = subprocess.run([sys.executable, "-m", "wbc.cli", *args], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and "Traceback" not in out.stderr, (args, out.stderr)
    help_text = subprocess.run([sys.executable, "-m", "wbc.cli", "sweep", "--help"], capture_output=True, text=True,
                               timeout=120)
    assert help_text.returncode == 0 and "--resume" in help_text.stdout and "report DIR" in help_text.stdout


# -- runs ----------------------------------------------------------------------------------------------------------
def test_a_run_is_a_pure_function_of_its_spec() -> None:
    spec = expand(load_sweep(GRID))[7]
    first, second = run_one(spec).row, run_one(spec).row
    assert same([first], [second]) == []
    assert first["ok"] and first["ticks"] == 500 and first["status:solved"] == 500
    assert first["metric"] == "M^-1" and first["stack.0.hand.kp"] == 400 and first["model_error"] == 0.2


def test_failing_runs_are_rows_with_a_reason(mixed_local: list[dict[str, Any]]) -> None:
    assert [r["index"] for r in mixed_local] == list(range(8))
    by_kind: dict[str, list[dict[str, Any]]] = {}
    for row in mixed_local:
        by_kind.setdefault(row["failure"], []).append(row)
    assert sorted((k, len(v)) for k, v in by_kind.items()) == [("", 2), ("diverged", 4), ("error", 2)]
    for row in by_kind["error"]:  # the oracle cannot honour the torque limits: building the controller raises
        assert row["solver"] == "oracle" and row["limits.torque"] is True and not row["ok"]
        assert "cannot express torque limits" in row["reason"] and row["ticks"] == 0
    for row in by_kind["diverged"]:  # kp = 1e7 without torque limits is unstable at 1 kHz
        assert row["stack.0.hand.kp"] == 1e7 and row["diverged"] and not row["fell"]
        assert "diverged at tick" in row["reason"] and 0 < row["ticks"] < 300 and row["t_end"] < 0.3
    for row in by_kind[""]:  # the others are complete
        assert row["ok"] and row["reason"] == "" and row["ticks"] == 300 and row["status:solved"] == 300
        assert 0 < row["rms:hand"] < 0.01 and row["torque_peak"] > 0 and row["tick_median_us"] > 0
        assert row["t_end"] == 0.3


def test_the_table1_base_runs_what_the_experiment_runs() -> None:
    from wbc.experiments.table1 import Table1Config, quick, run_table1

    experiment = run_table1(quick(Table1Config(mink=False, perfect=False)), progress=False).main
    rows = [run_one(spec).row for spec in expand(load_sweep(SWEEPS / "table1.yaml"))]
    assert len(rows) == len(experiment.runs) == 6
    for row in rows:
        run = experiment.runs[(row["metric"], row["stack.0.hand.target.period"])]
        assert row["ok"] and row["ticks"] == run.t.size == 1000
        assert row["rms:hand"] == pytest.approx(run.rms_all, rel=1e-9)  # the whole run's RMS, as the sweep's


def test_a_push_that_slides_a_sole_stops_the_run() -> None:
    small, hard = (run_one(spec).row for spec in expand(load_sweep(SWEEPS / "push.yaml")))
    assert small["ok"] and small["ticks"] == 300 and small["push.impulse"] == 2.0
    assert hard["failure"] == "stopped" and not hard["fell"] and not hard["diverged"]
    assert "sole" in hard["reason"] and ("slid" in hard["reason"] or "lifted" in hard["reason"])
    assert 50 < hard["ticks"] < 300 and hard["t_end"] == hard["ticks"] * 1e-3


def test_full_logs_are_kept_when_the_file_asks(tmp_path: Path) -> None:
    result = run_sweep(load_sweep(SWEEPS / "logged.yaml"), tmp_path, workers=1, progress=False)
    assert result.complete and result.ok == 2
    for row in read_rows(tmp_path):
        assert row["log"] == f"logs/{row['index']:05d}_{row['run_id']}.csv"
        record = Record.load(tmp_path / row["log"])
        assert len(record) == row["ticks"] == 100 and "hand" in record.errors
    meta = json.loads((tmp_path / "sweep.json").read_text())
    assert meta["parameters"] == ["metric"] and meta["units"]["rms:hand"] == "m" and meta["log"] == "csv"
    assert (tmp_path / "sweep.yaml").read_text() == (SWEEPS / "logged.yaml").read_text()


def _crash_on_index_2(spec: RunSpec) -> Outcome:
    """A run function whose worker dies on the run of index 2 (tests the local engine's crash handling)."""
    if spec.index == 2:
        os._exit(3)
    return run_one(spec)


def test_a_worker_that_dies_costs_one_row_not_the_sweep() -> None:
    specs = expand(load_sweep(GRID))[:5]
    engine = LocalEngine(2, _crash_on_index_2)
    try:
        rows = sorted((o.row for o in engine.results(specs)), key=lambda r: int(r["index"]))
    finally:
        engine.close()
    assert [r["index"] for r in rows] == [0, 1, 2, 3, 4]
    assert [r["failure"] for r in rows] == ["", "", "crashed", "", ""]
    assert "the worker process died" in rows[2]["reason"] and all(r["ticks"] == 500 for r in rows if r["ok"])


# -- engines -------------------------------------------------------------------------------------------------------
def test_local_and_ray_give_the_same_table(mixed_local: list[dict[str, Any]], tmp_path: Path) -> None:
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install '.[ray]'): the ray engine is not tested")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        result = run_sweep(load_sweep(MIXED), tmp_path / "ray", engine="ray", progress=False)
    finally:
        ray.shutdown()
    assert result.complete and result.engine == "ray" and result.workers == 2
    rows = read_rows(tmp_path / "ray")
    assert same(rows, mixed_local) == []
    assert [r["failure"] for r in rows] == [r["failure"] for r in mixed_local]
    oracle = [r for r in rows if r["solver"] == "oracle"]  # no proxsuite: the same to the bit, diverged ones too
    assert len(oracle) == 4 and differences(oracle, mixed_local[4:], TIMING_COLUMNS, rtol=0.0, strict=True) == []


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "kill"])
def test_resume_after_a_kill_runs_only_the_missing_rows(how: signal.Signals, grid_reference: list[dict[str, Any]],
                                                        tmp_path: Path) -> None:
    out = tmp_path / "grid"
    command = [sys.executable, "-m", "wbc.cli", "sweep", str(GRID), "--out", str(out), "--quiet"]
    process = subprocess.Popen([*command, "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    deadline = time.monotonic() + 120
    while not (out / "results.parquet").exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    process.send_signal(how)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == (130 if how is signal.SIGINT else -signal.SIGKILL), stderr
    if how is signal.SIGINT:
        assert "interrupted; continue with:" in stderr and "--resume" in stderr
    killed = read_rows(out)
    assert 1 <= len(killed) < 12, "the sweep ended before it was killed: make its runs longer"
    assert same(killed, [r for r in grid_reference if r["run_id"] in {k["run_id"] for k in killed}]) == []

    refused = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    resumed = subprocess.run([*command, "--resume", "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"ran {12 - len(killed)} in" in resumed.stdout
    final = read_rows(out)
    assert same(final, grid_reference) == []
    before = {r["run_id"]: r["wall_s"] for r in killed}
    assert all(r["wall_s"] == before[r["run_id"]] for r in final if r["run_id"] in before)  # not run again


def test_resume_refuses_a_table_of_another_sweep(grid_reference: list[dict[str, Any]], tmp_path: Path) -> None:
    out = tmp_path / "other"
    ResultTable(out, [], grid_reference[:2]).write()
    with pytest.raises(ConfigurationError, match="not runs of"):
        run_sweep(load_sweep(MIXED), out, resume=True, progress=False)


# -- the report ----------------------------------------------------------------------------------------------------
def test_a_shipped_sweep_is_found_beside_its_own_results_folder(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """After a first ``wbc sweep push_map`` the folder ``./push_map`` (its ``--out``) is there: ``wbc sweep push_map
    --resume``, which the interrupted run prints, still reads the shipped sweep (it took the folder for the file)."""
    from wbc.sweep.file import sweep_path, sweeps_dir

    monkeypatch.chdir(tmp_path)
    (tmp_path / "push_map").mkdir()
    assert sweep_path("push_map") == sweeps_dir() / "push_map.yaml"
    assert load_sweep("push_map").description


def _write_sweep(folder: Path, parameters: list[str], tasks: list[str], rows: list[dict[str, Any]],
                 fell_at: float = 1.2) -> None:
    folder.mkdir(parents=True)
    meta = {"sweep": folder.name, "description": "made up", "base": "stack x", "stack_file": "x.yaml",
            "parameters": parameters, "axes": [{"name": p, "keys": [p], "size": 2} for p in parameters],
            "tasks": tasks, "units": {f"rms:{t}": "m" for t in tasks}, "runs": len(rows)}
    (folder / "sweep.json").write_text(json.dumps(meta))
    for i, row in enumerate(rows):
        row.update(index=i, run_id=f"r{i}", reason="" if row["ok"] else "it fell", wall_s=1.0, tick_median_us=100.0,
                   failure="" if row["ok"] else "fell", t_end=3.0 if row["ok"] else fell_at)
    ResultTable(folder, [], rows).write()


def test_report_draws_box_plots_and_survival_maps(tmp_path: Path) -> None:
    boxes = [{"metric": m, "model_error": e, "seed": s, "ok": not (m == "I" and e == 0.4 and s == 0),
              "rms:hand": 0.001 * (1 + e) * (2 if m == "I" else 1) + 1e-5 * s}
             for m in ("M^-1", "I") for e in (0.0, 0.4) for s in range(3)]
    _write_sweep(tmp_path / "boxes", ["metric", "model_error", "seed"], ["hand"], boxes)
    assert cli.main(["sweep", "report", str(tmp_path / "boxes")]) == 0
    text = (tmp_path / "boxes" / "report.md").read_text()
    assert "![rms:hand](box_hand.png)" in text and "| I | 0.4 | 2 / 3 |" in text and "## Failed runs" in text
    assert (tmp_path / "boxes" / "box_hand.png").read_bytes()[:4] == b"\x89PNG"

    pushes = [{"cascade": c, "push.direction": d, "push.impulse": j, "ok": j < (20 if c == "gauss" else 30) - d / 10}
              for c in ("gauss", "lexicographic") for d in (0.0, 90.0) for j in (5.0, 10.0, 15.0, 20.0, 25.0)]
    _write_sweep(tmp_path / "pushes", ["cascade", "push.direction", "push.impulse"], ["com"], pushes,
                 fell_at=1.2000000000000002)  # (a time as the ticks add it up: printed as a person reads it)
    text = write_report(tmp_path / "pushes").read_text()
    assert "![survival](survival.png)" in text and "### cascade = gauss" in text
    assert "| 0 | 15 | 20 | fell at t = 1.2 |" in text and "| 90 | 10 | 15 | fell at t = 1.2 |" in text
    assert "rms:com" not in text  # one run per combination: no box to draw
    assert (tmp_path / "pushes" / "survival.png").read_bytes()[:4] == b"\x89PNG"
