"""jps_packed's own parts: the dead-end fallback, the growing open list and the node layout.
Its exactness (every Moving AI scenario the JPS tests use, random grids and rooms
against the textbook Dijkstra, the same independent path checker) is tested with jps and
jps_plus in tests/unit/test_planner_jps.py (ALGOS).
"""

from __future__ import annotations

import numpy as np
import pytest

from services.planner import jps_packed, jps_plus, movingai, registry
from services.planner.core import Planner
from services.planner.search import H_DIAGONAL
from tests.unit.test_planner_jps import perfect_maze
from tests.unit.test_planner_search import (PURE, check_path, free_pairs, random_grid,
                                            reference_dijkstra)

NAME = "jps_packed"


def test_registered_with_its_cell_limit():
    # exactness on random grids, rooms, open grids, the Moving AI scenarios, and the refusals
    # of clearance costs and 4-connectivity: tests/unit/test_planner_jps.py (ALGOS)
    assert registry.get(NAME).max_cells == jps_packed.MAX_CELLS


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


@pytest.mark.parametrize("seed", range(2))
def test_open_list_grows_and_the_search_resumes(seed):
    """An open list too small for the next expansion makes the kernel return FULL; the
    planner doubles it and resumes the same query: same exact costs, checked paths."""
    rng = np.random.default_rng(70 + seed)
    blocked = random_grid(rng, 40, 60, 0.2)
    planner = Planner(movingai.as_grid(blocked), PURE)
    space = planner.space
    records = registry.get(NAME).planner.records(space)
    tables = registry.get("jps_plus").planner.tables(space)
    margin = 8 * min(space.w2, space.n_cells // space.w2) + 8
    grown = 0
    for start, goal in free_pairs(rng, blocked, 40):
        truth = reference_dijkstra(blocked, start)[goal]
        if not np.isfinite(truth):
            continue
        records["heap"] = np.empty((1, 3), np.int64)  # full before the first expansion
        r = planner.search_cells(start, goal, NAME)
        check_path(blocked, r.cells, start, goal)
        assert r.cost_cells == pytest.approx(truth, rel=1e-9), (start, goal)
        s, g = planner._node(*start), planner._node(*goal)
        if not (tables.peeled[s] or tables.peeled[g]):  # the packed search ran
            assert records["heap"].shape[0] >= margin
            grown += 1
    assert grown >= 10
    status = jps_packed.nodes_query(space.w2, records["rows"], s, g, H_DIAGONAL,
                                    records["node"], records["bits"], records["closed"],
                                    space.workspace["g"], space.workspace["ints"][0],
                                    np.empty((1, 3), np.int64), space.workspace["state"],
                                    10 ** 6, False)[0]
    assert status == jps_packed.FULL


def test_node_layout_holds_the_table_and_the_neighbours():
    """build_nodes packs jps_plus's table as int8 entries exactly (long jumps chained), and a
    node's entries tell which neighbours `_successors` asks about are free."""
    rng = np.random.default_rng(5)
    blocked = random_grid(rng, 40, 50, 0.25)
    blocked[5, :] = False  # a row and a column longer than the int8 reach, once chained
    blocked[:, 7] = False
    wide = np.zeros((300, 330), bool)
    wide[:40, :50] = blocked
    wide[150, 20:300] = True
    for grid in (blocked, wide):
        planner = Planner(movingai.as_grid(grid), PURE)
        tables = registry.get("jps_plus").planner.tables(planner.space)
        node = registry.get(NAME).planner.records(planner.space)["node"]
        w2 = planner.space.w2
        steps = [dr * w2 + dc for dr, dc in jps_plus.DIRECTIONS]
        assert np.abs(tables.table).max() > jps_packed.REACH8 or grid is blocked
        for x in np.flatnonzero(tables.pruned == 0):
            assert [jps_packed._entry(node, x, i, steps[i]) for i in range(8)] == list(
                tables.table[x])
            word = int(node[x, 0])
            for dr, dc in jps_plus.DIRECTIONS:
                free = tables.pruned[x + dr * w2 + dc] == 0
                if dr and dc:  # asked only with both side cells free
                    if tables.pruned[x + dr * w2] or tables.pruned[x + dc]:
                        continue
                assert jps_packed._free(word, dr, dc) == free


def test_long_jumps_are_exact():
    """On a wide, sparse grid (jumps of hundreds of cells, chained past the int8 reach) the
    packed search returns A*'s optimum (and the textbook Dijkstra's on two queries) with a
    checked path."""
    rng = np.random.default_rng(11)
    blocked = rng.random((260, 420)) < 0.004
    blocked[130, 30:400] = True
    blocked[20:240, 210] = True
    blocked[200, 210] = False
    planner = Planner(movingai.as_grid(blocked), PURE)
    tables = registry.get("jps_plus").planner.tables(planner.space)
    assert np.abs(tables.table).max() > 2 * jps_packed.REACH8
    for i, (start, goal) in enumerate(free_pairs(rng, blocked, 30)):
        r = planner.search_cells(start, goal, NAME)
        check_path(blocked, r.cells, start, goal)
        best = planner.search_cells(start, goal, "astar").cost_cells
        assert r.cost_cells == pytest.approx(best, rel=1e-9), (start, goal)
        if i < 2:
            assert r.cost_cells == pytest.approx(reference_dijkstra(blocked, start)[goal],
                                                 rel=1e-9)
