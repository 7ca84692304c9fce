"""The collision monitor's zones drawn for <ns>/controller/zones: outlines and when they go out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.controller.collision_monitor import CollisionMonitor, band_centreline
from services.controller.zones import ZoneReporter, band_outline, outlines, to_map


def distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    den = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    out = []
    for p in points:
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / den, 0.0, 1.0)
        near = a + t[:, None] * ab
        out.append(np.min(np.hypot(*(near - p).T)))
    return np.array(out)


@pytest.mark.parametrize("path", [
    None,                                                         # straight ahead
    np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.4]]),               # a corner to the left
    np.column_stack((np.sin(np.linspace(0, 1.2, 30)),             # an arc
                     1.0 - np.cos(np.linspace(0, 1.2, 30)))),
])
def test_the_outline_lies_at_the_half_width_round_the_centre_line(path):
    centre = band_centreline(path, 0.6, 1.0)
    h = 0.125
    ring = band_outline(centre, h)
    np.testing.assert_array_equal(ring[0], ring[-1])              # closed
    d = distance_to_polyline(ring, centre)
    # on a straight or gently curved line every vertex is h from it; at a sharp corner the
    # offset of the inside can come closer (the band there is filled anyway), never farther
    assert d.max() == pytest.approx(h, abs=1e-6)
    if path is None:
        assert d.min() == pytest.approx(h, abs=1e-6)
        # the front cap reaches h beyond the end, the back cap h behind the robot
        assert ring[:, 0].max() == pytest.approx(0.6 + h) and ring[:, 0].min() == \
            pytest.approx(-h)


def test_one_sample_is_a_disc_and_none_is_empty():
    ring = band_outline(np.array([[1.0, 2.0]]), 0.2)
    np.testing.assert_allclose(np.hypot(ring[:, 0] - 1.0, ring[:, 1] - 2.0), 0.2)
    assert band_outline(np.zeros((0, 2)), 0.2).shape == (0, 2)


def test_outlines_come_from_the_monitor_and_go_into_the_map_frame():
    monitor = CollisionMonitor()
    zones = monitor.zone_outlines(0.2)
    pose = (2.0, -1.0, math.pi / 2)
    stop, slow = outlines(zones, pose)
    h = float(zones["half_width"][0])
    # straight ahead of a robot facing +y: the zones run up the y axis from (2, -1)
    for ring, centre in ((stop, zones["stop"]), (slow, zones["slow"])):
        np.testing.assert_allclose(distance_to_polyline(ring, to_map(centre, pose)), h,
                                   atol=1e-9)
        assert ring[:, 1].max() == pytest.approx(-1.0 + centre[-1, 0] + h)
    assert slow[:, 1].max() > stop[:, 1].max()                     # the slow zone is longer
    np.testing.assert_allclose(to_map(np.array([[1.0, 0.0]]), pose), [[2.0, 0.0]], atol=1e-12)


def ring(x: float) -> np.ndarray:
    return band_outline(np.array([[x, 0.0], [x + 0.3, 0.0]]), 0.1)


def test_reporter_sends_at_most_5_hz_only_changes_and_one_empty_at_the_end():
    rep = ZoneReporter()
    sent = [rep.following(0.05 * k, "g", ring(0.01 * k), ring(0.02 * k), "clear")
            for k in range(41)]                                    # 2 s of ticks at 20 Hz
    stamps = [s.stamp for s in sent if s is not None]
    assert stamps == pytest.approx([0.2 * k for k in range(11)])
    # blocked, standing still: one message for the change, then nothing new to say
    assert rep.following(3.0, "g", ring(0.4), ring(0.8), "stop") is not None
    assert all(rep.following(3.0 + 0.05 * k, "g", ring(0.4), ring(0.8), "stop") is None
               for k in range(1, 20))
    rep2 = ZoneReporter()
    assert rep2.following(0.0, "g", ring(0.0), ring(0.0), "stop") is not None
    assert all(rep2.following(0.2 * k, "g", ring(0.0), ring(0.0), "stop") is None
               for k in range(1, 10))
    assert rep2.following(2.0, "g", ring(0.0), ring(0.0), "slow") is not None
    end = rep2.stopped(2.1, "g")
    assert end is not None and end.stop.shape == (0, 2) and end.slow.shape == (0, 2)
    assert rep2.stopped(2.2, "g") is None                          # once
    assert ZoneReporter().stopped(0.0, "g") is None                # nothing was ever sent
    # a sim restart (the clock back) does not silence it
    assert rep2.following(50.0, "h", ring(0.0), ring(0.0), "clear") is not None
    assert rep2.following(0.1, "h", ring(1.0), ring(1.0), "clear") is not None
