"""The `[localization]` table: initial pose, noise model, gate, timing. Validated once.

The wheel separation of the motion model is the robot's ([robot] wheel_separation_m,
common/robot.py), set as ``LocalizationConfig.robot`` by the runtime."""

from __future__ import annotations

from dataclasses import dataclass, field

from common.config import require, require_finite, require_non_negative, require_positive
from common.robot import RobotModel

_W = "localization"


@dataclass(frozen=True)
class LocalizationConfig:
    # Initial belief (map frame); `--initial-pose X,Y,THETA` overrides the three means.
    initial_x_m: float = 0.0
    initial_y_m: float = 0.0
    initial_theta_rad: float = 0.0
    initial_sigma_xy_m: float = 0.05
    initial_sigma_theta_rad: float = 0.05

    # Process noise (models.process_noise): each wheel's measured travel over a step has variance
    # wheel_noise_m2_per_m * |travel| + wheel_noise_floor_m2_per_s * dt. The default is the sim's
    # odometry as measured with its motor drive (bench/bench_localization.py --odometry-noise):
    # the encoders' 2e-5 (sim.odom.wheel_noise_m2_per_m) plus what tyre slip adds in nav-like
    # driving, 2.4e-5 over 1-5 s windows; the floor only matters at rest.
    wheel_noise_m2_per_m: float = 2.4e-5
    wheel_noise_floor_m2_per_s: float = 1e-8

    # Landmark sensor noise, matching the sim's defaults (sim.landmarks.range_sigma_m,
    # sim.landmarks.bearing_sigma_rad in services/sim/config.py).
    range_sigma_m: float = 0.05
    bearing_sigma_rad: float = 0.02

    # Mahalanobis gate: chi-square quantile (2 dof) at this probability.
    gate_probability: float = 0.99

    # Timing: a gap between odometry stamps longer than this is clamped (and logged).
    max_dt_s: float = 1.0
    # Observations that arrive late, stamped up to this long before the filter's time, are fused
    # at their own stamp by replaying the odometry since (a short history, like
    # robot_localization's history_length); older ones are dropped as stale.
    max_observation_age_s: float = 0.5
    # Odometry stamps that go back by more than this mean the sim restarted: re-anchor time.
    restart_backjump_s: float = 1.0
    # The odometry plausibility gate (odom_gate.py): odometry whose twist, or whose pose change
    # since the last accepted message, exceeds this factor times the robot's [robot] limits
    # (plus the slack, for encoder noise) is dropped; this many mutually plausible messages in
    # a row re-anchor the gate when everything genuine is being rejected.
    odom_speed_margin: float = 2.0
    odom_slack_m: float = 0.02
    odom_slack_rad: float = 0.05
    odom_reanchor_count: int = 5
    # Lost-estimate recovery (relocalize.py): a batch is inconsistent when at least
    # relocalize_min_landmarks of its observations matched the map and at least
    # lost_rejected_share of them failed the gate; lost_after_scans inconsistent batches in a
    # row spanning at least lost_after_s of sim time mean the estimate is lost (the robot moved
    # without its odometry seeing it). Then the pose is solved from each batch by least
    # squares and the filter re-initialised there, once the fix is consistent (chi-square at
    # gate_probability). A fix from two landmarks has one redundant measurement, which random
    # observations pass too often: it is used only once relocalize_confirm_fixes fixes in a
    # row agree (relocalize.AGREE_M, AGREE_RAD). relocalize = false keeps the estimate
    # whatever happens.
    relocalize: bool = True
    relocalize_min_landmarks: int = 2
    relocalize_confirm_fixes: int = 3
    lost_rejected_share: float = 0.5
    lost_after_scans: int = 10
    lost_after_s: float = 1.0
    # How long the start-up `get` of the landmark map waits (wall time, I/O only).
    landmark_map_timeout_s: float = 2.0
    # The profile's [robot] table (set by the runtime; not configurable under [localization]).
    robot: RobotModel = field(default_factory=RobotModel)

    def __post_init__(self) -> None:
        require_finite(self, _W, "initial_x_m", "initial_y_m", "initial_theta_rad")
        require_positive(self, _W, "initial_sigma_xy_m", "initial_sigma_theta_rad",
                         "range_sigma_m", "bearing_sigma_rad", "max_dt_s", "restart_backjump_s",
                         "landmark_map_timeout_s")
        require_non_negative(self, _W, "wheel_noise_m2_per_m", "wheel_noise_floor_m2_per_s",
                             "max_observation_age_s")
        require(self.wheel_noise_m2_per_m > 0 or self.wheel_noise_floor_m2_per_s > 0,
                f"{_W}.wheel_noise_m2_per_m",
                "and wheel_noise_floor_m2_per_s cannot both be 0 (the filter would trust odometry "
                "blindly)")
        require(self.odom_speed_margin >= 1.0, f"{_W}.odom_speed_margin",
                f"must be >= 1 (a factor on the robot's limits), got {self.odom_speed_margin}")
        require_non_negative(self, _W, "odom_slack_m", "odom_slack_rad")
        require(self.odom_reanchor_count >= 2, f"{_W}.odom_reanchor_count",
                f"must be >= 2, got {self.odom_reanchor_count}")
        require(isinstance(self.relocalize, bool), f"{_W}.relocalize",
                f"must be true or false, got {self.relocalize!r}")
        require(isinstance(self.relocalize_min_landmarks, int)
                and not isinstance(self.relocalize_min_landmarks, bool)
                and self.relocalize_min_landmarks >= 2, f"{_W}.relocalize_min_landmarks",
                f"must be an integer >= 2 (two range-bearing observations fix x, y, theta), "
                f"got {self.relocalize_min_landmarks!r}")
        require(isinstance(self.relocalize_confirm_fixes, int)
                and not isinstance(self.relocalize_confirm_fixes, bool)
                and self.relocalize_confirm_fixes >= 1, f"{_W}.relocalize_confirm_fixes",
                f"must be an integer >= 1, got {self.relocalize_confirm_fixes!r}")
        require(isinstance(self.lost_after_scans, int)
                and not isinstance(self.lost_after_scans, bool) and self.lost_after_scans >= 1,
                f"{_W}.lost_after_scans",
                f"must be an integer >= 1, got {self.lost_after_scans!r}")
        require_non_negative(self, _W, "lost_after_s")
        require_finite(self, _W, "lost_rejected_share")
        require(0.0 < self.lost_rejected_share <= 1.0, f"{_W}.lost_rejected_share",
                f"must be in (0, 1], got {self.lost_rejected_share}")
        require(0.0 < self.gate_probability < 1.0, f"{_W}.gate_probability",
                f"must be in (0, 1), got {self.gate_probability}")
