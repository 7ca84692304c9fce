"""Configuration of the sim (the ``[sim]`` table of a stack profile), validated once.

The robot itself (footprint, wheels, limits, the lidar model) is the profile's ``[robot]`` table
(common/robot.py), set as ``SimConfig.robot`` by the runtime. Sub-tables configure what only the
sim needs: the body (``[sim.body]``), the wheel encoders (``[sim.odom]``), how the lidar is cast
(``[sim.lidar]``) and the landmark sensor (``[sim.landmarks]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.config import require, require_non_negative, require_one_of, require_positive
from common.robot import RobotModel


@dataclass(frozen=True)
class BodyConfig:
    """What the sim needs of the robot beyond the robot model ([robot], common/robot.py): the
    mass of its pymunk body and the drive's command watchdog."""

    mass_kg: float = 1.0
    cmd_timeout_s: float = 0.5
    """With no Twist for this long (sim time), the robot brakes to a stop by itself."""

    def __post_init__(self) -> None:
        require_positive(self, "sim.body", "mass_kg", "cmd_timeout_s")


@dataclass(frozen=True)
class OdomConfig:
    """Wheel-encoder noise: each wheel's travel d over a physics step is measured as
    d + N(0, wheel_noise_m2_per_m * |d|), so the variance grows with the distance rolled."""

    rate_hz: float = 50.0
    wheel_noise_m2_per_m: float = 2e-5

    def __post_init__(self) -> None:
        require_positive(self, "sim.odom", "rate_hz")
        require_non_negative(self, "sim.odom", "wheel_noise_m2_per_m")


@dataclass(frozen=True)
class LidarConfig:
    """Whether and how the sim casts the lidar of the robot model (``[robot.lidar]``)."""

    enabled: bool = True
    caster: str = "auto"
    """How beams are cast: "numpy" (all beams at once), "pymunk" (one query per beam) or
    "auto" (numpy for worlds of up to NUMPY_CASTER_MAX_EDGES edges, else pymunk); both
    against the same shapes (services/sim/sensors.py; bench/bench_sim.py times them)."""

    def __post_init__(self) -> None:
        require_one_of(self, "sim.lidar", "caster", ("auto", "numpy", "pymunk"))


@dataclass(frozen=True)
class LandmarkSensorConfig:
    """Range-bearing to each landmark within max_range_m and in line of sight."""

    enabled: bool = True
    rate_hz: float = 10.0
    max_range_m: float = 3.5
    range_sigma_m: float = 0.05
    bearing_sigma_rad: float = 0.02

    def __post_init__(self) -> None:
        require_positive(self, "sim.landmarks", "rate_hz", "max_range_m")
        require_non_negative(self, "sim.landmarks", "range_sigma_m", "bearing_sigma_rad")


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
    robot: RobotModel = field(default_factory=RobotModel)
    """The profile's ``[robot]`` table (set by the runtime; not configurable under [sim])."""
    body: BodyConfig = field(default_factory=BodyConfig)
    odom: OdomConfig = field(default_factory=OdomConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    landmarks: LandmarkSensorConfig = field(default_factory=LandmarkSensorConfig)

    def __post_init__(self) -> None:
        require(bool(self.world), "sim.world", "must name a world")
        require_positive(self, "sim", "rtf", "physics_rate_hz", "lag_log_period_s")
        require(self.rtf <= 1000, "sim.rtf",
                f"must be in (0, 1000], got {self.rtf}")
        require(self.seed >= 0, "sim.seed", f"must be >= 0, got {self.seed}")
        if self.spawn is not None:
            require(all(math.isfinite(v) for v in self.spawn), "sim.spawn",
                    f"must be finite, got {self.spawn}")
        if self.map_resolution_m is not None:
            require_positive(self, "sim", "map_resolution_m")
        require_non_negative(self, "sim", "collision_rearm_s")
        require_positive(self, "sim", "clock_rate_hz", "truth_rate_hz")
        # Every output runs on a whole number of physics steps, so its rate is exact in sim time.
        for key, rate in (("sim.clock_rate_hz", self.clock_rate_hz),
                          ("sim.truth_rate_hz", self.truth_rate_hz),
                          ("sim.odom.rate_hz", self.odom.rate_hz),
                          ("robot.lidar.rate_hz", self.robot.lidar.rate_hz),
                          ("sim.landmarks.rate_hz", self.landmarks.rate_hz)):
            steps = self.physics_rate_hz / rate
            require(abs(steps - round(steps)) < 1e-9 and round(steps) >= 1, key,
                    f"must divide sim.physics_rate_hz ({self.physics_rate_hz}), got {rate}")

    @property
    def map_yaml(self) -> str | None:
        """The map to simulate alone, or None (an empty string also means none)."""
        return self.map or None

    def steps_per(self, rate_hz: float) -> int:
        return int(round(self.physics_rate_hz / rate_hz))
