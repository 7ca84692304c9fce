"""PlanningError.cause: whether a failure is the obstacle layer's doing (the static map alone
would serve the request: waiting may help) or the static map's (no recovery can help)."""

from __future__ import annotations

import numpy as np
import pytest

from common.grid import make_grid
from common.messages import PlanFailureCause
from services.planner.config import PlannerConfig
from services.planner.core import GoalInObstacle, NoPath, Planner, StartInObstacle

RES = 0.05


def room(closed: bool = False) -> np.ndarray:
    data = np.zeros((80, 120), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[40, 1:(119 if closed else 60)] = 100   # a wall, with a way round it unless closed
    return data


def marked(planner: Planner, window: tuple[int, int, int, int]) -> Planner:
    """Live marks over `window` taken into the search grid (as the obstacle layer does)."""
    r0, c0, r1, c1 = window
    shape = (r1 - r0, c1 - c0)
    planner.apply_window(window, np.zeros(shape, bool), np.ones(shape, bool), np.zeros(shape))
    return planner


def test_marks_closing_the_way_round_are_the_obstacle_layers_doing():
    p = marked(Planner(make_grid(room(), RES, 0.0, 0.0), PlannerConfig()), (36, 60, 45, 119))
    with pytest.raises(NoPath) as err:
        p.plan((1.0, 1.0), (1.0, 3.0))
    assert err.value.cause == PlanFailureCause.OBSTACLES


def test_a_wall_of_the_static_map_is_the_static_maps():
    p = Planner(make_grid(room(closed=True), RES, 0.0, 0.0), PlannerConfig())
    with pytest.raises(NoPath) as err:
        p.plan((1.0, 1.0), (1.0, 3.0))
    assert err.value.cause == PlanFailureCause.STATIC
    # still the static map's when marks lie elsewhere too
    marked(p, (10, 80, 20, 90))
    with pytest.raises(NoPath) as err:
        p.plan((1.0, 1.0), (1.0, 3.0))
    assert err.value.cause == PlanFailureCause.STATIC


def test_a_goal_or_start_under_a_mark_is_the_obstacle_layers_doing():
    p = marked(Planner(make_grid(room(), RES, 0.0, 0.0), PlannerConfig()), (50, 20, 70, 40))
    with pytest.raises(GoalInObstacle) as err:
        p.plan((5.0, 1.0), (1.5, 3.0))
    assert err.value.cause == PlanFailureCause.OBSTACLES
    with pytest.raises(StartInObstacle) as err:
        p.plan((1.5, 3.0), (5.0, 1.0))
    assert err.value.cause == PlanFailureCause.OBSTACLES


def test_a_goal_inside_a_static_block_is_the_static_maps():
    data = room()
    data[55:75, 80:110] = 100                    # a block 1 x 1.5 m
    p = marked(Planner(make_grid(data, RES, 0.0, 0.0), PlannerConfig()), (50, 20, 70, 40))
    with pytest.raises(GoalInObstacle) as err:
        p.plan((5.0, 1.0), (4.75, 3.25))         # its middle
    assert err.value.cause == PlanFailureCause.STATIC


def test_a_planner_rebuilt_with_marks_knows_no_static_components():
    grid = make_grid(room(), RES, 0.0, 0.0)
    marks = np.zeros((80, 120), bool)
    marks[36:45, 60:119] = True
    p = Planner(grid, PlannerConfig(), marks)
    assert p.static_labels is None
    with pytest.raises(NoPath) as err:
        p.plan((1.0, 1.0), (1.0, 3.0))
    assert err.value.cause == PlanFailureCause.STATIC   # not known: no waiting on a guess
