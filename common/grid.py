"""Occupancy-grid geometry: the one home for world <-> cell conversions.

Conventions (ARCHITECTURE.md): ``data[row, col]``, row 0 at ``origin_y``, column 0 at
``origin_x``; (origin_x, origin_y) is the world position of cell (0, 0)'s outer corner, so cell
(row, col) spans x in [origin_x + col*res, origin_x + (col+1)*res) and y likewise with row.
Values: -1 unknown, 0 free .. 100 occupied.
"""

from __future__ import annotations

import math

import numpy as np

from common.messages import OccupancyGrid

UNKNOWN = -1
FREE = 0
OCCUPIED = 100
OCCUPIED_THRESHOLD = 50
"""A cell whose value is at least this is treated as an obstacle by consumers of the grid."""


def world_to_cell(grid: OccupancyGrid, x: float, y: float) -> tuple[int, int]:
    """The (row, col) of the cell containing world point (x, y); may lie outside the grid."""
    col = math.floor((x - grid.origin_x) / grid.resolution)
    row = math.floor((y - grid.origin_y) / grid.resolution)
    return row, col


def cell_center(grid: OccupancyGrid, row: int | np.ndarray, col: int | np.ndarray
                ) -> tuple[float, float] | tuple[np.ndarray, np.ndarray]:
    """World (x, y) of the centre of cell (row, col); vectorised over numpy arrays."""
    x = grid.origin_x + (np.asarray(col) + 0.5) * grid.resolution
    y = grid.origin_y + (np.asarray(row) + 0.5) * grid.resolution
    if np.ndim(x) == 0:
        return float(x), float(y)
    return x, y


def in_bounds(grid: OccupancyGrid, row: int, col: int) -> bool:
    return 0 <= row < grid.height and 0 <= col < grid.width


def contains(grid: OccupancyGrid, x: float, y: float) -> bool:
    """Whether world point (x, y) lies on the grid."""
    return in_bounds(grid, *world_to_cell(grid, x, y))


def make_grid(data: np.ndarray, resolution: float, origin_x: float, origin_y: float,
              stamp: float = 0.0) -> OccupancyGrid:
    """Wrap an int8-compatible [height, width] array as an OccupancyGrid."""
    arr = np.ascontiguousarray(data, dtype=np.int8)
    return OccupancyGrid(stamp=stamp, resolution=float(resolution), origin_x=float(origin_x),
                         origin_y=float(origin_y), width=int(arr.shape[1]),
                         height=int(arr.shape[0]), data=arr)


def occupied_mask(grid: OccupancyGrid, unknown_is_occupied: bool = False) -> np.ndarray:
    """Boolean [height, width] array: True where the cell is an obstacle."""
    data = np.asarray(grid.data)
    mask = data >= OCCUPIED_THRESHOLD
    if unknown_is_occupied:
        mask |= data < 0
    return mask


def values_at(grid: OccupancyGrid, xs: np.ndarray, ys: np.ndarray,
              outside: int = UNKNOWN) -> np.ndarray:
    """The grid's values at world points (xs, ys), vectorised; `outside` where off the grid."""
    cols = np.floor((np.asarray(xs) - grid.origin_x) / grid.resolution).astype(np.int64)
    rows = np.floor((np.asarray(ys) - grid.origin_y) / grid.resolution).astype(np.int64)
    inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
    data = np.asarray(grid.data)
    vals = data[np.clip(rows, 0, grid.height - 1), np.clip(cols, 0, grid.width - 1)]
    return np.where(inside, vals, outside)


def cell_centers(grid: OccupancyGrid, rows: np.ndarray, cols: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """World (xs, ys) of the centres of cells (rows, cols), as arrays."""
    return (grid.origin_x + (np.asarray(cols) + 0.5) * grid.resolution,
            grid.origin_y + (np.asarray(rows) + 0.5) * grid.resolution)
