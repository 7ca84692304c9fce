"""Block-based Jump Point Search with pruned intermediate nodes: jumps 64 cells at a time.

Harabor & Grastien (2014), "Improving Jump Point Search", ICAPS: two of its three
improvements, in the variant without corner cutting (our move rule: 8-connected, cardinal 1,
diagonal sqrt 2, a diagonal needs both side cells free), on the grid with its dead ends pruned
(`services.planner.deadends`, as `jps_plus`). The jump points, the pruning rules and the costs
are `services.planner.jps`'s; what changes is how a jump is found and what goes on the open
list.

Block-based jumps
-----------------
The free cells are kept as bitsets, one per row (``rows``) and one per column (``cols``, the
grid transposed), 64 cells a word. A straight jump east from x = (r, c) looks at the 64 cells
after c at once, in three rows: with F the free bits of row r and U, D those of rows r - 1 and
r + 1, all read from column c + 1 on,

    stop = ~F | (U & ~(U << 1)) | (D & ~(D << 1))

(``U & ~(U << 1)``: a side cell free whose neighbour behind it is blocked, i.e. the straight
rule's forced neighbour, read for the whole window); the first set bit (count trailing zeros)
is the first cell that is blocked (a dead end: no jump point, unless the goal lies before it)
or a jump point; none set: the next 64 cells. West reads the window below c and takes the
highest set bit; north and south do the same on the column bitsets. A jump thus costs one
word operation per 64 cells instead of a step per cell, and the grid a query reads is 1 bit
a cell in two copies (64 KiB for a 512 x 512 map, 1 MiB for 2000 x 2000): it stays in cache.

Pruned intermediate nodes
-------------------------
A diagonal jump point y (reached from x by k diagonal steps d = (dr, dc)) is one only because
a straight jump from y in (dr, 0) or (0, dc) finds a jump point z. Without corner cutting a
diagonal move has no forced neighbours, so expanding y would do exactly three things: the two
straight jumps and the diagonal onward. Instead of pushing y, the diagonal scan from x does
them itself: each z found is generated at once with g(x) + k sqrt 2 + m (m its straight
steps) and parent x, the move recorded as "k diagonal steps, then straight" (the corner y is
recomputed from x, z and the diagonal when the path is traced), and the scan goes on along
the diagonal to its end. Every edge x -> z is a real path whose length is the octile distance
between x and z, so the octile heuristic stays consistent and A* on these edges returns the
same optimum (Harabor & Grastien 2014, section 5); only straight-reached jump points (and the
goal) go through the open list, most of them fewer heap operations than JPS's.

Nodes
-----
The per-node data (g as exact counts of cardinal and diagonal steps, g = a + b sqrt 2; the
parent with the move; closed) live in a small open-addressing hash table keyed by (query,
cell): a query touches a few thousand nodes, so the table (256 KiB to start, doubled when half
full) stays in cache where per-cell arrays over the whole map (16-32 bytes a cell) would not;
a new query needs no clearing (the query number is part of the key). The open list is a
binary heap of (key, cell) with lazy deletion, as `jps_packed`'s: a better way to an open node
pushes another entry, an entry of a closed node is skipped when popped. The key is A*'s
(`search._key`: f rounded to 2^-20 cells, then smaller h first).

``state[S_EXPANDED]`` counts jump points expanded, ``state[S_TOUCHED]`` jump points generated
or improved. A query with an end in a pruned dead end opens the two chains (in the grid and
its bitsets) and closes them again in `finish`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import leading_zeros, trailing_zeros

from services.planner import deadends
from services.planner.jps import MAX_CELLS, octile
from services.planner.registry import SearchSpace, register
from services.planner.search import (EXHAUSTED, FOUND, RUNNING, S_EXPANDED, S_GOAL,
                                     S_HEURISTIC, S_SIZE, S_TOUCHED, SQRT2, _key)

U1 = np.uint64(1)
U0 = np.uint64(0)
U63 = np.uint64(63)
LOW32 = (1 << 32) - 1
NONE = (1 << 31) - 1
"""The parent field of the start (no parent)."""
CODE_SHIFT = 32
DIAG_SHIFT = 36
"""Parent word: parent cell (bits 0-31), the last leg's direction (bits 32-35, (dr + 1) * 3 +
(dc + 1)), the diagonal leg before it (bits 36-39: its direction + 1; 0: none), closed (bit
40)."""
CLOSED = np.int64(1) << 40
FIRST_BITS = 13
"""Initial hash table: 2^13 records of 32 bytes."""
M_GEN, M_COUNT, M_BITS = 0, 1, 2
"""`meta` (int64 [4]): the query number, the records in the table, log2 of its size."""


# -- bitsets ---------------------------------------------------------------------------------

def words_per_line(length: int) -> int:
    """Words of one bitset line: cell i is bit i + 64 (a zero word in front, so windows below
    the first cell read blocked cells), plus room for the word after the last window."""
    return (length + 64) // 64 + 2


@njit(cache=True, nogil=True)
def build_bits(pruned, h2, w2, rows, wr, cols, hc):
    """Free-cell bitsets of a padded flat grid: rows [h2 * wr] and columns [w2 * hc]."""
    rows[:] = 0
    cols[:] = 0
    for r in range(h2):
        for c in range(w2):
            if pruned[r * w2 + c] == 0:
                p = c + 64
                rows[r * wr + (p >> 6)] |= U1 << np.uint64(p & 63)
                q = r + 64
                cols[c * hc + (q >> 6)] |= U1 << np.uint64(q & 63)


@njit(cache=True, nogil=True)
def set_bits(rows, wr, cols, hc, w2, cells, m, free):
    """Set (free) or clear the bits of cells[:m] (flat padded indices) in both bitsets."""
    for i in range(m):
        x = cells[i]
        r = x // w2
        c = x - r * w2
        p = c + 64
        q = r + 64
        bp = U1 << np.uint64(p & 63)
        bq = U1 << np.uint64(q & 63)
        if free:
            rows[r * wr + (p >> 6)] |= bp
            cols[c * hc + (q >> 6)] |= bq
        else:
            rows[r * wr + (p >> 6)] &= ~bp
            cols[c * hc + (q >> 6)] &= ~bq


@njit(cache=True, nogil=True, inline="always")
def _bit(bits, base, i):
    p = i + 64
    return (bits[base + (p >> 6)] >> np.uint64(p & 63)) & U1


@njit(cache=True, nogil=True, inline="always")
def _window(bits, base, p):
    """Bits p .. p + 63 of a line (bit positions, i.e. cell + 64) as one word."""
    w = p >> 6
    s = p & 63
    lo = bits[base + w]
    if s == 0:
        return lo
    return (lo >> np.uint64(s)) | (bits[base + w + 1] << np.uint64(64 - s))


ALL = np.uint64(0xFFFFFFFFFFFFFFFF)


@njit(cache=True, nogil=True)
def _stop_word(free, stride, line, w, n_lines, toward_up):
    """Word w of the stop mask of `line`: blocked cells, and cells whose side cell (line - 1
    or line + 1) is free with the one behind it blocked (the straight rule's forced
    neighbour), for moves towards larger (`toward_up`) or smaller cell indices."""
    base = line * stride
    if w == 0 or w >= stride - 1 or line == 0 or line >= n_lines - 1:
        return ~free[base + w] if 0 < w < stride - 1 else ALL
    stop = ~free[base + w]
    p = w * 64
    for side in (base - stride, base + stride):
        f = _window(free, side, p)
        behind = _window(free, side, p - 1) if toward_up else _window(free, side, p + 1)
        stop |= f & ~behind
    return stop


@njit(cache=True, nogil=True)
def build_stops(free, stride, n_lines, stop_up, stop_down):
    for line in range(n_lines):
        for w in range(stride):
            stop_up[line * stride + w] = _stop_word(free, stride, line, w, n_lines, True)
            stop_down[line * stride + w] = _stop_word(free, stride, line, w, n_lines, False)


@njit(cache=True, nogil=True)
def refresh_stops(free, stride, n_lines, stop_up, stop_down, lines, idx, m):
    """Recompute the stop words a change of cells (lines[:m], idx[:m]) can reach: lines
    line - 1 .. line + 1, words round the cell's."""
    for j in range(m):
        w0 = (idx[j] + 64) >> 6
        for line in range(max(lines[j] - 1, 0), min(lines[j] + 2, n_lines)):
            for w in range(max(w0 - 1, 0), min(w0 + 2, stride)):
                stop_up[line * stride + w] = _stop_word(free, stride, line, w, n_lines, True)
                stop_down[line * stride + w] = _stop_word(free, stride, line, w, n_lines,
                                                          False)


