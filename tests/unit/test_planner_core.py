"""The planner's core on small hand-made maps: inflation, cost layer, snapping, every failure,
shortcutting and the path it hands the controller."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from common import grid as gridlib
from common.config import ConfigError, load_config
from services.planner import registry, search
from services.planner.config import PlannerConfig
from services.planner.core import (BadCoordinates, GoalInObstacle, GoalOutsideMap, NoPath,
                                   PlanCanceled, Planner, PlanningError, PlanTimeout,
                                   StartInObstacle, StartOutsideMap, UnknownHeuristic,
                                   UnknownPlanner, distance_to_polyline, polyline_length)

RES = 0.05


def room(h: int = 40, w: int = 60) -> np.ndarray:
    """A walled room of free cells (int8 occupancy values)."""
    data = np.zeros((h, w), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return data


def grid_of(data: np.ndarray):
    return gridlib.make_grid(data, RES, -1.0, -0.5)


def brute_clearance(obstacle: np.ndarray) -> np.ndarray:
    pts = np.argwhere(obstacle)
    rr, cc = np.mgrid[0:obstacle.shape[0], 0:obstacle.shape[1]]
    d = np.hypot(rr[..., None] - pts[:, 0], cc[..., None] - pts[:, 1])
    return d.min(axis=-1)


def sample_path(poses: np.ndarray, step_m: float = 0.005) -> np.ndarray:
    out = [poses[:1]]
    for a, b in zip(poses[:-1], poses[1:]):
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / step_m)) + 1)
        out.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.vstack(out)


def cells_of(grid, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cols = np.floor((pts[:, 0] - grid.origin_x) / grid.resolution).astype(int)
    rows = np.floor((pts[:, 1] - grid.origin_y) / grid.resolution).astype(int)
    return rows, cols


# -- configuration space -----------------------------------------------------------------------

def test_inflation_blocks_exactly_the_disc_around_an_obstacle():
    data = np.zeros((30, 30), np.int8)
    data[15, 12] = 100
    p = Planner(grid_of(data), PlannerConfig())
    radius_cells = (0.105 + 0.05) / RES
    expected = brute_clearance(data >= 50) <= radius_cells + 1e-12
    np.testing.assert_array_equal(p.blocked, expected)
    assert p.blocked[15, 12 + 3] and not p.blocked[15, 12 + 4]  # 3 cells = 0.15 m <= 0.155 m
    assert p.blocked.sum() == 29  # lattice points with r^2 <= 9.61


def test_unknown_cells_are_a_setting():
    data = room()
    data[10:30, 30] = -1
    data[1:10, 30] = 100
    data[30:-1, 30] = 100
    g = grid_of(data)
    blocked_by_unknown = Planner(g, PlannerConfig(inflation_radius_m=0.0))
    through_unknown = Planner(g, PlannerConfig(inflation_radius_m=0.0, unknown_is_free=True))
    start, goal = gridlib.cell_center(g, 20, 10), gridlib.cell_center(g, 20, 50)
    with pytest.raises(NoPath):
        blocked_by_unknown.plan(start, goal)
    assert through_unknown.plan(start, goal).length_m == pytest.approx(40 * RES, abs=1e-9)


def test_cost_weight_keeps_the_path_away_from_walls_where_cheap():
    data = room(40, 80)
    data[1:20, 40] = 100  # a wall from the bottom: the short way hugs its tip
    g = grid_of(data)
    start = (-1.0 + 10 * RES, -0.5 + 5 * RES)
    goal = (-1.0 + 70 * RES, -0.5 + 5 * RES)
    pure = Planner(g, PlannerConfig(shortcut=False)).plan(start, goal)
    kept = Planner(g, PlannerConfig(shortcut=False, cost_weight=5.0, cost_decay_m=0.3)
                   ).plan(start, goal)
    clearance = Planner(g, PlannerConfig()).clearance_m

    def min_clearance(result):
        return clearance[result.cells[:, 0], result.cells[:, 1]].min()

    assert min_clearance(kept) > min_clearance(pure) + 0.05
    assert kept.length_m > pure.length_m          # it pays some length for the clearance
    assert pure.cost_m == pytest.approx(polyline_length(
        np.stack(gridlib.cell_center(g, pure.cells[:, 0], pure.cells[:, 1]), axis=1)), rel=1e-9)
    assert kept.cost_m > kept.length_m


# -- goals and start ---------------------------------------------------------------------------

def test_goal_in_inflated_zone_snaps_to_the_nearest_free_cell():
    data = room()
    data[20, 30] = 100
    g = grid_of(data)
    p = Planner(g, PlannerConfig())
    gx, gy = gridlib.cell_center(g, 20, 32)  # 0.1 m from the obstacle: inflated
    r = p.plan((-1.0 + 5 * RES, -0.5 + 5 * RES), (gx, gy))
    end_row, end_col = gridlib.world_to_cell(g, *r.poses[-1])
    assert not p.blocked[end_row, end_col]
    # (20, 34) is 2 cells away; (19, 33) and (21, 33) are sqrt(10) > 3.1 cells from the
    # obstacle, free, and only sqrt(2) cells away.
    assert r.goal_snap_m == pytest.approx(math.sqrt(2) * RES)
    assert (end_row, end_col) in {(19, 33), (21, 33)}
    assert r.poses[-1] == pytest.approx(gridlib.cell_center(g, end_row, end_col))


def test_start_in_inflated_zone_snaps_too():
    data = room()
    g = grid_of(data)
    p = Planner(g, PlannerConfig())
    sx, sy = gridlib.cell_center(g, 3, 20)  # 0.1 m from the bottom wall
    r = p.plan((sx, sy), gridlib.cell_center(g, 20, 30))
    assert r.start_snap_m == pytest.approx(RES)
    assert r.poses[0] == pytest.approx(gridlib.cell_center(g, 4, 20))


def test_free_goal_path_ends_exactly_at_the_goal_and_starts_at_the_robot_cell():
    g = grid_of(room())
    p = Planner(g, PlannerConfig())
    start, goal = (-0.73, -0.21), (1.3456, 0.9123)
    r = p.plan(start, goal)
    assert tuple(r.poses[-1]) == goal
    assert r.poses[0] == pytest.approx(gridlib.cell_center(g, *gridlib.world_to_cell(g, *start)))
    assert r.goal_snap_m == 0.0 and r.start_snap_m == 0.0
    assert len(r.poses) == 2  # an empty room: one straight segment after shortcutting


@pytest.mark.parametrize("goal, text", [
    ((5.0, 0.0), "outside the map"),
    ((-1.0 + 30.5 * RES, -0.5 + 20.5 * RES), "inside an obstacle"),
    ((-1.0 + 10.5 * RES, -0.5 + 30.5 * RES), "in unknown space"),
    ((-1.0 + 45.5 * RES, -0.5 + 20.5 * RES), "inside the inflated zone"),
])
def test_every_goal_rejection_says_why(goal, text):
    data = room()
    data[14:27, 24:37] = 100      # a 13 x 13 block: its centre is 0.3 m from free space
    data[25:38, 4:17] = -1        # unknown patch
    data[17:24, 42:44] = 100      # a thin wall: (20, 45) is 2 cells from it
    p = Planner(grid_of(data), PlannerConfig(goal_tolerance_m=0.05))
    with pytest.raises((GoalOutsideMap, GoalInObstacle)) as err:
        p.plan((-1.0 + 5.5 * RES, -0.5 + 5.5 * RES), goal)
    reason = str(err.value)
    assert text in reason
    assert isinstance(err.value, PlanningError) and err.value.state == "rejected"
    if text != "outside the map":
        assert "nearest free cell is" in reason and "tolerance of 0.05 m" in reason
    else:
        assert "x in [-1.00, 2.00]" in reason


def test_obstacle_goal_reports_the_true_distance_to_free_space():
    data = room()
    data[14:27, 24:37] = 100
    p = Planner(grid_of(data), PlannerConfig())
    centre = gridlib.cell_center(p.grid, 20, 30)
    with pytest.raises(GoalInObstacle) as err:
        p.plan((-0.7, -0.2), centre)
    expected = p.free_distance_m[20, 30]
    assert expected > 0.4  # 6 cells of block + 3 of inflation, and a bit
    assert f"is {expected:.2f} m away" in str(err.value)


def test_start_failures():
    data = room()
    data[14:27, 24:37] = 100
    p = Planner(grid_of(data), PlannerConfig())
    with pytest.raises(StartOutsideMap, match="the robot .* is outside the map"):
        p.plan((-3.0, 0.0), (0.0, 0.0))
    with pytest.raises(StartInObstacle, match="the robot .* inside an obstacle"):
        p.plan(gridlib.cell_center(p.grid, 20, 30), (-0.7, -0.2))


def test_unreachable_goal_is_no_path_with_reason():
    data = room()
    data[:, 30] = 100
    p = Planner(grid_of(data), PlannerConfig())
    with pytest.raises(NoPath, match="not connected") as err:
        p.plan((-0.7, 0.2), (1.5, 0.2))
    assert err.value.state == "no_path"


def test_gap_narrower_than_the_robot_is_no_path_but_wide_enough_passes():
    for gap_cells, passes in ((5, False), (7, True)):  # the C-space gap: 5 - 2*3 < 0; 7 -> 1
        data = room(40, 60)
        data[:, 30] = 100
        data[20:20 + gap_cells, 30] = 0
        p = Planner(grid_of(data), PlannerConfig())
        if passes:
            assert p.plan((-0.7, 0.2), (1.5, 0.2)).length_m > 2.2
        else:
            with pytest.raises(NoPath):
                p.plan((-0.7, 0.2), (1.5, 0.2))


def test_time_limit_and_cancel_are_checked_between_slices():
    data = np.zeros((400, 400), np.int8)
    data[::4, 1:-1] = 100          # a serpentine: the search must expand ~most of the grid
    data[2::8, 1] = 0
    data[2::8, -2] = 0
    data[::8, -2] = 0
    data[4::8, 1] = 0
    p = Planner(gridlib.make_grid(data, 1.0, 0.0, 0.0),
                PlannerConfig(inflation_radius_m=0.0, time_limit_s=1.0))
    calls = itertools.count()
    fake_stopwatch = lambda: 0.6 * next(calls)  # noqa: E731: 0, 0.6, 1.2 s...
    with pytest.raises(PlanTimeout, match="time limit of 1 s") as err:
        p.plan((0.5, 1.5), (398.5, 397.5), "dijkstra", elapsed_s=fake_stopwatch)
    assert err.value.state == "no_path"
    with pytest.raises(PlanCanceled):
        p.plan((0.5, 1.5), (398.5, 397.5), "dijkstra", cancelled=lambda: True)
    r = p.plan((0.5, 1.5), (398.5, 397.5), "astar", elapsed_s=lambda: 0.002)
    assert r.plan_ms == pytest.approx(2.0) and r.expanded > 3 * (1 << 14)


# -- paths -------------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_shortcut_paths_never_touch_a_blocked_cell(seed):
    rng = np.random.default_rng(seed)
    data = room(60, 80)
    for _ in range(25):
        r, c = rng.integers(2, 58), rng.integers(2, 78)
        data[r:r + rng.integers(1, 5), c:c + rng.integers(1, 5)] = 100
    g = grid_of(data)
    p = Planner(g, PlannerConfig())
    raw = Planner(g, PlannerConfig(shortcut=False))
    free = np.argwhere(~p.blocked)
    done = 0
    for _ in range(20):
        a, b = free[rng.integers(len(free), size=2)]
        start, goal = gridlib.cell_center(g, *a), gridlib.cell_center(g, *b)
        try:
            r = p.plan(start, goal)
        except NoPath:
            continue
        rows, cols = cells_of(g, sample_path(r.poses))
        assert not p.blocked[rows, cols].any()
        assert r.length_m <= raw.plan(start, goal).length_m + 1e-9
        assert tuple(r.poses[-1]) == pytest.approx(goal)
        done += 1
    assert done >= 10


def test_shortcut_with_clearance_cost_never_runs_closer_to_walls_than_the_grid_path():
    rng = np.random.default_rng(7)
    data = room(60, 80)
    for _ in range(20):
        r, c = rng.integers(2, 58), rng.integers(2, 78)
        data[r:r + rng.integers(1, 4), c:c + rng.integers(1, 4)] = 100
    g = grid_of(data)
    cfg = PlannerConfig(cost_weight=3.0, cost_decay_m=0.25)
    p = Planner(g, cfg)
    free = np.argwhere(~p.blocked)
    shortened = 0
    for _ in range(15):
        a, b = free[rng.integers(len(free), size=2)]
        try:
            r = p.plan(gridlib.cell_center(g, *a), gridlib.cell_center(g, *b))
        except NoPath:
            continue
        rows, cols = cells_of(g, sample_path(r.poses))
        along_grid_path = p.clearance_m[r.cells[:, 0], r.cells[:, 1]].min()
        assert p.clearance_m[rows, cols].min() >= along_grid_path - 1e-12
        shortened += len(r.poses) < len(r.cells)
    assert shortened >= 5


def test_segment_free_refuses_to_squeeze_through_a_corner():
    blocked = np.zeros((6, 6), np.uint8)
    blocked[2, 3] = blocked[3, 2] = 1  # two cells touching at a corner
    flat = blocked.ravel()
    assert not search.segment_free(flat, 6, 2.5, 2.5, 3.5, 3.5)   # through the corner
    assert search.segment_free(flat, 6, 1.5, 1.5, 2.5, 2.5)       # elsewhere on the diagonal
    assert not search.segment_free(flat, 6, 0.5, 3.5, 5.5, 3.2)   # crosses (3, 2)


def test_distance_to_polyline():
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    assert distance_to_polyline(pts, 1.0, 0.5) == pytest.approx(0.5)
    assert distance_to_polyline(pts, 3.0, 3.0) == pytest.approx(math.sqrt(2))
    assert distance_to_polyline(pts[:1], 3.0, 4.0) == pytest.approx(5.0)


def test_planner_and_heuristic_are_reported():
    p = Planner(grid_of(room()), PlannerConfig())
    a = p.plan((-0.7, -0.2), (1.2, 0.8), "astar", "euclidean")
    d = p.plan((-0.7, -0.2), (1.2, 0.8), "dijkstra", "euclidean")
    assert (a.planner, a.heuristic) == ("astar", "euclidean")
    assert (d.planner, d.heuristic) == ("dijkstra", "none")
    assert a.expanded < d.expanded and a.cost_m == pytest.approx(d.cost_m)


# -- configuration -----------------------------------------------------------------------------

@pytest.mark.parametrize("table, key", [
    ({"algorithm": "rrt"}, "planner.algorithm: expected one of the registered planners"),
    ({"planner": "astar"}, r"planner.planner: renamed planner.algorithm"),
    ({"astar": {"w": 1}}, "planner: unknown key"),
    ({"heuristic": "chebyshev"}, "planner.heuristic"),
    ({"connectivity": 6}, "planner.connectivity"),
    ({"inflation_radius_m": -0.1}, "planner.inflation_radius_m"),
    ({"goal_tolerance_m": float("nan")}, "planner.goal_tolerance_m"),
    ({"time_limit_s": 0}, "planner.time_limit_s"),
    ({"costmap_period_s": 0}, "planner.costmap_period_s"),
    ({"cost_decay_m": 0.0}, "planner.cost_decay_m"),
    ({"warp": 9}, "planner"),
])
def test_bad_config_is_an_error_naming_the_key(table, key):
    with pytest.raises(ConfigError, match=key):
        load_config(PlannerConfig, table, "planner")


# -- the registry and the checks outside the search ------------------------------------------

def test_registry_holds_astar_and_dijkstra_on_one_kernel():
    assert {"astar", "dijkstra"} <= set(registry.names())
    a, d = registry.get("astar"), registry.get("dijkstra")
    assert a.planner == d.planner == registry.KernelPlanner(search.astar_query)
    assert a.informed and not d.informed
    with pytest.raises(registry.UnknownPlanner, match=r"unknown planner 'rrt' \(registered: "):
        registry.get("rrt")
    with pytest.raises(ValueError, match="twice"):
        registry.register("astar")(lambda *a: None)


def test_a_registered_planner_reuses_snapping_time_limit_and_shortcutting():
    """A new algorithm (a breadth-first search, in plain Python) registered by name gets the
    C-space, snapping, component check and shortcutting of the core without any of its own."""
    calls = []

    def bfs(blocked, penalty, use_penalty, w2, start, goal, heuristic, conn8, g, ints,
            heap_k, state, budget, resume):
        calls.append((heuristic, conn8))
        parent = {start: -1}
        frontier = [start]
        while frontier and goal not in parent:
            nxt = []
            for n in frontier:
                for dn in (1, -1, w2, -w2):
                    if blocked[n + dn] == 0 and n + dn not in parent:
                        parent[n + dn] = n
                        nxt.append(n + dn)
            frontier = nxt
        if goal not in parent:
            return search.EXHAUSTED, np.empty((0, 2), np.int64)
        nodes = [goal]
        while parent[nodes[-1]] >= 0:
            nodes.append(parent[nodes[-1]])
        nodes.reverse()
        state[search.S_EXPANDED] = len(parent)
        g[goal] = len(nodes) - 1
        return search.FOUND, np.array([[n // w2 - 1, n % w2 - 1] for n in nodes], np.int64)

    registry.register("bfs_test", informed=False, conn8_only=True)(bfs)
    try:
        data = room()
        data[10:30, 30] = 100
        p = Planner(grid_of(data), PlannerConfig())
        r = p.plan((-0.7, -0.2), (1.2, 0.8), "bfs_test")
        assert calls == [(search.H_ZERO, True)]
        assert (r.planner, r.heuristic) == ("bfs_test", "none")
        assert r.poses[-1].tolist() == [1.2, 0.8]
        assert len(r.poses) < len(r.cells)  # shortcut by the core, not by the algorithm
        assert not p.blocked[tuple(r.cells.T)].any()
        with pytest.raises(GoalOutsideMap):  # the checks and their reasons are the core's
            p.plan((-0.7, -0.2), (5.0, 0.0), "bfs_test")
        snapped = p.plan((-0.7, -0.2), (0.45, 0.5), "bfs_test")  # inflated zone: snapped
        assert 0 < snapped.goal_snap_m <= 0.2
        with pytest.raises(UnknownPlanner, match="connectivity = 8"):
            Planner(grid_of(data), PlannerConfig(connectivity=4)).plan(
                (-0.7, -0.2), (1.2, 0.8), "bfs_test")
    finally:
        registry.unregister("bfs_test")


def test_a_planner_object_keeps_per_map_state_and_is_always_finished():
    """The second way to plug in: an object with search/finish and a per-map cache."""

    class Counting:
        def __init__(self):
            self.finished = 0

        def search(self, space, start, goal, heuristic, budget, resume):
            space.cache["built"] = space.cache.get("built", 0) + (0 if resume else 1)
            return search.astar_query(space.blocked, space.penalty, space.use_penalty, space.w2,
                                      start, goal, heuristic, space.conn8,
                                      space.workspace["g"], space.workspace["ints"],
                                      space.workspace["heap_k"], space.workspace["state"],
                                      64, resume)

        def finish(self, space):
            self.finished += 1

    algo = Counting()
    registry.register("counting_test", informed=False, max_cells=10_000)(algo)
    try:
        p = Planner(grid_of(room()), PlannerConfig(time_limit_s=1e-9))
        r = p.plan((-0.7, -0.2), (-0.6, -0.2), "counting_test")  # a few cells: one slice
        assert r.planner == "counting_test" and algo.finished == 1
        with pytest.raises(PlanTimeout):  # many slices, the time limit between them
            p.plan((-0.7, -0.2), (1.2, 0.8), "counting_test", elapsed_s=lambda: 1.0)
        assert algo.finished == 2 and p.space.cache["built"] == 2
        big = Planner(grid_of(room(120, 120)), PlannerConfig())
        with pytest.raises(UnknownPlanner, match="at most 10000 cells"):
            big.plan((-0.7, -0.2), (1.2, 0.8), "counting_test")
    finally:
        registry.unregister("counting_test")


@pytest.mark.parametrize("start, goal, error, needle", [
    ((-0.7, -0.2), (1.2, 0.8, "bogo", None), UnknownPlanner, "unknown planner 'bogo'"),
    ((-0.7, -0.2), (1.2, 0.8, "astar", "zigzag"), UnknownHeuristic, "unknown heuristic"),
    ((-0.7, -0.2), (float("nan"), 0.8, None, None), BadCoordinates, "not finite"),
    ((float("inf"), -0.2), (1.2, 0.8, None, None), BadCoordinates, "the start (inf"),
    ((-0.7, -0.2), (1e300, 0.8, None, None), BadCoordinates, "more than 1e+06 m"),
])
def test_bad_requests_are_rejected_before_the_search(start, goal, error, needle):
    p = Planner(grid_of(room()), PlannerConfig())
    with pytest.raises(error, match=__import__("re").escape(needle)) as err:
        p.plan(start, goal[:2], goal[2], goal[3])
    assert err.value.state == "rejected"


def test_costmap_layers_lethal_inscribed_decay_and_unknown():
    data = room()
    data[20, 30] = 100
    data[1:4, 1:4] = -1
    cfg = PlannerConfig(inflation_radius_m=0.1, cost_decay_m=0.1)
    p = Planner(grid_of(data), cfg)
    cm = p.costmap_grid(stamp=3.0).data
    assert cm[20, 30] == 100 and cm[20, 31] == 99 and cm[20, 32] == 99  # 0.1 m: inscribed
    assert 0 < cm[20, 33] < 99 and cm[20, 33] > cm[20, 34] >= cm[20, 36]  # decaying
    assert cm[2, 2] == -1 and cm[20, 45] == 0
    live = np.zeros_like(data, dtype=bool)
    live[10, 10] = True
    q = Planner(grid_of(data), cfg, obstacles=live)
    assert q.costmap_grid().data[10, 10] == 100 and q.blocked[10, 11]
    assert not p.blocked[10, 10]
