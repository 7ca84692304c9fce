"""The controller server: follows `<ns>/path`, runs `<ns>/controller/behavior`, drives
`<ns>/cmd_vel`.

Inputs: `<ns>/path` (Path: the one to follow now; an empty `poses` means stop and drop it),
`<ns>/controller/behavior` (Behavior: spin, backup, wait, or stop), `<ns>/pose`
(PoseWithCovariance), `<ns>/scan` (LaserScan) and `<ns>/clock`.
Outputs: `<ns>/cmd_vel` (Twist, every 1/rate_hz of sim time while active, a zero Twist on every
stop), `<ns>/controller/state` (FollowState, on each change and at state_rate_hz while not
idle) and `<ns>/controller/zones` (MonitorZones, the collision monitor's zones for viz: at most
5 Hz while following a path, only when they moved; an empty one when it stops; zones.py).

The controller holds no goal: the navigator owns goals and tells it what to do. It follows one
thing at a time, a path or a behavior, and reports on it with that message's goal_id:

* a Path with the goal_id being followed replaces the path without a stop (progress kept);
  another goal_id starts over; either one ends a running behavior;
* a Behavior preempts the path; `stop` stops the robot and drops everything (idle);
* FollowState: `following` / `rotating` while driving a path, `blocked` while the way ahead is
  blocked (stopped, checking every tick, never giving up on its own), `recovering` while a
  behavior runs, then once `succeeded` (end of the path, or the behavior done) or `failed`
  with the reason (no progress, pose outage, behavior impossible), then `idle`.

The algorithms are in `core.py` (the checks every follower makes, around the registered
algorithm of `[controller] algorithm`), `rpp.py` and `behaviors.py`; this module keeps the
latest inputs and calls them on the clock. Scan returns are kept in the map frame (through the
pose at reception) and brought back into the robot frame at each tick, so the robot's motion
since the scan is accounted for. The lidar is taken to sit at the robot's centre (as in the sim).
"""

from __future__ import annotations

import math

import numpy as np

from common import messages as m
from common.messages import BehaviorKind, FollowPhase
from common.runtime import Service, ServiceSpec
from services.controller.behaviors import BehaviorRunner
from services.controller.collision_monitor import moving_returns
from services.controller.config import ControllerConfig
from services.controller.core import (BLOCKED, NO_POSE, POSE_AHEAD_LIMIT_S, Command,
                                      PathFollower, rotate_points, scan_to_points)
from services.controller.zones import ZoneReporter, outlines

IDLE = FollowPhase.IDLE.value
ENDED = (FollowPhase.SUCCEEDED.value, FollowPhase.FAILED.value)


def _pose_tuple(pose: m.PoseWithCovariance) -> tuple[float, float, float]:
    return (pose.x, pose.y, pose.theta)