@njit(cache=True, nogil=True, inline="always")
def _scan_up(stop, free, stride, line, i, goal_line, goal_i):
    """Straight jump from cell i of `line` towards larger i (east on rows, south on columns):
    steps to the jump point or to the goal, 0 for a dead end. The first stop bit after i is
    the first cell that is blocked (dead end) or has a forced neighbour (jump point)."""
    base = line * stride
    p = i + 65
    w = p >> 6
    word = stop[base + w] & (ALL << np.uint64(p & 63))
    while word == U0:
        w += 1
        word = stop[base + w]
    q = w * 64 + trailing_zeros(word) - 64
    dead = _bit(free, base, q) == U0
    if goal_line == line and goal_i > i:
        if goal_i < q or (goal_i == q and not dead):
            return goal_i - i
    return 0 if dead else q - i


@njit(cache=True, nogil=True, inline="always")
def _scan_down(stop, free, stride, line, i, goal_line, goal_i):
    """`_scan_up` towards smaller i (west on rows, north on columns)."""
    base = line * stride
    p = i + 63
    w = p >> 6
    word = stop[base + w] & (ALL >> np.uint64(63 - (p & 63)))
    while word == U0:
        w -= 1
        word = stop[base + w]
    q = w * 64 + 63 - leading_zeros(word) - 64
    dead = _bit(free, base, q) == U0
    if goal_line == line and goal_i < i:
        if goal_i > q or (goal_i == q and not dead):
            return i - goal_i
    return 0 if dead else i - q


