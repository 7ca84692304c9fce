"""Worlds: the TOML world format, ROS map_server maps as worlds, and the spawn/landmark rules.

A world is static geometry (convex polygons and circles), a set of point landmarks, a spawn
pose, and how its occupancy grid is laid out. docs/worlds.md documents the TOML format; in
short::

    name = "house"
    spawn = [x, y, theta]
    map = "arena.yaml"                  # optional: a map_server map as the base geometry
    [grid]                              # optional: the published map's extent and cell size
    resolution_m = 0.05
    origin = [x, y]
    size_m = [w, h]
    [[walls]]    points = [[x, y], ...], thickness_m = 0.1, closed = false
    [[boxes]]    center = [x, y], size = [w, h], yaw_rad = 0.0
    [[circles]]  center = [x, y], radius_m = 0.15
    [[polygons]] points = [[x, y], ...]          # convex
    [[landmarks]] at = [x, y], id = 3            # id optional (next free integer)

A map_server map (alone with ``--map``, or as a TOML world's ``map``) becomes geometry by
merging its occupied cells into boxes (`shapes.grid_boxes`); unknown cells are not obstacles
(the robot cannot reach them through the walls that bound a real map).

Rules used where a world does not say (`default_spawn`, `default_landmarks`), deterministic:

* spawn: the free cell nearest the world origin (0, 0) whose centre is at least
  `SPAWN_CLEARANCE_M` from every occupied or unknown cell, heading 0;
* landmarks: one per node of a square lattice of pitch `LANDMARK_SPACING_M` anchored at the
  world origin, each snapped to the nearest free cell with `LANDMARK_CLEARANCE_M` of clearance
  within half a pitch (nodes with none are skipped); ids 0, 1, ... in row-major order (rows by
  increasing y, then x).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from common.geometry import Pose
from common.grid import OCCUPIED_THRESHOLD, cell_center
from common.map_io import MapFormatError, load_map_yaml
from common.messages import OccupancyGrid
from services.sim.actors import (DEFAULT_YIELD_DISTANCE_M, MODES, RADIUS_RANGE_M,
                                 SPEED_RANGE_MPS, ActorSpec)
from services.sim.shapes import (Circle, GeometryError, Polygon, box, dilate,
                                 empty_grid, grid_boxes, make_polygon, rasterise, wall_segment)

WORLDS_DIR = Path(__file__).resolve().parents[2] / "launch" / "worlds"
DEFAULT_WORLD = "turtlebot3_world"
DEFAULT_RESOLUTION_M = 0.05
GRID_MARGIN_M = 0.5
SPAWN_CLEARANCE_M = 0.3
LANDMARK_SPACING_M = 2.0
LANDMARK_CLEARANCE_M = 0.25


class WorldError(ValueError):
    """A world that cannot be loaded; the text names the file and the key."""


@dataclass(frozen=True)
class LandmarkSpec:
    id: int
    x: float
    y: float


@dataclass(frozen=True)
class GridSpec:
    origin_x: float
    origin_y: float
    width: int
    height: int
    resolution: float


@dataclass(frozen=True)
class World:
    name: str
    polygons: tuple[Polygon, ...]
    circles: tuple[Circle, ...]
    landmarks: tuple[LandmarkSpec, ...]
    spawn: Pose
    base_map: OccupancyGrid | None = None
    """The map_server map the geometry came from (its unknown cells are kept in the output)."""
    grid: GridSpec | None = None
    """The published map's layout when the world fixes it."""
    source: str = ""
    map_box_count: int = 0
    """How many of the leading polygons are the base map's occupied cells merged into boxes."""
    unmapped_polygons: tuple[Polygon, ...] = ()
    """Static obstacles the published map does not show (``[[unmapped]]``); physics and lidar
    see them."""
    unmapped_circles: tuple[Circle, ...] = ()
    actors: tuple[ActorSpec, ...] = ()
    """Moving discs (``[[actors]]``, services/sim/actors.py)."""

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over every shape."""
        boxes = [p.bbox for p in self.polygons] + [c.bbox for c in self.circles]
        if not boxes:
            return -1.0, -1.0, 1.0, 1.0
        b = np.array(boxes)
        return float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max())

    def occupancy_grid(self, resolution_m: float | None = None) -> OccupancyGrid:
        """The world rasterised: every obstacle's cells occupied (100), the rest free (0), and
        a base map's unknown cells kept unknown.

        Layout: a base map's own grid; else the world's [grid]; else the shapes' bounding box
        plus `GRID_MARGIN_M`, snapped to whole cells. `resolution_m` overrides the cell size
        (not for a base map, whose cells are the data).
        """
        if self.base_map is not None:
            extra = self.polygons[self.map_box_count:]
            return rasterise(self.base_map, extra, self.circles)
        if self.grid is not None and resolution_m is None:
            g = self.grid
            base = empty_grid(g.origin_x, g.origin_y, g.width, g.height, g.resolution)
        else:
            res = resolution_m or (self.grid.resolution if self.grid else DEFAULT_RESOLUTION_M)
            if self.grid is not None:
                g = self.grid
                x0, y0 = g.origin_x, g.origin_y
                x1, y1 = x0 + g.width * g.resolution, y0 + g.height * g.resolution
            else:
                xmin, ymin, xmax, ymax = self.bounds()
                x0 = math.floor((xmin - GRID_MARGIN_M) / res) * res
                y0 = math.floor((ymin - GRID_MARGIN_M) / res) * res
                x1, y1 = xmax + GRID_MARGIN_M, ymax + GRID_MARGIN_M
            width = int(math.ceil((x1 - x0) / res - 1e-9))
            height = int(math.ceil((y1 - y0) / res - 1e-9))
            base = empty_grid(x0, y0, width, height, res)
        return rasterise(base, self.polygons, self.circles)



# --------------------------------------------------------------------------------------------
# Rules for what a world does not say
# --------------------------------------------------------------------------------------------

def _centres(grid: OccupancyGrid, rows: np.ndarray, cols: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = cell_center(grid, rows, cols)
    return np.atleast_1d(np.asarray(xs, dtype=float)), np.atleast_1d(np.asarray(ys, dtype=float))


def _clear_cells(grid: OccupancyGrid, clearance_m: float) -> np.ndarray:
    """Free cells whose centre is at least `clearance_m` from any occupied or unknown cell."""
    data = np.asarray(grid.data)
    blocked = (data >= OCCUPIED_THRESHOLD) | (data < 0)
    # a blocked cell's nearest point is within half a cell (diagonal) of its centre
    near = dilate(blocked, clearance_m / grid.resolution + 0.5)
    return (data >= 0) & (data < OCCUPIED_THRESHOLD) & ~near


def default_spawn(grid: OccupancyGrid) -> Pose:
    """The free cell nearest the world origin with SPAWN_CLEARANCE_M clearance, heading 0."""
    ok = _clear_cells(grid, SPAWN_CLEARANCE_M)
    rows, cols = np.nonzero(ok)
    if len(rows) == 0:
        raise WorldError("the map has no free cell with "
                         f"{SPAWN_CLEARANCE_M} m clearance for the robot to spawn in")
    xs, ys = _centres(grid, rows, cols)
    i = int(np.argmin(np.hypot(xs, ys) + 1e-9 * (rows * grid.width + cols)))
    return float(xs[i]), float(ys[i]), 0.0


def default_landmarks(grid: OccupancyGrid) -> tuple[LandmarkSpec, ...]:
    """Lattice landmarks (module docstring): deterministic for a given grid."""
    ok = _clear_cells(grid, LANDMARK_CLEARANCE_M)
    rows, cols = np.nonzero(ok)
    if len(rows) == 0:
        return ()
    xs, ys = _centres(grid, rows, cols)
    step = LANDMARK_SPACING_M
    out: list[LandmarkSpec] = []
    seen: set[tuple[int, int]] = set()
    for ly in np.arange(math.floor(ys.min() / step), math.ceil(ys.max() / step) + 1) * step:
        for lx in np.arange(math.floor(xs.min() / step), math.ceil(xs.max() / step) + 1) * step:
            d = np.hypot(xs - lx, ys - ly)
            i = int(np.argmin(d))
            if d[i] > step / 2 or (int(rows[i]), int(cols[i])) in seen:
                continue
            seen.add((int(rows[i]), int(cols[i])))
            out.append(LandmarkSpec(len(out), float(xs[i]), float(ys[i])))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

def world_from_map(grid: OccupancyGrid, name: str = "map", source: str = "",
                   landmarks: tuple[LandmarkSpec, ...] | None = None,
                   spawn: Pose | None = None, extra_polygons: tuple[Polygon, ...] = (),
                   extra_circles: tuple[Circle, ...] = ()) -> World:
    """A world whose geometry is a map's occupied cells (merged into boxes) plus extras."""
    boxes = tuple(grid_boxes(grid, np.asarray(grid.data) >= OCCUPIED_THRESHOLD))
    world = World(name=name, polygons=boxes + tuple(extra_polygons),
                  circles=tuple(extra_circles), landmarks=(), spawn=(0.0, 0.0, 0.0),
                  base_map=grid, source=source, map_box_count=len(boxes))
    full = world.occupancy_grid()
    return replace(world,
                   landmarks=landmarks if landmarks is not None else default_landmarks(full),
                   spawn=spawn if spawn is not None else default_spawn(full))


