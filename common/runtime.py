"""The service runtime: the one way a navstack service starts, runs and stops.

A service is a pure core plus a thin node. The node is a class built as ``Node(svc)`` where
``svc`` is the `Service` below; in its constructor it declares what it listens to and what it
publishes through ``svc``, and optionally defines ``run()`` (blocks until ``svc.stopping`` is set;
the sim's stepping loop) and ``close()`` (called once on stop). `run_service` does the rest:

* common CLI arguments: ``--ns``, ``--connect``, ``--mode``, ``--zenoh-config``, ``--log-level``,
  ``--config FILE`` (the TOML file whose ``[<service>]`` table configures it), plus any the
  service adds;
* the config dataclass loaded and validated once (``svc.config``); a bad value exits 2 with a
  message naming the key; the robot model of the same file's ``[robot]`` table
  (common/robot.py) as ``svc.robot``, also set as the config's ``robot`` field when it has one;
* the Zenoh session and the liveliness token ``<ns>/alive/<service>``;
* subscriptions whose callbacks decode and validate within the key's caps (common/limits.py:
  bytes before decoding, then structure); a bad payload, whatever the failure, is dropped with one
  log line naming the key and the problem (rate-limited per key); a callback may raise
  `MessageError` for a message that decodes but makes no sense (an empty path) and gets the same
  treatment; any other exception in a callback is logged with its traceback, never fatal;
* callbacks and timers run one at a time on one executor thread, under ``svc.lock`` (as in a ROS
  single-threaded executor), so a node's state needs no locking of its own between callbacks;
  a stream's callbacks wait in its queue to a depth (`limits.KEY_DEPTHS`, ROS's KEEP_LAST
  history: about a second of it), beyond which the oldest waiting one is dropped for the
  newest, so a service that falls behind its streams acts on fresh data and never loses a
  command (the keys not named there keep every message, up to `EXECUTOR_QUEUE_MAX` in all);
  Zenoh's threads only decode and enqueue, so a callback may publish to a key its own service
  subscribes to; long work goes to ``svc.spawn`` (take ``svc.lock`` there to touch node state);
  a short callback that never waits may ask for ``now_if_idle`` (`Service.post`): run at once on
  the calling Zenoh thread, under ``svc.lock``, when nothing is queued or running and the lock
  is free this instant, else queued as usual;
* ``svc.newest(key, type)``: the newest message on a key for a loop that polls it at its own
  pace (the sim's stepping loop reads ``cmd_vel`` on every step), held by Zenoh with no callback,
  executor or lock between;
* work driven by the sim clock: ``svc.every(period_s, fn)`` calls ``fn(stamp)`` on sim time;
* one log line at start (what it listens to and publishes) and one at stop; SIGINT/SIGTERM stop it
  cleanly with exit code 0 within 2 s.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import logging
import math
import os
import queue
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import zenoh

from common import limits
from common import messages as m
from common.cli_args import add_common_arguments, join_pose_values
from common.config import ConfigError
from common.keys import Keys
from common.robot import RobotModel, load_with_robot
from common.session import open_session

LOG_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)-5s %(name)s: %(message)s"
STOP_DEADLINE_S = 2.0
EXECUTOR_QUEUE_MAX = 10_000
"""Callbacks waiting beyond this (a service far behind its inputs, with every stream at its
depth) drop the oldest waiting one, whatever its key, counted: a bound on memory, last resort."""
FALL_BEHIND_LOG_PERIOD_S = 5.0
"""At most one 'callbacks fall behind' line of each kind per this many wall seconds (the first
drop at once), with the counts so far."""
BAD_INPUT_LOG_PER_S = 20
"""At most this many 'dropped' lines per key and wall second; the rest are counted."""

C = TypeVar("C")
M = TypeVar("M")


def setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper()), format=LOG_FORMAT,
                        datefmt="%H:%M:%S", stream=sys.stderr, force=True)


class Publisher:
    """Encodes messages and puts them on one key."""

    def __init__(self, pub: zenoh.Publisher, key: str) -> None:
        self._pub = pub
        self.key = key

    def put(self, msg: Any) -> None:
        self._pub.put(m.encode(msg))

    def put_raw(self, payload: bytes) -> None:
        self._pub.put(payload)


class DropLog:
    """Rate-limited 'dropped message' logging, per key: at most `per_s` lines a wall second
    (wall time: it paces logging only), the rest counted and reported once the second is over.
    The runtime drops undecodable input through one; a node's own checks may use another."""

    def __init__(self, log: logging.Logger, per_s: int = BAD_INPUT_LOG_PER_S) -> None:
        self._log = log
        self._per_s = per_s
        self._window: dict[str, tuple[float, int, int]] = {}
        self._lock = threading.Lock()

    def dropped(self, key: str, problem: str) -> None:
        now = time.monotonic()
        with self._lock:
            start, logged, suppressed = self._window.get(key, (now, 0, 0))
            if now - start >= 1.0:
                if suppressed:
                    self._log.warning("%s: dropped %d more bad messages", key, suppressed)
                start, logged, suppressed = now, 0, 0
            if logged < self._per_s:
                self._log.warning("%s: dropped message: %s", key, problem)
                logged += 1
            else:
                suppressed += 1
            self._window[key] = (start, logged, suppressed)


