"""Sim core: differential drive, limits, watchdog, collisions with walls and corners, encoder
odometry. Pure: no Zenoh; sim time advances only through SimCore.step().

Tests of the kinematic drive's exact figures run on `KINEMATIC`; the physics (walls, corners,
collisions, odometry drift, seeding, the watchdog) on both drives (`DRIVES`). The motor drive's
own tests (PID, encoders, slip) are in test_sim_motors.py."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError
from common.geometry import wrap_angle
from common.robot import LidarModel, RobotModel
from services.sim.config import LidarConfig, OdomConfig, SimConfig
from services.sim.core import SimCore, SpawnBlocked
from services.sim.drive import DiffDrive
from services.sim.worlds import World, parse_world

HALF_M = 2.0  # the test room spans [-2, 2] x [-2, 2] at the walls' centre lines
WALL_M = 0.1
INNER_M = HALF_M - WALL_M / 2  # the walls' inner faces
RADIUS_M = RobotModel().footprint_radius_m
TOLERANCE_M = 0.005
KINEMATIC = SimConfig(drive="kinematic")
DRIVES = pytest.mark.parametrize("mode", ["motor", "kinematic"])


def room(spawn: tuple[float, float, float] = (0.0, 0.0, 0.0), **extra: object) -> World:
    data: dict[str, object] = {
        "spawn": list(spawn),
        "walls": [{"points": [[-HALF_M, -HALF_M], [HALF_M, -HALF_M], [HALF_M, HALF_M],
                              [-HALF_M, HALF_M]], "thickness_m": WALL_M, "closed": True}]}
    data.update(extra)
    return parse_world(data, "test-room", Path("."))


def drive(core: SimCore, v: float, w: float, seconds: float, cmd_rate_hz: float = 20.0,
          watch=None) -> None:
    """Send (v, w) at cmd_rate_hz for `seconds` of sim time, stepping the physics."""
    every = core.cfg.steps_per(cmd_rate_hz)
    for _ in range(int(round(seconds * core.cfg.physics_rate_hz))):
        if core.steps % every == 0:
            core.command(v, w)
        event = core.step()
        if watch is not None:
            watch(core, event)


def test_straight_line_0_2_mps_for_5_s_moves_1_m() -> None:
    core = SimCore(room((-1.5, 0.3, 0.0)), KINEMATIC)
    drive(core, 0.2, 0.0, 5.0)
    drive(core, 0.0, 0.0, 0.5)  # the stop gives back part of what the start ramp cost (8 mm)
    x, y, theta = core.truth()
    assert x - (-1.5) == pytest.approx(1.0, rel=0.02)
    assert abs(y - 0.3) < 1e-9 and abs(theta) < 1e-9


def test_turn_1_radps_for_pi_s_turns_pi() -> None:
    core = SimCore(room((0.0, 0.0, 0.0)), KINEMATIC)
    start = core.body.angle
    drive(core, 0.0, 1.0, math.pi)
    drive(core, 0.0, 0.0, 1.0)
    assert core.body.angle - start == pytest.approx(math.pi, rel=0.02)  # the stop's ramp gives
    # back what the start's cost (both at 3.2 rad/s^2)
    x, y, _ = core.truth()
    assert math.hypot(x, y) < 1e-9


def test_arc_follows_the_unicycle_model() -> None:
    core = SimCore(room((0.0, -1.0, 0.0)), KINEMATIC)
    drive(core, 0.2, 0.4, 3.0)  # radius 0.5 m
    x, y, theta = core.truth()
    # after the 0.125 s angular ramp the path is the circle of radius v/w; check the radius
    centre = np.array([0.0, -1.0 + 0.5])
    assert abs(np.hypot(x - centre[0], y - centre[1]) - 0.5) < 0.02
    assert theta > 0.9


@pytest.mark.parametrize("v,w", [(1.0, 10.0), (-1.0, -10.0), (0.5, 0.0), (0.0, -3.0)])
def test_commands_beyond_the_limits_are_clamped(v: float, w: float) -> None:
    core = SimCore(room(), KINEMATIC)
    speeds = []
    drive(core, v, w, 1.5, watch=lambda c, _e: speeds.append((c.body.velocity.length,
                                                               c.body.angular_velocity)))
    lin = max(s[0] for s in speeds)
    ang = max(abs(s[1]) for s in speeds)
    assert lin <= 0.22 + 1e-9 and ang <= 2.84 + 1e-9
    assert lin == pytest.approx(min(abs(v), 0.22), abs=1e-9)
    assert ang == pytest.approx(min(abs(w), 2.84), abs=1e-9)
    assert math.copysign(1, core.drive.state.w_radps or 1) == math.copysign(1, w or 1)


def test_acceleration_limits_and_braking() -> None:
    d = DiffDrive(RobotModel(), SimConfig().body.cmd_timeout_s)
    d.command(0.22, 2.84, 0.0)
    dt = 0.005
    d.step(0.0, dt)
    assert d.state.v_mps == pytest.approx(2.5 * dt)
    assert d.state.w_radps == pytest.approx(3.2 * dt)
    t = dt
    while t < 1.0:
        d.command(0.22, 2.84, t)  # keep the watchdog fed
        d.step(t, dt)
        t += dt
    assert (d.state.v_mps, d.state.w_radps) == (pytest.approx(0.22), pytest.approx(2.84))
    # a slower command ramps down at the comfort limits of [robot]
    d.command(0.1, 0.0, t)
    d.step(t, dt)
    assert d.state.v_mps == pytest.approx(0.22 - 2.5 * dt)
    assert d.state.w_radps == pytest.approx(2.84 - 3.2 * dt)
    # a zero Twist is a stop, its linear speed braked at the base controller's stop
    # deceleration (6 m/s^2): 0.22 m/s in 0.037 s, not 0.088 s at 2.5 m/s^2; its turn at the
    # comfort limit (3.2 rad/s^2: braked harder, the wheels slip and turn the odometry)
    t += dt
    d.command(0.0, 0.0, t)
    w0 = d.state.w_radps
    braked = 0.0
    while d.state.v_mps > 0.0:
        d.step(t + braked, dt)
        braked += dt
    assert braked == pytest.approx(0.22 / 6.0, abs=dt)
    assert d.state.w_radps == pytest.approx(w0 - 3.2 * braked)


def test_wheel_speeds() -> None:
    d = DiffDrive(RobotModel(), SimConfig().body.cmd_timeout_s)
    d.state.v_mps, d.state.w_radps = 0.2, 1.0
    left, right = d.wheel_speeds_radps()
    assert left == pytest.approx((0.2 - 0.08) / 0.033)
    assert right == pytest.approx((0.2 + 0.08) / 0.033)


@DRIVES
@pytest.mark.parametrize("v,w", [(0.22, 0.0), (0.0, 2.84), (0.2, -1.5), (-0.2, 0.0)])
def test_robot_stops_within_half_a_second_of_the_last_command(mode: str, v: float,
                                                             w: float) -> None:
    """Nobody drives it: the watchdog (timeout plus braking) leaves it still 0.5 s after the
    last Twist, and it stays still."""
    core = SimCore(room((0.0, 0.0, 0.0)), SimConfig(drive=mode))
    drive_for = 1.5 if w == 0.0 or v != 0.0 else 1.2  # at full speed (w ramps up in 0.9 s)
    drive(core, v, w, drive_for)
    assert core.body.velocity.length > 0.1 or abs(core.body.angular_velocity) > 1.0
    last_cmd_s = core.time_s - 0.05  # drive() commands at 20 Hz, the last one 0.05 s ago
    speeds = []
    while core.time_s < last_cmd_s + 0.5:
        core.step()
        speeds.append((core.time_s, core.body.velocity.length, core.body.angular_velocity))
    assert speeds[int(0.2 * 200)][1] > 0.0 or abs(speeds[int(0.2 * 200)][2]) > 0.0  # not yet
    x0, y0, th0 = core.truth()
    assert core.body.velocity.length < 1e-3 and abs(core.body.angular_velocity) < 1e-3
    for _ in range(400):
        core.step()
        assert core.body.velocity.length < 1e-3 and abs(core.body.angular_velocity) < 1e-3
    x1, y1, th1 = core.truth()
    assert math.hypot(x1 - x0, y1 - y0) < 1e-4 and abs(th1 - th0) < 1e-4


def _clearance_to_room_walls(core: SimCore) -> float:
    x, y, _ = core.truth()
    return min(INNER_M - x, x + INNER_M, INNER_M - y, y + INNER_M)


@pytest.mark.parametrize("heading", [0.0, 0.3, math.pi / 2, -2.5])
@DRIVES
def test_full_speed_into_a_wall_never_gets_closer_than_the_radius(mode: str,
                                                                  heading: float) -> None:
    core = SimCore(room((0.0, 0.0, heading)), SimConfig(drive=mode))
    closest = [math.inf]
    events = []

    def watch(c: SimCore, event: object) -> None:
        closest[0] = min(closest[0], _clearance_to_room_walls(c))
        if event is not None:
            events.append(event)

    drive(core, 0.22, 0.0, 15.0, watch=watch)
    assert closest[0] >= RADIUS_M - TOLERANCE_M
    assert closest[0] < RADIUS_M + 0.01  # it did reach the wall
    assert len(events) == 1  # one Collision for one contact, not one per step


@pytest.mark.parametrize("corner", [(1, 1), (-1, 1), (-1, -1), (1, -1)])
@DRIVES
def test_full_speed_into_a_corner_while_turning(mode: str, corner: tuple[int, int]) -> None:
    heading = math.atan2(corner[1], corner[0])
    core = SimCore(room((0.0, 0.0, heading)), SimConfig(drive=mode))
    closest = [math.inf]

    def watch(c: SimCore, _event: object) -> None:
        closest[0] = min(closest[0], _clearance_to_room_walls(c))

    drive(core, 0.22, 0.0, 13.0, watch=watch)
    x, y, _ = core.truth()
    assert abs(x) > INNER_M - RADIUS_M - 0.01 and abs(y) > INNER_M - RADIUS_M - 0.01  # wedged
    # and wiggle in the corner at full speed, turning at full angular speed both ways
    for k in range(8):
        drive(core, 0.22, 2.84 * (-1) ** k, 0.4, watch=watch)
    assert closest[0] >= RADIUS_M - TOLERANCE_M


@DRIVES
def test_into_a_pillar_and_a_polygon(mode: str) -> None:
    world = room((-1.0, 0.0, 0.0), circles=[{"center": [0.0, 0.0], "radius_m": 0.15}],
                 polygons=[{"points": [[0.0, 1.0], [0.6, 1.0], [0.3, 1.5]]}])
    core = SimCore(world, SimConfig(drive=mode))
    closest = [math.inf]
    drive(core, 0.22, 0.0, 8.0, watch=lambda c, _e: closest.__setitem__(
        0, min(closest[0], math.hypot(*c.truth()[:2]) - 0.15)))
    assert RADIUS_M - TOLERANCE_M <= closest[0] < RADIUS_M + 0.01
    # now head for the triangle's bottom edge (y = 1.0) from below
    core2 = SimCore(replace(world, spawn=(0.3, 0.4, math.pi / 2)), SimConfig(drive=mode))
    ys = []
    drive(core2, 0.22, 0.0, 6.0, watch=lambda c, _e: ys.append(c.truth()[1]))
    assert 1.0 - max(ys) >= RADIUS_M - TOLERANCE_M


@DRIVES
def test_each_new_contact_is_one_collision(mode: str) -> None:
    core = SimCore(room((1.0, 0.0, 0.0)), SimConfig(drive=mode))
    events = []
    watch = lambda _c, e: events.append(e) if e is not None else None  # noqa: E731
    drive(core, 0.22, 0.0, 6.0, watch=watch)
    assert len(events) == 1
    assert events[0].x == pytest.approx(INNER_M - RADIUS_M, abs=0.01)
    drive(core, -0.22, 0.0, 2.0, watch=watch)   # back off
    drive(core, 0.22, 0.0, 4.0, watch=watch)    # and hit it again
    assert len(events) == 2
    assert events[1].stamp > events[0].stamp + 2.0


@DRIVES
def test_sliding_along_a_wall_is_one_collision(mode: str) -> None:
    core = SimCore(room((1.5, -1.5, 0.3)), SimConfig(drive=mode))
    events = []
    drive(core, 0.22, 0.0, 14.0, watch=lambda _c, e: events.append(e) if e else None)
    x, y, _ = core.truth()
    assert x == pytest.approx(INNER_M - RADIUS_M, abs=0.005)
    if mode == "kinematic":
        assert y > -1.0  # slid up along the x = +2 wall (at v sin 0.3)
    # (on tyres that grip sideways, it mostly stays where it met the wall, its wheels slipping)
    assert len(events) == 1


def test_odometry_starts_at_zero_and_matches_truth_without_noise() -> None:
    cfg = SimConfig(drive="kinematic", odom=OdomConfig(wheel_noise_m2_per_m=0.0))
    spawn = (-1.0, 0.5, 0.7)
    core = SimCore(room(spawn), cfg)
    o = core.odometry()
    assert (o.x, o.y, o.theta) == (0.0, 0.0, 0.0)
    drive(core, 0.18, 0.5, 4.0)
    core.odometry()  # v and w are measured since the previous reading: start a window
    drive(core, 0.18, 0.5, 0.02)
    o = core.odometry()
    x, y, theta = core.truth()
    # truth expressed in the odom frame (the spawn pose)
    c, s = math.cos(spawn[2]), math.sin(spawn[2])
    dx, dy = x - spawn[0], y - spawn[1]
    assert o.x == pytest.approx(c * dx + s * dy, abs=1e-6)
    assert o.y == pytest.approx(-s * dx + c * dy, abs=1e-6)
    assert o.theta == pytest.approx(wrap_angle(theta - spawn[2]), abs=1e-6)
    assert o.v_mps == pytest.approx(0.18, abs=1e-6)
    assert o.w_radps == pytest.approx(0.5, abs=1e-6)


@DRIVES
def test_odometry_drifts_and_the_drift_grows_with_distance(mode: str) -> None:
    errors = {1.0: [], 4.0: []}
    for seed in range(12):
        core = SimCore(room((-1.8, -1.5, 0.0)), SimConfig(seed=seed, drive=mode))
        for seconds in (1.0, 4.0):
            drive(core, 0.2, 0.05, seconds - (1.0 if seconds == 4.0 else 0.0))
            o = core.odometry()
            x, y, _ = core.truth()
            errors[seconds].append(math.hypot(o.x - (x + 1.8), o.y - (y + 1.5)))
    e1, e4 = np.mean(errors[1.0]), np.mean(errors[4.0])
    assert e1 > 0  # it drifts
    assert e4 > 1.5 * e1  # and more after rolling further
    assert e4 < 0.05  # but stays odometry-sized (a few cm after 0.8 m)


@DRIVES
def test_odometry_is_still_when_the_robot_is(mode: str) -> None:
    core = SimCore(room(), SimConfig(seed=4, drive=mode))
    for _ in range(400):
        core.step()
    o = core.odometry()
    assert (o.x, o.y, o.theta, o.v_mps, o.w_radps) == (0.0, 0.0, 0.0, 0.0, 0.0)


@DRIVES
def test_noise_is_seeded(mode: str) -> None:
    def run(seed: int) -> tuple:
        core = SimCore(room((-1.0, 0.0, 0.0)), SimConfig(seed=seed, drive=mode))
        drive(core, 0.2, 0.3, 2.0)
        o = core.odometry()
        return o.x, o.y, tuple(core.scan()[:20]), tuple(core.observe_landmarks())

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_outputs_fall_on_whole_steps() -> None:
    core = SimCore(room(), SimConfig())
    due = {name: 0 for name in ("clock", "odom", "scan")}
    for _ in range(200):
        core.step()
        due["clock"] += core.is_due(100.0)
        due["odom"] += core.is_due(50.0)
        due["scan"] += core.is_due(5.0)
    assert core.time_s == pytest.approx(1.0, abs=1e-12)
    assert due == {"clock": 100, "odom": 50, "scan": 5}


def test_config_is_validated_once() -> None:
    with pytest.raises(ConfigError, match="robot.lidar.rate_hz"):
        SimConfig(robot=RobotModel(lidar=LidarModel(rate_hz=7.0)))
    with pytest.raises(ConfigError, match="sim.rtf"):
        SimConfig(rtf=0.0)
    with pytest.raises(ConfigError, match="sim.lidar.caster"):
        LidarConfig(caster="gpu")
    with pytest.raises(ConfigError, match="sim.spawn"):
        SimConfig(spawn=(0.0, math.nan, 0.0))


def test_a_spawn_inside_an_obstacle_is_refused() -> None:
    with pytest.raises(SpawnBlocked, match="inside an obstacle"):
        SimCore(room((1.9, 0.0, 0.0)), SimConfig())  # the centre 5 cm from the wall's face
    SimCore(room((INNER_M - RADIUS_M - 0.001, 0.0, 0.0)), SimConfig())  # touching-close is fine


@DRIVES
def test_the_watchdog_ages_a_stamped_command_from_its_stamp(mode: str) -> None:
    """A Twist stamped by its sender ages from that stamp (ros2_control's diff_drive_controller
    ages a TwistStamped by its header): one that arrives 0.2 s late stops the robot 0.35 s
    after its stamp, not after its arrival; one already older than cmd_timeout_s never moves
    it. Unstamped (0) or stamped ahead of the sim's clock, it ages from its arrival."""
    timeout = SimConfig().body.cmd_timeout_s
    for stamp_lag, moves_until in ((0.2, timeout), (timeout + 0.05, None), (None, timeout)):
        core = SimCore(room((0.0, 0.0, 0.0)), SimConfig(drive=mode))
        for _ in range(100):
            core.step()
        sent = core.time_s
        stamp = 0.0 if stamp_lag is None else sent - stamp_lag
        core.command(0.2, 0.0, stamp)
        moving_at = []
        while core.time_s < sent + 0.6:
            core.step()
            if core.drive.target_v_mps != 0.0:
                moving_at.append(core.time_s)
        origin = sent if stamp_lag is None else stamp
        if moves_until is None:
            assert moving_at == []
        else:
            assert moving_at and moving_at[-1] == pytest.approx(origin + moves_until, abs=0.006)
    core = SimCore(room((0.0, 0.0, 0.0)), SimConfig(drive=mode))
    core.command(0.2, 0.0, 5.0)                             # ahead of the sim's clock (0)
    assert core.drive.last_cmd_s == core.time_s
