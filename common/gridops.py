"""Grid operations shared by the services: exact distance transform, connected components and
the configuration space of a disc robot on an occupancy grid.

Compiled with numba (``cache=True``); the kernels take plain numpy arrays. The planner searches
the configuration space built here, and the mapper and the explorer use the same one, so that
"reachable" means the same thing everywhere.

Exact Euclidean distance transform (Felzenszwalb & Huttenlocher 2012)
---------------------------------------------------------------------
The squared distance from cell centre (r, c) to the nearest marked cell centre,

    D(r, c) = min over marked (r', c') of (r - r')^2 + (c - c')^2,

is separable: D(r, c) = min_c' [ (c - c')^2 + G(r, c') ] with G(r, c') the squared distance
along column c' alone. Pass 1 computes G by two sweeps over the rows (down, then up), each
carrying the last mark seen in every column; pass 2, along each row, takes the lower envelope of
the parabolas q -> (q - c')^2 + G(r, c'), O(w) per row. Every sweep runs over contiguous
memory in row-major order, so the whole transform is three linear passes over the grid.

Connected components
--------------------
Under the planner's move rule (8-connected, no corner cutting) a diagonal move needs both cells
beside it free, so two free cells joined by a diagonal are also joined through a cardinal
neighbour: the components are those of the 4-connected graph. Labels come from one scan with a
union-find over runs (Hoshen & Kopelman 1976's idea; path halving), then one relabelling pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit

from common import grid as gridlib
from common.messages import OccupancyGrid
from common.robot import RobotModel

SAFETY_MARGIN_M = 0.05
"""Clearance beyond the footprint when nothing else is said (as ``[planner] safety_margin_m``)."""
NO_MARK = 1e150
"""`distance_transform`'s value everywhere when nothing is marked."""

_BIG = 1e300


@njit(cache=True, nogil=True)
def _envelope(f, n, out, v, z):
    """out[q] = min_p (q - p)^2 + f[p] over the finite samples (f < _BIG), q < n: the lower
    envelope of parabolas (Felzenszwalb & Huttenlocher 2012, algorithm 1)."""
    k = -1
    for q in range(n):
        fq = f[q]
        if fq >= _BIG:
            continue
        s = -np.inf
        while k >= 0:
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k]:
                k -= 1
                s = -np.inf
            else:
                break
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    if k < 0:
        for q in range(n):
            out[q] = _BIG
        return
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        out[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, nogil=True)
def distance_transform(mask):
    """Exact Euclidean distance, in cells, from every cell centre to the nearest True cell's
    centre (0 on True cells; `NO_MARK` everywhere when there is none)."""
    h, w = mask.shape
    g = np.empty((h, w), np.float64)  # pass 1: rows to the nearest mark in the same column
    last = np.full(w, -1, np.int64)
    for r in range(h):  # downwards: the nearest mark at or above
        for c in range(w):
            if mask[r, c]:
                last[c] = r
            g[r, c] = (r - last[c]) if last[c] >= 0 else _BIG
    last[:] = -1
    for r in range(h - 1, -1, -1):  # upwards: or below; then squared
        for c in range(w):
            if mask[r, c]:
                last[c] = r
            d = g[r, c]
            if last[c] >= 0 and last[c] - r < d:
                d = last[c] - r
            g[r, c] = d * d if d < _BIG else _BIG
    res = np.empty((h, w), np.float64)
    out = np.empty(w, np.float64)
    v = np.empty(w, np.int64)
    z = np.empty(w + 1, np.float64)
    for r in range(h):  # pass 2, along each row: the lower envelope of the parabolas
        _envelope(g[r], w, out, v, z)
        for c in range(w):
            d2 = out[c]
            res[r, c] = math.sqrt(d2) if d2 < _BIG else NO_MARK
    return res


