"""Jump Point Search: A* over jump points, exactly optimal on uniform-cost 8-connected grids.

Harabor & Grastien (2011), "Online Graph Pruning for Pathfinding on Grid Maps", AAAI; the
variant without corner cutting as in Harabor & Grastien (2014), "Improving Jump Point Search",
ICAPS (section "Preliminaries": diagonal moves need both side cells free). The graph is the one
of `services.planner.search`: the padded flat grid, 8 moves, cardinal cost 1, diagonal sqrt(2),
a diagonal allowed only when both cardinal cells beside it are free. Uniform costs only: a
clearance penalty (``cost_weight > 0``) breaks the symmetry JPS prunes, so the caller refuses or
falls back to A* (core.Planner does the latter and says so).

Pruning (canonical ordering)
----------------------------
A node x reached from its parent p by a move in direction d = (dr, dc) keeps only the
neighbours n whose shortest path from p must pass through x; every other neighbour has an
equally short path that avoids x (a symmetric path JPS never needs to look at).

* Diagonal d: the *natural* neighbours are (dr, 0), (0, dc) and (dr, dc). Without corner
  cutting the move p -> x needed both cells x - (dr, 0) and x - (0, dc) free, so the cells
  behind x are all reachable from p as cheaply without x: a diagonal move has *no forced
  neighbours* in this variant.
* Straight d (say east, (0, 1)): the natural neighbour is x + d. The side cell s = x + (-1, 0)
  is *forced* when it is free while the cell beside the parent, p + (-1, 0), is blocked: p
  cannot reach s diagonally (that would cut the blocked corner), so the best way to s, and to
  the diagonal x + (-1, 1) beyond it, runs through x. Forced x then keeps s and x + (-1, 1)
  (the latter only if its own move is legal). Likewise for the other side.

Jumping
-------
Instead of generating x's neighbours, A* *jumps* from x in each kept direction until a node
that must be expanded (a jump point) or a dead end:

* straight: step until the goal, a blocked cell (dead end: nothing), or a cell with a forced
  neighbour (returned);
* diagonal: step (while the move is legal) until the goal, or a cell y from which a straight
  jump in (dr, 0) or (0, dc) finds a jump point: y is returned (the straight jumps are not
  stored, they are found again when y is expanded).

Every jump runs along a straight or diagonal line, so the step cost parent -> jump point is
the octile distance between them, exact, and the octile heuristic stays consistent. JPS is
A* on the graph of jump points whose edges are these lines: it returns an optimal cost
(Harabor & Grastien 2011, theorem 1), expanding far fewer nodes. The path returned is the full
8-connected cell path: the cells on each line between consecutive jump points are filled in,
so the shortcut and the checks downstream see the same kind of path as A*'s.

The heap, the key (rounded f, then smaller h first) and the resumable slicing are A*'s own
(`services.planner.search`); the workspace is `search.make_workspace`'s. ``state[S_EXPANDED]``
counts jump points expanded, ``state[S_TOUCHED]`` jump points generated (pushed or improved).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.planner.registry import register
from services.planner.search import (EXHAUSTED, FOUND, H_DIAGONAL, H_MANHATTAN, H_ZERO,
                                     RUNNING, S_CONN8, S_EXPANDED, S_GEN, S_GOAL, S_HEURISTIC,
                                     S_SIZE, S_TOUCHED, SQRT2, _heuristic, _key, _next_generation,
                                     _pop, _sift_up)


NODE_BITS = 27
"""``parent[j]`` packs the parent node (low 27 bits) and the direction of the move into j
(``(dr + 1) * 3 + (dc + 1)``, above them), so expanding j needs no division to know where it
came from; grids up to 2^27 cells (`MAX_CELLS`)."""
NODE_MASK = (1 << NODE_BITS) - 1
MAX_CELLS = 1 << NODE_BITS


@njit(cache=True, nogil=True, inline="always")
def octile(dy, dx, kind):
    """`search._heuristic` from the row and column distances (no division)."""
    if kind == H_ZERO:
        return 0.0
    if kind == H_DIAGONAL:
        return dx + dy + (SQRT2 - 2.0) * min(dx, dy)
    if kind == H_MANHATTAN:
        return float(dx + dy)
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, nogil=True, inline="always")
def _jump_straight(blocked, x, d, side, goal):
    """From node x, step by d (a cardinal offset) until the goal or a node with a forced
    neighbour: the number of steps to it, or 0 at a blocked cell. `side` is the offset
    perpendicular to d; the side cells of the previous step are carried along."""
    a = blocked[x + side]
    b = blocked[x - side]
    y = x + d
    k = 1
    while blocked[y] == 0:
        if y == goal:
            return k
        na = blocked[y + side]
        nb = blocked[y - side]
        if (na == 0 and a != 0) or (nb == 0 and b != 0):
            return k
        a = na
        b = nb
        y += d
        k += 1
    return 0


@njit(cache=True, nogil=True)
def _jump_diagonal(blocked, x, dr, dc, w2, goal):
    """From node x, step diagonally by (dr, dc) while the move is legal (both side cells and
    the target free) until the goal or a node from which a straight jump finds a jump point:
    the number of steps, or 0."""
    vert = dr * w2
    d = vert + dc
    y = x
    k = 0
    while True:
        if blocked[y + vert] != 0 or blocked[y + dc] != 0 or blocked[y + d] != 0:
            return 0
        y += d
        k += 1
        if y == goal:
            return k
        if _jump_straight(blocked, y, dc, w2, goal) > 0:
            return k
        if _jump_straight(blocked, y, vert, 1, goal) > 0:
            return k


@njit(cache=True, nogil=True)
def successor_directions(blocked, x, code, w2, dirs):
    """The directions (dr, dc) to jump in from x entered by the move `code` ((dr + 1) * 3 +
    (dc + 1); 4: x is the start, all eight), written to `dirs`; returns how many. See
    "Pruning" above."""
    m = 0
    if code == 4:
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr != 0 or dc != 0:
                    dirs[m, 0] = dr
                    dirs[m, 1] = dc
                    m += 1
        return m
    dr = code // 3 - 1
    dc = code - (dr + 1) * 3 - 1
    if dr != 0 and dc != 0:  # diagonal: natural neighbours only
        dirs[0, 0], dirs[0, 1] = dr, 0
        dirs[1, 0], dirs[1, 1] = 0, dc
        dirs[2, 0], dirs[2, 1] = dr, dc
        return 3
    if dr == 0:  # horizontal
        dirs[0, 0], dirs[0, 1] = 0, dc
        m = 1
        for sr in (-1, 1):
            if blocked[x + sr * w2] == 0 and blocked[x - dc + sr * w2] != 0:
                dirs[m, 0], dirs[m, 1] = sr, 0
                dirs[m + 1, 0], dirs[m + 1, 1] = sr, dc
                m += 2
        return m
    dirs[0, 0], dirs[0, 1] = dr, 0  # vertical
    m = 1
    for sc in (-1, 1):
        if blocked[x + sc] == 0 and blocked[x - dr * w2 + sc] != 0:
            dirs[m, 0], dirs[m, 1] = 0, sc
            dirs[m + 1, 0], dirs[m + 1, 1] = dr, sc
            m += 2
    return m


@njit(cache=True, nogil=True)
def relax(x, xr, xc, k, dr, dc, gx, goal_r, goal_c, w2, kind, g, parent, seen, hpos, heap_k,
          heap_n, size, gen, touched):
    """Offer the jump point k steps from x (row xr, col xc) in (dr, dc) at cost gx + the
    line's length; returns the new heap size and touched count."""
    j = x + k * (dr * w2 + dc)
    fresh = seen[j] != gen
    if not fresh and hpos[j] < 0:
        return size, touched  # closed
    ng = gx + (SQRT2 * k if dr != 0 and dc != 0 else float(k))
    if fresh:
        seen[j] = gen
        pos = size
        size += 1
    elif ng < g[j]:
        pos = hpos[j]
    else:
        return size, touched
    touched += 1
    g[j] = ng
    parent[j] = x | (((dr + 1) * 3 + dc + 1) << NODE_BITS)
    h = octile(abs(xr + k * dr - goal_r), abs(xc + k * dc - goal_c), kind)
    _sift_up(pos, _key(ng, h), j, heap_k, heap_n, hpos)
    return size, touched


