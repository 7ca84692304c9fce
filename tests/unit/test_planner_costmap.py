"""The layered costmap: marking, ray-trace clearing, the cost formula, incremental == full."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.grid import make_grid, world_to_cell
from common.messages import LaserScan
from common.robot import LidarModel
from services.planner.costmap import (INSCRIBED, LETHAL, UNKNOWN, Costmap, CostmapConfig,
                                      _costs_from_distance)
from services.planner.config import PlannerConfig
from services.planner.core import Planner
from services.sim.sensors import Lidar, NumpyCaster
from services.sim.shapes import Circle, box

RES = 0.05


def room(h: int = 80, w: int = 120) -> np.ndarray:
    data = np.zeros((h, w), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return data


def grid_of(data: np.ndarray):
    return make_grid(data, RES, 0.0, 0.0)


def scan_of(ranges: np.ndarray, range_max: float = 3.5) -> LaserScan:
    n = len(ranges)
    return LaserScan(stamp=0.0, angle_min=0.0, angle_increment=2 * math.pi / n, range_min=0.12,
                     range_max=range_max, ranges=np.asarray(ranges, np.float32))


def brute_costs(lethal: np.ndarray, unknown: np.ndarray, cfg: CostmapConfig) -> np.ndarray:
    rr, cc = np.nonzero(lethal)
    h, w = lethal.shape
    gr, gc = np.mgrid[0:h, 0:w]
    d = np.full((h, w), np.inf)
    for r, c in zip(rr, cc):
        d = np.minimum(d, np.hypot(gr - r, gc - c))
    d = np.minimum(d, cfg.inflation_radius_m / RES + 1.0)
    cost = _costs_from_distance(d, RES, cfg)
    cost[unknown] = UNKNOWN                               # no live marks here
    return cost


def test_static_costs_follow_the_formula():
    data = room()
    data[40, 60] = 100
    data[70:75, 5:10] = -1
    cm = Costmap(grid_of(data))
    cfg = cm.config
    assert np.array_equal(cm.costs(), brute_costs((data >= 50) | (data < 0), data < 0, cfg))
    c = cm.costs()
    assert c[40, 60] == LETHAL
    assert c[40, 62] == INSCRIBED                         # 0.10 m <= 0.155 m
    assert 0 < c[40, 64] < INSCRIBED                      # 0.20 m: decaying
    assert c[40, 64] == round(98 * math.exp(-(0.20 - 0.155) / cfg.cost_decay_m))
    assert c[40, 73] == 0                                 # 0.65 m > 0.6 m
    assert c[72, 7] == UNKNOWN
    assert not cm.passable()[72, 7] and not cm.passable()[40, 62] and cm.passable()[40, 64]


def test_a_return_is_marked_and_its_beam_cleared():
    cm = Costmap(grid_of(room()))
    ranges = np.full(360, np.inf)
    ranges[0] = 1.0                                       # straight ahead (+x) from (2, 2)
    cm.on_scan(scan_of(ranges), (2.0, 2.0, 0.0))
    r, c = world_to_cell(cm.static, 3.0, 2.0)
    assert cm.obstacle[r, c] == 1 and cm.costs()[r, c] == LETHAL
    assert cm.obstacle.sum() == 1
    # the obstacle moved away: the same beam now sees nothing, and clears it
    cm.on_scan(scan_of(np.full(360, np.inf)), (2.0, 2.0, 0.0))
    assert cm.obstacle.sum() == 0 and cm.costs()[r, c] == 0


def test_beam_at_scan_pose_heading_is_in_the_map_frame():
    cm = Costmap(grid_of(room()))
    ranges = np.full(360, np.inf)
    ranges[0] = 1.0
    cm.on_scan(scan_of(ranges), (2.0, 2.0, math.pi / 2))  # robot faces +y: return at (2, 3)
    r, c = world_to_cell(cm.static, 2.0, 3.0)
    assert cm.obstacle[r, c] == 1


def test_a_return_beyond_the_marking_range_only_clears():
    cm = Costmap(grid_of(room(200, 200)), CostmapConfig(obstacle_max_range_m=2.0))
    ranges = np.full(360, np.inf)
    ranges[0] = 3.0
    assert cm.on_scan(scan_of(ranges), (1.0, 5.0, 0.0)) is None
    assert cm.obstacle.sum() == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_same_beams_clear_everything_they_marked(seed):
    """Returns at random ranges from one pose, then the same beams with nothing there: the
    exact-ray traversal crosses every marked cell again, so none is left behind."""
    rng = np.random.default_rng(seed)
    cm = Costmap(grid_of(room(120, 120)))
    pose = (3.0 + rng.uniform(-0.02, 0.02), 3.0 + rng.uniform(-0.02, 0.02), rng.uniform(-3, 3))
    cm.on_scan(scan_of(rng.uniform(0.5, 2.5, 360)), pose)
    assert cm.obstacle.sum() > 100
    cm.on_scan(scan_of(np.full(360, np.inf)), pose)
    assert cm.obstacle.sum() == 0


def test_returns_next_to_a_mapped_wall_are_the_wall():
    cm = Costmap(grid_of(room()))                           # walls in row 0, col 0, ...
    ranges = np.full(360, np.inf)
    ranges[270] = 1.95 - 1e-3                               # straight down from y = 2.0: y = 0.05
    cm.on_scan(scan_of(ranges), (2.0, 2.0, 0.0))            # lands in row 1, beside the wall
    assert cm.obstacle.sum() == 0
    bare = Costmap(grid_of(room()), CostmapConfig(static_match_cells=0.0))
    bare.on_scan(scan_of(ranges), (2.0, 2.0, 0.0))
    assert bare.obstacle.sum() == 1


def test_static_walls_are_never_cleared():
    cm = Costmap(grid_of(room()))
    before = cm.costs().copy()
    # beams that run through the wall and off the map
    cm.on_scan(scan_of(np.full(360, np.inf)), (0.3, 0.3, 0.0))
    assert np.array_equal(cm.costs(), before)


def test_incremental_updates_equal_a_full_rebuild():
    """A sim lidar against a world with unmapped boxes, robot moving: after every scan the
    incrementally kept costs equal a costmap rebuilt from scratch with the same layers."""
    data = room(100, 140)
    static = grid_of(data)
    walls = [box(3.5, 2.5, 0.3, 0.6), box(5.0, 1.2, 0.4, 0.4)]
    circles = [Circle(2.0, 3.5, 0.25)]
    edges = [box(3.5, 0.025, 7.0, 0.05), box(3.5, 4.975, 7.0, 0.05),
             box(0.025, 2.5, 0.05, 5.0), box(6.975, 2.5, 0.05, 5.0)]
    lidar = Lidar(LidarModel(), NumpyCaster(tuple(walls + edges), tuple(circles)),
                  np.random.default_rng(3))
    cm = Costmap(static)
    changes = 0
    for k in range(12):
        x, y, th = 1.0 + 0.4 * k, 1.5 + 0.1 * math.sin(k), 0.3 * k
        scan = scan_of(lidar.scan(x, y, th))
        if cm.on_scan(scan, (x, y, th)) is not None:
            changes += 1
        full = Costmap(static)
        full.obstacle[:] = cm.obstacle
        full._rebuild((0, 0, full.height, full.width))
        assert np.array_equal(cm.costs(), full.costs()), f"scan {k}"
        assert np.array_equal(cm.passable(), full.passable())
    assert changes >= 1
    r, c = world_to_cell(static, 2.0, 3.5 - 0.25)     # the circle's near face
    assert cm.costs()[max(0, r - 1):r + 2, c - 1:c + 2].max() == LETHAL


def test_window_is_bounded_by_the_change_not_the_map():
    cm = Costmap(grid_of(room(2000, 2000)))
    ranges = np.full(360, np.inf)
    ranges[90] = 1.0
    window = cm.on_scan(scan_of(ranges), (50.0, 50.0, 0.0))
    assert window is not None
    r0, c0, r1, c1 = window
    assert (r1 - r0) * (c1 - c0) < 200 * 200
    # an identical scan changes nothing
    assert cm.on_scan(scan_of(ranges), (50.0, 50.0, 0.0)) is None


def test_clear_empties_the_obstacle_layer_only():
    data = room()
    cm = Costmap(grid_of(data))
    static_costs = cm.costs().copy()
    ranges = np.full(360, 0.8)
    cm.on_scan(scan_of(ranges), (3.0, 2.0, 0.0))
    assert not np.array_equal(cm.costs(), static_costs)
    assert cm.clear() is not None
    assert np.array_equal(cm.costs(), static_costs)
    assert cm.clear() is None


def test_unknown_marked_by_a_return_becomes_lethal():
    data = room()
    data[30:50, 70:90] = -1
    cm = Costmap(grid_of(data))
    ranges = np.full(360, np.inf)
    ranges[0] = 1.5
    cm.on_scan(scan_of(ranges), (2.0, 2.0, 0.0))         # return at (3.5, 2.0): row 40, col 70
    assert cm.costs()[40, 70] == LETHAL
    assert cm.costs()[40, 75] == UNKNOWN


@pytest.mark.parametrize("unknown_is_free", [False, True])
def test_passable_is_the_planners_configuration_space(unknown_is_free):
    """With the live marks burned into the map, the planner's C-space (blocked) is exactly
    the costmap's not-passable, for the planner's config turned into the costmap's."""
    rng = np.random.default_rng(7)
    data = room()
    data[rng.integers(0, 80, 40), rng.integers(0, 120, 40)] = 100
    data[50:60, 20:35] = -1
    pcfg = PlannerConfig(unknown_is_free=unknown_is_free)
    cm = Costmap(grid_of(data), CostmapConfig.for_planner(pcfg))
    ranges = np.where(rng.random(360) < 0.5, rng.uniform(0.3, 3.0, 360), np.inf)
    cm.on_scan(scan_of(ranges), (3.0, 2.0, 0.3))
    burned = data.copy()
    burned[cm.obstacle_mask()] = 100
    planner = Planner(grid_of(burned), pcfg)
    assert np.array_equal(planner.blocked, ~cm.passable())