@njit(cache=True, nogil=True, inline="always")
def _scan_h(rows, east, west, wr, r, c, dc, goal_r, goal_c):
    if dc > 0:
        return _scan_up(east, rows, wr, r, c, goal_r, goal_c)
    return _scan_down(west, rows, wr, r, c, goal_r, goal_c)


@njit(cache=True, nogil=True, inline="always")
def _scan_v(cols, south, north, hc, r, c, dr, goal_r, goal_c):
    if dr > 0:
        return _scan_up(south, cols, hc, c, r, goal_c, goal_r)
    return _scan_down(north, cols, hc, c, r, goal_c, goal_r)


# -- nodes: an open-addressing hash table of (query, cell) -> [key, g, parent, -] ------------

@njit(cache=True, nogil=True, inline="always")
def _slot(cell, mask_bits):
    return ((cell * 2654435769) & LOW32) >> (32 - mask_bits)


@njit(cache=True, nogil=True, inline="always")
def _find(rec, bits, key):
    """The slot of `key`, or of the first free one where it would go."""
    mask = (1 << bits) - 1
    s = _slot(key & LOW32, bits)
    gen = key >> 32
    while True:
        k = rec[s, 0]
        if k == key or (k >> 32) != gen:
            return s
        s = (s + 1) & mask


@njit(cache=True, nogil=True)
def _grow(rec, bits, gen):
    """The table doubled, holding this query's records (older ones dropped)."""
    nb = bits + 1
    new = np.zeros((1 << nb, 4), np.int64)
    for s in range(rec.shape[0]):
        k = rec[s, 0]
        if (k >> 32) == gen:
            t = _find(new, nb, k)
            new[t, 0] = k
            new[t, 1] = rec[s, 1]
            new[t, 2] = rec[s, 2]
    return new, nb


