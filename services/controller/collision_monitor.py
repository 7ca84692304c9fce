"""Collision monitor: a stop zone and a slow-down zone ahead of the footprint, along the path.

Pure numpy; no Zenoh, no clock. The controller calls `CollisionMonitor.check(points, v_mps,
path_ahead)` on every tick with the latest scan's points and caps its linear speed at the
returned scale times its maximum speed (a cap, not a factor, so it does not compound with the
path follower's own regulation); scale 0 is "stop", which the controller reports as
``blocked`` to the navigator. After Nav2's ``nav2_collision_monitor`` (its Stop / Slowdown
polygons, and the "approach" model's time to collision), with the zones laid along the path
the robot is about to drive rather than straight ahead, so a turn does not hide an obstacle
and a wall beside a straight corridor does not count.

Zones. The robot, a disc of radius r, will sweep the band of half-width
``r + lateral_margin_m`` around the path ahead (its own centre first, in the robot frame). A
lidar return at arc length s along that band is reached after s of travel, in
``ttc = s / |v|``. With ``L_stop = stop_margin_m + |v| stop_time_s`` and
``L_slow = slow_margin_m + |v| slow_time_s`` (the zones grow with speed):

* stop zone: at least ``min_points`` returns with s <= L_stop (or inside the footprint):
  scale 0; a return already within the band at the robot counts unless the path leads away
  from it (never nearer over the stop zone, and 1 cm farther at its end), so a robot pressed
  against a wall or a walker beside it can drive away, and not slide along it;
* slow-down zone: the nearest return at s <= L_slow beyond the stop zone, in the band or
  abreast of the path ahead within ``r + slow_lateral_margin_m`` of it (someone about to step
  in front, a door frame; such a return counts at the travel s that brings the footprint's
  front level with it):
  ``scale = min_scale + (1 - min_scale) (s - L_stop) / (L_slow - L_stop)``, so the robot
  arrives at the stop zone's edge slowly instead of braking hard there;
* else scale 1.

Approaching returns (`moving_returns`, `time_to_contact`). The zones see where returns are,
not where they go: a walker crossing at 0.7 m/s steps into the stop zone of a robot at 0.22 m/s
between two scans. Each return near the robot is matched to the nearest return of the previous
scan (both in the map frame); its displacement, less the scans' common shift (the median
displacement of all matched returns: a pose correction moves every return alike), over the
scans' interval is its velocity, and one faster than ``approach_min_speed_mps`` is moving (the
leading surface of a walker moves by its speed along its normal; a wall's returns match
returns on the same wall). With the robot at the origin driving at v along its heading, a
moving return at p with velocity u is in contact with the footprint (plus
``approach_margin_m``) when ``|p + (u - (v, 0)) t| <= r`` for some t in [0, horizon]; the
controller stops (``blocked``) when ``min_points`` returns would be within
``approach_horizon_s``; and when ``min_points`` moving returns are within ``approach_hold_m``
of the footprint on the side it drives toward, whichever way they move (a walker passing
across its front, or touching it). Stopped, the robot cannot be at fault; a walker that does
not yield and walks on into it is the walker's doing.

``min_points`` (2) ignores a single stray return (the LDS-01's range noise). The band follows
the path to its end and no farther (the robot stops there: a goal 2 cm from a wall is not
"blocked"; at the end sample the half-width is the footprint's alone); without a path (a
recovery motion, or backing up) it is the straight line in the direction of travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.config import require

APPROACH_EPS_M = 1e-3
"""Tolerance of "not nearer" along the band (float noise of the samples)."""
ABEAM_M = 0.005
"""A return in the band at the robot may be left only if it lies no more than this ahead of
the robot's centre along its heading, or farther than the footprint radius + this to the side
(straight on would not touch it)."""
RECEDE_M = 0.01
"""A return already in the band recedes when, over the stop zone's length of path, the band's
centre line ends up this much farther from it (and never nearer on the way)."""
SAMPLE_STEP_M = 0.02
"""Spacing of the band's centre-line samples (the footprint is 0.21 m across)."""


