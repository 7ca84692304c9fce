"""The runtime's executor guarantees, with a `Service` in this process on a real router:
callbacks one at a time under svc.lock in arrival order, a callback publishing to a key its own
service subscribes to, `now_if_idle` (a short callback run at once on the calling thread
only when that changes nothing a node can see), and the queue's bounds (a stream's depth, the
cap on the rest)."""

from __future__ import annotations

import argparse
import contextlib
import threading
import time
from collections.abc import Iterator

import pytest

from common import limits
from common import messages as m
from common import runtime
from common.keys import Keys
from common.runtime import Service

WAIT_S = 10.0


@pytest.fixture
def svc(zsession) -> Iterator[Service[None]]:
    s: Service[None] = Service("probe", zsession, Keys("exe"), None, argparse.Namespace())
    s._started.set()
    try:
        yield s
    finally:
        s.stopping.set()
        s._work.put(None)
        s._executor_thread.join(timeout=2.0)
        s._undeclare_all()


@contextlib.contextmanager
def lock_held_by_another_thread(svc: Service[None]) -> Iterator[None]:
    """svc.lock held by a thread of its own for the body of the `with`."""
    held, release = threading.Event(), threading.Event()

    def hold() -> None:
        with svc.lock:
            held.set()
            release.wait(WAIT_S)

    holder = threading.Thread(target=hold)
    holder.start()
    try:
        assert held.wait(WAIT_S)
        yield
    finally:
        release.set()
        holder.join()


def handed_over(svc: Service[None]) -> int:
    """Callbacks handed to the executor so far: waiting or running, plus those dropped for a
    newer one of their stream."""
    with svc._pending_lock:
        return svc._pending + svc._stale_dropped


