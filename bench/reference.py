"""A reference apart from the planner: the any-angle shortest path for the robot's footprint,
through the visibility graph of the configuration space, and where goals can be drawn from.

C-space: a cell is blocked when its centre is closer than the footprint radius (plus half a
cell, for the occupied cell's extent) to the centre of an occupied or unknown cell (exact
Euclidean distance transform). The shortest path among polygonal obstacles bends only at
their convex vertices (Lozano-Perez & Wesley 1979, the visibility-graph theorem); on the grid's
blocked region those are the grid points with exactly one blocked cell among the four around
them. Each such vertex is nudged 1 mm diagonally away from its blocked cell, two vertices are
joined when the segment between them crosses no blocked cell (sampled every quarter cell), and
a query adds the start and the goal and runs Dijkstra (scipy.sparse.csgraph).

The C-space is the grid's, judged at cell centres, so a path along its edge may pass up to half
a cell (and at cut corners a little more) closer to an obstacle than the footprint radius: the
reference errs short, which makes the benchmark's ratios against it err high (conservative).

This shares nothing with services/planner: no costmap, no inflation cost, no A*, no shortcut;
it is the lower bound any footprint-safe path has to respect, not a path a robot that keeps its
distance from walls would drive.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from common.messages import OccupancyGrid

NUDGE_M = 1e-3


class Reference:
    def __init__(self, grid: OccupancyGrid, radius_m: float) -> None:
        self.grid = grid
        res = grid.resolution
        occupied = np.asarray(grid.data) != 0   # occupied or unknown
        dist_m = ndimage.distance_transform_edt(~occupied) * res
        self.blocked = dist_m < radius_m + res / 2
        b = np.pad(self.blocked, 1, constant_values=True)
        # grid point (i, j) is the corner between cells rows i-1..i, cols j-1..j
        quad = (b[:-1, :-1], b[:-1, 1:], b[1:, :-1], b[1:, 1:])
        count = sum(q.astype(int) for q in quad)
        rows, cols = np.nonzero(count == 1)
        pts = []
        for i, j in zip(rows, cols):
            # which of the four is blocked: step away from it
            dy, dx = ((-1, -1), (-1, 1), (1, -1), (1, 1))[
                [bool(q[i, j]) for q in quad].index(True)]
            pts.append((grid.origin_x + j * res - dx * NUDGE_M,
                        grid.origin_y + i * res - dy * NUDGE_M))
        self.vertices = np.array(pts, dtype=float).reshape(-1, 2)
        n = len(self.vertices)
        self._vv = np.full((n, n), np.inf)
        for k in range(n):
            vis = self.visible(self.vertices[k], self.vertices[k + 1:])
            d = np.hypot(*(self.vertices[k + 1:] - self.vertices[k]).T)
            self._vv[k, k + 1:] = np.where(vis, d, np.inf)
        self._vv = np.minimum(self._vv, self._vv.T)

    def is_free(self, x: float, y: float) -> bool:
        return bool(self._free(np.array([[x, y]]))[0])

    def _free(self, pts: np.ndarray) -> np.ndarray:
        g = self.grid
        cols = np.floor((pts[..., 0] - g.origin_x) / g.resolution).astype(int)
        rows = np.floor((pts[..., 1] - g.origin_y) / g.resolution).astype(int)
        inside = (rows >= 0) & (rows < g.height) & (cols >= 0) & (cols < g.width)
        out = np.zeros(pts.shape[:-1], dtype=bool)
        out[inside] = ~self.blocked[rows[inside], cols[inside]]
        return out

    def visible(self, p: np.ndarray, qs: np.ndarray) -> np.ndarray:
        """For each q in `qs` (m, 2): whether the segment p-q crosses no blocked cell."""
        if len(qs) == 0:
            return np.zeros(0, dtype=bool)
        step = self.grid.resolution / 4
        lengths = np.hypot(*(qs - p).T)
        n = max(2, int(math.ceil(lengths.max() / step)) + 1)
        t = np.linspace(0.0, 1.0, n)
        samples = p + (qs - p)[:, None, :] * t[None, :, None]          # (m, n, 2)
        return self._free(samples).all(axis=1)

    def shortest(self, start: tuple[float, float], goal: tuple[float, float]) -> float:
        """Length (m) of the any-angle shortest footprint-safe path; inf when none."""
        s, g = np.asarray(start, float), np.asarray(goal, float)
        if self.visible(s, g[None])[0]:
            return float(np.hypot(*(g - s)))
        n = len(self.vertices)
        w = np.full((n + 2, n + 2), np.inf)
        w[:n, :n] = self._vv
        for k, p in ((n, s), (n + 1, g)):
            d = np.hypot(*(self.vertices - p).T)
            w[k, :n] = w[:n, k] = np.where(self.visible(p, self.vertices), d, np.inf)
        graph = csr_matrix(np.where(np.isfinite(w), w, 0.0))
        return float(dijkstra(graph, directed=False, indices=n)[n + 1])

    def reachable_cells(self, x: float, y: float) -> np.ndarray:
        """(k, 2) centres of the free C-space cells connected to (x, y): where the robot's
        centre can go from there."""
        labels, _ = ndimage.label(~self.blocked)
        g = self.grid
        col = int((x - g.origin_x) / g.resolution)
        row = int((y - g.origin_y) / g.resolution)
        rows, cols = np.nonzero(labels == labels[row, col])
        return np.stack([g.origin_x + (cols + 0.5) * g.resolution,
                         g.origin_y + (rows + 0.5) * g.resolution], axis=1)
