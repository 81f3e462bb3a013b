"""The 3D replay (wbc.replay): what the page embeds, bad logs, ``wbc view``'s server, the CLI, and the page itself
in headless Chromium (Debian's /usr/bin/chromium driven by playwright, the network off)."""

from __future__ import annotations

import io
import shutil
import tempfile
import threading
import urllib.error
import urllib.request
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

import wbc
from wbc.cli import main as cli
from wbc.errors import ConfigurationError, RecordError
from wbc.replay import load_replay, replay_html, robot_scene, write_replay
from wbc.replay.serve import log_robot, make_server
from wbc.sim import Record, make_plant, run_closed_loop

TALOS_LIMIT_BYTES = 20_000_000


def closed_loop(stack: str, duration: float) -> tuple[Record, wbc.Robot]:
    """A shipped stack run on its default plant from the robot's standing start."""
    ctrl = wbc.load_stack(stack)
    plant = make_plant("mujoco" if ctrl.robot.floating_base else "pinocchio", ctrl.robot, dt=1.0 / ctrl.rate)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        record = run_closed_loop(ctrl, plant, duration, ctrl.robot.standing_start(), meta={"stack": stack})
    return record, ctrl.robot


@pytest.fixture(scope="module")
def arm() -> tuple[Record, wbc.Robot]:
    """The panda's hand on a quarter of its figure eight (2 s of 8 s): it ends away from where it started."""
    return closed_loop("panda_eight_M-1", 2.0)


@pytest.fixture(scope="module")
def arm_ghost() -> Record:
    return closed_loop("panda_eight_I", 2.0)[0]


@pytest.fixture(scope="module")
def humanoid() -> tuple[Record, wbc.Robot]:
    """Talos balancing for 10 s on MuJoCo (CoM sway, two sole contacts)."""
    return closed_loop("talos_balance", 10.0)


# -- what the page embeds -----------------------------------------------------------------------------------------
def test_embedded_trajectory_equals_the_log_at_the_sampled_frames(arm: tuple[Record, wbc.Robot], tmp_path: Path):
    record, robot = arm
    page = load_replay(write_replay(record, robot, tmp_path / "arm.html", fps=50))
    run = page["runs"][0]
    rows = run["rows"].astype(int)
    assert rows[0] == 0 and rows[-1] == len(record) - 1
    assert np.all(np.diff(rows[:-1]) == 20) and 0 < rows[-1] - rows[-2] <= 20  # 50 per second of a 1 kHz log
    np.testing.assert_array_equal(run["q"], record.q[rows].astype(np.float32))
    np.testing.assert_array_equal(run["t"], record.t[rows])
    np.testing.assert_array_equal(run["errors"]["hand"], record.errors["hand"][rows].astype(np.float32))
    values, targets = record.traces["hand"]
    np.testing.assert_array_equal(run["points"]["hand"]["values"], values[rows].astype(np.float32))
    np.testing.assert_array_equal(run["points"]["hand"]["targets"], targets[rows].astype(np.float32))
    assert page["t0"] == record.t[0] and page["t1"] == record.t[-1]
    assert run["duration"] == pytest.approx(record.t[-1] - record.t[0], abs=1e-12)


def test_each_mesh_is_embedded_once():
    robot = wbc.load_robot("panda")
    scene = robot_scene(robot)
    keys = [m.key for m in scene.meshes]
    assert len(keys) == len(set(keys))
    fingers = [s for s in scene.shapes if "finger" in s.name]
    assert len(fingers) == 2 and fingers[0].mesh == fingers[1].mesh >= 0  # one finger.dae for both fingers
    assert len(scene.shapes) == 11 and all(s.mesh >= 0 for s in scene.shapes)


def test_a_robot_without_urdf_is_drawn_as_inertia_boxes(tmp_path: Path):
    model = pin.buildSampleModelManipulator()
    robot = wbc.Robot.from_pinocchio(model, q_rest=np.zeros(model.nq))
    scene = robot_scene(robot)
    assert scene.meshes == [] and len(scene.shapes) == model.njoints - 1 and all(min(s.box) > 0 for s in scene.shapes)
    record = Record(t=np.arange(3) * 0.01, q=np.zeros((3, robot.nq)), qd=np.zeros((3, robot.nv)),
                    u=np.zeros((3, robot.nu)), status=np.array(["solved"] * 3))
    page = load_replay(write_replay(record, robot, tmp_path / "boxes.html", fps=100))
    assert page["runs"][0]["q"].shape == (3, robot.nq) and page["source"].startswith("inertia boxes")


