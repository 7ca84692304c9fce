"""The viz node: every key of ``<ns>/**`` into the rerun recording, without falling behind.

Data flow::

    Zenoh callback (under svc.lock, tiny)            logging thread (svc.spawn)
    decode + validate; bad -> dropped, counted       every batch_period_s: take the queue and
    small messages -> bounded queue (oldest          the heavy lines, sort by stamp, hand each
                      dropped when full)             to Scene (rerun, at the message's stamp),
    map, landmark_map, scan -> short line per key    then send the batch's high-rate rows
                      (the oldest unread superseded)

Rerun logging is the expensive part, so it never runs in the callback; when the logging thread
cannot keep up, messages are dropped and counted (reported every 10 s of sim time and at stop),
never queued without bound. Goal and Cancel carry no stamp: they are logged at the latest clock.
docs/viz.md has the entities, the maths and the measurements.
"""

from __future__ import annotations

import argparse
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from common import limits
from common import messages as m
from common.runtime import Service, ServiceSpec
from services.viz.config import VizConfig
from services.viz.dynamic import DynamicLayers
from services.viz.scene import Scene, open_recording
from services.viz.serve import RerunServer

HEAVY_SLOTS = {"map": 1, "landmark_map": 1, "scan": 32, "costmap": 1}
"""Large messages wait in a short per-key line of their own, the newest kept: one map (only the
newest matters), and enough scans for a batch at any rtf the stack reaches (5 Hz scans at rtf
60 are 15 per 50 ms batch, 30 when a batch takes as long again to log)."""
REPORT_PERIOD_S = 10.0
WORKER_JOIN_S = 0.5
HANDLER_ERRORS_LOGGED = 5


class VizNode:
    def __init__(self, svc: Service[VizConfig]) -> None:
        self.svc = svc
        cfg = svc.config
        self.server = (RerunServer(cfg.serve_address, cfg.grpc_port, cfg.web_port)
                       if cfg.serve else None)
        self.rec, sinks = open_recording(cfg, server=self.server)
        self.scene = Scene(self.rec, cfg)
        prefix = f"{svc.ns}/"
        self._routes: dict[str, tuple[str, type]] = {}
        for key, cls in svc.keys.message_types().items():
            suffix = key[len(prefix):]
            if suffix in cfg.keys and suffix != "clock":  # the clock arrives via svc.every
                self._routes[key] = (suffix, cls)
        s = self.scene
        self._handlers: dict[str, Callable[[Any, float], None]] = {
            "map": s.on_map, "landmark_map": s.on_landmark_map, "sim/truth": s.on_truth,
            "pose": s.on_pose, "initialpose": s.on_initialpose, "odom": s.on_odom,
            "cmd_vel": s.on_cmd_vel, "scan": s.on_scan, "landmarks": s.on_landmarks,
            "path": s.on_path, "goal": s.on_goal, "goal/cancel": s.on_cancel,
            "nav/status": s.on_nav_status, "sim/collision": s.on_collision,
            "wheels": s.on_wheels,
        }
        self.dynamic = DynamicLayers(self.rec)
        self._handlers.update({"sim/actors": self.dynamic.on_actors,
                               "costmap": self.dynamic.on_costmap,
                               "controller/zones": self.dynamic.on_zones})
        self._queue: deque[tuple[str, Any, float]] = deque()
        self._heavy: dict[str, deque[tuple[Any, float]]] = {
            k: deque(maxlen=n) for k, n in HEAVY_SLOTS.items()}
        self._cond = threading.Condition()
        self._pending_heavy = 0
        self._closing = False
        self._closed = threading.Event()
        self._last_stamp = 0.0
        self.received = self.bad = self.dropped = self.superseded = 0
        self.logged = self.failed = 0
        self._failures_by_key: dict[str, int] = {}
        self._reported: tuple[int, ...] = (0, 0, 0, 0)

        svc.log.info("recording: %s", "; ".join(sinks))
        svc.subscribe_raw(svc.keys.all, self._on_sample)
        svc.every(REPORT_PERIOD_S, self._report)
        self._worker = svc.spawn(self._run_worker, name="viz-log")

    # -- Zenoh side (callback thread, under svc.lock) -------------------------------------------

    def _on_sample(self, key: str, payload: bytes) -> None:
        route = self._routes.get(key)
        if route is None:
            return  # the clock, or a key outside the contract: not ours to draw
        suffix, cls = route
        try:
            msg: Any = m.decode(cls, payload, limits.for_key(key))
            _check(suffix, msg)
        except m.MessageError:
            self.bad += 1
            raise  # the runtime logs one line naming the key and the problem (rate-limited)
        stamp = getattr(msg, "stamp", None)
        if stamp is None:  # Goal, Cancel
            stamp = self.svc.sim_time if self.svc.sim_time is not None else self._last_stamp
        else:
            self._last_stamp = stamp
        self._enqueue(suffix, msg, stamp)

    def _enqueue(self, suffix: str, msg: Any, stamp: float) -> None:
        with self._cond:
            self.received += 1
            line = self._heavy.get(suffix)
            if line is not None:
                if len(line) == line.maxlen:
                    self.superseded += 1
                line.append((msg, stamp))
                self._pending_heavy += 1
            else:
                if len(self._queue) >= self.svc.config.max_queue_len:
                    self._queue.popleft()
                    self.dropped += 1
                self._queue.append((suffix, msg, stamp))
            self._cond.notify()

    # -- logging thread ------------------------------------------------------------------------

    def _fetch_latched(self) -> None:
        """A late joiner still draws the map and the landmarks: `get` the latched keys."""
        keys = self.svc.keys
        for suffix, key, cls in (("map", keys.map, m.OccupancyGrid),
                                 ("landmark_map", keys.landmark_map, m.LandmarkMap)):
            if suffix not in self.svc.config.keys or self.svc.stopping.is_set():
                continue
            msg = self.svc.get(key, cls, timeout_s=1.0)
            if msg is not None:
                with self._cond:
                    if not self._heavy[suffix]:  # a put that arrived meanwhile wins
                        self._heavy[suffix].append((msg, msg.stamp))
                        self._pending_heavy += 1
                        self.received += 1
                    self._cond.notify()

    def _run_worker(self) -> None:
        self._fetch_latched()
        while True:
            with self._cond:
                while not (self._queue or self._pending_heavy or self._closing):
                    self._cond.wait(0.2)
                batch = list(self._queue)
                self._queue.clear()
                heavy = [(k, item) for k, line in self._heavy.items() for item in line]
                for line in self._heavy.values():
                    line.clear()
                self._pending_heavy = 0
                done = self._closing and not batch and not heavy
            if done:
                break
            # In stamp order, so a scan meets the poses of its own instant (the two come
            # through different lines); sort is stable, so equal stamps keep arrival order.
            batch.extend((suffix, msg, stamp) for suffix, (msg, stamp) in heavy)
            batch.sort(key=lambda item: item[2])
            for suffix, msg, stamp in batch:
                self._handle(suffix, msg, stamp)
            self._handle("(batch)", None, 0.0)
            # Let the next batch gather: rerun's per-call cost, not the data, is what costs,
            # so fewer, bigger batches keep up with a faster sim. (Pacing only: what is
            # logged, and at which sim time, never depends on it.)
            self._closed.wait(self.svc.config.batch_period_s)
        self._handle("(stop)", None, 0.0)

    def _handle(self, suffix: str, msg: Any, stamp: float) -> None:
        try:
            if msg is None:  # end of a batch, or of the run: send what the scene buffered
                if suffix == "(stop)":
                    self.scene.flush_waiting()
                self.scene.flush()
                return
            self._handlers[suffix](msg, stamp)
            self.logged += 1
        except Exception:  # a drawing bug must not stop the recording
            self.failed += 1
            n = self._failures_by_key.get(suffix, 0) + 1
            self._failures_by_key[suffix] = n
            if n <= HANDLER_ERRORS_LOGGED:
                self.svc.log.exception("%s/%s: logging to rerun failed", self.svc.ns, suffix)

    # -- reporting and stop --------------------------------------------------------------------

    def _summary(self) -> str:
        with self._cond:
            return (f"received {self.received}, logged {self.logged}, bad {self.bad}, "
                    f"dropped {self.dropped} (queue full), superseded {self.superseded} "
                    f"(map/scan lines full), failed {self.failed}, "
                    f"unplaced {self.scene.counts.get('unplaced', 0)}")

    def _report(self, stamp: float) -> None:
        losses = (self.dropped, self.superseded, self.bad, self.failed)
        if any(losses) and losses != self._reported:  # only when something new was lost
            self._reported = losses
            self.svc.log.info("t=%.1f s: %s", stamp, self._summary())

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._closed.set()
        self._worker.join(timeout=WORKER_JOIN_S)
        try:
            self.rec.flush(timeout_sec=self.svc.config.flush_timeout_s)
        finally:
            self.rec.disconnect()
            if self.server is not None:
                self.server.stop()
        self.svc.log.info("recording closed: %s", self._summary())