@njit(cache=True, nogil=True, inline="always")
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True, nogil=True)
def label_components(blocked, w2, conn8):
    """Connected components of the free cells of a padded flat grid (width `w2`, a blocked
    border) under the planner's move rule, 8-connected without corner cutting (`conn8`) or
    4-connected: the same components either way (see the module docstring).

    Returns int32 labels: 0 on blocked cells, 1.. per component in scan order.
    """
    n = blocked.shape[0]
    labels = np.zeros(n, np.int32)
    parent = np.empty(n // 2 + 2, np.int32)  # runs of free cells: at most one per two cells
    runs = 0
    for x in range(w2, n - w2):
        if blocked[x] != 0:
            continue
        if blocked[x - 1] == 0:
            labels[x] = labels[x - 1]  # same run as the cell to the left
        else:
            labels[x] = runs
            parent[runs] = runs
            runs += 1
        if blocked[x - w2] == 0:  # touches the run above: union
            a = _find(parent, labels[x])
            b = _find(parent, labels[x - w2])
            if a != b:
                if a < b:
                    parent[b] = a
                else:
                    parent[a] = b
    final = np.zeros(runs, np.int32)
    count = 0
    for i in range(runs):
        root = _find(parent, i)
        if root == i:
            count += 1
            final[i] = count
        else:
            final[i] = final[root]  # root < i: already numbered
    for x in range(w2, n - w2):
        if blocked[x] == 0:
            labels[x] = final[labels[x]]
    return labels


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within `radius_cells` (centre to centre) of a True cell."""
    if not mask.any():
        return np.zeros(mask.shape, bool)
    return distance_transform(mask) <= radius_cells


class CSpaceSpec(Protocol):
    """What the configuration space needs to know (PlannerConfig is one)."""

    @property
    def inflation_m(self) -> float:
        """The inflation radius in use (m)."""
        ...

    @property
    def unknown_is_free(self) -> bool: ...


def _default_inflation_m() -> float:
    return RobotModel().footprint_radius_m + SAFETY_MARGIN_M


@dataclass(frozen=True)
class CSpaceParams:
    """A plain `CSpaceSpec`, with the planner's defaults (the [robot] footprint + margin)."""

    inflation_m: float = field(default_factory=_default_inflation_m)
    unknown_is_free: bool = False


@dataclass
class CSpace:
    """The configuration space of a disc robot on one occupancy grid (`build_cspace`)."""

    grid: OccupancyGrid
    obstacle: np.ndarray
    """[h, w] bool: occupied (and, unless unknown is free, unknown) cells."""
    clearance_m: np.ndarray
    """[h, w] distance from each cell centre to the nearest obstacle cell centre (m)."""
    blocked: np.ndarray
    """[h, w] bool: ``clearance_m <= inflation_m``, where the robot's centre may not be."""
    padded: np.ndarray
    """Flat uint8 copy of `blocked` with a blocked border, width ``w + 2`` (the search grid)."""
    labels: np.ndarray
    """Flat int32 component labels of `padded` (`label_components`)."""
    _free_distance_m: np.ndarray | None = field(default=None, repr=False)

    @property
    def w2(self) -> int:
        return self.grid.width + 2

    def node(self, row: int, col: int) -> int:
        """Flat index in `padded` of cell (row, col)."""
        return (row + 1) * self.w2 + col + 1

    @property
    def free_distance_m(self) -> np.ndarray:
        """Distance from each cell centre to the nearest free cell centre (m); computed on
        first use (only failure messages need it)."""
        if self._free_distance_m is None:
            self._free_distance_m = distance_transform(~self.blocked) * self.grid.resolution
        return self._free_distance_m

    def connected(self, a: tuple[int, int], b: tuple[int, int]) -> bool:
        return bool(self.labels[self.node(*a)] == self.labels[self.node(*b)])

    def nearest_free(self, x: float, y: float, tolerance_m: float
                     ) -> tuple[int, int, float, float]:
        """The free cell (row, col) nearest world point (x, y), the distance to its centre, and
        the distance to the nearest free cell centre within the search window (inf if none).

        A point in a free cell keeps its cell (distance 0). Otherwise the free cell centres
        within `tolerance_m` are searched; row = col = -1 when none is that close. The point
        must lie on the grid.
        """
        g = self.grid
        row, col = gridlib.world_to_cell(g, x, y)
        if not self.blocked[row, col]:
            return row, col, 0.0, 0.0
        reach = int(math.ceil(tolerance_m / g.resolution)) + 1
        r0, r1 = max(0, row - reach), min(g.height, row + reach + 1)
        c0, c1 = max(0, col - reach), min(g.width, col + reach + 1)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        cx, cy = gridlib.cell_centers(g, rr, cc)
        dist = np.hypot(cx - x, cy - y)
        dist[self.blocked[r0:r1, c0:c1]] = np.inf
        best = int(np.argmin(dist))  # first minimum in row-major order: deterministic ties
        d = float(dist.flat[best])
        if d <= tolerance_m:
            return int(rr.flat[best]), int(cc.flat[best]), d, d
        return -1, -1, math.inf, d


def build_cspace(grid: OccupancyGrid, spec: CSpaceSpec, obstacle: np.ndarray | None = None
                 ) -> CSpace:
    """Obstacles (value >= 50, unknown too unless ``unknown_is_free``; or the given `obstacle`
    mask, e.g. with live obstacles OR-ed in), their exact clearance, the inflated obstacles and
    the components of the free space."""
    res = grid.resolution
    if obstacle is None:
        obstacle = gridlib.occupied_mask(grid, unknown_is_occupied=not spec.unknown_is_free)
    clearance_m = distance_transform(obstacle)
    clearance_m *= res
    blocked = clearance_m <= spec.inflation_m
    h, w = blocked.shape
    padded = np.ones((h + 2, w + 2), np.uint8)
    padded[1:-1, 1:-1] = blocked
    flat = padded.ravel()
    labels = label_components(flat, w + 2, True)
    return CSpace(grid=grid, obstacle=obstacle, clearance_m=clearance_m, blocked=blocked,
                  padded=flat, labels=labels)
