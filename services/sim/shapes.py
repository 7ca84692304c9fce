"""Static world geometry: convex polygons and circles, their rasterisation onto an occupancy
grid, and the reverse (occupied cells merged into a few axis-aligned boxes).

Rasterisation rule: a cell is occupied when the obstacle overlaps the cell's open interior.
For a convex polygon P and the square cell S of half-size h centred at c this is
``c in int(P (+) S)``, the Minkowski sum of P and the square, itself the convex hull of P's
vertices shifted by the four corners (+-h, +-h); for a circle of radius r it is
``dist(centre, S) < r``. Cells that only touch an obstacle's edge stay free, so a box aligned to
the grid occupies exactly the cells it covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.grid import FREE, OCCUPIED, make_grid
from common.messages import OccupancyGrid

_EPS_FRACTION = 1e-6
"""Cells are shrunk by this fraction of a cell, so an edge exactly on a cell border is outside."""


@dataclass(frozen=True)
class Polygon:
    """A convex polygon, vertices counter-clockwise, shape [n, 2] (n >= 3)."""

    points: np.ndarray

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        p = self.points
        return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Edge start and end points, each [n, 2]."""
        return self.points, np.roll(self.points, -1, axis=0)


@dataclass(frozen=True)
class Circle:
    x: float
    y: float
    radius_m: float

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        r = self.radius_m
        return self.x - r, self.y - r, self.x + r, self.y + r


class GeometryError(ValueError):
    """A shape that is not usable (degenerate, non-convex, not finite)."""


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain: the hull of 2D points, counter-clockwise, no collinear points."""
    pts = sorted(set(map(tuple, np.asarray(points, dtype=float).tolist())))
    if len(pts) <= 2:
        return np.array(pts, dtype=float)

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def make_polygon(points: np.ndarray | list, where: str = "polygon") -> Polygon:
    """A convex polygon from its vertices in either order; non-convex input is an error."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3 or not np.isfinite(pts).all():
        raise GeometryError(f"{where}: needs at least 3 finite [x, y] points")
    hull = convex_hull(pts)
    if len(hull) < 3:
        raise GeometryError(f"{where}: points are collinear")
    area = 0.5 * float(np.sum(hull[:, 0] * np.roll(hull[:, 1], -1)
                              - np.roll(hull[:, 0], -1) * hull[:, 1]))
    if area < 1e-8:
        raise GeometryError(f"{where}: has no area")
    if len(hull) != len(np.unique(pts, axis=0)):
        raise GeometryError(f"{where}: is not convex (split it into convex parts)")
    return Polygon(hull)


def box(cx: float, cy: float, width_m: float, height_m: float, yaw_rad: float = 0.0) -> Polygon:
    """A rectangle centred at (cx, cy), `width_m` along its x axis, rotated by `yaw_rad`."""
    hw, hh = width_m / 2.0, height_m / 2.0
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    local = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
    rot = np.array([[c, -s], [s, c]])
    return make_polygon(local @ rot.T + [cx, cy], "box")


def wall_segment(x0: float, y0: float, x1: float, y1: float, thickness_m: float) -> Polygon:
    """A straight wall from (x0, y0) to (x1, y1) as a rectangle `thickness_m` thick, extended by
    half the thickness at both ends (square caps) so consecutive segments close their corner."""
    length = math.hypot(x1 - x0, y1 - y0)
    if length <= 0:
        raise GeometryError(f"wall segment ({x0}, {y0})-({x1}, {y1}) has zero length")
    return box((x0 + x1) / 2, (y0 + y1) / 2, length + thickness_m, thickness_m,
               math.atan2(y1 - y0, x1 - x0))


# --------------------------------------------------------------------------------------------
# Rasterisation
# --------------------------------------------------------------------------------------------

def _cell_window(grid: OccupancyGrid, bbox: tuple[float, float, float, float]
                 ) -> tuple[slice, slice, np.ndarray, np.ndarray] | None:
    res = grid.resolution
    c0 = max(int(math.floor((bbox[0] - grid.origin_x) / res)) - 1, 0)
    r0 = max(int(math.floor((bbox[1] - grid.origin_y) / res)) - 1, 0)
    c1 = min(int(math.ceil((bbox[2] - grid.origin_x) / res)) + 1, grid.width)
    r1 = min(int(math.ceil((bbox[3] - grid.origin_y) / res)) + 1, grid.height)
    if c0 >= c1 or r0 >= r1:
        return None
    xs = grid.origin_x + (np.arange(c0, c1) + 0.5) * res
    ys = grid.origin_y + (np.arange(r0, r1) + 0.5) * res
    cx, cy = np.meshgrid(xs, ys)
    return slice(r0, r1), slice(c0, c1), cx, cy


