"""The wbc command end to end, through subprocess: run, validate, compare, robots, tasks, bench."""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from wbc import cli
from wbc.arguments import positive, whole

BAD = Path(__file__).parent / "data" / "bad_stacks"


def wbc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wbc.cli", *args], capture_output=True, text=True, timeout=300)


def test_help_everywhere() -> None:
    for command in ([], ["run"], ["validate"], ["compare"], ["bench"], ["robots"], ["tasks"]):
        out = wbc(*command, "--help")
        assert out.returncode == 0 and "usage: wbc" in out.stdout


def test_robots_and_tasks() -> None:
    robots = wbc("robots", "--json")
    assert robots.returncode == 0
    names = {r["name"]: r for r in json.loads(robots.stdout)["robots"]}
    assert names["panda"]["nv"] == 7 and names["talos"]["base"] == "floating"
    tasks = wbc("tasks")
    assert tasks.returncode == 0
    for words in ("frame_position", "kp (gain, 1 or 3 numbers, 1/s^2, required)", "figure_eight", "contact_6d",
                  "lx (number > 0, m, required)", "rest_posture", "top-level keys", "rate (number > 0, Hz, default"):
        assert words in tasks.stdout, words


def test_validate_good_and_bad() -> None:
    good = wbc("validate", "panda_three_levels")
    assert good.returncode == 0 and "3 level(s)" in good.stdout
    bad = wbc("validate", str(BAD / "04_missing_frame.yaml"))
    assert bad.returncode == 2
    assert "frame 'panda_palm' not found" in bad.stderr and "Traceback" not in bad.stderr
    usage = wbc("run", "panda_eight_M-1", "--duration", "-1")
    assert usage.returncode == 2 and "must be > 0" in usage.stderr


