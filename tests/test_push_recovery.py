"""Push recovery on talos_stand (MuJoCo): a small push is survived, a huge one is not, the bisection finds
its threshold, the CLI rejects bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wbc.cli import EXIT_BAD_INPUT, main
from wbc.errors import ConfigurationError, UnknownChoiceError
from wbc.experiments import push_recovery as pr
from wbc.experiments.push_recovery import PushRun, largest_survived_push, push_direction, run_push


def test_small_push_is_survived_without_fallback() -> None:
    run = run_push(impulse=2.0, direction="x", settle=0.2, after=1.0)
    assert run.survived, run.reason
    assert run.reason == "" and math.isnan(run.t_fail)
    assert run.fallback_ticks == 0, run.status
    assert run.ticks == 1200 and run.t.shape == (1200,) and run.com_xy.shape == (1200, 2)
    # 2 N s on 90 kg is 22 mm/s: the CoM moves by millimetres, forwards, and comes back
    assert 1e-4 < run.peak_com < 0.01, run.peak_com
    assert run.peak_pelvis > run.peak_com  # the push acts on the pelvis: it moves more than the CoM
    assert run.foot_lift < pr.FOOT_LIFT and run.foot_slip < pr.FOOT_SLIP and run.pelvis_drop < pr.PELVIS_DROP
    k = int(np.argmax(np.linalg.norm(run.com_xy, axis=1)))
    assert run.com_xy[k, 0] > 0 and abs(run.com_xy[k, 1]) < 0.1 * run.com_xy[k, 0]
    assert np.linalg.norm(run.com_xy[-1]) < 0.5 * run.peak_com
    assert math.isfinite(run.solve_median_us) and run.solve_p99_us >= run.solve_median_us


def test_huge_push_is_not_survived_and_reported_cleanly() -> None:
    run = run_push(impulse=200.0, direction="y", settle=0.2, after=1.0)
    assert not run.survived
    assert run.reason and 0.2 < run.t_fail <= 1.2, (run.reason, run.t_fail)
    summary = run.summary()
    assert summary["survived"] is False and summary["impulse"] == 200.0
    for key in ("peak_com", "peak_pelvis", "foot_lift", "foot_slip", "pelvis_drop"):
        assert summary[key] is not None and math.isfinite(summary[key]), key
    assert np.all(np.isfinite(run.com_xy)) and np.all(np.isfinite(run.pelvis_xy))
    assert run.ticks == run.t.shape[0] < 1200  # stopped at the first violated criterion


class FakeRunner:
    """Survives below ``threshold`` [N s]; records the impulses asked for."""

    def __init__(self, threshold: float) -> None:
        self.threshold = threshold
        self.calls: list[float] = []

    def __call__(self, impulse: float) -> PushRun:
        self.calls.append(impulse)
        return PushRun(impulse, impulse <= self.threshold, reason="" if impulse <= self.threshold else "fake")


@pytest.mark.parametrize("threshold", [0.3, 13.7, 37.0, 100.0])
def test_bisection_finds_the_threshold_to_its_tolerance(threshold: float) -> None:
    fake = FakeRunner(threshold)
    search = largest_survived_push(runner=fake, tolerance=0.5, progress=False)
    assert search.smallest_failed is not None
    assert search.largest <= threshold < search.smallest_failed
    assert search.smallest_failed - search.largest <= 0.5
    assert [r.impulse for r in search.runs] == fake.calls
    assert len(set(fake.calls)) == len(fake.calls)  # no impulse is run twice
    assert search.run_at(search.largest) is not None or search.largest == 0.0


def test_bisection_without_a_failure_reports_none() -> None:
    search = largest_survived_push(runner=FakeRunner(1e9), max_impulse=64.0, progress=False)
    assert search.largest == 64.0 and search.smallest_failed is None
    assert [r.impulse for r in search.runs] == [4.0, 8.0, 16.0, 32.0, 64.0]


def test_bisection_prints_one_line_per_run(capsys: pytest.CaptureFixture[str]) -> None:
    search = largest_survived_push(runner=FakeRunner(10.0), tolerance=1.0)
    err = capsys.readouterr().err
    assert err.count("\n") == len(search.runs) and "failed (fake)" in err and "survived" in err


def test_table_and_plot(tmp_path: Path) -> None:
    search = largest_survived_push(runner=FakeRunner(10.0), tolerance=1.0, progress=False)
    table = pr.format_table([search])
    assert f"| x | {search.largest:g} | {search.smallest_failed:g} |" in table
    path = pr.plot_search(search, tmp_path / "push_x.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_directions() -> None:
    assert np.allclose(push_direction("y"), [0, 1, 0])
    assert np.allclose(push_direction(math.pi / 2), [0, 1, 0])
    assert np.allclose(push_direction((3.0, 4.0)), [0.6, 0.8, 0])
    with pytest.raises(UnknownChoiceError, match="'x', 'y'"):
        push_direction("z")
    for bad in ((0.0, 0.0, 0.0), (1.0, 0.0, 1.0), (1.0, 2.0, 3.0, 4.0), math.inf):
        with pytest.raises(ConfigurationError):
            push_direction(bad)
    with pytest.raises(ConfigurationError, match="impulse"):
        run_push(impulse=-1.0)
    with pytest.raises(ConfigurationError, match="hi must be > lo"):
        largest_survived_push(runner=FakeRunner(1.0), lo=5.0, hi=2.0)


def test_cli_rejects_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "push", "--direction", "z"])
    assert exc.value.code == EXIT_BAD_INPUT
    assert "invalid choice: 'z'" in capsys.readouterr().err
    assert main(["experiment", "push", "--duration", "-1", "--quiet"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "--duration must be a finite number > 0" in err and "Traceback" not in err
