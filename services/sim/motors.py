"""The fourth layer: wheel motors, their encoders, the tyres' contact, and the base controller's
PID per wheel (the TurtleBot3's OpenCR firmware driving two Dynamixel XL430s). Pure Python; time
comes in as ``dt``; `SimCore` applies the forces to the pymunk body and steps it.

Set-points. The base controller turns the (rate-limited, clamped) twist into wheel speeds by
the diff-drive inverse kinematics, ``w_l = (v - w b/2) / r``, ``w_r = (v + w b/2) / r``; when one
exceeds the wheel speed limit both are scaled by the same factor, so the curvature stays.

PID per wheel (effort u in [-1, 1] of the torque limit), on the encoder speed y::

    e = w_sp - y
    u = k_ff w_sp + k_p e + k_i integral(e dt) - k_d dy/dt

The feed-forward ``k_ff = beta / tau_max`` is the effort that holds a speed against the viscous
drag, so the loop only corrects the rest; the derivative acts on the measurement (no kick on a
set-point step). The error is taken against the set-point passed through a first-order lag
(`reference_time_constant_s`, the unloaded wheel's own response to the feed-forward), so the
PI corrects what the feed-forward misses and does not wind up during a rise it cannot speed up.
A zero set-point releases the motor (no effort; the drag, back-EMF braking, stops it), rather
than letting the PI hunt around zero on quantised ticks; the twist profile has already ramped
the set-point down, so the wheel is nearly still by then. Anti-windup by conditional
integration: the integral does not grow while the
output is saturated in the direction the error pushes (Astrom & Murray, *Feedback Systems*,
sec. 10.4), and it is bounded to what can move the output over its range.

Motor (one per wheel; J rotor+wheel inertia, beta viscous drag, tau_max torque limit)::

    J dw/dt = tau_max u - beta w - r F

with F the tyre's traction force on the ground. Tyre: the slip speed is the rim's speed minus
the ground speed of the wheel's contact point, ``s_i = r w_i - (v +- w_body b/2)``; the traction
is ``F = C s`` (creep, stiffness C) below the Coulomb limit ``mu N_i`` (N_i the wheel's share of
the weight) and ``mu N_i`` beyond it (the wheel spins or skids). Sideways the wheels do not slip
up to the same limit: the lateral force cancels the body's sideways speed.

The contact is stiff (C s changes fast), so it is solved implicitly: the two forces are those
that satisfy the traction law at the *end* of the step, with the body (mass m, moment I) and both
wheels advanced by the same forces (backward Euler, as pymunk integrates forces)::

    w_i' = a_i - g F_i,     a_i = (J w_i + tau_i dt) / (J + beta dt),   g = r dt / (J + beta dt)
    c_r' = c_r + p F_r + q F_l,     p = dt/m + b^2 dt / (4 I),   q = dt/m - b^2 dt / (4 I)
    F_i  = C (r w_i' - c_i')
      =>  [d q; q d] [F_r; F_l] = [r a_r - c_r; r a_l - c_l],    d = 1/C + r g + p

then each force is clamped to its Coulomb limit (the other re-solved with it fixed). Since
``d > |q|`` the system is well-posed for any C and dt.

Encoder: 4096 ticks a revolution (XL430); the ticks are the floor of the wheel angle over
``2 pi / 4096``. The speed the PID sees is the tick count over the last `speed_window_steps`
steps, a quantised, slightly delayed measurement; the odometry integrates the same ticks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from common.robot import RobotModel
from services.sim.config import BaseControllerConfig, MotorConfig

GRAVITY_MPS2 = 9.81


@dataclass
class WheelReading:
    """One wheel as `<ns>/wheels` reports it."""

    setpoint_radps: float = 0.0
    measured_radps: float = 0.0
    effort: float = 0.0


class WheelPID:
    """Speed PID with feed-forward and conditional-integration anti-windup (module docstring)."""

    def __init__(self, cfg: BaseControllerConfig) -> None:
        self.cfg = cfg
        self.integral = 0.0
        self.reference = 0.0
        self._prev_measured: float | None = None
        self.effort = 0.0

    def reset(self) -> None:
        self.integral = self.reference = 0.0
        self._prev_measured = None
        self.effort = 0.0

    def step(self, setpoint: float, measured: float, dt_s: float) -> float:
        c = self.cfg
        tau = c.reference_time_constant_s
        self.reference += (setpoint - self.reference) * (dt_s / (tau + dt_s) if tau > 0 else 1.0)
        if setpoint == 0.0:
            # a stop: release the motor (no effort, no integral); the drag brakes the wheel,
            # and it does not hunt around zero on a quantised speed
            self.reset()
            return 0.0
        error = self.reference - measured
        rate = 0.0 if self._prev_measured is None else (measured - self._prev_measured) / dt_s
        self._prev_measured = measured
        base = c.feedforward_per_radps * setpoint + c.kp * error - c.kd * rate
        integral = self.integral + error * dt_s
        if c.ki > 0:
            integral = max(-2.0 / c.ki, min(2.0 / c.ki, integral))
        u = base + c.ki * integral
        # integrate only while that does not push a saturated output further out
        if abs(u) <= 1.0 or (u > 1.0) != (error > 0):
            self.integral = integral
        u = base + c.ki * self.integral
        self.effort = max(-1.0, min(1.0, u))
        return self.effort


class Encoder:
    """Quantised wheel angle (ticks) and the speed over a window of steps."""

    def __init__(self, ticks_per_rev: int, window_steps: int) -> None:
        self.rad_per_tick = 2.0 * math.pi / ticks_per_rev
        self.ticks = 0
        self._history: deque[int] = deque([0], maxlen=window_steps + 1)

    def read(self, angle_rad: float) -> int:
        """Ticks at wheel angle `angle_rad` (radians rolled since start); one call per step."""
        self.ticks = math.floor(angle_rad / self.rad_per_tick)
        self._history.append(self.ticks)
        return self.ticks

    def speed_radps(self, dt_s: float) -> float:
        """Speed over the window (as many steps as the history holds)."""
        h = self._history
        steps = len(h) - 1
        return 0.0 if steps == 0 else (h[-1] - h[0]) * self.rad_per_tick / (steps * dt_s)


def solve_traction(e_r: float, e_l: float, d: float, q: float, limit_r: float,
                   limit_l: float) -> tuple[float, float]:
    """Solve ``[d q; q d] [F_r; F_l] = [e_r; e_l]`` with each force clamped to its limit."""
    det = d * d - q * q
    f_r = (d * e_r - q * e_l) / det
    f_l = (d * e_l - q * e_r) / det
    over_r, over_l = abs(f_r) / limit_r, abs(f_l) / limit_l
    if over_r <= 1.0 and over_l <= 1.0:
        return f_r, f_l
    if over_r >= over_l:   # the wheel furthest beyond its limit slips first
        f_r = math.copysign(limit_r, f_r)
        f_l = (e_l - q * f_r) / d
        f_l = max(-limit_l, min(limit_l, f_l))
    else:
        f_l = math.copysign(limit_l, f_l)
        f_r = (e_r - q * f_l) / d
        f_r = max(-limit_r, min(limit_r, f_r))
    return f_r, f_l


@dataclass(frozen=True)
class BodyForces:
    """Forces on the robot body over one step, in its own frame (x forward, y left)."""

    left_n: float
    right_n: float
    lateral_n: float


class WheelDrive:
    """Set-points, PIDs, motors, tyres and encoders of the two wheels (module docstring).

    `step` takes the body's speeds (body frame, from the physics) and returns the tyre forces
    to apply to it for the next physics step; the caller steps the physics."""

    def __init__(self, robot: RobotModel, motors: MotorConfig, base: BaseControllerConfig,
                 mass_kg: float, moment_kgm2: float) -> None:
        self.robot, self.motors, self.base = robot, motors, base
        self.mass_kg, self.moment_kgm2 = mass_kg, moment_kgm2
        r, b = robot.wheel_radius_m, robot.wheel_separation_m
        self.max_wheel_radps = max(robot.max_linear_mps, robot.max_angular_radps * b / 2) / r
        n_i = motors.wheel_load_share * mass_kg * GRAVITY_MPS2 / 2
        self.traction_limit_n = motors.friction_coeff * n_i
        self.pids = (WheelPID(base), WheelPID(base))  # (left, right)
        self.encoders = (Encoder(motors.encoder_ticks_per_rev, base.speed_window_steps),
                         Encoder(motors.encoder_ticks_per_rev, base.speed_window_steps))
        self.omega_radps = [0.0, 0.0]
        self.angle_rad = [0.0, 0.0]
        self.setpoint_radps = (0.0, 0.0)
        self.slip_mps = (0.0, 0.0)

    def set_twist(self, v_mps: float, w_radps: float) -> None:
        """Inverse kinematics to wheel set-points, scaled together to the wheel speed limit."""
        r, b = self.robot.wheel_radius_m, self.robot.wheel_separation_m
        left, right = (v_mps - w_radps * b / 2) / r, (v_mps + w_radps * b / 2) / r
        biggest = max(abs(left), abs(right))
        if biggest > self.max_wheel_radps:
            scale = self.max_wheel_radps / biggest
            left, right = left * scale, right * scale
        self.setpoint_radps = (left, right)

    def step(self, v_fwd_mps: float, v_lat_mps: float, w_radps: float, dt_s: float
             ) -> BodyForces:
        """PIDs on the encoder speeds, then the motors and tyres over `dt_s` (implicit)."""
        mc = self.motors
        r, b = self.robot.wheel_radius_m, self.robot.wheel_separation_m
        m, inertia = self.mass_kg, self.moment_kgm2
        j, beta = mc.inertia_kgm2, mc.viscous_friction_nms
        torque = [pid.step(sp, enc.speed_radps(dt_s), dt_s) * mc.torque_limit_nm
                  for pid, sp, enc in zip(self.pids, self.setpoint_radps, self.encoders)]
        om = self.omega_radps
        jd = j + beta * dt_s
        a_l, a_r = (j * om[0] + torque[0] * dt_s) / jd, (j * om[1] + torque[1] * dt_s) / jd
        g = r * dt_s / jd
        p = dt_s / m + b * b * dt_s / (4 * inertia)
        q = dt_s / m - b * b * dt_s / (4 * inertia)
        d = 1.0 / mc.slip_stiffness_n_per_mps + r * g + p
        c_l, c_r = v_fwd_mps - w_radps * b / 2, v_fwd_mps + w_radps * b / 2
        lim = self.traction_limit_n
        f_r, f_l = solve_traction(r * a_r - c_r, r * a_l - c_l, d, q, lim, lim)
        om[0], om[1] = a_l - g * f_l, a_r - g * f_r
        self.slip_mps = (r * om[0] - (c_l + p * f_l + q * f_r),
                         r * om[1] - (c_r + p * f_r + q * f_l))
        for i in (0, 1):
            self.angle_rad[i] += om[i] * dt_s
            self.encoders[i].read(self.angle_rad[i])
        lateral = max(-2 * lim, min(2 * lim, -m * v_lat_mps / dt_s))
        return BodyForces(left_n=f_l, right_n=f_r, lateral_n=lateral)

    def readings(self, dt_s: float) -> tuple[WheelReading, WheelReading]:
        """(left, right): set-point, encoder speed, effort."""
        left, right = (WheelReading(sp, enc.speed_radps(dt_s), pid.effort)
                       for sp, enc, pid in zip(self.setpoint_radps, self.encoders, self.pids))
        return left, right

    @property
    def ticks(self) -> tuple[int, int]:
        return self.encoders[0].ticks, self.encoders[1].ticks


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures of one wheel: rise 10-90 %, overshoot, 2 % settling, and the
    steady-state error (mean of the last `tail_s` against the set-point), as fractions."""

    rise_s: float
    overshoot: float
    settling_s: float
    steady_state_error: float


def step_metrics(times_s: list[float], measured: list[float], setpoint: float, t0_s: float,
                 tail_s: float = 0.2, band: float = 0.02) -> StepMetrics:
    """Figures of a step from 0 to `setpoint` at `t0_s` (the measured trace may start at rest)."""
    if setpoint == 0:
        raise ValueError("a step to 0 has no relative figures")
    pairs = [(t - t0_s, y / setpoint) for t, y in zip(times_s, measured) if t >= t0_s]
    t10 = next((t for t, y in pairs if y >= 0.1), math.inf)
    t90 = next((t for t, y in pairs if y >= 0.9), math.inf)
    peak = max(y for _, y in pairs)
    outside = [t for t, y in pairs if abs(y - 1.0) > band]
    settling = outside[-1] if outside else 0.0
    end = pairs[-1][0]
    tail = [y for t, y in pairs if t >= end - tail_s]
    return StepMetrics(rise_s=t90 - t10, overshoot=max(0.0, peak - 1.0), settling_s=settling,
                       steady_state_error=abs(sum(tail) / len(tail) - 1.0))