@dataclass(frozen=True)
class CollisionMonitorConfig:
    """The zones' parameters (a profile's ``[controller.collision_monitor]``)."""

    footprint_radius_m: float = 0.105
    lateral_margin_m: float = 0.02
    """Added to the footprint radius across the path: how close beside it a return stops."""
    slow_lateral_margin_m: float = 0.25
    """Added to the footprint radius across the path: how close beside it a return slows."""
    stop_margin_m: float = 0.05
    """Stop zone length at standstill, beyond the footprint."""
    stop_time_s: float = 0.4
    """Stop zone growth with speed: time to collision at which the robot stops."""
    slow_margin_m: float = 0.25
    slow_time_s: float = 2.0
    """Slow-down zone growth with speed."""
    min_scale: float = 0.25
    """Speed scale at the stop zone's edge (the slow-down zone ramps from it to 1)."""
    min_points: int = 2
    approach_horizon_s: float = 1.0
    """Stop when moving returns would reach the footprint within this (0: no such check)."""
    approach_min_speed_mps: float = 0.2
    """A return faster than this (after the scans' common shift) is moving."""
    approach_radius_m: float = 1.5
    """Only returns this near the robot are matched (walkers 1.2 m/s, closing 1.4 m/s)."""
    approach_margin_m: float = 0.05
    approach_hold_m: float = 0.15
    """A moving return this near the footprint, on the side the robot drives toward, holds
    the robot whatever way it moves (a walker passing beside it or just touching it)."""

    def __post_init__(self) -> None:
        p = "controller.collision_monitor"
        for name in ("footprint_radius_m", "lateral_margin_m", "slow_lateral_margin_m",
                     "stop_margin_m", "stop_time_s", "slow_margin_m", "slow_time_s",
                     "approach_horizon_s", "approach_min_speed_mps", "approach_radius_m",
                     "approach_margin_m", "approach_hold_m"):
            v = getattr(self, name)
            require(math.isfinite(v) and v >= 0.0, f"{p}.{name}", f"must be >= 0, got {v}")
        require(self.footprint_radius_m > 0.0, f"{p}.footprint_radius_m",
                f"must be > 0, got {self.footprint_radius_m}")
        require(self.slow_lateral_margin_m >= self.lateral_margin_m,
                f"{p}.slow_lateral_margin_m", f"must be >= lateral_margin_m "
                f"({self.lateral_margin_m}), got {self.slow_lateral_margin_m}")
        require(self.slow_margin_m >= self.stop_margin_m, f"{p}.slow_margin_m",
                f"must be >= stop_margin_m ({self.stop_margin_m}), got {self.slow_margin_m}")
        require(self.slow_time_s >= self.stop_time_s, f"{p}.slow_time_s",
                f"must be >= stop_time_s ({self.stop_time_s}), got {self.slow_time_s}")
        require(0.0 < self.min_scale <= 1.0, f"{p}.min_scale",
                f"must be in (0, 1], got {self.min_scale}")
        require(self.min_points >= 1, f"{p}.min_points", f"must be >= 1, got {self.min_points}")


@dataclass(frozen=True)
class MonitorResult:
    scale: float
    """Cap the linear speed at this times the maximum speed (0: stop)."""
    zone: str
    """"stop", "slow" or "clear"."""
    reason: str
    """Empty when clear; else what is where, for FollowState.reason and the logs."""
    distance_m: float
    """Travel along the path to the nearest return in the band (inf: none within L_slow)."""
    stop_length_m: float
    slow_length_m: float
    v_cap_mps: float = math.inf
    """A cap on |v| in m/s besides `scale` (an obstacle on the commanded arc: the speed whose
    stop zone ends short of it)."""