def test_run_writes_plot_log_and_summary(tmp_path: Path) -> None:
    plot, log = tmp_path / "run.png", tmp_path / "run.csv"
    out = wbc("run", "panda_eight_M-2", "--duration", "0.5", "--plot", str(plot), "--log", str(log), "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["ticks"] == 500 and summary["status"] == {"solved": 500}
    assert summary["rms_error"]["hand"] < 0.01
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = log.read_text().splitlines()[0]
    assert header.startswith("t,") and "err:hand" in header


def test_run_on_mujoco() -> None:
    out = wbc("run", "talos_arm_eight_M-1", "--plant", "mujoco", "--duration", "0.5")
    assert out.returncode == 0, out.stderr
    assert "hand" in out.stdout and "status: solved=500" in out.stdout


def test_compare_prints_the_largest_gap() -> None:
    """panda_eight_M-1 never touches a limit: the QP is the closed form at every tick. panda_eight_I drives the
    wrist into its velocity limit within 10 ms, which the closed form does not know of: those ticks are counted
    apart, with their (large) gap, and the QP is the closed form at every other tick."""
    out = wbc("compare", "panda_eight_M-1", "--duration", "0.3", "--json")
    assert out.returncode == 0, out.stderr
    free = json.loads(out.stdout)
    assert free["max_relative_gap"] < 1e-8
    assert free["ticks_compared"] == 300 and free["ticks_with_active_limits"] == 0
    assert free["max_relative_gap_at_limits"] is None
    out = wbc("compare", "panda_eight_I", "--duration", "0.3", "--json")
    assert out.returncode == 0, out.stderr
    bound = json.loads(out.stdout)
    assert bound["ticks_with_active_limits"] > 0
    assert bound["ticks_compared"] + bound["ticks_with_active_limits"] == bound["ticks"] == 300
    assert bound["max_relative_gap_at_limits"] > 1e-3
    assert bound["max_relative_gap"] < 1e-8
    text = wbc("compare", "panda_eight_I", "--duration", "0.3")
    assert f"{bound['ticks_with_active_limits']} tick(s) left out" in text.stdout


def test_bench_prints_tick_times() -> None:
    out = wbc("bench", "panda_joint_trajectory", "--ticks", "200")
    assert out.returncode == 0 and "median" in out.stdout and "p99" in out.stdout


@pytest.mark.parametrize("name", ["10_unknown_robot", "02_unknown_task_type", "01_yaml_syntax"])
def test_bad_input_exit_code_through_subprocess(name: str) -> None:
    out = wbc("run", str(BAD / f"{name}.yaml"))
    assert out.returncode == 2 and "Traceback" not in out.stderr and out.stderr.count("\n") == 1


def test_a_reader_that_leaves_ends_the_command_without_a_traceback() -> None:
    """``wbc robots | head -1``: the pipe closes after one line; the command ends with 141 (as the shell's SIGPIPE)
    and prints nothing on stderr."""
    proc = subprocess.Popen([sys.executable, "-m", "wbc.cli", "robots"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, bufsize=0)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before a line is read: the first write breaks the pipe
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 141 and err == ""


def test_a_diverging_run_exits_1_and_keeps_its_log(tmp_path: Path) -> None:
    """20 Hz and stiff gains: the closed loop blows up within a second."""
    stack = tmp_path / "diverge.yaml"
    stack.write_text("robot: panda\nrate: 20\nsolver: oracle\nstack:\n  - - {name: hand, type: frame_position, "
                     "frame: panda_hand, kp: 100000, kd: 1000, target: [0.5, 0.3, 0.3]}\n")
    log = tmp_path / "diverge.csv"
    out = wbc("run", str(stack), "--duration", "5", "--log", str(log))
    assert out.returncode == 1 and "diverged" in out.stderr and "Traceback" not in out.stderr
    assert len(log.read_text().splitlines()) >= 2  # header and the ticks before the blow-up


@pytest.mark.parametrize(("parse", "text", "message"), [
    (positive("Hz"), "abc", "must be a number of Hz, got 'abc'"),
    (positive("Hz"), "0", "must be > 0 Hz, got 0"),
    (positive(), "-1e-3", "must be > 0, got -1e-3"),
    (positive(), "nan", "must be > 0, got nan"),
    (positive("microseconds"), "inf", "must be a finite number of microseconds > 0, got inf"),
    (whole(), "2.5", "must be a whole number, got '2.5'"),
    (whole(), "0", "must be >= 1, got 0"),
    (whole(1, 99, "a SCHED_FIFO priority"), "100", "must be 1-99 (a SCHED_FIFO priority), got 100"),
])
def test_every_command_line_number_is_checked_with_what_would_be_valid(parse, text: str, message: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError) as exc:
        parse(text)
    assert str(exc.value) == message
    assert positive("s")("1e-3") == 1e-3 and whole(1, 99)("99") == 99


def test_bench_ab_runs_a_commit_beside_this_checkout(tmp_path: Path) -> None:
    """``benchmarks/bench_ab.py REV`` imports commit REV's package beside this one (its own modules only, or it
    says so) and runs both closed loops in alternate chunks: both solve every tick, and the ratio is a number."""
    figures = tmp_path / "ab.json"
    done = subprocess.run([sys.executable, "benchmarks/bench_ab.py", "HEAD", "--work", "panda", "--ticks", "600",
                           "--chunk", "200", "--json", str(figures)], capture_output=True, text=True, timeout=600,
                          cwd=Path(__file__).resolve().parent.parent, env={**os.environ, "WBC_NUMBA": "0"})
    assert done.returncode == 0, done.stdout + done.stderr
    (run,) = json.loads(figures.read_text())["runs"]
    assert run["statuses"] == "solved 600; solved 600"
    assert 0.0 < run["this"]["median_us"] < math.inf and 0.0 < run["other"]["median_us"] < math.inf


def test_same_floats_finds_a_difference_of_one_bit_and_none_between_equal_packages() -> None:
    """``benchmarks/same_floats.py``'s comparison: this package against itself (two fresh controllers on the same
    states) differs on no tick; against a package whose torques are one ulp off on one joint, on every tick,
    from the first, with that ulp's size."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    import same_floats

    import wbc as package

    spec = same_floats.CHECKS["panda"]()
    same = same_floats.check(package, spec, 20, "panda")
    assert same["differing"] == 0 and same["first"] == -1 and same["largest_u"] == 0.0

    class OneUlpOff:
        """A controller of this package whose every ``u[0]`` is moved to the next float up."""

        def __init__(self, ctrl: Any) -> None:
            self.ctrl = ctrl

        def build(self, *args: Any) -> Any:
            return self.ctrl.build(*args)

        def solve_problem(self, problem: Any) -> Any:
            result = self.ctrl.solve_problem(problem)
            u = result.u.copy()
            u[0] = np.nextafter(u[0], np.inf)
            return result._replace(u=u)

    off = SimpleNamespace(load_stack=lambda spec: OneUlpOff(package.load_stack(spec)))
    found = same_floats.check(off, spec, 20, "panda")
    assert found["differing"] == 20 and found["first"] == 0
    assert 0.0 < found["largest_u"] < 1e-15


def test_same_floats_runs_a_commit_beside_this_checkout(tmp_path: Path) -> None:
    """``benchmarks/same_floats.py HEAD`` imports the commit beside this checkout and finds the same floats on
    every tick (exit status 0, the count in its result file)."""
    figures = tmp_path / "same.json"
    done = subprocess.run([sys.executable, "benchmarks/same_floats.py", "HEAD", "--work", "panda", "--ticks", "50",
                           "--json", str(figures)], capture_output=True, text=True, timeout=600,
                          cwd=Path(__file__).resolve().parent.parent, env={**os.environ, "WBC_NUMBA": "0"})
    assert done.returncode == 0, done.stdout + done.stderr
    assert "the same floats on every tick" in done.stdout
    works = json.loads(figures.read_text())["works"]
    assert works["panda"]["differing"] == 0 and works["panda"]["statuses"] == {"solved": 50}


def test_bench_split_times_the_pieces_of_a_tick_and_puts_them_back() -> None:
    """``benchmarks/bench_split.py``'s timers: every piece of a Talos tick it names is called (the halves once a
    tick, the pinocchio pass once), the inclusive times are ordered as the calls nest, and the functions and
    methods are this package's own again afterwards."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    import bench_split

    before = [bench_split._owner(path).__dict__[name] if isinstance(bench_split._owner(path), type)
              else getattr(bench_split._owner(path), name) for path, name, _ in bench_split.PIECES]
    pieces = {piece: (us, calls) for piece, us, calls in bench_split.split(bench_split.WORKS["talos"], 30, "talos")}
    after = [bench_split._owner(path).__dict__[name] if isinstance(bench_split._owner(path), type)
             else getattr(bench_split._owner(path), name) for path, name, _ in bench_split.PIECES]
    assert all(a is b for a, b in zip(before, after, strict=True))
    for piece in ("build", "solve", "pinocchio pass (Robot.terms)", "floating hierarchy", "cascade"):
        assert pieces[piece][1] == 1.0, piece
    assert pieces["build"][0] > pieces["floating hierarchy"][0] > pieces["  assembly"][0] > 0.0
    assert pieces["solve"][0] > pieces["cascade"][0] > pieces["  hard rows reduced"][0] > 0.0


def test_bench_vs_tsid_alternates_the_order_of_each_works_sides() -> None:
    """``benchmarks/bench_vs_tsid.py`` runs each work's sides A B in even rounds and B A in odd ones (TSID first,
    then last), every side once a round, the works in their order."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    import bench_vs_tsid

    order = bench_vs_tsid.sides("/a/tsid/python", Path("/anchors"))
    even, odd = bench_vs_tsid.turn(order, 0), bench_vs_tsid.turn(order, 1)
    assert even == order and sorted(s.label for s in odd) == sorted(s.label for s in order)
    for work in ("panda", "talos"):
        mine = [s.label for s in order if s.work == work]
        assert mine[0] == f"TSID {work}"
        assert [s.label for s in odd if s.work == work] == mine[::-1]
    assert [s.work for s in odd] == sorted((s.work for s in order), key=["panda", "talos"].index)
    assert bench_vs_tsid.turn(order, 2) == order


def test_the_talos_work_bounds_what_tsids_bounds_and_its_variant_adds_the_joint_limits() -> None:
    """``vs_tsid/wbc_talos.py``'s work bounds the torques only, as TSID's anchor does (``TaskActuationBounds``, no
    joint bound); ``--joint-limits`` (``bench_vs_tsid.py``'s extra side, ``bench_ab.py``'s ``talos-limits``) adds
    wbc's joint limits and changes nothing else."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks" / "vs_tsid"))
    import wbc_talos

    from wbc import load_stack

    plain, limited = wbc_talos.stack("gauss"), wbc_talos.stack("gauss", joint_limits=True)
    assert plain["limits"] == {"torque": True, "joints": False}
    assert {**plain, "limits": {"torque": True, "joints": True}} == limited
    assert load_stack(plain)._joint_limits is None
    assert load_stack(limited)._joint_limits is not None


def test_a_floating_base_on_pinocchio_is_refused_in_one_plain_sentence(capsys: pytest.CaptureFixture[str]) -> None:
    """``wbc run talos_stand --plant pinocchio`` exits 2 naming the plant, why, and the valid one (the message once
    repeated its whole reason as the name of a choice)."""
    assert cli.main(["run", "talos_stand", "--plant", "pinocchio"]) == 2
    err = capsys.readouterr().err
    assert "'pinocchio' cannot carry the floating-base robot talos" in err
    assert "valid plants for it are: 'mujoco'" in err
    assert "free-fall)s" not in err


def test_a_torque_peak_at_its_limit_by_round_off_is_not_called_past_it(capsys: pytest.CaptureFixture[str]) -> None:
    """With torque limits on, ``talos_arm_eight_M-2``'s peak sits at a joint's effort limit (7e-14 N m above it,
    round-off): the run's summary does not call it past the limit."""
    assert cli.main(["run", "talos_arm_eight_M-2", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    assert "torque peak |u|" in out and "past its effort limit" not in out
