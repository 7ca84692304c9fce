"""The controller's core: what every path follower needs, around a registered algorithm.

`PathFollower` follows one path at a time with the algorithm the profile names
(``[controller] algorithm``, from `services.controller.registry`; "rpp", regulated pure pursuit,
is in `rpp.py`) and keeps, outside that algorithm, every check a controller must make (as Nav2's
controller server does around its plugin):

* stale pose: a pose older than ``pose_timeout_s`` (sim time) gives a zero command at once, and
  ``failed`` ("no pose from localization for ... s") after ``pose_outage_timeout_s``;
* latency: a pose stamped before the tick (a lagging localization) is carried forward to the
  tick's stamp with the commands sent since (`extrapolate_pose`);
* progress along the path: the robot's projection, forward only, and the distance remaining;
* the goal: stop translating within ``goal_stop_distance_m`` (or once past the goal, or blocked,
  within ``goal_tolerance_m``), turn in place to ``goal_theta`` when the path has one, then
  ``succeeded``;
* no progress: ``failed`` unless the robot moves ``progress_distance_m`` within
  ``progress_timeout_s`` (the window restarts after a pose outage or an obstacle);
* collision: returns inside the footprint extended by ``stop_margin_m`` in the direction the
  algorithm wants to drive stop the robot at once and report ``blocked``, for as long as it
  lasts (turning in place is always allowed for a round robot); the follower never gives up
  because of an obstacle: the navigator decides (replan, recover, or end the goal);
* limits: |dv| <= a_max dt and |dw| <= alpha_max dt from the previous command (safety stops are
  immediate, not acceleration-limited).

Pure: numpy only; time enters as the ``stamp`` of each call.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from common.geometry import wrap_angle
from common.messages import FollowPhase
from services.controller import registry
from services.controller.collision_monitor import (CollisionMonitor, MonitorResult,
                                                   mover_reason, time_to_contact,
                                                   path_ahead_in_robot_frame)
from services.controller.config import ControllerConfig
from services.controller.obstacles import (collision_imminent, forward_clearance,
                                           rotate_points, scan_to_points)
from services.controller.path import PolylinePath, lookahead_point
from services.controller.registry import Controller, TrackingInput

__all__ = [
    "Command", "PathFollower", "FOLLOWING", "ROTATING", "BLOCKED_STATE", "SUCCEEDED", "FAILED",
    "IDLE", "BLOCKED", "NO_PROGRESS", "NO_POSE", "POSE_AHEAD_LIMIT_S", "rotate_to_heading",
    "limit_acceleration", "extrapolate_pose", "PolylinePath", "lookahead_point",
    "scan_to_points", "forward_clearance", "collision_imminent", "rotate_points",
]

# Command.state: the FollowState vocabulary.
FOLLOWING = FollowPhase.FOLLOWING.value
ROTATING = FollowPhase.ROTATING.value
BLOCKED_STATE = FollowPhase.BLOCKED.value
SUCCEEDED = FollowPhase.SUCCEEDED.value
FAILED = FollowPhase.FAILED.value
IDLE = FollowPhase.IDLE.value
ACTIVE_STATES = frozenset({FOLLOWING, ROTATING, BLOCKED_STATE})
"""States in which the follower still holds its path."""

# Failure and stop names (Command.failure / Command.mode); the reason text says the numbers.
BLOCKED = "blocked"
NO_PROGRESS = "no_progress"
NO_POSE = "no_pose"

_EPS = 1e-9

POSE_AHEAD_LIMIT_S = 1.0
"""A pose stamped ahead of the clock is fresh (our clock messages are merely late), unless by
more than this: then it is from before a sim restart."""


@dataclass(frozen=True)
class Command:
    """One control output: the Twist to send and the follower's state (a FollowPhase).

    `mode` says what the follower is doing (track, rotate, align, blocked, no_pose, stopped,
    idle); `failure` names the failure when `state` is failed.
    """

    v: float
    w: float
    state: str
    reason: str = ""
    distance_remaining: float = 0.0
    mode: str = "idle"
    failure: str = ""

    @property
    def active(self) -> bool:
        return self.state in ACTIVE_STATES


# --------------------------------------------------------------------------------------------
# Maths every controller shares
# --------------------------------------------------------------------------------------------


def rotate_to_heading(angle_error_rad: float, cfg: ControllerConfig) -> float:
    """Angular speed to turn in place by `angle_error_rad` without overshoot.

    |w| = min(w_max, sqrt(2 * 0.8 alpha_max |e|), k |e|): the square root is the speed from which
    the angular acceleration limit (with a 20 % reserve for the discrete control) still stops the
    turn at e = 0; the proportional term settles the last few degrees.
    """
    e = abs(angle_error_rad)
    w = min(cfg.robot.max_angular_radps,
            math.sqrt(2.0 * 0.8 * cfg.robot.max_angular_accel_radps2 * e),
            cfg.rotate_gain_per_s * e)
    return math.copysign(w, angle_error_rad)


def limit_acceleration(v: float, w: float, v_prev: float, w_prev: float, dt_s: float,
                       cfg: ControllerConfig) -> tuple[float, float]:
    """Clamp (v, w) to within a_max * dt and alpha_max * dt of the previous command."""
    dv = cfg.robot.max_linear_accel_mps2 * dt_s
    dw = cfg.robot.max_angular_accel_radps2 * dt_s
    return (min(max(v, v_prev - dv), v_prev + dv), min(max(w, w_prev - dw), w_prev + dw))


def extrapolate_pose(pose_xytheta: tuple[float, float, float], pose_stamp: float,
                     stamp: float, commands: list[tuple[float, float, float]]
                     ) -> tuple[float, float, float]:
    """Carry a pose estimated at `pose_stamp` forward to `stamp` with the commands sent since.

    `commands` are (stamp, v, w), ascending; each holds until the next. Over a piece of
    duration dt at (v, w) the unicycle moves on an arc (exact integration):

        x += v dt cos(theta + w dt / 2) sinc(w dt / 2),  likewise y with sin,  theta += w dt

    Localization that lags the clock (CPU load at a high real-time factor) otherwise makes the
    controller steer on where the robot was: in-place turns at up to 2.84 rad/s overshoot, and
    the final heading is judged on an old estimate.
    """
    x, y, th = pose_xytheta
    if stamp <= pose_stamp or not commands:
        return x, y, th
    for i, (t_i, v, w) in enumerate(commands):
        t_next = commands[i + 1][0] if i + 1 < len(commands) else stamp
        t0, t1 = max(t_i, pose_stamp), min(t_next, stamp)
        if t1 <= t0:
            continue
        dt = t1 - t0
        half = 0.5 * w * dt
        sinc = math.sin(half) / half if abs(half) > 1e-9 else 1.0
        x += v * dt * math.cos(th + half) * sinc
        y += v * dt * math.sin(th + half) * sinc
        th = wrap_angle(th + w * dt)
    return x, y, th


# --------------------------------------------------------------------------------------------
# The follower
# --------------------------------------------------------------------------------------------


class PathFollower:
    """Follows one path at a time: `set_path`, then `compute` on every control tick.

    `compute(pose, stamp, scan_points, pose_stamp)` returns the Command for sim time `stamp`;
    acceleration limits apply from the previous command over the dt between stamps. A terminal
    command (succeeded / failed) leaves the follower idle.
    """

    def __init__(self, config: ControllerConfig, algorithm: Controller | None = None) -> None:
        self.cfg = config
        self.algorithm = (algorithm if algorithm is not None
                          else registry.create(config.algorithm, config))
        self.path: PolylinePath | None = None
        self.goal_theta: float | None = None
        self.monitor = CollisionMonitor(config.monitor_config())
        self.last_monitor: MonitorResult | None = None
        """The collision monitor's last verdict."""
        self._reset_motion()
        self._reset_goal_timers()

    # -- lifecycle ------------------------------------------------------------------------------

    @property
    def active(self) -> bool:
        return self.path is not None

    def set_path(self, poses: np.ndarray, goal_theta: float | None = None,
                 keep_progress: bool = False) -> None:
        """Follow `poses` ([n, 2] world x, y) to its last point, then align to `goal_theta`.

        `keep_progress` (a new path for the same goal) keeps the progress timer and the current
        velocity, so replanning can neither hide a stall nor jerk the robot.
        """
        self.path = PolylinePath(poses)
        self.goal_theta = None if goal_theta is None else wrap_angle(goal_theta)
        self._s = 0.0
        self._xy_reached = False
        self.algorithm.set_path(self.path, keep_progress)
        if not keep_progress:
            self._reset_motion()
            self._reset_goal_timers()

    def clear(self) -> None:
        """Drop the path (stop, preemption): the follower is idle."""
        self.path = None
        self.goal_theta = None
        self.algorithm.reset()
        self._reset_motion()
        self._reset_goal_timers()

    def _reset_motion(self) -> None:
        self._v_prev = 0.0
        self._w_prev = 0.0
        self._sent: deque[tuple[float, float, float]] = deque()  # (stamp, v, w) recently sent
        self._s = 0.0
        self._xy_reached = False

    def _reset_goal_timers(self) -> None:
        self._last_stamp: float | None = None
        self._progress_ref: tuple[float, float] | None = None
        self._progress_t = 0.0
        self._stop_zone_s: float | None = None
        """When the collision monitor last saw a return in its stop zone (monitor_resume_s)."""
        self._outage_since: float | None = None
        self._started_s: float | None = None
        """Stamp of the first compute for this goal's path: an outage counts from then at most."""
        self._remaining = math.inf

    # -- helpers ---------------------------------------------------------------------------------

    def _path_ahead(self, path: PolylinePath, pose: tuple[float, float, float]) -> np.ndarray:
        """The path from the robot's progress on, in the robot frame (collision monitor)."""
        here, _ = path.point_at(self._s)
        ahead = path.points[path.cum > self._s]
        return path_ahead_in_robot_frame(np.vstack((here, ahead)), pose)

    def _dt(self, stamp: float) -> float:
        """dt since the last compute; a clock that jumped back (sim restart) re-arms the timers."""
        last = self._last_stamp
        self._last_stamp = stamp
        if last is None:
            return self.cfg.period_s
        dt = stamp - last
        if dt < -_EPS:
            self._progress_ref = None
            self._outage_since = None
            return self.cfg.period_s
        return min(dt, 1.0)

    def _finish(self, state: str, reason: str = "", failure: str = "") -> Command:
        remaining = 0.0 if state == SUCCEEDED else self._remaining
        self.clear()
        return Command(0.0, 0.0, state, reason, remaining if math.isfinite(remaining) else 0.0,
                       "stopped", failure)

    def pose_at(self, pose_xytheta: tuple[float, float, float], pose_stamp: float,
                stamp: float) -> tuple[float, float, float]:
        """`pose_xytheta` (estimated at `pose_stamp`) carried on to `stamp` with the commands
        sent since (`extrapolate_pose`): where `compute` steers from."""
        return extrapolate_pose(pose_xytheta, pose_stamp, stamp, list(self._sent))

    def _remember(self, stamp: float, v: float, w: float) -> None:
        """Keep the commands of the last pose_timeout_s, for `extrapolate_pose`."""
        sent = self._sent
        if sent and stamp < sent[-1][0]:
            sent.clear()  # the clock went back
        sent.append((stamp, v, w))
        while len(sent) > 1 and sent[1][0] <= stamp - self.cfg.pose_timeout_s - 0.1:
            sent.popleft()

    def _stop(self, reason: str, mode: str, state: str = FOLLOWING) -> Command:
        """An immediate zero command while the path stays active."""
        self._v_prev = 0.0
        self._w_prev = 0.0
        if self._last_stamp is not None:
            self._remember(self._last_stamp, 0.0, 0.0)
        remaining = self._remaining if math.isfinite(self._remaining) else 0.0
        return Command(0.0, 0.0, state, reason, remaining, mode)

    def _command(self, v: float, w: float, dt: float, mode: str, reason: str = "",
                 state: str = FOLLOWING) -> Command:
        v, w = limit_acceleration(v, w, self._v_prev, self._w_prev, dt, self.cfg)
        self._v_prev, self._w_prev = v, w
        if self._last_stamp is not None:
            self._remember(self._last_stamp, v, w)
        return Command(v, w, state, reason, self._remaining, mode)

    # -- the control step ------------------------------------------------------------------------

    def compute(self, pose_xytheta: tuple[float, float, float] | None, stamp: float,
                scan_points_robot_frame: np.ndarray | None = None,
                pose_stamp: float | None = None, scan_lost: bool = False,
                movers_robot_frame: np.ndarray | None = None) -> Command:
        """The command at sim time `stamp` for the robot at `pose_xytheta` (map frame).

        `scan_lost`: the lidar was seen but its last scan is older than `scan_timeout_s`; with
        the collision monitor on, the robot does not translate blind (Nav2's collision monitor
        stops on a source timeout): it stops and reports ``blocked`` until scans come back.

        `pose_stamp` is when the pose was estimated (None: at `stamp`); a missing pose or one
        older than `pose_timeout_s` gives a zero command, and `failed` after
        `pose_outage_timeout_s`. `scan_points_robot_frame` ([k, 2], or None when no recent scan)
        drives the proximity slow-down and the collision stop; `movers_robot_frame` ([k, 4]:
        x, y, vx, vy of the returns that moved between the last two scans) the stop for what
        is about to walk into the footprint (`time_to_contact`).
        """
        cfg = self.cfg
        if self.path is None:
            return Command(0.0, 0.0, IDLE)
        dt = self._dt(stamp)
        if self._started_s is None or stamp < self._started_s:
            self._started_s = stamp

        # Pose watchdog (sim time).
        age = math.inf if pose_xytheta is None else (
            0.0 if pose_stamp is None else stamp - pose_stamp)
        if pose_xytheta is None or not (-POSE_AHEAD_LIMIT_S <= age <= cfg.pose_timeout_s):
            if self._outage_since is None:
                # Since the last pose, but never before this path began: a path that arrives
                # during an outage gets the whole pose_outage_timeout_s.
                since = (pose_stamp if pose_stamp is not None and 0.0 <= age < math.inf
                         else stamp)
                self._outage_since = max(since, self._started_s)
            outage = stamp - self._outage_since
            self._progress_ref = None  # an outage is not a stall: restart the progress window
            if outage >= cfg.pose_outage_timeout_s:
                return self._finish(FAILED, f"no pose from localization for {outage:.1f} s",
                                    NO_POSE)
            return self._stop(f"waiting for a fresh pose (none for {outage:.2f} s)", NO_POSE)
        self._outage_since = None
        if pose_stamp is not None and age > 0.0:
            pose_xytheta = extrapolate_pose(pose_xytheta, pose_stamp, stamp, list(self._sent))

        x, y, th = pose_xytheta
        p = np.array([x, y], dtype=float)
        path = self.path
        goal = path.goal

        # Where are we on the path?
        window = cfg.projection_window_m + cfg.robot.max_linear_mps * 2.0
        self._s, _ = path.project(p, self._s, window)
        d_goal = float(np.hypot(*(goal - p)))
        self._remaining = max(path.length - self._s, d_goal)

        # Goal: stop translating when close, or within the tolerance and past the goal or with
        # the way ahead blocked (a goal near a wall); then align, then succeed.
        blocked_ahead, _ = collision_imminent(scan_points_robot_frame, 1.0, cfg)
        u = path.final_direction()
        passed = u is not None and float((p - goal) @ u) >= 0.0
        if not self._xy_reached:
            if d_goal <= cfg.goal_stop_distance_m or (
                    (passed or blocked_ahead) and d_goal <= cfg.goal_tolerance_m):
                self._xy_reached = True
        elif d_goal > cfg.goal_tolerance_m:
            self._xy_reached = False  # the estimate moved away (EKF correction): go back
        if self._xy_reached:
            self._remaining = d_goal
            if self.goal_theta is None:
                return self._finish(SUCCEEDED)
            err = wrap_angle(self.goal_theta - th)
            if abs(err) <= cfg.yaw_stop_tolerance_rad:
                return self._finish(SUCCEEDED)
            return self._command(0.0, rotate_to_heading(err, cfg), dt, "align",
                                 "aligning to the goal heading", ROTATING)

        # Progress watchdog: 0.2 m within 10 s (sim time).
        if self._progress_ref is None or math.hypot(x - self._progress_ref[0],
                                                    y - self._progress_ref[1]) \
                >= cfg.progress_distance_m:
            self._progress_ref = (x, y)
            self._progress_t = stamp
        elif stamp - self._progress_t >= cfg.progress_timeout_s:
            moved = math.hypot(x - self._progress_ref[0], y - self._progress_ref[1])
            return self._finish(FAILED, f"no progress: moved {moved:.2f} m in "
                                f"{stamp - self._progress_t:.1f} s", NO_PROGRESS)

        # The algorithm proposes; the collision check disposes.
        proposal = self.algorithm.compute(TrackingInput(
            pose=(x, y, th), stamp=stamp, path=path, progress_m=self._s,
            remaining_m=self._remaining, velocity=(self._v_prev, self._w_prev),
            scan_points=scan_points_robot_frame))
        if not (math.isfinite(proposal.v) and math.isfinite(proposal.w)):
            raise ValueError(f"controller {cfg.algorithm!r} proposed v={proposal.v}, "
                             f"w={proposal.w}")
        if proposal.v != 0.0 and cfg.collision_monitor and scan_lost:
            self._progress_ref = None  # waiting for the lidar is not a stall
            return self._stop(f"blocked: no scan within {cfg.scan_timeout_s:g} s (the "
                              "collision monitor cannot see)", BLOCKED, BLOCKED_STATE)
        if proposal.v != 0.0 and cfg.collision_monitor:
            verdict = self.monitor.check(scan_points_robot_frame, proposal.v,
                                         self._path_ahead(path, (x, y, th)), proposal.w)
            self.last_monitor = verdict
            if verdict.scale == 0.0:
                self._progress_ref = None  # waiting for an obstacle is not a stall
                self._stop_zone_s = stamp
                return self._stop(f"blocked: {verdict.reason}", BLOCKED, BLOCKED_STATE)
            contact_s = time_to_contact(movers_robot_frame, proposal.v, self.monitor.config)
            if contact_s <= self.monitor.config.approach_horizon_s:
                self._progress_ref = None
                self._stop_zone_s = stamp
                return self._stop(f"blocked: {mover_reason(contact_s, proposal.v)}", BLOCKED,
                                  BLOCKED_STATE)
            if self._stop_zone_s is not None:
                if 0.0 <= stamp - self._stop_zone_s < cfg.monitor_resume_s:
                    self._progress_ref = None
                    return self._stop("blocked: the stop zone cleared "
                                      f"{stamp - self._stop_zone_s:.2f} s ago (resuming after "
                                      f"{cfg.monitor_resume_s:g} s)", BLOCKED, BLOCKED_STATE)
                self._stop_zone_s = None
            cap = min(verdict.scale * cfg.robot.max_linear_mps, verdict.v_cap_mps)
            if abs(proposal.v) > cap:
                # the same curvature, slower (as Nav2's collision monitor scales the twist): w
                # kept with v capped would turn tighter than the arc the monitor checked
                proposal = replace(proposal, v=math.copysign(cap, proposal.v),
                                   w=proposal.w * cap / abs(proposal.v))
        elif proposal.v != 0.0:
            blocked, clearance = collision_imminent(scan_points_robot_frame,
                                                    math.copysign(1.0, proposal.v), cfg)
            if blocked:
                self._progress_ref = None  # waiting for an obstacle is not a stall
                where = "ahead of" if proposal.v > 0 else "behind"
                return self._stop(f"blocked: obstacle {max(clearance, 0.0):.2f} m {where} the "
                                  "footprint", BLOCKED, BLOCKED_STATE)
        if proposal.rotating:
            return self._command(proposal.v, proposal.w, dt, "rotate", proposal.reason,
                                 ROTATING)
        return self._command(proposal.v, proposal.w, dt, "track", proposal.reason)