@njit(cache=True, nogil=True)
def jps_start(start, goal, heuristic, conn8, w2, g, parent, seen, hpos, heap_k, heap_n, state):
    """Begin a query: open = {start}; the same state layout as `search.astar_start`."""
    gen = _next_generation(state, seen)
    state[S_GOAL] = goal
    state[S_HEURISTIC] = heuristic
    state[S_CONN8] = conn8
    state[S_EXPANDED] = 0
    state[S_TOUCHED] = 1
    gr = goal // w2
    seen[start] = gen
    g[start] = 0.0
    parent[start] = -1
    heap_k[0] = _key(0.0, _heuristic(start, gr, goal - gr * w2, w2, heuristic))
    heap_n[0] = start
    hpos[start] = 0
    state[S_SIZE] = 1


@njit(cache=True, nogil=True)
def jps_run(blocked, w2, g, parent, seen, hpos, heap_k, heap_n, state, budget):
    """Expand up to `budget` jump points of the query begun by `jps_start`; RUNNING, FOUND or
    EXHAUSTED, as `search.astar_run`."""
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
    dirs = np.empty((8, 2), np.int64)  # the directions to jump in from the node expanded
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
            if dr != 0 and dc != 0:
                k = _jump_diagonal(blocked, x, dr, dc, w2, goal)
            elif dr == 0:
                k = _jump_straight(blocked, x, dc, w2, goal)
            else:
                k = _jump_straight(blocked, x, dr * w2, 1, goal)
            if k > 0:
                size, touched = relax(x, xr, xc, k, dr, dc, gx, goal_r, goal_c, w2, kind, g,
                                      parent, seen, hpos, heap_k, heap_n, size, gen, touched)
    state[S_SIZE] = size
    state[S_EXPANDED] = expanded
    state[S_TOUCHED] = touched
    return status


