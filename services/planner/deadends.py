"""Dead-end pruning for a static grid: cells no shortest path needs, unless it starts or ends
among them.

The idea is the dead-end elimination of Björnsson & Halldórsson (2006), "Improved Heuristics
for Optimal Pathfinding on Game Maps", AIIDE, in its simplest exact form: *peel* the move graph
(8-connected, no corner cutting) by repeatedly removing a cell with at most one neighbour left.
Each peeled cell v records ``up[v]``, its one remaining neighbour when it was peeled (-1 if
none). The peeled cells form trees hanging off the unpeeled core by one cell each (or whole tree
components: a perfect maze peels away completely).

Exactness. Take a shortest (simple) path s -> g and, among its cells other than s and g, the
one peeled first, v. Its two path neighbours were both unpeeled when v was peeled unless one of
them is s or g, peeled earlier; since v had at most one neighbour left, one of them was, and
then ``up`` of that end cell is v. Repeating the argument, every peeled cell of the path lies
on the ``up`` chain of s or of g. A diagonal move a -> b of the path keeps its side cells too:
a side cell u touches both a and b, so it can be peeled only after one of them, and that one
only after the other; both would be peeled before u, yet one of them had u and the other as
neighbours when peeled: a contradiction. So the grid in which every peeled cell is blocked,
except the ``up`` chains of s and g, holds a shortest path of the original grid, and any path of
it is a path of the original: a search there is exact.

Building costs one pass over the grid and a queue of the peeled cells; a query opens the two
chains (their length in writes) and closes them after.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _legal(blocked, u, dr, dc, w2):
    v = u + dr * w2 + dc
    if blocked[v] != 0:
        return False
    if dr != 0 and dc != 0:
        return blocked[u + dr * w2] == 0 and blocked[u + dc] == 0
    return True


@njit(cache=True, nogil=True)
def peel(blocked, w2):
    """Peel a padded flat grid: (peeled uint8, up int32) as in the module docstring."""
    n = blocked.shape[0]
    degree = np.zeros(n, np.int8)
    peeled = np.zeros(n, np.uint8)
    queued = np.zeros(n, np.uint8)
    up = np.full(n, -1, np.int32)
    queue = np.empty(n, np.int32)
    tail = 0
    for x in range(w2, n - w2):
        if blocked[x] != 0:
            continue
        nf = blocked[x - w2] == 0
        sf = blocked[x + w2] == 0
        ef = blocked[x + 1] == 0
        wf = blocked[x - 1] == 0
        d = int(nf) + int(sf) + int(ef) + int(wf)  # numpy's bools add as "or" (no JIT)
        if nf and ef and blocked[x - w2 + 1] == 0:
            d += 1
        if nf and wf and blocked[x - w2 - 1] == 0:
            d += 1
        if sf and ef and blocked[x + w2 + 1] == 0:
            d += 1
        if sf and wf and blocked[x + w2 - 1] == 0:
            d += 1
        degree[x] = d
        if d <= 1:
            queue[tail] = x
            tail += 1
            queued[x] = 1
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        peeled[v] = 1
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if (dr == 0 and dc == 0) or not _legal(blocked, v, dr, dc, w2):
                    continue
                u = v + dr * w2 + dc
                if peeled[u] != 0:
                    continue
                up[v] = u
                degree[u] -= 1
                if degree[u] <= 1 and queued[u] == 0:
                    queued[u] = 1
                    queue[tail] = u
                    tail += 1
    return peeled, up


@njit(cache=True, nogil=True)
def open_chains(pruned, peeled, up, s, g, opened):
    """Unblock in `pruned` the ``up`` chains of s and g (their peeled cells); the cells opened
    go to `opened` (room for every cell); returns how many."""
    m = 0
    for start in (s, g):
        v = start
        while v >= 0 and peeled[v] != 0 and pruned[v] != 0:
            pruned[v] = 0
            opened[m] = v
            m += 1
            v = up[v]
    return m


@njit(cache=True, nogil=True)
def close_chains(pruned, opened, m):
    for i in range(m):
        pruned[opened[i]] = 1


def pruned_grid(blocked: np.ndarray, w2: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pruned grid: blocked or peeled, peeled, up) of a padded flat uint8 grid."""
    peeled, up = peel(blocked, w2)
    return blocked | peeled, peeled, up
