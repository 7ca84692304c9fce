"""The client side of navstack: what a command-line tool, the demo or a test does on the bus.

`Service` (common/runtime.py) is how a service listens and publishes; `Client` is its
counterpart for everything that only looks at a stack and talks to it: typed subscriptions
(every message, or only the latest one), `get` of a latched queryable, `put` of a message, the
wait for a goal's terminal NavStatus, and which services are alive. A payload that does not
decode is skipped (counted in `Client.dropped`), never an exception in Zenoh's thread.

    with Client.open("tb3", connect=["tcp/127.0.0.1:7447"]) as c:
        pose = c.latest(c.keys.pose, m.PoseWithCovariance)
        c.put(c.keys.goal, m.Goal(x=1.0, y=0.5, id="g1"))
        end = c.wait_terminal("g1", timeout_s=60.0)
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Generic, TypeVar

import zenoh

from common import limits
from common import messages as m
from common.keys import Keys
from common.session import open_session

T = TypeVar("T")


def alive_services(session: zenoh.Session, ns: str, timeout_s: float = 1.0) -> set[str]:
    """Names of the services whose liveliness token `<ns>/alive/<name>` is up."""
    names = set()
    for reply in session.liveliness().get(Keys(ns).alive_all, timeout=timeout_s):
        if reply.ok is not None:
            names.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
    return names


def terminal_status(statuses: Iterable[m.NavStatus], goal_id: str) -> m.NavStatus | None:
    """The first NavStatus of `goal_id` in a terminal state (a goal ends once), or None."""
    for st in statuses:
        if st.goal_id == goal_id and st.state in m.TERMINAL_STATES:
            return st
    return None


class Latest(Generic[T]):
    """The latest decoded message on one key (None until one arrives), and how many came."""

    def __init__(self) -> None:
        self.value: T | None = None
        self.count = 0
        self._lock = threading.Lock()

    def _set(self, msg: T) -> None:
        with self._lock:
            self.value = msg
            self.count += 1

    def get(self) -> T | None:
        with self._lock:
            return self.value


class Client:
    """A Zenoh session seen as navstack messages on one namespace's keys.

    Build it with `Client.open(...)` (it owns and closes the session) or around a session you
    already have, ``Client(session, ns)`` (closing the client then leaves the session open).
    """

    def __init__(self, session: zenoh.Session, ns: str, owns_session: bool = False) -> None:
        self.session = session
        self.keys = Keys(ns)
        self.ns = self.keys.ns
        self.dropped = 0
        self._owns = owns_session
        self._subs: list[Any] = []

    @classmethod
    def open(cls, ns: str, mode: str | None = None, connect: Sequence[str] | None = None,
             zenoh_config: str | None = None) -> Client:
        """Open a session (common/session.py rules: client mode, the local router by default);
        raises zenoh.ZError when it cannot."""
        return cls(open_session(mode, connect, None, zenoh_config), ns, owns_session=True)

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self._subs.clear()
        if self._owns:
            self.session.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- inputs ---------------------------------------------------------------------------------

    def subscribe(self, key: str, msg_type: type[T], callback: Callable[[T], None]) -> Any:
        """Call ``callback(msg)`` (on Zenoh's thread) for each message of `msg_type` on `key`
        that decodes; the rest are counted in `dropped`. Returns the subscriber."""

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            try:
                msg = m.decode(msg_type, sample.payload.to_bytes(),
                               limits.for_key(str(sample.key_expr)))
            except m.MessageError:
                self.dropped += 1
                return
            callback(msg)

        sub = self.session.declare_subscriber(key, on_sample)
        self._subs.append(sub)
        return sub

    def collect(self, key: str, msg_type: type[T], into: list[T],
                lock: threading.Lock | None = None) -> Any:
        """Append every message on `key` to `into` (under `lock` when given)."""
        if lock is None:
            return self.subscribe(key, msg_type, into.append)

        def add(msg: T) -> None:
            with lock:
                into.append(msg)

        return self.subscribe(key, msg_type, add)

    def latest(self, key: str, msg_type: type[T]) -> Latest[T]:
        """A `Latest` holding the newest message on `key` from now on."""
        holder: Latest[T] = Latest()
        self.subscribe(key, msg_type, holder._set)
        return holder

    def get_all(self, key: str, msg_type: type[T], timeout_s: float = 2.0,
                on_bad: Callable[[str], None] | None = None) -> list[T]:
        """Every decodable reply of a `get` on `key`, from every queryable that answers."""
        out: list[T] = []
        replies = self.session.get(key, timeout=timeout_s, target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.ConsolidationMode.NONE)
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                out.append(m.decode(msg_type, reply.ok.payload.to_bytes(), limits.for_key(key)))
            except m.MessageError as exc:
                self.dropped += 1
                if on_bad is not None:
                    on_bad(str(exc))
        return out

    def get(self, key: str, msg_type: type[T], timeout_s: float = 2.0) -> T | None:
        """The first decodable reply of a `get` on `key` (a latched queryable), or None."""
        for reply in self.session.get(key, timeout=timeout_s):
            if reply.ok is None:
                continue
            try:
                return m.decode(msg_type, reply.ok.payload.to_bytes(), limits.for_key(key))
            except m.MessageError:
                self.dropped += 1
        return None

    # -- outputs --------------------------------------------------------------------------------

    def put(self, key: str, msg: Any) -> None:
        """Encode `msg` (MessagePack) and put it on `key`."""
        self.session.put(key, m.encode(msg))

    # -- goals and services ---------------------------------------------------------------------

    def wait_terminal(self, goal_id: str, timeout_s: float,
                      on_status: Callable[[m.NavStatus], None] | None = None,
                      send: Callable[[], None] | None = None) -> m.NavStatus | None:
        """Follow `<ns>/nav/status` of `goal_id` until a terminal state, for at most
        `timeout_s` wall seconds; the terminal NavStatus, or None.

        `send` (e.g. the put of the goal) runs once the subscription is declared, so no status
        is missed; `on_status` sees each of the goal's statuses as it arrives.
        """
        end: list[m.NavStatus] = []
        done = threading.Event()

        def on(st: m.NavStatus) -> None:
            if st.goal_id != goal_id or done.is_set():
                return
            if on_status is not None:
                on_status(st)
            if st.state in m.TERMINAL_STATES:
                end.append(st)
                done.set()

        sub = self.subscribe(self.keys.nav_status, m.NavStatus, on)
        try:
            if send is not None:
                time.sleep(0.2)  # let the subscription reach the router before the goal goes out
                send()
            done.wait(timeout_s)
        finally:
            sub.undeclare()
            self._subs.remove(sub)
        return end[0] if end else None

    def alive_services(self, timeout_s: float = 1.0) -> set[str]:
        return alive_services(self.session, self.ns, timeout_s)

    def wait_alive(self, services: Iterable[str], timeout_s: float,
                   still_trying: Callable[[], bool] = lambda: True) -> set[str]:
        """Wait until every one of `services` is alive (or `timeout_s`, or `still_trying()`
        turns false); the ones still missing (empty: all up)."""
        want = set(services)
        deadline = time.monotonic() + timeout_s
        while True:
            missing = want - self.alive_services(0.5)
            if not missing or time.monotonic() >= deadline or not still_trying():
                return missing
            time.sleep(0.1)
