"""The planner node: goals in, paths and NavStatus out, over Zenoh.

Listens to ``<ns>/map`` (and `get`s it at start), ``<ns>/pose``, ``<ns>/goal``,
``<ns>/goal/cancel``, ``<ns>/nav/status`` and ``<ns>/clock``; publishes ``<ns>/path`` and
``<ns>/nav/status``.

Goal life cycle, as the planner sees it:

* a goal arrives: ``accepted`` at once, and it becomes *the* goal; an older goal that has no
  path yet is ``canceled`` ("preempted"), one whose path is out is left to the controller;
* one worker thread plans, always for the newest request only (a flood of goals leaves it
  planning the last one; a plan in progress is abandoned when a newer goal arrives);
* it ends with ``planned`` (and the Path) or ``rejected`` / ``no_path`` with the reason;
* while the goal is active (until a terminal NavStatus for it appears on ``<ns>/nav/status``
  or a cancel arrives) the planner replans, same goal id, when the map changes or the robot is
  farther than ``replan_distance_m`` from its path;
* a cancel before any path is out is answered ``canceled`` here; after that the controller,
  which owns the motion, publishes it.

Callbacks run under ``svc.lock`` and only record requests; the worker does the slow work
(building the configuration space, searching) outside the lock. Messages are published under
the lock, so they go out in the order the state changed. That is safe although this node
subscribes to ``<ns>/nav/status``, which it also publishes: the runtime's Zenoh threads only
enqueue samples for its executor and never wait for the lock.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from common import messages as m
from common.runtime import Service, ServiceSpec
from services.planner.config import PlannerConfig
from services.planner.core import (PlanCanceled, Planner, PlanningError, StartInObstacle,
                                   StartOutsideMap, distance_to_polyline, warm_up)

MAP_GET_TIMEOUT_S = 1.0


@dataclass
class _Goal:
    goal_id: str
    goal: m.Goal
    generation: int
    poses: np.ndarray | None = None
    """The published path, once there is one."""
    replan_requested: bool = False


@dataclass(frozen=True)
class _Request:
    generation: int
    why: str
    """"" for a new goal; otherwise why it is replanned."""


def _same_grid(a: m.OccupancyGrid, b: m.OccupancyGrid) -> bool:
    return (a.resolution == b.resolution and a.origin_x == b.origin_x
            and a.origin_y == b.origin_y and a.data.shape == b.data.shape
            and np.array_equal(a.data, b.data))


class PlannerNode:
    def __init__(self, svc: Service[PlannerConfig]) -> None:
        self.svc = svc
        self.cfg = svc.config
        keys = svc.keys
        started = time.perf_counter()
        warm_up()  # compile (or load the numba cache) before the service says it is alive
        svc.log.info("search kernels ready in %.2f s", time.perf_counter() - started)

        self.path_pub = svc.publisher(keys.path, reliable=True)
        self.status_pub = svc.publisher(keys.nav_status, reliable=True)
        # State shared with the worker; guarded by svc.lock.
        self.planner: Planner | None = None
        self.new_map: m.OccupancyGrid | None = None
        self.pose: m.PoseWithCovariance | None = None
        self.goal: _Goal | None = None
        self.request: _Request | None = None
        self.generation = 0
        self.goal_count = 0
        self.wake = threading.Event()

        svc.on_clock(lambda _stamp: None)  # keeps svc.sim_time current for output stamps
        svc.subscribe(keys.map, m.OccupancyGrid, self._on_map)
        svc.subscribe(keys.pose, m.PoseWithCovariance, self._on_pose)
        svc.subscribe(keys.goal, m.Goal, self._on_goal)
        svc.subscribe(keys.goal_cancel, m.Cancel, self._on_cancel)
        svc.subscribe(keys.nav_status, m.NavStatus, self._on_status)
        svc.spawn(self._worker, name="planner-worker")

    # -- helpers (call under svc.lock) ---------------------------------------------------------

    def _stamp(self) -> float:
        stamps = [s for s in (self.svc.sim_time, self.pose.stamp if self.pose else None)
                  if s is not None]
        return max(stamps) if stamps else 0.0

    def _status(self, goal_id: str, state: str, reason: str = "",
                distance_m: float = 0.0) -> None:
        self.status_pub.put(m.NavStatus(
            stamp=self._stamp(), goal_id=goal_id, state=state, reason=reason,
            distance_remaining=distance_m))

    def _end(self, state: str, reason: str) -> None:
        """End the current goal with a terminal state of the planner's own."""
        assert self.goal is not None
        self._status(self.goal.goal_id, state, reason)
        self.goal = None
        self.request = None
        self.generation += 1

    def _ask(self, why: str) -> None:
        assert self.goal is not None
        self.request = _Request(self.goal.generation, why)
        self.wake.set()

    # -- callbacks -----------------------------------------------------------------------------

    def _on_map(self, grid: m.OccupancyGrid) -> None:
        current = self.planner.grid if self.planner is not None else None
        if current is not None and self.new_map is None and _same_grid(current, grid):
            return
        self.new_map = grid
        self.wake.set()

    def _on_pose(self, pose: m.PoseWithCovariance) -> None:
        self.pose = pose
        g = self.goal
        if g is None or g.poses is None or g.replan_requested or self.request is not None:
            return
        off_m = distance_to_polyline(g.poses, pose.x, pose.y)
        if off_m > self.cfg.replan_distance_m:
            g.replan_requested = True
            self._ask(f"the robot is {off_m:.2f} m from its path")

    def _on_goal(self, goal: m.Goal) -> None:
        self.goal_count += 1
        goal_id = goal.id or f"g{self.goal_count}"
        old = self.goal
        self._status(goal_id, "accepted")
        if old is not None and old.poses is None:
            self._status(old.goal_id, "canceled", f"preempted by goal {goal_id}")
        self.generation += 1
        self.goal = _Goal(goal_id, goal, self.generation)
        self._ask("")

    def _on_cancel(self, cancel: m.Cancel) -> None:
        g = self.goal
        if g is None or (cancel.id is not None and cancel.id != g.goal_id):
            self.svc.log.info("%s: no active goal%s to cancel", self.svc.keys.goal_cancel,
                              f" with id {cancel.id!r}" if cancel.id is not None else "")
            return
        if g.poses is None:
            self._end("canceled", "canceled before a path was planned")
        else:  # the controller follows this path and reports the cancel itself
            self.goal = None
            self.request = None
            self.generation += 1
        self.svc.log.info("goal %s canceled", g.goal_id)

    def _on_status(self, status: m.NavStatus) -> None:
        g = self.goal
        if g is not None and status.goal_id == g.goal_id and status.state in m.TERMINAL_STATES:
            self.goal = None
            self.request = None
            self.generation += 1

    # -- threads -------------------------------------------------------------------------------

    def _worker(self) -> None:
        svc = self.svc
        waiting_since: float | None = None
        last_wait_log = -1e9
        while not svc.stopping.is_set():
            with svc.lock:
                have_map = self.planner is not None or self.new_map is not None
            if not have_map:
                grid = svc.get(svc.keys.map, m.OccupancyGrid, timeout_s=MAP_GET_TIMEOUT_S)
                with svc.lock:
                    if grid is not None and self.new_map is None and self.planner is None:
                        self.new_map = grid
                    have_map = self.new_map is not None
                if not have_map:
                    now = time.monotonic()
                    waiting_since = waiting_since or now
                    if now - last_wait_log >= self.cfg.map_wait_log_s:
                        svc.log.info("waiting for a map on %s (%.0f s so far)", svc.keys.map,
                                     now - waiting_since)
                        last_wait_log = now
            else:
                self.wake.wait(0.2)
            self.wake.clear()
            if svc.stopping.is_set():
                break
            self._take_map()
            self._serve()

    def _take_map(self) -> None:
        svc = self.svc
        with svc.lock:
            grid, self.new_map = self.new_map, None
        if grid is None:
            return
        started = time.perf_counter()
        try:
            planner = Planner(grid, self.cfg)
        except ValueError as exc:
            svc.log.warning("%s: map dropped: %s", svc.keys.map, exc)
            return
        svc.log.info("map %d x %d at %.3f m/cell: configuration space ready in %.0f ms "
                     "(%d of %d cells traversable)", grid.width, grid.height, grid.resolution,
                     (time.perf_counter() - started) * 1e3, int((~planner.blocked).sum()),
                     planner.blocked.size)
        with svc.lock:
            replace = self.planner is not None
            self.planner = planner
            g = self.goal
            if replace and g is not None and g.poses is not None:
                self._ask("the map changed")

    def _serve(self) -> None:
        svc = self.svc
        with svc.lock:
            req, self.request = self.request, None
            g, planner, pose = self.goal, self.planner, self.pose
            if req is None or g is None or g.generation != req.generation:
                return
            if planner is None:
                self._reject(g, "no map yet: nothing answered on "
                                f"{svc.keys.map}; start the sim (or mapping), then resend the goal")
                return
            if pose is None:
                self._reject(g, f"no robot pose yet on {svc.keys.pose}: start localization "
                                "(or publish a pose), then resend the goal")
                return
        generation = req.generation
        started = time.perf_counter()
        try:
            result = planner.plan((pose.x, pose.y), (g.goal.x, g.goal.y), g.goal.planner,
                                  g.goal.heuristic,
                                  elapsed_s=lambda: time.perf_counter() - started,
                                  cancelled=lambda: self.generation != generation)
        except PlanCanceled:
            return  # a newer goal or a cancel took over; it has been answered already
        except PlanningError as exc:
            with svc.lock:
                if self.goal is g and self.generation == generation:
                    replan = bool(req.why)
                    if replan and isinstance(exc, (StartOutsideMap, StartInObstacle)):
                        state = "no_path"
                    else:
                        state = exc.state
                    reason = f"replanning ({req.why}) failed: {exc}" if replan else str(exc)
                    svc.log.info("%s: goal %s %s: %s", svc.keys.goal, g.goal_id, state, reason)
                    self._end(state, reason)
            return
        with svc.lock:
            if self.goal is not g or self.generation != generation:
                return
            self.path_pub.put(m.Path(
                stamp=self._stamp(), goal_id=g.goal_id, poses=result.poses,
                planner=result.planner, heuristic=result.heuristic, expanded=result.expanded,
                plan_ms=result.plan_ms, length=result.length_m, cost=result.cost_m,
                goal_theta=g.goal.theta))
            g.poses = result.poses
            g.replan_requested = False
            notes = []
            if result.goal_snap_m > 0:
                notes.append(f"goal snapped {result.goal_snap_m:.2f} m to free space")
            if result.start_snap_m > 0:
                notes.append(f"start snapped {result.start_snap_m:.2f} m to free space")
            if req.why:
                notes.insert(0, f"replanned: {req.why}")
            self._status(g.goal_id, "planned", "; ".join(notes), result.length_m)
            svc.log.info("goal %s planned: %s/%s, %.2f m, %d cells expanded in %.1f ms%s",
                         g.goal_id, result.planner, result.heuristic, result.length_m,
                         result.expanded, result.plan_ms,
                         f" ({'; '.join(notes)})" if notes else "")

    def _reject(self, g: _Goal, reason: str) -> None:
        self.svc.log.info("%s: goal %s rejected: %s", self.svc.keys.goal, g.goal_id, reason)
        self._end("rejected", reason)


SPEC = ServiceSpec("planner", PlannerConfig, PlannerNode,
                   description="A*/Dijkstra global planner: goals in, paths and NavStatus out.")