def moving_returns(now_xy: np.ndarray, before_xy: np.ndarray | None, dt_s: float,
                   centre_xy: tuple[float, float], cfg: CollisionMonitorConfig) -> np.ndarray:
    """[k, 4] (x, y, vx, vy), map frame: the returns of the scan `now_xy` within
    ``approach_radius_m`` of `centre_xy` that moved since the scan `before_xy`, `dt_s` earlier
    (module docstring). Empty when there is nothing to compare."""
    none = np.zeros((0, 4))
    if before_xy is None or len(before_xy) == 0 or len(now_xy) == 0 or not dt_s > 0.0:
        return none
    now = np.asarray(now_xy, dtype=float).reshape(-1, 2)
    before = np.asarray(before_xy, dtype=float).reshape(-1, 2)
    cx, cy = centre_xy
    reach = cfg.approach_radius_m
    now = now[np.hypot(now[:, 0] - cx, now[:, 1] - cy) <= reach]
    before = before[np.hypot(before[:, 0] - cx, before[:, 1] - cy) <= reach + 0.5]
    if len(now) < 3 or len(before) == 0:
        return none
    d2 = (now[:, None, 0] - before[None, :, 0]) ** 2 + (now[:, None, 1] - before[None, :, 1]) ** 2
    disp = now - before[np.argmin(d2, axis=1)]
    disp -= np.median(disp, axis=0)
    vel = disp / dt_s
    moving = np.hypot(vel[:, 0], vel[:, 1]) >= cfg.approach_min_speed_mps
    return np.column_stack((now[moving], vel[moving]))


def mover_reason(contact_s: float, v_mps: float) -> str:
    """Why the robot holds for a mover that `time_to_contact` found, driving at `v_mps`: the
    contact ahead in time, or a walker at its front (behind it, reversing) now."""
    if contact_s > 0.0:
        return f"something moving toward the robot, contact in {contact_s:.2f} s"
    return "something moving " + ("behind the robot" if v_mps < 0.0 else "at the robot's front")


def time_to_contact(movers_robot: np.ndarray | None, v_mps: float,
                    cfg: CollisionMonitorConfig) -> float:
    """The time (s, >= 0) at which the `min_points`-th of the moving returns (robot frame:
    x, y, vx, vy) comes within the footprint plus ``approach_margin_m`` of the robot driving
    at `v_mps` along its heading; inf when fewer do within ``approach_horizon_s``. A moving
    return within ``approach_hold_m`` of the footprint and ahead of the robot's centre in the
    direction of travel is a contact now, whichever way it moves: a walker passing across
    the robot's front, or one already touching it, closes in on no straight line, and a
    robot creeping or starting off into it is the one at fault."""
    if movers_robot is None or len(movers_robot) == 0 or cfg.approach_horizon_s <= 0.0:
        return math.inf
    m = np.asarray(movers_robot, dtype=float).reshape(-1, 4)
    px, py = m[:, 0], m[:, 1]
    hold = cfg.footprint_radius_m + cfg.approach_hold_m
    if v_mps != 0.0 and np.count_nonzero((px * math.copysign(1.0, v_mps) > 0.0)
                                         & (px * px + py * py <= hold * hold)) \
            >= cfg.min_points:
        return 0.0
    rx, ry = m[:, 2] - v_mps, m[:, 3]
    radius = cfg.footprint_radius_m + cfg.approach_margin_m
    # |p + r t|^2 = radius^2: a t^2 + 2 b t + c = 0, the first root in [0, horizon]
    a = rx * rx + ry * ry
    b = px * rx + py * ry
    c = px * px + py * py - radius * radius
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        # within the radius already: contact now if still closing in, none if receding
        first = np.where(c <= 0.0, np.where(b < 0.0, 0.0, math.inf),
                         np.where((a > 1e-12) & (disc >= 0.0) & (b < 0.0),
                                  (-b - np.sqrt(np.maximum(disc, 0.0))) / a, math.inf))
    first = np.sort(first[first <= cfg.approach_horizon_s])
    return float(first[cfg.min_points - 1]) if len(first) >= cfg.min_points else math.inf


