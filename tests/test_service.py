"""The control service end to end (``wbc serve`` in a process of its own, or a thread), over ipc://:
replies equal ``Controller.solve`` bit for bit, operations at tick boundaries, the session log and
``wbc replay``, the bad-input corpus, a killed client, the watchdog, the budget, freshness."""

from __future__ import annotations

import math
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from service_util import Arm, Raw, ServeProcess, header, serve, short_dir, thread_server

import wbc
from wbc.errors import RemoteError
from wbc.service.log import read_log, vector
from wbc.service.operations import Session
from wbc.service.server import Server

REFERENCE = Path(__file__).parent / "reference"
BAD = Path(__file__).parent / "data" / "bad_stacks"


def recorded_states(stack: str, n: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The first ``n`` states of the 2 s closed loop of ``tests/reference/<stack>.npz``."""
    with np.load(REFERENCE / f"{stack}.npz") as ref:
        return [(ref["q"][k], ref["qd"][k], float(ref["t"][k])) for k in range(n)]


def reference_solves(stack: str, states: list[tuple[np.ndarray, np.ndarray, float]],
                     operations: dict[int, tuple[str, dict[str, Any]]] | None = None,
                     wrenches: list[dict[str, np.ndarray] | None] | None = None) -> tuple[np.ndarray, list[str]]:
    """``Controller.solve(q, qd, t, f_ext)`` of a controller in this process on ``states`` in order (``f_ext`` the
    measured wrenches ``wrenches[k]``, none without; ``operations[k]`` applied before state ``k`` through the
    service's own ``Session.apply``, as the server applies them): ``u`` (n, nu) and the statuses. (The shipped
    stacks solve with DAQP: the same bits in every process.)"""
    session = Session.from_stack(stack)
    u, status = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, (q, qd, t) in enumerate(states):
            if k in (operations or {}):
                op, fields = (operations or {})[k]
                session.apply(op, dict(fields))
            result = session.ctrl.solve(q, qd, t, None if wrenches is None else wrenches[k])
            u.append(result.u)
            status.append(result.status.value)
    return np.array(u), status


# -- the same torques ------------------------------------------------------------------------------

OPERATIONS: dict[str, dict[int, tuple[str, dict[str, Any]]]] = {
    "panda_eight_M-1": {
        400: ("set_target", {"task": "hand", "target": {"type": "minimum_jerk", "start": "initial",
                                                        "goal": [0.35, 0.1, 0.6], "duration": 0.5, "t0": 0.4}}),
        700: ("set_gain", {"task": "hand", "kp": [300.0, 300.0, 200.0], "kd": 30.0}),
        900: ("disable", {"task": "hand"}),
        950: ("enable", {"task": "hand"}),
        1000: ("set_weight", {"task": "hand", "weight": 2.0}),
    },
    "talos_balance": {
        60: ("set_weight", {"task": "upright", "weight": 3.0}),
        100: ("set_target", {"task": "sway", "target": {"type": "sinusoid", "center": "initial",
                                                        "amplitude": [0.0, 0.03, 0.0], "frequency": 0.5}}),
        150: ("set_gain", {"task": "posture", "kp": 20.0}),
        200: ("remove_contact", {"contact": "left_foot", "t": 0.2, "duration": 0.05}),
    },
}


@pytest.mark.parametrize(("stack", "ticks"), [("panda_eight_M-1", 1200), ("talos_balance", 240)])
def test_replies_equal_controller_solve_bit_for_bit(stack: str, ticks: int) -> None:
    """Every command the service sends equals ``Controller.solve`` of an in-process controller on the
    same states, bit for bit, status included; each operation takes effect exactly from the
    ``effective_seq`` its ack names (the reference applies it just before that step)."""
    operations = OPERATIONS[stack]
    states = recorded_states(stack, ticks)
    commands, statuses = [], []
    with serve(stack, "--watchdog-ms", "5000") as server, wbc.Client(server.endpoint, timeout=10) as client:
        info = client.hello()
        assert info["robot"]["joints"] == list(wbc.load_robot(info["robot"]["name"]).joint_names)
        assert info["dt"] == 1e-3 and info["stack"]["solver"] == "daqp"
        client.reset()
        epoch = 0
        for k, (q, qd, t) in enumerate(states):
            if k in operations:
                op, fields = operations[k]
                ack = client.request(op, **fields)
                assert ack.effective_seq == k + 1 and ack.stack_epoch == epoch + 1  # applies from seq k + 1
                epoch += 1
            cmd = client.step(q, qd, t, seq=k + 1)
            assert cmd.seq == k + 1 and cmd.stack_epoch == epoch
            commands.append(cmd.u.copy())
            statuses.append(cmd.status)
        status = client.status()
        assert status["ticks"] == ticks and status["errors"] == 0 and status["state"] == "running"
    expected_u, expected_status = reference_solves(stack, states, operations)
    assert statuses == expected_status
    for k in range(ticks):
        np.testing.assert_array_equal(commands[k], expected_u[k], err_msg=f"step {k}")


# -- the log and wbc replay ------------------------------------------------------------------------

def replay_cli(log: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wbc.cli", "replay", str(log)], capture_output=True, text=True,
                          timeout=300)


def test_a_logged_session_replays_bit_for_bit_and_a_changed_log_does_not(tmp_path: Path) -> None:
    """A session with operations, refused steps, telemetry running between ticks, the watchdog and
    hold commands, a reset, and a load_stack: ``wbc replay`` reruns it and every command is equal bit
    for bit; the log holds exactly what the client received; one changed bit in it is reported."""
    log = tmp_path / "session.wbclog"
    folder = short_dir()
    received: list[tuple[int, bytes]] = []  # (seq, u) of every command the client got, in order
    robot = wbc.load_robot("panda")
    arm = Arm(robot)
    with serve("panda_eight_M-1", "--log", str(log), "--telemetry", f"ipc://{folder}/t.ipc", "--telemetry-hz", "100",
               "--watchdog-ms", "50") as server, wbc.Client(server.endpoint, timeout=10) as client:
        client.hello()
        seq = 0
        for k in range(600):
            if k == 200:
                client.set_target("hand", [0.35, 0.05, 0.55])
            if k == 300:
                with pytest.raises(RemoteError, match="bad_value"):
                    client.set_gain("hand", kp=-1.0)
                with pytest.raises(RemoteError, match="stale_seq"):
                    client.step(arm.q, arm.qd, k * 1e-3, seq=seq)
            if k == 400:
                time.sleep(0.12)  # the watchdog trips: hold commands until a reset
                for _ in range(3):
                    seq += 1
                    cmd = client.step(arm.q, arm.qd, k * 1e-3, seq=seq)
                    assert cmd.status == "idle"
                    received.append((seq, cmd.u.tobytes()))
                client.reset()
                seq = 0  # a reset starts seq over
            if k == 500:
                client.load_stack((wbc.config.tasks_dir() / "panda_eight_M-2.yaml").read_text())
            seq += 1
            # a wrench at the hand: no task of the eight reads it, but it enters the model force of the law (eq. 32)
            f_ext = {"panda_hand": np.full(6, 0.5)} if 100 <= k < 110 else None
            cmd = client.step(arm.q, arm.qd, k * 1e-3, f_ext, seq=seq)
            assert cmd.ok, cmd
            received.append((seq, cmd.u.tobytes()))
            arm.step(cmd.u)
    out = replay_cli(log)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "600 ticks, 3 hold commands, 3 operations replayed (1 refused steps" in out.stdout
    assert "every command equal bit for bit" in out.stdout
    _, records = read_log(log)
    steps = [r for r in records if r["k"] == "step" and r["action"] != "refused"]
    assert [(r["seq"], r["u"]) for r in steps] == received
    assert [(r["wrenches"], vector(r["f_ext"]).tolist()) for r in steps if r["f_ext"] is not None] == \
        [(["panda_hand"], [0.5] * 6)] * 10
    # one bit of one logged command changed: replay finds it
    data = log.read_bytes()
    _, records = read_log(log)
    target = next(r for r in records if r["k"] == "step" and r.get("seq") == 100 and r["action"] == "tick")
    u = vector(target["u"]).copy()
    u[3] = np.nextafter(u[3], np.inf)
    changed = tmp_path / "changed.wbclog"
    changed.write_bytes(data.replace(target["u"], u.tobytes(), 1))
    out = replay_cli(changed)
    assert out.returncode == 1
    assert "1 mismatch(es)" in out.stdout and "seq 100: u: max |du|" in out.stdout


def test_replay_refuses_a_file_that_is_not_a_log(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.wbclog"
    bogus.write_bytes(msgpack.packb({"hello": 1}))
    out = replay_cli(bogus)
    assert out.returncode == 2 and "not a wbc service log" in out.stderr and "Traceback" not in out.stderr
    out = replay_cli(tmp_path / "missing.wbclog")
    assert out.returncode == 2 and "no such log file" in out.stderr


def test_a_proxsuite_session_replays_bit_for_bit(tmp_path: Path) -> None:
    """With ``solver: proxsuite``, wbc serve and wbc replay load proxsuite's portable build (the welcome says
    so): the replay agrees bit for bit on states where its vector builds' answers scatter (tests/test_determinism)."""
    stack, log = tmp_path / "talos_proxsuite.yaml", tmp_path / "proxsuite.wbclog"
    stack.write_text((wbc.config.tasks_dir() / "talos_balance.yaml").read_text().replace("solver: daqp",
                                                                                           "solver: proxsuite"))
    rng = np.random.default_rng(0)
    with serve(str(stack), "--watchdog-ms", "10000", "--log", str(log)) as server, \
            wbc.Client(server.endpoint, timeout=10) as client:
        info = client.hello()
        assert info["stack"]["solver"] == "proxsuite" and info["server"]["proxsuite"] == "proxsuite.proxsuite_pywrap"
        for q, qd, t in recorded_states("talos_balance", 400):
            assert client.step(q, qd + rng.normal(size=qd.size) * 0.05, t).ok
    out = replay_cli(log)
    assert out.returncode == 0 and "400 ticks" in out.stdout and "every command equal bit for bit" in out.stdout, \
        out.stdout + out.stderr


