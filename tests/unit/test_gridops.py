"""common.gridops: the exact distance transform, the component labels and the C-space, against
brute force and a textbook breadth-first search."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from common import gridops
from common.grid import make_grid


def brute_distance(mask: np.ndarray) -> np.ndarray:
    pts = np.argwhere(mask)
    rr, cc = np.mgrid[0:mask.shape[0], 0:mask.shape[1]]
    d = np.hypot(rr[..., None] - pts[:, 0], cc[..., None] - pts[:, 1])
    return d.min(axis=-1)


def bfs_labels(free: np.ndarray) -> np.ndarray:
    """Components of free cells, 8-connected without corner cutting, numbered in scan order."""
    h, w = free.shape
    labels = np.zeros((h, w), np.int32)
    count = 0
    for r0 in range(h):
        for c0 in range(w):
            if not free[r0, c0] or labels[r0, c0]:
                continue
            count += 1
            labels[r0, c0] = count
            queue = deque([(r0, c0)])
            while queue:
                r, c = queue.popleft()
                for dr in (-1, 0, 1):
                    for dc in (-1, 0, 1):
                        rr, cc = r + dr, c + dc
                        if not (0 <= rr < h and 0 <= cc < w) or not free[rr, cc]:
                            continue
                        if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                            continue
                        if not labels[rr, cc]:
                            labels[rr, cc] = count
                            queue.append((rr, cc))
    return labels


@pytest.mark.parametrize("seed", range(6))
def test_distance_transform_is_exact(seed):
    rng = np.random.default_rng(seed)
    mask = rng.random((17 + 3 * seed, 29)) < [0.02, 0.1, 0.4][seed % 3]
    mask[rng.integers(0, mask.shape[0]), rng.integers(0, 29)] = True
    np.testing.assert_allclose(gridops.distance_transform(mask), brute_distance(mask),
                               rtol=0, atol=1e-9)


def test_distance_transform_without_marks_is_far():
    assert (gridops.distance_transform(np.zeros((4, 5), bool)) >= gridops.NO_MARK).all()


def test_distance_transform_of_one_row_and_one_column():
    mask = np.zeros((1, 9), bool)
    mask[0, 2] = True
    np.testing.assert_array_equal(gridops.distance_transform(mask)[0],
                                  [2, 1, 0, 1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(gridops.distance_transform(mask.T)[:, 0],
                                  [2, 1, 0, 1, 2, 3, 4, 5, 6])


@pytest.mark.parametrize("seed", range(8))
def test_labels_match_breadth_first_search(seed):
    rng = np.random.default_rng(50 + seed)
    h, w = 20 + seed, 33
    free = rng.random((h, w)) > [0.3, 0.45, 0.55, 0.6][seed % 4]
    padded = np.ones((h + 2, w + 2), np.uint8)
    padded[1:-1, 1:-1] = ~free
    labels = gridops.label_components(padded.ravel(), w + 2, True)
    np.testing.assert_array_equal(labels.reshape(h + 2, w + 2)[1:-1, 1:-1], bfs_labels(free))
    assert (labels.reshape(h + 2, w + 2)[0] == 0).all()


def test_diagonal_touch_is_not_a_connection():
    free = np.array([[1, 0], [0, 1]], bool)
    padded = np.ones((4, 4), np.uint8)
    padded[1:-1, 1:-1] = ~free
    labels = gridops.label_components(padded.ravel(), 4, True).reshape(4, 4)[1:-1, 1:-1]
    assert labels[0, 0] != labels[1, 1] and labels.max() == 2


def test_cspace_inflates_and_snaps():
    data = np.zeros((30, 30), np.int8)
    data[15, 12] = 100
    data[0, :] = -1
    grid = make_grid(data, 0.05, 0.0, 0.0)
    cs = gridops.build_cspace(grid, gridops.CSpaceParams(inflation_m=0.155))
    expected = brute_distance((data >= 50) | (data < 0)) * 0.05 <= 0.155
    np.testing.assert_array_equal(cs.blocked, expected)
    assert not cs.blocked[15, 16] and cs.blocked[15, 15]
    row, col, moved, _ = cs.nearest_free(12 * 0.05 + 0.025, 15 * 0.05 + 0.025, 0.3)
    assert not cs.blocked[row, col] and moved == pytest.approx(0.05 * 10 ** 0.5)  # (1, 3) off
    assert cs.nearest_free(12 * 0.05 + 0.025, 15 * 0.05 + 0.025, 0.1)[0] == -1
    assert cs.connected((20, 5), (20, 25)) and cs.free_distance_m[15, 12] == pytest.approx(moved)
    free_grid = gridops.build_cspace(grid, gridops.CSpaceParams(0.155, unknown_is_free=True))
    assert not free_grid.blocked[0, 0] and cs.blocked[0, 0]