def wait_for(cond, timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.mark.parametrize("now_if_idle", [False, True])
def test_a_callback_may_publish_to_a_key_its_service_subscribes_to(svc, now_if_idle):
    """A chain of 200 messages, each one published by the callback of the one before, on the
    same session: no deadlock, none lost, in order, each callback alone under svc.lock."""
    key = "exe/chain"
    pub = svc.publisher(key, reliable=True)
    seen: list[int] = []
    inside = [0]
    overlap = [False]

    def on_msg(_k: str, payload: bytes) -> None:
        inside[0] += 1
        overlap[0] |= inside[0] > 1 or not svc._lock_is_mine()
        n = int(payload)
        seen.append(n)
        if n < 199:
            pub.put_raw(str(n + 1).encode())
        inside[0] -= 1

    svc.subscribe_raw(key, on_msg, now_if_idle=now_if_idle)
    time.sleep(0.3)  # the subscription reaches the router
    pub.put_raw(b"0")
    assert wait_for(lambda: len(seen) == 200), f"stalled after {len(seen)} messages"
    assert seen == list(range(200))
    assert not overlap[0]


def test_posts_from_many_threads_run_one_at_a_time_in_each_threads_order(svc):
    """Four threads post 300 callbacks each, half of them now_if_idle, while a worker takes
    svc.lock now and then: every callback runs once, alone, under svc.lock, and each thread's
    callbacks in the order it posted them."""
    runs: dict[int, list[int]] = {t: [] for t in range(4)}
    inside = [0]
    overlap = [False]

    def cb(t: int, i: int) -> None:
        inside[0] += 1
        overlap[0] |= inside[0] > 1 or not svc._lock_is_mine()
        runs[t].append(i)
        time.sleep(0.0001 if i % 7 == 0 else 0)
        inside[0] -= 1

    def poster(t: int) -> None:
        for i in range(300):
            svc.post("probe", lambda t=t, i=i: cb(t, i), now_if_idle=i % 2 == 0)
            if i % 50 == 0:
                time.sleep(0.002)

    stop = threading.Event()

    def worker() -> None:
        while not stop.is_set():
            with svc.lock:
                inside[0] += 1
                overlap[0] |= inside[0] > 1
                time.sleep(0.0005)
                inside[0] -= 1
            time.sleep(0.0005)

    w = threading.Thread(target=worker)
    w.start()
    threads = [threading.Thread(target=poster, args=(t,)) for t in range(4)]
    try:
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert wait_for(lambda: all(len(r) == 300 for r in runs.values()))
    finally:
        stop.set()
        w.join()
    for t in range(4):
        assert runs[t] == list(range(300)), f"thread {t}: out of order"
    assert not overlap[0]


def test_now_if_idle_runs_at_once_when_idle_and_queues_otherwise(svc):
    """Idle executor, lock free: the callback runs on the posting thread before post returns.
    svc.lock held by another thread: it is queued and runs on the executor after release,
    and the posting thread did not wait for the lock."""
    where: list[str] = []
    svc.post("probe", lambda: where.append(threading.current_thread().name), now_if_idle=True)
    assert where == [threading.current_thread().name]

    with lock_held_by_another_thread(svc):
        t0 = time.monotonic()
        svc.post("probe", lambda: where.append(threading.current_thread().name),
                 now_if_idle=True)
        assert time.monotonic() - t0 < 1.0  # returned while the lock is still held
        assert len(where) == 1
    assert wait_for(lambda: len(where) == 2)
    assert where[1] == "probe-executor"


def test_now_if_idle_inside_a_callback_is_queued_after_it(svc):
    """From within a callback (svc.lock already this thread's), now_if_idle queues: the inner
    callback runs after the outer one has returned, never nested in it."""
    order: list[str] = []

    def outer() -> None:
        order.append("outer start")
        svc.post("probe", lambda: order.append("inner"), now_if_idle=True)
        order.append("outer end")

    svc.post("probe", outer)
    assert wait_for(lambda: len(order) == 3)
    assert order == ["outer start", "outer end", "inner"]


def test_a_bad_message_is_dropped_and_the_next_one_is_handled(svc):
    """A subscription's decode failure is a drop (the runtime's handler on Zenoh's thread) and
    does not stop the executor: the next valid message reaches the callback."""
    key = "exe/goal"
    got: list[str] = []
    svc.subscribe(key, m.Goal, lambda g: got.append(g.id))
    time.sleep(0.3)
    svc.session.put(key, b"\xc1 not msgpack")
    svc.session.put(key, m.encode(m.Goal(x=1.0, y=2.0, id="ok")))
    assert wait_for(lambda: got == ["ok"])


def test_newest_reads_the_last_of_a_burst_without_the_executor(svc, caplog):
    """`Service.newest` (the sim's cmd_vel): the newest message of a burst, then None, with
    svc.lock held by another thread the whole time (a stepping loop or a stuck callback), while
    a subscription's callbacks wait in the executor's queue; a bad payload is a logged drop
    naming the key, and the next good one is read."""
    key = "exe/cmd_vel"
    newest = svc.newest(key, m.Twist)
    queued: list[float] = []
    svc.subscribe(key, m.Twist, lambda t: queued.append(t.stamp))
    assert key in svc.listens
    time.sleep(0.3)
    with lock_held_by_another_thread(svc):
        assert newest.take() is None
        for i in range(50):
            svc.session.put(key, m.encode(m.Twist(stamp=float(i), v=0.01 * i, w=0.0)))
        taken: list[float] = []

        def newest_is_last() -> bool:
            t = newest.take()
            if t is not None:
                taken.append(t.stamp)
            return bool(taken) and taken[-1] == 49.0

        assert wait_for(newest_is_last), taken
        assert len(taken) <= 2 and newest.take() is None  # the last (one in flight at most)
        assert queued == []  # the callbacks wait for svc.lock
    assert wait_for(lambda: len(queued) == 50) and queued == [float(i) for i in range(50)]

    svc.session.put(key, b"\xc1 not msgpack")
    assert wait_for(lambda: newest.take() is None and any(
        "exe/cmd_vel: dropped message" in r.getMessage() for r in caplog.records))
    svc.session.put(key, m.encode(m.Twist(stamp=60.0, v=0.1, w=0.0)))
    got: list[m.Twist] = []
    assert wait_for(lambda: (t := newest.take()) is not None and not got.append(t))
    assert got[0].stamp == 60.0


def test_a_stream_keeps_its_newest_at_its_depth_and_no_command_is_dropped(svc, caplog):
    """The executor held up (svc.lock held by another thread) while 300 clocks, 120 poses and
    20 behaviors arrive interleaved on one subscription: then every behavior runs, the clock's
    newest 100 and the pose's newest 50 (their depths, `limits.KEY_DEPTHS`), each in the order
    of arrival across the keys, and the key's waiting list is left empty. A stream that falls
    behind cannot push a command out of the queue (session 10's lost recoveries)."""
    assert limits.queue_depth("exe/clock") == 100 and limits.queue_depth("exe/pose") == 50
    assert limits.queue_depth("exe/controller/behavior") is None
    seen: list[tuple[str, int]] = []
    svc.subscribe_raw("exe/**", lambda k, payload: seen.append((k.split("/", 1)[1],
                                                                 int(payload))))
    time.sleep(0.3)
    arrivals: list[tuple[str, int]] = []
    for i in range(300):
        arrivals.append(("clock", i))
        if i % 5 == 2 and i < 240:
            arrivals.append(("pose", i))
            arrivals.append(("pose", i + 1000))
        if i % 15 == 7:
            arrivals.append(("controller/behavior", i))
    assert sum(k == "pose" for k, _ in arrivals) == 96
    arrivals += [("pose", 2000 + i) for i in range(24)]
    assert sum(k == "controller/behavior" for k, _ in arrivals) == 20
    with lock_held_by_another_thread(svc):
        svc.session.put("exe/controller/behavior", b"-1")  # taken first: waits for the lock
        assert wait_for(lambda: svc._work.qsize() == 0)
        for k, n in arrivals:
            svc.session.put(f"exe/{k}", str(n).encode())
        # Every put handed over (zenoh-python's handler thread may lag the puts): each one is
        # waiting, or was dropped for a newer one of its key.
        assert wait_for(lambda: handed_over(svc) == 1 + len(arrivals)), handed_over(svc)
        assert svc._pending == 1 + 20 + 100 + 50
    assert wait_for(lambda: len(seen) == 1 + 20 + 100 + 50)
    time.sleep(0.2)
    clocks = [a for a in arrivals if a[0] == "clock"][-100:]
    poses = [a for a in arrivals if a[0] == "pose"][-50:]
    kept = set(clocks) | set(poses)
    expected = [("controller/behavior", -1)] + [
        a for a in arrivals if a[0] == "controller/behavior" or a in kept]
    assert seen == expected
    assert svc._waiting == {} and svc._pending == 0
    assert "callbacks fall behind: exe/" in caplog.text


def test_past_the_queue_cap_the_oldest_waiting_command_is_dropped_and_counted(svc, caplog,
                                                                            monkeypatch):
    """The last resort for keys that keep every message: past `EXECUTOR_QUEUE_MAX` waiting,
    the oldest waiting one goes (counted, logged); the one running and the newest stay."""
    monkeypatch.setattr(runtime, "EXECUTOR_QUEUE_MAX", 50)
    ran: list[int] = []
    with lock_held_by_another_thread(svc):
        svc.post("exe/x", lambda: ran.append(0))
        assert wait_for(lambda: svc._work.qsize() == 0)  # the executor holds it, waiting
        for i in range(1, 120):
            svc.post("exe/x", lambda i=i: ran.append(i))
    assert wait_for(lambda: len(ran) == 50)
    time.sleep(0.2)
    assert ran == [0] + list(range(71, 120))
    assert svc._work_dropped == 70 and svc._pending == 0
    assert "callbacks fall behind: dropped 1 of the oldest" in caplog.text
