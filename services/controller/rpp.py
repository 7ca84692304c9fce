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
from dataclasses import dataclass, fields

import numpy as np

from common.config import require, require_finite, require_non_negative, require_one_of, \
    require_positive
from services.controller.config import ControllerConfig
from services.controller.core import rotate_to_heading
from services.controller.obstacles import collision_imminent, rotate_points
from services.controller.path import PolylinePath, lookahead_point
from services.controller.registry import Proposal, TrackingInput, register

_EPS = 1e-9
_WHERE = "controller.rpp"


@dataclass(frozen=True)
class RppConfig:
    """RPP's own parameters: the ``[controller.rpp]`` table of the profile, validated once.

    What every controller uses (goal tolerance, progress, stale pose, collision monitor, rates,
    the stop margin) stays in `ControllerConfig`; `check` relates the two.
    """

    # -- lookahead ---------------------------------------------------------------------------
    lookahead_m: float = 0.3
    """Fixed lookahead distance, used when `lookahead_time_s` is 0."""
    lookahead_time_s: float = 1.4
    """Velocity-scaled lookahead L = |v| * lookahead_time_s (0.31 m at 0.22 m/s), clamped to
    [min_lookahead_m, max_lookahead_m]; 0 disables scaling."""
    min_lookahead_m: float = 0.15
    max_lookahead_m: float = 0.35

    # -- regulation ----------------------------------------------------------------------------
    rotate_to_heading_threshold_rad: float = math.pi / 4.0
    """Rotate in place when the carrot is more than this off the heading (45 deg)."""
    rotate_to_heading_exit_rad: float = 0.05
    """... and keep rotating until it is within this (hysteresis: drive off nearly aligned)."""
    min_turning_radius_m: float = 0.4
    """Curvature regulation: below this radius of curvature, v scales with radius/this."""
    min_regulated_speed_mps: float = 0.05
    """Floor of the curvature and obstacle regulation (never crawl slower than this)."""
    approach_distance_m: float = 0.3
    """Slow down over the last approach_distance_m of the path (v_max sqrt(d / d_a)) ..."""
    min_approach_speed_mps: float = 0.05
    """... but not below this."""
    approach_profile: str = "sqrt"
    """"sqrt": v_max sqrt(d / d_a), a constant deceleration; "linear": Nav2's v_max d / d_a."""
    corner_angle_rad: float = 0.35
    """A vertex where the path turns by more than this (20 deg) is a corner: the carrot stops at
    it instead of cutting across (planner paths are a few straight segments whose vertices graze
    inflated obstacles)."""
    corner_simplify_m: float = 0.04
    """Corners are found on the path simplified to this tolerance (Ramer-Douglas-Peucker), so
    grid staircases are not corners."""
    corner_release_m: float = 0.02
    """The carrot moves past a corner once the robot is within this of it (along the path)."""
    corner_decel_mps2: float = 0.5
    """Brake into a corner at this deceleration (v = sqrt(2 a d) at distance d) ..."""
    min_corner_speed_mps: float = 0.08
    """... but not below this."""
    obstacle_slowdown_distance_m: float = 0.4
    """Slow down when a scan return in the corridor ahead is closer than this to the footprint."""
    min_obstacle_speed_mps: float = 0.06

    def __post_init__(self) -> None:
        w = _WHERE
        require_finite(self, w, *(f.name for f in fields(self)
                                  if isinstance(getattr(self, f.name), (int, float))))
        require_one_of(self, w, "approach_profile", ("sqrt", "linear"))
        require_positive(self, w, "lookahead_m", "min_lookahead_m", "max_lookahead_m",
                         "corner_decel_mps2", "min_turning_radius_m", "corner_angle_rad",
                         "corner_simplify_m")
        require_non_negative(self, w, "lookahead_time_s", "min_regulated_speed_mps",
                             "approach_distance_m", "min_approach_speed_mps", "corner_release_m",
                             "min_corner_speed_mps", "obstacle_slowdown_distance_m",
                             "min_obstacle_speed_mps")
        require(self.min_lookahead_m <= self.max_lookahead_m, f"{w}.min_lookahead_m",
                f"must be <= max_lookahead_m ({self.max_lookahead_m}), got {self.min_lookahead_m}")
        require(self.min_lookahead_m <= self.lookahead_m <= self.max_lookahead_m,
                f"{w}.lookahead_m",
                f"must lie in [min_lookahead_m, max_lookahead_m] = [{self.min_lookahead_m}, "
                f"{self.max_lookahead_m}], got {self.lookahead_m}")
        require(0.0 < self.rotate_to_heading_threshold_rad < math.pi,
                f"{w}.rotate_to_heading_threshold_rad",
                f"must lie in (0, pi), got {self.rotate_to_heading_threshold_rad}")
        require(0.0 < self.rotate_to_heading_exit_rad <= self.rotate_to_heading_threshold_rad,
                f"{w}.rotate_to_heading_exit_rad",
                "must lie in (0, rotate_to_heading_threshold_rad], got "
                f"{self.rotate_to_heading_exit_rad}")

    def check(self, cfg: ControllerConfig) -> None:
        """The speed floors against the robot's top speed (``[robot] max_linear_mps``)."""
        for name in ("min_regulated_speed_mps", "min_approach_speed_mps",
                     "min_corner_speed_mps", "min_obstacle_speed_mps"):
            value = getattr(self, name)
            require(value <= cfg.robot.max_linear_mps, f"{_WHERE}.{name}",
                    f"must be <= robot.max_linear_mps ({cfg.robot.max_linear_mps}), got "
                    f"{value}")