def _handler(fn: Callable[[Any], None], on_zenoh_thread: bool) -> Any:
    """`fn` as a Zenoh handler: by default zenoh-python's for a plain callable (``indirect=True``:
    each sample goes through a bounded channel to one extra Python thread per subscriber, which
    calls `fn`); with `on_zenoh_thread`, called on Zenoh's receiving thread itself
    (``indirect=False``), saving that thread wake-up. Only for the handlers of `now_if_idle`
    subscriptions: the receiving thread then waits for the GIL on each sample, which on a
    process busy in Python (a planner's search) delays every later sample of the session, so
    the busy streams keep the default. The runtime's handlers never wait on svc.lock nor call
    into Zenoh; a sample the session publishes itself is handled on the publishing thread
    (it enqueues, or runs at once if idle, and returns), and Zenoh's blocking calls release
    the GIL.
    """
    return zenoh.handlers.Callback(fn, indirect=False) if on_zenoh_thread else fn


class Newest(Generic[M]):
    """What `Service.newest` returns: `take()` is the newest message since the last take, or
    None (none came, or the newest was dropped)."""

    def __init__(self, sub: Any, decode: Callable[[zenoh.Sample], M | None]) -> None:
        self._sub = sub
        self._decode = decode

    def take(self) -> M | None:
        sample = self._sub.try_recv()
        return None if sample is None else self._decode(sample)


class _Entry:
    """One callback waiting for the executor; `fn` None once dropped (left in the FIFO, skipped)."""

    __slots__ = ("key", "fn", "kept")

    def __init__(self, key: str, fn: Callable[[], None], kept: deque[_Entry] | None) -> None:
        self.key = key
        self.fn: Callable[[], None] | None = fn
        self.kept = kept  # the waiting entries of its key, when the key has a depth


@dataclass
class _Timer:
    period_s: float
    fn: Callable[[float], None]
    next_due: float | None = None