# -- bad input -------------------------------------------------------------------------------------

def _corpus(q: np.ndarray, qd: np.ndarray, last_seq: int) -> list[tuple[str, list[Any], str]]:
    step = header("step", seq=last_seq + 1, t=0.5)
    nan_q, inf_qd = q.copy(), qd.copy()
    nan_q[2], inf_qd[0] = np.nan, np.inf
    panda = (wbc.config.tasks_dir() / "panda_eight_M-1.yaml").read_text()
    talos = (wbc.config.tasks_dir() / "talos_stand.yaml").read_text()
    return [
        ("garbage bytes", [b"\xc1\xff\x00 this is not msgpack"], "bad_message"),
        ("truncated msgpack", [step[:-5], q, qd], "bad_message"),
        ("trailing bytes after the map", [step + b"\x00", q, qd], "bad_message"),
        ("not a map", [msgpack.packb([1, 2, 3]), q, qd], "bad_message"),
        ("an empty frame", [b""], "bad_message"),
        ("no version", [msgpack.packb({"op": "step", "seq": last_seq + 1, "t": 0.5}), q, qd], "bad_version"),
        ("version 2", [msgpack.packb({"v": 2, "op": "step", "seq": last_seq + 1, "t": 0.5}), q, qd], "bad_version"),
        ("unknown operation", [header("fly", id=1)], "unknown_op"),
        ("op not a string", [header(["step"], id=1)], "unknown_op"),
        ("seq a string", [header("step", seq="7", t=0.5), q, qd], "bad_field"),
        ("seq negative", [header("step", seq=-1, t=0.5), q, qd], "bad_field"),
        ("seq a bool", [header("step", seq=True, t=0.5), q, qd], "bad_field"),
        ("seq too large", [header("step", seq=2**64 - 1, t=0.5), q, qd], "bad_field"),
        ("t a string", [header("step", seq=last_seq + 1, t="now"), q, qd], "bad_field"),
        ("t missing", [header("step", seq=last_seq + 1), q, qd], "bad_field"),
        ("t NaN", [header("step", seq=last_seq + 1, t=math.nan), q, qd], "bad_state"),
        ("an unknown field", [header("step", seq=last_seq + 1, t=0.5, speed=2), q, qd], "bad_field"),
        ("one array", [step, q], "bad_message"),
        ("four arrays", [step, q, qd, qd, qd], "bad_message"),
        ("q as int32", [step, q.astype(np.int32).tobytes(), qd], "bad_state"),
        ("q of 6 values", [step, q[:6], qd], "bad_state"),
        ("a huge q (8 MB)", [step, np.zeros(1_000_000), qd], "bad_state"),
        ("NaN in q", [step, nan_q, qd], "bad_state"),
        ("inf in qd", [step, q, inf_qd], "bad_state"),
        ("an f_ext frame without wrenches", [step, q, qd, np.zeros(6)], "bad_message"),
        ("a wrench at an unknown frame", [header("step", seq=last_seq + 1, t=0.5, wrenches=["elbow"]), q, qd,
                                          np.zeros(6)], "bad_state"),
        ("a replayed seq", [header("step", seq=last_seq, t=0.5), q, qd], "stale_seq"),
        ("an older seq", [header("step", seq=last_seq - 3, t=0.5), q, qd], "stale_seq"),
        ("a step with an id", [header("step", seq=last_seq + 1, t=0.5, id=4), q, qd], "bad_field"),
        ("an operation with arrays", [header("status", id=2), q], "bad_message"),
        ("a negative id", [header("status", id=-2)], "bad_field"),
        ("unknown task", [header("set_target", id=3, task="elbow", target=[0.1])], "unknown_task"),
        ("enable an unknown task", [header("enable", id=4, task="elbow")], "unknown_task"),
        ("a target of the wrong size", [header("set_target", id=5, task="hand", target=[0.1, 0.2])], "bad_value"),
        ("a NaN target", [header("set_target", id=6, task="hand", target=[0.1, math.nan, 0.2])], "bad_value"),
        ("a target of an unknown type", [header("set_target", id=7, task="hand", target={"type": "spiral"})],
         "bad_value"),
        ("a negative gain", [header("set_gain", id=8, task="hand", kp=-5.0)], "bad_value"),
        ("a gain of the wrong size", [header("set_gain", id=9, task="hand", kd=[1.0, 2.0])], "bad_value"),
        ("no gain", [header("set_gain", id=10, task="hand")], "bad_value"),
        ("a gain a string", [header("set_gain", id=11, task="hand", kp="high")], "bad_field"),
        ("a zero weight", [header("set_weight", id=12, task="hand", weight=0.0)], "bad_value"),
        ("an infinite weight", [header("set_weight", id=13, task="hand", weight=math.inf)], "bad_field"),
        ("a contact on a fixed base", [header("add_contact", id=14, contact={"type": "point", "frame": "panda_hand"})],
         "bad_value"),
        ("an unknown contact", [header("remove_contact", id=15, contact="left_foot")], "unknown_contact"),
        ("a stack that is not YAML", [header("load_stack", id=16, yaml="robot: panda\nstack: [[\n")], "bad_stack"),
        ("a stack with an unknown frame", [header("load_stack", id=17, yaml=(BAD / "04_missing_frame.yaml")
                                                  .read_text())], "bad_stack"),
        ("a stack with a negative gain", [header("load_stack", id=18, yaml=panda.replace("kp: 400", "kp: -400"))],
         "bad_stack"),
        ("a stack for another robot", [header("load_stack", id=19, yaml=talos)], "bad_stack"),
        ("a stack that is not text", [header("load_stack", id=20, yaml=123)], "bad_field"),
    ]


