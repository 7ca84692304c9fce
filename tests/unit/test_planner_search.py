"""The planner's search: optimal lengths, valid moves, expansions, heuristics.

Ground truth: the Moving AI benchmark's optimal lengths (../shared/data/movingai, skipped when
absent) and, always, an independent textbook Dijkstra (heapq, written here) on seeded random
grids.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from services.planner import movingai, search
from services.planner.config import PlannerConfig
from services.planner.core import NoPath, Planner
from tests.support import SHARED_DATA

MOVINGAI = SHARED_DATA / "movingai"
SCENARIOS_PER_MAP = 200
SQRT2 = math.sqrt(2.0)
PURE = PlannerConfig(inflation_radius_m=0.0, shortcut=False)


def reference_dijkstra(blocked: np.ndarray, start: tuple[int, int], conn8: bool = True
                       ) -> np.ndarray:
    """Shortest cost from `start` to every cell, Moving AI move rule, by the book."""
    h, w = blocked.shape
    dist = np.full((h, w), np.inf)
    dist[start] = 0.0
    queue = [(0.0, start)]
    moves = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0)]
    if conn8:
        moves += [(dr, dc, SQRT2) for dr in (-1, 1) for dc in (-1, 1)]
    while queue:
        d, (r, c) = heapq.heappop(queue)
        if d > dist[r, c]:
            continue
        for dr, dc, step in moves:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w) or blocked[rr, cc]:
                continue
            if dr and dc and (blocked[r + dr, c] or blocked[r, c + dc]):
                continue
            if d + step < dist[rr, cc]:
                dist[rr, cc] = d + step
                heapq.heappush(queue, (d + step, (rr, cc)))
    return dist


def check_path(blocked: np.ndarray, cells: np.ndarray, start: tuple[int, int],
               goal: tuple[int, int], conn8: bool = True) -> float:
    """Assert the path is a chain of legal moves through free cells; return its length."""
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    assert not blocked[cells[:, 0], cells[:, 1]].any(), "path enters a blocked cell"
    steps = np.diff(cells, axis=0)
    assert (np.abs(steps) <= 1).all() and (np.abs(steps).sum(axis=1) > 0).all(), "not adjacent"
    diag = (steps[:, 0] != 0) & (steps[:, 1] != 0)
    if not conn8:
        assert not diag.any(), "diagonal move on a 4-connected grid"
    src = cells[:-1][diag]
    side_a = blocked[src[:, 0] + steps[diag, 0], src[:, 1]]
    side_b = blocked[src[:, 0], src[:, 1] + steps[diag, 1]]
    assert not (side_a | side_b).any(), "a diagonal move cuts a corner"
    return float((~diag).sum() + SQRT2 * diag.sum())


def random_grid(rng: np.random.Generator, h: int, w: int, density: float) -> np.ndarray:
    blocked = rng.random((h, w)) < density
    blocked[rng.integers(0, h), :] |= rng.random(w) < 0.8  # a broken wall or two
    blocked[:, rng.integers(0, w)] |= rng.random(h) < 0.8
    return blocked


def free_pairs(rng: np.random.Generator, blocked: np.ndarray, n: int):
    free = np.argwhere(~blocked)
    for _ in range(n):
        a, b = free[rng.integers(len(free), size=2)]
        yield (int(a[0]), int(a[1])), (int(b[0]), int(b[1]))


@pytest.mark.parametrize("seed", range(6))
def test_generated_maps_match_reference_dijkstra(seed):
    rng = np.random.default_rng(seed)
    blocked = random_grid(rng, 40 + 5 * seed, 50, 0.25)
    planner = Planner(movingai.as_grid(blocked), PURE)
    checked = 0
    for start, goal in free_pairs(rng, blocked, 25):
        truth = reference_dijkstra(blocked, start)[goal]
        if not np.isfinite(truth):
            with pytest.raises(NoPath):
                planner.search_cells(start, goal, "astar", "diagonal")
            continue
        results = {h: planner.search_cells(start, goal, "astar", h)
                   for h in ("diagonal", "euclidean", "manhattan")}
        dijkstra = planner.search_cells(start, goal, "dijkstra")
        for name, r in (*results.items(), ("dijkstra", dijkstra)):
            length = check_path(blocked, r.cells, start, goal)
            assert r.cost_cells == pytest.approx(length, rel=1e-12), name
        for name in ("diagonal", "euclidean"):
            assert results[name].cost_cells == pytest.approx(truth, rel=1e-9), name
            assert results[name].expanded <= dijkstra.expanded, name
        assert dijkstra.cost_cells == pytest.approx(truth, rel=1e-9)
        manhattan = results["manhattan"].cost_cells
        assert truth - 1e-9 <= manhattan <= SQRT2 * truth + 1e-9
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("seed", range(3))
def test_four_connected_matches_reference(seed):
    rng = np.random.default_rng(100 + seed)
    blocked = random_grid(rng, 35, 45, 0.2)
    planner = Planner(movingai.as_grid(blocked),
                      PlannerConfig(inflation_radius_m=0.0, shortcut=False, connectivity=4))
    checked = 0
    for start, goal in free_pairs(rng, blocked, 20):
        truth = reference_dijkstra(blocked, start, conn8=False)[goal]
        if not np.isfinite(truth):
            continue
        dijkstra = planner.search_cells(start, goal, "dijkstra")
        for h in ("manhattan", "diagonal", "euclidean"):  # all admissible on 4-connected
            r = planner.search_cells(start, goal, "astar", h)
            assert check_path(blocked, r.cells, start, goal, conn8=False) == truth
            assert r.cost_cells == pytest.approx(truth, rel=1e-12)
            assert r.expanded <= dijkstra.expanded
        checked += 1
    assert checked >= 5


def test_tie_breaking_runs_straight_down_the_plateau():
    """On an empty grid octile A* with larger-g-first expands only the cells of one path."""
    planner = Planner(movingai.as_grid(np.zeros((60, 60), bool)), PURE)
    r = planner.search_cells((5, 3), (50, 41), "astar", "diagonal")
    assert r.expanded == len(r.cells)
    assert r.cost_cells == pytest.approx(38 * SQRT2 + 7)


def test_start_equals_goal():
    planner = Planner(movingai.as_grid(np.zeros((5, 5), bool)), PURE)
    r = planner.search_cells((2, 2), (2, 2), "astar", "diagonal")
    assert r.cost_cells == 0.0 and r.expanded == 1 and len(r.cells) == 1


def _movingai_files():
    return [pytest.param(name, id=name) for name in movingai.MAPS]


@pytest.mark.timeout(240)  # a hang guard, not a speed limit: maze512 takes 20-60 s on a loaded 2-core machine
@pytest.mark.parametrize("name", _movingai_files())
def test_movingai_optimal(name):
    map_path = MOVINGAI / f"{name}.map"
    if not map_path.exists():
        pytest.skip(f"Moving AI data absent: {map_path} (../shared/data is not checked out)")
    blocked = movingai.load_map(map_path)
    scenarios = movingai.spread(movingai.load_scenarios(f"{map_path}.scen"), SCENARIOS_PER_MAP)
    # arena's file holds 160 queries: all of them; the others give SCENARIOS_PER_MAP.
    assert len(scenarios) >= min(SCENARIOS_PER_MAP, 160)
    assert len({s.bucket for s in scenarios}) >= min(10, len(scenarios))
    planner = Planner(movingai.as_grid(blocked), PURE)
    for s in scenarios:
        start, goal = (s.start_y, s.start_x), (s.goal_y, s.goal_x)
        astar = planner.search_cells(start, goal, "astar", "diagonal")
        dijkstra = planner.search_cells(start, goal, "dijkstra")
        euclid = planner.search_cells(start, goal, "astar", "euclidean")
        manhattan = planner.search_cells(start, goal, "astar", "manhattan")
        where = f"{name} bucket {s.bucket} {start}->{goal}"
        for label, r in (("astar", astar), ("dijkstra", dijkstra), ("euclidean", euclid)):
            assert check_path(blocked, r.cells, start, goal) == pytest.approx(r.cost_cells,
                                                                             rel=1e-12)
            assert r.cost_cells == pytest.approx(s.optimal_length, rel=1e-5), f"{label} {where}"
        assert astar.expanded <= dijkstra.expanded, where
        assert euclid.expanded <= dijkstra.expanded, where
        check_path(blocked, manhattan.cells, start, goal)
        assert manhattan.cost_cells >= s.optimal_length * (1 - 1e-5), where
        assert manhattan.cost_cells <= SQRT2 * s.optimal_length * (1 + 1e-5), where


def _generic(planner, start, goal):
    """The generic kernel's Dijkstra on the same query (a zero penalty takes its path)."""
    sp, ws = planner.space, planner.space.workspace
    s, g = planner._node(*start), planner._node(*goal)
    status, cells = search.astar_query(sp.blocked, np.zeros_like(sp.penalty), True, sp.w2, s, g,
                                       search.H_ZERO, True, ws["g"], ws["ints"], ws["heap_k"],
                                       ws["state"], 1 << 40, False)
    return status, cells, float(ws["g"][g]), int(ws["state"][search.S_EXPANDED])


