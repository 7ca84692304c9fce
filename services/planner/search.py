"""Grid search kernels: one A* for A* and Dijkstra (the grid transforms are in common.gridops).

Everything here is compiled with numba (``cache=True``, so a process pays the compile once per
machine, and the node warms it up at start). The functions take flat numpy arrays and plain
numbers only, so they read and test like ordinary Python (``NUMBA_DISABLE_JIT=1`` runs them as
such).

The graph (Moving AI's octile rule, Sturtevant 2012, "Benchmarks for Grid-Based Pathfinding")
---------------------------------------------------------------------------------------------
Nodes are the free cells of a grid *padded with one blocked cell on every side*, indexed
``n = r * W2 + c`` in the padded grid of width ``W2 = W + 2``; the border spares every bounds
check in the inner loop. From a cell, the 4 cardinal neighbours cost 1 (cell) and, when
8-connected, the 4 diagonal ones cost sqrt(2); a diagonal move is allowed only when both cells
beside it (the two cardinal cells it passes between) are free: no corner cutting.

An optional per-cell penalty p(v) >= 0 multiplies the step length of any move *into* v:

    c(u, v) = d(u, v) * (1 + p(v)),   d = 1 or sqrt(2)

so every edge costs at least its length and the distance heuristics below stay admissible and
consistent; with p = 0 the search is the pure shortest path.

A* (Hart, Nilsson & Raphael 1968)
---------------------------------
The open list is a 4-ary min-heap on flat arrays with an index (``hpos``) per node, so a
cheaper way to an open node lowers its key in place (decrease-key) instead of pushing a copy:
the heap never holds more than one entry per node, and a query allocates nothing. Each node is
expanded (moved to the closed set) once; with a consistent heuristic this is exactly A*, optimal.
Dijkstra is the same search with h = 0; on uniform costs, 8-connected (the paper's case), it
runs as `dijkstra_run`: the same keys, each node's exact g and the move that reached it in one
word, and a lazy heap instead of decrease-key (two arrays touched per node instead of four;
0.5-0.65x the time of the generic loop on the 512 x 512 Moving AI maps).

Heuristics, with dx, dy the column and row distance to the goal, in cells:

    manhattan  h = dx + dy
    diagonal   h = max(dx, dy) + (sqrt(2) - 1) * min(dx, dy)     (octile distance)
    euclidean  h = sqrt(dx^2 + dy^2)

On an 8-connected grid, octile is the exact cost on an empty grid (admissible, consistent, the
tightest); Euclidean is admissible and consistent but weaker; Manhattan overestimates a diagonal
step (2 for a move costing sqrt(2)), so it is not admissible and A* may return a longer path. It
is however sqrt(2)-consistent (h(u) <= sqrt(2) c(u, v) + h(v)), so A* without re-expansion still
returns a path at most sqrt(2) times the optimum (Likhachev, Gordon & Thrun 2003, ARA*, thm. 1),
usually much closer, after expanding fewer nodes. On a 4-connected grid all three are admissible
and consistent, Manhattan being the exact one there.

Tie-breaking
------------
Open nodes are ordered by f = g + h, rounded to a quantum of 2^-20 cells, and on equal f by
smaller h, i.e. larger g (the node nearer the goal) first; both live in one int64 key (f in the
high 44 bits, h rounded to 1/8 cell in the low 19), so the heap compares one integer. Rounding
makes "equal f" mean equal up to float noise: g sums of 1 and sqrt(2) that are equal in exact
arithmetic differ in their last bits, and without the rounding the plateau of equal f that
octile A* meets in open space would be ordered by that noise instead of by depth. Larger g first
then runs straight down the plateau to the goal. The rounding costs no optimality on unit /
sqrt(2) grids: two path costs a + b sqrt(2) that differ differ by at least about 1 / (3 |b|)
(sqrt(2) is badly approximable), far above 2^-20 for any path shorter than ~300 000 diagonal
steps, so the returned cost is exactly the optimum; with penalties the bound is
g(goal) <= C* + 2^-20. Equal keys keep heap order (deterministic for a given query). Dijkstra
(h = 0) orders by g alone.

Because A* with a consistent h expands only nodes with f <= C* (and Dijkstra every node with
g < C*, plus some with g = C*), and f = g + h >= g with h = 0 only at the goal, A* never expands
more nodes than Dijkstra on the same query; the tests check this on every Moving AI query.

The kernel is resumable: ``astar_run`` expands at most ``budget`` nodes and returns, leaving its
state in the workspace arrays, so the caller can check a time limit or a cancel request between
slices without any clock in compiled code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT2 = math.sqrt(2.0)
F_SCALE = float(1 << 20)
"""f is rounded to multiples of 1/F_SCALE cells before ordering (see Tie-breaking)."""
H_BITS = 19
H_SCALE = 8.0
H_MASK = (1 << H_BITS) - 1
"""The tie-break h is rounded to 1/8 cell and capped at 2^19 - 1 (65 535 cells)."""
F_MAX_CELLS = float(1 << (63 - H_BITS)) / F_SCALE
"""Largest path cost (cells) the int64 key holds: 2^24 = 16.7 million cells."""

H_ZERO, H_MANHATTAN, H_DIAGONAL, H_EUCLIDEAN = 0, 1, 2, 3
HEURISTIC_CODES = {"none": H_ZERO, "manhattan": H_MANHATTAN, "diagonal": H_DIAGONAL,
                   "euclidean": H_EUCLIDEAN}


RUNNING, FOUND, EXHAUSTED = 0, 1, 2
"""`astar_run` results: budget spent (call again), goal reached, open list empty (no path)."""

# Indices into the int64 `state` array of a search in progress.
S_GEN, S_SIZE, S_EXPANDED, S_GOAL, S_HEURISTIC, S_CONN8, S_TOUCHED = range(7)
STATE_LEN = 8
"""S_TOUCHED: nodes generated, kept by `services.planner.jps` (A* leaves it alone)."""


def make_workspace(n_cells: int) -> dict[str, np.ndarray]:
    """The per-node arrays of a search, allocated once per grid and reused by every query.

    ``ints`` holds four int32 rows: parent, seen, hpos, heap_n. ``seen[n] == generation``
    marks the nodes touched by the current query, so starting a new query costs O(1) instead of
    clearing O(cells) memory. (Few, packed arguments also keep numba's call overhead small:
    it is paid per argument, and dominates short queries.)
    """
    ints = np.zeros((4, n_cells), np.int32)
    ints[0] = -1
    return {
        "g": np.zeros(n_cells, np.float64),
        "ints": ints,
        "heap_k": np.zeros(n_cells, np.int64),
        "state": np.zeros(STATE_LEN, np.int64),
    }


@njit(cache=True, nogil=True, inline="always")
def _heuristic(n: int, goal_r: int, goal_c: int, w2: int, kind: int) -> float:
    if kind == H_ZERO:
        return 0.0
    r = n // w2
    dy = abs(r - goal_r)
    dx = abs(n - r * w2 - goal_c)
    if kind == H_DIAGONAL:
        return dx + dy + (SQRT2 - 2.0) * min(dx, dy)
    if kind == H_MANHATTAN:
        return float(dx + dy)
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, nogil=True, inline="always")
def _key(g: float, h: float) -> np.int64:
    """The open-list order as one int64: rounded f in the high bits, rounded h in the low ones
    (on equal f, smaller h = larger g first)."""
    fq = np.int64(math.floor((g + h) * F_SCALE + 0.5))
    hq = np.int64(min(math.floor(h * H_SCALE + 0.5), H_MASK))
    return (fq << H_BITS) | hq


@njit(cache=True, nogil=True)
def _sift_up(i, key, n, heap_k, heap_n, hpos):
    """Move the hole at heap position i up until (key, n) fits there, then place it."""
    while i > 0:
        p = (i - 1) >> 2
        kp = heap_k[p]
        if kp <= key:
            break
        heap_k[i] = kp
        heap_n[i] = heap_n[p]
        hpos[heap_n[i]] = i
        i = p
    heap_k[i] = key
    heap_n[i] = n
    hpos[n] = i


@njit(cache=True, nogil=True)
def _pop(size, heap_k, heap_n, hpos):
    """Remove the top of the 4-ary heap; the last entry sinks from the root. New size."""
    size -= 1
    if size == 0:
        return 0
    key = heap_k[size]
    n = heap_n[size]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        best = c
        kb = heap_k[c]
        last = min(c + 4, size)
        for j in range(c + 1, last):
            kj = heap_k[j]
            if kj < kb:
                kb = kj
                best = j
        if kb >= key:
            break
        heap_k[i] = kb
        heap_n[i] = heap_n[best]
        hpos[heap_n[i]] = i
        i = best
    heap_k[i] = key
    heap_n[i] = n
    hpos[n] = i
    return size


@njit(cache=True, nogil=True, inline="always")
def _next_generation(state, seen):
    """The next query's stamp, stored in state; once the int32 stamps wrap, every old stamp
    is forgotten (seen cleared) and counting starts again at 1."""
    gen = state[S_GEN] + 1
    if gen >= 2147483647:
        seen[:] = 0
        gen = 1
    state[S_GEN] = gen
    return gen


@njit(cache=True, nogil=True)
def astar_start(start, goal, heuristic, conn8, w2, g, parent, seen, hpos, heap_k, heap_n, state):
    """Begin a query from node `start` to node `goal` (padded indices): open = {start}."""
    gen = _next_generation(state, seen)
    state[S_GOAL] = goal
    state[S_HEURISTIC] = heuristic
    state[S_CONN8] = conn8
    state[S_EXPANDED] = 0
    gr = goal // w2
    h = _heuristic(start, gr, goal - gr * w2, w2, heuristic)
    seen[start] = gen
    g[start] = 0.0
    parent[start] = -1
    heap_k[0] = _key(0.0, h)
    heap_n[0] = start
    hpos[start] = 0
    state[S_SIZE] = 1


@njit(cache=True, nogil=True)
def astar_run(blocked, penalty, use_penalty, w2, g, parent, seen, hpos, heap_k, heap_n, state,
              budget):
    """Expand up to `budget` nodes of the query begun by `astar_start`.

    `blocked` is the padded uint8 grid (nonzero: not traversable), `penalty` the per-cell
    penalty p(v) (read only when `use_penalty`). Returns RUNNING, FOUND or EXHAUSTED; the number
    of expanded nodes (the closed set, goal included) accumulates in ``state[S_EXPANDED]``.
    """
    gen = state[S_GEN]
    size = state[S_SIZE]
    goal = state[S_GOAL]
    kind = state[S_HEURISTIC]
    conn8 = state[S_CONN8] != 0
    goal_r = goal // w2
    goal_c = goal - goal_r * w2
    expanded = state[S_EXPANDED]
    stop_at = expanded + budget
    status = RUNNING
    while True:
        if size == 0:
            status = EXHAUSTED
            break
        if expanded >= stop_at:
            break
        u = heap_n[0]
        size = _pop(size, heap_k, heap_n, hpos)
        hpos[u] = -1  # closed
        expanded += 1
        if u == goal:
            status = FOUND
            break
        gu = g[u]
        n_free = blocked[u - w2] == 0
        s_free = blocked[u + w2] == 0
        e_free = blocked[u + 1] == 0
        w_free = blocked[u - 1] == 0
        for k in range(8):
            if k == 0:
                if not n_free:
                    continue
                v, d = u - w2, 1.0
            elif k == 1:
                if not s_free:
                    continue
                v, d = u + w2, 1.0
            elif k == 2:
                if not e_free:
                    continue
                v, d = u + 1, 1.0
            elif k == 3:
                if not w_free:
                    continue
                v, d = u - 1, 1.0
            else:
                if not conn8:
                    break
                # A diagonal needs both cells beside it free (no corner cutting).
                if k == 4:
                    if not (n_free and e_free):
                        continue
                    v = u - w2 + 1
                elif k == 5:
                    if not (n_free and w_free):
                        continue
                    v = u - w2 - 1
                elif k == 6:
                    if not (s_free and e_free):
                        continue
                    v = u + w2 + 1
                else:
                    if not (s_free and w_free):
                        continue
                    v = u + w2 - 1
                if blocked[v] != 0:
                    continue
                d = SQRT2
            fresh = seen[v] != gen
            if not fresh and hpos[v] < 0:
                continue  # closed
            if use_penalty:
                ng = gu + d * (1.0 + penalty[v])
            else:
                ng = gu + d
            if fresh:
                seen[v] = gen
                pos = size
                size += 1
            elif ng < g[v]:
                pos = hpos[v]
            else:
                continue
            g[v] = ng
            parent[v] = u
            _sift_up(pos, _key(ng, _heuristic(v, goal_r, goal_c, w2, kind)), v, heap_k, heap_n,
                     hpos)
    state[S_SIZE] = size
    state[S_EXPANDED] = expanded
    return status


# ------------------------------------------------------------------------------------------
# Dijkstra on uniform costs: the same search, fewer memory lines per node
# ------------------------------------------------------------------------------------------

A_BITS = 30
"""A uniform-cost g is a + b sqrt 2 (a cardinal, b diagonal steps), kept exactly as the int64
word a | b << A_BITS | move << DIR_SHIFT in the storage of ``g`` (see `dijkstra_run`)."""
A_MASK = (1 << A_BITS) - 1
G_MASK = (1 << (2 * A_BITS)) - 1
DIR_SHIFT = 2 * A_BITS
DIJKSTRA_MAX_CELLS = 1 << A_BITS
"""Grids up to this many cells take `dijkstra_run` (no path has more steps than cells)."""


@njit(cache=True, nogil=True, inline="always")
def _exact(word):
    return float(word & A_MASK) + SQRT2 * float((word & G_MASK) >> A_BITS)


@njit(cache=True, nogil=True, inline="always")
def _lazy_push(size, key, n, heap_k, heap_n):
    """Insert (key, n) into the binary min-heap heap_k/heap_n[:size] (no position index)."""
    i = size
    while i > 0:
        p = (i - 1) >> 1
        kp = heap_k[p]
        if kp <= key:
            break
        heap_k[i] = kp
        heap_n[i] = heap_n[p]
        i = p
    heap_k[i] = key
    heap_n[i] = n
    return size + 1


@njit(cache=True, nogil=True, inline="always")
def _lazy_pop(size, heap_k, heap_n):
    """Remove the top of the binary heap; new size."""
    size -= 1
    if size == 0:
        return 0
    key = heap_k[size]
    n = heap_n[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        kc = heap_k[c]
        if c + 1 < size and heap_k[c + 1] < kc:
            c += 1
            kc = heap_k[c]
        if kc >= key:
            break
        heap_k[i] = kc
        heap_n[i] = heap_n[c]
        i = c
    heap_k[i] = key
    heap_n[i] = n
    return size


@njit(cache=True, nogil=True)
def _lazy_compact(size, heap_k, heap_n, gw, seen, gen):
    """Keep only the entries of open nodes that hold their node's current key (one per open
    node, so fewer than the cells), then re-heapify; the new size."""
    m = 0
    for i in range(size):
        n = heap_n[i]
        if seen[n] != gen or heap_k[i] != _key(_exact(gw[n]), 0.0):
            continue
        heap_k[m] = heap_k[i]
        heap_n[m] = n
        m += 1
    size = 0
    for i in range(m):
        size = _lazy_push(size, heap_k[i], heap_n[i], heap_k, heap_n)
    return size


@njit(cache=True, nogil=True)
def dijkstra_run(blocked, w2, gw, seen, heap_k, heap_n, state, budget):
    """`astar_run` with h = 0 on uniform costs, 8-connected: the same nodes in the same order
    of keys, touching fewer memory lines per node.

    Per node, `astar_run` reads or writes four arrays (seen, hpos, g, parent) and its
    decrease-key heap writes the position of every entry it moves. Here a node's g is the
    exact word a | b << 30 (a cardinal and b diagonal steps: g = a + b sqrt 2) with the move
    that reached it in the top bits, stored in the 8 bytes of ``g[v]`` (``gw`` is ``g`` seen
    as int64), and ``seen[v]`` is the generation while v is open and minus it once closed:
    two arrays, and the parent is v minus the move. The open list is a binary heap without
    positions: a cheaper way to an open node pushes another entry and the older one is
    skipped when it comes out (the node is closed by then: its first entry had the least
    key, as with decrease-key). Equal keys may leave in another order than in `astar_run`,
    so a tie between equally short paths may be broken the other way; the cost is the same
    optimum (exact a and b: two costs that differ differ by more than the key's rounding).
    """
    gen = state[S_GEN]
    closed = -gen
    size = state[S_SIZE]
    goal = state[S_GOAL]
    expanded = state[S_EXPANDED]
    stop_at = expanded + budget
    b_one = np.int64(1) << A_BITS
    status = RUNNING
    while True:
        if size == 0:
            status = EXHAUSTED
            break
        if expanded >= stop_at:
            break
        u = heap_n[0]
        size = _lazy_pop(size, heap_k, heap_n)
        if seen[u] == closed:
            continue  # a later entry of a node closed already
        seen[u] = closed
        expanded += 1
        if u == goal:
            status = FOUND
            break
        wu = gw[u] & G_MASK
        n_free = blocked[u - w2] == 0
        s_free = blocked[u + w2] == 0
        e_free = blocked[u + 1] == 0
        w_free = blocked[u - 1] == 0
        for k in range(8):
            if k == 0:
                if not n_free:
                    continue
                v = u - w2
            elif k == 1:
                if not s_free:
                    continue
                v = u + w2
            elif k == 2:
                if not e_free:
                    continue
                v = u + 1
            elif k == 3:
                if not w_free:
                    continue
                v = u - 1
            else:
                if k == 4:
                    if not (n_free and e_free):
                        continue
                    v = u - w2 + 1
                elif k == 5:
                    if not (n_free and w_free):
                        continue
                    v = u - w2 - 1
                elif k == 6:
                    if not (s_free and e_free):
                        continue
                    v = u + w2 + 1
                else:
                    if not (s_free and w_free):
                        continue
                    v = u + w2 - 1
                if blocked[v] != 0:
                    continue
            sv = seen[v]
            if sv == closed:
                continue
            nw = wu + (1 if k < 4 else b_one)
            c = _exact(nw)
            if sv == gen and c >= _exact(gw[v]):
                continue
            seen[v] = gen
            gw[v] = nw | (np.int64(k) << DIR_SHIFT)
            if size == heap_k.shape[0]:
                size = _lazy_compact(size, heap_k, heap_n, gw, seen, gen)
                if size == heap_k.shape[0]:
                    raise RuntimeError("dijkstra: open list full")
            size = _lazy_push(size, _key(c, 0.0), v, heap_k, heap_n)
    state[S_SIZE] = size
    state[S_EXPANDED] = expanded
    return status


@njit(cache=True, nogil=True)
def dijkstra_cells(gw, start, goal, w2):
    """The cell path [m, 2] (unpadded row, col) from start to goal by the moves in ``gw``."""
    offsets = np.array([-w2, w2, 1, -1, -w2 + 1, -w2 - 1, w2 + 1, w2 - 1], np.int64)
    count = 1
    n = goal
    while n != start:
        n -= offsets[gw[n] >> DIR_SHIFT]
        count += 1
    cells = np.empty((count, 2), np.int64)
    n = goal
    for i in range(count - 1, -1, -1):
        r = n // w2
        cells[i, 0] = r - 1
        cells[i, 1] = n - r * w2 - 1
        if i:
            n -= offsets[gw[n] >> DIR_SHIFT]
    return cells


@njit(cache=True, nogil=True)
def dijkstra_query(blocked, w2, start, goal, g, ints, heap_k, state, budget, resume):
    """`astar_query` for h = 0, uniform costs, 8-connected (`dijkstra_run`); on FOUND
    ``g[goal]`` is the cost as a float again."""
    seen = ints[1]
    heap_n = ints[3]
    gw = g.view(np.int64)
    if not resume:
        gen = _next_generation(state, seen)
        state[S_GOAL] = goal
        state[S_HEURISTIC] = H_ZERO
        state[S_CONN8] = 1
        state[S_EXPANDED] = 0
        seen[start] = gen
        gw[start] = 0
        heap_k[0] = _key(0.0, 0.0)
        heap_n[0] = start
        state[S_SIZE] = 1
    status = dijkstra_run(blocked, w2, gw, seen, heap_k, heap_n, state, budget)
    if status != FOUND:
        return status, np.empty((0, 2), np.int64)
    cells = dijkstra_cells(gw, start, goal, w2)
    g[goal] = _exact(gw[goal])
    return status, cells


@njit(cache=True, nogil=True)
def astar_query(blocked, penalty, use_penalty, w2, start, goal, heuristic, conn8, g, ints,
                heap_k, state, budget, resume):
    """One call per slice: begin the query (unless `resume`), expand up to `budget` nodes, and
    when the goal is reached return its path as [m, 2] (row, col) of the unpadded grid.

    Returns (status, cells); cells is empty unless status is FOUND. `ints` rows: parent, seen,
    hpos, heap_n (see `make_workspace`).
    """
    if (heuristic == H_ZERO and conn8 and not use_penalty
            and blocked.shape[0] <= DIJKSTRA_MAX_CELLS):
        return dijkstra_query(blocked, w2, start, goal, g, ints, heap_k, state, budget, resume)
    parent = ints[0]
    seen = ints[1]
    hpos = ints[2]
    heap_n = ints[3]
    if not resume:
        astar_start(start, goal, heuristic, conn8, w2, g, parent, seen, hpos, heap_k, heap_n,
                    state)
    status = astar_run(blocked, penalty, use_penalty, w2, g, parent, seen, hpos, heap_k,
                       heap_n, state, budget)
    if status != FOUND:
        return status, np.empty((0, 2), np.int64)
    nodes = trace_path(parent, goal)
    cells = np.empty((nodes.shape[0], 2), np.int64)
    for i in range(nodes.shape[0]):
        r = nodes[i] // w2
        cells[i, 0] = r - 1
        cells[i, 1] = nodes[i] - r * w2 - 1
    return status, cells


@njit(cache=True, nogil=True)
def trace_path(parent, goal):
    """Padded node indices from the start to `goal`, following parents."""
    count = 0
    n = goal
    while n >= 0:
        count += 1
        n = parent[n]
    out = np.empty(count, np.int64)
    n = goal
    for i in range(count - 1, -1, -1):
        out[i] = n
        n = parent[n]
    return out


@njit(cache=True, nogil=True)
def segment_worst(blocked, penalty, use_penalty, w2, x0, y0, x1, y1):
    """Walk the cells under the segment between two points (padded cell units: cell (r, c)
    spans x in [c, c+1), y in [r, r+1)): -1 if it touches a blocked cell, else the largest
    penalty among them (0 without penalties).

    Every cell the segment passes through is visited (Amanatides & Woo 1987); where it crosses
    a cell corner exactly, both cells beside the corner count too, the same rule as the
    search's no corner cutting.
    """
    c = int(math.floor(x0))
    r = int(math.floor(y0))
    c1 = int(math.floor(x1))
    r1 = int(math.floor(y1))
    cell = r * w2 + c
    if blocked[cell] != 0:
        return -1.0
    worst = penalty[cell] if use_penalty else 0.0
    dx = x1 - x0
    dy = y1 - y0
    step_c = 1 if dx > 0 else -1
    step_r = 1 if dy > 0 else -1
    inf = 1e300
    t_dx = abs(1.0 / dx) if dx != 0.0 else inf
    t_dy = abs(1.0 / dy) if dy != 0.0 else inf
    if dx > 0:
        t_mx = (c + 1 - x0) * t_dx
    elif dx < 0:
        t_mx = (x0 - c) * t_dx
    else:
        t_mx = inf
    if dy > 0:
        t_my = (r + 1 - y0) * t_dy
    elif dy < 0:
        t_my = (y0 - r) * t_dy
    else:
        t_my = inf
    n_steps = abs(c1 - c) + abs(r1 - r)
    i = 0
    while i < n_steps:
        if abs(t_mx - t_my) < 1e-12:
            # Through a corner: the two side cells, then the diagonal one.
            for side in (r * w2 + c + step_c, (r + step_r) * w2 + c):
                if blocked[side] != 0:
                    return -1.0
                if use_penalty:
                    worst = max(worst, penalty[side])
            c += step_c
            r += step_r
            t_mx += t_dx
            t_my += t_dy
            i += 2
        elif t_mx < t_my:
            c += step_c
            t_mx += t_dx
            i += 1
        else:
            r += step_r
            t_my += t_dy
            i += 1
        cell = r * w2 + c
        if blocked[cell] != 0:
            return -1.0
        if use_penalty:
            worst = max(worst, penalty[cell])
    return worst


@njit(cache=True, nogil=True)
def segment_free(blocked, w2, x0, y0, x1, y1):
    """Whether the segment touches only free cells (see `segment_worst`)."""
    return segment_worst(blocked, np.zeros(1), False, w2, x0, y0, x1, y1) >= 0.0


@njit(cache=True, nogil=True)
def shortcut(blocked, penalty, use_penalty, w2, xs, ys):
    """Greedy line-of-sight shortcutting of a polyline through cell points (padded units).

    From each kept vertex, jump to the farthest later vertex visible through free cells only;
    with penalties, a shortcut may also not touch a cell whose penalty exceeds the largest one
    on the stretch of path it replaces (it never runs closer to walls than the path did).
    Returns the indices of the kept vertices (first and last always kept).
    """
    n = xs.shape[0]
    keep = np.empty(n, np.int64)
    keep[0] = 0
    m = 1
    anchor = 0
    stretch_worst = 0.0  # largest penalty on the path from the anchor to vertex j + 1
    if use_penalty:
        stretch_worst = penalty[int(math.floor(ys[0])) * w2 + int(math.floor(xs[0]))]
    j = 1
    while j < n - 1:
        if use_penalty:
            stretch_worst = max(stretch_worst, penalty[int(math.floor(ys[j + 1])) * w2
                                                       + int(math.floor(xs[j + 1]))],
                                penalty[int(math.floor(ys[j])) * w2 + int(math.floor(xs[j]))])
        worst = segment_worst(blocked, penalty, use_penalty, w2, xs[anchor], ys[anchor],
                              xs[j + 1], ys[j + 1])
        if worst < 0.0 or worst > stretch_worst + 1e-12:
            keep[m] = j
            m += 1
            anchor = j
            if use_penalty:
                stretch_worst = max(
                    penalty[int(math.floor(ys[j])) * w2 + int(math.floor(xs[j]))],
                    penalty[int(math.floor(ys[j + 1])) * w2 + int(math.floor(xs[j + 1]))])
        j += 1
    if n > 1:
        keep[m] = n - 1
        m += 1
    return keep[:m]