def polygon_cells(grid: OccupancyGrid, poly: Polygon) -> tuple[slice, slice, np.ndarray] | None:
    """(rows, cols, mask): the cells of `grid` whose interior overlaps convex `poly`."""
    win = _cell_window(grid, poly.bbox)
    if win is None:
        return None
    rows, cols, cx, cy = win
    h = grid.resolution * (0.5 - _EPS_FRACTION)
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    grown = convex_hull((poly.points[:, None, :] + corners[None, :, :]).reshape(-1, 2))
    a, b = grown, np.roll(grown, -1, axis=0)
    inside = np.ones(cx.shape, dtype=bool)
    for (ax, ay), (bx, by) in zip(a, b):
        inside &= (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) > 0.0
    return rows, cols, inside


def circle_cells(grid: OccupancyGrid, circle: Circle) -> tuple[slice, slice, np.ndarray] | None:
    win = _cell_window(grid, circle.bbox)
    if win is None:
        return None
    rows, cols, cx, cy = win
    h = grid.resolution * (0.5 - _EPS_FRACTION)
    dx = np.maximum(np.abs(cx - circle.x) - h, 0.0)
    dy = np.maximum(np.abs(cy - circle.y) - h, 0.0)
    return rows, cols, dx * dx + dy * dy < circle.radius_m ** 2


def rasterise(grid: OccupancyGrid, polygons: tuple[Polygon, ...] | list[Polygon],
              circles: tuple[Circle, ...] | list[Circle]) -> OccupancyGrid:
    """A copy of `grid` with every obstacle's cells set to occupied (100)."""
    data = np.array(grid.data, dtype=np.int8, copy=True)
    for shape in list(polygons) + list(circles):
        found = (polygon_cells(grid, shape) if isinstance(shape, Polygon)
                 else circle_cells(grid, shape))
        if found is not None:
            rows, cols, mask = found
            data[rows, cols][mask] = OCCUPIED
    return make_grid(data, grid.resolution, grid.origin_x, grid.origin_y, grid.stamp)


def empty_grid(origin_x: float, origin_y: float, width: int, height: int,
               resolution: float) -> OccupancyGrid:
    return make_grid(np.full((height, width), FREE, dtype=np.int8), resolution, origin_x, origin_y)


# --------------------------------------------------------------------------------------------
# Occupied cells -> boxes
# --------------------------------------------------------------------------------------------

def merge_cells_into_boxes(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the True cells of a [rows, cols] mask with disjoint axis-aligned rectangles
    (row0, col0, rows, cols): greedy, each row's runs extended downward while the run below is
    fully occupied and unused. Exact cover; typically a few times fewer shapes than runs."""
    mask = np.asarray(mask, dtype=bool)
    used = np.zeros_like(mask)
    boxes = []
    n_rows, n_cols = mask.shape
    for r in range(n_rows):
        free = mask[r] & ~used[r]
        if not free.any():
            continue
        padded = np.concatenate([[False], free, [False]])
        edges = np.flatnonzero(padded[1:] != padded[:-1])
        for c0, c1 in zip(edges[0::2], edges[1::2]):
            h = 1
            while r + h < n_rows and mask[r + h, c0:c1].all() and not used[r + h, c0:c1].any():
                h += 1
            used[r:r + h, c0:c1] = True
            boxes.append((r, int(c0), h, int(c1 - c0)))
    return boxes


def grid_boxes(grid: OccupancyGrid, mask: np.ndarray) -> list[Polygon]:
    """The `mask` cells of `grid` as world-frame box polygons (for static physics shapes)."""
    res = grid.resolution
    out = []
    for r, c, h, w in merge_cells_into_boxes(mask):
        x0, y0 = grid.origin_x + c * res, grid.origin_y + r * res
        out.append(Polygon(np.array([[x0, y0], [x0 + w * res, y0], [x0 + w * res, y0 + h * res],
                                     [x0, y0 + h * res]])))
    return out


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Binary dilation of a mask by a disc of `radius_cells` (cells within that distance)."""
    mask = np.asarray(mask, dtype=bool)
    k = int(math.floor(radius_cells))
    out = mask.copy()
    n_rows, n_cols = mask.shape
    for dr in range(-k, k + 1):
        for dc in range(-k, k + 1):
            if (dr or dc) and dr * dr + dc * dc <= radius_cells * radius_cells:
                src = mask[max(0, -dr):n_rows - max(0, dr), max(0, -dc):n_cols - max(0, dc)]
                out[max(0, dr):n_rows - max(0, -dr) or None,
                    max(0, dc):n_cols - max(0, -dc) or None] |= src
    return out