def test_the_bad_input_corpus_is_answered_and_changes_nothing() -> None:
    """Every message of the corpus gets exactly one reply, an error with its code; then the next good
    step's command equals that of a controller that never saw the corpus, bit for bit."""
    stack = "panda_eight_M-1"
    states = recorded_states(stack, 60)
    commands = []
    with serve(stack, "--watchdog-ms", "5000") as server:
        raw = Raw(server.endpoint)
        try:
            for k, (q, qd, t) in enumerate(states[:50]):
                raw.send(header("step", seq=k + 1, t=t), q, qd)
                reply, (u,) = raw.receive()
                assert reply["op"] == "cmd" and reply["seq"] == k + 1
                commands.append(u)
            q, qd, _ = states[50]
            corpus = _corpus(q, qd, last_seq=50)
            for name, frames, code in corpus:
                raw.send(*frames)
                reply, arrays = raw.receive()
                assert reply["op"] in ("error", "ack"), name
                assert reply.get("ok") is not True and not arrays, name
                assert reply["error"]["code"] == code, f"{name}: {reply['error']}"
                assert len(reply["error"]["message"]) > 10, name
                assert raw.nothing_pending(0.0), f"{name}: more than one reply"
            raw.send(header("status", id=99))
            status, _ = raw.receive()
            result = status["result"]
            assert result["ticks"] == 50 and result["errors"] == len(corpus) and result["stack_epoch"] == 0
            assert result["state"] == "running"
            for k in range(50, 60):
                q, qd, t = states[k]
                raw.send(header("step", seq=k + 1, t=t), q, qd)
                reply, (u,) = raw.receive()
                assert reply["op"] == "cmd" and reply["status"] == "solved" and reply["stack_epoch"] == 0
                commands.append(u)
        finally:
            raw.close()
    expected, _ = reference_solves(stack, states)  # a controller that never saw the corpus
    np.testing.assert_array_equal(np.array(commands), expected)


def test_error_messages_name_what_is_valid() -> None:
    with thread_server("panda_eight_M-1") as server:
        raw = Raw(server.endpoint)
        try:
            raw.send(header("fly", id=1))
            reply, _ = raw.receive()
            assert "unknown op 'fly'; valid ops are: step, hello, set_target" in reply["error"]["message"]
            raw.send(header("set_target", id=2, task="elbow", target=[0.1]))
            reply, _ = raw.receive()
            assert reply["error"]["message"] == "no task named 'elbow'; the stack has: hand"
            raw.send(header("step", seq=1, t=0.0), np.zeros(6), np.zeros(7))
            reply, _ = raw.receive()
            assert reply["error"]["message"] == "q must have 7 float64 values (56 bytes), got 6" and reply["seq"] == 1
            raw.send(header("set_gain", id=3, task="hand", kp=1.0, kpp=2.0))
            reply, _ = raw.receive()
            assert reply["error"]["message"] == ("unknown field 'kpp' for set_gain; valid fields are: v, op, id, task, "
                                                 "kp, kd")
            assert reply["id"] == 3
        finally:
            raw.close()


def test_a_state_the_robot_cannot_take_is_refused_and_changes_nothing() -> None:
    """A base quaternion of norm 2, and speeds whose dynamics overflow: both refused with bad_state before the
    tick changes anything (seq, driver, controller); the next good step is served."""
    folder = short_dir()
    server = Server(Session.from_stack("talos_balance"), f"ipc://{folder}/wbc.ipc")
    raw = Raw(server.endpoint)
    (q, qd, t), = recorded_states("talos_balance", 1)
    twisted = q.copy()
    twisted[3:7] *= 2.0
    try:
        replies = []
        for seq, state in ((5, (twisted, qd)), (6, (q, np.full(qd.size, 1e200))), (7, (q, qd))):
            raw.send(header("step", seq=seq, t=t), *state)
            server.serve_once()
            replies.append(raw.receive()[0])
        assert [r.get("error", {}).get("code") for r in replies[:2]] == ["bad_state", "bad_state"]
        assert "must have unit norm" in replies[0]["error"]["message"] and replies[0]["seq"] == 5
        assert "overflow" in replies[1]["error"]["message"] and replies[1]["error"]["kind"] == "StateOverflow"
        assert replies[2]["op"] == "cmd" and replies[2]["seq"] == 7
        status = server.status()
        assert status["ticks"] == 1 and status["refused"] == {"bad_state": 2} and status["last_seq"] == 7
    finally:
        raw.close()
        server.close()


# -- measured wrenches -----------------------------------------------------------------------------

FORCE_STACKS = {"panda_impedance_M-1": "panda_hand", "panda_wipe": "panda_pad"}
"""Force stacks and the frame each reads (``Controller.sensed_frames``)."""