def load_map_world(map_yaml: str | Path) -> World:
    """A map_server map simulated alone (spawn and landmarks by the default rules)."""
    try:
        grid = load_map_yaml(map_yaml)
    except MapFormatError as exc:
        raise WorldError(str(exc)) from None
    return world_from_map(grid, name=Path(map_yaml).stem, source=str(map_yaml))


def world_path(name_or_path: str) -> Path:
    """A world by name (launch/worlds/<name>.toml) or by path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file():
        if not p.is_file():
            raise WorldError(f"world {name_or_path}: file not found")
        return p
    candidate = WORLDS_DIR / f"{name_or_path}.toml"
    if not candidate.is_file():
        known = ", ".join(sorted(q.stem for q in WORLDS_DIR.glob("*.toml")))
        raise WorldError(f"world {name_or_path!r}: no such world (known: {known})")
    return candidate


def _take(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise WorldError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(allowed))}")


def _num(value: Any, where: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise WorldError(f"{where}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise WorldError(f"{where}: must be > 0, got {value}")
    return float(value)


def _vec(value: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise WorldError(f"{where}: expected [{', '.join('xyz'[:n]) if n <= 3 else n}] "
                         f"({n} numbers), got {value!r}")
    return tuple(_num(v, f"{where}[{i}]") for i, v in enumerate(value))


def _points(value: Any, where: str, minimum: int) -> list[tuple[float, float]]:
    if not isinstance(value, list) or len(value) < minimum:
        raise WorldError(f"{where}: expected a list of at least {minimum} [x, y] points")
    return [_vec(p, 2, f"{where}[{i}]") for i, p in enumerate(value)]  # type: ignore[misc]


def _list_of_tables(data: dict[str, Any], key: str, where: str) -> list[dict[str, Any]]:
    items = data.get(key, [])
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        raise WorldError(f"{where}: '{key}' must be an array of tables ([[{key}]])")
    return items


def parse_world(data: dict[str, Any], source: str, base_dir: Path) -> World:
    """Build a World from a parsed TOML table (see the module docstring)."""
    return add_unmapped_and_actors(_parse_static(data, source, base_dir), data, source)


def _parse_static(data: dict[str, Any], source: str, base_dir: Path) -> World:
    """The world's mapped geometry, landmarks, spawn and grid."""
    where = source
    _take(data, {"name", "description", "spawn", "map", "grid", "walls", "boxes", "circles",
                 "polygons", "landmarks", "unmapped", "actors"}, where)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise WorldError(f"{where}: name must be a string")
    polygons: list[Polygon] = []
    circles: list[Circle] = []
    try:
        for i, t in enumerate(_list_of_tables(data, "walls", where)):
            w = f"{where}: walls[{i}]"
            _take(t, {"points", "thickness_m", "closed"}, w)
            pts = _points(t.get("points"), f"{w}.points", 2)
            thick = _num(t.get("thickness_m", 0.1), f"{w}.thickness_m", positive=True)
            closed = t.get("closed", False)
            if not isinstance(closed, bool):
                raise WorldError(f"{w}.closed: expected true or false")
            if closed:
                pts = pts + [pts[0]]
            for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
                polygons.append(wall_segment(x0, y0, x1, y1, thick))
        for i, t in enumerate(_list_of_tables(data, "boxes", where)):
            w = f"{where}: boxes[{i}]"
            _take(t, {"center", "size", "yaw_rad"}, w)
            cx, cy = _vec(t.get("center"), 2, f"{w}.center")
            sw, sh = _vec(t.get("size"), 2, f"{w}.size")
            if sw <= 0 or sh <= 0:
                raise WorldError(f"{w}.size: must be > 0, got {[sw, sh]}")
            polygons.append(box(cx, cy, sw, sh, _num(t.get("yaw_rad", 0.0), f"{w}.yaw_rad")))
        for i, t in enumerate(_list_of_tables(data, "circles", where)):
            w = f"{where}: circles[{i}]"
            _take(t, {"center", "radius_m"}, w)
            cx, cy = _vec(t.get("center"), 2, f"{w}.center")
            circles.append(Circle(cx, cy, _num(t.get("radius_m"), f"{w}.radius_m", True)))
        for i, t in enumerate(_list_of_tables(data, "polygons", where)):
            w = f"{where}: polygons[{i}]"
            _take(t, {"points"}, w)
            polygons.append(make_polygon(np.array(_points(t.get("points"), f"{w}.points", 3)), w))
    except GeometryError as exc:
        raise WorldError(f"{where}: {exc}") from None

    landmarks: list[LandmarkSpec] = []
    used_ids: set[int] = set()
    for i, t in enumerate(_list_of_tables(data, "landmarks", where)):
        w = f"{where}: landmarks[{i}]"
        _take(t, {"at", "id"}, w)
        x, y = _vec(t.get("at"), 2, f"{w}.at")
        lid = t.get("id")
        if lid is None:
            lid = max(used_ids, default=-1) + 1
        if type(lid) is not int or lid < 0 or lid in used_ids:
            raise WorldError(f"{w}.id: must be a unique integer >= 0, got {lid!r}")
        used_ids.add(lid)
        landmarks.append(LandmarkSpec(lid, x, y))

    spawn: Pose | None = None
    if "spawn" in data:
        sx, sy, st = _vec(data["spawn"], 3, f"{where}: spawn")
        spawn = (sx, sy, st)

    grid_spec = None
    if "grid" in data:
        g = data["grid"]
        w = f"{where}: grid"
        if not isinstance(g, dict):
            raise WorldError(f"{w}: must be a table")
        _take(g, {"resolution_m", "origin", "size_m"}, w)
        res = _num(g.get("resolution_m", DEFAULT_RESOLUTION_M), f"{w}.resolution_m", True)
        ox, oy = _vec(g.get("origin"), 2, f"{w}.origin")
        sw, sh = _vec(g.get("size_m"), 2, f"{w}.size_m")
        grid_spec = GridSpec(ox, oy, int(round(sw / res)), int(round(sh / res)), res)

    if "map" in data:
        if not isinstance(data["map"], str):
            raise WorldError(f"{where}: map must be a path to a map_server YAML")
        map_path = Path(data["map"])
        if not map_path.is_absolute():
            map_path = base_dir / map_path
        try:
            grid = load_map_yaml(map_path)
        except MapFormatError as exc:
            raise WorldError(f"{where}: map: {exc}") from None
        return world_from_map(grid, name=name, source=source,
                              landmarks=tuple(landmarks) if landmarks else None,
                              spawn=spawn, extra_polygons=tuple(polygons),
                              extra_circles=tuple(circles))

    if not polygons and not circles:
        raise WorldError(f"{where}: a world needs obstacles or a map")
    world = World(name=name, polygons=tuple(polygons), circles=tuple(circles),
                  landmarks=tuple(landmarks), spawn=spawn or (0.0, 0.0, 0.0), grid=grid_spec,
                  source=source)
    if spawn is None:
        world = replace(world, spawn=default_spawn(world.occupancy_grid()))
    return world


