"""Input caps against real services (issue 15, item 1): hostile payloads are dropped with one
log line naming the key, the service keeps serving, and its memory does not balloon.

A router, a planner (inputs: map, pose, goal, goal/cancel, nav/status) and a controller (path,
pose, scan, goal, goal/cancel) run as real processes; the test puts the payloads a new user or an
attacker could put and reads the processes' memory from /proc/<pid>/status (VmHWM: the peak
resident set, so a transient 140 MB balloon that is freed again still shows).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import msgpack
import pytest
import zenoh

from common import limits as L
from common import messages as m
from common.keys import Keys
from tests.support import Recorder, Router, ServiceProcess, client, wait_alive

pytestmark = pytest.mark.integration

NS = "capstest"
KEYS = Keys(NS)
HWM_GROWTH_MAX_KB = 10 * 1024
"""A few MB: Zenoh's buffer for the payload and one copy; unbounded decoding of 2 MiB of empty maps takes 126 MB."""


def put(session: zenoh.Session, key: str, payload: bytes) -> None:
    """Put reliably: a multi-megabyte payload put with Zenoh's default (drop under congestion)
    can be lost on a busy machine before it reaches the service."""
    session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


def status_kb(pid: int, field: str) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise AssertionError(f"no {field} in /proc/{pid}/status")


@pytest.fixture(scope="module")
def bus() -> Iterator[tuple[Router, ServiceProcess, ServiceProcess, object]]:
    router = Router()
    procs: list[ServiceProcess] = []
    session = None
    try:
        procs.append(ServiceProcess("services.planner", router.endpoint, ns=NS))
        procs.append(ServiceProcess("services.controller", router.endpoint, ns=NS))
        session = client(router.endpoint)
        assert wait_alive(session, NS, ["planner", "controller"], 30), [p.text() for p in procs]
        yield router, procs[0], procs[1], session
    finally:
        if session is not None:
            session.close()
        for p in reversed(procs):
            p.stop()
        router.close()


def listeners(key: str, *procs: ServiceProcess) -> list[ServiceProcess]:
    """The processes whose start line lists `key` among what they listen to."""
    def listens(p: ServiceProcess) -> list[str]:
        line = next(x for x in p.output if "listens to [" in x)
        return line.split("listens to [", 1)[1].split("]", 1)[0].split(", ")
    return [p for p in procs if key in listens(p)]


def goal_answered(session, status: Recorder, goal_id: str) -> m.NavStatus | None:
    """The planner still serves: a valid goal gets its NavStatus ("no map yet": rejected)."""
    session.put(KEYS.goal, m.encode(m.Goal(x=1.0, y=0.5, id=goal_id)))
    return status.wait_for(lambda s: s.goal_id == goal_id, timeout_s=10)


def test_hostile_payloads_are_dropped_naming_the_key_without_memory_growth(bus):
    _, planner, controller, session = bus
    status = Recorder(session, KEYS.nav_status, m.NavStatus)
    assert goal_answered(session, status, "before") is not None, planner.text()
    # Zenoh itself grows by ~20 MB, once, on the first message of more than ~8 kB it receives
    # (its shared-memory watchdog thread starts), before any navstack code sees the payload:
    # warm that up with over-size payloads refused by their size alone (never decoded), so that
    # what is measured below is the decoding.
    for size in (20_000, 2 * 1024 * 1024):
        put(session, KEYS.goal_cancel, b"\x00" * size)
        for p in (planner, controller):
            assert p.wait_for_output(f"payload is {size} bytes", 10), p.text()[-2000:]
    time.sleep(0.5)
    hwm = {p.pid: status_kb(p.pid, "VmHWM") for p in (planner, controller)}

    hostile = [
        # (key, payload, what the drop line says)
        (KEYS.goal, b'{"x": ' + b"1" * 400 + b', "y": 0.0}', "integer of 400 digits"),
        (KEYS.goal, b'{"x": 1.0, "y": 0.0, "via": ' + b"[" * 10_000 + b"]" * 10_000 + b"}",
         "nests deeper than 16 levels (JSON)"),
        (KEYS.goal, b"\x91" * 10_000 + b"\xc0", "nests deeper than 16 levels"),
        (KEYS.goal, msgpack.packb([{}] * (2 * 1024 * 1024)),
         "more than the 65536 a command key allows"),
        (KEYS.map, msgpack.packb([{}] * (2 * 1024 * 1024)), "holds more than 256"),
        (KEYS.path, msgpack.packb([[]] * (1024 * 1024)), "holds more than 256"),
    ]
    for key, payload, problem in hostile:
        put(session, key, payload)
        needle = f"{key}: dropped message"
        assert listeners(key, planner, controller), key
        for p in listeners(key, planner, controller):
            assert p.wait_for_output(problem, 10), (key, problem, p.text()[-3000:])
            line = next(x for x in reversed(p.output) if problem in x)
            assert needle in line, line
    for p in (planner, controller):
        grown = status_kb(p.pid, "VmHWM") - hwm[p.pid]
        assert grown <= HWM_GROWTH_MAX_KB, (p.cmd, f"peak RSS grew by {grown} kB")
        print(f"{p.cmd[3]}: peak RSS grew by {grown} kB")
        assert p.alive() and "Traceback" not in p.text(), p.text()[-3000:]
    assert goal_answered(session, status, "after") is not None, planner.text()[-3000:]
    status.close()


@pytest.mark.parametrize("key", [KEYS.map, KEYS.scan, KEYS.pose, KEYS.goal, KEYS.goal_cancel])
def test_an_over_size_payload_is_dropped_on_every_key_class(bus, key):
    _, planner, controller, session = bus
    cap = L.for_key(key).max_bytes
    # A payload that would decode if it were allowed: a JSON goal padded with spaces, or
    # MessagePack followed by filler the size check must refuse before decoding.
    payload = (json.dumps({"x": 1.0, "y": 0.0}).encode() + b" " * cap)[: cap + 1]
    put(session, key, payload)
    problem = f"payload is {cap + 1} bytes, more than the {cap} a {L.for_key(key).kind} key"
    assert listeners(key, planner, controller), key
    for p in listeners(key, planner, controller):
        assert p.wait_for_output(problem, 30), (key, p.text()[-2000:])
        assert f"{key}: dropped message: {problem}" in p.text()
        assert p.alive()