def zone_lengths(v_mps: float, cfg: CollisionMonitorConfig) -> tuple[float, float]:
    """(L_stop, L_slow) at speed v (module docstring)."""
    speed = abs(v_mps)
    return cfg.stop_margin_m + speed * cfg.stop_time_s, cfg.slow_margin_m + speed * cfg.slow_time_s


def band_centreline(path_ahead: np.ndarray | None, length_m: float, direction: float
                    ) -> np.ndarray:
    """[k, 2] samples about SAMPLE_STEP_M apart from the robot's centre along `path_ahead`
    (robot frame, starting at or near the robot) for `length_m` or to the path's end if that
    comes first; straight in `direction` (+-1) for `length_m` when there is no path. The
    samples are evenly spaced: sample i lies at arc length i * length_m / (k - 1)."""
    n = max(2, int(math.ceil(length_m / SAMPLE_STEP_M)) + 1)
    s = np.linspace(0.0, length_m, n)
    if path_ahead is None or len(path_ahead) < 1:
        return np.column_stack((direction * s, np.zeros(n)))
    pts = np.vstack(([0.0, 0.0], np.asarray(path_ahead, dtype=float).reshape(-1, 2)))
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate(([True], seg > 1e-9))
    pts = pts[keep]
    if len(pts) < 2:
        return np.zeros((1, 2))                               # at the path's end already
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate(([0.0], np.cumsum(seg)))
    s = s[s <= cum[-1] + 1e-9]
    return np.column_stack((np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])))


def arc_centreline(v_mps: float, w_radps: float, length_m: float) -> np.ndarray:
    """[k, 2] samples about SAMPLE_STEP_M apart (evenly) along the arc the robot drives at the
    twist (v, w) for `length_m` of travel, from its centre (robot frame; behind it for v < 0):
    curvature w / v, x = sin(kappa u) / kappa, y = (1 - cos(kappa u)) / kappa at signed travel
    u."""
    n = max(2, int(math.ceil(length_m / SAMPLE_STEP_M)) + 1)
    u = math.copysign(1.0, v_mps) * np.linspace(0.0, length_m, n)
    kappa = w_radps / v_mps if v_mps != 0.0 else 0.0
    a = kappa * u
    if abs(kappa) * length_m < 1e-6:
        return np.column_stack((u, 0.5 * a * u))
    return np.column_stack((np.sin(a) / kappa, (1.0 - np.cos(a)) / kappa))


def _distances(samples: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """[k, m] distances from a band's k centre-line samples to m returns."""
    return np.hypot(samples[:, None, 0] - pts[None, :, 0], samples[:, None, 1] - pts[None, :, 1])


def path_ahead_in_robot_frame(path_xy: np.ndarray, pose: tuple[float, float, float]
                              ) -> np.ndarray:
    """The part of a map-frame path from the point nearest the robot on, in the robot frame."""
    p = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    x, y, th = pose
    if len(p) == 0:
        return p
    if len(p) >= 2:
        a, b = p[:-1], p[1:]
        ab = b - a
        den = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", np.array([x, y]) - a, ab) / den, 0.0, 1.0)
        near = a + t[:, None] * ab
        i = int(np.argmin(np.hypot(near[:, 0] - x, near[:, 1] - y)))
        p = np.vstack((near[i], p[i + 1:]))
    c, s = math.cos(th), math.sin(th)
    dx, dy = p[:, 0] - x, p[:, 1] - y
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy))


