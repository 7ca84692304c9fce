"""A layered costmap: static + obstacle + inflation, updated incrementally per lidar scan.

Pure: numpy and numba kernels; no Zenoh, no threads, no clock. The planner node feeds it
(`Costmap.on_scan(scan, pose)`), publishes `Costmap.grid()` on ``<ns>/costmap``, and hands
`passable()` / `costs()` / `clearance_m` to the search. The layering follows Nav2's
``nav2_costmap_2d`` (Lu, Hershberger & Smart, "Layered costmaps for context-sensitive
navigation", IROS 2014):

1. **Static layer.** The map's cells: lethal where value >= 50, and where unknown (-1) unless
   ``unknown_is_free``: the planner's rule, so the planner's configuration space and this
   costmap's `passable` agree cell for cell.
2. **Obstacle layer.** Lidar returns marked lethal, in the map frame at the scan's pose. Every
   beam first *clears* the cells it crossed (the exact ray's cells, Amanatides & Woo's
   traversal rather than Bresenham's line between cell centres, so a beam at the same angle
   from the same place always crosses a cell it marked before; the return's own cell
   excluded; a no-return beam clears to
   ``raytrace_max_range_m``), then every return within ``obstacle_max_range_m`` is *marked*:
   so a person who walked away stops blocking once a beam passes where they stood. A return
   within ``static_match_cells`` of a mapped obstacle cell is that obstacle (range noise,
   pose error, a wall surface on a cell border) and is not marked, so the layer does not
   narrow every doorway by a cell.
   `clear()` empties the layer (the navigator's "clear costmap" recovery).
   **Footprint clearing** (``footprint_clearing_m``, Nav2's ``footprint_clearing_enabled``):
   every scan clears the marks within the inscribed radius of the robot's centre, so the
   robot never stands inside a mark's inscribed zone (the planner refuses such a start; Nav2's
   tolerates it). **Decay** (``persist_s`` > 0, issue 13): a mark seen again and again over
   ``confirm_s`` (a box, someone standing) is confirmed and forgotten ``persist_s`` after it
   was last seen; one seen in passing (each cell of a walker's near side is hit in a scan or
   two, and the cells it walked through lie in its own shadow when it walks towards the
   robot, where no beam clears them) is forgotten after ``transient_s``.
3. **Inflation layer.** With d(v) the distance from cell v's centre to the nearest lethal cell
   centre (static or obstacle), clipped at ``inflation_radius_m``, the cost is Nav2's::

       cost(v) = 100                                          d = 0        (lethal)
                 99                                           0 < d <= r_i (inscribed)
                 round(98 exp(-(d - r_i) / lambda))           r_i < d <= r_inf
                 0                                            d > r_inf

   with r_i = ``inscribed_radius_m`` (robot radius + safety margin: the configuration space,
   the planner's ``inflation_radius_m``), lambda = ``cost_decay_m`` (the planner's) and the
   reach r_inf = ``inflation_radius_m``. Unknown static cells not marked by the obstacle layer
   are published -1 (unless ``unknown_is_free``). `CostmapConfig.for_planner` takes r_i,
   lambda and the unknown rule from the planner's config, so the two agree.

**Incremental update.** d(v) is exact when it is at most r_inf, and it depends only on the
lethal cells within r_inf of v. When a scan flips cells of the combined lethal mask inside the
window W (their bounding box), only the cells within r_inf of W can change: the update runs the
exact Euclidean distance transform (Felzenszwalb & Huttenlocher 2012, the planner's kernel) on
W grown by 2 r_inf and writes back W grown by r_inf. A scan that changes nothing costs the ray
tracing only. The window is bounded by the lidar's reach (2 x 3.5 m + 4 r_inf across), not by
the map: bench/bench_costmap.py measures it on 400 x 400 and 2000 x 2000 maps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from common.config import require
from common.gridops import distance_transform
from common.grid import OCCUPIED_THRESHOLD, make_grid
from common.messages import LaserScan, OccupancyGrid
from services.planner.config import PlannerConfig

LETHAL = 100
INSCRIBED = 99
UNKNOWN = -1

Window = tuple[int, int, int, int]
"""(row0, col0, row1, col1), half-open: the cells of the cost grid that changed."""


@dataclass(frozen=True)
class CostmapConfig:
    """The layers' parameters; validated once (a profile's ``[planner.costmap]``)."""

    inscribed_radius_m: float = 0.155
    """Cells within this distance of a lethal cell are not passable (robot radius 0.105 m +
    safety margin 0.05 m: the planner's ``inflation_radius_m``)."""
    inflation_radius_m: float = 0.6
    """Reach of the decaying cost around lethal cells (beyond it the cost is 0)."""
    cost_decay_m: float = 0.2
    """Decay length of the cost beyond the inscribed radius: 98 exp(-(d - r_i) / decay)."""
    obstacle_max_range_m: float = 3.5
    """Returns farther than this are not marked (the LDS-01's range_max)."""
    raytrace_max_range_m: float = 3.5
    """Beams clear free space up to this far (no-return beams: this far exactly)."""
    unknown_is_free: bool = False
    """Whether unknown static cells are passable (the planner's ``unknown_is_free``)."""
    static_match_cells: float = 1.5
    """A return within this many cells of a mapped obstacle cell is that obstacle (seen through
    range noise, pose error or the map's rasterisation), not marked: 1.5 takes the 8 neighbours.
    0: mark every return."""
    persist_s: float = 0.0
    """A *confirmed* mark (module docstring: seen over at least ``confirm_s``) not seen again
    within this (scan stamps, sim time) is forgotten; 0: every mark is kept until a beam
    clears it (Nav2's obstacle layer), and ``transient_s`` is not used either."""
    transient_s: float = 1.0
    """With ``persist_s`` > 0: a mark seen over less than ``confirm_s`` (someone walking by:
    each cell of a walker's near side is hit in one or two scans) is forgotten once not seen
    for this long, or ``persist_s`` if that is shorter."""
    confirm_s: float = 0.6
    """A mark seen again and again (gaps under ``transient_s``) over this long is confirmed
    (a box, a person standing still): it lasts ``persist_s``. Three scan periods of the LDS-01."""
    footprint_clearing_m: float = 0.0
    """Every scan clears the marks within this of the robot's centre (Nav2's
    ``footprint_clearing_enabled``): what touches the robot is the collision monitor's, and
    the robot's own position never lies inside a mark's inscribed zone (the planner refuses a
    start there). 0: off; `for_planner` sets the inscribed radius."""

    def __post_init__(self) -> None:
        require(self.inscribed_radius_m >= 0.0, "costmap.inscribed_radius_m",
                f"must be >= 0, got {self.inscribed_radius_m}")
        require(self.inflation_radius_m >= self.inscribed_radius_m,
                "costmap.inflation_radius_m",
                f"must be >= inscribed_radius_m ({self.inscribed_radius_m}), got "
                f"{self.inflation_radius_m}")
        require(self.cost_decay_m > 0.0, "costmap.cost_decay_m",
                f"must be > 0, got {self.cost_decay_m}")
        require(self.obstacle_max_range_m > 0.0, "costmap.obstacle_max_range_m",
                f"must be > 0, got {self.obstacle_max_range_m}")
        require(self.raytrace_max_range_m > 0.0, "costmap.raytrace_max_range_m",
                f"must be > 0, got {self.raytrace_max_range_m}")
        require(self.static_match_cells >= 0.0, "costmap.static_match_cells",
                f"must be >= 0, got {self.static_match_cells}")
        for name in ("persist_s", "transient_s", "confirm_s", "footprint_clearing_m"):
            v = getattr(self, name)
            require(math.isfinite(v) and v >= 0.0, f"costmap.{name}", f"must be >= 0, got {v}")

    @classmethod
    def for_planner(cls, planner: PlannerConfig, inflation_radius_m: float = 0.6,
                    obstacle_max_range_m: float = 3.5, raytrace_max_range_m: float = 3.5,
                    persist_s: float = 0.0) -> CostmapConfig:
        """The costmap matching a PlannerConfig: its inflation radius as the inscribed radius,
        its cost decay and its unknown rule; the reach is at least the inscribed radius."""
        return cls(inscribed_radius_m=planner.inflation_m,
                   inflation_radius_m=max(inflation_radius_m, planner.inflation_m),
                   cost_decay_m=planner.cost_decay_m, obstacle_max_range_m=obstacle_max_range_m,
                   raytrace_max_range_m=raytrace_max_range_m,
                   unknown_is_free=planner.unknown_is_free, persist_s=persist_s,
                   footprint_clearing_m=planner.inflation_m)


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def _touch(bbox, r, c):
    if r < bbox[0]:
        bbox[0] = r
    if c < bbox[1]:
        bbox[1] = c
    if r + 1 > bbox[2]:
        bbox[2] = r + 1
    if c + 1 > bbox[3]:
        bbox[3] = c + 1


@njit(cache=True, nogil=True)
def _walk(obstacle, static_occ, x, y, ex, ey, final, bbox):
    """The cells the segment (x, y) -> (ex, ey) (cell units) crosses, its end cell excluded,
    by Amanatides & Woo's traversal ("A fast voxel traversal algorithm for ray tracing",
    Eurographics 1987): from the start cell, step into the x or the y neighbour whichever
    boundary the ray meets first (t_max), each boundary t_delta = 1 / |d| apart.

    First pass (``final`` False): obstacle cells on it become 2, "cleared by this scan".
    Final pass: the 2s left (not re-marked by a return) become 0; returns how many of them
    flipped the published cost (static occupied cells never count) and grows ``bbox``."""
    h, w = obstacle.shape
    c, r = int(math.floor(x)), int(math.floor(y))
    c1, r1 = int(math.floor(ex)), int(math.floor(ey))
    dx, dy = ex - x, ey - y
    sc = 1 if dx > 0 else -1
    sr = 1 if dy > 0 else -1
    t_dx = abs(1.0 / dx) if dx != 0.0 else np.inf
    t_dy = abs(1.0 / dy) if dy != 0.0 else np.inf
    t_x = ((c + 1 - x) if dx > 0 else (x - c)) * t_dx if dx != 0.0 else np.inf
    t_y = ((r + 1 - y) if dy > 0 else (y - r)) * t_dy if dy != 0.0 else np.inf
    changed = 0
    for _ in range(abs(c1 - c) + abs(r1 - r) + 2):
        if c == c1 and r == r1:
            break
        if 0 <= r < h and 0 <= c < w:
            v = obstacle[r, c]
            if not final and v == 1:
                obstacle[r, c] = 2
            elif final and v == 2:
                obstacle[r, c] = 0
                if static_occ[r, c] == 0:
                    changed += 1
                    _touch(bbox, r, c)
        if t_x < t_y:
            t_x += t_dx
            c += sc
        else:
            t_y += t_dy
            r += sr
    return changed


@njit(cache=True, nogil=True)
def trace_scan(obstacle, static_occ, explained, x, y, end_x, end_y, mark, bbox):
    """Clear along every beam, then mark its return; returns how many published cells flipped.

    ``obstacle`` (uint8 [h, w], 0 or 1) is updated in place; ``(x, y)`` is the scanner and
    ``end_x/end_y`` where each beam ends, in cell units (col + fraction, row + fraction);
    ``mark[i]`` whether beam i ended on a return. A cell is cleared when a beam crosses it (its
    end cell excluded) and no return of the same scan lands in it: neighbouring beams cross a
    return's cell near their ends (1 degree is 1.7 cm at 1 m, cells are 5 cm), so clearing is
    provisional until marking is done. Because the traversal follows the exact ray, a beam at
    the same angle from the same place always crosses the cell its earlier return marked. A
    return in an ``explained`` cell (next to a mapped obstacle: that obstacle, seen through
    range noise or pose error) is not marked. ``bbox`` [r0, c0, r1, c1] grows to the cells
    whose value changed. Cells off the grid are skipped.
    """
    h, w = obstacle.shape
    changed = 0
    n = end_x.shape[0]
    for i in range(n):
        _walk(obstacle, static_occ, x, y, end_x[i], end_y[i], False, bbox)
    for i in range(n):
        if mark[i]:
            c, r = int(math.floor(end_x[i])), int(math.floor(end_y[i]))
            if 0 <= r < h and 0 <= c < w and not explained[r, c]:
                v = obstacle[r, c]
                obstacle[r, c] = 1
                if v == 0 and static_occ[r, c] == 0:
                    changed += 1
                    _touch(bbox, r, c)
    for i in range(n):
        changed += _walk(obstacle, static_occ, x, y, end_x[i], end_y[i], True, bbox)
    return changed


def _costs_from_distance(d_cells: np.ndarray, res: float, cfg: CostmapConfig) -> np.ndarray:
    """The inflation cost (module docstring) of distances in cells; int8."""
    d_m = d_cells * res
    decay = np.rint(98.0 * np.exp(-(d_m - cfg.inscribed_radius_m) / cfg.cost_decay_m))
    out = np.where(d_m <= cfg.inflation_radius_m, decay, 0.0)
    out = np.where(d_m <= cfg.inscribed_radius_m, INSCRIBED, out)
    out = np.where(d_cells == 0.0, LETHAL, out)
    return out.astype(np.int8)


# --------------------------------------------------------------------------------------------
# The costmap
# --------------------------------------------------------------------------------------------

class Costmap:
    """Static + obstacle + inflation layers over one static map; see the module docstring.

    Views for the search (valid until the next update; do not write to them):
    `costs()` the published cost grid (int8), `passable()` where the robot's centre may stand,
    `clearance_m` the distance to the nearest lethal cell, clipped at ``inflation_radius_m``.
    """

    def __init__(self, static: OccupancyGrid, config: CostmapConfig | None = None) -> None:
        self.config = cfg = config or CostmapConfig()
        self.static = static
        self.resolution = res = static.resolution
        data = np.asarray(static.data)
        self.height, self.width = data.shape
        self.unknown = data < 0
        lethal = data >= OCCUPIED_THRESHOLD
        if not cfg.unknown_is_free:
            lethal = lethal | self.unknown
        self.static_lethal = lethal.astype(np.uint8)
        """Static layer: what counts as an obstacle on the map (the planner's rule)."""
        self._static_occupied = (data >= OCCUPIED_THRESHOLD).astype(np.uint8)
        """Cells whose published cost a mark cannot change (an unknown one it can: -1 -> 100)."""
        self._explained = distance_transform(self._static_occupied.astype(bool)) <= \
            cfg.static_match_cells
        """Cells where a return is the mapped obstacle beside it, not a new one."""
        self.obstacle = np.zeros(data.shape, np.uint8)
        self._seen_s = np.full(data.shape, -np.inf)
        """When each cell was last marked (scan stamp; `persist_s`)."""
        self._first_s = np.full(data.shape, np.inf)
        """When each cell's current run of sightings began (`confirm_s`; inf: none)."""
        self.reach_cells = int(math.ceil(cfg.inflation_radius_m / res)) + 1
        """How far (cells) a lethal cell's cost reaches: the incremental window's margin."""
        self._cap_cells = cfg.inflation_radius_m / res + 1.0
        self._clearance = np.empty(data.shape, np.float64)
        self._cost = np.empty(data.shape, np.int8)
        self._passable = np.empty(data.shape, bool)
        self.last_window: Window | None = None
        self._rebuild((0, 0, self.height, self.width))

    # -- views -----------------------------------------------------------------------------

    def costs(self) -> np.ndarray:
        """[h, w] int8: 0 free .. 99 inscribed, 100 lethal, -1 unknown."""
        return self._cost

    def passable(self) -> np.ndarray:
        """[h, w] bool: farther than the inscribed radius from every lethal cell (unknown cells
        are lethal unless ``unknown_is_free``): the planner's configuration space."""
        return self._passable

    @property
    def clearance_m(self) -> np.ndarray:
        """[h, w] m to the nearest lethal cell centre, clipped just above inflation_radius_m."""
        return self._clearance * self.resolution

    def clearance_m_in(self, window: Window) -> np.ndarray:
        """`clearance_m` over `window` (row0, col0, row1, col1) only: what a changed window
        costs, not the whole map's product."""
        r0, c0, r1, c1 = window
        return self._clearance[r0:r1, c0:c1] * self.resolution

    def lethal(self) -> np.ndarray:
        """[h, w] bool: static or obstacle lethal."""
        return (self.static_lethal | self.obstacle).astype(bool)

    def obstacle_mask(self) -> np.ndarray:
        """[h, w] bool: the obstacle layer alone (live returns), e.g. for a planner that
        builds its configuration space from the map plus an obstacle mask."""
        return self.obstacle.astype(bool)

    def grid(self, stamp: float = 0.0) -> OccupancyGrid:
        """The cost grid as an OccupancyGrid (a copy) for ``<ns>/costmap``."""
        s = self.static
        return make_grid(self._cost.copy(), s.resolution, s.origin_x, s.origin_y, stamp)

    # -- updates ---------------------------------------------------------------------------

    def on_scan(self, scan: LaserScan, pose: tuple[float, float, float]) -> Window | None:
        """Mark and clear with one scan taken at `pose` (map frame x, y, theta); returns the
        window of the cost grid that changed (None: nothing did)."""
        x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        n = len(ranges)
        angles = theta + scan.angle_min + scan.angle_increment * np.arange(n)
        cfg = self.config
        finite = np.isfinite(ranges) & (ranges >= scan.range_min)
        hit = finite & (ranges <= min(scan.range_max, cfg.obstacle_max_range_m))
        reach = np.where(finite, np.minimum(ranges, cfg.raytrace_max_range_m),
                         cfg.raytrace_max_range_m)
        # a beam longer than the raytrace range clears only that far and marks nothing
        hit &= ranges <= cfg.raytrace_max_range_m
        ex, ey = x + reach * np.cos(angles), y + reach * np.sin(angles)
        window = self.update(x, y, ex, ey, hit)
        window = _union(window, self.clear_footprint(x, y))
        if cfg.persist_s <= 0.0:
            self.last_window = window
            return window
        s, res, t = self.static, self.resolution, scan.stamp
        cols = np.floor((ex[hit] - s.origin_x) / res).astype(np.int64)
        rows = np.floor((ey[hit] - s.origin_y) / res).astype(np.int64)
        inside = (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)
        rows, cols = rows[inside], cols[inside]
        transient = min(cfg.transient_s, cfg.persist_s)
        fresh = self._seen_s[rows, cols] < t - transient   # a new run of sightings
        self._first_s[rows[fresh], cols[fresh]] = t
        self._seen_s[rows, cols] = t
        confirmed = self._seen_s - self._first_s >= cfg.confirm_s
        keep_s = np.where(confirmed, cfg.persist_s, transient)
        stale = (self.obstacle == 1) & (self._seen_s < t - keep_s) & \
            (self._static_occupied == 0)
        r, c = np.nonzero(stale)
        if len(r) == 0:
            self.last_window = window
            return window
        self.obstacle[r, c] = 0
        self._seen_s[r, c], self._first_s[r, c] = -np.inf, np.inf
        forgot = self._rebuild_around(int(r.min()), int(c.min()), int(r.max()) + 1,
                                      int(c.max()) + 1)
        window = _union(window, forgot)
        self.last_window = window
        return window

    def clear_footprint(self, x: float, y: float) -> Window | None:
        """Clear the marks within ``footprint_clearing_m`` of (x, y) (map frame); the changed
        window (None: nothing was marked there, or clearing is off)."""
        radius = self.config.footprint_clearing_m
        if radius <= 0.0:
            return None
        s, res = self.static, self.resolution
        col, row = (x - s.origin_x) / res, (y - s.origin_y) / res
        k = int(math.ceil(radius / res)) + 1
        r0, r1 = max(0, int(row) - k), min(self.height, int(row) + k + 1)
        c0, c1 = max(0, int(col) - k), min(self.width, int(col) + k + 1)
        if r0 >= r1 or c0 >= c1:
            return None
        rr, cc = np.mgrid[r0:r1, c0:c1]
        near = np.hypot(rr + 0.5 - row, cc + 0.5 - col) * res <= radius   # cell centres
        marked = near & (self.obstacle[r0:r1, c0:c1] == 1) & \
            (self._static_occupied[r0:r1, c0:c1] == 0)
        if not marked.any():
            return None
        self.obstacle[r0:r1, c0:c1][marked] = 0
        return self._rebuild_around(r0, c0, r1, c1)

    def update(self, x: float, y: float, end_x: np.ndarray, end_y: np.ndarray,
               mark: np.ndarray) -> Window | None:
        """Clear from (x, y) to each end point, mark the ends where `mark`; the changed window."""
        s, res = self.static, self.resolution
        ex = (np.asarray(end_x, dtype=np.float64) - s.origin_x) / res
        ey = (np.asarray(end_y, dtype=np.float64) - s.origin_y) / res
        bbox = np.array([self.height, self.width, 0, 0], np.int64)
        changed = trace_scan(self.obstacle, self._static_occupied, self._explained,
                             (x - s.origin_x) / res, (y - s.origin_y) / res, ex, ey,
                             np.asarray(mark, dtype=np.bool_), bbox)
        if changed == 0:
            self.last_window = None
            return None
        window = self._rebuild_around(int(bbox[0]), int(bbox[1]), int(bbox[2]), int(bbox[3]))
        self.last_window = window
        return window

    def clear(self) -> Window | None:
        """Empty the obstacle layer; the changed window (None when it was empty)."""
        rows, cols = np.nonzero(self.obstacle & (1 - self._static_occupied))
        self.obstacle[:] = 0
        if len(rows) == 0:
            return None
        window = self._rebuild_around(int(rows.min()), int(cols.min()), int(rows.max()) + 1,
                                      int(cols.max()) + 1)
        self.last_window = window
        return window

    def _rebuild_around(self, r0: int, c0: int, r1: int, c1: int) -> Window:
        """Rebuild round the changed cells [r0, r1) x [c0, c1): their box grown by the reach
        of a lethal cell's costs, within the grid; that window."""
        m = self.reach_cells
        window = (max(0, r0 - m), max(0, c0 - m), min(self.height, r1 + m),
                  min(self.width, c1 + m))
        self._rebuild(window)
        return window

    def _rebuild(self, window: Window) -> None:
        """Recompute distances, costs and passability inside `window` (module docstring)."""
        r0, c0, r1, c1 = window
        m = self.reach_cells
        a0, b0 = max(0, r0 - m), max(0, c0 - m)
        a1, b1 = min(self.height, r1 + m), min(self.width, c1 + m)
        lethal = (self.static_lethal[a0:a1, b0:b1] | self.obstacle[a0:a1, b0:b1]).astype(bool)
        d = distance_transform(lethal)[r0 - a0:r1 - a0, c0 - b0:c1 - b0]
        d = np.minimum(d, self._cap_cells)
        self._clearance[r0:r1, c0:c1] = d
        cost = _costs_from_distance(d, self.resolution, self.config)
        self._passable[r0:r1, c0:c1] = cost < INSCRIBED
        if not self.config.unknown_is_free:
            # unknown cells are lethal for the search, published unknown unless marked live
            cost[self.unknown[r0:r1, c0:c1] & (self.obstacle[r0:r1, c0:c1] == 0)] = UNKNOWN
        self._cost[r0:r1, c0:c1] = cost

    def carry_marks(self, old: Costmap) -> Window | None:
        """Take over the obstacle layer of `old` (the costmap of the previous map) by world
        coordinates; returns the window of this costmap that changed (None: nothing carried).

        Mapping republishes ``<ns>/map`` as it grows: the extent, the origin and even the
        resolution may change, so cells are matched through the world, not by index. A new
        cell is marked when its centre lies inside a marked old cell (same resolution: exactly
        one cell per mark, whatever the origins' offset); when the new map is coarser, the new
        cell holding an old mark's centre is marked too, so no mark is lost to rounding. Marks
        the new grid does not cover are dropped. **The new map's static cells win:** a mark on
        a cell the new map shows occupied, or beside one (``static_match_cells``: a return
        there would not be marked either), is the map's own obstacle now and is not carried.
        When each mark was last seen (``persist_s``) is carried with it.
        """
        rows, cols = np.nonzero(old.obstacle == 1)
        if len(rows) == 0:
            return None
        so, sn = old.static, self.static
        ro, rn = old.resolution, self.resolution
        # the old cells' squares, in new-cell units: [u0, u0 + k) x [v0, v0 + k)
        u0 = (so.origin_x + cols * ro - sn.origin_x) / rn
        v0 = (so.origin_y + rows * ro - sn.origin_y) / rn
        k = ro / rn
        span = int(math.ceil(k)) + 1
        off = np.arange(span)
        # new cell j has its centre j + 0.5 inside [u0, u0 + k): j in [ceil(u0 - 0.5), ...)
        j = np.ceil(u0 - 0.5).astype(np.int64)[:, None] + off[None, :]
        i = np.ceil(v0 - 0.5).astype(np.int64)[:, None] + off[None, :]
        ok_j = (j + 0.5 < u0[:, None] + k)
        ok_i = (i + 0.5 < v0[:, None] + k)
        ii = np.broadcast_to(i[:, :, None], (len(rows), span, span))
        jj = np.broadcast_to(j[:, None, :], (len(rows), span, span))
        ok = ok_i[:, :, None] & ok_j[:, None, :]
        src = np.broadcast_to(np.arange(len(rows))[:, None, None], ok.shape)
        new_r, new_c, which = ii[ok], jj[ok], src[ok]
        if k < 1.0:  # a coarser new map: also the cell holding each old centre
            new_r = np.concatenate((new_r, np.floor(v0 + 0.5 * k).astype(np.int64)))
            new_c = np.concatenate((new_c, np.floor(u0 + 0.5 * k).astype(np.int64)))
            which = np.concatenate((which, np.arange(len(rows))))
        inside = (new_r >= 0) & (new_r < self.height) & (new_c >= 0) & (new_c < self.width)
        new_r, new_c, which = new_r[inside], new_c[inside], which[inside]
        keep = (self._static_occupied[new_r, new_c] == 0) & ~self._explained[new_r, new_c]
        new_r, new_c, which = new_r[keep], new_c[keep], which[keep]
        if len(new_r) == 0:
            return None
        self.obstacle[new_r, new_c] = 1
        seen = old._seen_s[rows[which], cols[which]]
        np.maximum.at(self._seen_s, (new_r, new_c), seen)
        # and when its run of sightings began, so a confirmed mark stays confirmed (confirm_s)
        np.minimum.at(self._first_s, (new_r, new_c), old._first_s[rows[which], cols[which]])
        window = self._rebuild_around(int(new_r.min()), int(new_c.min()),
                                      int(new_r.max()) + 1, int(new_c.max()) + 1)
        self.last_window = window
        return window


def _union(a: Window | None, b: Window | None) -> Window | None:
    """The bounding window of two (None: nothing)."""
    if a is None or b is None:
        return a if b is None else b
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels on a tiny grid."""
    data = np.zeros((20, 20), np.int8)
    data[0, :] = 100
    cm = Costmap(make_grid(data, 0.05, 0.0, 0.0))
    cm.update(0.5, 0.5, np.array([0.9, 0.1]), np.array([0.5, 0.9]), np.array([True, False]))
    cm.clear()
