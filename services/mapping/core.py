"""The mapping core: a growing log-odds occupancy grid and scan-to-map matching.

Pure: numpy (and `common.gridops`' compiled distance transform, the project's one EDT); no Zenoh,
no threads, no clock. Time enters only as the stamps the caller passes.

**Occupancy grid** (Moravec & Elfes 1985; Thrun, Burgard & Fox, *Probabilistic Robotics*,
ch. 9). Each cell keeps the log-odds of being occupied, ``l = log(p / (1 - p))``, starting at
0 (p = 0.5, unknown). A scan taken at pose (x, y, theta) updates, once per scan and cell:

* ``l += hit_log_odds`` for the cell containing the return point
  ``(x, y) + (r + hit_depth) (cos(theta + a), sin(theta + a))`` of every beam with a return;
* ``l += miss_log_odds`` for every cell the beam crosses before it, up to ``r - free_margin``;
  a beam with no return (``inf``) clears up to ``range_max`` and marks nothing;
* a cell both crossed and hit in one scan counts as hit; ``l`` is clamped to
  [min_log_odds, max_log_odds].

The cells a beam crosses are found by sampling it every half cell, for all beams at once (a
[beams, samples] array), and de-duplicated per scan with boolean masks, so one 360-beam scan is
a handful of vectorised numpy operations (bench/bench_mapping.py times it). The grid is
world-aligned (cell (i, j) spans x in [j res, (j+1) res), y in [i res, (i+1) res)) and grows
by at least ``grow_margin_m`` on a side when a scan reaches past it. `to_grid` publishes
``100`` where ``l > occupied_log_odds``, ``0`` where ``l < free_log_odds``, ``-1`` elsewhere,
cropped to the known cells.

**Scan-to-map matching** (correlative, Olson 2009, "Real-time correlative scan matching",
ICRA; the likelihood field of Thrun et al. ch. 6.4). Before a scan is inserted, the pose is
searched in a window around the EKF pose for the one under which the scan's returns best fit
the map built so far. The score of a pose is the mean, over the returns p_k transformed by it,
of the likelihood field

    L(p) = exp(-d(p)^2 / (2 sigma^2)),   d(p) = distance from p to the nearest occupied cell,

computed with an exact Euclidean distance transform over a window around the robot. d is
measured to the occupied cell's square, not its centre (``d = max(d_centre - res/2, 0)``): the
field is flat over occupied cells, because a return marks the cell it falls in, anywhere in it;
a field peaked at cell centres pulls every return half a cell into its wall and the map creeps.
The returns are taken ``hit_depth_m`` beyond their range, exactly as insertion marks them.

Search: every pose of a coarse lattice (``match_step_xy_m`` x ``match_step_xy_m`` x
``match_step_theta_rad`` over +-``match_window_*``; with the step a whole number of cells the
lattice is one gather), then ``match_refine_levels`` times a 3 x 3 x 3 neighbourhood of the best
pose at half the previous steps; nearest-cell lookups throughout, ties to the smallest
correction. The match is used only when it can be trusted: enough returns, enough occupied
cells near the robot, a best score of at least ``match_min_score``, and a gain over the EKF
pose's score of at least ``match_min_gain`` (smaller gains are range noise at cell borders;
taking them lets the map creep, the classic scan-to-map drift); otherwise the scan goes in at
the EKF pose. The correction (matched pose minus EKF pose) is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import Pose, wrap_angle, wrap_angles
from common.grid import FREE, OCCUPIED, UNKNOWN, make_grid
from common.gridops import distance_transform
from common.messages import OccupancyGrid
from services.mapping.config import MappingConfig


class ScanError(ValueError):
    """A scan the map cannot use (mismatched lengths, non-positive range limits)."""


@dataclass(frozen=True)
class MatchResult:
    pose: Pose
    """The pose the scan is inserted at: the matched pose, or the prior when not `matched`."""
    matched: bool
    score: float
    """Mean likelihood of the returns at `pose` (0 when not computed)."""
    prior_score: float
    """The same at the prior (EKF) pose."""
    reason: str
    """Why the match was not used (empty when it was)."""

    def correction(self, prior: Pose) -> tuple[float, float, float]:
        """(dx m, dy m, dtheta rad): the matched pose minus the prior."""
        return (self.pose[0] - prior[0], self.pose[1] - prior[1],
                wrap_angle(self.pose[2] - prior[2]))


def beam_endpoints(ranges: np.ndarray, angles: np.ndarray, pose: Pose, depth_m: float = 0.0
                   ) -> np.ndarray:
    """World (x, y) of each beam's return, `depth_m` beyond the range; [n, 2]."""
    x, y, th = pose
    r = np.asarray(ranges, dtype=np.float64) + depth_m
    a = np.asarray(angles, dtype=np.float64) + th
    return np.stack([x + r * np.cos(a), y + r * np.sin(a)], axis=1)