def _check(suffix: str, msg: Any) -> None:
    """Semantic checks the codec cannot make; a failure is a MessageError like a bad payload."""
    # (a LaserScan checks its own angles and range limits when it is decoded)
    if suffix == "pose":
        cov = msg.cov
        if not (cov[0, 0] >= 0.0 and cov[1, 1] >= 0.0 and cov[2, 2] >= 0.0):
            raise m.MessageError("PoseWithCovariance.cov: negative variance on the diagonal")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("rerun sinks (any combination; none: save to navstack.rrd)")
    g.add_argument("--save", metavar="FILE.rrd", default=None,
                   help="write the recording to this file (open it with `rerun FILE.rrd`)")
    # `--connect` already names the Zenoh endpoint (every navstack process has it), so the
    # viewer's URL gets its own flag.
    g.add_argument("--viewer", "--rerun-connect", dest="viewer", metavar="URL", nargs="?",
                   const="rerun+http://127.0.0.1:9876/proxy", default=None,
                   help="stream to a running rerun viewer (default URL: %(const)s)")
    g.add_argument("--serve", action="store_true", default=None,
                   help="host a gRPC server and the rerun web viewer (ports from [viz]), on "
                        "loopback unless --serve-address says otherwise")
    g.add_argument("--serve-address", metavar="IP", default=None,
                   help="with --serve: the address to bind to (default 127.0.0.1; 0.0.0.0 is "
                        "every interface, with no authentication)")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"save_path": args.save, "viewer_url": args.viewer, "serve": args.serve,
            "serve_address": args.serve_address}


SPEC = ServiceSpec("viz", VizConfig, VizNode, add_arguments=add_arguments, overrides=overrides,
                   description="Record the navstack to rerun (.rrd file, viewer or web viewer).")
