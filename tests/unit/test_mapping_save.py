"""Saving a built map (`navstack map save` writes it with `launch.mapping_cli.write_map`):
ROS map_server YAML + PGM that loads back with the same resolution, origin and cell classes,
parses as plain YAML with the map_server keys, and loads as a sim world (`--map`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from common.grid import make_grid
from common.map_io import load_map_yaml
from launch.mapping_cli import describe, write_map
from services.mapping.config import MappingConfig
from services.mapping.core import Mapper
from services.sim.worlds import load_map_world
from tests.unit.test_mapping_core import RANGE_MAX, RANGE_MIN, House


@pytest.fixture(scope="module")
def built() -> tuple[House, Mapper]:
    house = House()
    mapper = Mapper(MappingConfig())
    for pose, scan in list(zip(house.poses, house.scans))[:80]:
        mapper.add_scan(scan, house.angles, pose, RANGE_MIN, RANGE_MAX)
    return house, mapper


def test_round_trip_preserves_resolution_origin_and_every_cell(tmp_path: Path, built) -> None:
    _, mapper = built
    grid = mapper.to_grid(stamp=12.5)
    assert {-1, 0, 100} <= set(np.unique(grid.data).tolist())
    path = tmp_path / "maps" / "house.yaml"
    image = write_map(grid, path)
    assert image == path.with_suffix(".pgm") and image.exists()
    back = load_map_yaml(path)
    assert back.resolution == grid.resolution
    assert back.origin_x == grid.origin_x and back.origin_y == grid.origin_y
    assert (back.width, back.height) == (grid.width, grid.height)
    np.testing.assert_array_equal(back.data, grid.data)


def test_saved_yaml_is_map_server_yaml(tmp_path: Path, built) -> None:
    _, mapper = built
    grid = mapper.to_grid()
    path = tmp_path / "m.yaml"
    write_map(grid, path)
    meta = yaml.safe_load(path.read_text())
    assert meta["image"] == "m.pgm"
    assert meta["resolution"] == pytest.approx(0.05)
    assert meta["origin"][:2] == pytest.approx([grid.origin_x, grid.origin_y])
    assert meta["occupied_thresh"] == 0.65 and meta["free_thresh"] == 0.196
    assert meta["negate"] == 0 and meta["mode"] == "trinary"
    pgm = path.with_suffix(".pgm").read_bytes()
    assert pgm.startswith(b"P5")
    assert {0, 205, 254} >= set(np.frombuffer(pgm[-grid.width * grid.height:], np.uint8).tolist())


def test_saved_map_loads_as_a_sim_world(tmp_path: Path, built) -> None:
    house, mapper = built
    path = tmp_path / "explored.yaml"
    write_map(mapper.to_grid(), path)
    world = load_map_world(path)
    # the spawn rule finds free space, and the obstacles are the occupied cells as boxes
    sx, sy, _ = world.spawn
    assert math.isfinite(sx) and math.isfinite(sy)
    assert world.map_box_count > 0
    np.testing.assert_array_equal(world.occupancy_grid().data, load_map_yaml(path).data)


def test_write_map_wants_a_yaml_name(tmp_path: Path) -> None:
    grid = make_grid(np.zeros((2, 2), np.int8), 0.05, 0.0, 0.0)
    with pytest.raises(ValueError, match=".yaml"):
        write_map(grid, tmp_path / "map.pgm")
    assert "2 x 2 cells" in describe(grid)
