"""Regulated pure pursuit: the path follower of the controller, as plain numpy.

This module holds the regulation maths and `PathFollower`; the path geometry is in `path.py`,
the scan and obstacle geometry in `obstacles.py` (both re-exported here).

The algorithm follows Nav2's Regulated Pure Pursuit controller (Macenski, Singh, Martin, Gines,
"Regulated Pure Pursuit for Robot Path Tracking", Autonomous Robots 47, 2023), on top of the
classic pure pursuit of Coulter ("Implementation of the Pure Pursuit Path Tracking Algorithm",
CMU-RI-TR-92-01, 1992).

Pure pursuit. The robot at pose (x, y, theta) chases a *carrot*: the point where the circle of
radius L (the lookahead) around the robot leaves the path, ahead of the robot's projection on the
path. With the carrot at (x_c, y_c) in the robot frame, the circular arc through the robot
tangent to its heading and through the carrot has curvature

    kappa = 2 * y_c / (x_c^2 + y_c^2)                                           (1)

and a unicycle follows it with w = v * kappa.

Regulation (what makes it "regulated"):

* velocity-scaled lookahead: L = clamp(|v| * t_L, L_min, L_max), short (tight tracking) when
  slow, longer (smooth) when fast;
* curvature heuristic: on tight arcs, radius r = 1/|kappa| below r_min, v <- v * r / r_min, so
  the robot slows into corners instead of cutting them;
* approach scaling: over the last d_a of the path, v <- v * sqrt(d_remaining / d_a) (floored),
  a constant deceleration, so it arrives slowly and stops precisely;
* proximity scaling: scan returns in the corridor ahead that the footprint would touch after
  c metres of travel give v <- v_max * (c - margin) / (d_o - margin) (floored), so it slows near
  obstacles;
* rotate to heading: when the carrot is more than 45 deg off the heading, turn in place
  (w only) until it is nearly ahead, then drive; at the goal, turn in place to the goal heading;
* limits: |v| <= v_max, |w| <= w_max (v reduced to keep the curvature), and acceleration limits
  |dv| <= a_max * dt, |dw| <= alpha_max * dt from the previous command (dt between stamps).

Corners (a navstack addition). The planner's paths are a few straight segments whose vertices
graze inflated obstacles on the inside of the turn, where plain pure pursuit cuts across by
5-12 cm. So the carrot never passes the next *corner* (a vertex of the Douglas-Peucker simplified
path turning by more than 20 deg) until the robot is within 2 cm of it; the robot brakes into it
at constant deceleration, v <= sqrt(2 a_c d), turns in place, and drives on.

Latency. A pose stamped before the tick (a lagging localization) is carried forward to the
tick's stamp with the commands sent since (`extrapolate_pose`).

Safety, judged on sim-time stamps only: a stale pose stops the robot; returns inside the
footprint extended by a margin in the direction of motion stop it (after a 3-beam median and
with two returns required, so lidar noise off a wall beside the path does not), and `failed` if
it stays so for `blocked_timeout_s`; no progress (0.2 m in 10 s) is `failed`. Safety stops are
immediate (a zero command, not acceleration-limited).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle
from services.controller.config import ControllerConfig
from services.controller.obstacles import (collision_imminent, forward_clearance,
                                           rotate_points, scan_to_points)
from services.controller.path import PolylinePath, lookahead_point

__all__ = [  # the follower, its maths, and (from path.py, obstacles.py) the geometry it uses
    "Command", "PathFollower", "FOLLOWING", "SUCCEEDED", "FAILED", "IDLE", "BLOCKED",
    "NO_PROGRESS", "NO_POSE", "POSE_AHEAD_LIMIT_S", "lookahead_distance", "to_robot_frame",
    "curvature", "curvature_scale", "approach_speed", "obstacle_speed", "corner_speed",
    "regulated_linear_velocity", "rotate_to_heading", "limit_acceleration", "extrapolate_pose",
    "PolylinePath", "lookahead_point", "scan_to_points", "forward_clearance",
    "collision_imminent", "rotate_points",
]

FOLLOWING = "following"
SUCCEEDED = "succeeded"
FAILED = "failed"
IDLE = "idle"

# Failure names (Command.failure); the reason text says the numbers.
BLOCKED = "blocked"
NO_PROGRESS = "no_progress"
NO_POSE = "no_pose"

_EPS = 1e-9

POSE_AHEAD_LIMIT_S = 1.0
"""A pose stamped ahead of the clock is fresh (our clock messages are merely late), unless by
more than this: then it is from before a sim restart."""


@dataclass(frozen=True)
class Command:
    """One control output: the Twist to send and the state of the goal.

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


# --------------------------------------------------------------------------------------------
# The regulation maths (free functions, testable alone)
# --------------------------------------------------------------------------------------------


