"""controller: follows `<ns>/path` with regulated pure pursuit, publishing `<ns>/cmd_vel`.

Inputs: `<ns>/path` (Path), `<ns>/pose` (PoseWithCovariance), `<ns>/scan` (LaserScan),
`<ns>/goal` (a new goal preempts the active one), `<ns>/goal/cancel` (Cancel), `<ns>/clock`, and
`<ns>/nav/status` (a `no_path` or `rejected` from the planner for the active goal, after a
failed replan, stops the robot and ends the goal).
Outputs: `<ns>/cmd_vel` (Twist, every 1/rate_hz of sim time while a path is active, a zero Twist
on every stop) and `<ns>/nav/status` (NavStatus `following` at status_rate_hz, then exactly one
of `succeeded`, `failed` with the reason, or `canceled`).

The algorithm is in `core.py`; this module only keeps the latest inputs and calls it on the
clock. Scan returns are kept in the map frame (through the pose at reception) and brought back
into the robot frame at each tick, so the robot's motion since the scan is accounted for. The
lidar is taken to sit at the robot's centre (as in the sim).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from common import messages as m
from common.runtime import Service, ServiceSpec
from services.controller.config import ControllerConfig
from services.controller.core import (FAILED, FOLLOWING, POSE_AHEAD_LIMIT_S, SUCCEEDED,
                                      Command, PathFollower, scan_to_points)

ENDED_GOALS_KEPT = 64
"""How many ended goal ids are remembered, to ignore a late Path for a canceled goal."""


def _pose_tuple(pose: m.PoseWithCovariance) -> tuple[float, float, float]:
    return (pose.x, pose.y, pose.theta)


class ControllerNode:
    def __init__(self, svc: Service[ControllerConfig]) -> None:
        self.svc = svc
        self.cfg = svc.config
        self.log = svc.log
        self.follower = PathFollower(self.cfg)
        self.goal_id: str | None = None
        self.goal_started_s = 0.0
        self.pose: m.PoseWithCovariance | None = None
        self.scan_world: np.ndarray | None = None  # returns in the map frame
        self.scan_robot: np.ndarray | None = None  # ... or in the robot frame when no pose yet
        self.scan_stamp = -math.inf
        self.ended: deque[str] = deque(maxlen=ENDED_GOALS_KEPT)
        self.next_status_s = 0.0
        self.last_mode = ""
        self.moving = False  # the last Twist sent was not zero
        k = svc.keys
        self.cmd_pub = svc.publisher(k.cmd_vel)
        self.status_pub = svc.publisher(k.nav_status, reliable=True)
        svc.subscribe(k.path, m.Path, self.on_path)
        svc.subscribe(k.pose, m.PoseWithCovariance, self.on_pose)
        svc.subscribe(k.scan, m.LaserScan, self.on_scan)
        svc.subscribe(k.goal, m.Goal, self.on_goal)
        svc.subscribe(k.goal_cancel, m.Cancel, self.on_cancel)
        svc.subscribe(k.nav_status, m.NavStatus, self.on_status)
        svc.every(self.cfg.period_s, self.tick)
        svc.on_clock(self.watchdog)

    # -- helpers ---------------------------------------------------------------------------------

    def now(self) -> float:
        if self.svc.sim_time is not None:
            return self.svc.sim_time
        return self.pose.stamp if self.pose is not None else 0.0

    def publish_zero(self) -> None:
        self.cmd_pub.put(m.Twist(stamp=self.now(), v=0.0, w=0.0))
        self.moving = False

    def publish_status(self, state: str, reason: str = "", distance_remaining: float = 0.0
                       ) -> None:
        assert self.goal_id is not None
        self.status_pub.put(m.NavStatus(stamp=self.now(), goal_id=self.goal_id, state=state,
                                        reason=reason,
                                        distance_remaining=float(distance_remaining)))

    def end_goal(self, state: str, reason: str = "", distance_remaining: float = 0.0) -> None:
        """Stop the robot and publish the one terminal status of the active goal."""
        assert self.goal_id is not None
        self.publish_zero()
        self.publish_status(state, reason, distance_remaining)
        took = self.now() - self.goal_started_s
        log = self.log.warning if state == FAILED else self.log.info
        log("goal %s: %s after %.1f s%s", self.goal_id, state, took,
            f" ({reason})" if reason else "")
        self.forget_goal()

    def forget_goal(self) -> None:
        """Drop the active goal (its end status is already out) and remember it has ended."""
        assert self.goal_id is not None
        self.ended.append(self.goal_id)
        self.goal_id = None
        self.last_mode = ""
        self.follower.clear()

    def scan_points(self, stamp: float, pose: m.PoseWithCovariance | None) -> np.ndarray | None:
        """The latest scan's returns in the current robot frame, or None if too old."""
        if stamp - self.scan_stamp > self.cfg.scan_timeout_s:
            return None
        if self.scan_world is None or pose is None:
            return self.scan_robot
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        d = self.scan_world - (pose.x, pose.y)
        return np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))

    # -- inputs ----------------------------------------------------------------------------------

    def on_pose(self, msg: m.PoseWithCovariance) -> None:
        self.pose = msg

    def on_scan(self, msg: m.LaserScan) -> None:
        if msg.angle_increment == 0.0 or not 0.0 <= msg.range_min < msg.range_max:
            # Raised as MessageError: the runtime drops it with one line naming the key.
            raise m.MessageError(f"LaserScan: angle_increment {msg.angle_increment} and range "
                                 f"[{msg.range_min}, {msg.range_max}] do not describe a scan")
        pts = scan_to_points(msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max,
                             msg.ranges, self.cfg.scan_median_window)
        self.scan_stamp = msg.stamp
        if self.pose is None:
            self.scan_world, self.scan_robot = None, pts
            return
        c, s = math.cos(self.pose.theta), math.sin(self.pose.theta)
        self.scan_robot = None
        self.scan_world = np.column_stack((self.pose.x + c * pts[:, 0] - s * pts[:, 1],
                                           self.pose.y + s * pts[:, 0] + c * pts[:, 1]))

    def on_status(self, msg: m.NavStatus) -> None:
        """A goal the planner ends (a replan found no path, the robot left the map) stops here
        too: the planner's `no_path` / `rejected` is the goal's one terminal status."""
        if msg.goal_id != self.goal_id or msg.state not in ("no_path", "rejected"):
            return
        self.publish_zero()
        self.log.warning("goal %s: stopped: the planner says %s%s", msg.goal_id, msg.state,
                         f" ({msg.reason})" if msg.reason else "")
        self.forget_goal()

    def on_path(self, msg: m.Path) -> None:
        if len(msg.poses) == 0:
            raise m.MessageError(f"Path for goal {msg.goal_id!r}: no poses")
        if msg.goal_id in self.ended:
            self.log.info("%s: ignoring a path for goal %s, which has ended", self.svc.keys.path,
                          msg.goal_id)
            return
        if msg.goal_id == self.goal_id:
            self.follower.set_path(np.array(msg.poses), msg.goal_theta, keep_progress=True)
            self.log.info("goal %s: replanned, %d poses, %.2f m", msg.goal_id, len(msg.poses),
                          self.follower.path.length if self.follower.path else 0.0)
            return
        if self.goal_id is not None:
            self.end_goal("canceled", f"preempted by goal {msg.goal_id}")
        self.goal_id = msg.goal_id
        self.goal_started_s = self.now()
        self.follower.set_path(np.array(msg.poses), msg.goal_theta)
        path = self.follower.path
        assert path is not None
        self.log.info("goal %s: following %d poses, %.2f m, to (%.2f, %.2f)%s", msg.goal_id,
                      len(msg.poses), path.length, path.goal[0], path.goal[1],
                      "" if msg.goal_theta is None else f" heading {msg.goal_theta:.2f} rad")
        self.publish_status(FOLLOWING, "", path.length)
        self.next_status_s = self.now() + 1.0 / self.cfg.status_rate_hz

    def on_goal(self, msg: m.Goal) -> None:
        if msg.id is not None:
            if msg.id == self.goal_id:
                return  # the active goal sent again: the planner's new path will replace ours
            if msg.id in self.ended:
                self.ended.remove(msg.id)  # an id reused for a new goal
        if self.goal_id is not None:
            self.end_goal("canceled", "preempted by a new goal")

    def on_cancel(self, msg: m.Cancel) -> None:
        if self.goal_id is None:
            if msg.id is not None and msg.id not in self.ended:
                self.ended.append(msg.id)  # a late Path for it must not start the robot
            return
        if msg.id is not None and msg.id != self.goal_id:
            self.log.info("%s: cancel for goal %s ignored: the active goal is %s",
                          self.svc.keys.goal_cancel, msg.id, self.goal_id)
            return
        self.end_goal("canceled", "canceled on request", self.follower_remaining())

    def follower_remaining(self) -> float:
        path, pose = self.follower.path, self.pose
        if path is None or pose is None:
            return 0.0
        return float(math.hypot(path.goal[0] - pose.x, path.goal[1] - pose.y))

    # -- the control tick ------------------------------------------------------------------------

    def watchdog(self, stamp: float) -> None:
        """On every clock message (100 Hz), not only every tick: stop as soon as the pose goes
        stale, so the robot halts within pose_timeout_s plus one clock period."""
        if not self.moving or self.goal_id is None:
            return
        pose = self.pose
        age = math.inf if pose is None else stamp - pose.stamp
        if not -POSE_AHEAD_LIMIT_S <= age <= self.cfg.pose_timeout_s:
            self.tick(stamp)

    def tick(self, stamp: float) -> None:
        if self.goal_id is None or not self.follower.active:
            return
        pose = self.pose
        cmd: Command = self.follower.compute(
            None if pose is None else _pose_tuple(pose), stamp, self.scan_points(stamp, pose),
            None if pose is None else pose.stamp)
        self.cmd_pub.put(m.Twist(stamp=stamp, v=cmd.v, w=cmd.w))
        self.moving = cmd.v != 0.0 or cmd.w != 0.0
        if cmd.state in (SUCCEEDED, FAILED):
            self.end_goal(cmd.state, cmd.reason, cmd.distance_remaining)
            return
        if cmd.mode != self.last_mode and cmd.mode in ("blocked", "no_pose"):
            self.log.warning("goal %s: stopped: %s", self.goal_id, cmd.reason)
        elif self.last_mode in ("blocked", "no_pose") and cmd.mode != self.last_mode:
            self.log.info("goal %s: resumed (%s)", self.goal_id, cmd.mode)
        self.last_mode = cmd.mode
        if stamp + 1e-9 >= self.next_status_s:
            self.publish_status(FOLLOWING, cmd.reason, cmd.distance_remaining)
            self.next_status_s += 1.0 / self.cfg.status_rate_hz
            if self.next_status_s <= stamp:
                self.next_status_s = stamp + 1.0 / self.cfg.status_rate_hz

    def close(self) -> None:
        """On shutdown: never leave the robot driving, and end the goal with a reason."""
        with self.svc.lock:
            if self.goal_id is not None:
                self.end_goal(FAILED, "controller stopped", self.follower_remaining())


SPEC = ServiceSpec("controller", ControllerConfig, ControllerNode, description=__doc__)
