"""The collision monitor's zones as outlines in the map frame, for ``<ns>/controller/zones``.

Pure numpy. The zones themselves are the monitor's (`CollisionMonitor.zone_outlines`: each
zone's centre line in the robot frame and the band's half-width h); this module only draws
them: the set of points within h of a centre line sampled at c_0 .. c_k is, for drawing, the
band bounded by the two offset lines c_i +- h n_i (n_i the unit normal of the local tangent,
from central differences) joined by half-discs of radius h round c_k (ahead) and c_0 (behind).
A centre line of one sample (the robot at the path's end) is a disc. The outline is closed
(its first point repeated last) and brought into the map frame through the robot's pose.

`ZoneReporter` decides when a message goes out: at most every ``period_s`` of sim time while
following, and only when an outline moved by more than ``tolerance_m`` (or the verdict
changed); once an empty message when the controller stops following, so a viewer drops them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from common import messages as m

CAP_POINTS = 9
"""Vertices of each half-disc cap (every 22.5 degrees)."""
PERIOD_S = 0.2
"""5 Hz of sim time at most."""
TOLERANCE_M = 0.005
EMPTY = np.zeros((0, 2))


def band_outline(centre: np.ndarray, half_width_m: float) -> np.ndarray:
    """Closed outline ([n, 2]) of the band of half-width h round a centre line ([k, 2])."""
    c = np.asarray(centre, dtype=float).reshape(-1, 2)
    h = float(half_width_m)
    if len(c) == 0:
        return EMPTY
    if len(c) == 1 or not np.any(np.hypot(*np.diff(c, axis=0).T) > 1e-12):
        a = np.linspace(0.0, 2.0 * math.pi, 4 * (CAP_POINTS - 1) + 1)
        return c[0] + h * np.column_stack((np.cos(a), np.sin(a)))
    t = np.asarray(np.gradient(c, axis=0))  # one axis: one array (the stubs say a tuple)
    norm = np.hypot(t[:, 0], t[:, 1])
    t = t / np.where(norm > 1e-12, norm, 1.0)[:, None]
    n = np.column_stack((-t[:, 1], t[:, 0]))
    left, right = c + h * n, c - h * n

    def cap(p: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Half-disc round p from the offset `start`, turning clockwise (ahead: left to
        right through the front; behind: right to left through the back)."""
        a0 = math.atan2(start[1] - p[1], start[0] - p[0])
        a = a0 - np.linspace(0.0, math.pi, CAP_POINTS)[1:-1]
        return p + h * np.column_stack((np.cos(a), np.sin(a)))

    ring = np.vstack((left, cap(c[-1], left[-1]), right[::-1], cap(c[0], right[0])))
    return np.vstack((ring, ring[:1]))


def to_map(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Robot-frame points into the map frame at `pose` (x, y, theta)."""
    x, y, th = pose
    ct, st = math.cos(th), math.sin(th)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack((x + ct * p[:, 0] - st * p[:, 1], y + st * p[:, 0] + ct * p[:, 1]))


def outlines(zones: dict[str, Any], pose: tuple[float, float, float]
             ) -> tuple[np.ndarray, np.ndarray]:
    """(stop, slow) outlines in the map frame from `CollisionMonitor.zone_outlines`' answer
    (a zone's own ``<zone>_half_width`` when it gives one, else the common ``half_width``)."""
    out = []
    for name in ("stop", "slow"):
        h = zones.get(f"{name}_half_width", zones["half_width"])
        out.append(to_map(band_outline(zones[name], float(np.max(h))), pose))
    return out[0], out[1]


class ZoneReporter:
    """When to publish the zones (module docstring); one controller, one thread."""

    def __init__(self, period_s: float = PERIOD_S, tolerance_m: float = TOLERANCE_M) -> None:
        self.period_s = period_s
        self.tolerance_m = tolerance_m
        self._sent: m.MonitorZones | None = None
        self._next_s = -math.inf

    def due(self, stamp: float) -> bool:
        """Whether `following` may send at `stamp` (so the zones need drawing at all)."""
        if stamp < self._next_s - 1.0:  # the clock went back (sim restart): start over
            self._next_s = -math.inf
        return stamp + 1e-9 >= self._next_s

    def following(self, stamp: float, goal_id: str, stop: np.ndarray, slow: np.ndarray,
                  zone: str) -> m.MonitorZones | None:
        """The message to publish now while following, or None (too soon, or unchanged)."""
        if not self.due(stamp):
            return None
        last = self._sent
        if last is not None and last.goal_id == goal_id and last.zone == zone and \
                _close(last.stop, stop, self.tolerance_m) and \
                _close(last.slow, slow, self.tolerance_m):
            return None
        self._sent = m.MonitorZones(stamp=stamp, goal_id=goal_id, stop=stop, slow=slow,
                                    zone=zone)
        self._next_s = stamp + self.period_s
        return self._sent

    def stopped(self, stamp: float, goal_id: str) -> m.MonitorZones | None:
        """One empty message after zones were sent (None when none were, or already)."""
        last = self._sent
        if last is None or len(last.stop) == 0:
            return None
        self._sent = m.MonitorZones(stamp=stamp, goal_id=goal_id, stop=EMPTY, slow=EMPTY)
        self._next_s = -math.inf
        return self._sent


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= tol))
