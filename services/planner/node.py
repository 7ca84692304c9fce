"""The planner server: a queryable that answers PlanRequests with Paths, and the costmap.

Listens to ``<ns>/map`` (and `get`s it at start), ``<ns>/pose``, ``<ns>/scan`` and
``<ns>/clock``; answers ``<ns>/planner/plan`` and ``<ns>/planner/clear`` (queryables) and
publishes ``<ns>/costmap`` (also answered to a `get`, so a late joiner has it at once).

Obstacle layer (``planner.obstacle_layer``, services/planner/costmap.py): every scan marks and
clears a layered costmap at the pose nearest its stamp (under svc.lock: well under a
millisecond on a house-sized map, the incremental window), which is what ``<ns>/costmap``
shows. The windows the scans changed are gathered (their bounding box) and taken into the
search grid before the next plan (`Planner.apply_window`: the window's configuration space
copied, components relabelled; with a clearance cost the Planner is rebuilt whole), not per
scan and never as a rebuild of the map. ``<ns>/planner/clear`` empties the layer the same way.
A new map starts a new costmap that carries the old one's marks over by world coordinates
(`Costmap.carry_marks`: where the new grid covers them, unless the new map shows an obstacle
there).

The planner holds no goal state: the navigator owns every goal and asks for a plan when it wants
one (first plan, replanning, next leg of a via goal). A `get` on ``<ns>/planner/plan`` carries an
encoded PlanRequest and gets exactly one reply:

* ok: an encoded Path (goal_id echoed, goal_theta from the request, planner, heuristic, cells
  expanded, plan_ms, length, cost);
* error (``query.reply_err``): an encoded PlanFailure, ``rejected`` for a request that cannot be
  used (undecodable, non-finite or huge coordinates, start or goal outside the map or inside an
  obstacle beyond the snap tolerance, an unknown planner or heuristic, no map or no pose yet) or
  ``no_path`` (none exists, or the time limit passed); the reason says which and what to do.

Threads: Zenoh's threads only enqueue a query (a `zenoh.Query` may be answered from any thread,
and is finalised when dropped, which the worker does after replying); one worker thread builds
the configuration space when the map changes and answers the queries in arrival order, so a
plan always runs on the newest map and never on a Zenoh thread. Any exception while answering
is logged with the goal id and answered as a PlanFailure; the worker goes on with the next. The
worker is the node's `run()`: if it ever ended on its own, the service would exit non-zero (and
be restarted by the launcher) rather than stay alive without answering.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import replace

import numpy as np
import zenoh

from common import limits
from common import messages as m
from common.runtime import Service, ServiceSpec
from services.planner.config import PlannerConfig
from services.planner.costmap import Costmap, CostmapConfig
from services.planner.core import (PlanCanceled, Planner, PlanningError, PlanResult, Window,
                                   warm_up)

MAP_GET_TIMEOUT_S = 1.0
MAX_PENDING_QUERIES = 64
"""Queries waiting for the worker beyond this are refused at once ("busy")."""
CLEAR_NOTHING = ("obstacle layer: nothing to clear (it is off, planner.obstacle_layer = false, "
                 "or there is no map yet)")
POSE_HISTORY = 64
"""Poses kept to place a scan (1.3 s at 50 Hz)."""
SCAN_POSE_MAX_DT_S = 0.1
"""A scan whose nearest pose is farther than this in time is not used."""


def _same_grid(a: m.OccupancyGrid, b: m.OccupancyGrid) -> bool:
    return (a.resolution == b.resolution and a.origin_x == b.origin_x
            and a.origin_y == b.origin_y and a.data.shape == b.data.shape
            and np.array_equal(a.data, b.data))


def _union(a: Window | None, b: Window | None) -> Window | None:
    """The bounding box of two windows (None: no window)."""
    if a is None or b is None:
        return a if b is None else b
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def _goal_id_of(payload: bytes) -> str:
    """Best effort: the goal_id of a PlanRequest that did not decode ("" when none)."""
    try:  # within the key's caps: a hostile request must not balloon here either
        obj = limits.unpack_msgpack(payload, limits.KEY_LIMITS["planner/plan"])
    except limits.PayloadError:
        return ""
    goal_id = obj.get("goal_id") if isinstance(obj, dict) else None
    return goal_id[:200] if isinstance(goal_id, str) else ""


class PlannerNode:
    def __init__(self, svc: Service[PlannerConfig]) -> None:
        self.svc = svc
        self.cfg = svc.config
        keys = svc.keys
        started = time.perf_counter()
        warm_up()  # compile (or load the numba cache) before the service says it is alive
        svc.log.info("search kernels ready in %.2f s", time.perf_counter() - started)

        self.costmap_pub = svc.publisher(keys.costmap, reliable=True)
        # Shared with the worker; guarded by svc.lock.
        self.planner: Planner | None = None
        self.new_map: m.OccupancyGrid | None = None
        self.layer: Costmap | None = None
        """The layered costmap of the current map (planner.obstacle_layer), fed by scans."""
        self.pending_window: Window | None = None
        """Cells of the layer changed since the search grid took them (their bounding box)."""
        self.poses: deque[m.PoseWithCovariance] = deque(maxlen=POSE_HISTORY)
        self.pose: m.PoseWithCovariance | None = None
        self.costmap: m.OccupancyGrid | None = None
        self.costmap_dirty = False
        self.costmap_sent_at: float | None = None
        # Queries handed over by Zenoh's threads; guarded by self.pending_lock.
        self.pending: deque[tuple[str, zenoh.Query]] = deque()
        self.pending_lock = threading.Lock()
        self.wake = threading.Event()

        svc.on_clock(self._on_clock)
        svc.subscribe(keys.map, m.OccupancyGrid, self._on_map)
        svc.subscribe(keys.pose, m.PoseWithCovariance, self._on_pose)
        if self.cfg.obstacle_layer:
            svc.subscribe(keys.scan, m.LaserScan, self._on_scan)
        self.queryables = [
            svc.session.declare_queryable(keys.costmap, self._answer_costmap),
            svc.session.declare_queryable(keys.plan, lambda q: self._enqueue("plan", q)),
            svc.session.declare_queryable(keys.planner_clear, lambda q: self._enqueue("clear", q)),
        ]
        svc.listens += [f"{keys.plan} (queryable)", f"{keys.planner_clear} (queryable)"]
        svc.spawn(self._fetch_map, name="planner-map")

    def run(self) -> None:
        """The worker (the runtime's main loop: should it ever end while the service is not
        stopping, the process exits non-zero and the launcher restarts it, never deaf)."""
        self._worker()

    # -- Zenoh threads ---------------------------------------------------------------------------

    def _enqueue(self, kind: str, query: zenoh.Query) -> None:
        try:
            if self.svc.stopping.is_set():
                query.drop()
                return
            with self.pending_lock:
                busy = len(self.pending) >= MAX_PENDING_QUERIES
                if not busy:
                    self.pending.append((kind, query))
            if busy:
                self.svc.log.warning("%s: %d queries waiting; refusing one", query.key_expr,
                                     MAX_PENDING_QUERIES)
                self._fail(query, _goal_id_of(self._payload(query)), m.PlanFailureState.NO_PATH,
                           f"planner busy: {MAX_PENDING_QUERIES} requests already waiting; "
                           "ask again later")
                return
            self.wake.set()
        except Exception:
            self.svc.log.exception("%s: could not take a query", self.svc.keys.plan)

    def _answer_costmap(self, query: zenoh.Query) -> None:
        """The latest costmap to a late joiner, straight from Zenoh's thread: it reads one
        reference (replaced, never mutated) and takes no lock, so it can never wait on a
        worker that publishes under svc.lock."""
        try:
            costmap = self.costmap
            if costmap is not None:
                query.reply(self.svc.keys.costmap, m.encode(costmap))
        except Exception:
            self.svc.log.exception("%s: answering a get failed", self.svc.keys.costmap)

    # -- callbacks (executor thread, under svc.lock) ---------------------------------------------

    def _on_map(self, grid: m.OccupancyGrid) -> None:
        current = self.planner.grid if self.planner is not None else None
        if current is not None and self.new_map is None and _same_grid(current, grid):
            return
        self.new_map = grid
        self.wake.set()

    def _on_pose(self, pose: m.PoseWithCovariance) -> None:
        self.pose = pose
        self.poses.append(pose)

    def _on_scan(self, scan: m.LaserScan) -> None:
        """Mark and clear the obstacle layer with a scan, at the pose nearest its stamp."""
        if self.layer is None or not self.poses:
            return
        pose = min(self.poses, key=lambda p: abs(p.stamp - scan.stamp))
        if abs(pose.stamp - scan.stamp) > SCAN_POSE_MAX_DT_S:
            return
        window = self.layer.on_scan(scan, (pose.x, pose.y, pose.theta))
        if window is not None:
            self.pending_window = _union(self.pending_window, window)
            self.costmap_dirty = True

    def _on_clock(self, stamp: float) -> None:
        self._publish_costmap(stamp)

    def _publish_costmap(self, stamp: float | None) -> None:
        """Publish a changed costmap: the first at once, then at most every costmap_period_s."""
        if self.costmap is None or not self.costmap_dirty:
            return
        sent = self.costmap_sent_at
        if sent is not None and (stamp is None or stamp < sent + self.cfg.costmap_period_s):
            return
        if self.layer is not None:  # a new grid object: the queryable reads it without a lock
            self.costmap = self.layer.grid()
        self.costmap = replace(self.costmap, stamp=stamp if stamp is not None else 0.0)
        self.costmap_pub.put(self.costmap)
        self.costmap_dirty = False
        self.costmap_sent_at = stamp if stamp is not None else -1e9

    # -- threads ---------------------------------------------------------------------------------

    def _fetch_map(self) -> None:
        """`get` the map until one arrives (a map published before the planner started)."""
        svc = self.svc
        waiting_since = time.monotonic()
        last_log = -1e9
        while not svc.stopping.is_set():
            with svc.lock:
                if self.planner is not None or self.new_map is not None:
                    return
            grid = svc.get(svc.keys.map, m.OccupancyGrid, timeout_s=MAP_GET_TIMEOUT_S)
            with svc.lock:
                if grid is not None:
                    if self.new_map is None and self.planner is None:
                        self.new_map = grid
                        self.wake.set()
                    return
            now = time.monotonic()
            if now - last_log >= self.cfg.map_wait_log_s:
                svc.log.info("waiting for a map on %s (%.0f s so far)", svc.keys.map,
                             now - waiting_since)
                last_log = now
            svc.stopping.wait(0.2)

    def _worker(self) -> None:
        svc = self.svc
        while not svc.stopping.is_set():
            self.wake.wait(0.2)
            self.wake.clear()
            try:
                self._take_map()
            except Exception:
                svc.log.exception("%s: building the configuration space failed", svc.keys.map)
            while not svc.stopping.is_set():
                with self.pending_lock:
                    if not self.pending:
                        break
                    kind, query = self.pending.popleft()
                try:
                    if kind == "plan":
                        self._answer_plan(query)
                    else:
                        self._answer_clear(query)
                except Exception:  # _answer_* answer their own failures; this is the last net
                    svc.log.exception("%s: answering a query failed", query.key_expr)
                finally:
                    query.drop()
                if self.new_map is not None:
                    self._take_map()  # later queries plan on the newest map

    def _take_map(self) -> None:
        """Build the configuration space of the newest map, and its costmap with the old
        costmap's marks carried over (the next plan takes them into the search grid)."""
        svc = self.svc
        with svc.lock:
            grid, self.new_map = self.new_map, None
        if grid is None:
            return
        started = time.perf_counter()
        layer = None
        if self.cfg.obstacle_layer:
            layer = Costmap(grid, CostmapConfig.for_planner(
                self.cfg, self.cfg.costmap_reach_m, persist_s=self.cfg.obstacle_persist_s))
        try:
            planner = Planner(grid, self.cfg)
        except ValueError as exc:
            svc.log.warning("%s: map dropped: %s", svc.keys.map, exc)
            return
        with svc.lock:
            carried = None
            if layer is not None and self.layer is not None:
                carried = layer.carry_marks(self.layer)  # the latest marks, under the lock
            self.planner = planner
            if layer is not None:
                self.layer = layer
            self.pending_window = carried
            self.costmap = layer.grid() if layer is not None else planner.costmap_grid()
            self.costmap_dirty = True
            self._publish_costmap(svc.sim_time)
            marks = int(layer.obstacle.sum()) if carried is not None and layer is not None else 0
        svc.log.info(
            "map %d x %d at %.3f m/cell: configuration space ready in %.0f ms "
            "(%d of %d cells traversable)%s", grid.width, grid.height, grid.resolution,
            (time.perf_counter() - started) * 1e3, int((~planner.blocked).sum()),
            planner.blocked.size,
            f"; {marks} obstacle-layer marks carried over" if marks else "")

    # -- answers (worker thread) -----------------------------------------------------------------

    @staticmethod
    def _payload(query: zenoh.Query) -> bytes:
        return query.payload.to_bytes() if query.payload is not None else b""

    def _fail(self, query: zenoh.Query, goal_id: str, state: str, reason: str,
              cause: str = m.PlanFailureCause.STATIC) -> None:
        query.reply_err(m.encode(m.PlanFailure(goal_id=goal_id, state=str(state),
                                               reason=reason, cause=str(cause))))

    def _stamp(self) -> float:
        stamps = [s for s in (self.svc.sim_time, self.pose.stamp if self.pose else None)
                  if s is not None]
        return max(stamps) if stamps else 0.0

    def _answer_plan(self, query: zenoh.Query) -> None:
        svc = self.svc
        payload = self._payload(query)
        goal_id = _goal_id_of(payload)
        try:
            try:
                req = m.decode(m.PlanRequest, payload, limits.for_key(svc.keys.plan))
            except m.MessageError as exc:
                reason = f"undecodable PlanRequest on {svc.keys.plan}: {exc}"
                svc.log.info("goal %s rejected: %s", goal_id or "?", reason)
                self._fail(query, goal_id, m.PlanFailureState.REJECTED, reason)
                return
            goal_id = req.goal_id
            self._refresh_obstacles()
            with svc.lock:
                planner, pose = self.planner, self.pose
            if planner is None:
                self._reject(query, goal_id, f"no map yet: nothing answered on {svc.keys.map}; "
                                             "start the sim (or mapping), then ask again",
                             m.PlanFailureCause.NOT_READY)
                return
            if req.start is not None:
                start = (req.start[0], req.start[1])
            elif pose is not None:
                start = (pose.x, pose.y)
            else:
                self._reject(query, goal_id, f"no pose yet on {svc.keys.pose}: start "
                                             "localization, or send the start in the request",
                             m.PlanFailureCause.NOT_READY)
                return
            began = time.perf_counter()
            result = planner.plan(start, (req.goal[0], req.goal[1]), req.planner, req.heuristic,
                                  elapsed_s=lambda: time.perf_counter() - began,
                                  cancelled=svc.stopping.is_set)
        except PlanCanceled:
            self._fail(query, goal_id, m.PlanFailureState.NO_PATH, "the planner is stopping",
                       m.PlanFailureCause.NOT_READY)
            return
        except PlanningError as exc:
            svc.log.info("goal %s %s: %s%s", goal_id, exc.state, exc,
                         " (the obstacle layer's doing)"
                         if exc.cause == m.PlanFailureCause.OBSTACLES else "")
            self._fail(query, goal_id, exc.state, str(exc), exc.cause)
            return
        except Exception as exc:
            svc.log.exception("goal %s: planning failed", goal_id or "?")
            self._fail(query, goal_id, m.PlanFailureState.NO_PATH,
                       f"the planner failed on this request ({type(exc).__name__}: {exc}); "
                       "it is logged, and the planner goes on serving",
                       m.PlanFailureCause.UNKNOWN)
            return
        query.reply(svc.keys.plan, m.encode(self._path(goal_id, req.goal[2], result)))
        notes = []
        if result.goal_snap_m > 0:
            notes.append(f"goal snapped {result.goal_snap_m:.2f} m to free space")
        if result.start_snap_m > 0:
            notes.append(f"start snapped {result.start_snap_m:.2f} m to free space")
        svc.log.info("goal %s planned: %s/%s, %.2f m, %d cells expanded in %.1f ms%s",
                     goal_id, result.planner, result.heuristic, result.length_m,
                     result.expanded, result.plan_ms, f" ({'; '.join(notes)})" if notes else "")

    def _path(self, goal_id: str, goal_theta: float | None, result: PlanResult) -> m.Path:
        with self.svc.lock:
            stamp = self._stamp()
        return m.Path(stamp=stamp, goal_id=goal_id, poses=result.poses, planner=result.planner,
                      heuristic=result.heuristic, expanded=result.expanded,
                      plan_ms=result.plan_ms, length=result.length_m, cost=result.cost_m,
                      goal_theta=goal_theta)

    def _reject(self, query: zenoh.Query, goal_id: str, reason: str,
                cause: str = m.PlanFailureCause.STATIC) -> None:
        self.svc.log.info("goal %s rejected: %s", goal_id, reason)
        self._fail(query, goal_id, m.PlanFailureState.REJECTED, reason, cause)

    def _refresh_obstacles(self) -> None:
        """Before a plan (worker thread): take the layer's cells changed since the last plan
        into the search grid (`Planner.apply_window`); with a clearance cost, rebuild it."""
        svc = self.svc
        started = time.perf_counter()
        rebuild: np.ndarray | None = None
        with svc.lock:
            window, self.pending_window = self.pending_window, None
            planner, layer = self.planner, self.layer
            if window is None or planner is None or layer is None:
                return
            if planner.use_penalty:
                rebuild = layer.obstacle_mask()
            else:
                r0, c0, r1, c1 = window
                planner.apply_window(window, layer.passable()[r0:r1, c0:c1],
                                     layer.obstacle[r0:r1, c0:c1] != 0,
                                     layer.clearance_m_in(window))
        if rebuild is not None:
            new = Planner(planner.grid, self.cfg, rebuild)
            new.static_labels = planner.static_labels
            with svc.lock:
                if self.planner is planner:
                    self.planner = new
        svc.log.debug("obstacle layer: window %s into the search grid in %.1f ms (%s)", window,
                      (time.perf_counter() - started) * 1e3,
                      "rebuilt: clearance cost" if rebuild is not None else "in place")

    def _answer_clear(self, query: zenoh.Query) -> None:
        svc = self.svc
        with svc.lock:
            layer = self.layer
            window = layer.clear() if layer is not None else None
            if window is not None:
                self.costmap_dirty = True
                self.pending_window = _union(self.pending_window, window)
        if window is not None:
            text = "obstacle layer cleared"
        elif layer is not None:
            text = "obstacle layer: nothing to clear (it is empty)"
        else:
            text = CLEAR_NOTHING
        svc.log.info("%s: %s", svc.keys.planner_clear, text)
        query.reply(svc.keys.planner_clear, text.encode())

    def close(self) -> None:
        for q in self.queryables:
            try:
                q.undeclare()
            except Exception:
                pass
        with self.pending_lock:
            pending, self.pending = list(self.pending), deque()
        for _, query in pending:
            query.drop()


SPEC = ServiceSpec("planner", PlannerConfig, PlannerNode,
                   description="Planner server: PlanRequests in (a queryable), Paths and the "
                               "costmap out; A*, Dijkstra and any registered algorithm.")
