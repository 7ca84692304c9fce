"""Controller configuration: one frozen dataclass, read from the `[controller]` profile table.

The robot's footprint and its speed and acceleration limits are the profile's ``[robot]`` table
(common/robot.py), set as ``ControllerConfig.robot`` by the runtime. Every value is validated
once, at start-up, with the key's name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from common.config import require, require_finite, require_non_negative, require_one_of, \
    require_positive
from common.robot import RobotModel
from services.controller.collision_monitor import CollisionMonitorConfig


@dataclass(frozen=True)
class ControllerConfig:
    algorithm: str = "rpp"
    """The path-following algorithm: a registered name (`services.controller.registry`)."""
    rate_hz: float = 20.0
    """Control rate in sim time: one Twist on `<ns>/cmd_vel` per period while active."""
    state_rate_hz: float = 10.0
    """FollowState rate on `<ns>/controller/state` while not idle (sim time)."""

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
    rotate_gain_per_s: float = 4.0
    """Proportional gain of in-place rotation near the target heading (w = gain * error)."""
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

    # -- goal ----------------------------------------------------------------------------------
    goal_tolerance_m: float = 0.10
    """Success: position within this of the goal (judged on `<ns>/pose`)."""
    yaw_tolerance_rad: float = 0.10
    """Success: heading within this of the goal heading, when the goal has one."""
    goal_stop_distance_m: float = 0.03
    """Stop translating when this close to the goal (or when the goal is passed within
    goal_tolerance_m): aims tighter than the tolerance so ground truth also ends within it."""
    yaw_stop_tolerance_rad: float = 0.04
    """Final alignment aims at this, tighter than yaw_tolerance_rad, for the same reason."""

    # -- safety --------------------------------------------------------------------------------
    stop_margin_m: float = 0.05
    """Stop when a scan return lies inside the footprint extended by this margin in the
    direction of motion (the disc would touch it within this much travel)."""
    collision_monitor: bool = True
    """Stop and slow-down zones along the path ahead, scaled with speed
    (services/controller/collision_monitor.py); false: the straight stop margin alone."""
    monitor_stop_time_s: float = 0.4
    """Stop zone growth with speed: stop_margin_m + |v| monitor_stop_time_s of travel."""
    monitor_slow_margin_m: float = 0.25
    monitor_slow_time_s: float = 2.0
    """Slow-down zone: monitor_slow_margin_m + |v| monitor_slow_time_s of travel."""
    monitor_resume_s: float = 0.0
    """After a stop for a return in the stop zone, stay stopped until the zone has been clear
    this long (sim time): a pedestrian walking through it is not chased at its heels. 0 (the
    default): resume on the first clear tick (a hold of 0.5 s stalled the follower at corners
    its path grazes, where the return flickers in and out of the zone: not tuned yet)."""
    monitor_min_scale: float = 0.25
    """Speed cap at the stop zone's edge, as a fraction of robot.max_linear_mps (the slow-down
    zone ramps it to 1)."""
    obstacle_min_returns: int = 2
    """Returns needed to call the way blocked (and to slow down for): fewer is lidar noise."""
    scan_median_window: int = 3
    """Median filter over this many neighbouring beams before anything else (1: off)."""
    pose_timeout_s: float = 0.25
    """Zero Twist while the pose is older than this (sim time)."""
    pose_outage_timeout_s: float = 30.0
    """`failed` when no fresh pose arrives for this long (longer than the progress limit, so a
    restarted localization can resume the goal)."""
    scan_timeout_s: float = 1.0
    """A scan older than this is not used for slow-down or stopping."""
    progress_distance_m: float = 0.2
    progress_timeout_s: float = 10.0
    """`failed` unless the robot moves progress_distance_m within progress_timeout_s."""

    # -- behaviors (<ns>/controller/behavior) ---------------------------------------------------
    backup_speed_mps: float = 0.1
    """Speed of a backup behavior (backwards)."""
    spin_speed_rps: float = 1.0
    """Top angular speed of a spin behavior."""
    behavior_time_factor: float = 3.0
    behavior_time_margin_s: float = 5.0
    """A spin or backup `failed` unless done within factor * (amount / speed) + margin s."""
    spin_tolerance_rad: float = 0.05
    """A spin is done when it has turned its amount to within this."""
    spin_clearance_m: float = 0.01
    """A spin is refused (failed) while scan returns lie within this of the footprint."""
    max_behavior_amount: float = 100.0
    """Largest |amount| a Behavior may ask (rad, m or s); more is refused (failed)."""

    robot: RobotModel = field(default_factory=RobotModel)
    """The profile's ``[robot]`` table: footprint and limits (set by the runtime; not
    configurable under [controller])."""

    def __post_init__(self) -> None:
        w = "controller"
        require_finite(self, w, *(f.name for f in fields(self)
                                  if isinstance(getattr(self, f.name), (int, float))))
        from services.controller import registry  # the registry imports this module
        known = registry.names()
        require(self.algorithm in known, "controller.algorithm",
                f"expected one of the registered controllers {', '.join(known)}, got "
                f"{self.algorithm!r}")
        require_one_of(self, w, "approach_profile", ("sqrt", "linear"))
        require(self.obstacle_min_returns >= 1, "controller.obstacle_min_returns",
                f"must be >= 1, got {self.obstacle_min_returns}")
        require(self.scan_median_window >= 1 and self.scan_median_window % 2 == 1,
                "controller.scan_median_window",
                f"must be an odd number >= 1, got {self.scan_median_window}")
        require_positive(self, w, "rate_hz", "state_rate_hz", "lookahead_m", "min_lookahead_m",
                         "max_lookahead_m", "corner_decel_mps2", "rotate_gain_per_s",
                         "min_turning_radius_m", "corner_angle_rad", "corner_simplify_m",
                         "goal_tolerance_m", "yaw_tolerance_rad", "goal_stop_distance_m",
                         "yaw_stop_tolerance_rad", "pose_timeout_s", "pose_outage_timeout_s",
                         "scan_timeout_s", "progress_distance_m", "progress_timeout_s",
                         "backup_speed_mps", "spin_speed_rps", "behavior_time_factor",
                         "spin_tolerance_rad", "max_behavior_amount")
        require_non_negative(self, w, "lookahead_time_s", "min_regulated_speed_mps",
                             "approach_distance_m", "min_approach_speed_mps", "corner_release_m",
                             "min_corner_speed_mps", "obstacle_slowdown_distance_m",
                             "min_obstacle_speed_mps", "stop_margin_m",
                             "behavior_time_margin_s", "spin_clearance_m",
                             "monitor_stop_time_s", "monitor_slow_margin_m",
                             "monitor_slow_time_s", "monitor_resume_s")
        require(0.0 < self.monitor_min_scale <= 1.0, "controller.monitor_min_scale",
                f"must be in (0, 1], got {self.monitor_min_scale}")
        require(self.min_lookahead_m <= self.max_lookahead_m, "controller.min_lookahead_m",
                f"must be <= max_lookahead_m ({self.max_lookahead_m}), got {self.min_lookahead_m}")
        require(self.min_lookahead_m <= self.lookahead_m <= self.max_lookahead_m,
                "controller.lookahead_m",
                f"must lie in [min_lookahead_m, max_lookahead_m] = [{self.min_lookahead_m}, "
                f"{self.max_lookahead_m}], got {self.lookahead_m}")
        require(0.0 < self.rotate_to_heading_threshold_rad < math.pi,
                "controller.rotate_to_heading_threshold_rad",
                f"must lie in (0, pi), got {self.rotate_to_heading_threshold_rad}")
        require(0.0 < self.rotate_to_heading_exit_rad <= self.rotate_to_heading_threshold_rad,
                "controller.rotate_to_heading_exit_rad",
                "must lie in (0, rotate_to_heading_threshold_rad], got "
                f"{self.rotate_to_heading_exit_rad}")
        for name in ("min_regulated_speed_mps", "min_approach_speed_mps",
                     "min_corner_speed_mps", "min_obstacle_speed_mps", "backup_speed_mps"):
            value = getattr(self, name)
            require(value <= self.robot.max_linear_mps, f"controller.{name}",
                    f"must be <= robot.max_linear_mps ({self.robot.max_linear_mps}), got "
                    f"{value}")
        require(self.spin_speed_rps <= self.robot.max_angular_radps,
                "controller.spin_speed_rps",
                f"must be <= robot.max_angular_radps ({self.robot.max_angular_radps}), got "
                f"{self.spin_speed_rps}")
        require(self.goal_stop_distance_m <= self.goal_tolerance_m,
                "controller.goal_stop_distance_m",
                f"must be <= goal_tolerance_m ({self.goal_tolerance_m}), got "
                f"{self.goal_stop_distance_m}")
        require(self.yaw_stop_tolerance_rad <= self.yaw_tolerance_rad,
                "controller.yaw_stop_tolerance_rad",
                f"must be <= yaw_tolerance_rad ({self.yaw_tolerance_rad}), got "
                f"{self.yaw_stop_tolerance_rad}")
        require(self.pose_timeout_s < self.pose_outage_timeout_s, "controller.pose_timeout_s",
                f"must be < pose_outage_timeout_s ({self.pose_outage_timeout_s}), got "
                f"{self.pose_timeout_s}")

    def monitor_config(self) -> CollisionMonitorConfig:
        """The collision monitor's zones from this table and the robot's footprint."""
        return CollisionMonitorConfig(
            footprint_radius_m=self.robot.footprint_radius_m, stop_margin_m=self.stop_margin_m,
            stop_time_s=self.monitor_stop_time_s,
            slow_margin_m=max(self.monitor_slow_margin_m, self.stop_margin_m),
            slow_time_s=max(self.monitor_slow_time_s, self.monitor_stop_time_s),
            min_scale=self.monitor_min_scale, min_points=self.obstacle_min_returns)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz
