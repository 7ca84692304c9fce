"""Sim sensors: lidar ranges against analytic distances, the two ray casters against each
other, landmark visibility and the range-bearing model."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError
from common.geometry import wrap_angle
from services.sim.config import LandmarkSensorConfig, LidarConfig, SimConfig
from services.sim.core import SimCore
from services.sim.sensors import NumpyCaster, PymunkCaster
from services.sim.worlds import World, load_world, parse_world

INNER_M = 1.95  # inner faces of the test room's walls (centre lines at +-2, 0.1 m thick)
SIGMA_M = 0.01


def room(spawn: tuple[float, float, float], half_m: float = 2.0, **extra: object) -> World:
    data: dict[str, object] = {
        "spawn": list(spawn),
        "walls": [{"points": [[-half_m, -half_m], [half_m, -half_m], [half_m, half_m],
                              [-half_m, half_m]], "thickness_m": 0.1, "closed": True}]}
    data.update(extra)
    return parse_world(data, "test-room", Path("."))


def analytic_ranges(x: float, y: float, angles: np.ndarray, inner: float) -> np.ndarray:
    """Distance from (x, y) along each angle to the inside of the square [-inner, inner]^2."""
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (inner - x) / c, np.where(c < 0, (-inner - x) / c, np.inf))
        ty = np.where(s > 0, (inner - y) / s, np.where(s < 0, (-inner - y) / s, np.inf))
    return np.minimum(tx, ty)


@pytest.mark.parametrize("caster", ["numpy", "pymunk"])
def test_lidar_matches_analytic_distances_to_walls(caster: str) -> None:
    pose = (0.3, -0.45, 0.4)
    core = SimCore(room(pose), SimConfig(seed=1, lidar=LidarConfig(caster=caster)))
    world_angles = core.lidar.angles + pose[2]
    expect = analytic_ranges(pose[0], pose[1], world_angles, INNER_M)
    assert np.allclose(core.lidar.true_ranges(*pose), expect, atol=1e-9)
    scan = core.scan()
    assert scan.dtype == np.float32 and scan.shape == (360,)
    err = scan.astype(float) - expect
    assert np.mean(np.abs(err) <= 3 * SIGMA_M) >= 0.99  # 3 sigma holds for 99.7 % of beams
    assert np.all(np.abs(err) <= 5 * SIGMA_M)
    assert abs(err.mean()) < 3 * SIGMA_M / math.sqrt(360) * 2
    assert 0.8 * SIGMA_M < err.std() < 1.2 * SIGMA_M


def test_beams_are_counter_clockwise_from_angle_min() -> None:
    core = SimCore(room((0.0, 1.0, 0.0)), SimConfig(seed=2))
    r = core.lidar.true_ranges(0.0, 1.0, 0.0)
    assert core.lidar.angle_increment == pytest.approx(2 * math.pi / 360)
    assert r[0] == pytest.approx(INNER_M)          # ahead (+x)
    assert r[90] == pytest.approx(INNER_M - 1.0)   # left (+y): the near wall
    assert r[270] == pytest.approx(INNER_M + 1.0)  # right (-y): the far wall


def test_nothing_within_range_is_inf() -> None:
    # a 12 m room: from its centre every wall is 5.95 m away, beyond the 3.5 m range
    core = SimCore(room((0.0, 0.0, 0.0), half_m=6.0), SimConfig(seed=3))
    assert np.all(np.isinf(core.scan()))
    # near one wall only the beams that reach it within 3.5 m return
    core = SimCore(room((0.0, 4.0, 0.0), half_m=6.0), SimConfig(seed=3))
    scan = core.scan()
    angles = core.lidar.angles
    expect = analytic_ranges(0.0, 4.0, angles, 5.95)
    finite = np.isfinite(scan)
    assert np.array_equal(finite, expect <= 3.5)
    assert np.all(scan[finite] <= 3.5) and np.all(scan[finite] >= 0.12)


def test_lidar_sees_pillars() -> None:
    world = room((-1.0, 0.0, 0.0), circles=[{"center": [0.5, 0.0], "radius_m": 0.15}])
    core = SimCore(world, SimConfig())
    assert core.lidar.true_ranges(-1.0, 0.0, 0.0)[0] == pytest.approx(1.35)


@pytest.mark.parametrize("name", ["turtlebot3_world", "house", "paper"])
def test_numpy_and_pymunk_casters_agree_on_every_world(name: str) -> None:
    world = load_world(name)
    core = SimCore(world, SimConfig())
    np_cast = NumpyCaster(world.polygons, world.circles)
    pm_cast = PymunkCaster(core.space)
    grid = core.occupancy_grid()
    free = np.argwhere(np.asarray(grid.data) == 0)
    rng = np.random.default_rng(11)
    angles = np.linspace(-math.pi, math.pi, 181)
    for r, c in free[rng.choice(len(free), 15, replace=False)]:
        x = grid.origin_x + (c + 0.5) * grid.resolution
        y = grid.origin_y + (r + 0.5) * grid.resolution
        a = np_cast.cast(x, y, angles, 3.5)
        b = pm_cast.cast(x, y, angles, 3.5)
        assert np.array_equal(np.isfinite(a), np.isfinite(b))
        assert np.allclose(a[np.isfinite(a)], b[np.isfinite(b)], atol=1e-6)


def _divided_room() -> World:
    # a wall along x = 0 from y = -2 to 1; the gap above y = 1 keeps the halves joined
    return room((-1.0, -1.0, 0.0), walls=[
        {"points": [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]], "thickness_m": 0.1,
         "closed": True},
        {"points": [[0.0, -2.0], [0.0, 1.0]], "thickness_m": 0.1}],
        landmarks=[{"at": [1.0, -1.0], "id": 7},    # behind the dividing wall
                   {"at": [-1.0, 0.5], "id": 3},    # in view, to the robot's left
                   {"at": [-1.5, -1.5], "id": 4}])  # in view, behind and to the right


def test_a_landmark_behind_a_wall_is_not_reported() -> None:
    core = SimCore(_divided_room(), SimConfig(seed=5))
    seen = {i for i, _r, _b in core.observe_landmarks()}
    assert seen == {3, 4}
    # both sensors' casters agree on the line of sight
    sensor = core.landmark_sensor
    sensor.caster = NumpyCaster(core.world.polygons, core.world.circles)
    assert {sensor.landmarks[i].id for i in sensor.visible(-1.0, -1.0)} == {3, 4}


def test_landmark_range_and_bearing() -> None:
    cfg = SimConfig(seed=6, landmarks=LandmarkSensorConfig(range_sigma_m=0.0,
                                                           bearing_sigma_rad=0.0))
    core = SimCore(_divided_room(), cfg)
    obs = {i: (r, b) for i, r, b in core.observe_landmarks()}
    assert obs[3] == (pytest.approx(1.5), pytest.approx(math.pi / 2))
    assert obs[4][0] == pytest.approx(math.hypot(0.5, 0.5))
    assert obs[4][1] == pytest.approx(wrap_angle(math.atan2(-0.5, -0.5)))


def test_landmark_noise_and_range_limit() -> None:
    world = room((-1.5, 0.0, 0.0), half_m=3.0, landmarks=[{"at": [1.9, 0.0]},
                                                         {"at": [2.1, 0.0]}])
    cfg = SimConfig(seed=8, landmarks=LandmarkSensorConfig(range_sigma_m=0.05,
                                                           bearing_sigma_rad=0.02))
    core = SimCore(world, cfg)
    ranges, bearings = [], []
    for _ in range(400):
        obs = core.observe_landmarks()
        assert [i for i, _r, _b in obs] == [0]  # 3.4 m in range, 3.6 m beyond 3.5 m
        ranges.append(obs[0][1])
        bearings.append(obs[0][2])
    assert np.mean(ranges) == pytest.approx(3.4, abs=0.01)
    assert np.std(ranges) == pytest.approx(0.05, rel=0.15)
    assert np.mean(bearings) == pytest.approx(0.0, abs=0.005)
    assert np.std(bearings) == pytest.approx(0.02, rel=0.15)


def test_a_landmark_nearer_than_the_minimum_range_is_not_reported() -> None:
    """Standing over a landmark: no observation with a range below min_range_m (a noisy range
    clamped at 0 was one that localization dropped), and the far one still reported."""
    world = room((0.0, 0.0, 0.0), landmarks=[{"at": [0.05, 0.0], "id": 1},
                                             {"at": [1.0, 0.0], "id": 2}])
    core = SimCore(world, SimConfig(seed=9))
    near = 0
    for _ in range(200):
        obs = core.observe_landmarks()
        assert all(r >= core.landmark_sensor.cfg.min_range_m for _i, r, _b in obs), obs
        assert 2 in {i for i, _r, _b in obs}
        near += any(i == 1 for i, _r, _b in obs)
    # 0.05 m by truth, 0.05 m of noise: P(measured >= 0.12) = 1 - Phi(1.4), about 8 %
    assert 0 < near < 40


def test_the_landmark_minimum_range_must_be_below_the_maximum() -> None:
    with pytest.raises(ConfigError, match="sim.landmarks.min_range_m: must be below"):
        LandmarkSensorConfig(min_range_m=4.0, max_range_m=3.5)
