"""A seeded warehouse floor for the planner's scale benchmark: 100 m x 100 m at 0.05 m
(2000 x 2000 = 4 million cells).

Outer walls, a grid of rack blocks (double racks 1.2 m deep, 12-24 m long, in bays split by
3 m aisles and 4 m cross aisles), square pillars on a 10 m grid, and pallets dropped in the
aisles (0.8-1.6 m boxes) that block some aisles partly or wholly, so plans must detour.
Everything comes from one ``numpy.random.Generator(seed)``.
"""

from __future__ import annotations

import numpy as np

from common import grid as gridlib
from common.messages import OccupancyGrid

RESOLUTION_M = 0.05


def warehouse(seed: int = 0, size_m: float = 100.0) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    res = RESOLUTION_M
    n = int(round(size_m / res))
    occ = np.zeros((n, n), bool)

    def cells(m: float) -> int:
        return int(round(m / res))

    wall = cells(0.3)
    occ[:wall, :] = occ[-wall:, :] = occ[:, :wall] = occ[:, -wall:] = True
    margin = cells(4.0)
    rack_depth, aisle, cross = cells(1.2), cells(3.0), cells(4.0)
    row = margin
    while row + rack_depth < n - margin:
        col = margin
        while col < n - margin:
            length = cells(rng.uniform(12.0, 24.0))
            end = min(col + length, n - margin)
            if end - col > cells(2.0):
                occ[row:row + rack_depth, col:end] = True
            col = end + cross
        row += rack_depth + aisle
    pillar = cells(0.5)
    for r in range(cells(10.0), n - margin, cells(10.0)):
        for c in range(cells(10.0), n - margin, cells(10.0)):
            occ[r:r + pillar, c:c + pillar] = True
    for _ in range(400):
        r, c = rng.integers(margin, n - margin, 2)
        h, w = (cells(x) for x in rng.uniform(0.8, 1.6, 2))
        occ[r:r + h, c:c + w] = True
    return gridlib.make_grid(np.where(occ, gridlib.OCCUPIED, gridlib.FREE), res, 0.0, 0.0)


def far_pairs(blocked: np.ndarray, labels: np.ndarray, count: int, min_cells: int,
              seed: int = 1) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """`count` seeded (start, goal) cell pairs, both free and in one component, at least
    `min_cells` apart in a straight line."""
    rng = np.random.default_rng(seed)
    free = np.argwhere(~blocked)
    out: list[tuple[tuple[int, int], tuple[int, int]]] = []
    while len(out) < count:
        a, b = free[rng.integers(len(free), size=2)]
        if np.hypot(*(a - b)) < min_cells or labels[tuple(a)] != labels[tuple(b)]:
            continue
        out.append(((int(a[0]), int(a[1])), (int(b[0]), int(b[1]))))
    return out