@pytest.mark.parametrize("seed", range(3))
def test_uniform_dijkstra_is_the_generic_search(seed):
    """Dijkstra on uniform costs, 8-connected, takes `dijkstra_run` (exact g words, a lazy
    heap): the generic kernel's cost and, up to nodes at the goal's own cost, its expansions;
    sliced into budgets of 7 it ends the same; an A* after it on the same workspace too."""
    rng = np.random.default_rng(300 + seed)
    blocked = random_grid(rng, 45, 55, 0.22)
    planner = Planner(movingai.as_grid(blocked), PURE)
    sp, ws = planner.space, planner.space.workspace
    checked = 0
    for start, goal in free_pairs(rng, blocked, 25):
        truth = reference_dijkstra(blocked, start)
        if not np.isfinite(truth[goal]):
            continue
        r = planner.search_cells(start, goal, "dijkstra")
        assert check_path(blocked, r.cells, start, goal) == pytest.approx(r.cost_cells,
                                                                          rel=1e-12)
        assert r.cost_cells == pytest.approx(truth[goal], rel=1e-12)
        below = int((truth < truth[goal] - 1e-9).sum())
        at_most = int((truth <= truth[goal] + 1e-9).sum())
        assert below < r.expanded <= at_most
        status, _cells, cost, expanded = _generic(planner, start, goal)
        assert status == search.FOUND and cost == pytest.approx(r.cost_cells, rel=1e-12)
        assert below < expanded <= at_most
        s, g = planner._node(*start), planner._node(*goal)
        resume, slices = False, 0
        while True:
            status, cells = search.astar_query(sp.blocked, sp.penalty, False, sp.w2, s, g,
                                               search.H_ZERO, True, ws["g"], ws["ints"],
                                               ws["heap_k"], ws["state"], 7, resume)
            slices += 1
            if status != search.RUNNING:
                break
            resume = True
        assert status == search.FOUND and slices >= r.expanded // 7
        assert ws["g"][g] == r.cost_cells and (cells == r.cells).all()
        a = planner.search_cells(start, goal, "astar", "diagonal")
        assert a.cost_cells == pytest.approx(truth[goal], rel=1e-12)
        checked += 1
    assert checked >= 10