def lookahead_distance(speed_mps: float, cfg: ControllerConfig) -> float:
    """L = clamp(|v| * lookahead_time_s, min_lookahead_m, max_lookahead_m); fixed when t = 0."""
    if cfg.lookahead_time_s <= 0.0:
        return cfg.lookahead_m
    return min(max(abs(speed_mps) * cfg.lookahead_time_s, cfg.min_lookahead_m),
               cfg.max_lookahead_m)


def to_robot_frame(pose_xytheta: tuple[float, float, float], point: np.ndarray) -> np.ndarray:
    """A world point in the frame of pose (x, y, theta): R(-theta) (point - (x, y))."""
    x, y, th = pose_xytheta
    c, s = math.cos(th), math.sin(th)
    dx, dy = float(point[0]) - x, float(point[1]) - y
    return np.array([c * dx + s * dy, -s * dx + c * dy])


def curvature(carrot_robot: np.ndarray) -> float:
    """Curvature of the arc tangent to the heading through the carrot: 2 y / (x^2 + y^2), eq (1)."""
    x, y = float(carrot_robot[0]), float(carrot_robot[1])
    d2 = x * x + y * y
    return 0.0 if d2 < _EPS else 2.0 * y / d2


def curvature_scale(kappa: float, cfg: ControllerConfig) -> float:
    """Curvature heuristic: r / r_min when the turning radius r = 1/|kappa| is below r_min."""
    r = 1.0 / abs(kappa) if abs(kappa) > _EPS else math.inf
    return min(1.0, r / cfg.min_turning_radius_m)


def approach_speed(distance_remaining_m: float, v_mps: float, cfg: ControllerConfig) -> float:
    """Approach scaling over the last d_a metres: v * sqrt(d / d_a), floored at
    min_approach_speed.

    The square root is a constant-deceleration profile (a = v^2 / (2 d_a), 0.08 m/s^2 for
    0.22 m/s over 0.3 m): it brakes late and evenly and arrives slowly (0.07 m/s at 3 cm),
    where Nav2's linear v * d / d_a (`approach_profile = "linear"`) crawls over the whole
    distance.
    """
    if cfg.approach_distance_m <= 0.0 or distance_remaining_m >= cfg.approach_distance_m:
        return v_mps
    ratio = max(distance_remaining_m, 0.0) / cfg.approach_distance_m
    scaled = v_mps * (math.sqrt(ratio) if cfg.approach_profile == "sqrt" else ratio)
    return min(v_mps, max(scaled, cfg.min_approach_speed_mps))


def obstacle_speed(clearance_m: float, cfg: ControllerConfig) -> float:
    """Proximity scaling: speed allowed with a return `clearance_m` beyond the footprint edge.

    v_max * (c - margin) / (d_o - margin) between the stop margin and the slow-down distance,
    floored at min_obstacle_speed (the stop itself is `collision_imminent`'s job).
    """
    d_o, margin = cfg.obstacle_slowdown_distance_m, cfg.stop_margin_m
    if not math.isfinite(clearance_m) or clearance_m >= d_o or d_o <= margin:
        return cfg.robot.max_linear_mps
    ratio = (clearance_m - margin) / (d_o - margin)
    return max(cfg.robot.max_linear_mps * ratio, cfg.min_obstacle_speed_mps)


def corner_speed(distance_to_corner_m: float, cfg: ControllerConfig) -> float:
    """Speed allowed `distance_to_corner_m` before a corner: sqrt(2 a_c d), floored.

    The constant-deceleration profile: braking at `corner_decel_mps2` from this speed stops at
    the corner, where the robot turns in place; it keeps full speed until the last few
    centimetres (0.05 m at 0.22 m/s and 0.5 m/s^2).
    """
    if not math.isfinite(distance_to_corner_m):
        return cfg.robot.max_linear_mps
    v = math.sqrt(2.0 * cfg.corner_decel_mps2 * max(distance_to_corner_m, 0.0))
    return min(cfg.robot.max_linear_mps, max(v, cfg.min_corner_speed_mps))


def regulated_linear_velocity(kappa: float, distance_remaining_m: float, clearance_m: float,
                              cfg: ControllerConfig, distance_to_corner_m: float = math.inf
                              ) -> float:
    """The regulated forward speed: v_max under the curvature, proximity, corner and approach
    rules (each a cap; the tightest wins)."""
    v = cfg.robot.max_linear_mps
    v_curv = v * curvature_scale(kappa, cfg)
    v = min(v, max(v_curv, cfg.min_regulated_speed_mps))
    v = min(v, obstacle_speed(clearance_m, cfg), corner_speed(distance_to_corner_m, cfg))
    return approach_speed(distance_remaining_m, v, cfg)