class CollisionMonitor:
    """See the module docstring; stateless apart from its config."""

    def __init__(self, config: CollisionMonitorConfig | None = None) -> None:
        self.config = config or CollisionMonitorConfig()

    def check(self, points: np.ndarray | None, v_mps: float,
              path_ahead: np.ndarray | None = None,
              w_radps: float | None = None) -> MonitorResult:
        """Scale for linear speed `v_mps` (signed; its sign is the direction of travel) given
        lidar returns `points` ([k, 2], robot frame) and the path ahead (robot frame); with
        `w_radps`, the stop zone also lies along the arc of the commanded (v, w)."""
        cfg = self.config
        stop_len, slow_len = zone_lengths(v_mps, cfg)
        clear = MonitorResult(1.0, "clear", "", math.inf, stop_len, slow_len)
        if points is None or len(points) == 0:
            return clear
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        direction = -1.0 if v_mps < 0 else 1.0
        path = path_ahead if direction > 0 else None  # backing up: behind, not the path
        # without a path (backing up, a recovery) the band is the commanded arc when known,
        # else the straight line in the direction of travel
        centre = (band_centreline(path, slow_len, direction) if w_radps is None or path is not None
                  else arc_centreline(v_mps, w_radps, slow_len))
        arc_text = "" if w_radps is None else \
            f"on the commanded arc ({v_mps:.2f} m/s, {w_radps:.2f} rad/s)"
        step = slow_len / max(1, int(math.ceil(slow_len / SAMPLE_STEP_M)))
        at_end = path is not None and (len(centre) - 1) * step < slow_len - 1e-9
        half_stop = np.full(len(centre), cfg.footprint_radius_m + cfg.lateral_margin_m)
        half_slow = np.full(len(centre), cfg.footprint_radius_m + cfg.slow_lateral_margin_m)
        if at_end:  # where the robot stops: its footprint alone
            half_stop[-1] = half_slow[-1] = cfg.footprint_radius_m
        # only returns that can be within the wide band at all
        pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= slow_len + float(half_slow.max())]
        if len(pts) == 0:
            return clear
        d = _distances(centre, pts)
        stop_d = self._stop_travel(d, half_stop, pts, stop_len, step, direction)
        where = "on the path" if path is not None or w_radps is None else arc_text
        arc_len = min(stop_len, (len(centre) - 1) * step)
        arc_d, arc_cap = math.inf, math.inf
        if w_radps is not None and path is not None and arc_len > 0.0:
            # the footprint swept along the commanded arc: where the robot goes first, off
            # the path (pure pursuit cutting a bend, a correction, lag) or on it; no farther
            # than the path's band, which ends where the robot stops
            arc = arc_centreline(v_mps, w_radps, arc_len)
            arc_step = arc_len / max(1, len(arc) - 1)
            half_arc = np.full(len(arc), cfg.footprint_radius_m + cfg.lateral_margin_m)
            if at_end and arc_len < stop_len:
                half_arc[-1] = cfg.footprint_radius_m
            arc_d = self._stop_travel(_distances(arc, pts), half_arc, pts, arc_len, arc_step, direction)
            if arc_d < stop_d and arc_d <= stop_len:
                # slow to the speed whose stop zone ends short of it, keeping the curvature (the
                # core scales w with v); stop only within the stop zone at min_scale of v, so
                # a robot cutting a corner or correcting towards its path slows and steers on
                # instead of freezing beside every walker
                arc_cap = (arc_d - cfg.stop_margin_m) / cfg.stop_time_s if cfg.stop_time_s > 0 \
                    else 0.0
                if arc_cap < cfg.min_scale * abs(v_mps):
                    stop_d, where, arc_cap = arc_d, arc_text, math.inf
        if stop_d <= stop_len:
            return MonitorResult(0.0, "stop", f"obstacle {stop_d:.2f} m ahead {where} "
                                 f"(stop zone {stop_len:.2f} m at {abs(v_mps):.2f} m/s)",
                                 stop_d, stop_len, slow_len)
        # the wide band: returns abreast of the path ahead (their nearest centre-line sample
        # neither the robot's own nor the last: not behind, not beyond the zone or the path's
        # end), reached when the footprint's front comes level with them
        idx = np.argmin(d, axis=0)
        lateral = d[idx, np.arange(d.shape[1])]
        abreast = (lateral <= half_slow[idx]) & (idx > 0) & (idx < len(centre) - 1)
        s_wide = np.sort(np.maximum(idx[abreast] * step - cfg.footprint_radius_m, 0.0))
        wide_d = float(s_wide[cfg.min_points - 1]) if len(s_wide) >= cfg.min_points else math.inf
        slow_d = min(stop_d, wide_d)
        if math.isfinite(arc_cap):
            # _ramp of no return at all (inf) is 1: the arc's cap alone
            return MonitorResult(self._ramp(slow_d, stop_len, slow_len), "slow",
                                 f"obstacle {arc_d:.2f} m ahead {arc_text}: slowing to "
                                 f"{arc_cap:.2f} m/s", min(slow_d, arc_d), stop_len, slow_len,
                                 arc_cap)
        if not math.isfinite(slow_d):
            return clear
        scale = self._ramp(slow_d, stop_len, slow_len)
        return MonitorResult(scale, "slow", f"obstacle {slow_d:.2f} m ahead near the path: "
                             f"slowing to {scale:.0%}", slow_d, stop_len, slow_len)

    def _ramp(self, slow_d: float, stop_len: float, slow_len: float) -> float:
        """The slow-down zone's scale for a return `slow_d` ahead (module docstring)."""
        ramp = max(0.0, slow_d - stop_len) / max(slow_len - stop_len, 1e-9)
        return self.config.min_scale + (1.0 - self.config.min_scale) * min(1.0, ramp)

    def _stop_travel(self, d: np.ndarray, half: np.ndarray, pts: np.ndarray, stop_len: float,
                     step: float, direction: float) -> float:
        """Travel along a band (distances `d` [samples, points] from its centre-line samples
        `step` apart, half-widths `half`) to the `min_points`-th return it touches, less those
        it leads away from."""
        # a return already within the band at the robot (a wall it was pushed against, a
        # walker at its side) holds it only if the band does not lead away from it: over the
        # stop zone the band must not come nearer, and must end up farther by RECEDE_M; one
        # the robot would slide along (the distance unchanged) or drive into still stops it
        inside = d <= half[:, None]
        k = min(len(d) - 1, max(1, int(math.ceil(stop_len / step))))
        receding = inside[0] & (d[1:k + 1] >= d[0][None, :] - APPROACH_EPS_M).all(axis=0) & \
            (d[k] >= d[0] + RECEDE_M) & ((direction * pts[:, 0] <= ABEAM_M)
                                         | (np.abs(pts[:, 1]) > self.config.footprint_radius_m
                                            + ABEAM_M))
        # ... and it is not in the footprint's way along the robot's heading: the robot first
        # moves that way, on its arc towards the path, whatever the path says
        return self._nearest(inside & ~receding[None, :], step)

    def _nearest(self, inside: np.ndarray, step: float) -> float:
        """Travel to the `min_points`-th nearest return touched ([samples, points] mask)."""
        touched = inside.any(axis=0)
        k = self.config.min_points
        if touched.sum() < k:
            return math.inf
        first = np.argmax(inside, axis=0)[touched]
        return float(np.sort(first.astype(float) * step)[k - 1])

    def zone_outlines(self, v_mps: float, path_ahead: np.ndarray | None = None
                      ) -> dict[str, np.ndarray]:
        """For viz: the stop and slow-down zones' centre lines (robot frame) and half-width."""
        stop_len, slow_len = zone_lengths(v_mps, self.config)
        direction = -1.0 if v_mps < 0 else 1.0
        path = path_ahead if direction > 0 else None
        return {"stop": band_centreline(path, stop_len, direction),
                "slow": band_centreline(path, slow_len, direction),
                "half_width": np.array([self.config.footprint_radius_m
                                        + self.config.lateral_margin_m])}