def wrench_states(stack: str, n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, float,
                                                                   dict[str, np.ndarray] | None]]:
    """The first ``n`` recorded states of ``stack``, each with a measured wrench at the frame it reads (forces ~10 N,
    moments ~1 N m): every 7th also one at ``panda_link4``, given first (a frame no task reads: the wrench enters
    the model force, eq. 32), and every 11th with no wrench at all (the stack then sees zero)."""
    rng = np.random.default_rng(seed)
    frame = FORCE_STACKS[stack]
    out: list[tuple[np.ndarray, np.ndarray, float, dict[str, np.ndarray] | None]] = []
    for k, (q, qd, t) in enumerate(recorded_states(stack, n)):
        f_ext: dict[str, np.ndarray] | None = None
        if k % 11 != 5:
            f_ext = {} if k % 7 != 3 else {"panda_link4": np.concatenate([rng.normal(0, 5, 3), rng.normal(0, 0.5, 3)])}
            f_ext[frame] = np.concatenate([rng.normal(0, 10, 3), rng.normal(0, 1, 3)])
        out.append((q, qd, t, f_ext))
    return out


@pytest.mark.parametrize("stack", sorted(FORCE_STACKS))
def test_measured_wrenches_reach_the_controller_bit_for_bit(stack: str) -> None:
    """On a force stack, every command equals ``Controller.solve(q, qd, t, f_ext)`` on the same states and wrenches,
    bit for bit, status included; each command with a wrench differs (by more than 1 mN m) from the command of the
    same controller without it, which a server that drops the wrenches would send; a step without any is served
    as the controller's zero wrench, and counted in ``status.unsensed_ticks``."""
    frame = FORCE_STACKS[stack]
    states = wrench_states(stack, 300)
    commands, statuses = [], []
    with serve(stack, "--watchdog-ms", "5000") as server, wbc.Client(server.endpoint, timeout=10) as client:
        info = client.hello()
        assert info["stack"]["sensed_frames"] == [frame] and client.list_tasks()["sensed_frames"] == [frame]
        assert {frame, "panda_link4"} <= set(info["robot"]["frames"])
        client.reset()
        for k, (q, qd, t, f_ext) in enumerate(states):
            cmd = client.step(q, qd, t, f_ext, seq=k + 1)
            assert cmd.seq == k + 1
            commands.append(cmd.u.copy())
            statuses.append(cmd.status)
        status = client.status()
        assert status["ticks"] == len(states) and status["errors"] == 0
        assert status["sensed_frames"] == [frame] and status["last_wrenches"] == list(states[-1][3] or {})
        assert status["unsensed_ticks"] == sum(f_ext is None for *_, f_ext in states) == 27
    plain_states = [(q, qd, t) for q, qd, t, _ in states]
    expected, expected_status = reference_solves(stack, plain_states, wrenches=[f for *_, f in states])
    unmeasured, _ = reference_solves(stack, plain_states)  # what a server that ignores f_ext answers
    assert statuses == expected_status
    for k, (*_, f_ext) in enumerate(states):
        np.testing.assert_array_equal(commands[k], expected[k], err_msg=f"step {k}")
        if f_ext is None:
            np.testing.assert_array_equal(commands[k], unmeasured[k], err_msg=f"step {k}: no wrench is a zero wrench")
        else:
            assert np.max(np.abs(commands[k] - unmeasured[k])) > 1e-3, f"step {k}: the wrench made no difference"


def _wrench_corpus(q: np.ndarray, qd: np.ndarray, seq: int) -> list[tuple[str, list[Any], str, str]]:
    """Steps that would be served but for their wrenches (the seq is the next one): name, frames, code, message."""
    def step(**fields: Any) -> bytes:
        return header("step", seq=seq, t=0.5, **fields)

    hand = step(wrenches=["panda_hand"])
    w = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    nan_w, inf_w = w.copy(), w.copy()
    nan_w[1], inf_w[5] = np.nan, -np.inf
    return [
        ("wrenches a string", [step(wrenches="panda_hand"), q, qd, w], "bad_field",
         "'wrenches' must be a list of distinct frame names (strings), one per 6 values of the f_ext frame, got str"),
        ("wrenches a map", [step(wrenches={"panda_hand": 1}), q, qd, w], "bad_field", "got dict"),
        ("a name not a string", [step(wrenches=[7]), q, qd, w], "bad_field", "entry 0 is int 7"),
        ("a name as bytes", [step(wrenches=[b"panda_hand"]), q, qd, w], "bad_field", "entry 0 is bytes"),
        ("a frame named twice", [step(wrenches=["panda_hand", "panda_hand"]), q, qd, np.tile(w, 2)], "bad_field",
         "names the frame 'panda_hand' more than once"),
        ("an unknown frame", [step(wrenches=["panda_palm"]), q, qd, w], "bad_state",
         "wrenches: frame 'panda_palm' not found; this stack reads the wrench at 'panda_hand' (the welcome's "
         "stack.sensed_frames), and a step may give one at any frame of the robot (robot.frames): 'universe'"),
        ("wrenches without f_ext", [hand, q, qd], "bad_message",
         "a step with 'wrenches' carries 3 array frames (q, qd, f_ext), got 2"),
        ("f_ext without wrenches", [step(), q, qd, w], "bad_message",
         "a third, f_ext, needs the header field 'wrenches' naming its frames"),
        ("the draft's generalized force", [hand, q, qd, np.zeros(7)], "bad_state",
         "f_ext must have 6 float64 values per frame of 'wrenches' (1 frames: 6 values, 48 bytes), got 7"),
        ("f_ext of 5 values", [hand, q, qd, w[:5]], "bad_state", "got 5"),
        ("two names, one wrench", [step(wrenches=["panda_hand", "panda_link4"]), q, qd, w], "bad_state",
         "(2 frames: 12 values, 96 bytes), got 6"),
        ("no names, one wrench", [step(wrenches=[]), q, qd, w], "bad_state", "(0 frames: 0 values, 0 bytes), got 6"),
        ("f_ext as int32", [hand, q, qd, w.astype(np.int32).tobytes()], "bad_state", "got 3"),
        ("f_ext of 20 bytes", [hand, q, qd, b"\x00" * 20], "bad_state",
         "f_ext: a frame of 20 bytes is not float64 values"),
        ("NaN in f_ext", [hand, q, qd, nan_w], "bad_state", "f_ext must be finite; NaN or inf at 'panda_hand' f_y"),
        ("inf in f_ext", [hand, q, qd, inf_w], "bad_state", "NaN or inf at 'panda_hand' tau_z"),
        ("a huge f_ext (8 MB)", [hand, q, qd, np.zeros(1_000_000)], "bad_state", "got 1000000"),
        ("four arrays", [hand, q, qd, w, w], "bad_message", "got 4"),
    ]