def _between_beams(angles: np.ndarray, reach: np.ndarray, resolution: float
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """Virtual free-space beams between neighbouring beams: (robot-frame angles, reach, and
    the distance from which they are needed).

    At long range the beams of a scan diverge (1 degree is 6 cm at 3.5 m, more than a cell), so
    the cells between two beams would stay unknown, a speckle of unknown cells that the planner
    inflates into obstacles. Between two neighbouring beams (angle step within 1.5 times the
    scan's typical step; the last and first beams too when the scan closes the circle), the space
    up to the shorter of their two free reaches is taken as free: `k - 1` evenly spaced virtual
    beams, with k chosen so that they are at most 0.6 cells apart at that reach. Nearer than
    0.6 cells / step the real beams are already that close, so the virtual ones start there.
    They only clear; they never mark a hit.
    """
    none = (np.zeros(0), np.zeros(0), 0.0)
    n = len(angles)
    if n < 2:
        return none
    i0 = np.arange(n)
    i1 = (i0 + 1) % n
    gap = wrap_angles(angles[i1] - angles[i0])
    typical = float(np.median(np.abs(gap[:-1])))
    if typical <= 0.0:
        return none
    pair_reach = np.minimum(reach[i0], reach[i1])
    ok = (np.abs(gap) > 0) & (np.abs(gap) <= 1.5 * typical) & (pair_reach > 0)
    if not ok.any():
        return none
    k = int(math.ceil(float(pair_reach[ok].max()) * typical / (0.6 * resolution)))
    if k < 2:
        return none
    frac = np.arange(1, k) / k
    va = angles[i0][ok, None] + gap[ok, None] * frac[None, :]
    vr = np.repeat(pair_reach[ok], k - 1)
    return va.ravel(), vr, 0.6 * resolution / typical


class LogOddsMap:
    """A world-aligned log-odds grid that grows as the robot sees new space (module docstring)."""

    def __init__(self, config: MappingConfig | None = None) -> None:
        self.config = cfg = config or MappingConfig()
        self.resolution = cfg.resolution_m
        self.row0 = 0
        self.col0 = 0
        """World cell index of array cell [0, 0]."""
        self.log_odds = np.zeros((0, 0), np.float32)
        self.scans = 0

    # -- geometry ------------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return self.log_odds.shape  # type: ignore[return-value]

    def world_cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World cell indices (row, col) of points [n, 2]."""
        inv = 1.0 / self.resolution
        return (np.floor(xy[..., 1] * inv).astype(np.int64),
                np.floor(xy[..., 0] * inv).astype(np.int64))

    def _ensure(self, rmin: int, rmax: int, cmin: int, cmax: int) -> None:
        """Grow the array so world cells rows [rmin, rmax] x cols [cmin, cmax] are inside."""
        h, w = self.shape
        if h and rmin >= self.row0 and rmax < self.row0 + h and cmin >= self.col0 \
                and cmax < self.col0 + w:
            return
        margin = int(math.ceil(self.config.grow_margin_m / self.resolution))
        if h == 0:
            r0, r1 = rmin - margin, rmax + margin + 1
            c0, c1 = cmin - margin, cmax + margin + 1
        else:
            r0 = min(self.row0, rmin - margin) if rmin < self.row0 else self.row0
            c0 = min(self.col0, cmin - margin) if cmin < self.col0 else self.col0
            r1 = max(self.row0 + h, rmax + margin + 1) if rmax >= self.row0 + h \
                else self.row0 + h
            c1 = max(self.col0 + w, cmax + margin + 1) if cmax >= self.col0 + w \
                else self.col0 + w
        grown = np.zeros((r1 - r0, c1 - c0), np.float32)
        if h:
            grown[self.row0 - r0:self.row0 - r0 + h, self.col0 - c0:self.col0 - c0 + w] = \
                self.log_odds
        self.log_odds, self.row0, self.col0 = grown, r0, c0

    # -- insertion -----------------------------------------------------------------------------

    def insert(self, ranges: np.ndarray, angles: np.ndarray, pose: Pose, range_min_m: float,
               range_max_m: float) -> int:
        """Insert one scan taken at world `pose`; returns the number of cells updated.

        `ranges` [n] in metres (``inf``: no return within `range_max_m`; values below
        `range_min_m` or NaN are ignored), `angles` [n] in the robot frame.
        """
        cfg = self.config
        ranges = np.asarray(ranges, dtype=np.float64)
        angles = np.asarray(angles, dtype=np.float64)
        if ranges.shape != angles.shape or ranges.ndim != 1:
            raise ScanError(f"ranges {ranges.shape} and angles {angles.shape} must be equal "
                            "1-D arrays")
        if not (math.isfinite(range_max_m) and 0 <= range_min_m < range_max_m):
            raise ScanError(f"range limits [{range_min_m}, {range_max_m}] are not usable")
        with np.errstate(invalid="ignore"):
            no_return = np.isposinf(ranges)
            hit = np.isfinite(ranges) & (ranges >= range_min_m)
        use = hit | no_return
        if not use.any():
            return 0
        x, y, th = pose
        is_hit = hit[use]
        reach_all = np.zeros(len(ranges))
        reach_all[hit] = np.minimum(ranges[hit], range_max_m) - cfg.free_margin_m
        reach_all[no_return] = range_max_m
        a = angles[use] + th
        reach = reach_all[use]
        start = np.zeros(len(a))
        if cfg.fill_between_beams:
            va, vr, v_from = _between_beams(angles, reach_all, self.resolution)
            a = np.concatenate([a, va + th])
            reach = np.concatenate([reach, vr])
            start = np.concatenate([start, np.full(len(va), v_from)])
        step = self.resolution * 0.5
        n_samples = max(int(math.ceil(float(reach.max()) / step)), 1)
        t = np.arange(n_samples) * step                                  # [S]
        valid = (t[None, :] < reach[:, None]) & (t[None, :] >= start[:, None])  # [B, S]
        ca, sa = np.cos(a), np.sin(a)
        px = (x + ca[:, None] * t[None, :])[valid]
        py = (y + sa[:, None] * t[None, :])[valid]
        end = beam_endpoints(ranges[use][is_hit], angles[use][is_hit], pose, cfg.hit_depth_m)
        fr, fc = self.world_cells(np.stack([px, py], axis=1))
        hr, hc = self.world_cells(end)
        rows = np.concatenate([fr, hr])
        cols = np.concatenate([fc, hc])
        rmin, rmax, cmin, cmax = int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())
        self._ensure(rmin, rmax, cmin, cmax)
        # de-duplicate within the scan's own window: each cell updated at most once
        wh, ww = rmax - rmin + 1, cmax - cmin + 1
        free = np.zeros((wh, ww), bool)
        free[fr - rmin, fc - cmin] = True
        occ = np.zeros((wh, ww), bool)
        occ[hr - rmin, hc - cmin] = True
        free &= ~occ
        r0, c0 = rmin - self.row0, cmin - self.col0
        win = self.log_odds[r0:r0 + wh, c0:c0 + ww]
        win[free] += np.float32(cfg.miss_log_odds)
        win[occ] += np.float32(cfg.hit_log_odds)
        np.clip(win, cfg.min_log_odds, cfg.max_log_odds, out=win)
        self.scans += 1
        return int(free.sum() + occ.sum())

    # -- output --------------------------------------------------------------------------------

    def classes(self) -> np.ndarray:
        """int8 [h, w]: 100 occupied, 0 free, -1 unknown (the whole array)."""
        cfg = self.config
        out = np.full(self.shape, UNKNOWN, np.int8)
        out[self.log_odds < cfg.free_log_odds] = FREE
        out[self.log_odds > cfg.occupied_log_odds] = OCCUPIED
        return out

    def to_grid(self, stamp: float = 0.0, crop: bool = True) -> OccupancyGrid:
        """The map as an OccupancyGrid (-1 unknown, 0 free, 100 occupied), cropped to the known
        cells when `crop` (a 1 x 1 unknown grid at the origin when nothing is known yet)."""
        data = self.classes()
        r0, c0 = self.row0, self.col0
        if data.size == 0:
            data = np.full((1, 1), UNKNOWN, np.int8)
        elif crop:
            known = data != UNKNOWN
            rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
            if len(rows):
                data = data[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
                r0, c0 = r0 + int(rows[0]), c0 + int(cols[0])
        res = self.resolution
        return make_grid(data, res, c0 * res, r0 * res, stamp)

    # -- matching ------------------------------------------------------------------------------

    def likelihood_field(self, x: float, y: float, radius_m: float
                         ) -> tuple[np.ndarray, int, int, int]:
        """The likelihood field over a square window of `radius_m` around (x, y).

        Returns (field [h, w] float64, world row and col of its cell [0, 0], occupied cells in
        the window)."""
        cfg = self.config
        res = self.resolution
        h, w = self.shape
        k = int(math.ceil(radius_m / res))
        cr, cc = int(math.floor(y / res)), int(math.floor(x / res))
        r0, r1 = max(cr - k, self.row0), min(cr + k + 1, self.row0 + h)
        c0, c1 = max(cc - k, self.col0), min(cc + k + 1, self.col0 + w)
        if r0 >= r1 or c0 >= c1:
            return np.zeros((1, 1)), cr, cc, 0
        occ = self.log_odds[r0 - self.row0:r1 - self.row0,
                            c0 - self.col0:c1 - self.col0] > cfg.occupied_log_odds
        n_occ = int(occ.sum())
        if n_occ == 0:
            return np.zeros(occ.shape), r0, c0, 0
        # distance to the nearest occupied cell's square (not its centre): flat on occupied
        # cells, so a return anywhere inside one scores 1 and nothing pulls it to the centre
        d_m = np.maximum(distance_transform(occ) - 0.5, 0.0) * res
        field = np.exp(-(d_m * d_m) / (2.0 * cfg.match_sigma_m ** 2))
        return field, r0, c0, n_occ


def _score_nearest(field: np.ndarray, r0: int, c0: int, res: float, pts: np.ndarray
                   ) -> np.ndarray:
    """Mean field value at points [..., n, 2] (nearest cell; 0 outside)."""
    rows = np.floor(pts[..., 1] / res).astype(np.int64) - r0
    cols = np.floor(pts[..., 0] / res).astype(np.int64) - c0
    h, w = field.shape
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    vals = np.where(inside, field[np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)], 0.0)
    return vals.mean(axis=-1)


def _transform(local: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Robot-frame points [n, 2] under poses [m, 3] -> world points [m, n, 2]."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    px = poses[:, 0, None] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    py = poses[:, 1, None] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    return np.stack([px, py], axis=-1)


def _lattice(half: float, step: float) -> np.ndarray:
    n = int(math.floor(half / step + 1e-9))
    return np.arange(-n, n + 1) * step


def scan_points(ranges: np.ndarray, angles: np.ndarray, range_min_m: float, range_max_m: float,
                max_points: int, depth_m: float = 0.0) -> np.ndarray:
    """Robot-frame returns [n, 2] (finite, within limits, `depth_m` beyond the range, as
    insertion marks them), evenly subsampled to `max_points`."""
    ranges = np.asarray(ranges, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(ranges) & (ranges >= range_min_m) & (ranges <= range_max_m)
    r, a = ranges[ok], angles[ok]
    if len(r) > max_points:
        keep = np.linspace(0, len(r) - 1, max_points).round().astype(np.int64)
        r, a = r[keep], a[keep]
    r = r + depth_m
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def match(grid: LogOddsMap, ranges: np.ndarray, angles: np.ndarray, prior: Pose,
          range_min_m: float, range_max_m: float) -> MatchResult:
    """Correlative scan-to-map matching around `prior` (module docstring)."""
    cfg = grid.config
    res = grid.resolution
    pts = scan_points(ranges, angles, range_min_m, range_max_m, cfg.match_max_points,
                      cfg.hit_depth_m)
    if len(pts) < cfg.match_min_points:
        return MatchResult(prior, False, 0.0, 0.0, f"{len(pts)} returns, fewer than "
                           f"match_min_points ({cfg.match_min_points})")
    reach = float(np.hypot(pts[:, 0], pts[:, 1]).max()) + cfg.match_window_xy_m + 3 * \
        cfg.match_sigma_m
    field, r0, c0, n_occ = grid.likelihood_field(prior[0], prior[1], reach)
    if n_occ < cfg.match_min_map_cells:
        return MatchResult(prior, False, 0.0, 0.0, f"{n_occ} occupied cells near the robot, "
                           f"fewer than match_min_map_cells ({cfg.match_min_map_cells})")
    prior_arr = np.array([prior], dtype=np.float64)
    prior_score = float(_score_nearest(field, r0, c0, res, _transform(pts, prior_arr))[0])

    # coarse lattice, nearest-cell lookups; rows depend on (theta, dy) only and columns on
    # (theta, dx) only, so the lattice costs one gather of [theta, dx, dy, points]
    dxy = _lattice(cfg.match_window_xy_m, cfg.match_step_xy_m)
    dth = _lattice(cfg.match_window_theta_rad, cfg.match_step_theta_rad)
    rot = _transform(pts, np.stack([np.full(len(dth), prior[0]), np.full(len(dth), prior[1]),
                                    prior[2] + dth], axis=1))           # [T, N, 2]
    h, w = field.shape
    cols = np.floor((rot[:, None, :, 0] + dxy[None, :, None]) / res).astype(np.int64) - c0
    rows = np.floor((rot[:, None, :, 1] + dxy[None, :, None]) / res).astype(np.int64) - r0
    ok = (((cols >= 0) & (cols < w))[:, :, None, :] & ((rows >= 0) & (rows < h))[:, None, :, :])
    vals = field[np.clip(rows, 0, h - 1)[:, None, :, :], np.clip(cols, 0, w - 1)[:, :, None, :]]
    scores = np.where(ok, vals, 0.0).mean(axis=-1)                      # [T, X, Y]
    tt, xx, yy = np.meshgrid(dth, dxy, dxy, indexing="ij")
    # ties go to the smallest correction
    size = np.hypot(xx, yy) / cfg.match_step_xy_m + np.abs(tt) / cfg.match_step_theta_rad
    i = int(np.lexsort((size.ravel(), -scores.ravel()))[0])
    best = prior_arr[0] + np.array([xx.flat[i], yy.flat[i], tt.flat[i]])
    best_score = float(scores.flat[i])

    # refinement: 3 x 3 x 3 around the best at half the steps
    sxy, sth = cfg.match_step_xy_m, cfg.match_step_theta_rad
    offs = np.stack(np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0],
                                indexing="ij"), axis=-1).reshape(-1, 3)
    for _ in range(cfg.match_refine_levels):
        sxy, sth = sxy / 2, sth / 2
        cand = best + offs * np.array([sxy, sxy, sth])
        lo = prior_arr[0] - [cfg.match_window_xy_m, cfg.match_window_xy_m,
                             cfg.match_window_theta_rad]
        hi = prior_arr[0] + [cfg.match_window_xy_m, cfg.match_window_xy_m,
                             cfg.match_window_theta_rad]
        cand = np.clip(cand, lo, hi)
        scores = _score_nearest(field, r0, c0, res, _transform(pts, cand))
        i = int(np.argmax(scores))
        if scores[i] > best_score:
            best, best_score = cand[i], float(scores[i])
    if best_score < cfg.match_min_score:
        return MatchResult(prior, False, best_score, prior_score,
                           f"best score {best_score:.2f} below match_min_score "
                           f"({cfg.match_min_score})")
    if best_score < prior_score + cfg.match_min_gain:
        # not clearly better than where the EKF puts the robot: a gain this small is range
        # noise at cell borders, and accepting it would let the map creep (scan-to-map drift)
        return MatchResult(prior, True, prior_score, prior_score, "")
    pose = (float(best[0]), float(best[1]), wrap_angle(float(best[2])))
    return MatchResult(pose, True, best_score, prior_score, "")


class Mapper:
    """What the node drives: match (when enabled) then insert, one scan at a time."""

    def __init__(self, config: MappingConfig | None = None) -> None:
        self.config = config or MappingConfig()
        self.map = LogOddsMap(self.config)

    def add_scan(self, ranges: np.ndarray, angles: np.ndarray, prior: Pose, range_min_m: float,
                 range_max_m: float) -> MatchResult:
        """Align the scan (if enabled) and insert it; the result says where it went."""
        if self.config.match_enabled and self.map.scans > 0:
            result = match(self.map, ranges, angles, prior, range_min_m, range_max_m)
        else:
            result = MatchResult(prior, False, 0.0, 0.0,
                                 "matching disabled" if not self.config.match_enabled
                                 else "first scan")
        self.map.insert(ranges, angles, result.pose, range_min_m, range_max_m)
        return result

    def to_grid(self, stamp: float = 0.0) -> OccupancyGrid:
        return self.map.to_grid(stamp)
