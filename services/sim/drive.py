"""Differential drive: command limits, acceleration limits, wheel kinematics and encoder
odometry for the TurtleBot3 Burger. Pure Python; time comes in as ``dt``.

Kinematics (wheel separation b, wheel radius r), body twist (v, w) <-> wheel speeds::

    w_l = (v - w b / 2) / r,    w_r = (v + w b / 2) / r          (rad/s)
    v = r (w_r + w_l) / 2,      w = r (w_r - w_l) / b

Encoder model: over one physics step the body really moves by ds along its heading and turns
by dtheta; the wheels roll without slipping, so they travel ``d_l = ds - dtheta b/2`` and
``d_r = ds + dtheta b/2``. Each encoder reports ``d + N(0, k |d|)`` with
``k = wheel_noise_m2_per_m`` (m^2 per m rolled): independent per-step errors whose variance adds
up with the distance rolled, the random-walk drift of real odometry (Thrun, Burgard, Fox,
*Probabilistic Robotics*, 5.4: odometry noise proportional to motion). The odometry pose is the
exact-arc integration of the measured increments::

    ds~ = (d_l~ + d_r~) / 2,  dtheta~ = (d_r~ - d_l~) / b
    x += ds~ cos(theta + dtheta~ / 2),  y += ds~ sin(theta + dtheta~ / 2),  theta += dtheta~

in the odom frame, which is (0, 0, 0) at spawn (ROS REP 105).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle
from common.robot import RobotModel
from services.sim.config import BaseControllerConfig, OdomConfig


def clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def approach(current: float, target: float, max_step: float) -> float:
    """Move `current` towards `target` by at most `max_step` (an acceleration limit)."""
    return current + clamp(target - current, max_step)


@dataclass
class DriveState:
    v_mps: float = 0.0
    w_radps: float = 0.0


class DiffDrive:
    """The base controller's twist profile: the latest Twist, clamped, rate-limited, with a
    command watchdog. In the kinematic drive its output is the body's velocity; in the motor
    drive it is what the wheel set-points are made of (services/sim/motors.py)."""

    def __init__(self, robot: RobotModel, cmd_timeout_s: float,
                 base: BaseControllerConfig | None = None) -> None:
        self.robot = robot
        self.cmd_timeout_s = cmd_timeout_s
        self.base = base if base is not None else BaseControllerConfig()
        self.watchdog_stops = 0
        """How many times the watchdog fired on a moving command (a Twist stream that stopped)."""
        self._timed_out = True
        self.state = DriveState()
        self.target_v_mps = 0.0
        self.target_w_radps = 0.0
        self.last_cmd_s: float | None = None

    def command(self, v_mps: float, w_radps: float, now_s: float,
                stamp_s: float | None = None) -> None:
        """A new Twist at sim time `now_s`: clamp it to the robot's limits. The watchdog ages it
        from `stamp_s` when that is a sim time not after `now_s` (stamped by its sender, as
        ros2_control's diff_drive_controller ages a TwistStamped by its header), else from
        `now_s` (unstamped: 0)."""
        self.target_v_mps = clamp(float(v_mps), self.robot.max_linear_mps)
        self.target_w_radps = clamp(float(w_radps), self.robot.max_angular_radps)
        self.last_cmd_s = stamp_s if stamp_s is not None and 0.0 < stamp_s <= now_s else now_s
        self._timed_out = False

    def step(self, now_s: float, dt_s: float) -> DriveState:
        """Advance the twist by one step of `dt_s` under the acceleration limits; without a
        Twist for `cmd_timeout_s` the target is a stop, reached at the stop decelerations. A
        zero Twist is a stop too, its linear speed braked at the stop deceleration: it is what
        a collision monitor or a stale-pose watchdog sends, and a base stops as fast as it can
        on it (Nav2's acceleration limits shape motion, not an emergency stop). Its turn
        ramps down at the comfort limit: braked at the stop's 80 rad/s^2, the wheels slipped
        against each other and turned the odometry's heading, and the EKF's NEES band share
        on the real sim fell to 76-94 % from 95-99 % (test_localization_real_sim.py)."""
        r = self.robot
        accel_v, accel_w = r.max_linear_accel_mps2, r.max_angular_accel_radps2
        if self.target_v_mps == 0.0 and self.target_w_radps == 0.0:  # a zero Twist
            accel_v = max(accel_v, self.base.stop_linear_decel_mps2)
        if self.last_cmd_s is None or now_s - self.last_cmd_s > self.cmd_timeout_s:
            if not self._timed_out and (self.target_v_mps or self.target_w_radps):
                self.watchdog_stops += 1
            self._timed_out = True
            self.target_v_mps = self.target_w_radps = 0.0
            accel_v = max(accel_v, self.base.stop_linear_decel_mps2)
            accel_w = max(accel_w, self.base.stop_angular_decel_radps2)
        self.state.v_mps = approach(self.state.v_mps, self.target_v_mps, accel_v * dt_s)
        self.state.w_radps = approach(self.state.w_radps, self.target_w_radps, accel_w * dt_s)
        return self.state

    def wheel_speeds_radps(self) -> tuple[float, float]:
        """(left, right) wheel angular speeds for the current body twist."""
        b, rad = self.robot.wheel_separation_m, self.robot.wheel_radius_m
        v, w = self.state.v_mps, self.state.w_radps
        return (v - w * b / 2) / rad, (v + w * b / 2) / rad


class EncoderOdometry:
    """Integrates noisy wheel-encoder increments into an odom-frame pose (module docstring)."""

    def __init__(self, robot: RobotModel, odom: OdomConfig, rng: np.random.Generator) -> None:
        self.b = robot.wheel_separation_m
        self.k = odom.wheel_noise_m2_per_m
        self.rng = rng
        self.x = self.y = self.theta = 0.0
        self._window_ds = self._window_dtheta = self._window_t = 0.0
        self.v_mps = self.w_radps = 0.0
        self._noise = np.empty(0)
        self._noise_i = 0

    def _normal(self) -> float:
        # Drawing in blocks: one numpy call per 4096 steps instead of two per step.
        if self._noise_i >= len(self._noise):
            self._noise = self.rng.standard_normal(4096)
            self._noise_i = 0
        self._noise_i += 1
        return float(self._noise[self._noise_i - 1])

    def update(self, ds_m: float, dtheta_rad: float, dt_s: float) -> None:
        """The body's true motion over one step: `ds_m` along its heading, `dtheta_rad` turned
        (the kinematic drive: wheels that roll without slipping, exact encoders)."""
        half = dtheta_rad * self.b / 2
        self.update_wheels(ds_m - half, ds_m + half, dt_s)

    def update_wheels(self, d_l: float, d_r: float, dt_s: float) -> None:
        """Each wheel's rim travel over one step (the motor drive: from encoder ticks)."""
        if self.k > 0:
            d_l += self._normal() * math.sqrt(self.k * abs(d_l))
            d_r += self._normal() * math.sqrt(self.k * abs(d_r))
        ds = (d_l + d_r) / 2
        dth = (d_r - d_l) / self.b
        mid = self.theta + dth / 2
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.theta = wrap_angle(self.theta + dth)
        self._window_ds += ds
        self._window_dtheta += dth
        self._window_t += dt_s

    def measured_twist(self) -> tuple[float, float]:
        """(v, w) measured over the steps since the last call (an encoder reading's period)."""
        if self._window_t > 0:
            self.v_mps = self._window_ds / self._window_t
            self.w_radps = self._window_dtheta / self._window_t
        self._window_ds = self._window_dtheta = self._window_t = 0.0
        return self.v_mps, self.w_radps