def test_the_bad_wrench_corpus_is_answered_and_changes_nothing() -> None:
    """Every step of the corpus gets exactly one reply, an error with its code and a message naming what is wrong
    and what is valid; then the next good steps' commands equal those of a controller that never saw the corpus,
    bit for bit."""
    stack = "panda_impedance_M-1"
    states = wrench_states(stack, 30)
    commands = []
    with thread_server(stack, watchdog_ms=10_000.0) as server:
        raw = Raw(server.endpoint)
        try:
            def good(k: int) -> None:
                q, qd, t, f_ext = states[k]
                names = list(f_ext or {})
                frames = [q, qd] if f_ext is None else [q, qd, np.concatenate([f_ext[n] for n in names])]
                fields = {} if f_ext is None else {"wrenches": names}
                raw.send(header("step", seq=k + 1, t=t, **fields), *frames)
                reply, (u,) = raw.receive()
                assert reply["op"] == "cmd" and reply["seq"] == k + 1 and reply["status"] == "solved"
                commands.append(u)

            for k in range(20):
                good(k)
            q, qd, _, _ = states[20]
            corpus = _wrench_corpus(q, qd, seq=21)
            for name, frames, code, message in corpus:
                raw.send(*frames)
                reply, arrays = raw.receive()
                assert reply["op"] == "error" and reply["re"] == "step" and reply["seq"] == 21 and not arrays, name
                assert reply["error"]["code"] == code, f"{name}: {reply['error']}"
                assert message in reply["error"]["message"], f"{name}: {reply['error']['message']}"
                assert raw.nothing_pending(0.0), f"{name}: more than one reply"
            raw.send(header("status", id=99))
            result = raw.receive()[0]["result"]
            assert result["ticks"] == 20 and result["errors"] == len(corpus) and result["last_seq"] == 20
            assert sum(result["refused"].values()) == len(corpus) and result["unsensed_ticks"] == 2  # steps 5, 16
            for k in range(20, 30):
                good(k)
        finally:
            raw.close()
    expected, _ = reference_solves(stack, [s[:3] for s in states], wrenches=[s[3] for s in states])
    np.testing.assert_array_equal(np.array(commands), expected)


def test_a_logged_session_with_wrenches_replays_bit_for_bit(tmp_path: Path) -> None:
    """An impedance session with measured wrenches, a disable (the stack then reads none) and an enable: the log holds
    each step's wrench names and values as sent; ``wbc replay`` reruns it equal bit for bit; a logged wrench changed
    by 1 N changes that step's replayed command (the replay feeds the logged wrenches to the controller)."""
    stack, log = "panda_impedance_M-1", tmp_path / "impedance.wbclog"
    states = wrench_states(stack, 300, seed=1)
    sent = []
    with serve(stack, "--watchdog-ms", "5000", "--log", str(log)) as server, \
            wbc.Client(server.endpoint, timeout=10) as client:
        client.hello()
        for k, (q, qd, t, f_ext) in enumerate(states):
            if k == 100:
                client.set_weight("hand", 2.0)
            if k == 150:
                client.disable("hand")
                assert client.status()["sensed_frames"] == [] and client.list_tasks()["sensed_frames"] == []
            if k == 200:
                client.enable("hand")
                assert client.status()["sensed_frames"] == ["panda_hand"]
            assert client.step(q, qd, t, f_ext).ok
            sent.append(f_ext)
    out = replay_cli(log)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "300 ticks, 0 hold commands, 3 operations replayed" in out.stdout
    assert "every command equal bit for bit" in out.stdout
    _, records = read_log(log)
    steps = [r for r in records if r["k"] == "step"]
    assert len(steps) == 300
    for record, f_ext in zip(steps, sent, strict=True):
        if f_ext is None:
            assert record["wrenches"] is None and record["f_ext"] is None
        else:
            assert record["wrenches"] == list(f_ext)
            np.testing.assert_array_equal(vector(record["f_ext"]), np.concatenate(list(f_ext.values())))
    target = steps[61]
    assert target["seq"] == 62 and target["wrenches"] == ["panda_hand"]
    f_ext = vector(target["f_ext"]).copy()
    f_ext[2] += 1.0
    changed = tmp_path / "changed.wbclog"
    data = log.read_bytes()
    assert data.count(target["f_ext"]) == 1
    changed.write_bytes(data.replace(target["f_ext"], f_ext.tobytes()))
    out = replay_cli(changed)
    assert out.returncode == 1 and "seq 62: u: max |du|" in out.stdout, out.stdout + out.stderr


# -- clients that vanish, the watchdog -------------------------------------------------------------

STEPPER = """
import sys, numpy as np, wbc
client = wbc.Client(sys.argv[1], timeout=5)
info = client.hello()
q, qd = np.array(info["robot"]["q_rest"]), np.zeros(info["robot"]["nv"])
client.reset()
k = 0
while True:
    client.step(q, qd, k * 1e-3)
    k += 1
    if k == 60:
        print("stepping", flush=True)
"""


def test_a_client_killed_mid_stream_then_a_new_client_is_served() -> None:
    robot = wbc.load_robot("panda")
    reference = wbc.load_stack("panda_eight_M-1")
    with serve("panda_eight_M-1", "--watchdog-ms", "400") as server:
        stepper = subprocess.Popen([sys.executable, "-c", STEPPER, server.endpoint], stdout=subprocess.PIPE, text=True)
        assert stepper.stdout is not None and stepper.stdout.readline().strip() == "stepping"  # 60 steps done
        time.sleep(0.05)
        stepper.kill()
        stepper.wait()
        with wbc.Client(server.endpoint, timeout=5) as client:
            status = client.status()
            assert status["state"] == "running" and status["ticks"] > 50
            q, qd = robot.q_rest + 0.05, np.full(7, 0.1)
            with pytest.raises(RemoteError, match="not_driver: another client drives the robot"):
                client.step(q, qd, 0.0)
            deadline = time.perf_counter() + 3.0
            while client.status()["state"] != "idle":
                assert time.perf_counter() < deadline, "the watchdog did not trip"
                time.sleep(0.02)
            hold = client.step(q, qd, 0.0)
            assert hold.status == "idle" and "send reset" in hold.message
            np.testing.assert_array_equal(hold.u, reference.fallback_command(robot.terms(q, qd)))
            client.reset()
            arm = Arm(robot)
            for k in range(300):
                cmd = client.step(arm.q, arm.qd, k * 1e-3)
                assert cmd.ok and np.all(np.isfinite(cmd.u))
                arm.step(cmd.u)
            status = client.status()
            assert status["state"] == "running" and status["refused"] == {"not_driver": 1}
            assert client.dropped == 0 and client.timeouts == 0


def realtime_allowed() -> bool:
    """Whether this machine lets a process run under SCHED_FIFO (``wbc serve --realtime``)."""
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60).returncode == 0


