"""jps_packed: exactly the optimum on every Moving AI scenario the JPS tests use, a legal full
cell path, the dead-end fallback, and the lazy open list's compaction.

Ground truth as for jps (tests/unit/test_planner_jps.py): the Moving AI optimal lengths
(../shared/data/movingai, skipped when absent) and the textbook Dijkstra of
tests/unit/test_planner_search.py on seeded random grids; the path checker is the same
independent one.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError
from services.planner import jps_packed, movingai, registry
from services.planner.config import PlannerConfig
from services.planner.core import NoPath, Planner
from services.planner.search import H_DIAGONAL, _key
from tests.support import SHARED_DATA
from tests.unit.test_planner_jps import perfect_maze
from tests.unit.test_planner_search import (PURE, SCENARIOS_PER_MAP, SQRT2, check_path,
                                            free_pairs, random_grid, reference_dijkstra)

MOVINGAI = SHARED_DATA / "movingai"
NAME = "jps_packed"


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("density", [0.1, 0.3])
def test_random_grids_match_reference_dijkstra(seed, density):
    rng = np.random.default_rng(2000 + seed)
    blocked = random_grid(rng, 30 + 7 * seed, 45, density)
    planner = Planner(movingai.as_grid(blocked), PURE)
    checked = 0
    for start, goal in free_pairs(rng, blocked, 30):
        truth = reference_dijkstra(blocked, start)[goal]
        if not np.isfinite(truth):
            with pytest.raises(NoPath):
                planner.search_cells(start, goal, NAME)
            continue
        r = planner.search_cells(start, goal, NAME)
        assert check_path(blocked, r.cells, start, goal) == pytest.approx(r.cost_cells,
                                                                         rel=1e-12)
        assert r.cost_cells == pytest.approx(truth, rel=1e-9), (start, goal)
        assert 1 <= r.expanded <= r.touched
        checked += 1
    assert checked >= 10


def test_rooms_and_pillars_match_reference():
    rng = np.random.default_rng(17)
    for _ in range(6):
        blocked = np.zeros((48, 64), bool)
        for _ in range(12):
            r, c = rng.integers(0, 44), rng.integers(0, 60)
            blocked[r:r + rng.integers(1, 5), c:c + rng.integers(1, 5)] = True
        blocked[24, 5:60] = True
        blocked[24, rng.integers(5, 60)] = False
        planner = Planner(movingai.as_grid(blocked), PURE)
        for start, goal in free_pairs(rng, blocked, 25):
            truth = reference_dijkstra(blocked, start)[goal]
            if not np.isfinite(truth):
                continue
            r = planner.search_cells(start, goal, NAME)
            check_path(blocked, r.cells, start, goal)
            assert r.cost_cells == pytest.approx(truth, rel=1e-9), (start, goal)


def test_open_grid_and_start_equals_goal():
    planner = Planner(movingai.as_grid(np.zeros((200, 200), bool)), PURE)
    r = planner.search_cells((5, 3), (150, 141), NAME)
    assert r.cost_cells == pytest.approx(138 * SQRT2 + 7)
    assert len(r.cells) == 146 and r.expanded <= 3
    r = planner.search_cells((7, 7), (7, 7), NAME)
    assert r.cost_cells == 0.0 and len(r.cells) == 1


def test_registered_with_its_limits_and_refusals():
    algorithm = registry.get(NAME)
    assert algorithm.informed and algorithm.uniform_costs_only and algorithm.conn8_only
    assert algorithm.max_cells == jps_packed.MAX_CELLS
    with pytest.raises(ConfigError, match="cost_weight"):
        PlannerConfig(algorithm=NAME, cost_weight=1.0)
    with pytest.raises(ConfigError, match="connectivity"):
        PlannerConfig(algorithm=NAME, connectivity=4)


@pytest.mark.parametrize("seed", range(3))
def test_dead_ends_and_mazes(seed):
    """Queries with an end in a pruned dead end take jps_plus's online fallback; the others
    the packed search; both exact, and the chains are closed again afterwards."""
    rng = np.random.default_rng(400 + seed)
    blocked = perfect_maze(rng, 15, 20)
    walls = np.argwhere(blocked[1:-1, 1:-1]) + 1
    for r, c in walls[rng.integers(len(walls), size=15 * seed)]:
        blocked[r, c] = False
    planner = Planner(movingai.as_grid(blocked), PURE)
    tables = registry.get("jps_plus").planner.tables(planner.space)
    before = tables.pruned.copy()
    for start, goal in free_pairs(rng, blocked, 30):
        truth = reference_dijkstra(blocked, start)[goal]
        r = planner.search_cells(start, goal, NAME)
        check_path(blocked, r.cells, start, goal)
        assert r.cost_cells == pytest.approx(truth, rel=1e-9), (start, goal)
    assert (tables.pruned == before).all()


def test_compaction_keeps_exactly_the_live_entries():
    """A full heap drops entries of closed nodes, of older queries and superseded keys, and is
    a heap again."""
    w2, goal = 10, 55
    node = np.zeros((100, 4), np.int64)
    stamp = 2 * 3
    gr, gc = divmod(goal, w2)

    def key(n, a, b):
        r, c = divmod(n, w2)
        dy, dx = abs(r - gr), abs(c - gc)
        return _key(a + SQRT2 * b, dx + dy + (SQRT2 - 2.0) * min(dx, dy))

    entries = []
    for n, a, b, state in ((11, 3, 0, "open"), (12, 2, 0, "closed"), (13, 1, 3, "open"),
                           (14, 1, 0, "old"), (22, 4, 1, "open")):
        node[n, 0] = a | (b << 32)
        s = {"open": stamp, "closed": stamp + 1, "old": stamp - 2}[state]
        node[n, 1] = (s << jps_packed.STAMP_SHIFT) | (0x5A << 32) | 1
        entries.append((key(n, a, b), n))
    entries.append((key(11, 4, 0), 11))  # superseded by the cheaper way to 11
    entries.append((key(13, 2, 3), 13))
    heap_k = np.array([k for k, _ in entries] + [0], np.int64)
    heap_n = np.array([m for _, m in entries] + [0], np.int32)
    size = jps_packed._compact(len(entries), heap_k, heap_n, node, stamp, gr, gc, w2,
                               H_DIAGONAL)
    assert size == 3
    assert sorted(heap_n[:size]) == [11, 13, 22]
    assert heap_k[0] == heap_k[:size].min()
    assert set(heap_k[:size]) == {key(11, 3, 0), key(13, 1, 3), key(22, 4, 1)}


def test_node_layout_holds_the_table_and_the_neighbours():
    """build_nodes packs jps_plus's table and the blocked-neighbour mask exactly."""
    rng = np.random.default_rng(5)
    blocked = random_grid(rng, 40, 50, 0.25)
    planner = Planner(movingai.as_grid(blocked), PURE)
    tables = registry.get("jps_plus").planner.tables(planner.space)
    node = registry.get(NAME).planner.records(planner.space)["node"]
    w2 = planner.space.w2
    for x in np.flatnonzero(tables.pruned == 0):
        assert [jps_packed._entry(node, x, i) for i in range(8)] == list(tables.table[x])
        mask = (int(node[x, 1]) >> 32) & 0xFF
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr or dc:
                    assert jps_packed._free(mask, dr, dc) == (
                        tables.pruned[x + dr * w2 + dc] == 0)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", [pytest.param(n, id=n) for n in movingai.MAPS])
def test_movingai_optimal(name):
    map_path = MOVINGAI / f"{name}.map"
    if not map_path.exists():
        pytest.skip(f"Moving AI data absent: {map_path} (../shared/data is not checked out)")
    blocked = movingai.load_map(map_path)
    scenarios = movingai.spread(movingai.load_scenarios(f"{map_path}.scen"), SCENARIOS_PER_MAP)
    assert len(scenarios) >= min(SCENARIOS_PER_MAP, 160)
    planner = Planner(movingai.as_grid(blocked), PURE)
    for s in scenarios:
        start, goal = (s.start_y, s.start_x), (s.goal_y, s.goal_x)
        r = planner.search_cells(start, goal, NAME)
        where = f"{NAME} {name} bucket {s.bucket} {start}->{goal}"
        assert check_path(blocked, r.cells, start, goal) == pytest.approx(
            r.cost_cells, rel=1e-12), where
        assert r.cost_cells == pytest.approx(s.optimal_length, rel=1e-5), where