def rotate_to_heading(angle_error_rad: float, cfg: ControllerConfig) -> float:
    """Angular speed to turn in place by `angle_error_rad` without overshoot.

    |w| = min(w_max, sqrt(2 * 0.8 alpha_max |e|), k |e|): the square root is the speed from which
    the angular acceleration limit (with a 20 % reserve for the discrete control) still stops the
    turn at e = 0; the proportional term settles the last few degrees.
    """
    e = abs(angle_error_rad)
    w = min(cfg.robot.max_angular_radps, math.sqrt(2.0 * 0.8 * cfg.robot.max_angular_accel_radps2 * e),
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

    def __init__(self, config: ControllerConfig) -> None:
        self.cfg = config
        self.path: PolylinePath | None = None
        self._corners = np.zeros(0)
        self.goal_theta: float | None = None
        self._reset_motion()
        self._reset_goal_timers()

    # -- lifecycle ------------------------------------------------------------------------------

    @property
    def active(self) -> bool:
        return self.path is not None

    def set_path(self, poses: np.ndarray, goal_theta: float | None = None,
                 keep_progress: bool = False) -> None:
        """Follow `poses` ([n, 2] world x, y) to its last point, then align to `goal_theta`.

        `keep_progress` (a replan of the same goal) keeps the progress and blocked timers and
        the current velocity, so replanning can neither hide a stall nor jerk the robot.
        """
        self.path = PolylinePath(poses)
        self._corners = self.path.corners(self.cfg.corner_angle_rad, self.cfg.corner_simplify_m)
        self.goal_theta = None if goal_theta is None else wrap_angle(goal_theta)
        self._s = 0.0
        self._rotating = False
        self._xy_reached = False
        if not keep_progress:
            self._reset_motion()
            self._reset_goal_timers()

    def clear(self) -> None:
        """Drop the path (cancel, preemption): the follower is idle."""
        self.path = None
        self.goal_theta = None
        self._reset_motion()
        self._reset_goal_timers()

    def _reset_motion(self) -> None:
        self._v_prev = 0.0
        self._w_prev = 0.0
        self._sent: deque[tuple[float, float, float]] = deque()  # (stamp, v, w) recently sent
        self._s = 0.0
        self._rotating = False
        self._xy_reached = False

    def _reset_goal_timers(self) -> None:
        self._last_stamp: float | None = None
        self._progress_ref: tuple[float, float] | None = None
        self._progress_t = 0.0
        self._blocked_since: float | None = None
        self._outage_since: float | None = None
        self._remaining = math.inf

    # -- helpers ---------------------------------------------------------------------------------

    def _dt(self, stamp: float) -> float:
        """dt since the last compute; a clock that jumped back (sim restart) re-arms the timers."""
        last = self._last_stamp
        self._last_stamp = stamp
        if last is None:
            return self.cfg.period_s
        dt = stamp - last
        if dt < -_EPS:
            self._progress_ref = None
            self._blocked_since = None
            self._outage_since = None
            return self.cfg.period_s
        return min(dt, 1.0)

    def _finish(self, state: str, reason: str = "", failure: str = "") -> Command:
        remaining = 0.0 if state == SUCCEEDED else self._remaining
        self.clear()
        return Command(0.0, 0.0, state, reason, remaining if math.isfinite(remaining) else 0.0,
                       "stopped", failure)

    def _remember(self, stamp: float, v: float, w: float) -> None:
        """Keep the commands of the last pose_timeout_s, for `extrapolate_pose`."""
        sent = self._sent
        if sent and stamp < sent[-1][0]:
            sent.clear()  # the clock went back
        sent.append((stamp, v, w))
        while len(sent) > 1 and sent[1][0] <= stamp - self.cfg.pose_timeout_s - 0.1:
            sent.popleft()

    def _stop(self, reason: str, mode: str) -> Command:
        """An immediate zero command while the goal stays active."""
        self._v_prev = 0.0
        self._w_prev = 0.0
        if self._last_stamp is not None:
            self._remember(self._last_stamp, 0.0, 0.0)
        remaining = self._remaining if math.isfinite(self._remaining) else 0.0
        return Command(0.0, 0.0, FOLLOWING, reason, remaining, mode)

    def _command(self, v: float, w: float, dt: float, mode: str, reason: str = "") -> Command:
        v, w = limit_acceleration(v, w, self._v_prev, self._w_prev, dt, self.cfg)
        self._v_prev, self._w_prev = v, w
        if self._last_stamp is not None:
            self._remember(self._last_stamp, v, w)
        return Command(v, w, FOLLOWING, reason, self._remaining, mode)

    # -- the control step ------------------------------------------------------------------------

    def compute(self, pose_xytheta: tuple[float, float, float] | None, stamp: float,
                scan_points_robot_frame: np.ndarray | None = None,
                pose_stamp: float | None = None) -> Command:
        """The command at sim time `stamp` for the robot at `pose_xytheta` (map frame).

        `pose_stamp` is when the pose was estimated (None: at `stamp`); a missing pose or one
        older than `pose_timeout_s` gives a zero command, and `failed` after
        `pose_outage_timeout_s`. `scan_points_robot_frame` ([k, 2], or None when no recent scan)
        drives the proximity slow-down and the collision stop.
        """
        cfg = self.cfg
        if self.path is None:
            return Command(0.0, 0.0, IDLE)
        dt = self._dt(stamp)

        # Pose watchdog (sim time).
        age = math.inf if pose_xytheta is None else (
            0.0 if pose_stamp is None else stamp - pose_stamp)
        if pose_xytheta is None or not (-POSE_AHEAD_LIMIT_S <= age <= cfg.pose_timeout_s):
            if self._outage_since is None:
                self._outage_since = (pose_stamp if pose_stamp is not None and 0.0 <= age
                                      < math.inf else stamp)
            outage = stamp - self._outage_since
            self._progress_ref = None  # an outage is not a stall: restart the progress window
            self._blocked_since = None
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
        window = 2.0 * cfg.max_lookahead_m + cfg.robot.max_linear_mps * 2.0
        self._s, _ = path.project(p, self._s, window)
        d_goal = float(np.hypot(*(goal - p)))
        self._remaining = max(path.length - self._s, d_goal)

        # Goal: stop translating when close, or within the tolerance and past the goal or with
        # the way ahead blocked (a goal near a wall); then align, then succeed.
        blocked, clearance = collision_imminent(scan_points_robot_frame, 1.0, cfg)
        u = path.final_direction()
        passed = u is not None and float((p - goal) @ u) >= 0.0
        if not self._xy_reached:
            if d_goal <= cfg.goal_stop_distance_m or (
                    (passed or blocked) and d_goal <= cfg.goal_tolerance_m):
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
                                 "aligning to the goal heading")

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

        # Pure pursuit towards the carrot.
        ahead = self._corners[self._corners > self._s + cfg.corner_release_m]
        s_corner = float(ahead[0]) if len(ahead) else path.length
        lookahead = lookahead_distance(self._v_prev, cfg)
        carrot = to_robot_frame(pose_xytheta,
                                lookahead_point(path, p, lookahead, self._s, s_corner))
        angle = math.atan2(carrot[1], carrot[0])
        # Just past a corner (or at the start), turn in place onto the segment whenever it is
        # off by more than a corner's angle: faster than a slow tight arc, and it never cuts.
        just_turned = self._corners[(self._corners <= self._s + cfg.corner_release_m)
                                    & (self._corners > self._s - cfg.max_lookahead_m)]
        threshold = cfg.rotate_to_heading_threshold_rad
        if len(just_turned) or self._s < cfg.max_lookahead_m:
            threshold = min(threshold, cfg.corner_angle_rad)
        if self._rotating:
            self._rotating = abs(angle) > cfg.rotate_to_heading_exit_rad
        else:
            self._rotating = abs(angle) > threshold
        if self._rotating:
            self._blocked_since = None  # turning in place is always safe for a round robot
            return self._command(0.0, rotate_to_heading(angle, cfg), dt, "rotate",
                                 "rotating towards the path")

        kappa = curvature(carrot)
        if blocked and abs(angle) > cfg.yaw_stop_tolerance_rad and not collision_imminent(
                rotate_points(scan_points_robot_frame, angle), 1.0, cfg)[0]:
            # Blocked on this heading but clear towards the carrot (an obstacle's corner beside
            # the path): face the carrot, then drive on along the path.
            self._rotating = True
            return self._command(0.0, rotate_to_heading(angle, cfg), dt, "rotate",
                                 "turning clear of an obstacle")
        if blocked:
            if self._blocked_since is None:
                self._blocked_since = stamp
            held = stamp - self._blocked_since
            if held >= cfg.blocked_timeout_s:
                return self._finish(FAILED, f"blocked: obstacle {max(clearance, 0.0):.2f} m "
                                    f"ahead of the footprint for {held:.1f} s", BLOCKED)
            return self._stop(f"blocked: obstacle {max(clearance, 0.0):.2f} m ahead of the "
                              "footprint", BLOCKED)
        self._blocked_since = None

        to_corner = s_corner - self._s if len(ahead) else math.inf
        v = regulated_linear_velocity(kappa, self._remaining, clearance, cfg, to_corner)
        w = v * kappa
        if abs(w) > cfg.robot.max_angular_radps:  # keep the arc: slow down rather than turn wider
            v = cfg.robot.max_angular_radps / abs(kappa)
            w = math.copysign(cfg.robot.max_angular_radps, w)
        return self._command(v, w, dt, "track")