def test_the_watchdog_trips_within_one_tick() -> None:
    """No step for --watchdog-ms 50: the server goes idle 50 ms +- 1 tick (1 ms) after the last step,
    as it measures them; a status just before says running, just after idle. The server runs under
    SCHED_FIFO where the machine allows it, as a deployment should (docs/protocol.md): without it, a
    loaded machine can leave it waiting for a CPU for a few ms (53.1-53.5 ms seen, 2 of ~45 trips at
    load average 2.5 on this 2-core VM)."""
    robot = wbc.load_robot("panda")
    realtime = ("--realtime", "10") if realtime_allowed() else ()
    with serve("panda_eight_M-1", "--watchdog-ms", "50", *realtime) as server, \
            wbc.Client(server.endpoint, timeout=5) as client:
        trips = []
        for _ in range(3):
            client.reset()
            arm = Arm(robot)
            start = time.perf_counter()
            for k in range(100):
                while time.perf_counter() < start + k * 1e-3:
                    time.sleep(1e-4)
                cmd = client.step(arm.q, arm.qd, k * 1e-3)
                arm.step(cmd.u)
            last = time.perf_counter()
            time.sleep(max(0.0, last + 0.040 - time.perf_counter()))
            before = client.status()
            assert before["state"] == "running" and before["last_step_age_ms"] < 50.0, before
            time.sleep(max(0.0, last + 0.060 - time.perf_counter()))
            after = client.status()
            assert after["state"] == "idle" and "watchdog" in after["last_error"], after
            trips.append(after["idle_after_ms"])
        print(f"watchdog 50 ms: tripped after {', '.join(f'{trip:.3f}' for trip in trips)} ms")
        assert all(49.0 <= trip <= 51.0 for trip in trips), trips


# -- the budget, freshness -------------------------------------------------------------------------

def test_a_tick_over_its_budget_is_answered_with_the_hold_command(tmp_path: Path) -> None:
    """--deadline-us 1: the controller runs out of its budget (Controller.deadline, the server's) on every
    tick; each is answered with status deadline and the hold command, counted as a miss, and the replay of
    the session agrees bit for bit."""
    robot = wbc.load_robot("panda")
    reference = wbc.load_stack("panda_eight_M-1")
    log = tmp_path / "late.wbclog"
    with serve("panda_eight_M-1", "--deadline-us", "1", "--log", str(log)) as server, \
            wbc.Client(server.endpoint, timeout=5) as client:
        assert client.hello()["server"]["deadline_us"] == 1.0
        for k, (q, qd, t) in enumerate(recorded_states("panda_eight_M-1", 100)):
            cmd = client.step(q, qd, t)
            assert cmd.status == "deadline" and cmd.message == "the time budget ran out", cmd.message
            np.testing.assert_array_equal(cmd.u, reference.fallback_command(robot.terms(q, qd)), err_msg=f"{k}")
        status = client.status()
        assert status["deadline_misses"] == 100 and status["fallbacks"] == 100 and status["ticks"] == 100
    out = replay_cli(log)
    assert out.returncode == 0 and "100 late ticks answered by the hold command" in out.stdout, out.stdout


def test_a_session_under_a_tight_budget_replays_bit_for_bit(tmp_path: Path) -> None:
    """--deadline-us near a Talos tick's time (its median is 1.1 ms here; a tick stops before a step that would
    pass the budget, wbc.budget): some ticks run out of it (part of their working sets kept), others not; the
    replay, answering the logged deadline ticks with the hold command, agrees bit for bit."""
    log = tmp_path / "tight.wbclog"
    with serve("talos_balance", "--deadline-us", "1800", "--watchdog-ms", "10000", "--log", str(log)) as server, \
            wbc.Client(server.endpoint, timeout=10) as client:
        statuses = [client.step(q, qd, t).status for q, qd, t in recorded_states("talos_balance", 300)]
    out = replay_cli(log)
    print(f"budget 1800 us: {statuses.count('deadline')} of 300 ticks ran out of it")
    assert out.returncode == 0 and "every command equal bit for bit" in out.stdout, out.stdout


def test_superseded_and_stale_steps_are_refused() -> None:
    """Steps that wait in the queue behind a newer step of the same client, or behind a slow
    operation, are refused; the server runs one turn at a time here (serve_once)."""
    folder = short_dir()
    server = Server(Session.from_stack("panda_eight_M-1"), f"ipc://{folder}/wbc.ipc")
    raw = Raw(server.endpoint)
    q, qd = wbc.load_robot("panda").q_rest, np.zeros(7)
    try:
        for seq in (1, 2, 3):
            raw.send(header("step", seq=seq, t=0.0), q, qd)
        time.sleep(0.2)  # all three wait in the socket
        server.serve_once()
        codes = [raw.receive()[0] for _ in range(3)]
        assert [c.get("error", {}).get("code") for c in codes[:2]] == ["superseded", "superseded"]
        assert codes[2]["op"] == "cmd" and codes[2]["seq"] == 3
        text = (wbc.config.tasks_dir() / "panda_eight_M-1.yaml").read_text()
        raw.send(header("load_stack", id=1, yaml=text))  # some ms: the step behind it waits past the budget
        raw.send(header("step", seq=4, t=0.001), q, qd)
        time.sleep(0.2)
        server.serve_once()
        ack, _ = raw.receive()
        assert ack["op"] == "ack" and ack["ok"] and ack["result"]["build_ms"] > 1.0
        stale, _ = raw.receive()
        assert stale["error"]["code"] == "stale" and stale["seq"] == 4
        raw.send(header("step", seq=5, t=0.002), q, qd)
        server.serve_once()
        fresh, _ = raw.receive()
        assert fresh["op"] == "cmd" and fresh["seq"] == 5 and fresh["stack_epoch"] == 1
    finally:
        raw.close()
        server.close()


def test_steps_that_arrive_during_a_slow_operation_are_refused_as_stale() -> None:
    text = (wbc.config.tasks_dir() / "talos_balance.yaml").read_text()
    q0 = wbc.load_robot("talos").q_rest
    with serve("talos_balance", "--watchdog-ms", "10000") as server:
        raw = Raw(server.endpoint)
        try:
            raw.send(header("load_stack", id=1, yaml=text))  # builds a Talos stack: tens of ms
            time.sleep(0.003)
            raw.send(header("step", seq=1, t=0.0), q0, np.zeros(38))
            ack, _ = raw.receive()
            assert ack["ok"] and ack["result"]["build_ms"] > 5.0
            reply, _ = raw.receive()
            # refused either way: it arrived while the server built the stack, or (the server not yet
            # scheduled when it came) it was taken off the socket with the load_stack and waited behind it
            message = reply["error"]["message"]
            assert reply["error"]["code"] == "stale" and ("busy past its budget" in message
                                                           or "behind other messages" in message), message
        finally:
            raw.close()


# -- operations, queries, telemetry ----------------------------------------------------------------