@njit(cache=True, nogil=True, inline="always")
def _push(size, key, n, heap_k, heap_n):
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
def _pop(size, heap_k, heap_n):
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


@njit(cache=True, nogil=True, inline="always")
def _cost(word):
    return float(word & LOW32) + SQRT2 * float(word >> 32)


@njit(cache=True, nogil=True)
def _compact(size, heap_k, heap_n, rec, bits, gen):
    """Drop the entries of closed nodes and superseded keys, then re-heapify; new size."""
    m = 0
    for i in range(size):
        s = _find(rec, bits, (gen << 32) | heap_n[i])
        if rec[s, 2] & CLOSED != 0 or rec[s, 3] != heap_k[i]:
            continue
        heap_k[m] = heap_k[i]
        heap_n[m] = heap_n[i]
        m += 1
    size = 0
    for i in range(m):
        size = _push(size, heap_k[i], heap_n[i], heap_k, heap_n)
    return size


@njit(cache=True, nogil=True, inline="always")
def _relax(x, z, nw, code, goal_r, goal_c, w2, kind, rec, bits, tag, count, touched, heap_k,
           heap_n, size):
    """Offer node z at cost `nw` (exact counts) from x by the move `code`; returns the new
    (rec, bits, count, touched, size)."""
    kz = tag | z
    s = _find(rec, bits, kz)
    ng = _cost(nw)
    if rec[s, 0] == kz:
        if rec[s, 2] & CLOSED != 0 or ng >= _cost(rec[s, 1]):
            return rec, bits, count, touched, size
    else:
        count += 1
        if 2 * count > rec.shape[0]:
            rec, bits = _grow(rec, bits, tag >> 32)
            s = _find(rec, bits, kz)
        rec[s, 0] = kz
    touched += 1
    rec[s, 1] = nw
    rec[s, 2] = x | (np.int64(code) << CODE_SHIFT)
    zr = z // w2
    key = _key(ng, octile(abs(zr - goal_r), abs(z - zr * w2 - goal_c), kind))
    rec[s, 3] = key
    if size == heap_k.shape[0]:
        size = _compact(size, heap_k, heap_n, rec, bits, tag >> 32)
        if size == heap_k.shape[0]:
            raise RuntimeError("jps_bits: open list full")
    size = _push(size, key, z, heap_k, heap_n)
    return rec, bits, count, touched, size


@njit(cache=True, nogil=True)
def bits_run(rows, cols, stops, wr, hc, w2, rec, meta, heap_k, heap_n, state, budget):
    """Expand up to `budget` jump points; (status, rec) with status RUNNING, FOUND or
    EXHAUSTED as `search.astar_run` (`rec` is a new, larger table when it had to grow)."""
    east = stops[0]
    west = stops[1]
    south = stops[2]
    north = stops[3]
    size = state[S_SIZE]
    goal = state[S_GOAL]
    kind = state[S_HEURISTIC]
    goal_r = goal // w2
    goal_c = goal - goal_r * w2
    expanded = state[S_EXPANDED]
    touched = state[S_TOUCHED]
    stop_at = expanded + budget
    tag = meta[M_GEN] << 32
    bits = meta[M_BITS]
    count = meta[M_COUNT]
    status = RUNNING
    dirs = np.empty((8, 2), np.int64)
    while True:
        if size == 0:
            status = EXHAUSTED
            break
        if expanded >= stop_at:
            break
        x = np.int64(heap_n[0])
        size = _pop(size, heap_k, heap_n)
        sx = _find(rec, bits, tag | x)
        px = rec[sx, 2]
        if px & CLOSED != 0:
            continue  # a stale entry of a node closed already
        rec[sx, 2] = px | CLOSED
        expanded += 1
        if x == goal:
            status = FOUND
            break
        gw = rec[sx, 1]
        xr = x // w2
        xc = x - xr * w2
        # the successor directions: jps.successor_directions, read from the bitsets
        m = 0
        if (px & LOW32) == NONE:
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    if dr != 0 or dc != 0:
                        dirs[m, 0] = dr
                        dirs[m, 1] = dc
                        m += 1
        else:
            code = (px >> CODE_SHIFT) & 0xF
            dr = code // 3 - 1
            dc = code - (dr + 1) * 3 - 1
            if dr != 0 and dc != 0:  # reached diagonally (only the goal is): natural ones
                dirs[0, 0], dirs[0, 1] = dr, 0
                dirs[1, 0], dirs[1, 1] = 0, dc
                dirs[2, 0], dirs[2, 1] = dr, dc
                m = 3
            elif dr == 0:
                dirs[0, 0], dirs[0, 1] = 0, dc
                m = 1
                for sr in (-1, 1):
                    if (_bit(rows, (xr + sr) * wr, xc) != U0
                            and _bit(rows, (xr + sr) * wr, xc - dc) == U0):
                        dirs[m, 0], dirs[m, 1] = sr, 0
                        dirs[m + 1, 0], dirs[m + 1, 1] = sr, dc
                        m += 2
            else:
                dirs[0, 0], dirs[0, 1] = dr, 0
                m = 1
                for sc in (-1, 1):
                    if (_bit(rows, xr * wr, xc + sc) != U0
                            and _bit(rows, (xr - dr) * wr, xc + sc) == U0):
                        dirs[m, 0], dirs[m, 1] = 0, sc
                        dirs[m + 1, 0], dirs[m + 1, 1] = dr, sc
                        m += 2
        for i in range(m):
            dr = dirs[i, 0]
            dc = dirs[i, 1]
            if dr == 0 or dc == 0:
                if dr == 0:
                    k = _scan_h(rows, east, west, wr, xr, xc, dc, goal_r, goal_c)
                else:
                    k = _scan_v(cols, south, north, hc, xr, xc, dr, goal_r, goal_c)
                if k > 0:
                    rec, bits, count, touched, size = _relax(
                        x, x + k * (dr * w2 + dc), gw + k, (dr + 1) * 3 + dc + 1, goal_r,
                        goal_c, w2, kind, rec, bits, tag, count, touched, heap_k, heap_n, size)
                continue
            # a diagonal: walk it to its end, generating at once what the straight jumps
            # from each of its cells find (the intermediate jump points are not queued)
            diag = (((dr + 1) * 3 + dc + 1) + 1) << 4
            yr = xr
            yc = xc
            gd = gw
            while (_bit(rows, (yr + dr) * wr, yc) != U0 and _bit(rows, yr * wr, yc + dc) != U0
                   and _bit(rows, (yr + dr) * wr, yc + dc) != U0):
                yr += dr
                yc += dc
                gd += np.int64(1) << 32
                y = yr * w2 + yc
                if y == goal:
                    rec, bits, count, touched, size = _relax(
                        x, y, gd, (dr + 1) * 3 + dc + 1, goal_r, goal_c, w2, kind, rec, bits,
                        tag, count, touched, heap_k, heap_n, size)
                    break
                k = _scan_h(rows, east, west, wr, yr, yc, dc, goal_r, goal_c)
                if k > 0:
                    rec, bits, count, touched, size = _relax(
                        x, y + k * dc, gd + k, diag | (3 + dc + 1), goal_r, goal_c, w2, kind,
                        rec, bits, tag, count, touched, heap_k, heap_n, size)
                k = _scan_v(cols, south, north, hc, yr, yc, dr, goal_r, goal_c)
                if k > 0:
                    rec, bits, count, touched, size = _relax(
                        x, y + k * dr * w2, gd + k, diag | ((dr + 1) * 3 + 1), goal_r, goal_c,
                        w2, kind, rec, bits, tag, count, touched, heap_k, heap_n, size)
    state[S_SIZE] = size
    state[S_EXPANDED] = expanded
    state[S_TOUCHED] = touched
    meta[M_BITS] = bits
    meta[M_COUNT] = count
    return status, rec


@njit(cache=True, nogil=True)
def trace(rec, bits, gen, goal, w2):
    """The full 8-connected cell path [m, 2] (row, col of the unpadded grid) from the start to
    `goal`, each leg's cells filled in (a diagonal leg, then a straight one)."""
    tag = gen << 32
    corners = np.empty(64, np.int64)
    m = 0
    n = goal
    while True:
        if m + 2 >= corners.shape[0]:
            grown = np.empty(2 * corners.shape[0], np.int64)
            grown[:m] = corners[:m]
            corners = grown
        corners[m] = n
        m += 1
        pw = rec[_find(rec, bits, tag | n), 2]
        p = pw & LOW32
        if p == NONE:
            break
        diag = (pw >> DIAG_SHIFT) & 0xF
        if diag != 0:  # the corner y between p and n: k diagonal steps from p
            diag -= 1
            ddr = diag // 3 - 1
            ddc = diag - (ddr + 1) * 3 - 1
            nr = n // w2
            pr = p // w2
            if ((pw >> CODE_SHIFT) & 0xF) // 3 == 1:  # horizontal last leg
                k = abs(nr - pr)
            else:
                k = abs((n - nr * w2) - (p - pr * w2))
            corners[m] = p + k * (ddr * w2 + ddc)
            m += 1
        n = p
    count = 1
    for i in range(m - 1):
        a, b = corners[i], corners[i + 1]
        ar, br = a // w2, b // w2
        count += max(abs(ar - br), abs((a - ar * w2) - (b - br * w2)))
    cells = np.empty((count, 2), np.int64)
    j = count - 1
    r = goal // w2
    c = goal - r * w2
    cells[j, 0], cells[j, 1] = r - 1, c - 1
    for i in range(1, m):
        b = corners[i]
        br = b // w2
        bc = b - br * w2
        sr = (br > r) - (br < r)
        sc = (bc > c) - (bc < c)
        while r != br or c != bc:
            r += sr
            c += sc
            j -= 1
            cells[j, 0], cells[j, 1] = r - 1, c - 1
    return cells


@njit(cache=True, nogil=True)
def bits_query(rows, cols, stops, wr, hc, w2, start, goal, heuristic, rec, meta, g, heap_k,
               heap_n, state, budget, resume):
    """One slice of a query (begun unless `resume`; ``meta[M_GEN]`` is the query's number);
    (status, cells, rec): on FOUND ``g[goal]`` = the cost and `cells` the full path."""
    if not resume:
        state[S_GOAL] = goal
        state[S_HEURISTIC] = heuristic
        state[S_EXPANDED] = 0
        state[S_TOUCHED] = 1
        tag = meta[M_GEN] << 32
        s = _find(rec, meta[M_BITS], tag | start)
        rec[s, 0] = tag | start
        rec[s, 1] = 0
        rec[s, 2] = NONE
        gr = goal // w2
        sr = start // w2
        key = _key(0.0, octile(abs(sr - gr), abs(start - sr * w2 - (goal - gr * w2)),
                               heuristic))
        rec[s, 3] = key
        heap_k[0] = key
        heap_n[0] = start
        state[S_SIZE] = 1
        meta[M_COUNT] = 1
    status, rec = bits_run(rows, cols, stops, wr, hc, w2, rec, meta, heap_k, heap_n, state,
                           budget)
    if status != FOUND:
        return status, np.empty((0, 2), np.int64), rec
    g[goal] = _cost(rec[_find(rec, meta[M_BITS], (meta[M_GEN] << 32) | goal), 1])
    return status, trace(rec, meta[M_BITS], meta[M_GEN], goal, w2), rec


class BitGrid:
    """What jps_bits keeps for one C-space: the grid with its dead ends pruned, its bitsets,
    and the query's node table."""

    def __init__(self, blocked: np.ndarray, w2: int) -> None:
        self.w2 = w2
        self.h2 = blocked.shape[0] // w2
        self.pruned, self.peeled, self.up = deadends.pruned_grid(blocked, w2)
        self.wr = words_per_line(w2)
        self.hc = words_per_line(self.h2)
        self.rows = np.zeros(self.h2 * self.wr, np.uint64)
        self.cols = np.zeros(w2 * self.hc, np.uint64)
        build_bits(self.pruned, self.h2, w2, self.rows, self.wr, self.cols, self.hc)
        # stop masks: east and west on the rows, south and north on the columns
        self.stops = (np.empty(self.rows.size, np.uint64), np.empty(self.rows.size, np.uint64),
                      np.empty(self.cols.size, np.uint64), np.empty(self.cols.size, np.uint64))
        build_stops(self.rows, self.wr, self.h2, self.stops[0], self.stops[1])
        build_stops(self.cols, self.hc, w2, self.stops[2], self.stops[3])
        self.rec = np.zeros((1 << FIRST_BITS, 4), np.int64)
        self.meta = np.array([0, 0, FIRST_BITS, 0], np.int64)
        self._opened = np.empty(0, np.int32)
        self.opened_count = 0

    def begin(self, s: int, g: int) -> None:
        """A new query: its number, and the dead-end chains of s and g opened."""
        self.close()
        self.meta[M_GEN] += 1
        if self.meta[M_GEN] >= (1 << 31) - 1:  # the keys' query numbers wrapped
            self.rec[:] = 0
            self.meta[M_GEN] = 1
        if not (self.peeled[s] or self.peeled[g]):
            return
        if self._opened.size == 0:
            self._opened = np.empty(self.pruned.size, np.int32)
        self.opened_count = deadends.open_chains(self.pruned, self.peeled, self.up, s, g,
                                                 self._opened)
        self._set(True)

    def _set(self, free: bool) -> None:
        cells = self._opened[:self.opened_count]
        set_bits(self.rows, self.wr, self.cols, self.hc, self.w2, cells, cells.size, free)
        r, c = np.divmod(cells, self.w2)
        refresh_stops(self.rows, self.wr, self.h2, self.stops[0], self.stops[1], r, c, r.size)
        refresh_stops(self.cols, self.hc, self.w2, self.stops[2], self.stops[3], c, r, r.size)

    def close(self) -> None:
        if self.opened_count:
            self._set(False)
            deadends.close_chains(self.pruned, self._opened, self.opened_count)
            self.opened_count = 0


class JpsBits:
    """The registered `registry.Planner`: a `BitGrid` per map in ``space.cache``."""

    NAME = "jps_bits"

    def grid(self, space: SearchSpace) -> BitGrid:
        b = space.cache.get(self.NAME)
        if b is None:
            b = space.cache[self.NAME] = BitGrid(space.blocked, space.w2)
        return b

    def prepare(self, space: SearchSpace) -> None:
        """Prune and build the bitsets at map intake (when this is the default planner)."""
        self.grid(space)

    def search(self, space: SearchSpace, start: int, goal: int, heuristic: int, budget: int,
               resume: bool) -> tuple[int, np.ndarray]:
        b = self.grid(space)
        if not resume:
            b.begin(start, goal)
        ws = space.workspace
        status, cells, b.rec = bits_query(b.rows, b.cols, b.stops, b.wr, b.hc, b.w2, start,
                                          goal, heuristic, b.rec, b.meta, ws["g"],
                                          ws["heap_k"], ws["ints"][3], ws["state"], budget,
                                          resume)
        return status, cells

    def finish(self, space: SearchSpace) -> None:
        b = space.cache.get(self.NAME)
        if b is not None:
            b.close()


register(JpsBits.NAME, uniform_costs_only=True, conn8_only=True, max_cells=MAX_CELLS,
         description="block-based JPS (Harabor & Grastien 2014): jumps 64 cells at a time on "
                     "bitsets, diagonal jump points not queued (uniform costs, 8-connected)")(
    JpsBits())
