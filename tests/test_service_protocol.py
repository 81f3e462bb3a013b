"""The control service's protocol and bind rules without sockets: encoding, zero-copy decoding,
every check's code, and which endpoints are loopback."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from wbc.errors import ConfigurationError, ProtocolError, ShapeError
from wbc.service.protocol import (
    ERROR_CODES,
    OPERATIONS,
    Request,
    Step,
    check_step,
    cmd_header,
    decode_reply,
    decode_request,
    request_message,
    step_message,
)
from wbc.service.security import check_bind, is_loopback


def _bytes(frames: list[object]) -> list[bytes]:
    return [f if isinstance(f, bytes) else np.asarray(f).tobytes() for f in frames]


def test_a_step_round_trip_reads_the_arrays_in_place() -> None:
    q, qd = np.linspace(-1.0, 1.0, 7), np.arange(7.0)
    frames = _bytes(step_message(12, 0.25, q, qd))
    step = decode_request(frames)
    assert isinstance(step, Step) and step.seq == 12 and step.t == 0.25 and step.f_ext is None
    assert step.wrenches == () and step.wrench_map() is None and len(frames) == 3
    np.testing.assert_array_equal(step.q, q)
    np.testing.assert_array_equal(step.qd, qd)
    assert step.q.base is frames[1] and not step.q.flags.writeable  # a view of the received frame: no copy


def test_wrenches_round_trip_as_names_and_one_frame_in_their_order() -> None:
    """A step's ``f_ext`` mapping goes out as the header's ``wrenches`` (the names, in the mapping's order) and one
    frame of 6 values per name, and comes back as the same mapping (views of that frame), on the fast path."""
    q, qd = np.linspace(-1.0, 1.0, 7), np.arange(7.0)
    f_ext = {"panda_pad": [1.0, -2.0, 10.0, 0.1, -0.2, 0.3], "panda_link4": np.arange(6.0) - 2.5}
    frames = _bytes(step_message(4, 0.5, q, qd, f_ext))
    assert msgpack.unpackb(frames[0]) == {"v": 1, "op": "step", "seq": 4, "t": 0.5,
                                          "wrenches": ["panda_pad", "panda_link4"]}
    assert len(frames) == 4 and len(frames[3]) == 96
    step = decode_request(frames)
    assert isinstance(step, Step) and step.wrenches == ("panda_pad", "panda_link4")
    np.testing.assert_array_equal(step.f_ext, np.concatenate([f_ext["panda_pad"], f_ext["panda_link4"]]))
    wrenches = step.wrench_map()
    assert wrenches is not None and list(wrenches) == ["panda_pad", "panda_link4"]
    for name, value in f_ext.items():
        np.testing.assert_array_equal(wrenches[name], value)
        assert np.shares_memory(wrenches[name], step.f_ext) and step.f_ext.base is frames[3]  # no copy
    check_step(step, 7, 7, ("universe", "panda_pad", "panda_link4"))
    # {} and None send no wrenches; an empty list with an empty frame is a step without any too
    assert len(step_message(5, 0.0, q, qd, {})) == 3
    empty = decode_request([msgpack.packb({"v": 1, "op": "step", "seq": 6, "t": 0.0, "wrenches": []}),
                            q.tobytes(), qd.tobytes(), b""])
    assert isinstance(empty, Step) and empty.wrenches == () and empty.wrench_map() is None
    check_step(empty, 7, 7, ("panda_pad",))


@pytest.mark.parametrize(("f_ext", "message"), [
    (np.full(7, 0.5), r"f_ext must be a mapping \{frame name: .*; got ndarray .*a generalized force \(nv,\) "
                      "is not sent"),
    ({"panda_pad": [0.0, 0.0, 10.0]}, r"f_ext\['panda_pad'\] must be 6 numbers .* got shape \(3,\)"),
    ({"panda_pad": np.zeros((2, 6))}, r"got shape \(2, 6\)"),
    ({3: np.zeros(6)}, "the keys are frame names"),
    ({"panda_pad": "up"}, r"f_ext\['panda_pad'\] must be numbers"),
])
def test_the_client_refuses_wrenches_it_cannot_encode(f_ext: object, message: str) -> None:
    """Without this check ``{a: 5 values, b: 7 values}`` would reach the server as two valid, shifted wrenches."""
    with pytest.raises(ShapeError, match=message):
        step_message(1, 0.0, np.zeros(7), np.zeros(7), f_ext)  # type: ignore[arg-type]


def test_an_unaligned_frame_is_copied_aligned() -> None:
    q = np.arange(7.0)
    buffer = bytearray(57)
    buffer[1:] = q.tobytes()
    unaligned = memoryview(buffer)[1:]
    step = decode_request([_bytes(step_message(1, 0.0, q, q))[0], unaligned, q.tobytes()])
    assert isinstance(step, Step) and step.q.flags.aligned
    np.testing.assert_array_equal(step.q, q)


def test_the_general_path_reads_an_integer_time_and_the_fast_path_a_float() -> None:
    q = np.zeros(7).tobytes()
    step = decode_request([msgpack.packb({"v": 1, "op": "step", "seq": 3, "t": 2}), q, q])
    assert isinstance(step, Step) and step.t == 2.0 and isinstance(step.t, float)


def test_operations_decode_with_their_fields() -> None:
    request = decode_request(request_message("set_gain", 7, task="hand", kp=[1.0, 2.0, 3.0], kd=None))
    assert request == Request("set_gain", 7, {"task": "hand", "kp": [1.0, 2.0, 3.0]})
    for op in OPERATIONS:
        fields = {"set_target": {"task": "a", "target": [1.0]}, "set_gain": {"task": "a", "kp": 1.0},
                  "set_weight": {"task": "a", "weight": 1.0}, "enable": {"task": "a"}, "disable": {"task": "a"},
                  "add_contact": {"contact": {"type": "point"}}, "remove_contact": {"contact": "a"},
                  "load_stack": {"yaml": "robot: panda"}}.get(op, {})
        assert isinstance(decode_request(request_message(op, 1, **fields)), Request), op


@pytest.mark.parametrize(("frames", "code", "message"), [
    ([b"\x93\x01"], "bad_message", "not valid msgpack"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0}), b"\x00" * 12, b"\x00" * 8], "bad_state",
     "q: a frame of 12 bytes is not float64 values"),
    ([msgpack.packb({"v": 1, "op": "ping", "id": 1, "extra": 0})], "bad_field", "unknown field 'extra' for ping"),
    ([msgpack.packb({"v": 1, "op": "set_weight", "id": 1, "task": "a"})], "bad_field",
     r"set_weight needs the field 'weight' \(a finite number\)"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": float("inf")}), b"", b""], "bad_state",
     "'t' must be a finite number"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0}), b"", b"", b"", b""], "bad_message",
     r"a step carries 2 array frames \(q, qd\), got 4"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0}), b"", b"", b""], "bad_message",
     "got 3; a third, f_ext, needs the header field 'wrenches' naming its frames"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0, "wrenches": ["a"]}), b"", b""], "bad_message",
     r"a step with 'wrenches' carries 3 array frames \(q, qd, f_ext\), got 2"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0, "wrenches": "a"}), b"", b"", b""], "bad_field",
     r"'wrenches' must be a list of distinct frame names \(strings\), one per 6 values of the f_ext frame, got str"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0, "wrenches": ["a", 2]}), b"", b"", b""], "bad_field",
     "entry 1 is int 2"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0, "wrenches": ["a", "b", "a"]}), b"", b"", b""],
     "bad_field", "names the frame 'a' more than once"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0, "wrenches": {"a": 1}}), b"", b"", b""],  # general path
     "bad_field", "'wrenches' must be a list of distinct frame names"),
    ([msgpack.packb({"v": 1, "op": "step", "seq": 1, "t": 0.0, "wrenches": ["a"]}), b"", b"", b"\x00" * 7],
     "bad_state", "f_ext: a frame of 7 bytes is not float64 values"),
    ([msgpack.packb({1: 2})], "bad_message", "not valid msgpack"),
    ([b"\x00" * (2 << 20)], "bad_message", "at most 1048576 are read"),
])
def test_decoding_errors(frames: list[bytes], code: str, message: str) -> None:
    with pytest.raises(ProtocolError, match=message) as info:
        decode_request(frames)
    assert info.value.code == code and code in ERROR_CODES


def test_errors_carry_the_seq_or_id_of_their_message() -> None:
    with pytest.raises(ProtocolError) as info:
        decode_request([msgpack.packb({"v": 1, "op": "step", "seq": 9, "t": 0.0}), b"\x00" * 8])
    assert info.value.seq == 9 and info.value.request_id is None
    with pytest.raises(ProtocolError) as info:
        decode_request([msgpack.packb({"v": 3, "op": "status", "id": 4})])
    assert info.value.code == "bad_version" and info.value.request_id == 4


FRAMES = ("universe", "panda_hand", "panda_pad")


def test_state_sizes_and_finiteness() -> None:
    zero = np.zeros(7)
    check_step(Step(1, 0.0, zero, zero), 7, 7, FRAMES)
    check_step(Step(1, 0.0, np.full(7, 1e200), zero), 7, 7, FRAMES)  # finite: the controller's business
    with pytest.raises(ProtocolError, match=r"qd must have 7 float64 values \(56 bytes\), got 6"):
        check_step(Step(1, 0.0, zero, np.zeros(6)), 7, 7, FRAMES)
    bad = zero.copy()
    bad[[1, 4]] = np.nan, -np.inf
    with pytest.raises(ProtocolError, match=r"qd must be finite; entries \[1, 4\] are NaN or inf"):
        check_step(Step(1, 0.0, zero, bad), 7, 7, FRAMES)


@pytest.mark.parametrize(("names", "f_ext", "message"), [
    (("panda_pad",), np.zeros(5), r"f_ext must have 6 float64 values per frame of 'wrenches' \(1 frames: 6 values, "
                                  r"48 bytes\), got 5"),
    (("panda_pad",), np.zeros(7), "got 7"),  # the generalized force (nv,) of the draft protocol
    (("panda_pad", "panda_hand"), np.zeros(6), r"\(2 frames: 12 values, 96 bytes\), got 6"),
    ((), np.zeros(6), r"\(0 frames: 0 values, 0 bytes\), got 6"),
    (("panda_hand", "panda_pad"), np.array([0, 0, 0, 0, 0, 0, 0, np.nan, 0, 0, 0, np.inf]),
     r"f_ext must be finite; NaN or inf at 'panda_pad' f_y, 'panda_pad' tau_z"),
    (("panda_palm",), np.zeros(6), r"wrenches: frame 'panda_palm' not found; this stack reads the wrench at "
                                   r"'panda_pad' \(the welcome's stack.sensed_frames\), and a step may give one at any "
                                   r"frame of the robot \(robot.frames\): 'universe', 'panda_hand', 'panda_pad'"),
])
def test_wrench_checks(names: tuple[str, ...], f_ext: np.ndarray, message: str) -> None:
    zero = np.zeros(7)
    with pytest.raises(ProtocolError, match=message) as info:
        check_step(Step(8, 0.0, zero, zero, names, f_ext), 7, 7, FRAMES, ("panda_pad",))
    assert info.value.code == "bad_state" and info.value.seq == 8
    assert info.value.kind == ("FrameNotFound" if names == ("panda_palm",) else "ProtocolError")


def test_a_reply_decodes() -> None:
    u = np.arange(7.0)
    reply = decode_reply([cmd_header(5, "solved", 10.0, 20.0, 2, 40), u.tobytes()])
    assert reply.header["seq"] == 5 and reply.header["stack_epoch"] == 2 and "message" not in reply.header
    np.testing.assert_array_equal(reply.arrays[0], u)


@pytest.mark.parametrize("endpoint", [
    "ipc:///tmp/wbc.ipc", "tcp://127.0.0.1:5555", "tcp://127.0.0.1:*", "tcp://127.4.5.6:1", "tcp://localhost:5555",
    "tcp://[::1]:5555", "inproc://wbc",
])
def test_loopback_endpoints_are_allowed(endpoint: str) -> None:
    assert is_loopback(endpoint)
    check_bind(endpoint, allow_remote=False, curve=None)


@pytest.mark.parametrize("endpoint", [
    "tcp://0.0.0.0:5555", "tcp://*:5555", "tcp://10.0.0.2:5555", "tcp://[::]:5555", "tcp://eth0:5555",
    "tcp://robot.local:5555",
])
def test_other_endpoints_need_allow_remote_and_curve(endpoint: str) -> None:
    assert not is_loopback(endpoint)
    with pytest.raises(ConfigurationError, match="is not a loopback address"):
        check_bind(endpoint, allow_remote=False, curve=None)
    with pytest.raises(ConfigurationError, match="needs CURVE keys"):
        check_bind(endpoint, allow_remote=True, curve=None)


@pytest.mark.parametrize(("endpoint", "match"), [
    ("udp://127.0.0.1:5555", "binds tcp://HOST:PORT or ipc://PATH"),
    ("127.0.0.1:5555", "binds tcp://HOST:PORT or ipc://PATH"),
    ("tcp://127.0.0.1", r"a tcp endpoint is tcp://HOST:PORT"),
    ("tcp://127.0.0.1:port", r"a tcp endpoint is tcp://HOST:PORT"),
])
def test_malformed_endpoints(endpoint: str, match: str) -> None:
    with pytest.raises(ConfigurationError, match=match):
        check_bind(endpoint, allow_remote=True, curve=None)


def test_the_welcome_says_what_u_is_and_names_its_entries() -> None:
    """A joint robot's u is its actuated joints' torques; a muscle robot's, its muscles' forces, named in order."""
    from wbc.service.operations import Session

    for stack, space in (("panda_eight_M-1", "joint"), ("talos_stand", "joint"), ("muscle_arm_track", "muscle")):
        robot = Session.from_stack(stack).describe()["robot"]
        assert robot["actuator_space"] == space and len(robot["actuators"]) == robot["nu"], stack
    assert Session.from_stack("muscle_arm_track").describe()["robot"]["actuators"][0] == "shoulder_flexor"