def test_grid_message_has_the_static_layout():
    static = make_grid(room(), RES, -1.0, 2.0, stamp=4.0)
    g = Costmap(static).grid(stamp=7.5)
    assert (g.width, g.height, g.origin_x, g.origin_y, g.stamp) == (120, 80, -1.0, 2.0, 7.5)
    assert g.data.dtype == np.int8


@pytest.mark.parametrize("field, value", [("inscribed_radius_m", -0.1),
                                          ("inflation_radius_m", 0.1),
                                          ("cost_decay_m", 0.0),
                                          ("obstacle_max_range_m", 0.0)])
def test_bad_config_names_the_key(field, value):
    with pytest.raises(ValueError, match=f"costmap.{field}"):
        CostmapConfig(**{field: value})


def _far_and_near():
    """A scan with one return 1 m ahead of (2, 2), and one whose beams all end 0.3 m out (no
    beam reaches that return's cell: it is neither seen nor cleared)."""
    import dataclasses
    far = np.full(360, np.inf)
    far[0] = 1.0
    return (lambda t: dataclasses.replace(scan_of(far), stamp=t),
            lambda t: dataclasses.replace(scan_of(np.full(360, 0.3)), stamp=t))


def test_a_confirmed_mark_not_seen_again_is_forgotten_after_persist_s():
    far, near = _far_and_near()
    cm = Costmap(grid_of(room()), CostmapConfig(persist_s=2.0))
    for t in (0.0, 0.2, 0.4, 0.6):                     # seen over 0.6 s: confirmed
        cm.on_scan(far(t), (2.0, 2.0, 0.0))
    r, c = world_to_cell(cm.static, 3.0, 2.0)
    for t in (1.0, 2.5):
        cm.on_scan(near(t), (2.0, 2.0, 0.0))
        assert cm.obstacle[r, c] == 1, t
    cm.on_scan(near(2.7), (2.0, 2.0, 0.0))            # 2.1 s since last seen
    assert cm.obstacle[r, c] == 0 and cm.costs()[r, c] < INSCRIBED
    assert cm.obstacle.sum() > 0                        # the near ring, seen at every scan


