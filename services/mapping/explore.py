"""Frontier-based exploration, the pure part: frontiers, reachability, the next goal.

Yamauchi (1997), "A frontier-based approach for autonomous exploration", CIRA: a *frontier*
cell is a known-free cell with an unknown 4-neighbour (or on the grid's edge, beyond which
everything is unknown) and no occupied 8-neighbour: the unknown cells inside an obstacle, behind
its surface, are never seen, and a rim cell the grazing beams cleared must not make the
obstacle's inside look like unexplored space. Frontier cells closer than `CLUSTER_GAP_CELLS` are grouped into one
cluster (at long range the beams diverge and leave the frontier dotted), and clusters of fewer
than ``min_frontier_cells`` cells are ignored (obstacle corners, single unseen cells). The robot drives to the nearest reachable frontier, looks, and repeats.

*Reachable* is decided exactly as the planner decides it, on the configuration space the
planner searches (`common.gridops.build_cspace`: unknown cells are obstacles, obstacles inflated
by ``inflation_radius_m``) and its connected components; the robot's cell snaps to free space
within ``goal_tolerance_m`` as the planner's start does. A frontier cell itself always lies in the
inflated zone of the unknown cell beside it, so the goal for a cluster is a reachable cell
within ``approach_m`` (more than the inflation radius) of one of its cells. Among all such
cells the goal is the one nearest the robot along free space (8-connected wavefront, in
cells), excluding cells within ``revisit_radius_m`` of a goal already tried (so a frontier
that cannot be cleared from where the robot can stand is given up, not retried forever).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common import grid as gridlib
from common import gridops
from common.gridops import label_components
from common.messages import OccupancyGrid


CLUSTER_GAP_CELLS = 1.5
"""Frontier cells this close (centre to centre, in cells) belong to one cluster."""


@dataclass(frozen=True)
class ExploreParams:
    min_frontier_cells: int = 10
    """Frontier clusters with fewer cells (0.5 m of boundary at 0.05 m) are ignored."""
    approach_m: float = 0.3
    """A goal cell lies within this distance of a frontier cell (must exceed the planner's
    inflation radius, or no goal could ever be free)."""
    revisit_radius_m: float = 0.4
    """Cells this close to a goal already tried are not chosen again."""
    min_goal_distance_m: float = 0.5
    """Goals closer than this (along free space) to the robot are skipped."""


@dataclass(frozen=True)
class FrontierGoal:
    x: float
    y: float
    distance_m: float
    """Along free space, from the robot (8-connected steps times the cell size)."""
    cluster_cells: int
    """Size of the frontier cluster the goal looks at."""


def _centres(grid: OccupancyGrid, rows: np.ndarray, cols: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """`common.grid.cell_center` for arrays of cells (typed as arrays)."""
    xs, ys = gridlib.cell_center(grid, rows, cols)
    return np.atleast_1d(np.asarray(xs, dtype=float)), np.atleast_1d(np.asarray(ys, dtype=float))


def free_mask(grid: OccupancyGrid) -> np.ndarray:
    data = np.asarray(grid.data)
    return (data >= 0) & (data < gridlib.OCCUPIED_THRESHOLD)


def frontier_mask(grid: OccupancyGrid) -> np.ndarray:
    """Known-free cells with an unknown 4-neighbour (or on the grid's border) and no occupied
    cell among their 8 neighbours."""
    data = np.asarray(grid.data)
    unknown = np.pad(data < 0, 1, constant_values=True)
    near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    occ = np.pad(data >= gridlib.OCCUPIED_THRESHOLD, 1)
    h, w = data.shape
    by_obstacle = np.zeros((h, w), bool)
    for dr in range(3):
        for dc in range(3):
            by_obstacle |= occ[dr:dr + h, dc:dc + w]
    return free_mask(grid) & near & ~by_obstacle


def components(mask: np.ndarray) -> np.ndarray:
    """Components of a mask (labels 1.., 0 outside) under the planner's move rule (8-connected,
    no corner cutting), by `common.gridops.label_components`."""
    h, w = mask.shape
    blocked = np.ones((h + 2, w + 2), np.uint8)
    blocked[1:-1, 1:-1] = ~mask
    labels = label_components(blocked.ravel(), w + 2, True).reshape(h + 2, w + 2)[1:-1, 1:-1]
    return labels


def wavefront(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Steps (8-connected, every move 1) from `start` to each cell of `free`; inf elsewhere."""
    h, w = free.shape
    dist = np.full((h, w), np.inf)
    if not free[start]:
        return dist
    dist[start] = 0.0
    front = np.zeros((h, w), bool)
    front[start] = True
    seen = front.copy()
    step = 0
    while front.any():
        step += 1
        grown = front.copy()
        grown[1:, :] |= front[:-1, :]
        grown[:-1, :] |= front[1:, :]
        g2 = grown.copy()
        g2[:, 1:] |= grown[:, :-1]
        g2[:, :-1] |= grown[:, 1:]
        front = g2 & free & ~seen
        seen |= front
        dist[front] = step
    return dist


