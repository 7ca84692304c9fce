"""Unit tests of the controller core: the regulation maths alone, then the PathFollower driving
a unicycle model that the test integrates itself (seeded, sim time only)."""

from __future__ import annotations

import dataclasses

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from common.geometry import wrap_angle
from services.controller import core, rpp
from services.controller.config import ControllerConfig
from services.controller.core import Command, PathFollower, PolylinePath
from services.controller.rpp import RppConfig

CFG = ControllerConfig()
RPP = RppConfig()
"""RPP's own table, `[controller.rpp]`: the default CFG uses it."""


# --------------------------------------------------------------------------------------------
# A unicycle world for the follower
# --------------------------------------------------------------------------------------------


@dataclass
class Run:
    commands: list[tuple[float, Command]] = field(default_factory=list)
    truth: list[tuple[float, float, float, float]] = field(default_factory=list)
    driven_m: float = 0.0

    @property
    def last(self) -> Command:
        return self.commands[-1][1]

    @property
    def end_t(self) -> float:
        return self.commands[-1][0]

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.truth[-1][1:]


def drive(path, pose0=(0.0, 0.0, 0.0), cfg: ControllerConfig = CFG, goal_theta=None,
          t_max_s: float = 90.0, obstacles: np.ndarray | None = None, stuck: bool = False,
          pose_noise: tuple[float, float] = (0.0, 0.0), lag_s: float = 0.0, seed: int = 0,
          on_tick=None, pose_delay_s: float = 0.0) -> Run:
    """Integrate v, w with 5 ms Euler steps; the follower runs at cfg.rate_hz on the truth pose
    (plus optional Gaussian noise). `obstacles` are world points the 'lidar' returns each tick
    (within 3.5 m). `stuck` wheels spin but the robot does not move. `lag_s` is a first-order
    actuator lag. `on_tick(t, follower)` may change the world (returns new obstacles or None).
    `pose_delay_s`: the follower gets the pose of that long ago, with its stamp (a lagging
    localization)."""
    rng = np.random.default_rng(seed)
    f = PathFollower(cfg)
    f.set_path(np.asarray(path, dtype=float), goal_theta)
    x, y, th = pose0
    v = w = v_cmd = w_cmd = 0.0
    phys = 0.005
    per_tick = int(round(cfg.period_s / phys))
    run = Run()
    history: list[tuple[float, float, float, float]] = []
    t = 0.0
    k = 0
    while t <= t_max_s:
        if k % per_tick == 0:
            if on_tick is not None:
                changed = on_tick(t, f)
                if changed is not None:
                    obstacles = changed
            pts = None
            if obstacles is not None:
                c, s = math.cos(th), math.sin(th)
                d = np.asarray(obstacles, dtype=float) - (x, y)
                pts = np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))
                pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= 3.5]
            history.append((t, x, y, th))
            t_pose, px, py, pth = next((h for h in reversed(history)
                                        if h[0] <= t - pose_delay_s + 1e-9), history[0])
            meas = (px + rng.normal(0, pose_noise[0]), py + rng.normal(0, pose_noise[0]),
                    wrap_angle(pth + rng.normal(0, pose_noise[1])))
            cmd = f.compute(meas, t, pts, t_pose)
            run.commands.append((t, cmd))
            run.truth.append((t, x, y, th))
            v_cmd, w_cmd = cmd.v, cmd.w
            if cmd.state in (core.SUCCEEDED, core.FAILED, core.IDLE):
                break
        if lag_s > 0:
            v += (v_cmd - v) * min(phys / lag_s, 1.0)
            w += (w_cmd - w) * min(phys / lag_s, 1.0)
        else:
            v, w = v_cmd, w_cmd
        if not stuck:
            nx, ny = x + v * math.cos(th) * phys, y + v * math.sin(th) * phys
            run.driven_m += math.hypot(nx - x, ny - y)
            x, y = nx, ny
            th = wrap_angle(th + w * phys)
        t = round(t + phys, 9)
        k += 1
    run.truth.append((t, x, y, th))
    return run


def path_length(path) -> float:
    p = np.asarray(path, dtype=float)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


def max_deviation(run: Run, path) -> float:
    poly = PolylinePath(np.asarray(path, dtype=float))
    return max(float(np.hypot(*(poly.project(np.array([x, y]), 0.0, 1e9)[1] - (x, y))))
               for _, x, y, _ in run.truth)


