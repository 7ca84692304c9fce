"""Controller configuration: one frozen dataclass, read from the `[controller]` profile table.

`[controller]` holds what every controller uses (rates, goal tolerance, progress, stale pose,
collision monitor, behaviors); the chosen algorithm's own parameters sit in its table beneath,
``[controller.<algorithm>]`` (``[controller.rpp]``: `services.controller.rpp.RppConfig`), in
`ControllerConfig.tables`. The robot's footprint and its speed and acceleration limits are the profile's ``[robot]`` table
(common/robot.py), set as ``ControllerConfig.robot`` by the runtime. Every value is validated
once, at start-up, with the key's name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from common.config import TABLES_OF, algorithm_tables, require, require_finite, \
    require_non_negative, require_positive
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

    rotate_gain_per_s: float = 4.0
    """Proportional gain of in-place rotation near the target heading (w = gain * error), for
    every in-place turn: the algorithm's, the final alignment, spins."""
    projection_window_m: float = 0.7
    """The robot's projection on the path is searched this far along it beyond the last one
    (plus two seconds at full speed), so a path that doubles back is not short-cut."""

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
    monitor_slow_lateral_margin_m: float = 0.02
    """How far beside the swept band a return still slows the robot. The planner keeps paths
    footprint + 0.05 m from mapped obstacles' cell centres (about 0.025 m from their surface),
    so a wider margin slows the robot beside every pillar and wall it passes (a 0.25 m margin
    made goals in turtlebot3_world take 3x as long); a return in the way slows it regardless."""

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
    monitor_approach_horizon_s: float = 1.0
    """Stop when returns moving toward the robot (walkers, from two scans) would reach the
    footprint within this, sim time (collision_monitor.py; 0: no such check)."""
    monitor_approach_min_speed_mps: float = 0.2
    """A return faster than this between two scans is moving."""
    monitor_approach_hold_m: float = 0.15
    """Moving returns this near the footprint, on the side the robot drives toward, stop it
    whichever way they move (a walker passing across its front or touching it)."""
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

    tables: Mapping[str, Any] = field(default_factory=dict, hash=False,
                                      metadata={TABLES_OF: lambda: _params_classes()})
    """The algorithms' own parameters by name, from ``[controller.<name>]`` (each its
    algorithm's frozen dataclass; the selected one's defaults when the profile gives none)."""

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
        object.__setattr__(self, "tables", algorithm_tables(w, self.algorithm, self.tables,
                                                            registry.params_classes))
        for params in self.tables.values():
            check = getattr(params, "check", None)
            if check is not None:
                check(self)  # the algorithm's limits against the robot's and the shared keys
        require(self.obstacle_min_returns >= 1, "controller.obstacle_min_returns",
                f"must be >= 1, got {self.obstacle_min_returns}")
        require(self.scan_median_window >= 1 and self.scan_median_window % 2 == 1,
                "controller.scan_median_window",
                f"must be an odd number >= 1, got {self.scan_median_window}")
        require_positive(self, w, "rate_hz", "state_rate_hz", "rotate_gain_per_s",
                         "projection_window_m", "goal_tolerance_m", "yaw_tolerance_rad", "goal_stop_distance_m",
                         "yaw_stop_tolerance_rad", "pose_timeout_s", "pose_outage_timeout_s",
                         "scan_timeout_s", "progress_distance_m", "progress_timeout_s",
                         "backup_speed_mps", "spin_speed_rps", "behavior_time_factor",
                         "spin_tolerance_rad", "max_behavior_amount")
        require_non_negative(self, w, "stop_margin_m",
                             "behavior_time_margin_s", "spin_clearance_m",
                             "monitor_stop_time_s", "monitor_slow_margin_m",
                             "monitor_slow_lateral_margin_m",
                             "monitor_slow_time_s", "monitor_resume_s",
                             "monitor_approach_horizon_s", "monitor_approach_min_speed_mps",
                             "monitor_approach_hold_m")
        require(0.0 < self.monitor_min_scale <= 1.0, "controller.monitor_min_scale",
                f"must be in (0, 1], got {self.monitor_min_scale}")
        require(self.backup_speed_mps <= self.robot.max_linear_mps, "controller.backup_speed_mps",
                f"must be <= robot.max_linear_mps ({self.robot.max_linear_mps}), got "
                f"{self.backup_speed_mps}")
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

    @property
    def params(self) -> Any:
        """The selected algorithm's own parameters (None when it has none)."""
        return self.tables.get(self.algorithm)

    def monitor_config(self) -> CollisionMonitorConfig:
        """The collision monitor's zones from this table and the robot's footprint."""
        return CollisionMonitorConfig(
            footprint_radius_m=self.robot.footprint_radius_m, stop_margin_m=self.stop_margin_m,
            slow_lateral_margin_m=self.monitor_slow_lateral_margin_m,
            stop_time_s=self.monitor_stop_time_s,
            slow_margin_m=max(self.monitor_slow_margin_m, self.stop_margin_m),
            slow_time_s=max(self.monitor_slow_time_s, self.monitor_stop_time_s),
            min_scale=self.monitor_min_scale, min_points=self.obstacle_min_returns,
            approach_horizon_s=self.monitor_approach_horizon_s,
            approach_min_speed_mps=self.monitor_approach_min_speed_mps,
            approach_hold_m=self.monitor_approach_hold_m)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def _params_classes() -> dict[str, type | None]:
    from services.controller import registry  # the registry imports this module
    return registry.params_classes()