def test_operations_and_queries() -> None:
    with thread_server("talos_balance_M-1", watchdog_ms=10_000.0) as server, \
            wbc.Client(server.endpoint, timeout=10) as client:
        info = client.hello()
        assert info["protocol"] == 1 and info["robot"]["nv"] == 38 and info["robot"]["nu"] == 32
        assert len(info["limits"]["effort"]) == 32 and info["stack"]["cascade"] == "lexicographic"
        assert [c["name"] for c in info["stack"]["contacts"]] == ["left_foot", "right_foot"]
        assert "set_target" in info["ops"] and "stale_seq" in info["errors"]
        tasks = {t["name"]: t for t in client.list_tasks()["tasks"]}
        assert tasks["sway"]["type"] == "com" and tasks["sway"]["axes"] == "xy" and tasks["posture"]["rows"] == 32
        stack = client.get_stack()
        assert stack["stack"]["robot"] == "talos" and "contacts:" in stack["yaml"]
        assert client.set_weight("left_force", 1e-3).stack_epoch == 1
        assert client.get_stack()["stack"]["stack"][2][1]["weight"] == 1e-3
        client.set_target("upright", {"rpy": [0.0, 0.02, 0.0]})
        client.set_target("left_force", "static")
        client.set_gain("com_height", kd=[20.0])
        assert {t["name"]: t for t in client.list_tasks()["tasks"]}["com_height"]["kd"] == [20.0]
        client.remove_contact("left_foot", t=0.0, duration=0.1)
        with pytest.raises(RemoteError, match="unknown_contact"):
            client.remove_contact("hand")
        with pytest.raises(RemoteError, match=r"bad_field: remove_contact: a ramp \(duration > 0\) needs its start"):
            client.remove_contact("right_foot", duration=0.1)
        contact = {"type": "contact_6d", "frame": "left_sole_link", "lx": 0.08, "ly": 0.04, "mu": 0.7, "f_min": 5.0}
        with pytest.raises(RemoteError, match="a contact named 'left_foot' exists already"):
            client.add_contact({**contact, "name": "left_foot"})
        with pytest.raises(RemoteError, match="frame 'left_toe' not found"):
            client.add_contact({**contact, "frame": "left_toe", "name": "toe"})
        client.add_contact({**contact, "name": "left_again"}, t=0.0, duration=0.1)
        assert {c["name"] for c in client.list_tasks()["contacts"]} == {"left_foot", "right_foot", "left_again"}
        assert client.status()["stack_epoch"] == 6
        ack = client.load_stack((wbc.config.tasks_dir() / "talos_stand.yaml").read_text())
        assert ack.stack_epoch == 7 and ack.result["build_ms"] > 0
        assert next(t["name"] for t in client.list_tasks()["tasks"]) == "com"
        assert client.ping() > 0
        status = client.status()
        assert status["state"] == "ready" and status["errors"] == 4 and status["ticks"] == 0


def test_telemetry_at_its_rate_with_task_errors_and_contacts() -> None:
    folder = short_dir()
    with serve("talos_balance", "--telemetry", f"ipc://{folder}/t.ipc", "--telemetry-hz", "50") as server, \
            wbc.Client(server.endpoint, timeout=10) as client:
        assert server.telemetry is not None
        subscriber = wbc.service.TelemetrySubscriber(server.telemetry)
        try:
            client.reset()
            states = recorded_states("talos_balance", 400)
            for k, (q, qd, t) in enumerate(states[:50]):
                client.step(q, qd, t, seq=k + 1)
            while subscriber.receive(0.01) is not None:  # what was sent before now
                pass
            messages, start = [], time.perf_counter()
            k = 50
            while time.perf_counter() - start < 1.0:
                q, qd, t = states[k % 400]
                client.step(q, qd, t, seq=k + 1)
                k += 1
                while (message := subscriber.receive(0.0005)) is not None:
                    messages.append(message)
        finally:
            subscriber.close()
        assert 40 <= len(messages) <= 52, len(messages)
        last = messages[-1]
        assert last["state"] == "running" and last["ticks"] > 50 and last["errors"] == 0
        assert set(last["task_errors"]) == {"com_height", "upright", "sway", "posture"}
        assert last["task_errors"]["com_height"] < 0.05
        assert [c["name"] for c in last["active_contacts"]] == ["left_foot", "right_foot"]
        assert last["solve_us"]["p50"] > 0 and last["solve_us"]["max"] >= last["solve_us"]["p99"]


# -- binding ---------------------------------------------------------------------------------------

def wbc_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wbc.cli", *args], capture_output=True, text=True, timeout=120)


def test_realtime_priority_is_checked() -> None:
    out = wbc_cli("serve", "panda_eight_M-1", "--realtime", "0")
    assert out.returncode == 2 and "must be 1-99 (a SCHED_FIFO priority), got 0" in out.stderr


def test_a_non_loopback_bind_is_refused_without_allow_remote() -> None:
    out = wbc_cli("serve", "panda_eight_M-1", "--bind", "tcp://0.0.0.0:5598")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "--bind 'tcp://0.0.0.0:5598' is not a loopback address" in out.stderr
    assert "--allow-remote with CURVE keys" in out.stderr
    out = wbc_cli("serve", "panda_eight_M-1", "--bind", "tcp://0.0.0.0:5598", "--allow-remote")
    assert out.returncode == 2 and "needs CURVE keys: --curve-secret" in out.stderr
    out = wbc_cli("serve", "panda_eight_M-1", "--bind", "tcp://127.0.0.1:*", "--telemetry", "tcp://*:5597")
    assert out.returncode == 2 and "--telemetry 'tcp://*:5597' is not a loopback address" in out.stderr


def test_loopback_tcp_and_curve(tmp_path: Path) -> None:
    """CURVE on a loopback tcp port: a client with an accepted key is served, one without keys or with
    a key the server does not know gets no answer."""
    import zmq.auth

    keys, clients, others = tmp_path / "keys", tmp_path / "clients", tmp_path / "others"
    for folder in (keys, clients, others):
        folder.mkdir()
    zmq.auth.create_certificates(keys, "server")
    zmq.auth.create_certificates(clients, "alice")
    zmq.auth.create_certificates(others, "mallory")
    server = ServeProcess("panda_eight_M-1", "--curve-secret", str(keys / "server.key_secret"),
                          "--curve-clients", str(clients), bind="tcp://127.0.0.1:*")
    try:
        assert server.endpoint.startswith("tcp://127.0.0.1:")
        with wbc.Client(server.endpoint, timeout=5, server_key=keys / "server.key",
                        client_key=clients / "alice.key_secret") as alice:
            assert alice.hello()["robot"]["name"] == "panda"
            assert alice.step(wbc.load_robot("panda").q_rest, np.zeros(7), 0.0).ok
        with wbc.Client(server.endpoint, timeout=0.5) as anonymous, pytest.raises(wbc.errors.ServiceTimeout):
            anonymous.hello()
        with wbc.Client(server.endpoint, timeout=0.5, server_key=keys / "server.key",
                        client_key=others / "mallory.key_secret") as mallory, \
                pytest.raises(wbc.errors.ServiceTimeout):
            mallory.hello()
    finally:
        code, out, err = server.stop()
    assert code == 0 and "stopped after 1 ticks" in out, err


def test_client_timeout_drops_the_late_reply_and_reconnects() -> None:
    """A reply that comes after its request timed out is dropped by seq, never taken for the next one;
    after timeouts in a row the client replaces its socket and keeps its routing id (and so its role)."""
    import threading

    folder = short_dir()
    server = Server(Session.from_stack("panda_eight_M-1"), f"ipc://{folder}/wbc.ipc", watchdog_ms=10_000.0)
    q, qd = wbc.load_robot("panda").q_rest, np.zeros(7)

    def serve_a_while() -> threading.Thread:
        thread = threading.Thread(target=lambda: [server.serve_once() for _ in range(20)], daemon=True)
        thread.start()
        return thread

    try:
        with wbc.Client(server.endpoint, timeout=0.5, reconnect_after=2) as client:
            with pytest.raises(wbc.errors.ServiceTimeout, match="no reply to step 1 within 500 ms"):
                client.step(q, qd, 0.0)  # nobody serves: the step waits in the server's socket
            server.serve_once()  # now step 1 is answered, late
            thread = serve_a_while()
            cmd = client.step(q, qd, 0.001)
            thread.join()
            assert cmd.seq == 2 and cmd.ok and client.dropped == 1  # the late reply to step 1 was dropped
            for t in (0.002, 0.003):
                with pytest.raises(wbc.errors.ServiceTimeout):
                    client.step(q, qd, t)
            assert client.reconnects == 1 and client.timeouts == 3
            thread = serve_a_while()
            status = client.status()  # answered, whatever became of steps 3 and 4 (see below), matched by its id
            thread.join()
            # steps 3 and 4 either went with the old connection (each, or only 4: a socket closed with
            # messages queued drops them), or were refused (superseded, stale, or not_driver: ZeroMQ gives a
            # connection that lost its routing id to the new one an id of its own), or were answered into the
            # closed connection: never to this client as news
            assert status["last_seq"] in (2, 3, 4) and set(status["refused"]) <= {"superseded", "stale", "not_driver"}
            assert status["driver"] == client.identity.hex()
            thread = serve_a_while()
            cmd = client.step(q, qd, 0.004)  # the same client, through its new socket, still drives
            thread.join()
            assert cmd.seq == 5 and cmd.ok
    finally:
        server.close()


def test_the_wbc_command_lists_serve_and_replay() -> None:
    out = wbc_cli("--help")
    assert out.returncode == 0 and "serve" in out.stdout and "replay" in out.stdout
    out = wbc_cli("replay", "--help")
    assert out.returncode == 0 and "wbc serve --log" in out.stdout


def test_the_server_hands_its_budget_to_the_controller() -> None:
    """The controller keeps the server's budget from the moment the step was taken off the socket
    (Controller.deadline, TickStatus.DEADLINE): its fallback command is the reply, counted by both."""
    folder = short_dir()
    session = Session.from_stack("panda_eight_M-1")
    server = Server(session, f"ipc://{folder}/wbc.ipc", deadline_us=1.0)
    raw = Raw(server.endpoint)
    ctrl = session.ctrl
    q, qd = wbc.load_robot("panda").q_rest + 0.1, np.full(7, 0.2)
    try:
        assert ctrl.deadline == 1e-6
        raw.send(header("step", seq=1, t=0.0), q, qd)
        server.serve_once()
        reply, (u,) = raw.receive()
        assert reply["status"] == "deadline" and reply["message"] == "the time budget ran out"
        np.testing.assert_array_equal(u, ctrl.fallback_command(ctrl.robot.terms(q, qd)))
        assert server.status()["deadline_misses"] == 1 and ctrl.deadline_misses == 1
        raw.send(header("load_stack", id=1, yaml=session.text))
        server.serve_once()
        assert raw.receive()[0]["ok"] and session.ctrl is not ctrl and session.ctrl.deadline == 1e-6
    finally:
        raw.close()
        server.close()


def test_a_stack_files_deadline_is_the_budget_unless_the_server_sets_one() -> None:
    """A stack's ``deadline_us`` is the served controller's budget; ``--deadline-us`` overrides it; a replay
    (``timed=False``) keeps none."""
    text = "robot: panda\ndeadline_us: 700\nstack:\n  - - {name: hand, type: frame_position, frame: panda_hand, " \
           "kp: 100, kd: 20, target: initial}\n"
    folder = short_dir()
    own = Server(Session(text), f"ipc://{folder}/own.ipc")
    over = Server(Session(text), f"ipc://{folder}/over.ipc", deadline_us=300.0)
    try:
        assert own.session.ctrl.deadline == pytest.approx(7e-4) and own.budget == pytest.approx(7e-4)
        assert own.status()["deadline_us"] == pytest.approx(700.0)
        assert over.session.ctrl.deadline == pytest.approx(3e-4) and over.budget == pytest.approx(3e-4)
    finally:
        own.close()
        over.close()
    assert Session(text, timed=False).ctrl.deadline is None


def test_the_serve_mujoco_example_runs() -> None:
    example = Path(__file__).parents[1] / "examples" / "serve_mujoco.py"
    out = subprocess.run([sys.executable, str(example), "--duration", "0.6", "--replay", "--out", str(short_dir())],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    for case in ("panda", "talos"):
        assert f"{case}: " in out.stdout
    assert out.stdout.count("every command equal bit for bit") == 2
    assert out.stdout.count("ack effective_seq 301, stack epoch 1") == 2


def test_a_solve_that_raises_is_answered_with_the_hold_command_and_the_server_keeps_serving() -> None:
    folder = short_dir()
    session = Session.from_stack("panda_eight_M-1")
    ctrl = session.ctrl
    solve = ctrl.solve_problem
    calls = {"n": 0}

    def broken(problem: wbc.controller.TickProblem, start: float | None = None) -> wbc.TickResult:
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("a bug in a task")
        return solve(problem, start)

    ctrl.solve_problem = broken  # type: ignore[method-assign]
    server = Server(session, f"ipc://{folder}/wbc.ipc")
    raw = Raw(server.endpoint)
    q, qd = wbc.load_robot("panda").q_rest, np.zeros(7)
    try:
        replies = []
        for seq in (1, 2, 3):
            raw.send(header("step", seq=seq, t=0.001 * seq), q, qd)
            server.serve_once()
            replies.append(raw.receive())
        assert [r[0]["status"] for r in replies] == ["solved", "fallback", "solved"]
        assert replies[1][0]["message"] == "the solve raised RuntimeError: a bug in a task"
        np.testing.assert_array_equal(replies[1][1][0], ctrl.fallback_command(ctrl.robot.terms(q, qd)))
        status = server.status()
        assert status["fallbacks"] == 1 and "a bug in a task" in status["last_error"]
    finally:
        raw.close()
        server.close()
