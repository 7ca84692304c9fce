"""Costmap.carry_marks: the obstacle layer survives a new map, matched by world coordinates."""

from __future__ import annotations

import numpy as np
import pytest

from common.grid import cell_center, make_grid, world_to_cell
from services.planner.costmap import Costmap, CostmapConfig

RES = 0.05


def room(h: int, w: int) -> np.ndarray:
    data = np.zeros((h, w), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return data


def marked(data: np.ndarray, cells: list[tuple[int, int]], origin=(0.0, 0.0),
           res: float = RES, cfg: CostmapConfig | None = None) -> Costmap:
    cm = Costmap(make_grid(data, res, *origin), cfg)
    for r, c in cells:
        cm.obstacle[r, c] = 1
    cm._rebuild((0, 0, cm.height, cm.width))
    return cm


def burned(cm: Costmap) -> Costmap:
    """A costmap of the same static map with `cm`'s marks set and rebuilt in full."""
    ref = Costmap(cm.static, cm.config)
    ref.obstacle[:] = cm.obstacle
    ref._rebuild((0, 0, ref.height, ref.width))
    return ref


def world_marks(cm: Costmap) -> set[tuple[float, float]]:
    r, c = np.nonzero(cm.obstacle)
    x, y = cell_center(cm.static, r, c)
    return {(round(float(a), 6), round(float(b), 6)) for a, b in zip(np.atleast_1d(x),
                                                                  np.atleast_1d(y))}


def test_marks_keep_their_world_cells_on_a_grown_map():
    old = marked(room(60, 80), [(20, 30), (21, 30), (40, 60)])
    # mapping grew the map by 10 cells on the left and 6 below: new origin (-0.5, -0.3)
    new_data = np.zeros((80, 100), np.int8)
    new_data[0, :] = new_data[-1, :] = new_data[:, 0] = new_data[:, -1] = 100
    new = Costmap(make_grid(new_data, RES, -0.5, -0.3))
    window = new.carry_marks(old)
    assert window is not None
    assert world_marks(new) == world_marks(old)
    assert int(new.obstacle.sum()) == 3
    ref = burned(new)
    np.testing.assert_array_equal(new.costs(), ref.costs())
    np.testing.assert_array_equal(new.passable(), ref.passable())


def test_marks_outside_the_new_grid_are_dropped():
    old = marked(room(60, 80), [(20, 10), (20, 70)])
    # the new map covers x in [0, 2) m only: the mark at col 70 (x = 3.525) falls off
    new = Costmap(make_grid(room(60, 40), RES, 0.0, 0.0))
    new.carry_marks(old)
    assert world_marks(new) == {(0.525, 1.025)}


def test_the_new_maps_static_cells_win():
    old = marked(room(60, 80), [(20, 30), (30, 50), (40, 20)])
    data = room(60, 80)
    data[20, 30] = 100            # the map now shows the box that was a mark
    data[30, 51] = 100            # ... and a wall beside another mark: that wall, not a mark
    new = Costmap(make_grid(data, RES, 0.0, 0.0))
    new.carry_marks(old)
    assert {tuple(rc) for rc in np.argwhere(new.obstacle)} == {(40, 20)}
    np.testing.assert_array_equal(new.costs(), burned(new).costs())


def test_nothing_to_carry_changes_nothing():
    old = Costmap(make_grid(room(40, 40), RES, 0.0, 0.0))
    new = Costmap(make_grid(room(40, 40), RES, 0.0, 0.0))
    before = new.costs().copy()
    assert new.carry_marks(old) is None
    np.testing.assert_array_equal(new.costs(), before)


def test_a_half_cell_offset_moves_each_mark_to_one_cell():
    old = marked(room(60, 80), [(20, 30), (35, 45)])
    new = Costmap(make_grid(room(60, 80), RES, 0.025, -0.025))
    new.carry_marks(old)
    assert int(new.obstacle.sum()) == 2
    for r, c in [(20, 30), (35, 45)]:
        x, y = cell_center(old.static, r, c)
        nr, nc = np.argwhere(new.obstacle)[0 if (r, c) == (20, 30) else 1]
        nx, ny = cell_center(new.static, int(nr), int(nc))
        assert abs(nx - x) <= RES / 2 + 1e-9 and abs(ny - y) <= RES / 2 + 1e-9


@pytest.mark.parametrize("new_res", [0.025, 0.1])
def test_another_resolution_covers_the_same_place(new_res):
    old = marked(room(60, 80), [(20, 30), (40, 60)])
    h, w = int(round(60 * RES / new_res)), int(round(80 * RES / new_res))
    new = Costmap(make_grid(room(h, w), new_res, 0.0, 0.0))
    new.carry_marks(old)
    expected = 8 if new_res < RES else 2   # each 5 cm mark is four 2.5 cm cells, or one 10 cm
    assert int(new.obstacle.sum()) == expected
    for r, c in [(20, 30), (40, 60)]:
        x, y = cell_center(old.static, r, c)
        nr, nc = world_to_cell(new.static, x, y)
        assert new.obstacle[nr, nc] == 1


def test_when_each_mark_was_seen_is_carried():
    cfg = CostmapConfig(persist_s=2.0)
    old = marked(room(40, 40), [(10, 10), (20, 20)], cfg=cfg)
    old._seen_s[10, 10], old._seen_s[20, 20] = 3.0, 7.5
    new = Costmap(make_grid(room(40, 40), RES, 0.0, 0.0), cfg)
    new.carry_marks(old)
    assert new._seen_s[10, 10] == 3.0 and new._seen_s[20, 20] == 7.5
