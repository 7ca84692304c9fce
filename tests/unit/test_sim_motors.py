"""The motor drive: wheel PIDs (step response, anti-windup, clamping), encoder quantisation,
slip and what both do to the odometry. Pure: SimCore stepped by hand, no Zenoh."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from common.config import ConfigError
from common.robot import RobotModel
from services.sim.config import BaseControllerConfig, MotorConfig, OdomConfig, SimConfig
from services.sim.core import SimCore
from services.sim.motors import Encoder, WheelDrive, WheelPID, solve_traction, step_metrics
from services.sim.tuning import OPEN_ROOM, step_response
from services.sim.worlds import parse_world
from tests.unit.test_sim_core import drive, room

RISE_S, OVERSHOOT, SSE = 0.1, 0.10, 0.01
"""The tuning targets (issue 17): rise time, overshoot, steady-state error."""


@pytest.mark.parametrize("v,w", [(0.2, 0.0), (0.0, 2.0), (-0.22, 0.0), (0.0, -2.84)])
def test_step_response_meets_the_targets_on_each_wheel(v: float, w: float) -> None:
    r = step_response(v, w)
    for sp, metrics in zip(r.setpoints, r.metrics):
        assert abs(sp) > 4.0
        assert metrics.rise_s < RISE_S, metrics
        assert metrics.overshoot < OVERSHOOT, metrics
        assert metrics.steady_state_error < SSE, metrics
        assert metrics.settling_s < 0.3, metrics
    # the encoder speed the PID sees settles on the set-point too, within a tick per window
    tick_radps = 2 * math.pi / 4096 / (4 * 0.005)
    for sp, trace in zip(r.setpoints, r.measured):
        tail = trace[-40:]
        assert abs(sum(tail) / len(tail) - sp) < tick_radps


def test_the_same_check_fails_an_untuned_loop() -> None:
    # raw set-point steps into a stiff PI: the overshoot test above would catch it
    hot = SimConfig(base_controller=BaseControllerConfig(kp=0.3, ki=20.0,
                                                         reference_time_constant_s=0.0))
    r = step_response(0.2, 0.0, hot)
    assert max(m.overshoot for m in r.metrics) > OVERSHOOT


def test_step_metrics_of_a_known_first_order_response() -> None:
    tau = 0.05
    ts = [k * 0.001 for k in range(1000)]
    ys = [2.0 * (1 - math.exp(-t / tau)) for t in ts]
    m = step_metrics(ts, ys, 2.0, 0.0)
    assert m.rise_s == pytest.approx(tau * math.log(9), abs=0.002)  # 10 % -> 90 %: tau ln 9
    assert m.overshoot == 0.0
    assert m.settling_s == pytest.approx(tau * math.log(50), abs=0.002)  # into the 2 % band
    assert m.steady_state_error < 1e-6


def test_anti_windup_does_not_integrate_while_saturated() -> None:
    pid = WheelPID(BaseControllerConfig())
    for _ in range(400):  # 2 s against a wheel that cannot turn, set-point beyond reach
        assert pid.step(20.0, 0.0, 0.005) == 1.0
    assert pid.integral < 0.05  # without the condition it would be about 2 s x 20 rad/s = 40
    # ... so once the wheel turns freely again the output leaves saturation at once (as fast as
    # the reference comes down from 20 to 5 rad/s), not after unwinding an integral
    steps = 0
    while pid.step(5.0, 5.0, 0.005) >= 1.0:
        steps += 1
    assert steps <= 10


def test_a_wheel_pushing_a_wall_reverses_at_once() -> None:
    """2 s with the wheels slipping against a wall (saturated), then a reverse command: no
    wound-up integral holds the wheels forward."""
    core = SimCore(room((1.6, 0.0, 0.0)), SimConfig())
    drive(core, 0.22, 0.0, 3.0)
    assert core.truth()[0] > 1.8  # at the wall
    assert core.wheels is not None
    t0 = core.time_s
    while core.wheels.readings(core.dt_s)[0].measured_radps >= 0.0:
        drive(core, -0.1, 0.0, 0.005)
        assert core.time_s - t0 < 0.3
    assert core.time_s - t0 < 0.15


def test_set_points_are_clamped_and_keep_the_curvature() -> None:
    cfg = SimConfig()
    r = cfg.robot
    wd = WheelDrive(r, cfg.motors, cfg.base_controller, 1.0, 0.0055)
    wd.set_twist(0.22, 2.84)  # each within its limit, together beyond what a wheel can do
    left, right = wd.setpoint_radps
    assert max(abs(left), abs(right)) == pytest.approx(2.84 * r.wheel_separation_m / 2
                                                       / r.wheel_radius_m)
    v = r.wheel_radius_m * (left + right) / 2
    w = r.wheel_radius_m * (right - left) / r.wheel_separation_m
    assert w / v == pytest.approx(2.84 / 0.22)  # same curvature, slower
    wd.set_twist(0.1, 0.5)
    assert wd.setpoint_radps == (pytest.approx((0.1 - 0.04) / 0.033),
                                 pytest.approx((0.1 + 0.04) / 0.033))


@pytest.mark.parametrize("v,w", [(1.0, 0.0), (0.0, -10.0), (-1.0, 0.0)])
def test_commands_beyond_the_limits_drive_at_the_limit(v: float, w: float) -> None:
    core = SimCore(room(), SimConfig())
    seen: list[tuple[float, float, float]] = []

    def watch(c: SimCore, _event: object) -> None:
        assert c.wheels is not None
        efforts = [rd.effort for rd in c.wheels.readings(c.dt_s)]
        seen.append((c.body.velocity.length, abs(c.body.angular_velocity),
                     max(abs(e) for e in efforts)))

    drive(core, v, w, 1.5, watch=watch)
    lin, ang, effort = (max(s[i] for s in seen) for i in range(3))
    assert effort <= 1.0
    assert lin <= 0.22 * 1.02 and ang <= 2.84 * 1.02
    tail = seen[-20:]
    assert sum(s[0] for s in tail) / 20 == pytest.approx(min(abs(v), 0.22), abs=0.005)
    assert sum(s[1] for s in tail) / 20 == pytest.approx(min(abs(w), 2.84), abs=0.05)


def test_traction_solution_satisfies_the_equations_and_the_limits() -> None:
    d, q = 0.02, 0.003
    f_r, f_l = solve_traction(0.01, -0.004, d, q, 10.0, 10.0)
    assert d * f_r + q * f_l == pytest.approx(0.01) and q * f_r + d * f_l == pytest.approx(-0.004)
    f_r, f_l = solve_traction(1.0, 0.02, d, q, 3.0, 3.0)  # the right wheel slips
    assert f_r == 3.0 and abs(f_l) < 3.0
    assert q * f_r + d * f_l == pytest.approx(0.02)  # the left one still grips


def test_encoder_ticks_are_the_floor_of_the_angle() -> None:
    enc = Encoder(4096, 4)
    tick = 2 * math.pi / 4096
    assert enc.read(0.99 * tick) == 0
    assert enc.read(1.01 * tick) == 1
    assert enc.read(-0.01 * tick) == -1
    for k in range(5):
        enc.read(10 * k * tick + 1e-9)
    assert enc.speed_radps(0.005) == pytest.approx(10 * tick / 0.005)  # 40 ticks over 4 steps


def test_odometry_integrates_quantised_ticks() -> None:
    """No noise, grippy tyres: the odometry is the ticks' travel; a creep that turns the wheels
    less than a tick reads zero."""
    cfg = SimConfig(odom=OdomConfig(wheel_noise_m2_per_m=0.0))
    core = SimCore(room((-1.5, 0.0, 0.0)), cfg)
    assert core.wheels is not None
    metres_per_tick = 2 * math.pi / 4096 * cfg.robot.wheel_radius_m
    drive(core, 0.2, 0.0, 4.0)
    drive(core, 0.0, 0.0, 0.5)
    o = core.odometry()
    left, right = core.wheels.ticks
    assert o.x == pytest.approx((left + right) / 2 * metres_per_tick, abs=1e-9)
    x, _, _ = core.truth()
    assert abs(o.x - (x + 1.5)) < 0.002  # 0.8 m, its slip (creep) and a tick: under 2 mm
    # a tiny creep forward: less than a tick, no odometry
    still = SimCore(room(), cfg)
    still.wheels.angle_rad = [0.5 * 2 * math.pi / 4096] * 2  # type: ignore[union-attr]
    still.step()
    assert still.odometry().x == 0.0


def test_slip_makes_the_odometry_wrong() -> None:
    """A hard start: on a slippery floor the wheels spin up ahead of the robot and the encoders
    count travel it never made; on a grippy one they barely do."""

    def odom_error(friction: float) -> float:
        cfg = SimConfig(odom=OdomConfig(wheel_noise_m2_per_m=0.0),
                        robot=replace(RobotModel(), max_linear_accel_mps2=20.0),
                        motors=replace(MotorConfig(), friction_coeff=friction))
        core = SimCore(room((-1.5, 0.0, 0.0)), cfg)
        drive(core, 0.22, 0.0, 0.5)
        x, _, _ = core.truth()
        return core.odometry().x - (x + 1.5)

    grippy, slippery = odom_error(0.8), odom_error(0.1)
    assert abs(grippy) < 0.002
    assert slippery > 0.01 and slippery > 10 * abs(grippy)  # it over-counts


def test_kinematic_drive_reports_its_wheels_without_effort() -> None:
    core = SimCore(parse_world(OPEN_ROOM, "open", Path(".")),
                   SimConfig(drive="kinematic"))
    drive(core, 0.2, 1.0, 1.0)
    left, right = core.wheel_readings()
    assert left.setpoint_radps == left.measured_radps and left.effort == 0.0
    assert right.measured_radps > left.measured_radps > 0


def test_motor_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="sim.drive"):
        SimConfig(drive="hover")
    with pytest.raises(ConfigError, match="sim.motors.encoder_ticks_per_rev"):
        MotorConfig(encoder_ticks_per_rev=0)
    with pytest.raises(ConfigError, match="sim.base_controller.kp"):
        BaseControllerConfig(kp=-1.0)
    with pytest.raises(ConfigError, match="sim.base_controller.state_rate_hz"):
        SimConfig(base_controller=BaseControllerConfig(state_rate_hz=33.0))
