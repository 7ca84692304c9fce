"""Input caps against real services (issue 15, item 1): hostile payloads are dropped with one
log line naming the key, the service keeps serving, and its memory does not balloon.

A router, a planner (inputs: map, pose; queryables planner/plan, planner/clear, costmap), a
controller (path, controller/behavior, pose, scan) and localization (odom, landmarks,
landmark_map, initialpose, which takes JSON as a goal does) run as real processes; the test puts
the payloads a new user or an attacker could put and reads the processes' memory from
/proc/<pid>/status (VmHWM: the peak resident set, so a transient balloon that is freed again
still shows). Until the navigator lands no service subscribes `<ns>/goal`: the JSON cases go to
`<ns>/initialpose`, through the same decoder (tests/unit/test_limits.py has them on Goal).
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
from tests.support import Router, ServiceProcess, client, wait_alive

pytestmark = pytest.mark.integration

NS = "capstest"
KEYS = Keys(NS)
HWM_GROWTH_MAX_KB = 32 * 1024
"""A few MB: Zenoh's buffer for the payload and one copy, a few of them at once when the
machine is loaded (the planner's peak grew 20 MB at load 13, session 6); unbounded decoding of
2 MiB of empty maps takes 126 MB."""
EMPTY_MAPS = msgpack.packb([{}] * (2 * 1024 * 1024))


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
def bus() -> Iterator[tuple[dict[str, ServiceProcess], zenoh.Session]]:
    router = Router()
    procs: dict[str, ServiceProcess] = {}
    session = None
    try:
        for name in ("planner", "controller", "localization"):
            procs[name] = ServiceProcess(f"services.{name}", router.endpoint, ns=NS)
        session = client(router.endpoint)
        assert wait_alive(session, NS, list(procs)), [p.text() for p in procs.values()]
        yield procs, session
    finally:
        if session is not None:
            session.close()
        for p in reversed(list(procs.values())):
            p.stop()
        router.close()


def listeners(key: str, procs: dict[str, ServiceProcess]) -> list[ServiceProcess]:
    """The processes whose start line lists `key` among what they listen to."""
    def listens(p: ServiceProcess) -> list[str]:
        line = next(x for x in p.output if "listens to [" in x)
        return line.split("listens to [", 1)[1].split("]", 1)[0].split(", ")
    return [p for p in procs.values() if key in listens(p)]


def plan(session: zenoh.Session, payload: bytes) -> m.Path | m.PlanFailure:
    """One planner/plan query; the Path or the PlanFailure it is answered with."""
    replies = list(session.get(KEYS.plan, payload=payload, timeout=10))
    assert len(replies) == 1, replies
    if replies[0].ok is not None:
        return m.decode(m.Path, replies[0].ok.payload.to_bytes())
    return m.decode(m.PlanFailure, replies[0].err.payload.to_bytes())


def still_serving(session: zenoh.Session, goal_id: str) -> m.PlanFailure:
    """The planner answers a well-formed request (no map yet: rejected, saying so)."""
    answer = plan(session, m.encode(m.PlanRequest(goal_id=goal_id, goal=(1.0, 0.5, None),
                                                  planner="astar", heuristic="diagonal")))
    assert isinstance(answer, m.PlanFailure) and answer.goal_id == goal_id, answer
    return answer


def test_hostile_payloads_are_dropped_naming_the_key_without_memory_growth(bus):
    procs, session = bus
    assert "no map yet" in still_serving(session, "before").reason
    # Zenoh itself grows by ~20 MB, once, on the first message of more than ~8 kB it receives
    # (its shared-memory watchdog thread starts), before any navstack code sees the payload:
    # warm that up with over-size payloads refused by their size alone (never decoded), so that
    # what is measured below is the decoding.
    for size in (20_000, 2 * 1024 * 1024):
        for key in (KEYS.pose, KEYS.initialpose):
            put(session, key, b"\x00" * size)
        for p in procs.values():
            assert p.wait_for_output(f"payload is {size} bytes", 10), p.text()[-2000:]
    time.sleep(0.5)
    hwm = {name: status_kb(p.pid, "VmHWM") for name, p in procs.items()}

    hostile = [
        # (key, payload, what the drop line says)
        (KEYS.initialpose, b'{"stamp": 0, "x": ' + b"1" * 400 + b', "y": 0.0, "theta": 0}',
         "integer of 400 digits"),
        # 10 000 nested arrays are over initialpose's 4 KiB; 1 500 fit, and would be a
        # RecursionError in json.loads without the depth check
        (KEYS.initialpose, b'{"stamp": 0, "x": 1.0, "y": ' + b"[" * 10_000 + b"]" * 10_000
         + b', "theta": 0}', "payload is 20041 bytes, more than the 4096 a command key"),
        (KEYS.initialpose, b'{"stamp": 0, "x": 1.0, "y": ' + b"[" * 1_500 + b"]" * 1_500
         + b', "theta": 0}', "nests deeper than 16 levels (JSON)"),
        (KEYS.path, b"\x91" * 10_000 + b"\xc0", "nests deeper than 16 levels"),
        (KEYS.behavior, EMPTY_MAPS, "more than the 4096 a command key allows"),
        (KEYS.map, EMPTY_MAPS, "holds more than 256"),
        (KEYS.path, msgpack.packb([[]] * (1024 * 1024)), "holds more than 256"),
    ]
    for key, payload, problem in hostile:
        put(session, key, payload)
        assert listeners(key, procs), key
        for p in listeners(key, procs):
            assert p.wait_for_output(problem, 20), (key, problem, p.text()[-3000:])
            line = next(x for x in reversed(p.output) if problem in x)
            assert f"{key}: dropped message" in line, line
    # the same 2 MiB of empty maps as a planner/plan query: answered, rejected, never unpacked
    answer = plan(session, EMPTY_MAPS)
    assert isinstance(answer, m.PlanFailure) and answer.state == "rejected", answer
    assert "holds more than 256" in answer.reason, answer.reason
    for name, p in procs.items():
        grown = status_kb(p.pid, "VmHWM") - hwm[name]
        print(f"{name}: peak RSS grew by {grown} kB")
        assert grown <= HWM_GROWTH_MAX_KB, (name, f"peak RSS grew by {grown} kB")
        assert p.alive() and "Traceback" not in p.text(), p.text()[-3000:]
    still_serving(session, "after")


@pytest.mark.parametrize("key", [KEYS.map, KEYS.scan, KEYS.pose, KEYS.initialpose,
                                 KEYS.behavior])
def test_an_over_size_payload_is_dropped_on_every_key_class(bus, key):
    procs, session = bus
    cap = L.for_key(key).max_bytes
    # A payload that would decode if it were allowed (JSON where the key takes it, padded with
    # spaces): the size check must refuse it before decoding.
    body = {"stamp": 0.0, "x": 1.0, "y": 0.0, "theta": 0.0}
    payload = (json.dumps(body).encode() + b" " * cap)[: cap + 1]
    put(session, key, payload)
    problem = f"payload is {cap + 1} bytes, more than the {cap} a {L.for_key(key).kind} key"
    assert listeners(key, procs), key
    for p in listeners(key, procs):
        assert p.wait_for_output(problem, 30), (key, p.text()[-2000:])
        assert f"{key}: dropped message: {problem}" in p.text()
        assert p.alive()
