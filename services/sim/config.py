"""Configuration of the sim (the ``[sim]`` table of a stack profile), validated once.

Sub-tables configure the robot (``[sim.robot]``), the wheel encoders (``[sim.odom]``), the
lidar (``[sim.lidar]``), the landmark sensor (``[sim.landmarks]``), and, for the motor drive
(``drive = "motor"``), the wheel motors and their contact (``[sim.motors]``) and the base
controller's PID (``[sim.base_controller]``). Defaults are the TurtleBot3 Burger with its LDS-01,
its Dynamixel XL430 wheels and the Nav2 TurtleBot3 velocity/acceleration limits.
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
    cmd_timeout_s: float = 0.35
    """With no Twist for this long (sim time), the robot brakes to a stop by itself (at the
    base controller's stop decelerations), so it is still within 0.5 s of the last Twist."""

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
class MotorConfig:
    """One wheel's motor, gearbox, encoder and tyre (services/sim/motors.py).

    Dynamixel XL430-W250 (robotis e-manual): stall torque 1.4 N m at 11.1 V, 4096 encoder ticks
    a revolution. The inertia is the rotor's reflected through the 258.5:1 gearbox plus the
    wheel's; the viscous term lumps back-EMF and gear drag, chosen so that full effort holds
    the 6.9 rad/s a 2.84 rad/s turn needs with some headroom (the datasheet's 61 rpm at 12 V is
    6.4 rad/s; ours is 9.3 rad/s at full effort). The tyre: Coulomb friction `friction_coeff`
    on its share of the weight, and a creep (linear slip) stiffness below it."""

    inertia_kgm2: float = 1.0e-3
    torque_limit_nm: float = 1.4
    viscous_friction_nms: float = 0.15
    encoder_ticks_per_rev: int = 4096
    friction_coeff: float = 0.8
    wheel_load_share: float = 0.9
    """Share of the robot's weight on the two drive wheels (the rest on the ball caster)."""
    slip_stiffness_n_per_mps: float = 400.0
    """Traction force per m/s of slip (rim speed minus ground speed) below the Coulomb limit."""

    def __post_init__(self) -> None:
        for name in ("inertia_kgm2", "torque_limit_nm", "friction_coeff",
                     "slip_stiffness_n_per_mps"):
            _positive(getattr(self, name), f"sim.motors.{name}")
        _non_negative(self.viscous_friction_nms, "sim.motors.viscous_friction_nms")
        require(1 <= self.encoder_ticks_per_rev <= 1 << 20, "sim.motors.encoder_ticks_per_rev",
                f"must be 1..{1 << 20}, got {self.encoder_ticks_per_rev}")
        require(0 < self.wheel_load_share <= 1, "sim.motors.wheel_load_share",
                f"must be in (0, 1], got {self.wheel_load_share}")


@dataclass(frozen=True)
class BaseControllerConfig:
    """The robot's firmware (OpenCR) inside the sim: twist -> wheel set-points -> one PID per
    wheel on the encoder speed (services/sim/motors.py). Efforts are fractions of the torque
    limit; gains are effort per rad/s of speed error (kp), per rad of its integral (ki), per
    rad/s^2 of its rate (kd); the feed-forward is effort per rad/s of set-point."""

    kp: float = 0.05
    ki: float = 3.0
    kd: float = 0.0
    feedforward_per_radps: float = 0.107
    """viscous_friction_nms / torque_limit_nm: the effort that holds a set-point unloaded."""
    reference_time_constant_s: float = 0.02
    """The feedback tracks the set-point through this first-order lag (the unloaded wheel's
    own response to the feed-forward), not the raw step: the PI then corrects only what the
    feed-forward misses, and does not wind up during the rise it cannot speed up."""
    speed_window_steps: int = 4
    """The encoder speed is the tick count over this many physics steps (20 ms at 200 Hz):
    0.077 rad/s a tick, instead of 0.31 rad/s over one step."""
    stop_linear_decel_mps2: float = 6.0
    stop_angular_decel_radps2: float = 80.0
    """When the command watchdog fires, the set-points ramp to zero this hard (the firmware's
    emergency stop), not at the comfort limits of [sim.robot]."""
    state_rate_hz: float = 50.0
    """<ns>/wheels (WheelState) rate."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "feedforward_per_radps", "reference_time_constant_s"):
            _non_negative(getattr(self, name), f"sim.base_controller.{name}")
        require(1 <= self.speed_window_steps <= 200, "sim.base_controller.speed_window_steps",
                f"must be 1..200, got {self.speed_window_steps}")
        _positive(self.stop_linear_decel_mps2, "sim.base_controller.stop_linear_decel_mps2")
        _positive(self.stop_angular_decel_radps2,
                  "sim.base_controller.stop_angular_decel_radps2")


DRIVES = ("motor", "kinematic")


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
    drive: str = "motor"
    """"motor": the twist goes through the base controller's wheel PIDs into motor torques and
    tyre forces, and pymunk integrates the body; "kinematic": the twist (rate-limited) is
    written into the body as its velocity (the fastest; no wheel dynamics, no slip)."""
    lag_log_period_s: float = 5.0
    """When the sim cannot keep up with `rtf`, log the achieved factor at most this often
    (wall seconds)."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    odom: OdomConfig = field(default_factory=OdomConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    landmarks: LandmarkSensorConfig = field(default_factory=LandmarkSensorConfig)
    motors: MotorConfig = field(default_factory=MotorConfig)
    base_controller: BaseControllerConfig = field(default_factory=BaseControllerConfig)

    def __post_init__(self) -> None:
        require(bool(self.world), "sim.world", "must name a world")
        require(self.drive in DRIVES, "sim.drive",
                f"must be \"motor\" or \"kinematic\", got {self.drive!r}")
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
                          ("sim.landmarks.rate_hz", self.landmarks.rate_hz),
                          ("sim.base_controller.state_rate_hz",
                           self.base_controller.state_rate_hz)):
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
