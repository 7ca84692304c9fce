"""Frontier exploration on the pure cores: frontiers, reachability by the planner's own
configuration space, and a whole exploration of the house (scans from the sim's lidar model,
paths from the planner core) that must stop with the reachable free area known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.grid import make_grid
from services.mapping.config import MappingConfig
from services.mapping.core import Mapper
from services.mapping.offline import explore_offline
from services.mapping.quality import reachable_known_fraction
from services.mapping.explore import (ExploreParams, Explorer, components, frontier_mask,
                                      known_free_area_m2, wavefront)
from services.planner.config import PlannerConfig
from services.planner.core import Planner
from common.robot import LidarModel
from services.sim.sensors import Lidar, NumpyCaster
from services.sim.worlds import load_world


def plan_with_planner(grid, start, goal):
    """The planner core's path, as the navigator would get it."""
    return Planner(grid).plan(start, goal).poses


def test_frontier_cells_are_free_cells_beside_unknown() -> None:
    data = np.full((6, 8), -1, np.int8)
    data[1:5, 1:5] = 0
    data[2, 3] = 100
    grid = make_grid(data, 0.05, 0.0, 0.0)
    f = frontier_mask(grid)
    # the ring of the free square is frontier, its inside is not, nor the obstacle, nor the
    # ring cells beside the obstacle
    assert f[4, 1:5].all() and f[1:5, 1].all()
    assert not f[1, 2:5].any() and not f[2:4, 4].any()
    assert not f[2, 2] and not f[3, 3] and not f[2, 3]
    assert not f[data < 0].any()
    # free cells on the grid's border border the unknown beyond it
    full = make_grid(np.zeros((3, 3), np.int8), 0.05, 0.0, 0.0)
    assert frontier_mask(full).sum() == 8


def test_components_and_wavefront() -> None:
    mask = np.zeros((5, 7), bool)
    mask[0, 0:3] = True
    mask[4, 4:7] = True
    labels = components(mask)
    assert len(set(labels[mask].tolist())) == 2 and (labels[~mask] == 0).all()
    free = np.ones((5, 7), bool)
    free[1:4, 3] = False
    d = wavefront(free, (2, 0))
    assert d[2, 0] == 0 and d[2, 6] == 6  # around the wall's end, 8-connected
    assert np.isinf(wavefront(free, (2, 3))).all()  # start in a wall: nothing reachable


def test_fully_known_world_has_no_reachable_frontier() -> None:
    world = load_world("house")
    truth = world.occupancy_grid()
    ex = Explorer(truth)
    assert ex.clusters >= 1  # the grid's border, outside the house's outer wall
    assert ex.next_goal(*world.spawn[:2]) is None
    assert ex.reachable_area_m2(*world.spawn[:2]) > 40.0


def test_goals_already_tried_are_not_chosen_again() -> None:
    data = np.full((40, 80), -1, np.int8)
    data[5:35, 5:40] = 0  # a known free room open to unknown space on every side
    grid = make_grid(data, 0.05, 0.0, 0.0)
    ex = Explorer(grid, PlannerConfig(), ExploreParams())
    first = ex.next_goal(1.1, 1.0)
    assert first is not None
    second = ex.next_goal(1.1, 1.0, tried=[(first.x, first.y)])
    assert second is not None
    assert math.hypot(second.x - first.x, second.y - first.y) > ExploreParams().revisit_radius_m
    with pytest.raises(ValueError, match="approach_m"):
        Explorer(grid, PlannerConfig(), ExploreParams(approach_m=0.1))


def test_exploring_the_house_on_the_cores_knows_the_reachable_area() -> None:
    """Drive (in the cores) to each chosen frontier along the planner's path, inserting a
    scan every 0.15 m, until no reachable frontier is left."""
    world = load_world("house")
    truth = world.occupancy_grid()
    lidar = Lidar(LidarModel(), NumpyCaster(world.polygons, world.circles),
                  np.random.default_rng(3))
    mapper = Mapper(MappingConfig())
    run = explore_offline(world.spawn, mapper, lidar, plan_with_planner, max_goals=40)
    if not run.finished:
        pytest.fail("exploration did not end within 40 goals")
    grid = mapper.to_grid()
    known = reachable_known_fraction(truth, grid, world.spawn[:2])
    assert known >= 0.95, f"{known:.3f} of the reachable free area known"
    assert 3 <= run.goals <= 30
    assert known_free_area_m2(grid) > 50.0
