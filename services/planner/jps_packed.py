"""JPS+ with one 16-byte node per cell and a lazy open list: `jps_plus`'s search, fewer misses.

The graph, the pruning, the jump table and the jump points are `services.planner.jps_plus`'s
(the same `StaticTables`, shared through the map's cache under "jps_plus", so a map prepared
for one is prepared for both); the cost returned is the same optimum. What changes is where
the data lives and when it is read. On maps dense with jump points (random512, 8room) a query
is bound by cache misses, not by arithmetic: the benchmark times each query cold (the peer
runs in between and evicts the 2 MB L2), and the same queries repeated at once ran 1.6-2.5x
faster. So a query touches as few lines as it can, and waits on as few of them as it can:

* **One 16-byte node per cell** (int64 [cells, 2], four nodes a cache line):

  - ``node[x, 0]``: the 8 entries of jps_plus's jump table as int8 (`_byte`). An entry past
    127 steps is `LONG` and the jump is followed 127 cells on (`_entry`: the entry there is
    this one's minus 127, the table being built backwards along each direction), so the
    answer is the int16 table's exactly. The forced-neighbour test needs no grid and no mask:
    a cardinal entry is 0 exactly when that neighbour is blocked, and the diagonal cell the
    test asks about has both its side cells free there (the forced side, and the cell the
    node was entered from), so its entry is 0 exactly when the cell is blocked (`_free`);
  - ``node[x, 1]``: the parent of a closed node (the parent node with the move direction in
    its top bits, as `jps` packs it; `NONE` for the start), written when x closes.

* **Queued without being read.** An open-list entry is (key, g, payload): g as the exact
  counts of cardinal steps a (low 32 bits) and diagonal steps b (high 32), g = a + b sqrt 2
  (a path's cost a + b sqrt 2 determines a and b, sqrt 2 being irrational; compared as
  float64), and the payload the node with its parent. Generating a jump point j pushes an
  entry and prefetches j's line, without waiting for it: nothing about j is needed until its
  entry leaves the open list. There the first entry of a node closes it (with a consistent
  heuristic its least key, i.e. its least g: A* without decrease-key, duplicates allowed);
  later ones are skipped.
* **Closed nodes in a bitmap** (1 bit a cell, 32 KB for 512 x 512, so it stays in cache):
  an entry for a closed node is not pushed at all, a stale one is skipped without reading its
  node, and a query clears only the words of the nodes the previous one closed (their list).
* **A 4-ary heap** on one int64 [n, 3] array, grown by doubling: `nodes_run` returns FULL
  when the next expansion might not fit (at most 8 entries per diagonal step of 4 walks, plus
  4) and `JpsPacked.search` grows it and resumes the same query.
* **Diagonal jump points are not queued** (Harabor & Grastien 2014, "Improving Jump Point
  Search", ICAPS, section 5, "pruning intermediate nodes"). A diagonal jump point y, k
  diagonal steps from x, is one only because a straight jump from y along a component of the
  diagonal finds a jump point; without corner cutting a diagonal move has no forced
  neighbours, so expanding y would make exactly those two straight jumps and the diagonal
  jump onward. The expansion of x does them itself: it walks the diagonal from table entry to
  table entry and generates each z the straight jumps find with g(x) + k sqrt 2 + m (m the
  straight steps) and parent x. The edge x -> z is a real path (k diagonal steps, then m
  straight ones, all legal moves) of length the octile distance from x to z, so the octile
  heuristic stays consistent and A* returns the same optimum; `jps.trace_cells` retraces such
  an L-shaped leg (straight back from z while the rest is not diagonal, then diagonally).

The key is A*'s (`search._key`: f rounded to 2^-20 cells, then smaller h). ``state[S_EXPANDED]``
counts jump points expanded (closed), ``state[S_TOUCHED]`` entries pushed (jump points
generated or reached again more cheaply); once the goal is found, the workspace's ``g[goal]``
holds the cost and its ``parent`` row the path's parents (for `jps.trace_cells`), as the
registry's interface asks. A query with an end in a pruned dead end runs online JPS on the
opened chains, as `jps_plus` does; so does every query on a grid whose table needs int32 (a
side of 32 767 cells or more).

Memory: 16 bytes a cell for the nodes, 4 for the closed list and 1/8 for the bitmap, on top
of `jps_plus`'s tables (built from them once per map, at intake when this is the default
planner, else on the first query).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import config as numba_config
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from services.planner.jps import (MAX_CELLS, NODE_BITS, NODE_MASK, jps_query, octile,
                                  trace_cells)
from services.planner.jps_plus import JpsPlus
from services.planner.registry import SearchSpace, register
from services.planner.search import (EXHAUSTED, FOUND, RUNNING, S_EXPANDED, S_GOAL,
                                     S_HEURISTIC, S_SIZE, S_TOUCHED, SQRT2, _heuristic, _key)


if getattr(numba_config, "DISABLE_JIT", False):  # plain Python: a hint is no work
    def prefetch(arr, idx):
        """Hint the CPU to load the cache line of ``arr[idx, 0]`` (no effect on results)."""
else:
    @intrinsic
    def prefetch(typingctx, arr, idx):
        """Hint the CPU to load the cache line of ``arr[idx, 0]`` (no effect on results)."""
        sig = types.void(arr, idx)

        def codegen(context, builder, signature, args):
            aryty = signature.args[0]
            ary = context.make_array(aryty)(context, builder, args[0])
            zero = context.get_constant(types.intp, 0)
            ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1], zero],
                                           wraparound=False)
            i8p = ir.IntType(8).as_pointer()
            i32 = ir.IntType(32)
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                "llvm.prefetch.p0")
            builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3),
                              ir.Constant(i32, 1)])
            return context.get_dummy_value()

        return sig, codegen


NONE = (1 << 31) - 1
"""The parent field of the start (no parent)."""
LOW32 = (1 << 32) - 1
LONG = -128
"""An int8 table entry meaning: the jump runs on beyond 127 steps, read the entry 127 steps
further along (whose own entry is this one's minus 127, or LONG again)."""
REACH8 = 127


@njit(cache=True, nogil=True)
def build_nodes(table, node):
    """Fill `node` from jps_plus's jump table: word 0 the 8 entries as int8 (`LONG` past
    127 steps), word 1 no parent."""
    for x in range(table.shape[0]):
        word = np.int64(0)
        for i in range(8):
            v = np.int64(table[x, i])
            if v > REACH8 or v < -REACH8:
                v = LONG
            b = v & 0xFF
            if i == 7 and b >= 128:  # the top byte signed: the word stays in int64's range
                b -= 256  # (numba wraps past it; numpy without the JIT raises)
            word |= b << (8 * i)
        node[x, 0] = word
        node[x, 1] = NONE


@njit(cache=True, nogil=True, inline="always")
def _byte(word, i):
    v = (word >> (8 * i)) & 0xFF
    return v - 256 if v >= 128 else v


@njit(cache=True, nogil=True, inline="always")
def _entry(node, x, i, step):
    """Table entry i of x (`jps_plus`'s J[x, i]), following `LONG` entries `step` (the
    direction as a flat offset) at a time."""
    k = _byte(node[x, 0], i)
    if k != LONG:
        return k
    off = 0
    while k == LONG:
        off += REACH8
        x += REACH8 * step
        k = _byte(node[x, 0], i)
    return k + off if k > 0 else k - off


@njit(cache=True, nogil=True, inline="always")
def _free(word, dr, dc):
    """Whether the neighbour (dr, dc) of a node with table word `word` is free, for the tests
    `_successors` makes: a cardinal entry is 0 exactly when its neighbour is blocked; a
    diagonal one when its move is illegal, i.e. (both its side cells being free where it is
    asked) when its neighbour is blocked."""
    i = (dr + 1) * 3 + (dc + 1)
    if i > 4:
        i -= 1
    return (word >> (8 * i)) & 0xFF != 0


@njit(cache=True, nogil=True)
def _successors(word, code, dirs):
    """`jps.successor_directions` from the node's table word. For a straight move east the
    forced side s = (sr, 0) is asked free first, and the cell behind it, (sr, -1), blocked:
    the move (sr, -1) has both side cells free there (s, and the cell the node was entered
    from), so its entry is 0 exactly when that cell is blocked."""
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
    if dr != 0 and dc != 0:
        dirs[0, 0], dirs[0, 1] = dr, 0
        dirs[1, 0], dirs[1, 1] = 0, dc
        dirs[2, 0], dirs[2, 1] = dr, dc
        return 3
    if dr == 0:
        dirs[0, 0], dirs[0, 1] = 0, dc
        m = 1
        for sr in (-1, 1):
            if _free(word, sr, 0) and not _free(word, sr, -dc):
                dirs[m, 0], dirs[m, 1] = sr, 0
                dirs[m + 1, 0], dirs[m + 1, 1] = sr, dc
                m += 2
        return m
    dirs[0, 0], dirs[0, 1] = dr, 0
    m = 1
    for sc in (-1, 1):
        if _free(word, 0, sc) and not _free(word, -dr, sc):
            dirs[m, 0], dirs[m, 1] = 0, sc
            dirs[m + 1, 0], dirs[m + 1, 1] = dr, sc
            m += 2
    return m


@njit(cache=True, nogil=True, inline="always")
def _cost(word):
    return float(word & LOW32) + SQRT2 * float(word >> 32)


@njit(cache=True, nogil=True, inline="always")
def _straight(node, y, yr, yc, dr, dc, w2, goal_r, goal_c):
    """Steps of the straight jump from y (row yr, col yc) in (dr, dc) by the table, with the
    goal check (a jump that passes the goal stops there), or 0 for none."""
    di = (dr + 1) * 3 + (dc + 1)
    if di > 4:
        di -= 1
    k = _entry(node, y, di, dr * w2 + dc)
    reach = k if k > 0 else -k
    if dr == 0:
        a = (goal_c - yc) * dc
        if goal_r == yr and 0 < a <= reach:
            return a
    else:
        a = (goal_r - yr) * dr
        if goal_c == yc and 0 < a <= reach:
            return a
    return k if k > 0 else 0


FULL = 3
"""`nodes_run` result: the open list may not hold the next expansion's entries; grow it
(`JpsPacked.search` doubles it) and resume."""
HEAP_MIN = 1 << 14
"""Entries the open list starts with (it grows by doubling)."""


@njit(cache=True, nogil=True, inline="always")
def _hpush(size, key, gword, pay, heap):
    """Insert (key, g, payload) into the binary min-heap on key held in heap[:size]."""
    i = size
    while i > 0:
        p = (i - 1) >> 2
        kp = heap[p, 0]
        if kp <= key:
            break
        heap[i, 0] = kp
        heap[i, 1] = heap[p, 1]
        heap[i, 2] = heap[p, 2]
        i = p
    heap[i, 0] = key
    heap[i, 1] = gword
    heap[i, 2] = pay
    return size + 1


@njit(cache=True, nogil=True, inline="always")
def _hpop(size, heap):
    """Remove the top entry; new size."""
    size -= 1
    if size == 0:
        return 0
    key = heap[size, 0]
    gword = heap[size, 1]
    pay = heap[size, 2]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        kc = heap[c, 0]
        last = min(c + 4, size)
        for j in range(c + 1, last):
            kj = heap[j, 0]
            if kj < kc:
                kc = kj
                c = j
        if kc >= key:
            break
        heap[i, 0] = kc
        heap[i, 1] = heap[c, 1]
        heap[i, 2] = heap[c, 2]
        i = c
    heap[i, 0] = key
    heap[i, 1] = gword
    heap[i, 2] = pay
    return size


@njit(cache=True, nogil=True, inline="always")
def _is_closed(bits, x):
    return (bits[x >> 6] >> (x & 63)) & 1 != 0


@njit(cache=True, nogil=True, inline="always")
def _offer(node, bits, x, j, jr, jc, nw, code, goal_r, goal_c, kind, heap, size):
    """Queue node j (row jr, col jc) at the exact cost word `nw`, reached from x by the move
    `code` (its last leg's direction), unless j is closed (the bitmap), without reading j's
    node: an open j with a cheaper entry already queued is skipped when this one leaves the
    open list, by then j's line is in the cache (prefetched here). Returns the new size."""
    if _is_closed(bits, j):
        return size
    prefetch(node, j)
    h = octile(abs(jr - goal_r), abs(jc - goal_c), kind)
    return _hpush(size, _key(_cost(nw), h), nw, j | ((x | (np.int64(code) << NODE_BITS)) << 32),
                  heap)


@njit(cache=True, nogil=True)
def nodes_run(w2, n_rows, node, bits, closed_list, g, heap, state, budget):
    """Expand up to `budget` jump points of the query begun by `nodes_query`; RUNNING, FOUND
    (``g[goal]`` the cost), EXHAUSTED (as `search.astar_run`) or FULL (grow `heap`, resume)."""
    size = state[S_SIZE]
    goal = state[S_GOAL]
    kind = state[S_HEURISTIC]
    goal_r = goal // w2
    goal_c = goal - goal_r * w2
    expanded = state[S_EXPANDED]
    touched = state[S_TOUCHED]
    stop_at = expanded + budget
    # entries one expansion can add at most: 2 per diagonal jump point of 4 walks, plus 4
    margin = 8 * min(w2, n_rows) + 8
    status = RUNNING
    dirs = np.empty((8, 2), np.int64)
    while True:
        if size == 0:
            status = EXHAUSTED
            break
        if expanded >= stop_at:
            break
        if size + margin > heap.shape[0]:
            status = FULL
            break
        pay = heap[0, 2]
        gw = heap[0, 1]
        size = _hpop(size, heap)
        x = pay & LOW32
        if _is_closed(bits, x):
            continue  # a later entry of a node closed already
        bits[x >> 6] |= np.int64(1) << (x & 63)
        count = closed_list[0] + 1
        closed_list[count] = x
        closed_list[0] = count
        pfield = pay >> 32
        node[x, 1] = pfield
        expanded += 1
        if x == goal:
            g[goal] = _cost(gw)
            status = FOUND
            break
        word = node[x, 0]
        m = _successors(word, 4 if pfield == NONE else pfield >> NODE_BITS, dirs)
        xr = x // w2
        xc = x - xr * w2
        for i in range(m):
            dr = dirs[i, 0]
            dc = dirs[i, 1]
            if dr == 0 or dc == 0:
                k = _straight(node, x, xr, xc, dr, dc, w2, goal_r, goal_c)
                if k > 0:
                    size = _offer(node, bits, x, x + k * (dr * w2 + dc), xr + k * dr, xc + k * dc,
                                  gw + k, (dr + 1) * 3 + dc + 1, goal_r, goal_c, kind, heap,
                                  size)
                    touched += 1
                continue
            # A diagonal: walk it from jump point to jump point (the table's entries), doing
            # at each what its expansion would do (its two straight jumps) instead of
            # queueing it; only the goal, reached on the diagonal itself, is queued from here.
            di = (dr + 1) * 3 + (dc + 1)
            code = di
            if di > 4:
                di -= 1
            step = dr * w2 + dc
            y = x
            yr = xr
            yc = xc
            gy = gw
            while True:
                k = _entry(node, y, di, step)
                reach = k if k > 0 else -k
                ar = (goal_r - yr) * dr
                ac = (goal_c - yc) * dc
                if ar > 0 and ac > 0 and min(ar, ac) <= reach:
                    k = min(ar, ac)  # the target jump point: first cell on the goal's line
                elif k <= 0:
                    break
                yr += k * dr
                yc += k * dc
                y = yr * w2 + yc
                gy += np.int64(k) << 32
                if y == goal:
                    size = _offer(node, bits, x, y, yr, yc, gy, code, goal_r, goal_c, kind, heap,
                                  size)
                    touched += 1
                    break
                k = _straight(node, y, yr, yc, 0, dc, w2, goal_r, goal_c)
                if k > 0:
                    size = _offer(node, bits, x, y + k * dc, yr, yc + k * dc, gy + k, 4 + dc,
                                  goal_r, goal_c, kind, heap, size)
                    touched += 1
                k = _straight(node, y, yr, yc, dr, 0, w2, goal_r, goal_c)
                if k > 0:
                    size = _offer(node, bits, x, y + k * dr * w2, yr + k * dr, yc, gy + k,
                                  (dr + 1) * 3 + 1, goal_r, goal_c, kind, heap, size)
                    touched += 1
    state[S_SIZE] = size
    state[S_EXPANDED] = expanded
    state[S_TOUCHED] = touched
    return status


@njit(cache=True, nogil=True)
def nodes_query(w2, n_rows, start, goal, heuristic, node, bits, closed_list, g, parent, heap,
                state, budget, resume):
    """One slice of a query (begun unless `resume`: the previous query's closed bits are
    cleared); on FOUND, ``g[goal]`` = the cost, the path's parents copied to `parent`, and the
    full cell path [m, 2] returned."""
    if not resume:
        for i in range(1, closed_list[0] + 1):
            bits[closed_list[i] >> 6] = 0
        closed_list[0] = 0
        state[S_GOAL] = goal
        state[S_HEURISTIC] = heuristic
        state[S_EXPANDED] = 0
        state[S_TOUCHED] = 1
        gr = goal // w2
        heap[0, 0] = _key(0.0, _heuristic(start, gr, goal - gr * w2, w2, heuristic))
        heap[0, 1] = 0
        heap[0, 2] = start | (np.int64(NONE) << 32)
        state[S_SIZE] = 1
    status = nodes_run(w2, n_rows, node, bits, closed_list, g, heap, state, budget)
    if status != FOUND:
        return status, np.empty((0, 2), np.int64)
    n = goal
    while True:
        p = node[n, 1] & LOW32
        if p == NONE:
            parent[n] = -1
            break
        parent[n] = p
        n = p & NODE_MASK
    return status, trace_cells(parent, goal, w2)


class JpsPacked:
    """The registered `registry.Planner`: `jps_plus`'s tables (in the map's cache under
    "jps_plus") and this search's nodes (under "jps_packed")."""

    NAME = "jps_packed"
    _tables = JpsPlus()

    def records(self, space: SearchSpace) -> dict:
        """This map's nodes (None on an int32 table), closed bitmap and list, open list."""
        c = space.cache.get(self.NAME)
        if c is None:
            t = self._tables.tables(space)
            node = None
            if t.table.dtype == np.int16:
                node = np.empty((space.n_cells, 2), np.int64)
                build_nodes(t.table, node)
            c = space.cache[self.NAME] = {
                "node": node, "bits": np.zeros(space.n_cells // 64 + 1, np.int64),
                "closed": np.zeros(space.n_cells + 1, np.int32),
                "heap": np.empty((HEAP_MIN, 3), np.int64),
                "rows": space.n_cells // space.w2}
        return c

    def prepare(self, space: SearchSpace) -> None:
        """Build the tables and the nodes at map intake (when this is the default)."""
        self.records(space)

    def search(self, space: SearchSpace, start: int, goal: int, heuristic: int, budget: int,
               resume: bool) -> tuple[int, np.ndarray]:
        t = self._tables.tables(space)
        c = self.records(space)
        ws = space.workspace
        if not resume:
            t.open(start, goal)
        node = c["node"]
        if t.opened_count or node is None:
            return jps_query(t.pruned, space.penalty, False, space.w2, start, goal, heuristic,
                             True, ws["g"], ws["ints"], ws["heap_k"], ws["state"], budget,
                             resume)
        state = ws["state"]
        while True:
            before = int(state[S_EXPANDED]) if resume else 0
            status, cells = nodes_query(space.w2, c["rows"], start, goal, heuristic, node,
                                        c["bits"], c["closed"], ws["g"], ws["ints"][0],
                                        c["heap"], state, budget, resume)
            if status != FULL:
                return status, cells
            heap = c["heap"]
            c["heap"] = np.empty((2 * heap.shape[0], 3), np.int64)
            c["heap"][:heap.shape[0]] = heap
            resume = True
            budget = max(1, budget - (int(state[S_EXPANDED]) - before))

    def finish(self, space: SearchSpace) -> None:
        self._tables.finish(space)


register(JpsPacked.NAME, uniform_costs_only=True, conn8_only=True, max_cells=MAX_CELLS,
         description="JPS+ (jps_plus's tables) with one 16-byte node per cell and a lazy "
                     "4-ary heap: the same optimum, fewer cache misses (uniform costs, "
                     "8-connected)")(
    JpsPacked())