def test_a_mark_seen_in_passing_is_forgotten_after_transient_s():
    """Someone walking towards the robot leaves marks in the shadow behind them, each cell hit
    in one scan: those go after transient_s, not persist_s."""
    far, near = _far_and_near()
    cm = Costmap(grid_of(room()), CostmapConfig(persist_s=30.0, transient_s=1.0))
    cm.on_scan(far(0.0), (2.0, 2.0, 0.0))
    r, c = world_to_cell(cm.static, 3.0, 2.0)
    cm.on_scan(near(0.9), (2.0, 2.0, 0.0))
    assert cm.obstacle[r, c] == 1
    cm.on_scan(near(1.1), (2.0, 2.0, 0.0))
    assert cm.obstacle[r, c] == 0


def test_without_persist_s_every_mark_is_kept_until_a_beam_clears_it():
    far, near = _far_and_near()
    keep = Costmap(grid_of(room()))
    keep.on_scan(far(0.0), (2.0, 2.0, 0.0))
    keep.on_scan(near(100.0), (2.0, 2.0, 0.0))
    r, c = world_to_cell(keep.static, 3.0, 2.0)
    assert keep.obstacle[r, c] == 1


def test_footprint_clearing_empties_the_inscribed_disc_round_the_robot():
    """A walker's marks against the robot are cleared (Nav2's footprint clearing, here out to
    the inscribed radius), so the planner never finds the robot inside a mark's inscribed
    zone; marks beyond it and static walls stay."""
    planner = PlannerConfig()
    cm = Costmap(grid_of(room()), CostmapConfig.for_planner(planner))
    assert cm.config.footprint_clearing_m == pytest.approx(planner.inflation_m)
    ranges = np.full(360, np.inf)
    ranges[0], ranges[90] = 0.13, 0.5                  # touching ahead; 0.5 m to the left
    cm.on_scan(scan_of(ranges), (2.0, 2.0, 0.0))
    near_r, near_c = world_to_cell(cm.static, 2.13, 2.0)
    far_r, far_c = world_to_cell(cm.static, 2.0, 2.5)
    assert cm.obstacle[near_r, near_c] == 0 and cm.obstacle[far_r, far_c] == 1
    r, c = world_to_cell(cm.static, 2.0, 2.0)
    assert cm.passable()[r, c]
    # a mark made from elsewhere is cleared once the robot stands on it; walls never are
    cm2 = Costmap(grid_of(room()), CostmapConfig.for_planner(planner))
    ranges = np.full(360, np.inf)
    ranges[0] = 1.0
    cm2.on_scan(scan_of(ranges), (2.0, 2.0, 0.0))
    r, c = world_to_cell(cm2.static, 3.0, 2.0)
    assert cm2.obstacle[r, c] == 1
    assert cm2.clear_footprint(3.0, 2.0) is not None and cm2.obstacle[r, c] == 0
    assert cm2.clear_footprint(0.05, 2.0) is None and cm2.lethal()[40, 0]
    off = Costmap(grid_of(room()))
    assert off.config.footprint_clearing_m == 0.0 and off.clear_footprint(2.0, 2.0) is None


def test_the_planners_warm_up_compiles_the_obstacle_layers_kernels_too():
    """`core.warm_up` (the planner's start, and the test session's) leaves no kernel of the
    obstacle layer for a first scan to compile or load while goals wait for plans."""
    import numba

    from services.planner import costmap as cm
    from services.planner.core import warm_up

    if numba.config.DISABLE_JIT:
        pytest.skip("no JIT: nothing to compile")
    warm_up()
    assert cm.trace_scan.signatures  # the one the layer calls (its helpers compile into it)
