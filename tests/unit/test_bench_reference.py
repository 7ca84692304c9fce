"""The navigation benchmark's reference (bench/reference.py): the any-angle shortest
footprint-safe path through the C-space's visibility graph, against geometry worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.reference import Reference
from common.grid import make_grid

RES = 0.05
RADIUS = 0.105


def room_with_wall(gap_top: bool = True):
    """A 4 m x 2 m room (walls one cell thick) with a wall at x = 2 m from the floor up to
    y = 1.4 m (a gap above it), or closed to the ceiling."""
    data = np.zeros((40, 80), dtype=np.int8)
    data[0, :] = data[-1, :] = 100
    data[:, 0] = data[:, -1] = 100
    top = 28 if gap_top else 40
    data[:top, 40] = 100          # the cells of x in [2.00, 2.05)
    return make_grid(data, RES, 0.0, 0.0)


def test_straight_when_in_sight() -> None:
    ref = Reference(room_with_wall(), RADIUS)
    assert ref.shortest((0.5, 0.5), (1.5, 1.0)) == pytest.approx(math.hypot(1.0, 0.5))


def test_around_the_end_of_a_wall_by_the_footprint() -> None:
    ref = Reference(room_with_wall(), RADIUS)
    length = ref.shortest((1.0, 0.5), (3.0, 0.5))
    # by hand: the taut string bends at the C-space corners of the wall's top end; the C-space
    # blocks the cells whose centres lie within RADIUS + half a cell of a wall cell's centre
    # (2 cells here), so its edge runs 0.10 m from the wall (the corners cut by a cell)
    margin = (math.ceil((RADIUS + RES / 2) / RES) - 1) * RES
    left, right, top = 2.0 - margin, 2.05 + margin, 1.4 + margin
    by_hand = math.hypot(left - 1.0, top - 0.5) + (right - left) + math.hypot(3.0 - right,
                                                                           top - 0.5)
    assert length == pytest.approx(by_hand, abs=RES)
    assert length > 2.0 + 0.8  # it does go round, not through (straight: 2.0 m)


def test_no_path_and_reachable_cells() -> None:
    ref = Reference(room_with_wall(gap_top=False), RADIUS)
    assert ref.shortest((1.0, 0.5), (3.0, 0.5)) == math.inf
    cells = ref.reachable_cells(1.0, 0.5)
    assert cells[:, 0].max() < 2.0 and cells[:, 0].min() > 0.1
    assert all(ref.is_free(x, y) for x, y in cells[::50])
