"""Configuration of the sim (the ``[sim]`` table of a stack profile), validated once.

The robot itself (footprint, wheels, limits, the lidar model) is the profile's ``[robot]`` table
(common/robot.py), set as ``SimConfig.robot`` by the runtime. Sub-tables configure what only the
sim needs: the body (``[sim.body]``), the wheel encoders (``[sim.odom]``), how the lidar is cast
(``[sim.lidar]``), the landmark sensor (``[sim.landmarks]``), and, for the motor drive
(``drive = "motor"``), the wheel motors and their tyres (``[sim.motors]``) and the base
controller's PID (``[sim.base_controller]``): the Dynamixel XL430 wheels and the OpenCR firmware
of the TurtleBot3 Burger.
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
    cmd_timeout_s: float = 0.35
    """With no Twist for this long (sim time), the robot brakes to a stop by itself (at the
    base controller's stop decelerations), so it is still within 0.5 s of the last Twist."""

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
        require_positive(self, "sim.motors", "inertia_kgm2", "torque_limit_nm", "friction_coeff",
                         "slip_stiffness_n_per_mps")
        require_non_negative(self, "sim.motors", "viscous_friction_nms")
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
    """When the command watchdog fires the set-points ramp to zero this hard (the firmware's
    emergency stop, within the tyres' grip), not at the comfort limits of [robot]; on a zero
    Twist the linear speed does (services/sim/drive.py)."""
    state_rate_hz: float = 50.0
    """<ns>/wheels (WheelState) rate."""

    def __post_init__(self) -> None:
        require_non_negative(self, "sim.base_controller", "kp", "ki", "kd",
                             "feedforward_per_radps", "reference_time_constant_s")
        require(1 <= self.speed_window_steps <= 200, "sim.base_controller.speed_window_steps",
                f"must be 1..200, got {self.speed_window_steps}")
        require_positive(self, "sim.base_controller", "stop_linear_decel_mps2",
                         "stop_angular_decel_radps2", "state_rate_hz")


DRIVES = ("motor", "kinematic")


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
    """Range-bearing to each landmark within max_range_m and in line of sight.

    A measured range below min_range_m is not reported, as the LDS-01 reports no return nearer
    than its range_min: a landmark the robot stands over has no usable range, and clamping a
    noisy one at 0 made localization drop it with a warning.
    """

    enabled: bool = True
    rate_hz: float = 10.0
    min_range_m: float = 0.12
    max_range_m: float = 3.5
    range_sigma_m: float = 0.05
    bearing_sigma_rad: float = 0.02

    def __post_init__(self) -> None:
        require_positive(self, "sim.landmarks", "rate_hz", "max_range_m")
        require_non_negative(self, "sim.landmarks", "min_range_m", "range_sigma_m",
                             "bearing_sigma_rad")
        require(self.min_range_m < self.max_range_m, "sim.landmarks.min_range_m",
                f"must be below max_range_m ({self.max_range_m}), got {self.min_range_m}")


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
    max_command_lag_s: float = 0.3
    """Lockstep with a late driver: while the robot is commanded to move, the sim does not step
    more than this much sim time past the stamp of the newest cmd_vel (the controller stamps a
    moving command with the stamp of the pose it steered by, so this bounds the whole loop:
    odometry, localization, controller). Above the controller's pose_timeout_s (0.25) by more
    than a clock period (0.01), so that when the pose stops coming the sim publishes the clock
    at which the controller sees it stale before it waits for the controller's stop. A loaded machine at a high rtf then slows the
    sim instead of letting the robot drive on commands seconds old; rtf is a ceiling. It
    waits at most `LAG_WAIT_MAX_S` of wall time for one command (a hung driver is the
    cmd_vel watchdog's business). 0: off, the sim keeps wall time x rtf whatever its driver does."""
    lag_log_period_s: float = 5.0
    """When the sim cannot keep up with `rtf`, log the achieved factor at most this often
    (wall seconds)."""
    robot: RobotModel = field(default_factory=RobotModel)
    """The profile's ``[robot]`` table (set by the runtime; not configurable under [sim])."""
    body: BodyConfig = field(default_factory=BodyConfig)
    odom: OdomConfig = field(default_factory=OdomConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    landmarks: LandmarkSensorConfig = field(default_factory=LandmarkSensorConfig)
    motors: MotorConfig = field(default_factory=MotorConfig)
    base_controller: BaseControllerConfig = field(default_factory=BaseControllerConfig)

    def __post_init__(self) -> None:
        require(bool(self.world), "sim.world", "must name a world")
        require_one_of(self, "sim", "drive", DRIVES)
        require_positive(self, "sim", "rtf", "physics_rate_hz", "lag_log_period_s")
        require(self.rtf <= 1000, "sim.rtf",
                f"must be in (0, 1000], got {self.rtf}")
        require(self.seed >= 0, "sim.seed", f"must be >= 0, got {self.seed}")
        if self.spawn is not None:
            require(all(math.isfinite(v) for v in self.spawn), "sim.spawn",
                    f"must be finite, got {self.spawn}")
        if self.map_resolution_m is not None:
            require_positive(self, "sim", "map_resolution_m")
        require_non_negative(self, "sim", "collision_rearm_s", "max_command_lag_s")
        require_positive(self, "sim", "clock_rate_hz", "truth_rate_hz")
        # Every output runs on a whole number of physics steps, so its rate is exact in sim time.
        for key, rate in (("sim.clock_rate_hz", self.clock_rate_hz),
                          ("sim.truth_rate_hz", self.truth_rate_hz),
                          ("sim.odom.rate_hz", self.odom.rate_hz),
                          ("robot.lidar.rate_hz", self.robot.lidar.rate_hz),
                          ("sim.landmarks.rate_hz", self.landmarks.rate_hz),
                          ("sim.base_controller.state_rate_hz",
                           self.base_controller.state_rate_hz)):
            steps = self.physics_rate_hz / rate
            require(abs(steps - round(steps)) < 1e-9 and round(steps) >= 1, key,
                    f"must divide sim.physics_rate_hz ({self.physics_rate_hz}), got {rate}")

    @property
    def map_yaml(self) -> str | None:
        """The map to simulate alone, or None (an empty string also means none)."""
        return self.map or None

    def steps_per(self, rate_hz: float) -> int:
        return int(round(self.physics_rate_hz / rate_hz))
