"""JPS+: Jump Point Search with the jumps precomputed, for a map that stays put.

Rabin (2015), "JPS+: An Extreme A* Speed Optimization for Static Uniform Cost Grids", Game AI
Pro 2, ch. 14 (the variant without corner cutting, as Harabor & Grastien 2014 also precompute
it). The search is `services.planner.jps`'s, move for move: the same pruning
(`jps.successor_directions`), the same jump points, the same costs; only a jump is a table
look-up instead of a walk over the cells.

The table
---------
For each free cell x and each of the 8 directions d, ``J[x, d]``:

* ``k > 0``: the jump in d from x (ignoring the goal) stops at the jump point x + k d;
* ``k <= 0``: it meets a dead end after -k legal steps (no jump point).

Built backwards along each direction in one sweep of the flat grid (a cell's entry depends
only on the next cell's), cardinal directions first: with y = x + d,

    cardinal:  J = 0 if y blocked; 1 if y has a forced neighbour (the straight rule);
               else J[y] + 1 if J[y] > 0 else J[y] - 1
    diagonal:  J = 0 if the move x -> y is illegal (y or a side cell blocked); 1 if either
               cardinal component of d has J[y, .] > 0; else as above

Goal checks at query time (the goal is not in the table): a cardinal jump meets the goal if it
lies on the line within |J| steps; a diagonal jump whose quadrant holds the goal stops, if
m = min(|goal_row - row|, |goal_col - col|) <= |J|, at the *target jump point* x + m d, the
first cell on the diagonal that shares the goal's row or column (from there the cardinal jump
toward the goal is a natural successor). That cell is pushed even when a wall lies between it
and the goal, which only adds a node; every jump point of `jps` is still generated, so the
cost is the same optimum.

Dead ends first
---------------
Before the table, the grid's dead ends are pruned (`services.planner.deadends`: exact; a perfect
maze prunes away entirely), and the table describes the pruned grid. A query whose start or goal
lies in a pruned dead end opens the dead-end chains of both ends; the table does not describe
that grid, so such a query runs online JPS (`jps.jps_query`) on it, and the chains are closed
again when the query ends (`JpsPlus.finish`).

Memory: 8 int16 per cell (16 bytes; int32 beyond 32 766 cells a side) plus the pruned grid and
the chains (5 bytes), built once per map (kept in the SearchSpace's cache: at map intake when
jps_plus is the default planner, else on its first query); a new map is a new SearchSpace.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from services.planner import deadends

from services.planner.jps import (MAX_CELLS, NODE_BITS, jps_query, jps_start, relax,
                                  successor_directions, trace_cells)
from services.planner.registry import SearchSpace, register
from services.planner.search import (EXHAUSTED, FOUND, RUNNING, S_EXPANDED, S_GEN, S_GOAL,
                                     S_HEURISTIC, S_SIZE, S_TOUCHED, _pop)

# Direction index of (dr, dc): (dr + 1) * 3 + (dc + 1), the centre (4) left out.
DIRECTIONS = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc)


@njit(cache=True, nogil=True, inline="always")
def _dir_index(dr, dc):
    i = (dr + 1) * 3 + (dc + 1)
    return i - 1 if i > 4 else i


@njit(cache=True, nogil=True)
def _fill_direction(blocked, w2, dr, dc, table):
    n = blocked.shape[0]
    d = dr * w2 + dc
    k = _dir_index(dr, dc)
    diagonal = dr != 0 and dc != 0
    kr = _dir_index(dr, 0)
    kc = _dir_index(0, dc)
    side = w2 if dr == 0 else 1  # perpendicular to a cardinal d
    lo = w2 + 1
    hi = n - w2 - 1
    if d > 0:
        start, stop, step = hi - 1, lo - 1, -1
    else:
        start, stop, step = lo, hi, 1
    for x in range(start, stop, step):
        if blocked[x] != 0:
            table[k, x] = 0
            continue
        y = x + d
        if diagonal:
            if blocked[y] != 0 or blocked[x + dr * w2] != 0 or blocked[x + dc] != 0:
                table[k, x] = 0
                continue
            if table[kr, y] > 0 or table[kc, y] > 0:
                table[k, x] = 1
                continue
        else:
            if blocked[y] != 0:
                table[k, x] = 0
                continue
            if ((blocked[y + side] == 0 and blocked[x + side] != 0)
                    or (blocked[y - side] == 0 and blocked[x - side] != 0)):
                table[k, x] = 1
                continue
        nxt = table[k, y]
        table[k, x] = nxt + 1 if nxt > 0 else nxt - 1


@njit(cache=True, nogil=True)
def _fill(blocked, w2, table):
    for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        _fill_direction(blocked, w2, dr, dc, table)
    for dr, dc in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        _fill_direction(blocked, w2, dr, dc, table)


def build_table(blocked: np.ndarray, w2: int) -> np.ndarray:
    """The jump table [cells, 8] of a padded flat grid (see the module docstring): built one
    row per direction (each sweep over contiguous memory), then transposed, so that the
    entries an expansion reads share one cache line (15-20 % faster queries on the 512 x 512
    maps than reading 8 rows)."""
    dtype = np.int16 if w2 < 32767 and blocked.shape[0] // w2 < 32767 else np.int32
    by_direction = np.zeros((8, blocked.shape[0]), dtype)
    _fill(blocked, w2, by_direction)
    return np.ascontiguousarray(by_direction.T)  # an expansion reads a cell's 8 entries together


@njit(cache=True, nogil=True, inline="always")
def _jump(table, x, xr, xc, dr, dc, goal_r, goal_c):
    """Steps from x (row xr, col xc) in (dr, dc) to its jump point with the goal checks, or 0."""
    k = table[x, _dir_index(dr, dc)]
    reach = k if k > 0 else -k
    if dr == 0:
        ac = (goal_c - xc) * dc
        if goal_r == xr and 0 < ac <= reach:
            return ac
    elif dc == 0:
        ar = (goal_r - xr) * dr
        if goal_c == xc and 0 < ar <= reach:
            return ar
    else:
        ar = (goal_r - xr) * dr
        ac = (goal_c - xc) * dc
        if ar > 0 and ac > 0:
            m = min(ar, ac)
            if m <= reach:
                return m
    return k if k > 0 else 0


@njit(cache=True, nogil=True)
def jps_plus_run(blocked, table, w2, g, parent, seen, hpos, heap_k, heap_n, state, budget):
    """`jps.jps_run` with table look-ups for the jumps."""
    gen = state[S_GEN]
    size = state[S_SIZE]
    goal = state[S_GOAL]
    kind = state[S_HEURISTIC]
    goal_r = goal // w2
    goal_c = goal - goal_r * w2
    expanded = state[S_EXPANDED]
    touched = state[S_TOUCHED]
    stop_at = expanded + budget
    status = RUNNING
    dirs = np.empty((8, 2), np.int64)
    while True:
        if size == 0:
            status = EXHAUSTED
            break
        if expanded >= stop_at:
            break
        x = heap_n[0]
        size = _pop(size, heap_k, heap_n, hpos)
        hpos[x] = -1
        expanded += 1
        if x == goal:
            status = FOUND
            break
        gx = g[x]
        px = parent[x]
        m = successor_directions(blocked, x, 4 if px < 0 else px >> NODE_BITS, w2, dirs)
        xr = x // w2
        xc = x - xr * w2
        for i in range(m):
            dr = dirs[i, 0]
            dc = dirs[i, 1]
            k = _jump(table, x, xr, xc, dr, dc, goal_r, goal_c)
            if k > 0:
                size, touched = relax(x, xr, xc, k, dr, dc, gx, goal_r, goal_c, w2, kind, g,
                                      parent, seen, hpos, heap_k, heap_n, size, gen, touched)
    state[S_SIZE] = size
    state[S_EXPANDED] = expanded
    state[S_TOUCHED] = touched
    return status


@njit(cache=True, nogil=True)
def jps_plus_query(blocked, table, w2, start, goal, heuristic, g, ints, heap_k, state,
                   budget, resume):
    """`jps.jps_query` on a jump table from `build_table` (same results)."""
    parent = ints[0]
    seen = ints[1]
    hpos = ints[2]
    heap_n = ints[3]
    if not resume:
        jps_start(start, goal, heuristic, True, w2, g, parent, seen, hpos, heap_k, heap_n,
                  state)
    status = jps_plus_run(blocked, table, w2, g, parent, seen, hpos, heap_k, heap_n, state,
                          budget)
    if status != FOUND:
        return status, np.empty((0, 2), np.int64)
    return status, trace_cells(parent, goal, w2)


class StaticTables:
    """What jps_plus precomputes for one C-space: the pruned grid and its jump table."""

    def __init__(self, blocked: np.ndarray, w2: int) -> None:
        self.pruned, self.peeled, self.up = deadends.pruned_grid(blocked, w2)
        self.table = build_table(self.pruned, w2)
        self.pruned_cells = int(self.peeled.sum())
        self._opened = np.empty(0, np.int32)
        self.opened_count = 0

    def open(self, s: int, g: int) -> None:
        """Open the dead-end chains of s and g (closing any left open)."""
        if self.opened_count:
            self.close()
        if not (self.peeled[s] or self.peeled[g]):
            return
        if self._opened.size == 0:
            self._opened = np.empty(self.pruned.size, np.int32)
        self.opened_count = deadends.open_chains(self.pruned, self.peeled, self.up, s, g,
                                                 self._opened)

    def close(self) -> None:
        if self.opened_count:
            deadends.close_chains(self.pruned, self._opened, self.opened_count)
            self.opened_count = 0


class JpsPlus:
    """The registered `registry.Planner`: the tables live in the map's ``space.cache`` (a new
    map is a new SearchSpace, so they are rebuilt with it); `finish` closes the chains a query
    opened."""

    NAME = "jps_plus"

    def tables(self, space: SearchSpace) -> StaticTables:
        t = space.cache.get(self.NAME)
        if t is None:
            t = space.cache[self.NAME] = StaticTables(space.blocked, space.w2)
        return t

    def prepare(self, space: SearchSpace) -> None:
        """Build the tables now (the planner calls this at map intake when jps_plus is the
        default), not on the first query."""
        self.tables(space)

    def search(self, space: SearchSpace, start: int, goal: int, heuristic: int, budget: int,
               resume: bool) -> tuple[int, np.ndarray]:
        t = self.tables(space)
        if not resume:
            t.open(start, goal)
        ws = space.workspace
        if t.opened_count == 0:  # neither end in a dead end: the table holds
            return jps_plus_query(t.pruned, t.table, space.w2, start, goal, heuristic, ws["g"],
                                  ws["ints"], ws["heap_k"], ws["state"], budget, resume)
        return jps_query(t.pruned, space.penalty, False, space.w2, start, goal, heuristic, True,
                         ws["g"], ws["ints"], ws["heap_k"], ws["state"], budget, resume)

    def finish(self, space: SearchSpace) -> None:
        t = space.cache.get(self.NAME)
        if t is not None:
            t.close()


register(JpsPlus.NAME, uniform_costs_only=True, conn8_only=True, max_cells=MAX_CELLS,
         description="JPS+ on the grid with its dead ends pruned: precomputed once per map, "
                     "then jumps by table look-up (uniform costs, 8-connected)")(JpsPlus())
