"""Soak: the panda figure eight through ``wbc serve`` over loopback tcp at 1 kHz for a bounded time
(``WBC_SOAK_SECONDS``, default 20 s), server and client (this process) apart: every step answered,
in order, no error; the round trip's median, p99 and max are reported (not asserted: this is a
shared VM; ``benchmarks/bench_service.py`` measures them)."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from service_util import Arm, serve

import wbc

SECONDS = float(os.environ.get("WBC_SOAK_SECONDS", "20"))


def test_soak_zero_lost_zero_errors(record_property: pytest.RecordProperty) -> None:
    robot = wbc.load_robot("panda")
    arm = Arm(robot)
    n = round(SECONDS * 1000)
    rtt = np.empty(n)
    statuses: dict[str, int] = {}
    with serve("panda_eight_M-1", "--watchdog-ms", "200", bind="tcp://127.0.0.1:*") as server, \
            wbc.Client(server.endpoint, timeout=1.0) as client:
        client.hello()
        client.reset()
        start = time.perf_counter()
        for k in range(n):
            wait = start + k * 1e-3 - time.perf_counter()  # absolute deadlines: no drift
            if wait > 0:
                time.sleep(wait)
            cmd = client.step(arm.q, arm.qd, k * 1e-3)  # a timeout or an error reply raises: the test fails
            assert cmd.seq == k + 1
            rtt[k] = cmd.rtt_us
            statuses[cmd.status] = statuses.get(cmd.status, 0) + 1
            arm.step(cmd.u)
        elapsed = time.perf_counter() - start
        status = client.status()
        hand = client.request("status")  # the server is still answering after the soak
        assert hand.result["ticks"] == n
    assert status["ticks"] == n and status["errors"] == 0 and status["refused"] == {}
    assert status["dropped_replies"] == 0 and client.dropped == 0 and client.timeouts == 0
    assert statuses == {"solved": n}, statuses
    assert np.all(np.isfinite(arm.q))
    p50, p99 = np.percentile(rtt, (50, 99))
    late = int(np.sum(rtt > 1000.0))
    report = (f"soak: {n} steps in {elapsed:.1f} s, 0 lost, 0 errors; round trip p50 {p50:.0f} us, p99 {p99:.0f} us, "
              f"max {rtt.max():.0f} us; {late} over 1 ms; server deadline misses {status['deadline_misses']}, "
              f"server time p50 {status['server_us']['p50']:.0f} us")
    print(report)
    for key, value in (("steps", n), ("rtt_p50_us", p50), ("rtt_p99_us", p99), ("rtt_max_us", rtt.max()),
                       ("over_1ms", late), ("server_deadline_misses", status["deadline_misses"])):
        record_property(key, float(value))
