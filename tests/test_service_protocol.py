"""The control service's protocol and bind rules without sockets: encoding, zero-copy decoding,
every check's code, and which endpoints are loopback."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from wbc.errors import ConfigurationError, ProtocolError
from wbc.service.protocol import (
    ERROR_CODES,
    OPERATIONS,
    Request,
    Step,
    check_step_sizes,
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
    np.testing.assert_array_equal(step.q, q)
    np.testing.assert_array_equal(step.qd, qd)
    assert step.q.base is frames[1] and not step.q.flags.writeable  # a view of the received frame: no copy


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
     "a step carries 2 or 3 array frames"),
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


def test_state_sizes_and_finiteness() -> None:
    zero = np.zeros(7)
    check_step_sizes(Step(1, 0.0, zero, zero, zero), 7, 7)
    check_step_sizes(Step(1, 0.0, np.full(7, 1e200), zero, None), 7, 7)  # finite: the controller's business
    with pytest.raises(ProtocolError, match=r"f_ext must have 7 float64 values \(56 bytes\), got 6"):
        check_step_sizes(Step(1, 0.0, zero, zero, np.zeros(6)), 7, 7)
    bad = zero.copy()
    bad[[1, 4]] = np.nan, -np.inf
    with pytest.raises(ProtocolError, match=r"qd must be finite; entries \[1, 4\] are NaN or inf"):
        check_step_sizes(Step(1, 0.0, zero, bad, None), 7, 7)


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
