"""Jump Point Search: exactly A*'s optimal cost, a legal full cell path, and its fallbacks.

Ground truth as for A* (tests/unit/test_planner_search.py): the Moving AI optimal lengths
(../shared/data/movingai, skipped when absent) and the textbook Dijkstra written there, on
seeded random grids; the path checker is the same independent one.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError
from services.planner import movingai
from services.planner.config import PlannerConfig
from services.planner import deadends, jps, registry
from services.planner.core import NoPath, Planner, UnknownPlanner
from tests.support import SHARED_DATA
from tests.unit.test_planner_search import (PURE, SCENARIOS_PER_MAP, SQRT2, check_path,
                                            free_pairs, random_grid, reference_dijkstra)

MOVINGAI = SHARED_DATA / "movingai"
ALGOS = ("jps", "jps_plus", "jps_packed")


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("density", [0.1, 0.3])
def test_random_grids_match_reference_dijkstra(seed, density, algo):
    rng = np.random.default_rng(1000 + seed)
    blocked = random_grid(rng, 30 + 7 * seed, 45, density)
    planner = Planner(movingai.as_grid(blocked), PURE)
    checked = 0
    for start, goal in free_pairs(rng, blocked, 30):
        truth = reference_dijkstra(blocked, start)[goal]
        if not np.isfinite(truth):
            with pytest.raises(NoPath):
                planner.search_cells(start, goal, algo)
            continue
        r = planner.search_cells(start, goal, algo)
        assert check_path(blocked, r.cells, start, goal) == pytest.approx(r.cost_cells,
                                                                         rel=1e-12)
        assert r.cost_cells == pytest.approx(truth, rel=1e-9), (start, goal)
        assert 1 <= r.expanded <= r.touched
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("algo", ALGOS)
def test_rooms_and_pillars_match_reference(algo):
    """Sparse maps with long open runs and many corners, where the forced-neighbour rules do
    the work (random noise alone rarely leaves long straight jumps)."""
    rng = np.random.default_rng(7)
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
            r = planner.search_cells(start, goal, algo)
            check_path(blocked, r.cells, start, goal)
            assert r.cost_cells == pytest.approx(truth, rel=1e-9), (start, goal)


@pytest.mark.parametrize("algo", ALGOS)
def test_open_grid_expands_a_handful_of_jump_points(algo):
    planner = Planner(movingai.as_grid(np.zeros((200, 200), bool)), PURE)
    r = planner.search_cells((5, 3), (150, 141), algo)
    assert r.cost_cells == pytest.approx(138 * SQRT2 + 7)
    assert len(r.cells) == 146 and r.expanded <= 3
    astar = planner.search_cells((5, 3), (150, 141), "astar")
    assert astar.expanded == len(astar.cells)  # A* walks the plateau cell by cell


@pytest.mark.parametrize("algo", ALGOS)
def test_start_equals_goal(algo):
    planner = Planner(movingai.as_grid(np.zeros((5, 5), bool)), PURE)
    r = planner.search_cells((2, 2), (2, 2), algo)
    assert r.cost_cells == 0.0 and len(r.cells) == 1


@pytest.mark.parametrize("algo", ALGOS)
def test_clearance_cost_and_four_connectivity_are_refused(algo):
    """JPS's pruning assumes uniform costs on 8 moves: refused with the reason, at start-up
    (the config) and per request (a planner configured otherwise)."""
    with pytest.raises(ConfigError, match="cost_weight"):
        PlannerConfig(algorithm=algo, cost_weight=1.0)
    with pytest.raises(ConfigError, match="connectivity"):
        PlannerConfig(algorithm=algo, connectivity=4)
    assert PlannerConfig(algorithm=algo).algorithm == algo
    blocked = np.zeros((30, 30), bool)
    blocked[10:20, 15] = True
    for cfg in (PlannerConfig(inflation_radius_m=0.0, cost_weight=2.0),
                PlannerConfig(inflation_radius_m=0.0, connectivity=4)):
        planner = Planner(movingai.as_grid(blocked), cfg)
        with pytest.raises(UnknownPlanner, match="cost_weight|connectivity"):
            planner.plan((2.5, 15.5), (28.5, 15.5), algo)
        assert planner.plan((2.5, 15.5), (28.5, 15.5), "astar").planner == "astar"


def test_registered_with_their_limits():
    for name in ALGOS:
        algorithm = registry.get(name)
        assert algorithm.informed and algorithm.uniform_costs_only and algorithm.conn8_only
    assert registry.get("jps_plus").planner.prepare is not None
    assert registry.get("jps").max_cells == registry.get("jps_plus").max_cells == jps.MAX_CELLS


@pytest.mark.timeout(120)  # the two 60 s budgets of this test and jps_packed's, now one test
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
        for algo in ALGOS:
            r = planner.search_cells(start, goal, algo)
            where = f"{algo} {name} bucket {s.bucket} {start}->{goal}"
            assert check_path(blocked, r.cells, start, goal) == pytest.approx(
                r.cost_cells, rel=1e-12), where
            assert r.cost_cells == pytest.approx(s.optimal_length, rel=1e-5), where


def perfect_maze(rng: np.random.Generator, cells_r: int, cells_c: int) -> np.ndarray:
    """A maze with exactly one path between any two cells (randomised depth-first search),
    corridors one cell wide: every cell is a dead end for the pruning."""
    h, w = 2 * cells_r + 1, 2 * cells_c + 1
    blocked = np.ones((h, w), bool)
    stack = [(0, 0)]
    seen = {(0, 0)}
    blocked[1, 1] = False
    while stack:
        r, c = stack[-1]
        nxt = [(r + dr, c + dc) for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0))
               if 0 <= r + dr < cells_r and 0 <= c + dc < cells_c and (r + dr, c + dc) not in seen]
        if not nxt:
            stack.pop()
            continue
        nr, nc = nxt[rng.integers(len(nxt))]
        blocked[2 * nr + 1, 2 * nc + 1] = False
        blocked[r + nr + 1, c + nc + 1] = False
        seen.add((nr, nc))
        stack.append((nr, nc))
    return blocked


@pytest.mark.parametrize("seed", range(3))
def test_dead_end_pruning_is_exact_on_mazes_and_pockets(seed):
    """jps_plus prunes dead ends: on a perfect maze all of it, every query opening the chains of
    both ends; with a loop or two cut in, a core remains and pockets hang off it."""
    rng = np.random.default_rng(300 + seed)
    blocked = perfect_maze(rng, 15, 20)
    if seed > 0:  # loops: knock out some walls
        walls = np.argwhere(blocked[1:-1, 1:-1]) + 1
        for r, c in walls[rng.integers(len(walls), size=10 * seed)]:
            blocked[r, c] = False
    planner = Planner(movingai.as_grid(blocked), PURE)
    padded = np.ones((blocked.shape[0] + 2, blocked.shape[1] + 2), np.uint8)
    padded[1:-1, 1:-1] = blocked
    peeled, _up = deadends.peel(padded.ravel(), blocked.shape[1] + 2)
    share = peeled.sum() / (~blocked).sum()
    assert share == 1.0 if seed == 0 else 0.0 < share < 1.0
    for start, goal in free_pairs(rng, blocked, 30):
        truth = reference_dijkstra(blocked, start)[goal]
        r = planner.search_cells(start, goal, "jps_plus")
        check_path(blocked, r.cells, start, goal)
        assert r.cost_cells == pytest.approx(truth, rel=1e-9), (start, goal)
    tables = registry.get("jps_plus").planner.tables(planner.space)
    assert (tables.pruned == (padded.ravel() | peeled)).all()  # finish() closed the chains


PURE_PYTHON_CHECK = """
import numpy as np
from services.planner import movingai, registry
from services.planner.core import Planner
from tests.unit.test_planner_search import PURE, free_pairs, random_grid
rng = np.random.default_rng(11)
blocked = random_grid(rng, 24, 30, 0.1)
blocked[12, 2:28] = True  # a wall with one gap: long jumps and dead ends
blocked[12, 17] = False
planner = Planner(movingai.as_grid(blocked), PURE)
for start, goal in free_pairs(rng, blocked, 6):
    for name in sorted(registry.algorithms()):
        try:
            print(name, start, goal, repr(planner.search_cells(start, goal, name).cost_cells))
        except Exception as exc:
            print(name, start, goal, type(exc).__name__)
"""


def test_every_planner_plans_the_same_without_the_jit():
    """With NUMBA_DISABLE_JIT=1 (numba's debugging mode: the kernels run as plain Python on
    numpy scalars) every planner finds the same costs as compiled: numpy's bools add as "or"
    and do not subtract, and its int64 raises where numba wraps, which made jps, jps_plus and
    jps_packed fail there until session 11."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    run = lambda jit_off: subprocess.run(  # noqa: E731
        [sys.executable, "-c", PURE_PYTHON_CHECK], cwd=root, capture_output=True, text=True,
        timeout=240, env={**os.environ, "NUMBA_DISABLE_JIT": "1" if jit_off else "0"})
    compiled, plain = run(False), run(True)
    assert compiled.returncode == 0 and plain.returncode == 0, (compiled.stderr, plain.stderr)
    lines = compiled.stdout.splitlines()
    assert len(lines) == 6 * len(registry.algorithms()), compiled.stdout
    costs = [line for line in lines if line.rsplit(" ", 1)[1][0].isdigit()]
    assert len(costs) >= len(lines) // 2, compiled.stdout  # most pairs connect: a real check
    assert plain.stdout.splitlines() == lines
