"""jps_packed's own parts: the dead-end fallback, the lazy open list's compaction and the node
layout. Its exactness (every Moving AI scenario the JPS tests use, random grids and rooms
against the textbook Dijkstra, the same independent path checker) is tested with jps and
jps_plus in tests/unit/test_planner_jps.py (ALGOS).
"""

from __future__ import annotations

import numpy as np
import pytest

from services.planner import jps_packed, movingai, registry
from services.planner.core import Planner
from services.planner.search import H_DIAGONAL, _key
from tests.unit.test_planner_jps import perfect_maze
from tests.unit.test_planner_search import (PURE, SQRT2, check_path, free_pairs, random_grid,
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
