"""Planner.apply_window: the costmap's changed windows taken into the search grid in place give
the same configuration space, components and plans as a Planner rebuilt on the marks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.grid import make_grid
from common.messages import LaserScan
from services.planner.config import PlannerConfig
from services.planner.core import TABLE_FREE_FALLBACK, NoPath, Planner
from services.planner.costmap import Costmap, CostmapConfig

RES = 0.05


def room(h: int = 80, w: int = 120) -> np.ndarray:
    data = np.zeros((h, w), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[40, 10:60] = 100                       # a wall with a way round it
    return data


def apply(planner: Planner, cm: Costmap, window) -> None:
    r0, c0, r1, c1 = window
    planner.apply_window(window, cm.passable()[r0:r1, c0:c1], cm.obstacle[r0:r1, c0:c1] != 0,
                         cm.clearance_m[r0:r1, c0:c1])


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Two labellings (0 = blocked) describe the same components."""
    if not np.array_equal(a == 0, b == 0):
        return False
    free = a != 0
    pairs = set(zip(a[free].tolist(), b[free].tolist()))
    return len(pairs) == len({p[0] for p in pairs}) == len({p[1] for p in pairs})


def scan_of(ranges: np.ndarray, stamp: float = 0.0) -> LaserScan:
    n = len(ranges)
    return LaserScan(stamp=stamp, angle_min=0.0, angle_increment=2 * math.pi / n,
                     range_min=0.12, range_max=3.5, ranges=np.asarray(ranges, np.float32))


@pytest.mark.parametrize("seed", range(4))
def test_windows_applied_in_place_equal_a_rebuild(seed):
    rng = np.random.default_rng(seed)
    grid = make_grid(room(), RES, 0.0, 0.0)
    cfg = PlannerConfig()
    cm = Costmap(grid, CostmapConfig.for_planner(cfg))
    planner = Planner(grid, cfg)
    for step in range(12):
        # random scans from random free places: marks come and go
        x, y = rng.uniform(0.3, 5.7), rng.uniform(0.3, 1.7)
        ranges = rng.uniform(0.3, 2.5, 90)
        ranges[rng.random(90) < 0.3] = np.inf
        window = cm.on_scan(scan_of(ranges, 0.2 * step), (x, y, rng.uniform(-3, 3)))
        if step == 7:
            window = cm.clear() or window
        if window is not None:
            apply(planner, cm, window)
        ref = Planner(grid, cfg, cm.obstacle_mask())
        np.testing.assert_array_equal(planner.blocked, ref.blocked)
        np.testing.assert_array_equal(planner._blocked_flat, ref._blocked_flat)
        np.testing.assert_array_equal(planner.obstacle, ref.obstacle)
        free = ~ref.blocked
        for (sr, sc), (gr, gc) in [(tuple(rng.integers(1, 79, 1).tolist() + rng.integers(
                1, 119, 1).tolist()), tuple(rng.integers(1, 79, 1).tolist() + rng.integers(
                1, 119, 1).tolist())) for _ in range(6)]:
            if not (free[sr, sc] and free[gr, gc]):
                continue
            try:
                want = ref.search_cells((sr, sc), (gr, gc), "astar").cost_cells
            except NoPath:
                with pytest.raises(NoPath):
                    planner.search_cells((sr, sc), (gr, gc), "astar")
                continue
            got = planner.search_cells((sr, sc), (gr, gc), "astar").cost_cells
            assert got == pytest.approx(want, rel=1e-9)
        planner._relabel()  # (lazy: a query does it; none may have run this step)
        assert same_partition(planner._labels, ref._labels)


def test_a_mark_that_cuts_the_free_space_is_seen_by_the_components():
    data = np.zeros((40, 80), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, 40] = 100
    data[18:22, 40] = 0                          # a doorway, 20 cm wide
    grid = make_grid(data, RES, 0.0, 0.0)
    cfg = PlannerConfig(inflation_radius_m=0.05)
    cm = Costmap(grid, CostmapConfig.for_planner(cfg))
    planner = Planner(grid, cfg)
    assert planner.plan((0.5, 1.0), (3.5, 1.0)).length_m == pytest.approx(3.0, abs=0.05)
    cm.obstacle[18:22, 40] = 1                   # someone stands in the doorway
    cm._rebuild((0, 0, 40, 80))
    apply(planner, cm, (10, 30, 30, 50))
    with pytest.raises(NoPath, match="not connected"):
        planner.plan((0.5, 1.0), (3.5, 1.0))
    cm.clear()
    apply(planner, cm, (10, 30, 30, 50))
    assert planner.plan((0.5, 1.0), (3.5, 1.0)).length_m == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("name", ["jps_plus", "jps_packed"])
def test_table_planners_fall_back_to_a_table_free_search_once_the_grid_changed(name):
    grid = make_grid(room(), RES, 0.0, 0.0)
    cfg = PlannerConfig(algorithm=name)
    cm = Costmap(grid, CostmapConfig.for_planner(cfg))
    planner = Planner(grid, cfg)
    before = planner.plan((0.5, 0.5), (5.5, 3.5))
    assert before.planner == name
    cm.obstacle[10:30, 70:74] = 1
    cm._rebuild((0, 0, cm.height, cm.width))
    apply(planner, cm, (0, 0, cm.height, cm.width))
    after = planner.plan((0.5, 0.5), (5.5, 3.5))
    assert after.planner == TABLE_FREE_FALLBACK        # the Path says which search ran
    ref = Planner(grid, cfg, cm.obstacle_mask()).plan((0.5, 0.5), (5.5, 3.5))
    assert ref.planner == name
    assert after.cost_m == pytest.approx(ref.cost_m, rel=1e-9)
    assert not planner.blocked[ref.cells[:, 0], ref.cells[:, 1]].any()
    # the table-free search is exact on the changed grid: its cells avoid the new marks
    assert not planner.blocked[after.cells[:, 0], after.cells[:, 1]].any()
    # astar and the rest are untouched by the fallback
    assert planner.plan((0.5, 0.5), (5.5, 3.5), "astar").planner == "astar"


def test_apply_window_refuses_what_it_cannot_do_exactly():
    grid = make_grid(room(), RES, 0.0, 0.0)
    weighted = Planner(grid, PlannerConfig(cost_weight=1.0))
    z = np.zeros((2, 2))
    with pytest.raises(ValueError, match="clearance cost"):
        weighted.apply_window((0, 0, 2, 2), z > 0, z > 0, z)
    planner = Planner(grid, PlannerConfig())
    with pytest.raises(ValueError, match="shape"):
        planner.apply_window((0, 0, 3, 2), z > 0, z > 0, z)
    with pytest.raises(ValueError, match="not inside"):
        planner.apply_window((79, 0, 81, 2), z > 0, z > 0, z)