class ControllerNode:
    def __init__(self, svc: Service[ControllerConfig]) -> None:
        self.svc = svc
        self.cfg = svc.config
        self.log = svc.log
        self.follower = PathFollower(self.cfg)
        self.behaviors = BehaviorRunner(self.cfg)
        self.activity = IDLE
        """"path", "behavior" or idle."""
        self.goal_id = ""
        self.started_s = 0.0
        self.pose: m.PoseWithCovariance | None = None
        self.scan_world: np.ndarray | None = None  # returns in the map frame
        self.scan_robot: np.ndarray | None = None  # ... or in the robot frame when no pose yet
        self.scan_stamp = -math.inf
        self.movers_world = np.zeros((0, 4))
        """Returns that moved between the last two scans: x, y, vx, vy in the map frame."""
        self.reported: tuple[str, str] | None = None
        """(goal_id, state) of the last FollowState sent."""
        self.next_state_s = -math.inf
        self.last_mode = ""
        self.moving = False  # the last Twist sent was not zero
        k = svc.keys
        self.cmd_pub = svc.publisher(k.cmd_vel)
        self.state_pub = svc.publisher(k.controller_state, reliable=True)
        self.zones_pub = svc.publisher(k.controller_zones)
        self.zones = ZoneReporter()
        svc.subscribe(k.path, m.Path, self.on_path)
        svc.subscribe(k.behavior, m.Behavior, self.on_behavior)
        svc.subscribe(k.pose, m.PoseWithCovariance, self.on_pose)
        svc.subscribe(k.scan, m.LaserScan, self.on_scan)
        svc.every(self.cfg.period_s, self.tick)
        svc.on_clock(self.watchdog)
        self.log.info("path follower: %s", self.cfg.algorithm)

    # -- helpers ---------------------------------------------------------------------------------

    def now(self) -> float:
        if self.svc.sim_time is not None:
            return self.svc.sim_time
        return self.pose.stamp if self.pose is not None else 0.0

    def publish_zero(self) -> None:
        self.cmd_pub.put(m.Twist(stamp=self.now(), v=0.0, w=0.0))
        self.moving = False

    def report(self, state: str, reason: str = "", distance_remaining: float = 0.0,
               stamp: float | None = None, force: bool = False) -> None:
        """FollowState on a change of (goal_id, state), and at state_rate_hz while not idle."""
        stamp = self.now() if stamp is None else stamp
        key = (self.goal_id, state)
        periodic = state != IDLE and stamp + 1e-9 >= self.next_state_s
        if not (force or key != self.reported or periodic):
            return
        self.state_pub.put(m.FollowState(stamp=stamp, goal_id=self.goal_id, state=state,
                                         reason=reason,
                                         distance_remaining=float(distance_remaining)))
        self.reported = key
        self.next_state_s = stamp + 1.0 / self.cfg.state_rate_hz

    def drop_all(self) -> None:
        gone = self.zones.stopped(self.now(), self.goal_id)
        if gone is not None:
            self.zones_pub.put(gone)
        self.follower.clear()
        self.behaviors.clear()
        self.activity = IDLE
        self.last_mode = ""

    def end(self, state: str, reason: str, distance_remaining: float = 0.0,
            stamp: float | None = None) -> None:
        """Report the end of what was running (succeeded / failed), then idle."""
        self.publish_zero()
        what = self.activity
        self.drop_all()
        self.report(state, reason, distance_remaining, stamp, force=True)
        self.report(IDLE, "", 0.0, stamp)
        log = self.log.warning if state == FollowPhase.FAILED else self.log.info
        log("%s for goal %s: %s after %.1f s%s", what, self.goal_id, state,
            self.now() - self.started_s, f" ({reason})" if reason else "")

    def pose_at(self, stamp: float) -> tuple[float, float, float] | None:
        """The robot's pose at sim time `stamp`: the latest estimate, carried on to `stamp`
        with the path follower's commands since its stamp (`core.extrapolate_pose`, as the
        follower steers). A scan placed in the map at an estimate that lags it (a loaded
        machine at a high rtf: 0.26 s of sim time, seen in issue 13's benchmark) is turned by
        the robot's own turn since, and its near returns seem to move: false movers that held
        the robot. A behavior's commands are not the follower's: then the estimate as it is."""
        pose = self.pose
        if pose is None:
            return None
        xyt = _pose_tuple(pose)
        if self.activity != "path" or not 0.0 < stamp - pose.stamp <= self.cfg.pose_timeout_s:
            return xyt
        return self.follower.pose_at(xyt, pose.stamp, stamp)

    def scan_points(self, stamp: float, at: tuple[float, float, float] | None
                    ) -> np.ndarray | None:
        """The latest scan's returns in the robot frame at pose `at`, or None if too old."""
        if stamp - self.scan_stamp > self.cfg.scan_timeout_s:
            return None
        if self.scan_world is None or at is None:
            return self.scan_robot
        return rotate_points(self.scan_world - at[:2], at[2])

    def movers(self, stamp: float, at: tuple[float, float, float] | None) -> np.ndarray | None:
        """The moving returns carried on to `stamp` at their velocity, in the robot frame at
        pose `at`."""
        if at is None or len(self.movers_world) == 0 or \
                stamp - self.scan_stamp > self.cfg.scan_timeout_s:
            return None
        pos, vel = self.movers_world[:, :2], self.movers_world[:, 2:]
        ahead = max(0.0, stamp - self.scan_stamp)
        where = rotate_points(pos + vel * ahead - at[:2], at[2])
        moving = rotate_points(vel, at[2])
        assert where is not None and moving is not None  # (None only for None in)
        return np.hstack((where, moving))

    # -- inputs ----------------------------------------------------------------------------------

    def on_pose(self, msg: m.PoseWithCovariance) -> None:
        self.pose = msg

    def on_scan(self, msg: m.LaserScan) -> None:
        pts = scan_to_points(msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max,
                             msg.ranges, self.cfg.scan_median_window)
        before, before_s = self.scan_world, self.scan_stamp
        self.scan_stamp = msg.stamp
        at = self.pose_at(msg.stamp)
        if at is None:
            self.scan_world, self.scan_robot = None, pts
            self.movers_world = np.zeros((0, 4))
            return
        world = rotate_points(pts, -at[2])  # the robot frame at `at`, turned to the map's
        assert world is not None  # (None only for None in)
        self.scan_robot, self.scan_world = None, world + at[:2]
        self.movers_world = moving_returns(self.scan_world, before, msg.stamp - before_s,
                                           at[:2], self.follower.monitor.config)

    def on_path(self, msg: m.Path) -> None:
        if len(msg.poses) == 0:
            self.stop(msg.goal_id, "an empty path: stop")
            return
        same = self.activity == "path" and msg.goal_id == self.goal_id
        if self.activity == "behavior":
            self.log.info("behavior %s for goal %s ended by a new path", self.behaviors.kind,
                          self.goal_id)
            self.behaviors.clear()
        self.follower.set_path(np.array(msg.poses), msg.goal_theta, keep_progress=same)
        path = self.follower.path
        assert path is not None
        if not same:
            self.started_s = self.now()
        self.goal_id = msg.goal_id
        self.activity = "path"
        self.log.info("goal %s: %s %d poses, %.2f m, to (%.2f, %.2f)%s", msg.goal_id,
                      "new path:" if same else "following", len(msg.poses), path.length,
                      path.goal[0], path.goal[1],
                      "" if msg.goal_theta is None else f" heading {msg.goal_theta:.2f} rad")
        if not same:
            self.report(FollowPhase.FOLLOWING, "", path.length, force=True)

    def on_behavior(self, msg: m.Behavior) -> None:
        if msg.kind == BehaviorKind.STOP:
            self.stop(msg.goal_id, "stop requested")
            return
        self.follower.clear()
        self.goal_id = msg.goal_id
        self.started_s = self.now()
        refused = self.behaviors.start(msg.kind, msg.amount)
        self.activity = "behavior"
        # first, a refusal too: the navigator matches the end that follows to this behavior
        self.report(FollowPhase.RECOVERING, msg.started, force=True)
        if refused is not None:
            self.end(FollowPhase.FAILED, refused)
            return
        self.log.info("goal %s: behavior %s %g", msg.goal_id, msg.kind, msg.amount)

    def stop(self, goal_id: str, why: str) -> None:
        """Stop the robot at once and drop the path and any behavior: idle."""
        was = self.activity
        self.publish_zero()
        self.drop_all()
        self.goal_id = goal_id
        self.report(IDLE, why, force=True)
        self.log.info("goal %s: stopped (%s)%s", goal_id, why,
                      "" if was != IDLE else "; nothing was running")

    # -- the control tick ------------------------------------------------------------------------

    def watchdog(self, stamp: float) -> None:
        """On every clock message (100 Hz), not only every tick: stop as soon as the pose goes
        stale, so the robot halts within pose_timeout_s plus one clock period."""
        if not self.moving or self.activity == IDLE:
            return
        pose = self.pose
        age = math.inf if pose is None else stamp - pose.stamp
        if not -POSE_AHEAD_LIMIT_S <= age <= self.cfg.pose_timeout_s:
            self.tick(stamp)

    def tick(self, stamp: float) -> None:
        if self.activity == IDLE:
            return
        pose = self.pose
        runner = self.follower if self.activity == "path" else self.behaviors
        try:
            at = self.pose_at(stamp)
            args = (None if pose is None else _pose_tuple(pose), stamp,
                    self.scan_points(stamp, at), None if pose is None else pose.stamp)
            lost = math.isfinite(self.scan_stamp) and stamp - self.scan_stamp > \
                self.cfg.scan_timeout_s
            movers = self.movers(stamp, at)
            cmd: Command = (self.follower.compute(*args, scan_lost=lost, movers_robot_frame=movers)
                            if runner is self.follower
                            else runner.compute(*args, movers_robot_frame=movers))
        except Exception as exc:  # never drive on with the last command after a bug
            key = self.svc.keys.path if runner is self.follower else self.svc.keys.behavior
            self.log.exception("%s: goal %s: the %s failed", key, self.goal_id,
                               "path follower" if runner is self.follower else "behavior")
            self.end(FollowPhase.FAILED, f"controller error: {type(exc).__name__}: {exc}",
                     stamp=stamp)
            return
        self.moving = cmd.v != 0.0 or cmd.w != 0.0
        # A command that moves the robot is as old as the pose it steers by, as PX4's lockstep
        # pairs an actuator output with the sensor data it answers: the sim's lockstep and its
        # cmd_vel watchdog age it from there, so a dead localization stops the robot in sim
        # time whatever this process's lag (docs/controller.md). A stop is stamped when decided.
        self.cmd_pub.put(m.Twist(stamp=min(stamp, pose.stamp) if self.moving and pose is not None
                                 else stamp, v=cmd.v, w=cmd.w))
        if cmd.state in ENDED:
            self.end(cmd.state, cmd.reason, cmd.distance_remaining, stamp)
            return
        if cmd.mode != self.last_mode and cmd.mode in (BLOCKED, NO_POSE):
            self.log.warning("goal %s: stopped: %s", self.goal_id, cmd.reason)
        elif self.last_mode in (BLOCKED, NO_POSE) and cmd.mode != self.last_mode:
            self.log.info("goal %s: resumed (%s)", self.goal_id, cmd.mode)
        self.last_mode = cmd.mode
        self.report(cmd.state, cmd.reason, cmd.distance_remaining, stamp)
        if runner is self.follower and pose is not None and self.cfg.collision_monitor:
            self.publish_zones(stamp, cmd.v, _pose_tuple(pose))

    def publish_zones(self, stamp: float, v_mps: float, pose: tuple[float, float, float]
                      ) -> None:
        """The collision monitor's zones at the commanded speed (its own geometry)."""
        follower = self.follower
        if follower.path is None or not self.zones.due(stamp):
            return  # (drawn at 5 Hz at most, not on every control tick)
        zones = follower.monitor.zone_outlines(v_mps, follower._path_ahead(follower.path, pose))
        verdict = follower.last_monitor
        msg = self.zones.following(stamp, self.goal_id, *outlines(zones, pose),
                                   verdict.zone if verdict is not None else "")
        if msg is not None:
            self.zones_pub.put(msg)

    def close(self) -> None:
        """On shutdown: never leave the robot driving; say why what was running ended."""
        with self.svc.lock:
            if self.activity != IDLE:
                self.end(FollowPhase.FAILED, "controller stopped")
            else:
                self.publish_zero()


SPEC = ServiceSpec("controller", ControllerConfig, ControllerNode, description=__doc__)
