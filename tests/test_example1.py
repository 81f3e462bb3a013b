"""Example 1 of the paper: without u1 the prismatic pair drifts apart while x tracks; with u1 it stays bounded."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pinocchio as pin
import pytest

from wbc.sim import Record

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "example1_prismatic.py"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("example1_prismatic", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def example() -> ModuleType:
    return load_example()


@pytest.fixture(scope="module")
def run(example: ModuleType, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Record], Path, str]:
    out = tmp_path_factory.mktemp("example1") / "plots" / "example1.png"
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        records: dict[str, Record] = example.main(["--out", str(out)])
    return records, out, buffer.getvalue()


def test_the_model_is_the_papers(example: ModuleType) -> None:
    """M = diag(m1, 0) + m2 * ones((2, 2)) at any q, and F = C + G = 0; x = q1 + q2 is the tip position."""
    robot = example.prismatic_robot(2.0, 1.0)
    for q in ([0.0, 0.0], [0.3, -1.2]):
        terms = robot.terms(np.array(q), np.array([0.4, -0.7]))
        np.testing.assert_allclose(terms.M, np.diag([2.0, 0.0]) + np.ones((2, 2)), atol=1e-12)
        np.testing.assert_allclose(terms.h, 0.0, atol=1e-12)
        tip = terms.frame_placement(robot.frame_id("tip")).translation
        np.testing.assert_allclose(tip, [q[0] + q[1], 0.0, 0.0], atol=1e-12)
    assert np.allclose(pin.Motion(robot.model.gravity).linear, 0.0)


def test_without_u1_the_joints_drift_apart(run: tuple[dict[str, Record], Path, str]) -> None:
    records, _, _ = run
    rec = records["without u1 (no joint-space stabilisation)"]
    q1, q2 = rec.q[:, 0], rec.q[:, 1]
    per_second = q1[::1000]
    assert np.all(np.diff(per_second) > 0.05), per_second  # keeps growing, every second
    assert abs(q1[-1]) > 5 * abs(q1[0])
    assert abs(q1[-1] - q2[-1]) > 1.0  # opposite directions: q1 up, q2 down
    assert q2[-1] < q2[0] - 0.5
    assert rec.rms_error("x") < 1e-4  # ... while x tracks
    assert rec.max_error("x") < 2e-4


def test_with_u1_the_joints_stay_bounded(run: tuple[dict[str, Record], Path, str]) -> None:
    records, _, _ = run
    rec = records["with u1 = rest-posture PD (Prop. 3)"]
    q = rec.q
    assert np.max(np.abs(q)) < 0.3
    assert np.max(np.abs(q[len(q) // 2 :, 0])) < 0.01  # the null-space coordinate has settled at rest
    assert abs(q[-1, 0] - q[-1, 1]) < 0.25
    assert rec.rms_error("x") < 1e-4  # u1 does not disturb the task
    assert rec.max_error("x") < 2e-4


def test_the_plot_is_a_png_and_the_numbers_are_printed(run: tuple[dict[str, Record], Path, str]) -> None:
    _, out, stdout = run
    assert out.is_file()
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 10_000
    assert stdout.count("final |q1 - q2|") == 2
