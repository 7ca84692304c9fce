"""The maths of the viz service, apart from rerun and Zenoh: what gets drawn, in world metres.

Everything here is plain numpy and takes sim time as an argument, so it is tested alone.

* `covariance_ellipse`: the k-sigma contour of the estimate's position covariance;
* `scan_to_world`: lidar returns from the robot frame into the map frame;
* `grid_image`: an occupancy grid as the image rows a top-left-first raster wants;
* `PoseHistory` and `ErrorMatcher`: the localization error, estimate against ground truth
  matched by nearest stamp;
* `Trail`: the driven path, decimated by distance and bounded in length;
* `RateGate`: at most one sample per period of sim time (how viz keeps up: it drops, it never
  queues without bound).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle

RESTART_JUMP_S = 1.0
"""A stamp this far behind the newest one means the sim restarted: history is cleared."""
STAMP_EPS_S = 1e-9
"""Slack on period comparisons, so a 0.02 s stream passes a 0.04 s gate every other sample."""


def covariance_ellipse(x: float, y: float, cov_xy: np.ndarray, n_sigma: float = 2.0,
                       n_points: int = 64) -> np.ndarray:
    """The closed polyline (n_points + 1, 2) of the n-sigma ellipse of a 2D Gaussian.

    With the position covariance factored as ``P = V diag(l1, l2) V^T`` (eigen-decomposition of
    the symmetric 2x2 block over x, y), the contour of Mahalanobis distance k is

        p(t) = mu + k * V diag(sqrt(l1), sqrt(l2)) [cos t, sin t]^T,   t in [0, 2 pi].

    For k = 2 it holds 1 - exp(-k^2 / 2) = 86.5 % of the probability mass in 2D (not the 95 % of
    the 1D "2 sigma"). Negative eigenvalues (a numerically indefinite estimate) are clipped to 0.
    """
    p = np.asarray(cov_xy, dtype=float)[:2, :2]
    p = 0.5 * (p + p.T)
    eigvals, eigvecs = np.linalg.eigh(p)
    axes = n_sigma * np.sqrt(np.clip(eigvals, 0.0, None))
    t = np.linspace(0.0, 2.0 * math.pi, n_points + 1)
    circle = np.stack([np.cos(t), np.sin(t)])  # (2, n+1)
    pts = eigvecs @ (axes[:, None] * circle)
    pts[:, -1] = pts[:, 0]  # close exactly
    return pts.T + np.array([x, y])


def scan_to_world(ranges: np.ndarray, angle_min: float, angle_increment: float,
                  range_min: float, range_max: float, x: float, y: float,
                  theta: float) -> np.ndarray:
    """World (n, 2) points of the valid returns of a scan taken at robot pose (x, y, theta).

    Beam i points at ``a_i = angle_min + i * angle_increment`` in the robot frame (the lidar sits
    at the robot's centre, ARCHITECTURE.md); a return of range r lands at

        (x + r cos(theta + a_i), y + r sin(theta + a_i)).

    Beams without a return (inf) or outside [range_min, range_max] are left out.
    """
    r = np.asarray(ranges, dtype=float)
    angles = theta + angle_min + angle_increment * np.arange(r.size)
    valid = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    r, angles = r[valid], angles[valid]
    return np.column_stack([x + r * np.cos(angles), y + r * np.sin(angles)])


def grid_image(data: np.ndarray) -> np.ndarray:
    """Occupancy values as a uint8 raster whose first row is the top (largest y) of the map.

    The grid stores row 0 at ``origin_y`` (the bottom); a raster is read top row first, so the
    rows are flipped. Values keep their meaning as bytes (-1 unknown -> 255, 0..100 as is), the
    ROS map convention that rerun's ``RvizMap`` colormap expects.
    """
    return np.ascontiguousarray(np.flipud(np.asarray(data, dtype=np.int8))).view(np.uint8)


def circle(radius: float, n_points: int = 32) -> np.ndarray:
    """A closed polyline (n_points + 1, 2) of a circle about the origin (the robot footprint)."""
    t = np.linspace(0.0, 2.0 * math.pi, n_points + 1)
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)])


@dataclass(frozen=True)
class StampedPose:
    stamp: float
    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class LocalizationError:
    """|estimate - truth| at one instant: position in metres, heading in radians (wrapped)."""

    stamp: float
    position_m: float
    heading_rad: float
    dt_s: float
    """Stamp gap between the two poses that were matched."""


class PoseHistory:
    """The poses of the last `history_s` seconds of sim time, searchable by nearest stamp."""

    def __init__(self, history_s: float) -> None:
        self.history_s = history_s
        self._poses: deque[StampedPose] = deque()

    def add(self, pose: StampedPose) -> None:
        if self._poses and pose.stamp < self._poses[-1].stamp - RESTART_JUMP_S:
            self._poses.clear()  # the sim restarted: old stamps mean nothing now
        self._poses.append(pose)
        while self._poses and self._poses[0].stamp < pose.stamp - self.history_s:
            self._poses.popleft()

    @property
    def latest(self) -> StampedPose | None:
        return self._poses[-1] if self._poses else None

    def nearest(self, stamp: float, max_dt_s: float) -> StampedPose | None:
        """The pose whose stamp is nearest `stamp`, if within `max_dt_s`; else None."""
        best: StampedPose | None = None
        best_dt = math.inf
        for pose in reversed(self._poses):  # newest first: matches are usually near the end
            dt = abs(pose.stamp - stamp)
            if dt < best_dt:
                best, best_dt = pose, dt
            elif pose.stamp < stamp:
                break  # stamps only get further away from here on
        return best if best_dt <= max_dt_s else None

    def __len__(self) -> int:
        return len(self._poses)


class ErrorMatcher:
    """Localization error, matching each estimate with the truth pose nearest its stamp.

    The two streams arrive on different keys, so an estimate may come before the truth of the
    same instant. An estimate newer than every truth seen waits (bounded) until a truth at or
    after its stamp arrives, so its nearest neighbour is known; older ones resolve at once.
    """

    def __init__(self, history_s: float, max_dt_s: float, max_pending: int = 256) -> None:
        self.max_dt_s = max_dt_s
        self.truth = PoseHistory(history_s)
        self._pending: deque[StampedPose] = deque(maxlen=max_pending)

    def _resolve(self, est: StampedPose) -> LocalizationError | None:
        t = self.truth.nearest(est.stamp, self.max_dt_s)
        if t is None:
            return None
        return LocalizationError(stamp=est.stamp,
                                 position_m=math.hypot(est.x - t.x, est.y - t.y),
                                 heading_rad=abs(wrap_angle(est.theta - t.theta)),
                                 dt_s=abs(est.stamp - t.stamp))

    def add_estimate(self, est: StampedPose) -> list[LocalizationError]:
        latest = self.truth.latest
        if latest is not None and est.stamp <= latest.stamp:
            err = self._resolve(est)
            return [err] if err is not None else []
        if self._pending and est.stamp < self._pending[-1].stamp - RESTART_JUMP_S:
            self._pending.clear()
        self._pending.append(est)
        return []

    def add_truth(self, truth: StampedPose) -> list[LocalizationError]:
        self.truth.add(truth)
        out = []
        while self._pending and self._pending[0].stamp <= truth.stamp:
            err = self._resolve(self._pending.popleft())
            if err is not None:
                out.append(err)
        if self._pending and self._pending[0].stamp > truth.stamp + self.truth.history_s:
            self._pending.clear()  # estimates from a run the truth has left behind
        return out


class Trail:
    """The driven path: a point each time the robot moved `min_step_m`, at most `max_points`.

    `due(stamp)` says whether the strip should be logged again (a point was added and at least
    `period_s` of sim time passed since the last log), so a long run costs O(n) per period, not
    per pose.
    """

    def __init__(self, min_step_m: float, max_points: int, period_s: float) -> None:
        self.min_step_m = min_step_m
        self.period_s = period_s
        self._points: deque[tuple[float, float]] = deque(maxlen=max_points)
        self._last_stamp: float | None = None
        self._last_logged: float | None = None
        self._dirty = False

    def add(self, stamp: float, x: float, y: float) -> bool:
        """Record a pose; True if it became a new point of the trail."""
        if self._last_stamp is not None and stamp < self._last_stamp - RESTART_JUMP_S:
            self._points.clear()
            self._last_logged = None
        self._last_stamp = stamp
        if self._points:
            px, py = self._points[-1]
            if math.hypot(x - px, y - py) < self.min_step_m:
                return False
        self._points.append((x, y))
        self._dirty = True
        return True

    def due(self, stamp: float) -> bool:
        if not self._dirty:
            return False
        if (self._last_logged is None or stamp < self._last_logged
                or stamp - self._last_logged >= self.period_s - STAMP_EPS_S):
            self._last_logged = stamp
            self._dirty = False
            return True
        return False

    def points(self) -> np.ndarray:
        return np.array(self._points, dtype=float).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self._points)


class RateGate:
    """Lets through at most one sample per `period_s` of sim time (0: every sample)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._last: float | None = None

    def allow(self, stamp: float) -> bool:
        if (self._last is None or stamp < self._last
                or stamp - self._last >= self.period_s - STAMP_EPS_S):
            self._last = stamp
            return True
        return False
