"""How good a built map is, against a ground-truth grid (the sim's rasterised world).

Used by the mapping tests and the mapping benchmark alike, so the figures they report are one
definition:

* **agreement**: of the cells known in the built map (and known in the truth), the fraction
  whose class (occupied: value >= 50, else free) matches the truth at the cell's centre;
* **reachable known fraction**: of the cells the robot's centre can reach in the true world (the
  planner's configuration-space component of the spawn), the fraction known free in the map.
"""

from __future__ import annotations

import numpy as np

from common.grid import OCCUPIED_THRESHOLD, UNKNOWN, cell_centers, values_at
from common.messages import OccupancyGrid
from services.mapping.explore import Explorer


def agreement(truth: OccupancyGrid, grid: OccupancyGrid) -> tuple[float, int]:
    """(fraction of agreeing cells, number of cells compared)."""
    rows, cols = np.nonzero(np.asarray(grid.data) >= 0)
    xs, ys = cell_centers(grid, rows, cols)
    tv = values_at(truth, xs, ys, outside=0)  # off the true world's grid is open space
    known = tv >= 0
    mine = np.asarray(grid.data)[rows, cols][known] >= OCCUPIED_THRESHOLD
    n = int(known.sum())
    if n == 0:
        return float("nan"), 0
    return float((mine == (tv[known] >= OCCUPIED_THRESHOLD)).mean()), n


def reachable_known_fraction(truth: OccupancyGrid, grid: OccupancyGrid,
                             spawn_xy: tuple[float, float]) -> float:
    """Fraction of the truly reachable cells that `grid` knows as free."""
    found = Explorer(truth).reachable(spawn_xy[0], spawn_xy[1])
    if found is None:
        return float("nan")
    rows, cols = np.nonzero(found[0])
    xs, ys = cell_centers(truth, rows, cols)
    v = values_at(grid, xs, ys, outside=UNKNOWN)
    return float(((v >= 0) & (v < OCCUPIED_THRESHOLD)).mean())