def test_uniform_dijkstra_compacts_a_full_open_list():
    """A full open list keeps exactly the entries of open nodes at their current key (closed
    nodes, older queries and superseded keys dropped) and is a heap again; a query whose open
    nodes alone fill it fails loudly instead of writing past it."""
    gen = 9
    n = 40
    gw = np.zeros(n, np.int64)
    seen = np.zeros(n, np.int32)
    entries = []
    for v, a, b, state in ((3, 5, 0, "open"), (4, 2, 1, "closed"), (5, 1, 3, "open"),
                           (6, 1, 0, "old"), (7, 4, 2, "open")):
        gw[v] = a | (b << search.A_BITS) | (3 << search.DIR_SHIFT)
        seen[v] = {"open": gen, "closed": -gen, "old": gen - 1}[state]
        entries.append((search._key(a + SQRT2 * b, 0.0), v))
    entries.append((search._key(6.0, 0.0), 3))  # superseded by the cheaper way to 3
    entries.append((search._key(2 + 3 * SQRT2, 0.0), 5))
    heap_k = np.array([k for k, _ in entries], np.int64)
    heap_n = np.array([v for _, v in entries], np.int32)
    size = search._lazy_compact(len(entries), heap_k, heap_n, gw, seen, gen)
    assert size == 3 and sorted(heap_n[:size]) == [3, 5, 7]
    assert heap_k[0] == heap_k[:size].min()
    assert set(heap_k[:size]) == {search._key(5.0, 0.0), search._key(1 + 3 * SQRT2, 0.0),
                                  search._key(4 + 2 * SQRT2, 0.0)}
    planner = Planner(movingai.as_grid(np.zeros((20, 20), bool)), PURE)
    sp, ws = planner.space, planner.space.workspace
    with pytest.raises(RuntimeError, match="open list full"):
        search.dijkstra_query(sp.blocked, sp.w2, planner._node(0, 0), planner._node(19, 19),
                              ws["g"], ws["ints"], np.zeros(4, np.int64), ws["state"], 1 << 40,
                              False)