def test_ghost_runs_are_embedded_with_their_labels(arm: tuple[Record, wbc.Robot], arm_ghost: Record, tmp_path: Path):
    record, robot = arm
    page = load_replay(write_replay(record, robot, tmp_path / "two.html", label="M^-1", ghosts={"I": arm_ghost}))
    assert [r["label"] for r in page["runs"]] == ["M^-1", "I"]
    np.testing.assert_array_equal(page["runs"][1]["q"], arm_ghost.q[page["runs"][1]["rows"].astype(int)]
                                  .astype(np.float32))
    with pytest.raises(ConfigurationError, match="distinct labels"):
        replay_html([("a", record), ("a", arm_ghost)], robot)


def test_a_10_s_talos_run_is_at_most_20_mb(humanoid: tuple[Record, wbc.Robot], tmp_path: Path):
    record, robot = humanoid
    assert record.t[-1] == pytest.approx(9.999)
    path = write_replay(record, robot, tmp_path / "talos.html")
    size = path.stat().st_size
    print(f"10 s talos_balance replay: {size / 1e6:.2f} MB")
    assert size <= TALOS_LIMIT_BYTES
    run = load_replay(path)["runs"][0]
    assert set(run["forces"]) == {"left_foot", "right_foot"} and set(run["points"]) == {"com_height", "sway"}
    assert all(run["points"][name]["kind"] == "com" for name in run["points"])


# -- bad logs: a clear error and no file --------------------------------------------------------------------------
def test_a_log_of_another_robot_is_refused(arm: tuple[Record, wbc.Robot], tmp_path: Path):
    record, _ = arm
    out = tmp_path / "wrong.html"
    with pytest.raises(RecordError, match="log of robot 'panda', not of 'talos_arm'"):
        write_replay(record, wbc.load_robot("talos_arm"), out)
    csv = record.head(5)
    csv.save(tmp_path / "panda.csv")
    no_meta = Record.load(tmp_path / "panda.csv")  # a CSV keeps no meta: the coordinate names tell
    with pytest.raises(RecordError, match="log of another robot"):
        write_replay(no_meta, wbc.load_robot("talos_arm"), out)
    assert not out.exists() and not list(tmp_path.glob("*.html*"))


def test_an_empty_log_is_refused(arm: tuple[Record, wbc.Robot], tmp_path: Path):
    record, robot = arm
    out = tmp_path / "empty.html"
    with pytest.raises(RecordError, match=r"empty \(0 ticks\)"):
        write_replay(record.head(0), robot, out)
    assert not out.exists()


def test_a_log_with_nan_rows_is_refused(arm: tuple[Record, wbc.Robot], tmp_path: Path):
    record, robot = arm
    bad = record.head(100)
    bad.q[40:43, 2] = np.nan
    bad.save(tmp_path / "nan.csv")
    out = tmp_path / "nan.html"
    for log in (bad, Record.load(tmp_path / "nan.csv")):
        with pytest.raises(RecordError, match=r"3 row\(s\) of 100 whose t or q is NaN or inf \(rows 40, 41, 42\)"):
            write_replay(log, robot, out)
    assert not out.exists()
    assert cli(["view", str(tmp_path / "nan.csv"), "--port", "0"]) == 2


def test_a_csv_log_finds_its_robot_and_its_point_traces(arm: tuple[Record, wbc.Robot], tmp_path: Path):
    record, robot = arm
    record.head(200).save(tmp_path / "arm.csv")
    log = Record.load(tmp_path / "arm.csv")
    assert log.meta == {} and log_robot(log).name == "panda"
    run = load_replay(write_replay(log, robot, tmp_path / "arm.html"))["runs"][0]
    assert run["points"]["hand"]["kind"] == "frame"  # recognised as the origin of a frame without meta


