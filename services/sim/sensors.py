"""Exteroceptive sensors: the LDS-01 lidar and the landmark range-bearing sensor.

Both cast rays against the same static geometry as the physics. Two casters agree on it:

* `PymunkCaster` asks pymunk (``Space.segment_query_first`` per beam, robot excluded by a
  shape filter): exactly the shapes the robot collides with;
* `NumpyCaster` intersects all beams with all polygon edges and circles at once (numpy),
  the ray ``p + t d`` against edge ``a + u (b - a)``::

      t = ((a - p) x e) / (d x e),   u = ((a - p) x d) / (d x e),   e = b - a,  0 <= u <= 1

  and against a circle ``|p + t d - c| = r``: ``t = -beta - sqrt(beta^2 - gamma)`` with
  ``beta = d . (p - c)``, ``gamma = |p - c|^2 - r^2``. Shapes farther than the range are culled
  first. bench/bench_sim.py compares the two; the sim uses the faster.

Lidar model: the true range to the first surface along each beam plus N(0, sigma^2), clipped to
[range_min, range_max]; ``inf`` where no surface lies within range_max. The scanner sits at the
robot's centre. Landmarks are points (no body, invisible to the lidar); one is observed when it
is within max_range of the robot and the segment to it crosses no obstacle, as
``range = |l - p| + N(0, s_r^2)``, ``bearing = wrap(atan2(l - p) - theta + N(0, s_b^2))``.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import pymunk

from common.geometry import wrap_angle
from common.robot import LidarModel
from services.sim.config import LandmarkSensorConfig
from services.sim.shapes import Circle, Polygon
from services.sim.worlds import LandmarkSpec

CAT_OBSTACLE = 0b01
CAT_ROBOT = 0b10
OBSTACLE_FILTER = pymunk.ShapeFilter(categories=CAT_ROBOT, mask=CAT_OBSTACLE)
"""What a sensor ray may hit: obstacles only, never the robot's own body."""


class Caster(Protocol):
    def cast(self, x: float, y: float, angles: np.ndarray, max_range_m: float) -> np.ndarray:
        """Distance along each world-frame angle to the first obstacle (inf: none in range)."""

    def blocked(self, x: float, y: float, tx: float, ty: float) -> bool:
        """Whether an obstacle lies strictly between (x, y) and (tx, ty)."""


class PymunkCaster:
    def __init__(self, space: pymunk.Space) -> None:
        self.space = space

    def cast(self, x: float, y: float, angles: np.ndarray, max_range_m: float) -> np.ndarray:
        out = np.full(len(angles), np.inf)
        query = self.space.segment_query_first
        start = (x, y)
        ex = (x + max_range_m * np.cos(angles)).tolist()
        ey = (y + max_range_m * np.sin(angles)).tolist()
        for i in range(len(out)):
            hit = query(start, (ex[i], ey[i]), 0.0, OBSTACLE_FILTER)
            if hit is not None:
                out[i] = hit.alpha * max_range_m
        return out

    def blocked(self, x: float, y: float, tx: float, ty: float) -> bool:
        dist = math.hypot(tx - x, ty - y)
        hit = self.space.segment_query_first((x, y), (tx, ty), 0.0, OBSTACLE_FILTER)
        return hit is not None and hit.alpha * dist < dist - 1e-6