def load_world(name_or_path: str) -> World:
    """A TOML world by name (launch/worlds/<name>.toml) or path."""
    path = world_path(name_or_path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise WorldError(f"{path}: {exc}") from None
    return parse_world(data, str(path), path.parent)


def select_world(world: str | None, map_yaml: str | None) -> World:
    """The world the sim runs: a map alone when `map_yaml` is given (it wins over `world`),
    else the named or given TOML world, else the default world."""
    if map_yaml:
        return load_map_world(map_yaml)
    return load_world(world or DEFAULT_WORLD)


def resolve_spawn(world: str | None, map_yaml: str | None,
                  spawn: tuple[float, float, float] | None) -> tuple[float, float, float]:
    """Where the sim spawns the robot (the launcher passes it to localization): `spawn` when
    given, else the selected world's spawn (its own, or the default rule for a map)."""
    if spawn is not None:
        if len(spawn) != 3 or not all(math.isfinite(float(v)) for v in spawn):
            raise WorldError(f"spawn must be three finite numbers x, y, theta; got {spawn!r}")
        return float(spawn[0]), float(spawn[1]), float(spawn[2])
    return select_world(world, map_yaml).spawn


# --------------------------------------------------------------------------------------------
# What the map does not show: [[unmapped]] obstacles and [[actors]]
# --------------------------------------------------------------------------------------------

UNMAPPED_SHAPES = ("box", "cylinder")
SPAWN_KEEP_OUT_M = 0.105
"""An unmapped obstacle or an actor's start may not come closer to the spawn than this (the
robot's radius): the robot would start inside it."""


def _in_grid(grid: OccupancyGrid, x: float, y: float) -> bool:
    return (grid.origin_x <= x < grid.origin_x + grid.width * grid.resolution
            and grid.origin_y <= y < grid.origin_y + grid.height * grid.resolution)


def _extent_text(grid: OccupancyGrid) -> str:
    x1 = grid.origin_x + grid.width * grid.resolution
    y1 = grid.origin_y + grid.height * grid.resolution
    return f"x in [{grid.origin_x:.2f}, {x1:.2f}], y in [{grid.origin_y:.2f}, {y1:.2f}] m"


def _parse_unmapped(data: dict[str, Any], where: str, grid: OccupancyGrid, spawn: Pose
                    ) -> tuple[list[Polygon], list[Circle]]:
    """``[[unmapped]]``: ``shape = "box"`` (center, size, yaw_rad) or ``"cylinder"`` (center,
    radius_m); the centre must lie on the map and the shape keep off the spawn."""
    polygons: list[Polygon] = []
    circles: list[Circle] = []
    for i, t in enumerate(_list_of_tables(data, "unmapped", where)):
        w = f"{where}: unmapped[{i}]"
        shape = t.get("shape")
        if shape not in UNMAPPED_SHAPES:
            raise WorldError(f"{w}.shape: expected one of {', '.join(UNMAPPED_SHAPES)}, "
                             f"got {shape!r}")
        cx, cy = _vec(t.get("center"), 2, f"{w}.center")
        if not _in_grid(grid, cx, cy):
            raise WorldError(f"{w}.center: ({cx}, {cy}) is off the map ({_extent_text(grid)})")
        if shape == "box":
            _take(t, {"shape", "center", "size", "yaw_rad"}, w)
            sw, sh = _vec(t.get("size"), 2, f"{w}.size")
            if sw <= 0 or sh <= 0:
                raise WorldError(f"{w}.size: must be > 0, got {[sw, sh]}")
            poly = box(cx, cy, sw, sh, _num(t.get("yaw_rad", 0.0), f"{w}.yaw_rad"))
            reach = math.hypot(sw, sh) / 2
            polygons.append(poly)
        else:
            _take(t, {"shape", "center", "radius_m"}, w)
            reach = _num(t.get("radius_m"), f"{w}.radius_m", positive=True)
            circles.append(Circle(cx, cy, reach))
        if math.hypot(cx - spawn[0], cy - spawn[1]) < reach + SPAWN_KEEP_OUT_M:
            raise WorldError(f"{w}.center: ({cx}, {cy}) puts the obstacle on the robot's spawn "
                             f"({spawn[0]:.2f}, {spawn[1]:.2f})")
    return polygons, circles


def _parse_actors(data: dict[str, Any], where: str, grid: OccupancyGrid, spawn: Pose
                  ) -> list[ActorSpec]:
    """``[[actors]]`` (services/sim/actors.py): every waypoint on the map with the actor's disc
    clear of the obstacles (mapped and unmapped), and the legs between them too."""
    blocked = np.asarray(grid.data) >= OCCUPIED_THRESHOLD
    res = grid.resolution
    grown: dict[float, np.ndarray] = {}
    actors: list[ActorSpec] = []
    seen: set[str] = set()
    lo_r, hi_r = RADIUS_RANGE_M
    lo_v, hi_v = SPEED_RANGE_MPS
    for i, t in enumerate(_list_of_tables(data, "actors", where)):
        w = f"{where}: actors[{i}]"
        _take(t, {"id", "radius_m", "speed_mps", "waypoints", "mode", "yields",
                  "yield_distance_m", "start_delay_s", "start_within_m"}, w)
        aid = t.get("id", f"actor{i}")
        if not isinstance(aid, str) or not aid or aid == "map" or aid in seen:
            raise WorldError(f"{w}.id: must be a unique non-empty string other than 'map', "
                             f"got {aid!r}")
        seen.add(aid)
        radius = _num(t.get("radius_m", 0.25), f"{w}.radius_m")
        if not lo_r <= radius <= hi_r:
            raise WorldError(f"{w}.radius_m: must be in [{lo_r}, {hi_r}] m (a pedestrian), "
                             f"got {radius}")
        speed = _num(t.get("speed_mps"), f"{w}.speed_mps")
        if not lo_v <= speed <= hi_v:
            raise WorldError(f"{w}.speed_mps: must be in [{lo_v}, {hi_v}] m/s (walking), "
                             f"got {speed}")
        mode = t.get("mode", "loop")
        if mode not in MODES:
            raise WorldError(f"{w}.mode: expected one of {', '.join(MODES)}, got {mode!r}")
        yields = t.get("yields", False)
        if not isinstance(yields, bool):
            raise WorldError(f"{w}.yields: expected true or false, got {yields!r}")
        yield_m = _num(t.get("yield_distance_m", DEFAULT_YIELD_DISTANCE_M),
                       f"{w}.yield_distance_m", positive=True)
        delay = _num(t.get("start_delay_s", 0.0), f"{w}.start_delay_s")
        if delay < 0:
            raise WorldError(f"{w}.start_delay_s: must be >= 0, got {delay}")
        within = (None if "start_within_m" not in t else
                  _num(t["start_within_m"], f"{w}.start_within_m", positive=True))
        pts = _points(t.get("waypoints"), f"{w}.waypoints", 2)
        if radius not in grown:
            # cell centres within the disc (less half a cell: rasterised walls overhang)
            grown[radius] = dilate(blocked, max(0.0, radius / res - 0.5))
        near = grown[radius]
        legs = list(zip(pts, pts[1:] + ([pts[0]] if mode == "loop" else [])))
        for j, (px, py) in enumerate(pts):
            if not _in_grid(grid, px, py):
                raise WorldError(f"{w}.waypoints[{j}]: ({px}, {py}) is off the map "
                                 f"({_extent_text(grid)})")
            if near[math.floor((py - grid.origin_y) / res), math.floor((px - grid.origin_x) / res)]:
                raise WorldError(f"{w}.waypoints[{j}]: ({px}, {py}) puts the actor's disc "
                                 f"(radius {radius} m) in an obstacle")
        for j, ((ax, ay), (bx, by)) in enumerate(legs):
            n = max(2, int(math.ceil(math.hypot(bx - ax, by - ay) / (res / 2))) + 1)
            xs, ys = np.linspace(ax, bx, n), np.linspace(ay, by, n)
            cols = np.floor((xs - grid.origin_x) / res).astype(int)
            rows = np.floor((ys - grid.origin_y) / res).astype(int)
            bad = np.flatnonzero(near[rows, cols])
            if len(bad):
                k = int(bad[0])
                raise WorldError(f"{w}.waypoints[{j}] -> [{(j + 1) % len(pts)}]: the actor's "
                                 f"disc (radius {radius} m) would walk through an obstacle at "
                                 f"({xs[k]:.2f}, {ys[k]:.2f})")
        x0, y0 = pts[0]
        if math.hypot(x0 - spawn[0], y0 - spawn[1]) < radius + SPAWN_KEEP_OUT_M:
            raise WorldError(f"{w}.waypoints[0]: ({x0}, {y0}) starts the actor on the robot's "
                             f"spawn ({spawn[0]:.2f}, {spawn[1]:.2f})")
        actors.append(ActorSpec(aid, radius, speed, tuple(pts), mode, yields, yield_m, delay,
                                within))
    return actors


def add_unmapped_and_actors(world: World, data: dict[str, Any], where: str) -> World:
    """The world with its ``[[unmapped]]`` obstacles and ``[[actors]]`` (validated)."""
    if "unmapped" not in data and "actors" not in data:
        return world
    grid = world.occupancy_grid()
    polygons, circles = _parse_unmapped(data, where, grid, world.spawn)
    with_unmapped = rasterise(grid, polygons, circles)
    actors = _parse_actors(data, where, with_unmapped, world.spawn)
    return replace(world, unmapped_polygons=tuple(polygons), unmapped_circles=tuple(circles),
                   actors=tuple(actors))
