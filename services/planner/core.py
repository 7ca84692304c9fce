"""The planner's core: occupancy grid -> configuration space -> A*/Dijkstra -> world path.

Pure: numpy and the compiled kernels of the registered algorithms; no Zenoh, no threads, no
clock. Time enters only through the caller's stopwatch (``elapsed_s``) and cancel check, the
way Nav2's ``createPlan(start, goal, cancel_checker)`` gets them.

Pipeline (`Planner`, built once per map):

1. **Obstacles** (the costmap's layers). Static layer: cells of the map with value >= 50 are
   obstacles; unknown cells (-1) are obstacles too unless ``unknown_is_free``. Obstacle layer
   (optional, ``obstacles``): cells marked from live sensing, OR-ed in; or, as they change,
   the costmap's changed window taken in place (`Planner.apply_window`: the configuration
   space copied in the window, components relabelled on the next query, per-map tables
   replaced by a table-free search). `costmap_grid` renders the result, inflation included,
   as the OccupancyGrid of costs on ``<ns>/costmap``.
2. **Configuration space.** For a disc robot, the robot's centre may stand in a cell only if the
   cell centre is farther than the inflation radius (``inflation_radius_m``; by default the
   robot's footprint radius + ``safety_margin_m``, 0.105 + 0.05 m) from every obstacle cell
   centre. The clearance d(v) of each cell is an
   exact Euclidean distance transform (Felzenszwalb & Huttenlocher 2012), so inflation is
   ``blocked = d <= inflation`` (`common.gridops.build_cspace`, shared with mapping).
3. **Clearance cost** (optional, like Nav2's inflation layer): each move into a free cell v is
   charged ``step * (1 + p(v))`` with ``p(v) = cost_weight * exp(-(d(v) - inflation) /
   cost_decay_m)``, so paths keep away from walls where that is cheap. ``cost_weight = 0``
   (default) is the paper's pure shortest path.
4. **Goals and start.** A goal in a blocked cell snaps to the nearest free cell centre within
   ``goal_tolerance_m``, as in the paper; farther than that it is rejected with the reason (outside
   the map, inside an obstacle / the inflated zone / unknown space, and how far the nearest free
   cell is). The start (the robot) snaps likewise.
5. **Search.** The algorithm the request names, from the registry (`services.planner.registry`:
   "astar", "dijkstra", "jps", "jps_plus", and whatever other modules register), after a
   constant-time check that
   both cells lie in the same connected component (else `NoPath` at once). The time limit and
   the cancel check run here, between slices of the search, so every algorithm obeys them.
6. **Path.** Cell centres in world coordinates, the last one replaced by the goal itself (when it
   was not snapped), then greedy line-of-sight shortcutting that never touches a blocked cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from common import grid as gridlib
from common import gridops
from common.messages import HEURISTICS, OccupancyGrid, PlanFailureCause
from services.planner import costmap, registry
from services.planner import search
from services.planner.config import PlannerConfig

MAX_COORDINATE_M = 1e6
"""Start or goal farther than this from the origin (1000 km) is refused before any grid maths."""
SLICE_EXPANSIONS = 1 << 14
"""Nodes expanded between two checks of the time limit and the cancel request."""
TABLE_FREE_FALLBACK = "jps"
"""What runs instead of an algorithm with per-map tables (`jps_plus`, `jps_packed`: their
``prepare``) once the obstacle layer has changed the search grid: the same optimum under the
same move rule, with no table to rebuild (`Planner.apply_window`); "astar" when it cannot."""

DISCONNECTED = ("the goal lies in a region of free space not connected to the start (walls or "
                "the inflated zone separate them)")

Window = tuple[int, int, int, int]
"""(row0, col0, row1, col1), half-open: cells of the grid (the costmap's changed window)."""


# ------------------------------------------------------------------------------------------
# Typed failures: str(error) is the reason a user reads in NavStatus.
# ------------------------------------------------------------------------------------------

class PlanningError(Exception):
    """A plan that could not be made; ``str(err)`` says why, for a person to act on."""

    state = "rejected"
    """The NavStatus state this failure ends a goal with."""
    cause = PlanFailureCause.STATIC
    """`PlanFailureCause`: `Planner.plan` sets OBSTACLES when the static map alone would have
    served the request (the obstacle layer closes the way, or covers the start or goal)."""


class GoalOutsideMap(PlanningError):
    pass


class GoalInObstacle(PlanningError):
    pass


class StartOutsideMap(PlanningError):
    pass


class StartInObstacle(PlanningError):
    pass


class UnknownPlanner(PlanningError):
    """The request names an algorithm no module registered, or one the settings exclude."""


class UnknownHeuristic(PlanningError):
    pass


class BadCoordinates(PlanningError):
    """Start or goal not finite, or too far from the map to mean anything."""


class NoPath(PlanningError):
    state = "no_path"


class PlanTimeout(PlanningError):
    state = "no_path"
    cause = PlanFailureCause.UNKNOWN


class PlanCanceled(PlanningError):
    """The caller's cancel check fired (a newer goal preempted this one)."""

    state = "canceled"


# ------------------------------------------------------------------------------------------
# Results
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SearchResult:
    """A path between two cells: (row, col) of every cell, cost in cells, nodes expanded."""

    cells: np.ndarray
    cost_cells: float
    expanded: int
    touched: int = 0
    """Nodes generated, for the algorithms that count them (jps, jps_plus: jump points)."""


@dataclass(frozen=True)
class PlanResult:
    """A world path from the robot to the goal, with what the Path message reports."""

    poses: np.ndarray
    """[n, 2] world (x, y): the start cell's centre first, the goal (or its snap) last."""
    cells: np.ndarray
    """[m, 2] (row, col) of the grid path before shortcutting."""
    planner: str
    heuristic: str
    """The heuristic used; "none" for Dijkstra."""
    expanded: int
    length_m: float
    """Length of the `poses` polyline."""
    cost_m: float
    """Search cost of the grid path in metres (its length when cost_weight is 0)."""
    plan_ms: float
    """Time from the caller's stopwatch (0 when none was given)."""
    start_snap_m: float
    goal_snap_m: float


def polyline_length(points: np.ndarray) -> float:
    if len(points) < 2:
        return 0.0
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


def distance_to_polyline(points: np.ndarray, x: float, y: float) -> float:
    """Shortest distance from (x, y) to a polyline of [n, 2] points (a point when n == 1)."""
    p = np.asarray(points, dtype=float)
    if len(p) == 1:
        return float(math.hypot(x - p[0, 0], y - p[0, 1]))
    a, b = p[:-1], p[1:]
    ab = b - a
    denom = np.einsum("ij,ij->i", ab, ab)
    t = np.where(denom > 0, np.einsum("ij,ij->i", np.array([x, y]) - a, ab) /
                 np.where(denom > 0, denom, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[:, None] * ab
    return float(np.min(np.hypot(closest[:, 0] - x, closest[:, 1] - y)))


# ------------------------------------------------------------------------------------------
# The planner
# ------------------------------------------------------------------------------------------

class Planner:
    """A* / Dijkstra on the configuration space of one occupancy grid.

    Build once per map (the distance transforms, components and search workspace are computed
    here), then call `plan` per goal. Not thread-safe: one plan at a time per instance.
    """

    def __init__(self, grid: OccupancyGrid, config: PlannerConfig | None = None,
                 obstacles: np.ndarray | None = None) -> None:
        self.grid = grid
        self.config = cfg = config or PlannerConfig()
        data = np.asarray(grid.data)
        self.height, self.width = h, w = data.shape
        self.static = gridlib.occupied_mask(grid, unknown_is_occupied=not cfg.unknown_is_free)
        """Static layer: the map's obstacles (and unknown cells unless unknown_is_free)."""
        if obstacles is not None and obstacles.shape != (h, w):
            raise ValueError(f"obstacle layer of shape {obstacles.shape}: expected the map's "
                             f"{(h, w)}")
        self.live = (np.zeros((h, w), bool) if obstacles is None
                     else np.asarray(obstacles, bool))
        """Obstacle layer: cells marked from live sensing (none until that layer exists)."""
        self.cspace = cs = gridops.build_cspace(grid, cfg, obstacle=self.static | self.live)
        self.obstacle = cs.obstacle
        """Every obstacle cell: the static layer OR the obstacle layer (live sensing)."""
        self.clearance_m = cs.clearance_m
        """Distance from each cell centre to the nearest obstacle cell centre (m)."""
        self.blocked = cs.blocked
        """The configuration-space obstacles: obstacles grown by the inflation radius."""
        free = ~self.blocked
        self.has_free = bool(free.any())

        worst_cost = float(free.sum()) * search.SQRT2 * (1.0 + cfg.cost_weight)
        if worst_cost >= search.F_MAX_CELLS:
            raise ValueError(f"grid of {h} x {w} cells with cost_weight {cfg.cost_weight:g}: a "
                             f"path could cost up to {worst_cost:.3g} cells, more than the "
                             f"search key holds ({search.F_MAX_CELLS:.3g})")
        self._w2 = w + 2
        self._blocked_flat = cs.padded
        self.use_penalty = cfg.cost_weight > 0.0
        penalty = np.zeros((h + 2, w + 2), np.float64)
        if self.use_penalty:
            excess_m = np.maximum(self.clearance_m - cfg.inflation_m, 0.0)
            penalty[1:-1, 1:-1] = np.where(
                free, cfg.cost_weight * np.exp(-excess_m / cfg.cost_decay_m), 0.0)
        self.penalty = penalty[1:-1, 1:-1]
        self._penalty_flat = penalty.ravel()
        self._labels = cs.labels
        self.static_labels: np.ndarray | None = cs.labels if not self.live.any() else None
        """The components of the static map's C-space (padded, flat; 0 blocked), taken at
        intake before any live mark: whether the static map alone joins two cells. None when
        the Planner was built with marks (a rebuild carries its predecessor's)."""
        self._labels_stale = False
        """`apply_window` changed the grid since the labels were computed (relabel lazily)."""
        self.tables_stale = False
        """The obstacle layer changed the search grid since intake: per-map tables (the
        algorithms with ``prepare``) no longer hold, and `TABLE_FREE_FALLBACK` runs instead."""
        self._ws = search.make_workspace(self._blocked_flat.size)
        self.space = registry.SearchSpace(self._blocked_flat, self._penalty_flat,
                                          self.use_penalty, self._w2, cfg.connectivity == 8,
                                          self._ws)
        """What every registered search gets (its `cache` lives as long as this map)."""
        prepare = getattr(registry.get(cfg.algorithm).planner, "prepare", None)
        if prepare is not None and registry.get(cfg.algorithm).unsupported(
                cfg.cost_weight, cfg.connectivity, self.space.n_cells) is None:
            prepare(self.space)  # the default planner's per-map precomputation, at intake

    @property
    def free_distance_m(self) -> np.ndarray:
        """Distance from each cell centre to the nearest free cell centre (m), for reasons."""
        return self.cspace.free_distance_m

    def costmap_grid(self, stamp: float = 0.0) -> OccupancyGrid:
        """The costmap as an OccupancyGrid of costs, as Nav2 publishes its own.

        100 lethal (an obstacle cell of any layer), 99 inscribed (within the inflation radius:
        the robot's centre may not stand there), 98 .. 1 decaying with the clearance beyond it,
        ``round(98 * exp(-(d - inflation_radius_m) / cost_decay_m))``, 0 free, and -1 where the
        map is unknown (when unknown cells count as obstacles they are -1, not 100).
        """
        cfg = self.config
        excess_m = np.maximum(self.clearance_m - cfg.inflation_m, 0.0)
        cost = np.rint(98.0 * np.exp(-excess_m / cfg.cost_decay_m))
        data = np.where(self.blocked, 99, cost).astype(np.int8)
        data[self.obstacle] = 100
        unknown = np.asarray(self.grid.data) < 0
        if not cfg.unknown_is_free:
            data[unknown & ~self.live] = -1
        return OccupancyGrid(stamp=stamp, resolution=self.grid.resolution,
                             origin_x=self.grid.origin_x, origin_y=self.grid.origin_y,
                             width=self.width, height=self.height, data=data)

    # -- the obstacle layer, incrementally ------------------------------------------------------

    def apply_window(self, window: Window, passable: np.ndarray, live: np.ndarray,
                     clearance_m: np.ndarray) -> None:
        """Take the costmap's layers inside `window` into the search grid, in place.

        `passable`, `live` (obstacle-layer marks) and `clearance_m` are the costmap's values
        of the window's cells ([r1 - r0, c1 - c0]); the costmap's `passable` is this
        planner's configuration space cell for cell (same obstacles, same exact distance
        transform, same inflation rule; unit-tested), so outside the window nothing changed
        and inside it the copy is exact. What a plan then redoes is what is not local:

        * the connected components (a mark can cut one in two, a cleared one join two, far
          from the window): one linear pass over the map (`_relabel`), made by the first
          query whose search outlasts one slice (`search_cells`), so a short replan skips it;
        * per-map tables (jps_plus's jump table after dead-end pruning, jps_packed's nodes): a
          rebuild costs a full pass of their own (0.4-0.6 s on a 2000 x 2000 map) and would be
          stale again at the next scan, so they are dropped and a request for them runs
          `TABLE_FREE_FALLBACK` (the Path's ``planner`` says which ran) until the next map.

        Not with a clearance cost (``cost_weight > 0``): its penalty needs the exact distance
        beyond the costmap's reach, which a mark changes arbitrarily far away; such a planner
        is rebuilt whole (ValueError here).
        """
        if self.use_penalty:
            raise ValueError("apply_window: a clearance cost (cost_weight > 0) needs the whole "
                             "distance transform; rebuild the Planner instead")
        r0, c0, r1, c1 = window
        if not (0 <= r0 <= r1 <= self.height and 0 <= c0 <= c1 <= self.width):
            raise ValueError(f"window {window} is not inside the {self.height} x "
                             f"{self.width} grid")
        shape = (r1 - r0, c1 - c0)
        for name, a in (("passable", passable), ("live", live), ("clearance_m", clearance_m)):
            if a.shape != shape:
                raise ValueError(f"apply_window: {name} of shape {a.shape}, expected {shape}")
        if r1 == r0 or c1 == c0:
            return
        blocked = ~np.asarray(passable, bool)
        self.blocked[r0:r1, c0:c1] = blocked
        padded = self._blocked_flat.reshape(self.height + 2, self._w2)
        padded[r0 + 1:r1 + 1, c0 + 1:c1 + 1] = blocked
        self.live[r0:r1, c0:c1] = live
        self.obstacle[r0:r1, c0:c1] = self.static[r0:r1, c0:c1] | self.live[r0:r1, c0:c1]
        self.clearance_m[r0:r1, c0:c1] = clearance_m
        self.cspace._free_distance_m = None
        self._labels_stale = True
        if self.space.cache:
            self.space.cache.clear()
        self.tables_stale = True

    def _relabel(self) -> None:
        """The connected components of the current grid (after `apply_window`)."""
        if not self._labels_stale:
            return
        self._labels = gridops.label_components(self._blocked_flat, self._w2, True)
        self.cspace.labels = self._labels
        self.has_free = bool(self._labels.max() > 0)
        self._labels_stale = False

    def runs(self, name: str) -> str:
        """The algorithm that runs for a request naming `name`: `name` itself, or
        `TABLE_FREE_FALLBACK` for a table-based one once the grid changed (`apply_window`)."""
        if not self.tables_stale:
            return name
        try:
            algorithm = registry.get(name)
        except registry.UnknownPlanner:
            return name  # refused by `algorithm` with the registered names
        if getattr(algorithm.planner, "prepare", None) is None:
            return name
        for fallback in (TABLE_FREE_FALLBACK, "astar"):
            try:
                if registry.get(fallback).unsupported(self.config.cost_weight,
                                                      self.config.connectivity,
                                                      self.space.n_cells) is None:
                    return fallback
            except registry.UnknownPlanner:
                continue
        return name

    # -- cells ---------------------------------------------------------------------------------

    def _node(self, row: int, col: int) -> int:
        return (row + 1) * self._w2 + col + 1

    def algorithm(self, name: str) -> registry.Algorithm:
        """The registered algorithm `name`, if these settings allow it (`UnknownPlanner`)."""
        try:
            algorithm = registry.get(name)
        except registry.UnknownPlanner as exc:
            raise UnknownPlanner(f"{exc}: name one of those in the goal, or leave it out for "
                                 f"the default ({self.config.algorithm})") from None
        why = algorithm.unsupported(self.config.cost_weight, self.config.connectivity,
                                    self.space.n_cells)
        if why is not None:
            raise UnknownPlanner(why)
        return algorithm

    @staticmethod
    def heuristic_code(algorithm: registry.Algorithm, heuristic: str | None) -> int:
        """The kernel's heuristic code; h = 0 for an uninformed algorithm (`UnknownHeuristic`)."""
        if not algorithm.informed:
            return search.H_ZERO
        kind = search.HEURISTIC_CODES.get(heuristic or "", -1)
        if kind <= search.H_ZERO:
            raise UnknownHeuristic(f"unknown heuristic {heuristic!r} for {algorithm.name}: "
                                   f"expected one of {', '.join(HEURISTICS)}")
        return kind

    def search_cells(self, start_rc: tuple[int, int], goal_rc: tuple[int, int],
                     planner: str = "astar", heuristic: str = "diagonal", *,
                     elapsed_s: Callable[[], float] | None = None,
                     cancelled: Callable[[], bool] | None = None) -> SearchResult:
        """Search between two free cells (row, col); no snapping, no world coordinates.

        Raises `NoPath` when the goal is not reachable, `PlanTimeout` when ``elapsed_s()``
        passes ``time_limit_s`` between two slices of the search, `PlanCanceled` when
        ``cancelled()`` turns true. Cells must be in bounds and free (ValueError otherwise).
        """
        for name, (r, c) in (("start", start_rc), ("goal", goal_rc)):
            if not (0 <= r < self.height and 0 <= c < self.width):
                raise ValueError(f"{name} cell {(r, c)} is outside the {self.height} x "
                                 f"{self.width} grid")
            if self.blocked[r, c]:
                raise ValueError(f"{name} cell {(r, c)} is blocked")
        algorithm = self.algorithm(planner)
        kind = self.heuristic_code(algorithm, heuristic)
        s, g = self._node(*start_rc), self._node(*goal_rc)
        # The labels of a grid changed in place (apply_window) are recomputed only when the
        # search outlasts its first slice: a short plan never pays the full-map pass, a long
        # one (or a goal cut off by a new mark) pays it once, after one slice at most.
        checked = not self._labels_stale
        if checked and self._labels[s] != self._labels[g]:
            raise NoPath(DISCONNECTED)
        ws = self._ws
        impl = algorithm.planner
        resume = False
        ws["state"][search.S_TOUCHED] = 0
        try:
            while True:
                status, cells = impl.search(self.space, s, g, kind, SLICE_EXPANSIONS, resume)
                if status != search.RUNNING:
                    break
                resume = True
                if not checked:
                    self._relabel()
                    checked = True
                    if self._labels[s] != self._labels[g]:
                        raise NoPath(DISCONNECTED)
                if elapsed_s is not None and elapsed_s() > self.config.time_limit_s:
                    raise PlanTimeout(f"planning exceeded its time limit of "
                                      f"{self.config.time_limit_s:g} s after expanding "
                                      f"{int(ws['state'][search.S_EXPANDED])} cells")
                if cancelled is not None and cancelled():
                    raise PlanCanceled("planning was canceled")
        finally:
            impl.finish(self.space)
        expanded = int(ws["state"][search.S_EXPANDED])
        if status == search.EXHAUSTED:  # the labels agreed (cannot happen) or were not checked
            if not checked:
                self._relabel()
                raise NoPath(DISCONNECTED)
            raise NoPath(f"no path: the search exhausted {expanded} reachable cells")
        return SearchResult(cells=cells, cost_cells=float(ws["g"][g]), expanded=expanded,
                            touched=int(ws["state"][search.S_TOUCHED]))

    # -- world ---------------------------------------------------------------------------------

    def _bounds_text(self) -> str:
        g = self.grid
        return (f"x in [{g.origin_x:.2f}, {g.origin_x + g.width * g.resolution:.2f}], "
                f"y in [{g.origin_y:.2f}, {g.origin_y + g.height * g.resolution:.2f}] m")

    def snap(self, x: float, y: float, role: str = "goal") -> tuple[int, int, float]:
        """The free cell (row, col) for world point (x, y), and how far it moved (m).

        A point in a free cell keeps its cell (distance 0); a point in a blocked cell snaps to
        the nearest free cell centre within ``goal_tolerance_m``. Raises GoalOutsideMap /
        GoalInObstacle (StartOutsideMap / StartInObstacle when role is "start").
        """
        outside, inside = ((StartOutsideMap, StartInObstacle) if role == "start"
                           else (GoalOutsideMap, GoalInObstacle))
        what = "the robot" if role == "start" else "the goal"
        row, col = gridlib.world_to_cell(self.grid, x, y)
        if not gridlib.in_bounds(self.grid, row, col):
            raise outside(f"{what} ({x:.2f}, {y:.2f}) is outside the map ({self._bounds_text()})")
        tol = self.config.goal_tolerance_m
        r, c, moved, in_window = self.cspace.nearest_free(x, y, tol)
        if r >= 0:
            return r, c, moved
        value = int(self.grid.data[row, col])
        if value >= gridlib.OCCUPIED_THRESHOLD:
            why = "inside an obstacle (an occupied cell)"
        elif value < 0 and not self.config.unknown_is_free:
            why = "in unknown space (unknown cells are obstacles: planner.unknown_is_free)"
        else:
            why = (f"inside the inflated zone: {self.clearance_m[row, col]:.2f} m from an "
                   f"obstacle, closer than the inflation radius "
                   f"{self.config.inflation_m:.3f} m")
        self._relabel()  # has_free with it
        if not self.has_free:
            nearest = "the map has no free cell at all"
        else:
            nearest_m = in_window if math.isfinite(in_window) else float(
                self.cspace.free_distance_m[row, col])
            nearest = (f"the nearest free cell is {nearest_m:.2f} m away, beyond the goal "
                       f"tolerance of {tol:.2f} m")
        hint = ("move the robot or lower planner.inflation_radius_m" if role == "start"
                else "choose a goal in free space")
        raise inside(f"{what} ({x:.2f}, {y:.2f}) is {why}; {nearest}: {hint}")

    def _static_joins(self, a_rc: tuple[int, int], b_rc: tuple[int, int]) -> bool:
        """Whether the static map alone (its C-space at intake) has both cells free and in one
        component: a failure between them is the obstacle layer's doing."""
        if self.static_labels is None:
            return False
        if not all(gridlib.in_bounds(self.grid, r, c) for r, c in (a_rc, b_rc)):
            return False
        first = int(self.static_labels[self._node(*a_rc)])
        return first > 0 and first == int(self.static_labels[self._node(*b_rc)])

    def plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float],
             planner: str | None = None, heuristic: str | None = None, *,
             elapsed_s: Callable[[], float] | None = None,
             cancelled: Callable[[], bool] | None = None) -> PlanResult:
        """Plan from the robot's position to a goal, both in world metres.

        ``elapsed_s`` is the caller's stopwatch (seconds since planning began): with it the
        plan obeys ``time_limit_s`` (PlanTimeout) and reports ``plan_ms``. ``cancelled`` is
        polled between search slices (PlanCanceled). Other failures: UnknownPlanner,
        UnknownHeuristic, BadCoordinates, GoalOutsideMap, GoalInObstacle, StartOutsideMap,
        StartInObstacle, NoPath; all are PlanningError.
        """
        planner = self.runs(planner or self.config.algorithm)
        algorithm = self.algorithm(planner)
        heuristic = heuristic or self.config.heuristic
        self.heuristic_code(algorithm, heuristic)
        heuristic = heuristic if algorithm.informed else "none"
        gx, gy = float(goal_xy[0]), float(goal_xy[1])
        sx, sy = float(start_xy[0]), float(start_xy[1])
        for what, x, y in (("goal", gx, gy), ("start", sx, sy)):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise BadCoordinates(f"the {what} ({x}, {y}) is not finite: send numbers")
            if max(abs(x), abs(y)) > MAX_COORDINATE_M:
                raise BadCoordinates(f"the {what} ({x:.3g}, {y:.3g}) is more than "
                                     f"{MAX_COORDINATE_M:.0e} m from the origin: not a place "
                                     f"on any map ({self._bounds_text()})")
        # the cells a failure is judged by on the static map: the points', then the snapped
        ends = {"start": gridlib.world_to_cell(self.grid, sx, sy),
                "goal": gridlib.world_to_cell(self.grid, gx, gy)}
        try:
            goal_r, goal_c, goal_snap = self.snap(gx, gy, "goal")
            ends["goal"] = (goal_r, goal_c)
            start_r, start_c, start_snap = self.snap(sx, sy, "start")
            ends["start"] = (start_r, start_c)
            found = self.search_cells((start_r, start_c), (goal_r, goal_c), planner,
                                      heuristic, elapsed_s=elapsed_s, cancelled=cancelled)
        except (GoalInObstacle, StartInObstacle, NoPath) as exc:
            if self._static_joins(ends["start"], ends["goal"]):
                exc.cause = PlanFailureCause.OBSTACLES
            raise
        res = self.grid.resolution
        # Points in padded cell units (cell (r, c) spans [c+1, c+2) x [r+1, r+2)).
        px = found.cells[:, 1].astype(np.float64) + 1.5
        py = found.cells[:, 0].astype(np.float64) + 1.5
        if goal_snap == 0.0:
            px[-1] = (gx - self.grid.origin_x) / res + 1.0
            py[-1] = (gy - self.grid.origin_y) / res + 1.0
        if self.config.shortcut and len(px) > 2:
            keep = search.shortcut(self._blocked_flat, self._penalty_flat, self.use_penalty,
                              self._w2, px, py)
            px, py = px[keep], py[keep]
        poses = np.stack([self.grid.origin_x + (px - 1.0) * res,
                          self.grid.origin_y + (py - 1.0) * res], axis=1)
        if goal_snap == 0.0:
            poses[-1] = (gx, gy)  # exactly, not through cell units and back
        if len(poses) == 1:  # start and goal share a cell: a path still goes start -> goal
            poses = np.vstack([poses, poses])
            cx, cy = gridlib.cell_center(self.grid, start_r, start_c)
            poses[0] = (cx, cy)
        plan_ms = elapsed_s() * 1e3 if elapsed_s is not None else 0.0
        return PlanResult(poses=poses, cells=found.cells, planner=planner,
                          heuristic=heuristic,
                          expanded=found.expanded, length_m=polyline_length(poses),
                          cost_m=found.cost_cells * res, plan_ms=plan_ms,
                          start_snap_m=start_snap, goal_snap_m=goal_snap)


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel on a tiny grid, the search's and the
    obstacle layer's (a first scan loading them took the planner's executor for 10 s at load
    18, and three plan requests of a goal timed out); returns the cost."""
    costmap.warm_up()
    data = np.zeros((12, 12), np.int8)
    data[5, 2:9] = 100
    data[0, :] = -1
    grid = gridlib.make_grid(data, 0.05, 0.0, 0.0)
    for weight in (0.0, 1.0):
        p = Planner(grid, PlannerConfig(cost_weight=weight, inflation_radius_m=0.05))
        for name, algorithm in registry.algorithms().items():
            if algorithm.unsupported(weight, 8) is None:
                result = p.plan((0.1, 0.1), (0.5, 0.5), name, "diagonal")
    return result.cost_m