class Service(Generic[C]):
    """What a node sees of the runtime: session, keys, config, logging and declarations."""

    def __init__(self, name: str, session: zenoh.Session, keys: Keys, config: C,
                 args: argparse.Namespace, robot: RobotModel | None = None) -> None:
        self.name = name
        self.robot = robot if robot is not None else RobotModel()
        self.session = session
        self.keys = keys
        self.ns = keys.ns
        self.config = config
        self.args = args
        self.log = logging.getLogger(name)
        self.lock = threading.RLock()
        self.stopping = threading.Event()
        self.sim_time: float | None = None
        self.listens: list[str] = []
        self.publishes: list[str] = []
        self._declared: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._timers: list[_Timer] = []
        self._clock_callbacks: list[Callable[[float], None]] = []
        self._clock_subscribed = False
        self._drops = DropLog(self.log)
        # A SimpleQueue (C): one futex wake-up per hand-off, where a Condition's notify under
        # its own lock woke the executor only to have it wait for that lock again.
        # Entries wait in one FIFO (arrival order across keys); those of a key with a depth are
        # also in that key's deque in `_waiting`, so that the oldest can be dropped in O(1).
        self._work: queue.SimpleQueue[_Entry | None] = queue.SimpleQueue()
        self._work_dropped = 0
        self._stale_dropped = 0
        self._drop_logged = {"stale": -math.inf, "cap": -math.inf}  # wall time of each kind
        self._waiting: dict[str, deque[_Entry]] = {}  # by key (under _pending_lock)
        self._pending = 0  # waiting (not dropped) or running on the executor (_pending_lock)
        self._pending_lock = threading.Lock()
        self._running = False  # a callback runs now (read and written under svc.lock)
        self._started = threading.Event()
        self._executor_thread = threading.Thread(target=self._executor, daemon=True,
                                                 name=f"{name}-executor")
        self._executor_thread.start()

    # -- inputs --------------------------------------------------------------------------------

    def _guarded(self, key: str, fn: Callable[[], None]) -> None:
        if self.stopping.is_set():
            return
        try:
            with self.lock:
                self._running = True
                try:
                    fn()
                finally:
                    self._running = False
        except m.MessageError as exc:
            self._drops.dropped(key, str(exc))
        except Exception:  # a bug in a callback must not stop the service
            self.log.exception("%s: callback failed", key)

    def _run_now_if_idle(self, key: str, fn: Callable[[], None]) -> bool:
        """Run `fn` at once on the calling thread, under svc.lock, if that changes nothing a
        node can see: nothing queued or running on the executor (so arrival order holds) and
        svc.lock free now (tried, never waited for: a worker holding it sends `fn` to the
        queue). Not on a thread that holds svc.lock already (it is reentrant: a callback's or a
        worker's own publish or query): that one is queued too."""
        if not self._started.is_set() or self.stopping.is_set() or self._pending:
            return False
        if self._lock_is_mine():  # a callback or a worker of this thread holds it: queue
            return False
        if not self.lock.acquire(blocking=False):
            return False
        try:
            if self._running or self._pending:
                return False
            self._guarded(key, fn)
            return True
        finally:
            self.lock.release()

    def _lock_is_mine(self) -> bool:
        is_owned: Callable[[], bool] = getattr(self.lock, "_is_owned")  # CPython's RLock
        return is_owned()

    def _enqueue(self, key: str, fn: Callable[[], None], now_if_idle: bool = False,
                 depth: int | None = None) -> None:
        """Hand a callback to the executor thread; Zenoh's own threads never wait on svc.lock
        (nor on anything else: put never blocks). With `depth`, at most that many callbacks of
        `key` wait: the oldest waiting one is dropped for this one (a stream, KEEP_LAST); with
        None every one waits (a command), up to `EXECUTOR_QUEUE_MAX` waiting in all. With
        `now_if_idle`, `_run_now_if_idle` first."""
        if now_if_idle and self._run_now_if_idle(key, fn):
            return
        stale: _Entry | None = None
        with self._pending_lock:
            self._pending += 1
            if depth is None:
                entry = _Entry(key, fn, None)
            else:
                kept = self._waiting.get(key)
                if kept is None:
                    kept = self._waiting[key] = deque()
                entry = _Entry(key, fn, kept)
                kept.append(entry)
                if len(kept) > depth:
                    stale = kept.popleft()
                    stale.fn = None
                    self._pending -= 1
                    self._stale_dropped += 1
            over = self._pending > EXECUTOR_QUEUE_MAX
        if stale is not None and self._drop_log_due("stale"):
            self.log.warning("callbacks fall behind: %s keeps its newest %d waiting; %d older "
                             "messages of the streams dropped so far", key, depth,
                             self._stale_dropped)
        if over and not self.stopping.is_set():
            self._drop_oldest()
        self._work.put(entry)

    def _drop_oldest(self) -> None:
        """Drop the oldest waiting callback (past `EXECUTOR_QUEUE_MAX`); a race with the
        executor taking it is harmless: one fewer is dropped."""
        while True:
            try:
                old = self._work.get_nowait()
            except queue.Empty:
                return
            if old is None:  # the stop sentinel: hand it back
                self._work.put(None)
                return
            with self._pending_lock:
                if old.fn is None:  # dropped already (a stream's stale entry): not a drop
                    continue
                self._forget(old)
                self._pending -= 1
            self._work_dropped += 1
            if self._drop_log_due("cap"):
                self.log.warning("callbacks fall behind: dropped %d of the oldest queued "
                                 "messages so far (more than %d waiting)", self._work_dropped,
                                 EXECUTOR_QUEUE_MAX)
            return

    def _drop_log_due(self, kind: str) -> bool:
        """Whether a 'callbacks fall behind' line of `kind` may be logged now (a benign race
        between two Zenoh threads logs one line more)."""
        now = time.monotonic()
        if now - self._drop_logged[kind] < FALL_BEHIND_LOG_PERIOD_S:
            return False
        self._drop_logged[kind] = now
        return True

    def _forget(self, entry: _Entry) -> None:
        """Take a live entry out of its key's waiting deque (it is that deque's oldest: a key's
        entries leave the FIFO in the order they came). Under _pending_lock."""
        kept = entry.kept
        if kept is not None:
            if kept and kept[0] is entry:
                kept.popleft()
            if not kept and self._waiting.get(entry.key) is kept:
                del self._waiting[entry.key]

    def _executor(self) -> None:
        """The one thread that runs every subscription callback and timer, in arrival order.

        Publishing from a callback to a key this same session subscribes to would deadlock if
        Zenoh's delivery threads waited for svc.lock (Zenoh delivers a local sample on the
        publishing thread itself, or through a bounded queue); with this executor they only
        enqueue, so that can never happen. `_shutdown` wakes it with a None.
        """
        self._started.wait()
        while not self.stopping.is_set():
            try:
                item = self._work.get(timeout=0.2)
            except queue.Empty:
                continue
            if item is None or self.stopping.is_set():
                return
            with self._pending_lock:
                fn = item.fn
                if fn is None:  # dropped for a newer one of its stream while it waited
                    continue
                self._forget(item)
            self._guarded(item.key, fn)
            with self._pending_lock:
                self._pending -= 1

    def subscribe(self, key: str, msg_type: type, callback: Callable[[Any], None]) -> None:
        """Call ``callback(msg)`` for each valid `msg_type` message on `key`; drop bad ones.

        Decoding and validation run on Zenoh's thread; the callback runs on the executor. A
        stream's key (`limits.KEY_DEPTHS`) has at most its depth of callbacks waiting, the
        newest; any other key's wait, every one.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            msg = self._decoded(sample, msg_type)
            if msg is not None:
                k = str(sample.key_expr)
                self._enqueue(k, lambda: callback(msg), depth=limits.queue_depth(k))

        self._declared.append(self.session.declare_subscriber(key, on_sample))
        self.listens.append(key)

    def newest(self, key: str, msg_type: type[M]) -> Newest[M]:
        """The newest valid `msg_type` message on `key`, for a loop that polls at its own pace
        (the sim's stepping loop and ``cmd_vel``): Zenoh keeps the last sample in a ring of one,
        in Rust, with no Python thread, no executor and no lock on the way, so a loop that holds
        the GIL flat out still reads the newest command, never a backlog of old ones. Decoded
        and dropped as `subscribe` does, on the polling thread."""
        sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(1))
        self._declared.append(sub)
        self.listens.append(key)
        return Newest(sub, lambda sample: self._decoded(sample, msg_type))

    def _decoded(self, sample: zenoh.Sample, msg_type: type) -> Any:
        """A put's valid `msg_type` message; None for a delete, while stopping, or for a payload
        that fails its key's caps or decoding, of any kind (dropped and logged)."""
        if sample.kind != zenoh.SampleKind.PUT or self.stopping.is_set():
            return None
        k = str(sample.key_expr)
        try:  # the key's byte cap first, then the capped decoders (common/limits.py)
            limit = limits.check_size(k, len(sample.payload))
            return m.decode(msg_type, sample.payload.to_bytes(), limit)
        except Exception as exc:  # any failure to decode, of any kind, is a drop
            self._drops.dropped(k, limits.describe(exc))
            return None

    def subscribe_raw(self, key: str, callback: Callable[[str, bytes], None],
                      now_if_idle: bool = False) -> None:
        """Call ``callback(key, payload)`` for every sample on a key expression (viz, echo);
        `now_if_idle` as in `post`."""
        self.subscribe_attached(key, lambda k, payload, _att: callback(k, payload), now_if_idle)

    def subscribe_raw_batch(self, key: str,
                            callback: Callable[[list[tuple[str, bytes]]], None],
                            now_if_idle: bool = False) -> None:
        """Call ``callback([(key, payload), ...])`` with every sample that arrived on `key`
        since the last call, in arrival order: one executor entry however many samples a burst
        brings, so a flood neither fills the executor's queue (whose overflow drops the oldest
        entries, whatever their key) nor costs one full callback per sample (the navigator's
        goals: only the newest of a burst is worth planning for). The key's byte cap is checked
        first, as in `subscribe_attached`; `now_if_idle` as in `post`."""
        pending: list[tuple[str, bytes]] = []
        pending_lock = threading.Lock()

        def take_all() -> None:
            with pending_lock:
                batch = pending[:]
                pending.clear()
            if batch:
                callback(batch)

        def on_sample(sample: zenoh.Sample) -> None:
            item = self._capped(sample)
            if item is None:
                return
            with pending_lock:
                queued = bool(pending)
                pending.append(item)
            if not queued:
                self._enqueue(item[0], take_all, now_if_idle)

        self._declared.append(self.session.declare_subscriber(
            key, _handler(on_sample, now_if_idle)))
        self.listens.append(key)

    def _capped(self, sample: zenoh.Sample) -> tuple[str, bytes] | None:
        """A put's key and payload when it is within its key's byte cap (common/limits.py);
        None for a delete, while stopping, or for an over-size payload (dropped and logged)."""
        if sample.kind != zenoh.SampleKind.PUT or self.stopping.is_set():
            return None
        k = str(sample.key_expr)
        try:
            limits.check_size(k, len(sample.payload))
        except limits.PayloadError as exc:
            self._drops.dropped(k, str(exc))
            return None
        return k, sample.payload.to_bytes()

    def post(self, key: str, fn: Callable[[], None], now_if_idle: bool = False) -> None:
        """Run ``fn()`` on the executor thread, under ``svc.lock``, as a callback is run (for
        results that arrive on Zenoh's threads or a worker: a query's reply, a liveliness
        change); `key` names it in the log if it raises.

        ``now_if_idle=True``: when the executor is idle (nothing queued or running) and
        svc.lock is free this instant, ``fn()`` runs at once on the calling thread instead,
        under svc.lock, saving the thread hand-off (on a loaded machine, a wake-up of 0.1 to
        a few ms). Only for short work that never waits (no blocking call but a reliable
        publish), since on a Zenoh thread it holds up that thread's next message."""
        self._enqueue(key, fn, now_if_idle)

    def watch_liveliness(self, key: str, callback: Callable[[str, bool], None]) -> None:
        """Call ``callback(token_key, alive)`` on the executor when a liveliness token matching
        `key` appears (True) or goes (False); tokens already up are reported at once."""

        def on_sample(sample: zenoh.Sample) -> None:
            if self.stopping.is_set():
                return
            k, up = str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT
            self._enqueue(k, lambda: callback(k, up))

        self._declared.append(self.session.liveliness().declare_subscriber(
            key, on_sample, history=True))
        self.listens.append(f"{key} (liveliness)")

    def subscribe_attached(self, key: str,
                           callback: Callable[[str, bytes, bytes | None], None],
                           now_if_idle: bool = False) -> None:
        """Call ``callback(key, payload, attachment)`` for every sample on `key` (foreign
        layouts such as ROS 2's, whose metadata travels in the attachment). The callback runs
        on the executor; a `MessageError` it raises is the usual one 'dropped' line per key.
        The key's byte cap is checked first (common/limits.py), and a stream's depth applies
        as in `subscribe`. `now_if_idle` as in `post`."""

        def on_sample(sample: zenoh.Sample) -> None:
            item = self._capped(sample)
            if item is None:
                return
            k, payload = item
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            self._enqueue(k, lambda: callback(k, payload, att), now_if_idle,
                          limits.queue_depth(k))

        self._declared.append(self.session.declare_subscriber(
            key, _handler(on_sample, now_if_idle)))
        self.listens.append(key)

    def get(self, key: str, msg_type: type, timeout_s: float = 2.0) -> Any | None:
        """One `get` on `key` (a latched queryable); the first valid reply, or None."""
        try:
            replies = self.session.get(key, timeout=timeout_s)
            for reply in replies:
                if reply.ok is None:
                    continue
                try:
                    limit = limits.check_size(key, len(reply.ok.payload))
                    return m.decode(msg_type, reply.ok.payload.to_bytes(), limit)
                except Exception as exc:
                    self._drops.dropped(key, f"reply: {limits.describe(exc)}")
        except zenoh.ZError as exc:
            self.log.warning("%s: get failed: %s", key, exc)
        return None

    # -- outputs -------------------------------------------------------------------------------

    def publisher(self, key: str, reliable: bool = False) -> Publisher:
        """A publisher on `key`. ``reliable=True`` blocks instead of dropping under congestion
        (for messages that must not be lost: Path, NavStatus); streams keep Zenoh's default."""
        cc = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        pub = self.session.declare_publisher(key, congestion_control=cc)
        self._declared.append(pub)
        self.publishes.append(key)
        return Publisher(pub, key)

    def queryable(self, key: str, latest: Callable[[], Any | None]) -> None:
        """Answer `get`s on `key` with the encoded result of ``latest()`` (skip when None)."""

        def on_query(query: zenoh.Query) -> None:
            try:
                with self.lock:
                    msg = latest()
                if msg is not None:
                    query.reply(key, m.encode(msg))
            except Exception:
                self.log.exception("%s: queryable failed", key)

        self._declared.append(self.session.declare_queryable(key, on_query))

    # -- time ----------------------------------------------------------------------------------

    def _ensure_clock(self) -> None:
        if not self._clock_subscribed:
            self._clock_subscribed = True
            self.subscribe(self.keys.clock, m.Clock, self._on_clock)

    def _on_clock(self, msg: m.Clock) -> None:
        stamp = msg.stamp
        if self.sim_time is not None and stamp + 1.0 < self.sim_time:
            self.log.warning("clock went back from %.3f to %.3f s: the sim restarted; "
                             "re-arming timers", self.sim_time, stamp)
            for t in self._timers:
                t.next_due = None
        self.sim_time = stamp
        for cb in self._clock_callbacks:
            cb(stamp)
        for t in self._timers:
            if t.next_due is None:
                t.next_due = stamp
            if stamp + 1e-9 >= t.next_due:
                t.fn(stamp)
                t.next_due += t.period_s
                if t.next_due <= stamp:  # fell behind by more than a period: do not burst
                    t.next_due = stamp + t.period_s

    def on_clock(self, fn: Callable[[float], None]) -> None:
        """Call ``fn(stamp)`` on every `<ns>/clock` message."""
        self._ensure_clock()
        self._clock_callbacks.append(fn)

    def every(self, period_s: float, fn: Callable[[float], None]) -> None:
        """Call ``fn(stamp)`` every `period_s` seconds of sim time (driven by `<ns>/clock`)."""
        if not period_s > 0:
            raise ValueError(f"timer period must be > 0 s, got {period_s}")
        self._ensure_clock()
        self._timers.append(_Timer(period_s, fn))

    # -- threads -------------------------------------------------------------------------------

    def spawn(self, target: Callable[[], None], name: str | None = None) -> threading.Thread:
        """Run `target` on a daemon thread (it should return once ``svc.stopping`` is set)."""

        def guarded() -> None:
            try:
                target()
            except Exception:
                self.log.exception("worker %s failed", name or target.__name__)

        t = threading.Thread(target=guarded, name=name or f"{self.name}-worker", daemon=True)
        self._threads.append(t)
        t.start()
        return t

    def _undeclare_all(self) -> None:
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:
                pass
        self._declared.clear()


@dataclass(frozen=True)
class ServiceSpec(Generic[C]):
    """How to build one service: its name, config class, node class, extra CLI arguments.

    `overrides(args)` maps extra CLI arguments onto config keys (e.g. ``--rtf`` onto ``rtf``).
    """

    name: str
    config_cls: type[C]
    node_cls: Callable[[Service[C]], Any]
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
    overrides: Callable[[argparse.Namespace], dict[str, Any]] | None = None
    description: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def build_parser(spec: ServiceSpec[Any]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"python -m services.{spec.name}",
                                     description=spec.description or None)
    add_common_arguments(parser)
    parser.add_argument("--config", metavar="FILE", default=None,
                        help=f"TOML file whose [{spec.name}] table configures this service")
    if spec.add_arguments:
        spec.add_arguments(parser)
    return parser


MEMORY_TRIM_PERIOD_S = float(os.environ.get("NAVSTACK_MALLOC_TRIM_S", "10"))
"""Wall seconds between two `malloc_trim(0)` calls of a service's main loop (0: never)."""


def malloc_trim() -> Callable[[], int] | None:
    """glibc's ``malloc_trim(0)``, or None where the C library has none (musl, macOS).

    Why: a burst (a goal flood, a scan flood) makes the many threads of a service (Zenoh's
    runtime, the executor, workers) allocate and free in glibc's per-thread arenas; freed, the
    pages stay in the process, so its resident memory rises with every burst though nothing is
    kept. ``malloc_trim`` hands the free pages of every arena back to the kernel; what is live
    stays, so a real leak still shows."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return lambda: int(trim(0))


class StopSignals:
    """SIGINT and SIGTERM noted by a handler that takes no lock, for a main thread that polls.

    Python's signal docs: no synchronization primitive in a handler. The handler runs in the
    main thread between bytecodes, so an `Event.set()` there deadlocks when the signal lands
    while that thread holds the same Event's lock inside `Event.wait()`: the process never
    stops and is killed after its grace (a launcher did so under load in session 8). Here the
    handler only stores the signal number; `wait` sleeps (a signal cuts the sleep short only
    to run the handler; the sleep then goes on) and sets the Event outside the handler."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.signum = signum  # an attribute store: no lock, nothing that can block

    def wait(self, event: threading.Event, timeout_s: float) -> bool:
        """Sleep up to `timeout_s` unless already stopping; then set `event` if a signal came,
        and return whether `event` is set (as `event.wait(timeout_s)` would)."""
        if self.signum is None and not event.is_set():
            time.sleep(timeout_s)
        if self.signum is not None and not event.is_set():
            event.set()
        return event.is_set()


def run_service(spec: ServiceSpec[Any], argv: list[str] | None = None) -> int:
    """Parse arguments, start the service, block until SIGINT/SIGTERM, stop it; the exit code."""
    args = build_parser(spec).parse_args(join_pose_values(sys.argv[1:] if argv is None else argv))
    setup_logging(args.log_level)
    log = logging.getLogger(spec.name)
    try:
        config, robot = load_with_robot(spec.config_cls, spec.name, args.config,
                                        spec.overrides(args) if spec.overrides else None)
        keys = Keys(args.ns)
    except (ConfigError, ValueError) as exc:
        log.error("bad configuration: %s", exc)
        return 2

    stop = threading.Event()
    signals = StopSignals()
    signals.install()

    try:
        session = open_session(args.mode, args.connect, None, args.zenoh_config)
    except Exception as exc:
        log.error("cannot open the Zenoh session: %s", exc)
        return 1
    svc: Service[Any] = Service(spec.name, session, keys, config, args, robot)
    svc.stopping = stop
    try:
        node = spec.node_cls(svc)
    except Exception:
        log.exception("failed to start")
        svc._undeclare_all()
        session.close()
        return 1
    svc._started.set()  # callbacks queued while the node was being built run from now on
    token = session.liveliness().declare_token(keys.alive(spec.name))
    log.info("started: ns=%s, listens to [%s], publishes [%s]", keys.ns,
             ", ".join(svc.listens) or "-", ", ".join(svc.publishes) or "-")

    run = getattr(node, "run", None)
    if run is not None:
        runner = svc.spawn(run, name=f"{spec.name}-run")
    trim = malloc_trim() if MEMORY_TRIM_PERIOD_S > 0 else None
    next_trim = time.monotonic() + MEMORY_TRIM_PERIOD_S
    while not signals.wait(stop, 0.2):
        if trim is not None and time.monotonic() >= next_trim:
            trim()
            next_trim = time.monotonic() + MEMORY_TRIM_PERIOD_S
        if run is not None and not runner.is_alive():
            log.error("main loop ended unexpectedly; stopping")
            stop.set()
            _hard_exit_after(STOP_DEADLINE_S, 1)
            _shutdown(svc, node, token, log)
            return 1

    _hard_exit_after(STOP_DEADLINE_S, 0)
    _shutdown(svc, node, token, log)
    return 0


def _shutdown(svc: Service[Any], node: Any, token: Any, log: logging.Logger) -> None:
    svc._started.set()
    svc._work.put(None)
    svc._executor_thread.join(timeout=0.5)
    close = getattr(node, "close", None)
    if close is not None:
        try:
            close()
        except Exception:
            log.exception("close failed")
    for t in svc._threads:
        t.join(timeout=0.5)
    try:
        token.undeclare()
    except Exception:
        pass
    svc._undeclare_all()
    try:
        svc.session.close()
    except Exception:
        pass
    log.info("stopped")


def _hard_exit_after(seconds: float, code: int) -> None:
    """Guarantee the stop deadline even if a library call hangs while shutting down."""

    def kill() -> None:
        time.sleep(seconds)
        logging.getLogger("runtime").warning("shutdown exceeded %.1f s; exiting", seconds)
        logging.shutdown()
        os._exit(code)

    threading.Thread(target=kill, daemon=True).start()


def main_for(spec: ServiceSpec[Any]) -> None:
    """Entry point for ``services/<name>/__main__.py``."""
    sys.exit(run_service(spec))
