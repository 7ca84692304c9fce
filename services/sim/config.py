"""Configuration of the sim (the ``[sim]`` table of a stack profile), validated once.

Sub-tables configure the robot (``[sim.robot]``), the wheel encoders (``[sim.odom]``), the
lidar (``[sim.lidar]``) and the landmark sensor (``[sim.landmarks]``). Defaults are the
TurtleBot3 Burger with its LDS-01 and the Nav2 TurtleBot3 velocity/acceleration limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.config import require


def _positive(value: float, key: str) -> None:
    require(math.isfinite(value) and value > 0, key, f"must be a finite number > 0, got {value}")


def _non_negative(value: float, key: str) -> None:
    require(math.isfinite(value) and value >= 0, key, f"must be a finite number >= 0, got {value}")


@dataclass(frozen=True)
class RobotConfig:
    """TurtleBot3 Burger: footprint, wheels, limits (robotis e-manual; Nav2 tb3 params)."""

    radius_m: float = 0.105
    mass_kg: float = 1.0
    wheel_separation_m: float = 0.160
    wheel_radius_m: float = 0.033
    max_linear_mps: float = 0.22
    max_angular_radps: float = 2.84
    max_linear_accel_mps2: float = 2.5
    max_angular_accel_radps2: float = 3.2
    cmd_timeout_s: float = 0.3
    """With no Twist for this long (sim time), the robot brakes to a stop by itself: six
    controller periods at 20 Hz, so with the braking (0.09 s from full speed) a robot nobody
    drives is at rest within 0.4 s (the fault matrix's bound is 0.5 s)."""

    def __post_init__(self) -> None:
        for name in ("radius_m", "mass_kg", "wheel_separation_m", "wheel_radius_m",
                     "max_linear_mps", "max_angular_radps", "max_linear_accel_mps2",
                     "max_angular_accel_radps2", "cmd_timeout_s"):
            _positive(getattr(self, name), f"sim.robot.{name}")


@dataclass(frozen=True)
class OdomConfig:
    """Wheel-encoder noise: each wheel's travel d over a physics step is measured as
    d + N(0, wheel_noise_m2_per_m * |d|), so the variance grows with the distance rolled."""

    rate_hz: float = 50.0
    wheel_noise_m2_per_m: float = 2e-5

    def __post_init__(self) -> None:
        _positive(self.rate_hz, "sim.odom.rate_hz")
        _non_negative(self.wheel_noise_m2_per_m, "sim.odom.wheel_noise_m2_per_m")


@dataclass(frozen=True)
class LidarConfig:
    """ROBOTIS LDS-01: 360 beams counter-clockwise from angle_min_rad, 0.12 to 3.5 m, 5 Hz."""

    enabled: bool = True
    rate_hz: float = 5.0
    beams: int = 360
    angle_min_rad: float = 0.0
    range_min_m: float = 0.12
    range_max_m: float = 3.5
    range_sigma_m: float = 0.01
    caster: str = "auto"
    """How beams are cast: "numpy" (all beams at once), "pymunk" (one query per beam) or
    "auto" (numpy for worlds of up to NUMPY_CASTER_MAX_EDGES edges, else pymunk); both
    against the same shapes (services/sim/sensors.py; bench/bench_sim.py times them)."""

    def __post_init__(self) -> None:
        _positive(self.rate_hz, "sim.lidar.rate_hz")
        require(self.caster in ("auto", "numpy", "pymunk"), "sim.lidar.caster",
                f"must be \"auto\", \"numpy\" or \"pymunk\", got {self.caster!r}")
        require(1 <= self.beams <= 4096, "sim.lidar.beams", f"must be 1..4096, got {self.beams}")
        require(math.isfinite(self.angle_min_rad), "sim.lidar.angle_min_rad", "must be finite")
        _positive(self.range_min_m, "sim.lidar.range_min_m")
        require(math.isfinite(self.range_max_m) and self.range_max_m > self.range_min_m,
                "sim.lidar.range_max_m", f"must be > range_min_m, got {self.range_max_m}")
        _non_negative(self.range_sigma_m, "sim.lidar.range_sigma_m")


@dataclass(frozen=True)
class LandmarkSensorConfig:
    """Range-bearing to each landmark within max_range_m and in line of sight."""

    enabled: bool = True
    rate_hz: float = 10.0
    max_range_m: float = 3.5
    range_sigma_m: float = 0.05
    bearing_sigma_rad: float = 0.02

    def __post_init__(self) -> None:
        _positive(self.rate_hz, "sim.landmarks.rate_hz")
        _positive(self.max_range_m, "sim.landmarks.max_range_m")
        _non_negative(self.range_sigma_m, "sim.landmarks.range_sigma_m")
        _non_negative(self.bearing_sigma_rad, "sim.landmarks.bearing_sigma_rad")


@dataclass(frozen=True)
class SimConfig:
    world: str = "turtlebot3_world"
    """A world name (launch/worlds/<name>.toml) or a path to a world TOML file."""
    map: str | None = None
    """A ROS map_server YAML simulated alone; when set (non-empty) it wins over `world`."""
    spawn: tuple[float, float, float] | None = None
    """Spawn pose (x m, y m, theta rad); default: the world's spawn (docs/worlds.md)."""
    rtf: float = 1.0
    """Real-time factor: sim seconds per wall second."""
    seed: int = 0
    physics_rate_hz: float = 200.0
    clock_rate_hz: float = 100.0
    truth_rate_hz: float = 50.0
    publish_map: bool = True
    """Publish and serve `<ns>/map`; false when a mapping service owns that key."""
    map_resolution_m: float | None = None
    """Cell size of the published map; default the world's own (0.05 m unless it says)."""
    collision_rearm_s: float = 0.2
    """A contact is new only after this long (sim time) with no contact at all."""
    lag_log_period_s: float = 5.0
    """When the sim cannot keep up with `rtf`, log the achieved factor at most this often
    (wall seconds)."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    odom: OdomConfig = field(default_factory=OdomConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    landmarks: LandmarkSensorConfig = field(default_factory=LandmarkSensorConfig)

    def __post_init__(self) -> None:
        require(bool(self.world), "sim.world", "must name a world")
        require(math.isfinite(self.rtf) and 0 < self.rtf <= 1000, "sim.rtf",
                f"must be in (0, 1000], got {self.rtf}")
        require(self.seed >= 0, "sim.seed", f"must be >= 0, got {self.seed}")
        if self.spawn is not None:
            require(all(math.isfinite(v) for v in self.spawn), "sim.spawn",
                    f"must be finite, got {self.spawn}")
        if self.map_resolution_m is not None:
            _positive(self.map_resolution_m, "sim.map_resolution_m")
        _positive(self.physics_rate_hz, "sim.physics_rate_hz")
        _non_negative(self.collision_rearm_s, "sim.collision_rearm_s")
        _positive(self.lag_log_period_s, "sim.lag_log_period_s")
        # Every output runs on a whole number of physics steps, so its rate is exact in sim time.
        for key, rate in (("sim.clock_rate_hz", self.clock_rate_hz),
                          ("sim.truth_rate_hz", self.truth_rate_hz),
                          ("sim.odom.rate_hz", self.odom.rate_hz),
                          ("sim.lidar.rate_hz", self.lidar.rate_hz),
                          ("sim.landmarks.rate_hz", self.landmarks.rate_hz)):
            _positive(rate, key)
            steps = self.physics_rate_hz / rate
            require(abs(steps - round(steps)) < 1e-9 and round(steps) >= 1, key,
                    f"must divide sim.physics_rate_hz ({self.physics_rate_hz}), got {rate}")

    @property
    def map_yaml(self) -> str | None:
        """The map to simulate alone, or None (an empty string also means none)."""
        return self.map or None

    def steps_per(self, rate_hz: float) -> int:
        return int(round(self.physics_rate_hz / rate_hz))
