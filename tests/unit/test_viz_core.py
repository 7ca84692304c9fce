"""The maths of viz, alone: ellipses, scans in the world, grid rasters, stamp matching, trails."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.viz import core
from services.viz.core import ErrorMatcher, PoseHistory, RateGate, StampedPose, Trail


def _random_spd(rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(size=(2, 2))
    return a @ a.T + 1e-3 * np.eye(2)


@pytest.mark.parametrize("seed", range(5))
def test_ellipse_points_are_at_mahalanobis_distance_k(seed):
    rng = np.random.default_rng(seed)
    p = _random_spd(rng)
    mx, my = rng.normal(size=2)
    pts = core.covariance_ellipse(mx, my, p, n_sigma=2.0, n_points=48)
    assert pts.shape == (49, 2)
    d = pts - [mx, my]
    maha = np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(p), d))
    assert maha == pytest.approx(np.full(49, 2.0), rel=1e-9)
    assert pts[0] == pytest.approx(pts[-1])


def test_ellipse_of_axis_aligned_covariance_has_k_sigma_semi_axes():
    pts = core.covariance_ellipse(1.0, -2.0, np.diag([0.3 ** 2, 0.1 ** 2, 9.0]), n_sigma=2.0)
    assert pts[:, 0].max() - 1.0 == pytest.approx(0.6, rel=1e-3)
    assert pts[:, 1].max() + 2.0 == pytest.approx(0.2, rel=1e-3)


def test_ellipse_of_a_degenerate_covariance_collapses_without_nan():
    pts = core.covariance_ellipse(0.5, 0.5, np.array([[1e-2, 0.0], [0.0, -1e-12]]))
    assert np.isfinite(pts).all()
    assert pts[:, 1] == pytest.approx(np.full(len(pts), 0.5))


def test_scan_to_world_rotates_and_translates_each_beam():
    # Robot at (1, 2) facing +y: the beam at 0 rad in the robot frame points along world +y.
    ranges = np.array([1.0, np.inf, 0.05, 2.0], dtype=np.float32)
    pts = core.scan_to_world(ranges, angle_min=0.0, angle_increment=math.pi / 2,
                             range_min=0.12, range_max=3.5, x=1.0, y=2.0, theta=math.pi / 2)
    # beam 1 has no return, beam 2 is under range_min; beam 3 (3 pi/2 in the robot frame)
    # points along world +x... rotated by pi/2: 2 pi, i.e. +x.
    assert pts == pytest.approx(np.array([[1.0, 3.0], [3.0, 2.0]]), abs=1e-6)


def test_scan_to_world_matches_a_beam_by_beam_loop():
    rng = np.random.default_rng(3)
    ranges = rng.uniform(0.0, 4.0, 360).astype(np.float32)
    ranges[rng.integers(0, 360, 30)] = np.inf
    x, y, th = 0.3, -1.2, 2.5
    a0, da = -math.pi, 2 * math.pi / 360
    want = [(x + r * math.cos(th + a0 + i * da), y + r * math.sin(th + a0 + i * da))
            for i, r in enumerate(ranges.astype(float)) if math.isfinite(r) and 0.12 <= r <= 3.5]
    got = core.scan_to_world(ranges, a0, da, 0.12, 3.5, x, y, th)
    assert got == pytest.approx(np.array(want), abs=1e-9)


def test_grid_image_puts_the_origin_row_at_the_bottom_and_keeps_values_as_bytes():
    data = np.zeros((3, 4), dtype=np.int8)
    data[0, :] = 100  # row 0: at origin_y, the bottom of the map
    data[2, 1] = -1
    img = core.grid_image(data)
    assert img.dtype == np.uint8 and img.shape == (3, 4) and img.flags["C_CONTIGUOUS"]
    assert (img[-1] == 100).all()  # raster's last row is the bottom
    assert img[0, 1] == 255  # unknown -> 255, the value RvizMap reads as unknown
    assert img[1].tolist() == [0, 0, 0, 0]


def test_pose_history_nearest_within_tolerance():
    h = PoseHistory(history_s=1.0)
    for i in range(100):
        h.add(StampedPose(i * 0.02, float(i), 0.0, 0.0))
    assert h.nearest(1.0, 0.05).x == 50.0
    assert h.nearest(1.009, 0.05).x == 50.0
    assert h.nearest(1.011, 0.05).x == 51.0
    assert h.nearest(5.0, 0.05) is None
    assert h.nearest(0.5, 0.05) is None  # pruned: older than 1 s behind the newest
    assert len(h) == 51


def test_pose_history_forgets_a_previous_run_when_the_clock_restarts():
    h = PoseHistory(history_s=10.0)
    h.add(StampedPose(50.0, 1.0, 0.0, 0.0))
    h.add(StampedPose(0.0, 2.0, 0.0, 0.0))
    assert len(h) == 1 and h.latest.x == 2.0


def test_error_matcher_waits_for_the_truth_of_its_instant():
    em = ErrorMatcher(history_s=2.0, max_dt_s=0.015)
    em.add_truth(StampedPose(0.00, 0.0, 0.0, 0.0))
    # The estimate of t=0.02 arrives before its truth: it must not be matched with t=0.00.
    assert em.add_estimate(StampedPose(0.02, 1.03, 0.04, 0.1)) == []
    out = em.add_truth(StampedPose(0.02, 1.0, 0.0, 0.05))
    assert len(out) == 1
    assert out[0].stamp == 0.02 and out[0].dt_s == 0.0
    assert out[0].position_m == pytest.approx(0.05)
    assert out[0].heading_rad == pytest.approx(0.05)


def test_error_matcher_wraps_heading_and_skips_unmatched_estimates():
    em = ErrorMatcher(history_s=2.0, max_dt_s=0.01)
    em.add_truth(StampedPose(1.0, 0.0, 0.0, -math.pi + 0.01))
    (err,) = em.add_estimate(StampedPose(1.0, 0.0, 0.0, math.pi - 0.01))
    assert err.heading_rad == pytest.approx(0.02)
    assert em.add_estimate(StampedPose(0.5, 0.0, 0.0, 0.0)) == []  # no truth near 0.5


def test_trail_decimates_by_distance_and_is_bounded():
    tr = Trail(min_step_m=0.1, max_points=5, period_s=0.0)
    added = [tr.add(i * 0.1, i * 0.04, 0.0) for i in range(30)]
    # 0.04 m steps: a point every third step (0.12 m >= 0.1 m), up to 1.08 of the 1.16 m driven
    assert sum(added) == 10
    assert len(tr) == 5
    assert tr.points()[:, 0] == pytest.approx([0.60, 0.72, 0.84, 0.96, 1.08], abs=1e-9)


def test_trail_is_due_at_most_once_per_period_and_only_when_it_grew():
    tr = Trail(min_step_m=0.0, max_points=100, period_s=0.5)
    tr.add(0.0, 0.0, 0.0)
    assert tr.due(0.0)
    tr.add(0.2, 1.0, 0.0)
    assert not tr.due(0.2)
    assert tr.due(0.5)
    assert not tr.due(0.9)  # nothing new since
    tr.add(10.0, 2.0, 0.0)
    tr.add(0.0, 5.0, 5.0)  # the sim restarted: a new trail
    assert len(tr) == 1 and tr.due(0.0)


def test_rate_gate_halves_a_50_hz_stream_at_25_hz():
    gate = RateGate(0.04)
    passed = [i for i in range(100) if gate.allow(i * 0.02)]
    assert passed == list(range(0, 100, 2))
    everything = RateGate(0.0)
    assert all(everything.allow(i * 0.02) for i in range(10))
    assert gate.allow(0.0)  # back in time (a restart): let it through