# -- wbc view's server and the command line -----------------------------------------------------------------------
def test_the_server_serves_the_page_on_loopback(arm: tuple[Record, wbc.Robot]):
    record, robot = arm
    page = replay_html([("arm", record)], robot)
    server = make_server(page, port=0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        host, port = server.server_address[:2]
        assert host == "127.0.0.1"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as response:
            assert response.read().decode("utf-8") == page
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/other", timeout=10)
    finally:
        server.shutdown()
        server.server_close()


def test_wbc_run_writes_a_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    out = tmp_path / "run.html"
    assert cli(["run", "panda_eight_M-1", "--duration", "0.2", "--html", str(out)]) == 0
    assert "replay: " in capsys.readouterr().out
    page = load_replay(out)
    assert page["robot"] == "panda" and page["runs"][0]["label"] == "panda_eight_M-1"
    assert cli(["run", "panda_eight_M-1", "--duration", "0.1", "--html", str(tmp_path / "run.txt")]) == 2


def test_wbc_view_refuses_a_log_of_another_robot(arm: tuple[Record, wbc.Robot], tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]):
    record, _ = arm
    record.head(10).save(tmp_path / "panda.npz")
    assert cli(["view", str(tmp_path / "panda.npz"), "--robot", "talos_arm", "--port", "0"]) == 2
    assert "log of robot 'panda', not of 'talos_arm'" in capsys.readouterr().err
    assert cli(["view", str(tmp_path / "missing.npz")]) == 2


def test_table1_writes_the_metrics_as_ghosts(tmp_path: Path):
    from wbc.experiments.table1 import main as table1

    assert table1(["--quick", "--no-perfect", "--no-mink", "--quiet", "--html", "--out", str(tmp_path)]) == 0
    for period in (8, 4):
        page = load_replay(tmp_path / f"replay_{period}s.html")
        assert len(page["runs"]) == 3 and page["robot"] == "talos_arm"
        assert all(len(r["points"]) == 1 for r in page["runs"])  # the hand's path and target


# -- the page in a real browser ----------------------------------------------------------------------------------
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic", "--disable-default-apps"]


def chromium_path() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install chromium); the browser tests need it")
    return path


class Browser:
    """One page of a fresh Chromium profile, offline: every request that is not for the file itself is refused and
    remembered; console errors and page errors are collected."""

    def __init__(self, playwright: Any, executable: str) -> None:
        self.profile = tempfile.mkdtemp(prefix="wbc-chromium-")
        self.context = playwright.chromium.launch_persistent_context(
            self.profile, executable_path=executable, headless=True, args=CHROMIUM_ARGS, offline=True,
            viewport={"width": 1000, "height": 700})
        self.requests: list[str] = []
        self.errors: list[str] = []
        self.context.route("**/*", self._route)
        self.page = self.context.new_page()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: None if r.url.startswith(("file:", "data:", "blob:")) else
                     self.requests.append(r.url))

    def _route(self, route: Any) -> None:
        if route.request.url.startswith(("file:", "data:", "blob:")):
            route.continue_()
        else:
            self.requests.append(route.request.url)
            route.abort()

    def open(self, path: Path) -> None:
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_function("document.body.dataset.ready", timeout=120_000)
        assert self.page.evaluate("document.body.dataset.ready") == "1", self.errors
        self.page.evaluate("['wbc-panel', 'wbc-controls'].forEach(id => "
                           "document.getElementById(id).style.display = 'none')")

    def shot(self, t: float) -> np.ndarray:
        """The page at time ``t`` [s] (an RGB array, the panel and controls hidden)."""
        from PIL import Image

        self.page.evaluate(f"wbcReplay.seek({float(t)!r})")
        return np.asarray(Image.open(io.BytesIO(self.page.screenshot())).convert("RGB"), dtype=np.int16)

    def close(self) -> None:
        self.context.close()
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    executable = chromium_path()
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright drives Chromium: pip install playwright")
    with sync_api.sync_playwright() as playwright:
        session = Browser(playwright, executable)
        yield session
        session.close()


def window(image: np.ndarray, xy: list[float], half: int = 25) -> np.ndarray:
    x, y = (round(v) for v in xy)
    return image[max(0, y - half): y + half, max(0, x - half): x + half]