class NumpyCaster:
    def __init__(self, polygons: tuple[Polygon, ...], circles: tuple[Circle, ...]) -> None:
        if polygons:
            starts, ends = zip(*(p.edges() for p in polygons))
            self.a = np.concatenate(starts)
            self.e = np.concatenate(ends) - self.a
        else:
            self.a = self.e = np.zeros((0, 2))
        self.c = np.array([[c.x, c.y] for c in circles]).reshape(-1, 2)
        self.r = np.array([c.radius_m for c in circles])
        # culling: each edge's midpoint and half-length
        self.mid = self.a + self.e / 2
        self.half = np.hypot(self.e[:, 0], self.e[:, 1]) / 2

    def _near(self, x: float, y: float, reach: float) -> tuple[np.ndarray, ...]:
        de = np.hypot(self.mid[:, 0] - x, self.mid[:, 1] - y) <= reach + self.half
        dc = np.hypot(self.c[:, 0] - x, self.c[:, 1] - y) <= reach + self.r
        return self.a[de], self.e[de], self.c[dc], self.r[dc]

    def _first_hit(self, x: float, y: float, dx: np.ndarray, dy: np.ndarray, reach: float
                   ) -> np.ndarray:
        """Smallest t >= 0 along unit directions (dx, dy) (one per ray), inf if none."""
        a, e, c, r = self._near(x, y, reach)
        best = np.full(len(dx), np.inf)
        if len(a):
            apx, apy = a[:, 0] - x, a[:, 1] - y                      # [E]
            denom = dx[:, None] * e[None, :, 1] - dy[:, None] * e[None, :, 0]   # d x e, [B, E]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (apx[None, :] * e[None, :, 1] - apy[None, :] * e[None, :, 0]) / denom
                u = (apx[None, :] * dy[:, None] - apy[None, :] * dx[:, None]) / denom
            ok = (np.abs(denom) > 1e-12) & (t >= 0) & (u >= 0) & (u <= 1)
            best = np.minimum(best, np.where(ok, t, np.inf).min(axis=1))
        if len(c):
            pcx, pcy = x - c[:, 0], y - c[:, 1]
            beta = dx[:, None] * pcx[None, :] + dy[:, None] * pcy[None, :]
            gamma = pcx * pcx + pcy * pcy - r * r
            disc = beta * beta - gamma[None, :]
            with np.errstate(invalid="ignore"):
                root = np.sqrt(disc)
            t = -beta - root
            # inside a circle (gamma < 0): the exit point; a sensor there is already in contact
            t = np.where(gamma[None, :] < 0, -beta + root, t)
            ok = (disc >= 0) & (t >= 0)
            best = np.minimum(best, np.where(ok, t, np.inf).min(axis=1))
        return best

    def cast(self, x: float, y: float, angles: np.ndarray, max_range_m: float) -> np.ndarray:
        t = self._first_hit(x, y, np.cos(angles), np.sin(angles), max_range_m)
        return np.where(t <= max_range_m, t, np.inf)

    def blocked(self, x: float, y: float, tx: float, ty: float) -> bool:
        dist = math.hypot(tx - x, ty - y)
        if dist <= 0:
            return False
        t = self._first_hit(x, y, np.array([(tx - x) / dist]), np.array([(ty - y) / dist]), dist)
        return bool(t[0] < dist - 1e-6)


class Lidar:
    """LDS-01: `beams` rays counter-clockwise from `angle_min_rad` in the robot frame."""

    def __init__(self, cfg: LidarModel, caster: Caster, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.caster = caster
        self.rng = rng
        self.angle_increment = cfg.angle_increment_rad
        self.angles = cfg.angle_min_rad + self.angle_increment * np.arange(cfg.beams)

    def true_ranges(self, x: float, y: float, theta: float) -> np.ndarray:
        return self.caster.cast(x, y, self.angles + theta, self.cfg.range_max_m)

    def scan(self, x: float, y: float, theta: float) -> np.ndarray:
        """Noisy ranges, float32, inf where nothing is within range_max."""
        true = self.true_ranges(x, y, theta)
        hit = np.isfinite(true)
        noisy = true + self.rng.standard_normal(len(true)) * self.cfg.range_sigma_m
        out = np.where(hit, np.clip(noisy, self.cfg.range_min_m, self.cfg.range_max_m), np.inf)
        return out.astype(np.float32)


class LandmarkSensor:
    def __init__(self, cfg: LandmarkSensorConfig, landmarks: tuple[LandmarkSpec, ...],
                 caster: Caster, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.landmarks = landmarks
        self.caster = caster
        self.rng = rng
        self._xy = np.array([[lm.x, lm.y] for lm in landmarks]).reshape(-1, 2)

    def visible(self, x: float, y: float) -> list[int]:
        """Indices of the landmarks within range and in line of sight of (x, y)."""
        d = np.hypot(self._xy[:, 0] - x, self._xy[:, 1] - y)
        return [int(i) for i in np.flatnonzero(d <= self.cfg.max_range_m)
                if not self.caster.blocked(x, y, *self._xy[i])]

    def observe(self, x: float, y: float, theta: float) -> list[tuple[int, float, float]]:
        """(id, range m, bearing rad) for each visible landmark, with noise; none whose measured
        range is below min_range_m."""
        out = []
        for i in self.visible(x, y):
            lx, ly = self._xy[i]
            true_r = math.hypot(lx - x, ly - y)
            n_r, n_b = self.rng.standard_normal(2)
            rng_m = true_r + n_r * self.cfg.range_sigma_m
            if rng_m < self.cfg.min_range_m:
                continue
            bearing = wrap_angle(math.atan2(ly - y, lx - x) - theta + n_b * self.cfg.bearing_sigma_rad)
            out.append((self.landmarks[i].id, rng_m, bearing))
        return out