# --------------------------------------------------------------------------------------------
# The regulation maths (free functions, testable alone)
# --------------------------------------------------------------------------------------------


def lookahead_distance(speed_mps: float, cfg: RppConfig) -> float:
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


def curvature_scale(kappa: float, cfg: RppConfig) -> float:
    """Curvature heuristic: r / r_min when the turning radius r = 1/|kappa| is below r_min."""
    r = 1.0 / abs(kappa) if abs(kappa) > _EPS else math.inf
    return min(1.0, r / cfg.min_turning_radius_m)


def approach_speed(distance_remaining_m: float, v_mps: float, cfg: RppConfig) -> float:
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


def obstacle_speed(clearance_m: float, cfg: RppConfig, shared: ControllerConfig) -> float:
    """Proximity scaling: speed allowed with a return `clearance_m` beyond the footprint edge.

    v_max * (c - margin) / (d_o - margin) between the stop margin (``controller.stop_margin_m``)
    and the slow-down distance, floored at min_obstacle_speed (the stop itself is
    `collision_imminent`'s job).
    """
    d_o, margin, v_max = (cfg.obstacle_slowdown_distance_m, shared.stop_margin_m,
                          shared.robot.max_linear_mps)
    if not math.isfinite(clearance_m) or clearance_m >= d_o or d_o <= margin:
        return v_max
    ratio = (clearance_m - margin) / (d_o - margin)
    return max(v_max * ratio, cfg.min_obstacle_speed_mps)


def corner_speed(distance_to_corner_m: float, cfg: RppConfig, v_max_mps: float) -> float:
    """Speed allowed `distance_to_corner_m` before a corner: sqrt(2 a_c d), floored.

    The constant-deceleration profile: braking at `corner_decel_mps2` from this speed stops at
    the corner, where the robot turns in place; it keeps full speed until the last few
    centimetres (0.05 m at 0.22 m/s and 0.5 m/s^2).
    """
    if not math.isfinite(distance_to_corner_m):
        return v_max_mps
    v = math.sqrt(2.0 * cfg.corner_decel_mps2 * max(distance_to_corner_m, 0.0))
    return min(v_max_mps, max(v, cfg.min_corner_speed_mps))


def regulated_linear_velocity(kappa: float, distance_remaining_m: float, clearance_m: float,
                              cfg: RppConfig, shared: ControllerConfig,
                              distance_to_corner_m: float = math.inf) -> float:
    """The regulated forward speed: v_max (``[robot] max_linear_mps``) under the curvature,
    proximity, corner and approach rules (each a cap; the tightest wins)."""
    v = shared.robot.max_linear_mps
    v_curv = v * curvature_scale(kappa, cfg)
    v = min(v, max(v_curv, cfg.min_regulated_speed_mps))
    v = min(v, obstacle_speed(clearance_m, cfg, shared),
            corner_speed(distance_to_corner_m, cfg, shared.robot.max_linear_mps))
    return approach_speed(distance_remaining_m, v, cfg)


# --------------------------------------------------------------------------------------------
# The algorithm
# --------------------------------------------------------------------------------------------


@register("rpp", params=RppConfig)
class RegulatedPurePursuit:
    """Regulated pure pursuit with corner stops (the module docstring has the maths)."""

    def __init__(self, config: ControllerConfig, params: RppConfig | None = None) -> None:
        self.shared = config
        """The `[controller]` table: stop margin, final-alignment tolerances, the robot."""
        self.cfg = params if params is not None else RppConfig()
        """RPP's own table, `[controller.rpp]`."""
        self._corners = np.zeros(0)
        self._rotating = False

    def set_path(self, path: PolylinePath, same_goal: bool) -> None:
        self._corners = path.corners(self.cfg.corner_angle_rad, self.cfg.corner_simplify_m)
        self._rotating = False

    def reset(self) -> None:
        self._corners = np.zeros(0)
        self._rotating = False

    def compute(self, tick: TrackingInput) -> Proposal:
        cfg, shared = self.cfg, self.shared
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
            return Proposal(0.0, rotate_to_heading(angle, shared), True,
                            "rotating towards the path")

        blocked, clearance = collision_imminent(tick.scan_points, 1.0, shared)
        if blocked and abs(angle) > shared.yaw_stop_tolerance_rad and not collision_imminent(
                rotate_points(tick.scan_points, angle), 1.0, shared)[0]:
            # Blocked on this heading but clear towards the carrot: face it, then drive on.
            self._rotating = True
            return Proposal(0.0, rotate_to_heading(angle, shared), True,
                            "turning clear of an obstacle")
        kappa = curvature(carrot)
        to_corner = s_corner - s if len(ahead) else math.inf
        v = regulated_linear_velocity(kappa, tick.remaining_m, clearance, cfg, shared, to_corner)
        w = v * kappa
        w_max = shared.robot.max_angular_radps
        if abs(w) > w_max:  # keep the arc: slow down rather than turn wider
            v = w_max / abs(kappa)
            w = math.copysign(w_max, w)
        return Proposal(v, w)
