"""Regulated pure pursuit ("rpp"): the controller's first registered path-following algorithm.

The algorithm follows Nav2's Regulated Pure Pursuit controller (Macenski, Singh, Martin, Gines,
"Regulated Pure Pursuit for Robot Path Tracking", Autonomous Robots 47, 2023), on top of the
classic pure pursuit of Coulter ("Implementation of the Pure Pursuit Path Tracking Algorithm",
CMU-RI-TR-92-01, 1992). What every controller needs besides (pose watchdog, progress, goal check
and final alignment, collision stop, acceleration limits) is in `services.controller.core`.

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
  (w only) until it is nearly ahead, then drive;
* |w| <= w_max with v reduced to keep the curvature.

Corners (a navstack addition). The planner's paths are a few straight segments whose vertices
graze inflated obstacles on the inside of the turn, where plain pure pursuit cuts across by
5-12 cm. So the carrot never passes the next *corner* (a vertex of the Douglas-Peucker simplified
path turning by more than 20 deg) until the robot is within 2 cm of it; the robot brakes into it
at constant deceleration, v <= sqrt(2 a_c d), turns in place, and drives on.

Blocked on its heading but clear towards the carrot (an obstacle's corner beside the path), it
turns in place to face the carrot; the collision stop itself is the core's.
"""

from __future__ import annotations

import math

import numpy as np

from services.controller.config import ControllerConfig
from services.controller.core import rotate_to_heading
from services.controller.obstacles import collision_imminent, rotate_points
from services.controller.path import PolylinePath, lookahead_point
from services.controller.registry import Proposal, TrackingInput, register

_EPS = 1e-9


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


# --------------------------------------------------------------------------------------------
# The algorithm
# --------------------------------------------------------------------------------------------


@register("rpp")
class RegulatedPurePursuit:
    """Regulated pure pursuit with corner stops (the module docstring has the maths)."""

    def __init__(self, config: ControllerConfig) -> None:
        self.cfg = config
        self._corners = np.zeros(0)
        self._rotating = False

    def set_path(self, path: PolylinePath, same_goal: bool) -> None:
        self._corners = path.corners(self.cfg.corner_angle_rad, self.cfg.corner_simplify_m)
        self._rotating = False

    def reset(self) -> None:
        self._corners = np.zeros(0)
        self._rotating = False

    def compute(self, tick: TrackingInput) -> Proposal:
        cfg = self.cfg
        path, s = tick.path, tick.progress_m
        p = np.array(tick.pose[:2], dtype=float)
        v_prev = tick.velocity[0]
        ahead = self._corners[self._corners > s + cfg.corner_release_m]
        s_corner = float(ahead[0]) if len(ahead) else path.length
        lookahead = lookahead_distance(v_prev, cfg)
        carrot = to_robot_frame(tick.pose, lookahead_point(path, p, lookahead, s, s_corner))
        angle = math.atan2(carrot[1], carrot[0])
        # Just past a corner (or at the start), turn in place onto the segment whenever it is
        # off by more than a corner's angle: faster than a slow tight arc, and it never cuts.
        just_turned = self._corners[(self._corners <= s + cfg.corner_release_m)
                                    & (self._corners > s - cfg.max_lookahead_m)]
        threshold = cfg.rotate_to_heading_threshold_rad
        if len(just_turned) or s < cfg.max_lookahead_m:
            threshold = min(threshold, cfg.corner_angle_rad)
        if self._rotating:
            self._rotating = abs(angle) > cfg.rotate_to_heading_exit_rad
        else:
            self._rotating = abs(angle) > threshold
        if self._rotating:
            return Proposal(0.0, rotate_to_heading(angle, cfg), True, "rotating towards the path")

        blocked, clearance = collision_imminent(tick.scan_points, 1.0, cfg)
        if blocked and abs(angle) > cfg.yaw_stop_tolerance_rad and not collision_imminent(
                rotate_points(tick.scan_points, angle), 1.0, cfg)[0]:
            # Blocked on this heading but clear towards the carrot: face it, then drive on.
            self._rotating = True
            return Proposal(0.0, rotate_to_heading(angle, cfg), True,
                            "turning clear of an obstacle")
        kappa = curvature(carrot)
        to_corner = s_corner - s if len(ahead) else math.inf
        v = regulated_linear_velocity(kappa, tick.remaining_m, clearance, cfg, to_corner)
        w = v * kappa
        if abs(w) > cfg.robot.max_angular_radps:  # keep the arc: slow down rather than turn wider
            v = cfg.robot.max_angular_radps / abs(kappa)
            w = math.copysign(cfg.robot.max_angular_radps, w)
        return Proposal(v, w)