STRAIGHT = [(0.0, 0.0), (2.0, 0.0)]
L_SHAPE = [(0.0, 0.0), (1.5, 0.0), (1.5, 1.2)]
ARC = [(math.sin(a), 1.0 - math.cos(a)) for a in np.linspace(0.0, math.pi, 60)]  # r = 1 m
ZIGZAG = [(0.0, 0.0), (1.0, 0.5), (1.5, -0.3), (2.5, 0.2)]
GRID_L = [(0.05 * i, 0.0) for i in range(30)] + [(1.45, 0.05 * i) for i in range(1, 20)]
STAIRS = [(0.05 * ((i + 1) // 2), 0.05 * (i // 2)) for i in range(61)]


# --------------------------------------------------------------------------------------------
# The regulation maths
# --------------------------------------------------------------------------------------------


def test_lookahead_scales_with_speed_and_is_clamped():
    assert CFG.params is RPP or CFG.params == RPP
    assert rpp.lookahead_distance(0.0, RPP) == RPP.min_lookahead_m
    assert rpp.lookahead_distance(0.22, RPP) == pytest.approx(0.22 * RPP.lookahead_time_s)
    assert 0.25 <= rpp.lookahead_distance(0.22, RPP) <= 0.35  # "about 0.3 m" at full speed
    assert rpp.lookahead_distance(5.0, RPP) == RPP.max_lookahead_m
    assert rpp.lookahead_distance(-0.22, RPP) == rpp.lookahead_distance(0.22, RPP)
    fixed = replace(RPP, lookahead_time_s=0.0)
    assert rpp.lookahead_distance(0.1, fixed) == fixed.lookahead_m


def test_curvature_is_that_of_the_arc_through_the_carrot():
    rng = np.random.default_rng(1)
    for _ in range(50):
        r = rng.uniform(0.2, 5.0) * rng.choice([-1.0, 1.0])
        a = rng.uniform(0.05, 1.5)
        # A point on the circle of radius r tangent to the x axis at the origin.
        carrot = np.array([abs(r) * math.sin(a), r * (1.0 - math.cos(a))])
        assert rpp.curvature(carrot) == pytest.approx(1.0 / r, rel=1e-9)
    assert rpp.curvature(np.array([1.0, 0.0])) == 0.0
    assert rpp.curvature(np.array([0.0, 0.0])) == 0.0


def test_regulation_caps_curvature_obstacles_corners_and_approach():
    v_max = CFG.robot.max_linear_mps
    assert rpp.regulated_linear_velocity(0.0, 10.0, math.inf, RPP, CFG) == v_max
    # Curvature: radius 0.2 m below r_min = 0.4 m halves the speed.
    assert rpp.regulated_linear_velocity(5.0, 10.0, math.inf, RPP, CFG) == pytest.approx(
        v_max / 2)
    assert rpp.regulated_linear_velocity(1e6, 10.0, math.inf, RPP,
                                         CFG) == RPP.min_regulated_speed_mps
    # Approach: constant deceleration, v_max sqrt(d / d_a); never below the floor.
    quarter = rpp.regulated_linear_velocity(0.0, RPP.approach_distance_m / 4, math.inf, RPP,
                                            CFG)
    assert quarter == pytest.approx(v_max / 2)
    assert rpp.regulated_linear_velocity(0.0, 1e-4, math.inf, RPP,
                                         CFG) == RPP.min_approach_speed_mps
    linear = replace(RPP, approach_profile="linear")
    assert rpp.regulated_linear_velocity(0.0, RPP.approach_distance_m / 4, math.inf,
                                          linear, CFG) == pytest.approx(v_max / 4)
    # Obstacles: slower as the clearance shrinks, full speed beyond the slow-down distance.
    speeds = [rpp.obstacle_speed(c, RPP, CFG) for c in (0.06, 0.15, 0.3, 0.39, 0.5)]
    assert speeds == sorted(speeds) and speeds[-1] == v_max
    assert speeds[0] >= RPP.min_obstacle_speed_mps
    assert rpp.regulated_linear_velocity(0.0, 10.0, 0.15, RPP, CFG) == pytest.approx(speeds[1])
    # Corners: a constant-deceleration profile that stops at the corner (down to the floor).
    a = RPP.corner_decel_mps2
    assert rpp.regulated_linear_velocity(0.0, 10.0, math.inf, RPP, CFG, 0.02) == pytest.approx(
        math.sqrt(2 * a * 0.02))
    assert rpp.regulated_linear_velocity(0.0, 10.0, math.inf, RPP, CFG, 0.2) == v_max
    assert rpp.corner_speed(0.0, RPP, v_max) == RPP.min_corner_speed_mps
    assert rpp.corner_speed(math.inf, RPP, v_max) == v_max


def test_rotate_to_heading_never_overshoots_under_the_acceleration_limit():
    for target in (0.05, 0.5, math.pi / 2, -2.5, math.pi):
        heading, w_prev = 0.0, 0.0
        peak = 0.0
        for _ in range(200):
            err = wrap_angle(target - heading)
            w = core.rotate_to_heading(err, CFG)
            _, w = core.limit_acceleration(0.0, w, 0.0, w_prev, CFG.period_s, CFG)
            heading += w * CFG.period_s
            w_prev = w
            peak = max(peak, abs(w))
            # Never past the target (the sign of the error never flips beyond a hair).
            assert wrap_angle(target - heading) * math.copysign(1.0, target) > -1e-3
        assert abs(wrap_angle(target - heading)) < 1e-3
        assert peak <= CFG.robot.max_angular_radps + 1e-12
    assert core.rotate_to_heading(0.0, CFG) == 0.0


def test_acceleration_limits_clamp_around_the_previous_command():
    v, w = core.limit_acceleration(0.22, -2.84, 0.0, 0.0, 0.05, CFG)
    assert v == pytest.approx(CFG.robot.max_linear_accel_mps2 * 0.05)
    assert w == pytest.approx(-CFG.robot.max_angular_accel_radps2 * 0.05)
    assert core.limit_acceleration(0.1, 0.1, 0.1, 0.1, 0.05, CFG) == (0.1, 0.1)


def test_collision_check_looks_in_the_direction_of_motion_only():
    one = replace(CFG, obstacle_min_returns=1)  # the geometry, return by return
    r = CFG.robot.footprint_radius_m + CFG.stop_margin_m
    ahead = np.array([[r - 0.01, 0.0]])
    assert core.collision_imminent(ahead, 1.0, one)[0]
    assert not core.collision_imminent(-ahead, 1.0, one)[0]  # behind when driving forward
    assert core.collision_imminent(-ahead, -1.0, one)[0]  # ... ahead when reversing
    assert not core.collision_imminent(np.array([[r + 0.01, 0.0]]), 1.0, one)[0]
    assert not core.collision_imminent(np.array([[0.0, 0.14]]), 1.0, one)[0]  # beside
    # Inside footprint + margin but off the swept corridor |y| < r: it passes beside.
    assert not core.collision_imminent(np.array([[0.08, 0.11]]), 1.0, one)[0]
    # In the corridor, touched after x - sqrt(r^2 - y^2) of travel: 4.8 cm (stop), 7.8 cm (go).
    assert core.collision_imminent(np.array([[0.08, 0.10]]), 1.0, one)[0]
    assert not core.collision_imminent(np.array([[0.11, 0.10]]), 1.0, one)[0]
    assert core.forward_clearance(np.array([[0.11, 0.10]]), 1.0, one) == pytest.approx(
        0.11 - math.sqrt(0.105 ** 2 - 0.01))
    assert not core.collision_imminent(np.array([[0.05, 0.2]]), 1.0, one)[0]  # off the corridor
    assert not core.collision_imminent(None, 1.0, one)[0]
    assert not core.collision_imminent(np.zeros((0, 2)), 1.0, one)[0]
    blocked, clearance = core.collision_imminent(np.array([[0.14, 0.05], [1.0, 0.0]]), 1.0, one)
    assert blocked and clearance == pytest.approx(0.14 - math.sqrt(0.105 ** 2 - 0.05 ** 2))
    assert core.forward_clearance(np.array([[0.5, 0.0]]), 1.0, one) == pytest.approx(0.395)



def test_one_stray_return_is_noise_two_are_an_obstacle():
    assert CFG.obstacle_min_returns == 2
    assert not core.collision_imminent(np.array([[0.12, 0.0], [1.0, 0.0]]), 1.0, CFG)[0]
    blocked, clearance = core.collision_imminent(np.array([[0.12, 0.0], [0.13, 0.01]]), 1.0, CFG)
    assert blocked and clearance == pytest.approx(0.13 - math.sqrt(0.105 ** 2 - 0.01 ** 2))


def lds01_scan(rng, wall_y: float | None = None, wall_x: float | None = None) -> np.ndarray:
    """360 ranges (1 deg, from -pi) of an infinite wall y = wall_y or x = wall_x, 1 cm noise."""
    a = -math.pi + np.arange(360) * (2 * math.pi / 360)
    with np.errstate(divide="ignore", invalid="ignore"):
        if wall_y is not None:
            r = np.where(np.sin(a) > 1e-6, wall_y / np.sin(a), np.inf)
        else:
            r = np.where(np.cos(a) > 1e-6, wall_x / np.cos(a), np.inf)
    r = r + rng.normal(0.0, 0.01, 360)
    return np.where((r >= 0.12) & (r <= 3.5), r, np.inf)


def test_median_filter_keeps_walls_and_drops_noise_beside_the_path():
    rng = np.random.default_rng(7)
    inc = 2 * math.pi / 360
    # A wall 0.112 m beside the centre (7 mm from the footprint), parallel to the motion: the
    # paper world's box corner passed with a few centimetres of EKF error. Raw returns stop the
    # robot in about half the scans (it crawls or gets stuck); filtered, in about 1 in 20.
    raw = filtered = 0
    for _ in range(300):
        r = lds01_scan(rng, wall_y=0.112)
        raw += core.collision_imminent(core.scan_to_points(-math.pi, inc, 0.12, 3.5, r, 1),
                                       1.0, replace(CFG, obstacle_min_returns=1))[0]
        filtered += core.collision_imminent(core.scan_to_points(-math.pi, inc, 0.12, 3.5, r),
                                            1.0, CFG)[0]
    assert raw > 120 and filtered <= 30
    # A wall 0.14 m ahead stops it in every scan; one at 0.5 m in none.
    for _ in range(100):
        pts = core.scan_to_points(-math.pi, inc, 0.12, 3.5, lds01_scan(rng, wall_x=0.14))
        assert core.collision_imminent(pts, 1.0, CFG)[0]
        pts = core.scan_to_points(-math.pi, inc, 0.12, 3.5, lds01_scan(rng, wall_x=0.5))
        assert not core.collision_imminent(pts, 1.0, CFG)[0]


def test_scan_to_points_geometry():
    r = np.array([1.0, np.inf, 2.0, 0.05, 4.0], dtype=np.float32)
    pts = core.scan_to_points(0.0, math.pi / 2, 0.12, 3.5, r, median_window=1)
    assert pts == pytest.approx(np.array([[1.0, 0.0], [-2.0, 0.0]]), abs=1e-6)
    # A lone return among no-returns is removed by the median; a run of returns is kept.
    r = np.full(360, np.inf)
    r[10] = 1.0
    r[100:110] = 1.0
    pts = core.scan_to_points(-math.pi, 2 * math.pi / 360, 0.12, 3.5, r)
    assert len(pts) == 10 and np.hypot(pts[:, 0], pts[:, 1]) == pytest.approx(np.ones(10))
    # The median wraps round a full turn: beam 0's neighbours include beam 359.
    r = np.full(360, np.inf)
    r[[359, 0, 1]] = 1.0
    assert len(core.scan_to_points(-math.pi, 2 * math.pi / 360, 0.12, 3.5, r)) == 3


# --------------------------------------------------------------------------------------------
# The path geometry
# --------------------------------------------------------------------------------------------


def test_polyline_drops_duplicates_and_projects_forward_only():
    p = PolylinePath(np.array([[0, 0], [0, 0], [2, 0], [2, 0], [2, 1], [0, 1], [0, 0.05]]))
    assert len(p.points) == 5 and p.length == pytest.approx(5.95)
    s, q = p.project(np.array([1.0, 0.2]), 0.0, 10.0)
    assert s == pytest.approx(1.0) and q == pytest.approx([1.0, 0.0])
    # The path comes back near its start; from progress 4.5 m the robot at (0.5, 0.1) projects on
    # the last leg, never back onto the first one.
    s, q = p.project(np.array([0.1, 0.1]), 4.5, 10.0)
    assert s >= 4.5 and q[0] == pytest.approx(0.0)
    single = PolylinePath(np.array([[1.0, 2.0]]))
    assert single.length == 0.0
    assert single.project(np.zeros(2), 0.0, 1.0)[1] == pytest.approx([1, 2])
    with pytest.raises(ValueError):
        PolylinePath(np.zeros((0, 2)))


def test_lookahead_point_on_the_circle_capped_at_corner_and_goal():
    p = PolylinePath(np.array(L_SHAPE))
    carrot = core.lookahead_point(p, np.array([0.2, 0.05]), 0.3, 0.2)
    assert math.hypot(carrot[0] - 0.2, carrot[1] - 0.05) == pytest.approx(0.3)
    assert carrot[1] == pytest.approx(0.0)
    # Near the corner the circle leaves the path on the second leg, unless capped at the corner.
    past = core.lookahead_point(p, np.array([1.4, 0.0]), 0.3, 1.4)
    assert past[0] == pytest.approx(1.5) and past[1] > 0.0
    capped = core.lookahead_point(p, np.array([1.4, 0.0]), 0.3, 1.4, s_end=1.5)
    assert capped == pytest.approx([1.5, 0.0])
    # Near the goal: the goal. Far off the path: its projection.
    assert core.lookahead_point(p, np.array([1.5, 1.1]), 0.3, 2.6) == pytest.approx([1.5, 1.2])
    assert core.lookahead_point(p, np.array([0.5, -1.0]), 0.3, 0.5) == pytest.approx([0.5, 0.0])


def test_corners_are_real_bends_not_grid_steps():
    assert PolylinePath(np.array(L_SHAPE)).corners(RPP.corner_angle_rad,
                                                   RPP.corner_simplify_m) == pytest.approx([1.5])
    assert len(PolylinePath(np.array([(0, 0), (1, 0), (2, 0.1)])).corners(
        RPP.corner_angle_rad, RPP.corner_simplify_m)) == 0  # a 6 degree bend
    # A staircase of 5 cm grid steps (4-connected) along a diagonal reads as straight, and so
    # does an 8-connected line at 26.6 deg (east, north-east, east, ...).
    stairs = [(0.05 * ((i + 1) // 2), 0.05 * (i // 2)) for i in range(41)]
    knight = [(0.05 * i, 0.05 * (i // 2)) for i in range(31)]
    for pts in (stairs, knight):
        assert len(PolylinePath(np.array(pts)).corners(RPP.corner_angle_rad,
                                                       RPP.corner_simplify_m)) == 0
    # A right-angle bend drawn in grid cells is one corner, at the bend.
    dense_l = [(0.05 * i, 0.0) for i in range(30)] + [(1.45, 0.05 * i) for i in range(1, 20)]
    assert PolylinePath(np.array(dense_l)).corners(RPP.corner_angle_rad,
                                                   RPP.corner_simplify_m) == pytest.approx([1.45])


# --------------------------------------------------------------------------------------------
# The follower on a unicycle
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name,path,pose0", [
    ("straight", STRAIGHT, (0.0, 0.0, 0.0)),
    ("L", L_SHAPE, (0.0, 0.0, 0.0)),
    ("arc", ARC, (0.0, 0.0, 0.0)),
    ("zigzag", ZIGZAG, (0.0, 0.0, 0.3)),
    ("grid-L", GRID_L, (0.0, 0.0, 0.0)),
    ("stairs", STAIRS, (0.0, 0.0, math.pi / 4)),
])
def test_reaches_the_goal_within_tolerance_and_time(name, path, pose0):
    run = drive(path, pose0)
    assert run.last.state == core.SUCCEEDED, (name, run.last)
    x, y, _ = run.pose
    assert math.hypot(x - path[-1][0], y - path[-1][1]) <= CFG.goal_tolerance_m
    # The end-to-end budget the lead checks: 1.5 x (length / 0.22 m/s) + 10 s.
    assert run.end_t <= 1.5 * path_length(path) / 0.22 + 10.0
    # Tracks the path tightly (the planner's corners graze inflated obstacles).
    assert max_deviation(run, path) <= 0.05, name


def test_driven_length_within_5_percent_on_an_l_shaped_path():
    for lag in (0.0, 0.05):
        run = drive(L_SHAPE, lag_s=lag)
        assert run.last.state == core.SUCCEEDED
        assert abs(run.driven_m / path_length(L_SHAPE) - 1.0) <= 0.05, (lag, run.driven_m)


def test_respects_speed_and_acceleration_limits():
    run = drive(ZIGZAG, goal_theta=math.pi, lag_s=0.05)
    assert run.last.state == core.SUCCEEDED
    cmds = [c for _, c in run.commands]
    assert max(abs(c.v) for c in cmds) <= CFG.robot.max_linear_mps + 1e-12
    assert max(abs(c.w) for c in cmds) <= CFG.robot.max_angular_radps + 1e-12
    assert max(c.v for c in cmds) == pytest.approx(CFG.robot.max_linear_mps)  # and uses the speed
    dt = CFG.period_s
    for prev, cur in zip(cmds, cmds[1:]):
        if cur.mode in ("stopped", "blocked", "no_pose"):
            continue  # safety and final stops are immediate by design
        assert abs(cur.v - prev.v) <= CFG.robot.max_linear_accel_mps2 * dt + 1e-9
        assert abs(cur.w - prev.w) <= CFG.robot.max_angular_accel_radps2 * dt + 1e-9


def test_turns_in_place_onto_a_first_segment_more_than_20_degrees_off():
    run = drive(STRAIGHT, (0.0, 0.0, 0.5))
    assert run.last.state == core.SUCCEEDED
    assert run.commands[1][1].mode == "rotate"
    assert max_deviation(run, STRAIGHT) <= 0.01


def test_rotates_in_place_first_when_the_path_is_behind():
    path = [(0.0, 0.0), (-1.5, 0.0)]
    run = drive(path, (0.0, 0.0, 0.0))
    assert run.last.state == core.SUCCEEDED
    first = [c for _, c in run.commands[:5]]
    assert all(c.mode == "rotate" and c.v == 0.0 and abs(c.w) > 0 for c in first[1:])
    # It does not translate until the heading error is below the threshold.
    for (t, c), (_, x, y, th) in zip(run.commands, run.truth):
        if c.v > 0:
            assert abs(wrap_angle(math.pi - th)) <= RPP.rotate_to_heading_threshold_rad
            break
        assert math.hypot(x, y) < 1e-9


@pytest.mark.parametrize("goal_theta", [0.0, math.pi / 2, -math.pi / 2, math.pi, 2.5])
def test_aligns_to_the_goal_heading(goal_theta):
    run = drive(L_SHAPE, goal_theta=goal_theta)
    assert run.last.state == core.SUCCEEDED
    x, y, th = run.pose
    assert math.hypot(x - 1.5, y - 1.2) <= CFG.goal_tolerance_m
    assert abs(wrap_angle(th - goal_theta)) <= CFG.yaw_tolerance_rad
    assert any(c.mode == "align" for _, c in run.commands) or abs(wrap_angle(goal_theta -
                                                                             math.pi / 2)) < 0.1


def test_extrapolate_pose_integrates_the_commands_exactly():
    cmds = [(1.0, 0.2, 0.0), (1.1, 0.2, 1.5), (1.2, 0.0, -2.0), (1.3, 0.1, 0.5)]
    # Fine Euler integration of the same piecewise-constant commands, from t = 1.05 to 1.37.
    x, y, th, t, dt = 0.3, -0.2, 0.4, 1.05, 1e-5
    while t < 1.37 - 1e-12:
        v, w = next((v, w) for ts, v, w in reversed(cmds) if ts <= t + 1e-12)
        x, y, th = x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + w * dt
        t += dt
    got = core.extrapolate_pose((0.3, -0.2, 0.4), 1.05, 1.37, cmds)
    assert got == pytest.approx((x, y, wrap_angle(th)), abs=1e-5)
    # Nothing to do for a pose at (or after) the stamp, or without commands.
    assert core.extrapolate_pose((1.0, 2.0, 3.0), 2.0, 2.0, cmds) == (1.0, 2.0, 3.0)
    assert core.extrapolate_pose((1.0, 2.0, 3.0), 1.0, 2.0, []) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("delay_s", [0.1, 0.2])
def test_a_lagging_pose_is_carried_forward_with_the_commands_sent(delay_s):
    # Localization lagging 0.1-0.2 s behind the clock (CPU load): without compensation the fast
    # in-place turns overshoot and the final heading is judged on an old estimate.
    run = drive(ZIGZAG, goal_theta=math.pi, pose_delay_s=delay_s, lag_s=0.05)
    assert run.last.state == core.SUCCEEDED
    x, y, th = run.pose
    assert math.hypot(x - 2.5, y - 0.2) <= CFG.goal_tolerance_m
    assert abs(wrap_angle(th - math.pi)) <= CFG.yaw_tolerance_rad
    assert max_deviation(run, ZIGZAG) <= 0.05


def test_noisy_pose_and_actuator_lag_still_end_within_tolerance():
    for seed in range(3):
        run = drive(ZIGZAG, goal_theta=0.0, pose_noise=(0.01, 0.01), lag_s=0.05, seed=seed)
        assert run.last.state == core.SUCCEEDED, run.last
        x, y, th = run.pose
        assert math.hypot(x - 2.5, y - 0.2) <= CFG.goal_tolerance_m
        assert abs(wrap_angle(th)) <= CFG.yaw_tolerance_rad


def wall(x_m: float, y0: float = -2.0, y1: float = 2.0) -> np.ndarray:
    ys = np.arange(y0, y1, 0.01)
    return np.column_stack((np.full_like(ys, x_m), ys))


def test_stops_for_an_obstacle_ahead_and_stays_blocked_without_giving_up():
    # 60 s of sim time in front of a wall: well past the no-progress window. The follower
    # stops, reports blocked on every tick and never ends on its own: the navigator decides.
    run = drive([(0.0, 0.0), (2.0, 0.0)], obstacles=wall(1.0), t_max_s=60.0)
    assert run.last.state == core.BLOCKED_STATE and run.last.mode == core.BLOCKED
    assert "blocked" in run.last.reason and (run.last.v, run.last.w) == (0.0, 0.0)
    assert not any(c.state in (core.FAILED, core.SUCCEEDED) for _, c in run.commands)
    x, _, _ = run.pose
    gap = 1.0 - x - CFG.robot.footprint_radius_m
    # stopped at the collision monitor's stop zone for its arrival speed, never touched
    arrival_mps = CFG.monitor_min_scale * CFG.robot.max_linear_mps
    assert 0.0 < gap <= CFG.stop_margin_m + CFG.monitor_stop_time_s * arrival_mps + 0.02
    blocked = [t for t, c in run.commands if c.state == core.BLOCKED_STATE]
    assert blocked[-1] - blocked[0] > 50.0
    assert all(c.v == 0.0 and c.w == 0.0 for t, c in run.commands if t >= blocked[0])
    # Slowed down on the way in.
    v_near = [c.v for (t, c), (_, xt, _, _) in zip(run.commands, run.truth)
              if 1.0 - xt - 0.105 < 0.2 and c.v > 0]
    assert v_near and max(v_near) < CFG.robot.max_linear_mps * 0.6


def test_a_goal_close_to_a_wall_is_reached_not_blocked():
    # The goal 0.12 m from a wall straight ahead: the stop margin is reached 3.5 cm before the
    # goal (beyond the 3 cm the follower aims at), yet the goal is within tolerance.
    run = drive([(0.0, 0.0), (1.0, 0.0)], obstacles=wall(1.12))
    assert run.last.state == core.SUCCEEDED, run.last
    assert 1.0 - run.pose[0] <= CFG.goal_tolerance_m
    assert 1.12 - run.pose[0] > CFG.robot.footprint_radius_m


def box(x0: float, x1: float, y0: float, y1: float, step: float = 0.01) -> np.ndarray:
    """Points on the outline of an axis-aligned box (what a lidar can return)."""
    xs, ys = np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step)
    return np.vstack([np.column_stack((xs, np.full_like(xs, y0))),
                      np.column_stack((xs, np.full_like(xs, y1))),
                      np.column_stack((np.full_like(ys, x0), ys)),
                      np.column_stack((np.full_like(ys, x1), ys))])


def min_clearance(run: Run, obstacles: np.ndarray) -> float:
    """Smallest distance between the footprint edge and an obstacle point along the run."""
    return min(float(np.min(np.hypot(obstacles[:, 0] - x, obstacles[:, 1] - y)))
               for _, x, y, _ in run.truth) - CFG.robot.footprint_radius_m


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_passes_an_obstacle_corner_the_path_grazes(seed):
    # From the paper world: the planner's path (0.1 m grid, cell-centre inflation) passes the
    # corner of the box x 1..3, y 7.5..8.5 at 0.123 m, 1.8 cm from the footprint; the robot
    # starts facing away from the path. It must neither stop for good nor touch the box.
    obstacles = box(1.0, 3.0, 7.5, 8.5)
    path = [(0.95, 8.95), (0.85, 8.35), (0.85, 7.35), (1.0, 1.0)]
    run = drive(path, (0.95, 8.95, math.pi), goal_theta=0.0, obstacles=obstacles,
                pose_noise=(0.005, 0.01), lag_s=0.05, seed=seed)
    assert run.last.state == core.SUCCEEDED, run.last
    assert min_clearance(run, obstacles) > 0.0
    assert run.end_t <= 1.5 * path_length(path) / 0.22 + 10.0


def test_blocked_on_its_heading_but_clear_along_the_path_it_turns_clear():
    # Half a metre along a straight path, heading 0.7 rad off it (under the 45 deg rotate
    # threshold) with an obstacle 0.15 m dead ahead: blocked on this heading, clear towards the
    # carrot. It turns in place.
    ahead = np.array([[0.15, 0.0], [0.152, 0.004]])
    f = PathFollower(CFG)
    f.set_path(np.array(STRAIGHT))
    cmd = f.compute((0.5, 0.0, 0.7), 0.0, ahead)
    assert (cmd.mode, cmd.v, cmd.reason) == ("rotate", 0.0, "turning clear of an obstacle")
    assert cmd.w < 0.0
    # With the way along the path blocked too, it stops.
    along = core.rotate_points(np.array([[0.15, 0.0], [0.152, 0.004]]), 0.7)
    f = PathFollower(CFG)
    f.set_path(np.array(STRAIGHT))
    cmd = f.compute((0.5, 0.0, 0.7), 0.0, np.vstack((ahead, along)))
    assert (cmd.mode, cmd.v, cmd.w, cmd.state) == ("blocked", 0.0, 0.0, core.BLOCKED_STATE)


def test_resumes_when_the_obstacle_goes_away():
    def world(t, _f):
        return wall(1.0) if t < 8.0 else np.zeros((0, 2))
    run = drive([(0.0, 0.0), (2.0, 0.0)], obstacles=wall(1.0), on_tick=world)
    assert run.last.state == core.SUCCEEDED
    assert any(c.mode == "blocked" for _, c in run.commands)


def test_obstacles_beside_the_path_do_not_stop_it():
    # A rail 0.13 m beside the path: the footprint edge passes 2.5 cm from it.
    rail = np.column_stack((np.arange(-1, 3, 0.01), np.full(400, 0.13)))
    run = drive(STRAIGHT, obstacles=rail)
    assert run.last.state == core.SUCCEEDED
    assert not any(c.mode == "blocked" for _, c in run.commands)


def test_fails_on_no_progress():
    run = drive(STRAIGHT, stuck=True, t_max_s=30.0)
    assert run.last.state == core.FAILED and run.last.failure == core.NO_PROGRESS
    assert run.end_t == pytest.approx(CFG.progress_timeout_s, abs=0.06)
    assert "no progress" in run.last.reason


def test_replanning_the_same_goal_does_not_hide_a_stall():
    def replan(t, f):
        if t > 0 and abs(t % 2.0) < 1e-6:
            f.set_path(np.array(STRAIGHT), None, keep_progress=True)
    run = drive(STRAIGHT, stuck=True, t_max_s=30.0, on_tick=replan)
    assert run.last.failure == core.NO_PROGRESS
    assert run.end_t == pytest.approx(CFG.progress_timeout_s, abs=0.06)


def test_stale_pose_stops_at_once_and_fails_after_a_long_outage():
    f = PathFollower(CFG)
    f.set_path(np.array(STRAIGHT))
    t = 0.0
    for _ in range(20):  # get moving
        cmd = f.compute((0.0, 0.0, 0.0), t)
        t += CFG.period_s
    assert cmd.v > 0
    last_pose_t = t
    cmd = f.compute((0.0, 0.0, 0.0), t + 0.2, pose_stamp=last_pose_t)
    assert cmd.v > 0  # 0.2 s old: still fresh
    cmd = f.compute((0.0, 0.0, 0.0), t + 0.21, pose_stamp=t + 0.8)
    assert cmd.v > 0  # stamped ahead of our clock (clock messages late): fresh too
    cmd = f.compute((0.0, 0.0, 0.0), t + 0.3, pose_stamp=last_pose_t)
    assert (cmd.v, cmd.w, cmd.mode, cmd.state) == (0.0, 0.0, core.NO_POSE, core.FOLLOWING)
    assert "pose" in cmd.reason
    # A long outage does not count as no progress ...
    for k in range(1, int(CFG.pose_outage_timeout_s / CFG.period_s) - 10):
        cmd = f.compute((0.0, 0.0, 0.0), t + 0.3 + k * CFG.period_s, pose_stamp=last_pose_t)
        assert cmd.state == core.FOLLOWING and cmd.v == 0.0
    # ... but past pose_outage_timeout_s it is a failure with a reason.
    cmd = f.compute(None, last_pose_t + CFG.pose_outage_timeout_s + 0.01)
    assert cmd.state == core.FAILED and cmd.failure == core.NO_POSE
    assert cmd.reason.startswith("no pose from localization for")
    assert not f.active


def test_pose_returning_after_an_outage_resumes_from_zero_speed():
    f = PathFollower(CFG)
    f.set_path(np.array(STRAIGHT))
    for k in range(20):
        f.compute((0.0, 0.0, 0.0), k * CFG.period_s)
    f.compute(None, 2.0)
    cmd = f.compute((0.0, 0.0, 0.0), 2.05)
    assert cmd.state == core.FOLLOWING and 0 < cmd.v <= CFG.robot.max_linear_accel_mps2 * CFG.period_s + 1e-12


def test_clock_going_back_and_idle_are_harmless():
    f = PathFollower(CFG)
    assert f.compute((0.0, 0.0, 0.0), 1.0).state == core.IDLE
    f.set_path(np.array(STRAIGHT))
    f.compute((0.0, 0.0, 0.0), 100.0)
    cmd = f.compute((0.0, 0.0, 0.0), 0.5)  # the sim restarted
    assert cmd.state == core.FOLLOWING and abs(cmd.v) <= CFG.robot.max_linear_mps
    f.clear()
    assert not f.active and f.compute((0.0, 0.0, 0.0), 1.0).state == core.IDLE


def test_single_pose_path_and_goal_at_the_start():
    run = drive([(0.5, 0.3)], (0.0, 0.0, 0.0))
    assert run.last.state == core.SUCCEEDED
    assert math.hypot(run.pose[0] - 0.5, run.pose[1] - 0.3) <= CFG.goal_tolerance_m
    run = drive([(0.0, 0.0), (0.01, 0.0)], (0.0, 0.0, 0.0), goal_theta=1.0)
    assert run.last.state == core.SUCCEEDED and abs(wrap_angle(run.pose[2] - 1.0)) <= 0.1


# --------------------------------------------------------------------------------------------
# The registry: the checks stay outside the algorithm
# --------------------------------------------------------------------------------------------


def test_rpp_is_registered_and_the_default():
    from services.controller import registry
    assert "rpp" in registry.names() and CFG.algorithm == "rpp"
    assert isinstance(PathFollower(CFG).algorithm, rpp.RegulatedPurePursuit)
    with pytest.raises(registry.UnknownController, match=r"unknown controller 'dwa' \(registered"):
        registry.create("dwa", CFG)


class StraightAhead:
    """A deliberately naive controller: full speed straight ahead, whatever the path."""

    def __init__(self, config):
        self.calls = 0

    def set_path(self, path, same_goal):
        pass

    def reset(self):
        pass

    def compute(self, tick):
        from services.controller.registry import Proposal
        self.calls += 1
        return Proposal(0.2, 0.0)


def test_a_new_controller_gets_the_goal_collision_and_pose_checks_for_free():
    algo = StraightAhead(CFG)
    f = PathFollower(CFG, algo)
    f.set_path(np.array(STRAIGHT))
    # Collision: a wall 0.12 m ahead of the footprint's centre stops it, reported blocked.
    cmd = f.compute((0.0, 0.0, 0.0), 0.0, wall(0.14)[np.abs(wall(0.14)[:, 1]) < 0.3])
    assert (cmd.v, cmd.state) == (0.0, core.BLOCKED_STATE)
    # Stale pose: zero, without asking the algorithm.
    calls = algo.calls
    cmd = f.compute((0.0, 0.0, 0.0), 1.0, None, pose_stamp=0.0)
    assert (cmd.v, cmd.mode) == (0.0, core.NO_POSE) and algo.calls == calls
    # Goal: at the end of the path it succeeds, whatever the algorithm would do.
    f.set_path(np.array(STRAIGHT))
    cmd = f.compute((2.0, 0.0, 0.0), 2.0)
    assert cmd.state == core.SUCCEEDED
    # Limits: its 0.2 m/s from rest is acceleration-limited.
    f.set_path(np.array(STRAIGHT))
    cmd = f.compute((0.0, 0.0, 0.0), 3.0)
    assert 0.0 < cmd.v <= CFG.robot.max_linear_accel_mps2 * CFG.period_s + 1e-12


@dataclass(frozen=True)
class StraightParams:
    """A registered controller's own table, ``[controller.straight_test]``."""

    speed_mps: float = 0.2

    def __post_init__(self) -> None:
        from common.config import require_positive
        require_positive(self, "controller.straight_test", "speed_mps")


class StraightWithParams(StraightAhead):
    def __init__(self, config, params):
        super().__init__(config)
        self.params = params

    def compute(self, tick):
        from services.controller.registry import Proposal
        return Proposal(self.params.speed_mps, 0.0)


def test_a_registered_controller_reads_its_own_table_beneath_controller():
    from common.config import ConfigError, load_config
    from common.robot import RobotModel
    from services.controller import registry

    def load(table):
        return load_config(ControllerConfig, table, "controller", {"robot": RobotModel()})

    registry.register("straight_test", params=StraightParams)(StraightWithParams)
    try:
        cfg = load({"algorithm": "straight_test", "straight_test": {"speed_mps": 0.1},
                    "rpp": {"lookahead_time_s": 0.0}})
        assert cfg.params == StraightParams(0.1)
        assert cfg.tables["rpp"] == RppConfig(lookahead_time_s=0.0)  # validated, unused
        f = PathFollower(cfg)
        assert isinstance(f.algorithm, StraightWithParams) and f.algorithm.params is cfg.params
        assert load({"algorithm": "straight_test"}).params == StraightParams()
        with pytest.raises(ConfigError, match="^controller.straight_test.speed_mps: must be > 0"):
            load({"algorithm": "rpp", "straight_test": {"speed_mps": -1.0}})
        with pytest.raises(ConfigError, match="^controller.speed_mps: a parameter of the "
                                              "controller algorithm 'straight_test'"):
            load({"algorithm": "straight_test", "speed_mps": 0.1})
    finally:
        registry.unregister("straight_test")
    # An algorithm without parameters of its own: a table for it is refused.
    registry.register("plain_test")(lambda config, params: StraightAhead(config))
    try:
        assert load({"algorithm": "plain_test"}).params is None
        with pytest.raises(ConfigError, match="^controller.plain_test: the controller algorithm "
                                              "'plain_test' has no parameters of its own"):
            load({"plain_test": {}})
    finally:
        registry.unregister("plain_test")


def test_a_path_sent_during_an_outage_gets_the_whole_outage_time():
    cfg = ControllerConfig(pose_outage_timeout_s=1.5)
    f = PathFollower(cfg)
    f.set_path(np.array(STRAIGHT))
    # The last pose is 5 s old when the path arrives: zero Twist, but not failed at once.
    cmd = f.compute((0.0, 0.0, 0.0), 10.0, None, pose_stamp=5.0)
    assert (cmd.v, cmd.state, cmd.mode) == (0.0, core.FOLLOWING, core.NO_POSE)
    cmd = f.compute((0.0, 0.0, 0.0), 11.4, None, pose_stamp=5.0)
    assert cmd.state == core.FOLLOWING
    cmd = f.compute((0.0, 0.0, 0.0), 11.5, None, pose_stamp=5.0)
    assert cmd.state == core.FAILED and "1.5 s" in cmd.reason


def test_a_non_finite_proposal_is_an_error_not_a_command():
    class Broken(StraightAhead):
        def compute(self, tick):
            from services.controller.registry import Proposal
            return Proposal(math.nan, 0.0)

    f = PathFollower(CFG, Broken(CFG))
    f.set_path(np.array(STRAIGHT))
    with pytest.raises(ValueError, match="proposed v=nan"):
        f.compute((0.0, 0.0, 0.0), 0.0)


def test_a_lost_lidar_stops_the_robot_until_scans_come_back():
    # Nav2's collision monitor stops on a source timeout: no translating blind
    f = PathFollower(CFG)
    f.set_path(np.array(STRAIGHT))
    cmd = f.compute((0.0, 0.0, 0.0), 0.0, None, scan_lost=True)
    assert (cmd.mode, cmd.v, cmd.w, cmd.state) == ("blocked", 0.0, 0.0, core.BLOCKED_STATE)
    assert "no scan" in cmd.reason
    cmd = f.compute((0.0, 0.0, 0.0), 0.1, np.zeros((0, 2)))
    assert cmd.v > 0.0 and cmd.state != core.BLOCKED_STATE


def test_after_a_stop_zone_return_it_waits_for_the_zone_to_stay_clear():
    cfg = dataclasses.replace(CFG, monitor_resume_s=0.5)
    f = PathFollower(cfg)
    f.set_path(np.array(STRAIGHT))
    ahead = np.array([[0.15, 0.0], [0.15, 0.01]])
    assert f.compute((0.0, 0.0, 0.0), 0.0, ahead).state == core.BLOCKED_STATE
    held = f.compute((0.0, 0.0, 0.0), cfg.monitor_resume_s / 2, np.zeros((0, 2)))
    assert (held.v, held.state) == (0.0, core.BLOCKED_STATE) and "cleared" in held.reason
    go = f.compute((0.0, 0.0, 0.0), cfg.monitor_resume_s + 0.05, np.zeros((0, 2)))
    assert go.v > 0.0 and go.state != core.BLOCKED_STATE


class ArcAhead(StraightAhead):
    """Full speed on a left arc of curvature 2 per m, whatever the path."""

    def compute(self, tick):
        from services.controller.registry import Proposal
        return Proposal(0.2, 0.4)


def test_a_speed_cap_keeps_the_curvature_of_the_proposal():
    """The collision monitor's cap slows the twist, not only v: with w kept the robot would
    drive a tighter arc than the one the monitor checked (as Nav2's collision monitor scales
    the whole twist)."""
    f = PathFollower(CFG, ArcAhead(CFG))
    f.set_path(np.array(STRAIGHT))
    ahead = np.column_stack((np.linspace(0.4, 0.6, 21), np.full(21, -0.1)))  # slow zone
    cmd = None
    for i in range(60):
        cmd = f.compute((0.0, 0.0, 0.0), i * CFG.period_s, ahead)
    assert cmd is not None and f.last_monitor is not None and f.last_monitor.zone == "slow"
    assert 0.0 < cmd.v < 0.2 * 0.9
    assert cmd.w / cmd.v == pytest.approx(0.4 / 0.2, rel=1e-6)
