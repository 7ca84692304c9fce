"""The robot model: the one home of the TurtleBot3 figures (the ``[robot]`` table of a profile).

Every service that needs a figure of the robot (the sim's body, drive and lidar; the planner's
inflation; the controller's footprint and limits; localization's wheel separation; viz's
drawing) reads it from here. The runtime loads the ``[robot]`` table of the same ``--config``
file every service gets (`load_robot`), offers it as ``svc.robot``, and hands it to the service's
config dataclass as its ``robot`` field, so a core reads ``cfg.robot.footprint_radius_m``. A
profile that changes the footprint changes it everywhere.

Defaults: the TurtleBot3 Burger (ROBOTIS e-manual: wheel separation 0.160 m, wheel radius
0.033 m, footprint radius 0.105 m, 0.22 m/s, 2.84 rad/s) with the accelerations of Nav2's
TurtleBot3 parameters (2.5 m/s^2, 3.2 rad/s^2) and its ROBOTIS LDS-01 lidar (360 beams
counter-clockwise from angle_min_rad, 0.12 to 3.5 m, 5 Hz, about 1 cm range noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from common.config import load_service_config, require, require_finite, require_non_negative, \
    require_positive

C = TypeVar("C")

TABLE = "robot"
"""The profile table the robot model is read from."""


@dataclass(frozen=True)
class LidarModel:
    """A planar lidar: `beams` rays evenly over a full turn, counter-clockwise from
    `angle_min_rad` in the robot frame, one scan per 1 / `rate_hz` s."""

    beams: int = 360
    angle_min_rad: float = 0.0
    range_min_m: float = 0.12
    range_max_m: float = 3.5
    rate_hz: float = 5.0
    range_sigma_m: float = 0.01
    """Standard deviation of the Gaussian noise on each range."""

    def __post_init__(self) -> None:
        w = f"{TABLE}.lidar"
        require(1 <= self.beams <= 4096, f"{w}.beams", f"must be 1..4096, got {self.beams}")
        require_finite(self, w, "angle_min_rad")
        require_positive(self, w, "range_min_m", "rate_hz")
        require(math.isfinite(self.range_max_m) and self.range_max_m > self.range_min_m,
                f"{w}.range_max_m", f"must be > range_min_m ({self.range_min_m}), got "
                f"{self.range_max_m}")
        require_non_negative(self, w, "range_sigma_m")

    @property
    def angle_increment_rad(self) -> float:
        return 2.0 * math.pi / self.beams


@dataclass(frozen=True)
class RobotModel:
    """A differential-drive robot with a disc footprint and one lidar at its centre."""

    footprint_radius_m: float = 0.105
    wheel_separation_m: float = 0.160
    wheel_radius_m: float = 0.033
    max_linear_mps: float = 0.22
    max_angular_radps: float = 2.84
    max_linear_accel_mps2: float = 2.5
    max_angular_accel_radps2: float = 3.2
    lidar: LidarModel = field(default_factory=LidarModel)

    def __post_init__(self) -> None:
        require_positive(self, TABLE, "footprint_radius_m", "wheel_separation_m",
                         "wheel_radius_m", "max_linear_mps", "max_angular_radps",
                         "max_linear_accel_mps2", "max_angular_accel_radps2")


def load_robot(path: str | Path | None) -> RobotModel:
    """The ``[robot]`` table of TOML file `path` (the TurtleBot3 Burger when absent)."""
    return load_service_config(RobotModel, TABLE, path)


def load_with_robot(cls: type[C], service: str, path: str | Path | None,
                    overrides: dict[str, Any] | None = None) -> tuple[C, RobotModel]:
    """The ``[service]`` config of `path` with its ``robot`` field (if it has one) set to the
    profile's ``[robot]`` table, and that robot model."""
    robot = load_robot(path)
    return load_service_config(cls, service, path, overrides, {TABLE: robot}), robot