@njit(cache=True, nogil=True)
def trace_cells(parent, goal, w2):
    """The full 8-connected cell path [m, 2] (row, col of the unpadded grid) from the start to
    `goal`: the jump points, with the cells of each leg between them filled in. A leg is a
    straight or diagonal line, or (`jps_packed`'s pruned intermediate jump points) a diagonal
    line from the parent then a straight one: walking back from a node, it steps along the
    longer axis while the rest is not diagonal, then diagonally, which retraces all three."""
    count = 1
    n = goal
    while parent[n] >= 0:
        p = parent[n] & NODE_MASK
        nr, pr = n // w2, p // w2
        count += max(abs(nr - pr), abs((n - nr * w2) - (p - pr * w2)))
        n = p
    cells = np.empty((count, 2), np.int64)
    i = count - 1
    n = goal
    r, c = n // w2, n - (n // w2) * w2
    cells[i, 0], cells[i, 1] = r - 1, c - 1
    while parent[n] >= 0:
        p = parent[n] & NODE_MASK
        pr = p // w2
        pc = p - pr * w2
        while r != pr or c != pc:  # walk back from n to its parent along the leg
            ar = abs(pr - r)
            ac = abs(pc - c)
            if ar >= ac:  # int(): numpy's bools do not subtract (NUMBA_DISABLE_JIT=1)
                r += int(pr > r) - int(pr < r)
            if ac >= ar:
                c += int(pc > c) - int(pc < c)
            i -= 1
            cells[i, 0], cells[i, 1] = r - 1, c - 1
        n = p
    return cells


@njit(cache=True, nogil=True)
def jps_query(blocked, penalty, use_penalty, w2, start, goal, heuristic, conn8, g, ints,
              heap_k, state, budget, resume):
    """`search.astar_query`'s call for JPS: begin (unless `resume`), expand up to `budget` jump
    points, and when the goal is reached return (FOUND, [m, 2] cells). `penalty` and
    `use_penalty` are accepted for the common signature and must be unused (uniform costs:
    the caller refuses penalties), `conn8` must be true, and the grid below `MAX_CELLS`."""
    if blocked.shape[0] > MAX_CELLS:
        raise ValueError("jps: the grid has more than 2^27 cells; plan with astar")
    parent = ints[0]
    seen = ints[1]
    hpos = ints[2]
    heap_n = ints[3]
    if not resume:
        jps_start(start, goal, heuristic, conn8, w2, g, parent, seen, hpos, heap_k, heap_n,
                  state)
    status = jps_run(blocked, w2, g, parent, seen, hpos, heap_k, heap_n, state, budget)
    if status != FOUND:
        return status, np.empty((0, 2), np.int64)
    return status, trace_cells(parent, goal, w2)


register("jps", uniform_costs_only=True, conn8_only=True, max_cells=MAX_CELLS,
         description="Jump Point Search: A*'s optimal cost, far fewer expansions (uniform costs, "
                     "8-connected)")(jps_query)
