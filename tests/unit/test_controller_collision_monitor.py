"""Collision monitor: stop and slow-down zones along the path, scaled with speed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.controller.collision_monitor import (CollisionMonitor, CollisionMonitorConfig,
                                                   arc_centreline, band_centreline, moving_returns,
                                                   path_ahead_in_robot_frame, time_to_contact,
                                                   zone_lengths)

CFG = CollisionMonitorConfig()
MON = CollisionMonitor(CFG)


def blob(x: float, y: float, n: int = 5, spread: float = 0.01) -> np.ndarray:
    """A small obstacle seen as n returns around (x, y) (robot frame)."""
    return np.column_stack((x + spread * np.arange(n) / n, np.full(n, y)))


def test_zones_grow_with_speed():
    assert zone_lengths(0.0, CFG) == (CFG.stop_margin_m, CFG.slow_margin_m)
    stop, slow = zone_lengths(0.2, CFG)
    assert stop == pytest.approx(0.05 + 0.2 * 0.4) and slow == pytest.approx(0.25 + 0.2 * 2.0)
    assert zone_lengths(-0.2, CFG) == (stop, slow)


def test_stop_slow_clear_straight_ahead():
    v = 0.2
    stop, slow = zone_lengths(v, CFG)
    r = CFG.footprint_radius_m
    near = MON.check(blob(r + stop - 0.03, 0.0), v)
    assert near.scale == 0.0 and near.zone == "stop" and "ahead" in near.reason
    mid = MON.check(blob(r + (stop + slow) / 2, 0.0), v)
    assert mid.zone == "slow" and CFG.min_scale < mid.scale < 1.0
    far = MON.check(blob(r + slow + 0.1, 0.0), v)
    assert far.scale == 1.0 and far.zone == "clear" and far.reason == ""
    # at a crawl the stop zone shrinks: the robot may creep closer
    assert MON.check(blob(r + stop - 0.03, 0.0), 0.02).zone != "stop"


def test_slow_scale_ramps_monotonically():
    v = 0.22
    xs = np.linspace(0.3, 0.8, 11)
    scales = [MON.check(blob(x, 0.0), v).scale for x in xs]
    assert all(a <= b for a, b in zip(scales, scales[1:]))
    assert scales[0] < scales[-1]


def test_returns_beside_the_band_slow_but_never_stop():
    half = CFG.footprint_radius_m + CFG.lateral_margin_m
    wide = CFG.footprint_radius_m + CFG.slow_lateral_margin_m
    beside = blob(0.2, half + 0.01)
    assert MON.check(beside, 0.22).zone == "slow"
    assert MON.check(blob(0.05, half + 0.01), 0.22).zone == "slow"
    assert MON.check(blob(0.2, wide + 0.01), 0.22).zone == "clear"
    assert MON.check(blob(-0.1, half + 0.01), 0.22).zone == "clear"        # abreast, behind
    assert MON.check(blob(0.15, half - 0.01), 0.22).zone == "stop"
    assert MON.check(blob(0.15, half + 0.01), 0.22).zone == "slow"


def test_one_stray_return_is_noise():
    assert MON.check(np.array([[0.15, 0.0]]), 0.2).zone == "clear"
    assert CollisionMonitor(CollisionMonitorConfig(min_points=1)).check(
        np.array([[0.15, 0.0]]), 0.2).zone == "stop"


def test_the_band_follows_a_turning_path():
    # the path turns left 90 degrees 0.2 m ahead; an obstacle straight ahead at 0.5 m is off
    # it, one on the turned leg is on it
    path = np.array([[0.2, 0.0], [0.2, 2.0]])
    straight_ahead = blob(0.75, 0.0)
    on_turn = blob(0.2, 0.35)
    assert MON.check(straight_ahead, 0.2, path).zone == "clear"
    assert MON.check(straight_ahead, 0.2).zone != "clear"      # without the path it would count
    res = MON.check(on_turn, 0.2, path)
    assert res.zone in ("stop", "slow") and res.distance_m == pytest.approx(
        0.2 + 0.35 - CFG.footprint_radius_m - CFG.lateral_margin_m, abs=0.03)


def test_backing_up_looks_behind():
    behind = blob(-0.2, 0.0)
    assert MON.check(behind, -0.1).zone == "stop"
    assert MON.check(behind, 0.1).zone == "clear"


def test_band_stops_at_the_path_end():
    c = band_centreline(np.array([[0.1, 0.0]]), 0.5, 1.0)
    assert c[-1] == pytest.approx([0.1, 0.0], abs=0.021)
    assert np.all(np.diff(c[:, 0]) > 0)
    assert len(band_centreline(np.array([[0.0, 0.0]]), 0.5, 1.0)) == 1
    # a goal 0.12 m before a wall: the wall is not in the way of the path's last 0.1 m
    wall = np.column_stack((np.full(20, 0.22), np.linspace(-0.1, 0.1, 20)))
    assert MON.check(wall, 0.1, np.array([[0.1, 0.0]])).zone == "clear"
    assert MON.check(wall, 0.1).zone != "clear"


def test_path_ahead_in_robot_frame_starts_at_the_nearest_point():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    ahead = path_ahead_in_robot_frame(path, (1.0, 0.1, math.pi / 2))
    # nearest point (1, 0) is 0.1 m to the robot's right; (2, 0) is 1 m right, 0.1 behind
    assert ahead[0] == pytest.approx([-0.1, 0.0])
    assert ahead[1] == pytest.approx([-0.1, -1.0])


@pytest.mark.parametrize("field, value", [("stop_time_s", -1.0), ("min_scale", 0.0),
                                          ("min_points", 0), ("slow_margin_m", 0.01)])
def test_bad_config_names_the_key(field, value):
    with pytest.raises(ValueError, match=f"collision_monitor.{field}"):
        CollisionMonitorConfig(**{field: value})


def test_a_return_the_path_leads_away_from_does_not_stop():
    """Pushed against a wall (a return 0.115 m from the centre, 1 cm from the footprint, within
    the band's 0.125 m): driving away from it is free, driving into it stops."""
    mon = CollisionMonitor()
    wall = np.column_stack([np.arange(-0.3, 0.4, 0.005), np.full(140, -0.115)])  # to the right
    away = np.column_stack([np.linspace(0, 0.6, 31) * 0.7, np.linspace(0, 0.6, 31) * 0.7])
    assert mon.check(wall, 0.1, away).zone != "stop"                    # diagonally left
    into = np.column_stack([np.linspace(0, 0.3, 16), -np.linspace(0, 0.3, 16)])
    assert mon.check(wall, 0.1, into).zone == "stop"                    # diagonally right
    ahead = np.array([[0.13, 0.0], [0.13, 0.01]])                        # touching ahead
    straight = np.column_stack([np.linspace(0, 0.6, 31), np.zeros(31)])
    assert mon.check(ahead, 0.1, straight).zone == "stop"
    # touching ahead-left, the path veering right: the robot first moves along its heading
    front = np.column_stack([np.full(40, 0.11), np.linspace(0.0, 0.2, 40)])
    veer = np.column_stack([np.linspace(0, 0.4, 21) * 0.7, -np.linspace(0, 0.4, 21) * 0.7])
    assert mon.check(front, 0.1, veer).zone == "stop"
    # sliding along it (the blocked corridor's crate face, 1 cm from the footprint): stop
    face = np.column_stack([np.arange(-0.1, 0.4, 0.005), np.full(100, -0.115)])
    assert mon.check(face, 0.1, straight).zone == "stop"


def test_the_stop_zone_also_lies_along_the_commanded_arc():
    """3 cm off its path towards a door frame's corner (pure pursuit cutting a bend, or lag),
    the robot's centre passes 0.115 m from the corner: the band along the path, 0.145 m from
    it, only slows; on the arc of the commanded twist the corner caps the speed at the one
    whose stop zone ends short of it, and stops the robot within the stop zone of min_scale
    of its speed, unless it steers away."""
    edge = np.column_stack((np.linspace(0.14, 0.3, 33), np.full(33, 0.115)))
    side = np.column_stack((np.full(33, 0.14), np.linspace(0.115, 0.275, 33)))
    corner = np.vstack((edge, side))
    path = np.column_stack((np.linspace(0.0, 0.8, 41), np.full(41, -0.03)))
    band = MON.check(corner, 0.2, path)                                  # the path's band
    assert band.zone == "slow" and band.v_cap_mps == math.inf
    cfg = MON.config
    for w in (0.0, 0.4):                                                 # straight, cutting left
        arc = MON.check(corner, 0.2, path, w)
        assert arc.zone == "slow" and "commanded arc" in arc.reason
        # touched after about 0.09 m of travel: 0.10-0.11 m/s stops 0.09 m ahead
        assert arc.v_cap_mps == pytest.approx(0.107, abs=0.01)
        assert cfg.stop_margin_m + arc.v_cap_mps * cfg.stop_time_s <= 0.095
    near = MON.check(corner - [0.04, 0.0], 0.2, path, 0.0)               # 0.05 m of travel
    assert near.zone == "stop" and "commanded arc" in near.reason
    # steering back to the path: clear of the arc, or slowed on it, never stopped
    assert MON.check(corner, 0.2, path, -0.4).v_cap_mps == math.inf
    assert MON.check(corner - [0.04, 0.0], 0.2, path, -0.4).zone == "slow"
    # backing up along an arc looks behind, along that arc
    assert MON.check(-corner, -0.2, None, 0.0).zone == "stop"
    assert MON.check(-corner, -0.2, None, -0.4).zone != "stop"
    assert MON.check(-corner, -0.2, None).zone == "stop"                 # straight behind


def test_arc_centreline_is_the_unicycle_arc():
    for v, w in ((0.2, 0.0), (0.2, 1.0), (-0.1, 0.5), (0.05, -2.0)):
        arc = arc_centreline(v, w, 0.3)
        steps = np.hypot(*np.diff(arc, axis=0).T)
        assert steps.max() <= 0.0201 and np.ptp(steps) < 1e-9     # even chords
        # integrate the unicycle for the same travel
        t = 0.3 / abs(v)
        n = 20000
        th = np.cumsum(np.full(n, w * t / n)) - w * t / n
        end = np.array([np.sum(v * np.cos(th)) * t / n, np.sum(v * np.sin(th)) * t / n])
        assert np.hypot(*(arc[-1] - end)) < 1e-4


# -- returns moving toward the robot (two scans) ---------------------------------------------

def disc_returns(cx: float, cy: float, radius: float = 0.22, seen_from=(0.0, 0.0),
                 n: int = 24) -> np.ndarray:
    """The half of a walker's disc facing `seen_from`, as lidar returns (map frame)."""
    face = math.atan2(seen_from[1] - cy, seen_from[0] - cx)
    a = face + np.linspace(-math.pi / 2, math.pi / 2, n)
    return np.column_stack((cx + radius * np.cos(a), cy + radius * np.sin(a)))


def wall(y: float, x0: float = -1.5, x1: float = 1.5, step: float = 0.02) -> np.ndarray:
    xs = np.arange(x0, x1, step)
    return np.column_stack((xs, np.full(len(xs), y)))


def test_a_walker_crossing_is_moving_and_a_wall_is_not():
    # a walker 0.7 m/s across the robot's way, 0.6 m ahead; walls on both sides
    dt = 0.2
    before = np.vstack((wall(0.7), wall(-0.7), disc_returns(0.6, -0.45)))
    now = np.vstack((wall(0.7), wall(-0.7), disc_returns(0.6, -0.45 + 0.7 * dt)))
    mv = moving_returns(now, before, dt, (0.0, 0.0), CFG)
    assert len(mv) >= 5
    assert np.all(np.abs(mv[:, 0] - 0.6) < 0.25)                  # only the walker's returns
    assert np.median(mv[:, 3]) == pytest.approx(0.7, abs=0.25)    # moving +y
    # the walls alone, seen after a 4 cm pose correction of the robot: nothing moves
    shifted = np.vstack((wall(0.7), wall(-0.7))) + (0.04, 0.01)
    assert len(moving_returns(shifted, np.vstack((wall(0.7), wall(-0.7))), dt, (0.0, 0.0),
                              CFG)) == 0


def test_time_to_contact_of_a_crossing_walker_and_of_one_walking_away():
    # robot frame, robot at the origin driving +x at 0.22 m/s; a walker's near side 0.2 m
    # ahead, 0.3 m to the right, crossing at 0.7 m/s: it reaches the footprint in about 0.3 s
    crossing = np.array([[0.2, -0.3, 0.0, 0.7], [0.25, -0.28, 0.0, 0.7], [0.18, -0.32, 0.0, 0.7]])
    t = time_to_contact(crossing, 0.22, CFG)
    assert 0.1 < t < 0.6
    # the same walker 0.5 m ahead passes in front (0.39 m from the robot's centre at most)
    ahead = crossing + (0.3, 0.0, 0.0, 0.0)
    assert time_to_contact(ahead, 0.22, CFG) == math.inf
    away = crossing.copy()
    away[:, 3] = -0.7
    assert time_to_contact(away, 0.22, CFG) == math.inf
    # one stray moving return is not enough (min_points)
    assert time_to_contact(crossing[:1], 0.22, CFG) == math.inf
    # within the radius and still closing in: contact now; receding: none
    touching = np.array([[0.12, 0.0, -0.5, 0.0], [0.13, 0.01, -0.5, 0.0]])
    assert time_to_contact(touching, 0.0, CFG) == 0.0
    touching[:, 2] = 0.5
    assert time_to_contact(touching, 0.0, CFG) == math.inf
    off = CollisionMonitorConfig(approach_horizon_s=0.0)
    assert time_to_contact(crossing, 0.22, off) == math.inf


def test_a_walker_moving_across_the_front_within_the_hold_holds_a_creeping_robot():
    # robot creeping +x at 0.06 m/s; a walker's near side 0.1 m ahead of the footprint's front,
    # 0.1 m to the side, walking away sideways (+y) at 0.5 m/s: no straight line brings it
    # nearer, but starting off into it would touch it
    beside = np.array([[0.18, 0.10, 0.0, 0.5], [0.20, 0.08, 0.0, 0.5], [0.16, 0.12, 0.0, 0.5]])
    far = CollisionMonitorConfig(approach_hold_m=0.0)
    assert time_to_contact(beside, 0.06, far) == math.inf          # the approach alone misses it
    assert time_to_contact(beside, 0.06, CFG) == 0.0
    assert time_to_contact(beside, 0.22, CFG) == 0.0
    # backing away from it, or standing: not held (the robot does not drive toward it)
    assert time_to_contact(beside, -0.1, CFG) == math.inf
    assert time_to_contact(beside, 0.0, CFG) == math.inf
    # the same walker behind the robot's centre does not hold it going forward
    behind = beside * (-1.0, 1.0, 1.0, 1.0)
    assert time_to_contact(behind, 0.1, CFG) == math.inf
    # one stray moving return is not enough (min_points)
    assert time_to_contact(beside[:1], 0.1, CFG) == math.inf


def test_a_scan_placed_at_a_lagging_estimate_while_turning_makes_false_movers():
    # the robot turns in place at 1.5 rad/s facing a wall 0.25 m ahead (a pillar, a corner),
    # walls 0.6 m to either side; the second scan, 0.2 s later, is placed in the map at an
    # estimate 0.2 s old (a loaded machine at a high rtf): the walls' returns seem to move,
    # and those ahead stop the robot; placed at the estimate carried on with the commands
    # sent since (extrapolate_pose, as the controller node does), none move
    from services.controller.core import extrapolate_pose
    front = wall(0.25, -0.6, 0.6)[:, ::-1]                       # x = 0.25, y in -0.6..0.6
    walls = np.vstack((front, wall(0.6, -1.5, 0.25), wall(-0.6, -1.5, 0.25)))

    def seen_from(theta: float) -> np.ndarray:        # the returns in the robot frame
        c, s = math.cos(theta), math.sin(theta)
        return np.column_stack((c * walls[:, 0] + s * walls[:, 1],
                                -s * walls[:, 0] + c * walls[:, 1]))

    def placed(points: np.ndarray, theta: float) -> np.ndarray:  # back in the map frame
        c, s = math.cos(theta), math.sin(theta)
        return np.column_stack((c * points[:, 0] - s * points[:, 1],
                                s * points[:, 0] + c * points[:, 1]))

    dt, w = 0.2, 1.5
    second = seen_from(w * dt)
    stale = moving_returns(placed(second, 0.0), walls, dt, (0.0, 0.0), CFG)
    assert time_to_contact(stale, 0.05, CFG) == 0.0   # map frame = robot frame at theta 0
    _, _, theta = extrapolate_pose((0.0, 0.0, 0.0), 0.0, dt, [(0.0, 0.0, w)])
    assert theta == pytest.approx(w * dt)
    assert len(moving_returns(placed(second, theta), walls, dt, (0.0, 0.0), CFG)) == 0