def check_slider(browser: Browser, record: Record) -> None:
    low, high = browser.page.evaluate("['min', 'max'].map(k => document.getElementById('wbc-time')[k])")
    assert float(low) == record.t[0] and float(high) == record.t[-1]
    assert float(high) - float(low) == pytest.approx(record.t[-1] - record.t[0], abs=1e-12)  # the run's duration


def check_not_blank(browser: Browser, image: np.ndarray) -> None:
    """The robot is drawn: hiding it changes a good part of the picture."""
    browser.page.evaluate("wbcReplay.replay.viewer.scene_tree.find(['runs']).object.visible = false")
    bare = browser.shot(browser.page.evaluate("wbcReplay.state().time"))
    browser.page.evaluate("wbcReplay.replay.viewer.scene_tree.find(['runs']).object.visible = true")
    changed = np.abs(image - bare).max(axis=2) > 24
    assert changed.mean() > 0.01, f"only {changed.mean():.2%} of the picture is the robot"
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 200  # shaded meshes, not a flat fill


def test_browser_arm_replay(browser: Browser, arm: tuple[Record, wbc.Robot], arm_ghost: Record, tmp_path: Path):
    record, robot = arm
    path = write_replay(record, robot, tmp_path / "arm.html", label="M^-1", ghosts={"I": arm_ghost})
    browser.open(path)
    check_slider(browser, record)
    start, end = browser.shot(record.t[0]), None
    hand_start = browser.page.evaluate("wbcReplay.project(wbcReplay.jointPositions(0)[7])")
    end = browser.shot(record.t[-1])
    hand_end = browser.page.evaluate("wbcReplay.project(wbcReplay.jointPositions(0)[7])")
    base = browser.page.evaluate("wbcReplay.project([0, 0, 0.05])")
    check_not_blank(browser, end)
    diff = np.abs(end - start).max(axis=2)
    assert window(diff, hand_end).mean() > 5 and window(diff, hand_start).mean() > 5, "the hand moved: it must show"
    assert window(diff, base, 15).mean() < 1, "the base did not move: its pixels must stay"
    # the browser's forward kinematics is pinocchio's, on the embedded float32 q
    joints = np.array(browser.page.evaluate("wbcReplay.jointPositions(0)"))
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, record.q[-1].astype(np.float32).astype(float))
    np.testing.assert_allclose(joints[1:], [m.translation for m in data.oMi[1:]], atol=2e-6)
    panel = browser.page.evaluate("document.getElementById('wbc-panel').textContent")
    assert "M^-1" in panel and "I (ghost)" in panel and "hand" in panel
    assert browser.errors == [] and browser.requests == []


def test_browser_humanoid_replay(browser: Browser, humanoid: tuple[Record, wbc.Robot], tmp_path: Path):
    record, robot = humanoid
    path = write_replay(record, robot, tmp_path / "talos.html")
    browser.open(path)
    check_slider(browser, record)
    start, end = browser.shot(record.t[0]), browser.shot(record.t[-1])
    check_not_blank(browser, end)
    check_not_blank(browser, start)
    # the sway: the CoM is 5 cm aside at a quarter of its 2 s period; the pelvis region must change there
    pelvis = browser.page.evaluate("wbcReplay.project(wbcReplay.jointPositions(0)[1])")
    k = 500  # a frame (every 20th row), t = 0.5 s
    quarter = browser.shot(float(record.t[k]))
    assert window(np.abs(quarter - start).max(axis=2), pelvis, 40).mean() > 3
    # forces: an arrow at each sole, of the logged force, the CoM marker at the logged CoM
    state = browser.page.evaluate("""wbcReplay.replay.runs[0].forces.map(c => ({visible: c.arrow.visible,
        length: c.arrow.line.scale.y + c.arrow.cone.scale.y}))""")
    assert len(state) == 2 and all(s["visible"] for s in state)
    com = browser.page.evaluate("wbcReplay.replay.runs[0].points.map(p => p.marker.position.toArray())")
    np.testing.assert_allclose(com[0], record.traces["com_height"][0][k], atol=1e-6)
    assert browser.errors == [] and browser.requests == []