disc_dilate = gridops.dilate


class CSpaceConfig(gridops.CSpaceSpec, Protocol):
    """The planner settings the explorer shares (`services.planner.config.PlannerConfig` is
    one): the configuration space and the start's snap tolerance."""

    @property
    def goal_tolerance_m(self) -> float: ...


@dataclass(frozen=True)
class CSpaceDefaults(gridops.CSpaceParams):
    """The planner's defaults, for an explorer given no planner settings."""

    goal_tolerance_m: float = 0.2


class Explorer:
    """Chooses exploration goals on one map (build one per map received)."""

    def __init__(self, grid: OccupancyGrid, planner_config: CSpaceConfig | None = None,
                 params: ExploreParams | None = None) -> None:
        self.grid = grid
        self.params = p = params or ExploreParams()
        self.config = cfg = planner_config or CSpaceDefaults()
        self.cspace = gridops.build_cspace(grid, cfg)
        if p.approach_m <= cfg.inflation_m:
            raise ValueError(f"approach_m {p.approach_m} must exceed the planner's inflation "
                             f"radius {cfg.inflation_m}")
        self.frontier = frontier_mask(grid)
        # cluster on the frontier grown by a cell and a half: at long range the beams diverge
        # (1 degree is 6 cm at 3.5 m) and the frontier between them is a dotted line
        grown = components(disc_dilate(self.frontier, CLUSTER_GAP_CELLS))
        labels = np.where(self.frontier, grown, 0)
        sizes = np.bincount(labels.ravel(), minlength=int(grown.max()) + 1)
        sizes[0] = 0
        big = sizes >= p.min_frontier_cells
        self.labels = np.where(big[labels], labels, 0)
        self.cluster_sizes = sizes
        self.clusters = int(big.sum())

    def reachable(self, x: float, y: float) -> tuple[np.ndarray, tuple[int, int]] | None:
        """The configuration-space cells connected to the robot at (x, y), and its cell; None
        when the robot cannot be placed (as the planner would refuse to start there)."""
        if not gridlib.contains(self.grid, x, y):
            return None
        row, col, _moved, _near = self.cspace.nearest_free(x, y, self.config.goal_tolerance_m)
        if row < 0:
            return None
        h, w = self.cspace.blocked.shape
        lab = self.cspace.labels.reshape(h + 2, w + 2)[1:-1, 1:-1]
        return lab == lab[row, col], (row, col)

    def reachable_area_m2(self, x: float, y: float) -> float:
        found = self.reachable(x, y)
        if found is None:
            return 0.0
        return float(found[0].sum()) * self.grid.resolution ** 2

    def next_goal(self, x: float, y: float, tried: Sequence[tuple[float, float]] = ()
                  ) -> FrontierGoal | None:
        """The nearest reachable frontier goal from the robot at (x, y), or None."""
        p, g = self.params, self.grid
        if self.clusters == 0:
            return None
        found = self.reachable(x, y)
        if found is None:
            return None
        reach, start = found
        res = g.resolution
        near = disc_dilate(self.labels > 0, p.approach_m / res)
        cand = reach & near
        if tried:
            rr, cc = np.nonzero(cand)
            if len(rr):
                cx, cy = _centres(g, rr, cc)
                t = np.asarray(tried, dtype=float).reshape(-1, 2)
                d = np.hypot(cx[:, None] - t[None, :, 0], cy[:, None] - t[None, :, 1]).min(axis=1)
                cand[rr[d <= p.revisit_radius_m], cc[d <= p.revisit_radius_m]] = False
        if not cand.any():
            return None
        steps = wavefront(reach, start)
        dist_m = np.where(cand, steps * res, np.inf)
        dist_m[dist_m < p.min_goal_distance_m] = np.inf
        i = int(np.argmin(dist_m))
        if not math.isfinite(float(dist_m.flat[i])):
            return None
        row, col = divmod(i, g.width)
        gx, gy = gridlib.cell_center(g, row, col)
        # which cluster it looks at: the largest label within reach of the goal
        r0, r1 = max(0, row - 8), min(g.height, row + 9)
        c0, c1 = max(0, col - 8), min(g.width, col + 9)
        window = self.labels[r0:r1, c0:c1]
        lab = int(np.bincount(window[window > 0]).argmax()) if (window > 0).any() else 0
        return FrontierGoal(float(gx), float(gy), float(dist_m.flat[i]),
                            int(self.cluster_sizes[lab]) if lab else 0)

    def frontier_near(self, x: float, y: float, radius_m: float) -> bool:
        """Whether a (big enough) frontier cell lies within `radius_m` of (x, y)."""
        rows, cols = np.nonzero(self.labels > 0)
        if not len(rows):
            return False
        cx, cy = _centres(self.grid, rows, cols)
        return bool((np.hypot(cx - x, cy - y) <= radius_m).any())


def known_free_area_m2(grid: OccupancyGrid) -> float:
    """Area of the known-free cells (m^2)."""
    return float(free_mask(grid).sum()) * grid.resolution ** 2
