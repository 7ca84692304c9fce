"""Sim worlds: the TOML format, the shipped worlds, rasterisation, map_server maps as worlds,
the spawn and landmark rules, and resolve_spawn."""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from common.grid import cell_center, make_grid, world_to_cell
from common.map_io import load_map_yaml, save_map_yaml
from services.sim.config import SimConfig
from services.sim.core import SimCore
from services.sim.shapes import Circle, Polygon, dilate, merge_cells_into_boxes
from services.sim.worlds import (SPAWN_CLEARANCE_M, WorldError, default_landmarks,
                                 load_map_world, load_world, parse_world, resolve_spawn)
from tests.support import SHARED_DATA

TB3_MAP = SHARED_DATA / "maps" / "turtlebot3_world" / "map.yaml"
WORLDS = ("turtlebot3_world", "paper", "house")
needs_tb3_map = pytest.mark.skipif(not TB3_MAP.exists(), reason=f"reference map absent: "
                                   f"{TB3_MAP} (../shared/data is not beside this checkout)")


def _inside(shape: Polygon | Circle, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    if isinstance(shape, Circle):
        return np.hypot(x - shape.x, y - shape.y) < shape.radius_m
    a, b = shape.points, np.roll(shape.points, -1, axis=0)
    ok = np.ones(np.shape(x), dtype=bool)
    for (ax, ay), (bx, by) in zip(a, b):
        ok &= (bx - ax) * (y - ay) - (by - ay) * (x - ax) > 0
    return ok


def _distance_to(shape: Polygon | Circle, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance from points to a shape (0 inside)."""
    if isinstance(shape, Circle):
        return np.maximum(np.hypot(x - shape.x, y - shape.y) - shape.radius_m, 0.0)
    a, b = shape.points, np.roll(shape.points, -1, axis=0)
    best = np.full(np.shape(x), np.inf)
    for (ax, ay), (bx, by) in zip(a, b):
        ex, ey = bx - ax, by - ay
        t = np.clip(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0, 1)
        best = np.minimum(best, np.hypot(x - ax - t * ex, y - ay - t * ey))
    return np.where(_inside(shape, x, y), 0.0, best)


@pytest.mark.parametrize("name", WORLDS)
def test_rasterisation_puts_every_obstacle_cell_in_the_grid(name: str) -> None:
    world = load_world(name)
    grid = world.occupancy_grid()
    data = np.asarray(grid.data)
    rng = np.random.default_rng(1)
    for shape in world.polygons + world.circles:
        x0, y0, x1, y1 = shape.bbox
        px, py = rng.uniform(x0, x1, 4000), rng.uniform(y0, y1, 4000)
        keep = _inside(shape, px, py)
        assert keep.sum() > 0
        for x, y in zip(px[keep], py[keep]):
            r, c = world_to_cell(grid, x, y)
            assert data[r, c] == 100, f"{name}: a point of {shape} at ({x:.3f}, {y:.3f}) " \
                                      "is not in an occupied cell"
    # and cells far from every obstacle are free: no spurious obstacles
    rows, cols = np.nonzero(data == 100)
    xs, ys = cell_center(grid, rows, cols)
    dist = np.min([_distance_to(s, xs, ys) for s in world.polygons + world.circles], axis=0)
    assert dist.max() <= grid.resolution * math.sqrt(2) / 2 + 1e-9
    assert set(np.unique(data)) <= {0, 100}


def test_paper_world_is_exact_on_its_100_by_100_grid() -> None:
    world = load_world("paper")
    grid = world.occupancy_grid()
    assert (grid.width, grid.height, grid.resolution) == (100, 100, 0.1)
    assert (grid.origin_x, grid.origin_y) == (0.0, 0.0)
    expect = np.zeros((100, 100), dtype=np.int8)
    for poly in world.polygons:  # every obstacle is an axis-aligned box on the 0.1 m lattice
        x0, y0, x1, y1 = poly.bbox
        cells = [v / 0.1 for v in (x0, y0, x1, y1)]
        assert all(abs(v - round(v)) < 1e-9 for v in cells), "obstacle off the 0.1 m grid"
        c0, r0, c1, r1 = (int(round(v)) for v in cells)
        expect[r0:r1, c0:c1] = 100
    assert np.array_equal(np.asarray(grid.data), expect)
    assert not world.circles
    assert expect[0].all() and expect[-1].all() and expect[:, 0].all() and expect[:, -1].all()


def test_turtlebot3_world_model() -> None:
    world = load_world("turtlebot3_world")
    assert world.spawn == (-2.0, -0.5, 0.0)
    pillars = sorted((round(c.x, 6), round(c.y, 6)) for c in world.circles)
    assert pillars == sorted((i * 1.1, j * 1.1) for i in (-1, 0, 1) for j in (-1, 0, 1))
    assert all(c.radius_m == 0.15 for c in world.circles)
    xmin, ymin, xmax, ymax = world.bounds()
    assert 5.4 <= xmax - xmin <= 6.0 and 5.0 <= ymax - ymin <= 5.4  # hexagon ~5.6 x 5.2


@needs_tb3_map
def test_turtlebot3_world_model_agrees_with_the_slam_map() -> None:
    """Nearly all of the reference map's occupied cells lie within 0.15 m of the model's."""
    model = load_world("turtlebot3_world").occupancy_grid()
    ref = load_map_yaml(TB3_MAP)
    rows, cols = np.nonzero(np.asarray(ref.data) == 100)
    xs, ys = cell_center(ref, rows, cols)
    occ = dilate(np.asarray(model.data) == 100, 0.15 / model.resolution)
    hits = [occ[world_to_cell(model, x, y)] for x, y in zip(xs, ys)]
    assert np.mean(hits) > 0.95


@pytest.mark.parametrize("name", WORLDS)
def test_worlds_have_spread_landmarks_usually_two_in_view(name: str) -> None:
    world = load_world(name)
    assert len(world.landmarks) >= 6
    assert len({lm.id for lm in world.landmarks}) == len(world.landmarks)
    core = SimCore(world, SimConfig())
    grid = core.occupancy_grid()
    clear = ~dilate(np.asarray(grid.data) == 100, 0.2 / grid.resolution)
    for lm in world.landmarks:  # landmarks are points in free space
        assert clear[world_to_cell(grid, lm.x, lm.y)], f"landmark {lm} is not in free space"
    # where the robot can be: reachable from the spawn, the robot's radius from obstacles
    rows, cols = np.nonzero(clear & _reachable(grid, world.spawn[:2], 0.105))
    rng = np.random.default_rng(2)
    pick = rng.choice(len(rows), 300, replace=False)
    xs, ys = cell_center(grid, rows[pick], cols[pick])
    in_view = [len(core.landmark_sensor.visible(x, y)) for x, y in zip(xs, ys)]
    assert np.mean(np.array(in_view) >= 2) >= 0.8


@pytest.mark.parametrize("name", WORLDS)
def test_spawn_is_free_for_the_robot(name: str) -> None:
    world = load_world(name)
    grid = world.occupancy_grid()
    blocked = dilate(np.asarray(grid.data) == 100, (0.105 + 0.05) / grid.resolution)
    assert not blocked[world_to_cell(grid, world.spawn[0], world.spawn[1])]


def _reachable(grid, start: tuple[float, float], inflation_m: float) -> np.ndarray:
    free = ~dilate(np.asarray(grid.data) == 100, inflation_m / grid.resolution + 0.5)
    seen = np.zeros_like(free)
    r0, c0 = world_to_cell(grid, *start)
    assert free[r0, c0]
    queue = deque([(r0, c0)])
    seen[r0, c0] = True
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < free.shape[0] and 0 <= cc < free.shape[1] and free[rr, cc] \
                    and not seen[rr, cc]:
                seen[rr, cc] = True
                queue.append((rr, cc))
    return seen


def test_house_rooms_are_joined_by_doors_the_inflated_robot_fits_through() -> None:
    world = load_world("house")
    xmin, ymin, xmax, ymax = world.bounds()
    assert xmax - xmin >= 8.0 and ymax - ymin >= 8.0
    grid = world.occupancy_grid()
    # the planner inflates obstacles by 0.155 m: a 0.85 m door leaves a 0.54 m lane
    seen = _reachable(grid, world.spawn[:2], 0.155)
    rooms = {"living": (-1.0, -1.0), "bedroom 1": (-3.0, 2.0), "bedroom 2": (-1.2, 1.5),
             "kitchen": (1.5, -2.0), "study": (2.5, 1.5)}
    for room, (x, y) in rooms.items():
        assert seen[world_to_cell(grid, x, y)], f"{room} is not reachable from the spawn"
    # and the doors are the only way: with 0.45 m of inflation (a 0.9 m robot) nothing is
    assert not _reachable(grid, world.spawn[:2], 0.45)[world_to_cell(grid, 2.5, 1.5)]


def test_merge_cells_into_boxes_is_an_exact_disjoint_cover() -> None:
    rng = np.random.default_rng(3)
    for density in (0.1, 0.5, 0.9):
        mask = rng.random((40, 55)) < density
        boxes = merge_cells_into_boxes(mask)
        cover = np.zeros(mask.shape, dtype=int)
        for r, c, h, w in boxes:
            cover[r:r + h, c:c + w] += 1
        assert np.array_equal(cover, mask.astype(int))
    block = np.zeros((30, 30), dtype=bool)
    block[5:25, 3:9] = True
    assert merge_cells_into_boxes(block) == [(5, 3, 20, 6)]


def _small_map(tmp_path: Path) -> Path:
    data = np.zeros((60, 80), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[20:40, 30:34] = 100
    data[45:, 60:] = -1
    save_map_yaml(make_grid(data, 0.05, -2.0, -1.5), tmp_path / "small.yaml")
    return tmp_path / "small.yaml"


def test_a_map_alone_is_a_world(tmp_path: Path) -> None:
    yaml = _small_map(tmp_path)
    world = load_map_world(yaml)
    grid = world.occupancy_grid()
    assert np.array_equal(grid.data, load_map_yaml(yaml).data)  # unknown cells kept
    assert len(world.polygons) < (np.asarray(grid.data) == 100).sum() / 4  # merged into boxes
    # the default spawn: free, clear by SPAWN_CLEARANCE_M, the nearest such cell to (0, 0)
    x, y, theta = world.spawn
    assert theta == 0.0
    blocked = dilate(np.asarray(grid.data) != 0, SPAWN_CLEARANCE_M / grid.resolution)
    assert not blocked[world_to_cell(grid, x, y)]
    assert math.hypot(x, y) < 0.5
    # landmarks by the lattice rule, deterministic
    assert world.landmarks == default_landmarks(grid)
    assert len(world.landmarks) >= 2
    assert world.landmarks == load_map_world(yaml).landmarks
    # the robot collides with the map's walls
    core = SimCore(world, SimConfig())
    assert core.lidar.true_ranges(x, y, 0.0)[0] == pytest.approx(-2.0 + 79 * 0.05 - x, abs=1e-6)


def test_a_toml_world_may_add_landmarks_and_shapes_to_a_map(tmp_path: Path) -> None:
    yaml = _small_map(tmp_path)
    toml = {"map": yaml.name, "spawn": [-1.5, -1.0, 0.5],
            "boxes": [{"center": [1.0, 0.5], "size": [0.2, 0.2]}],
            "landmarks": [{"at": [0.0, 0.5]}, {"at": [1.5, -1.0], "id": 9}]}
    world = parse_world(toml, "with-map", tmp_path)
    assert world.spawn == (-1.5, -1.0, 0.5)
    assert [(lm.id, lm.x, lm.y) for lm in world.landmarks] == [(0, 0.0, 0.5), (9, 1.5, -1.0)]
    grid = world.occupancy_grid()
    assert grid.data[world_to_cell(grid, 1.0, 0.5)] == 100
    assert (np.asarray(grid.data) == -1).sum() == 15 * 20


@needs_tb3_map
def test_the_turtlebot3_map_as_a_world() -> None:
    world = load_map_world(TB3_MAP)
    ref = load_map_yaml(TB3_MAP)
    grid = world.occupancy_grid()
    assert np.array_equal(grid.data, ref.data)
    assert len(world.polygons) < 300  # 795 occupied cells in a modest number of boxes
    assert len(world.landmarks) >= 6
    blocked = dilate(np.asarray(grid.data) != 0, SPAWN_CLEARANCE_M / grid.resolution)
    assert not blocked[world_to_cell(grid, world.spawn[0], world.spawn[1])]


def test_resolve_spawn_rules(tmp_path: Path) -> None:
    yaml = str(_small_map(tmp_path))
    assert resolve_spawn("house", None, (1.0, 2.0, 0.5)) == (1.0, 2.0, 0.5)
    assert resolve_spawn("turtlebot3_world", None, None) == (-2.0, -0.5, 0.0)
    assert resolve_spawn(None, None, None) == (-2.0, -0.5, 0.0)  # the default world
    map_spawn = load_map_world(yaml).spawn
    assert resolve_spawn(None, yaml, None) == map_spawn
    assert resolve_spawn("house", yaml, None) == map_spawn  # a map wins over a world
    with pytest.raises(WorldError):
        resolve_spawn("no_such_world", None, None)
    with pytest.raises(WorldError):
        resolve_spawn(None, None, (0.0, math.inf, 0.0))


@pytest.mark.parametrize("data,match", [
    ({"boxes": [{"center": [0, 0], "size": [1, 1], "colour": "red"}]}, "unknown key"),
    ({"polygons": [{"points": [[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]]}]}, "not convex"),
    ({"circles": [{"center": [0, 0], "radius_m": -1}]}, "radius_m"),
    ({"boxes": [{"center": [0, 0], "size": [1, 1]}], "landmarks": [{"at": [0, 0], "id": 1},
                                                                   {"at": [1, 1], "id": 1}]},
     "unique"),
    ({}, "needs obstacles"),
    ({"boxes": [{"center": [0, "a"], "size": [1, 1]}]}, "finite number"),
    ({"map": "absent.yaml"}, "cannot read"),
])
def test_bad_worlds_are_errors_naming_the_key(data: dict, match: str, tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=match):
        parse_world(data, "bad.toml", tmp_path)


def test_world_by_path_and_unknown_name(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text('spawn = [0.5, 0.5, 0.0]\n[[circles]]\ncenter = [2.0, 2.0]\nradius_m = 0.3\n')
    world = load_world(str(p))
    assert world.name == "mine" and world.spawn == (0.5, 0.5, 0.0)
    with pytest.raises(WorldError, match="known: .*house"):
        load_world("atlantis")


def test_map_resolution_override() -> None:
    world = load_world("house")
    coarse = world.occupancy_grid(0.1)
    assert coarse.resolution == 0.1
    assert (coarse.width, coarse.height) == (110, 90)
