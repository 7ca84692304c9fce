"""Lidar returns as obstacles: scan to points, and what the footprint would touch driving on.

The controller stops when returns lie inside the footprint extended by a margin in the
direction of motion, and slows down as the free travel ahead shrinks. Plain numpy.
"""

from __future__ import annotations

import math

import numpy as np

from services.controller.config import ControllerConfig


def scan_to_points(angle_min_rad: float, angle_increment_rad: float, range_min_m: float,
                   range_max_m: float, ranges_m: np.ndarray, median_window: int = 3
                   ) -> np.ndarray:
    """Lidar returns as [k, 2] points (x, y) in the robot frame; no-returns (inf) and ranges
    outside [range_min, range_max] dropped. Beam i points at angle_min + i * increment.

    A median over `median_window` neighbouring beams (wrapping round a full turn) first removes
    single-beam outliers: the LDS-01's 1 cm range noise on a wall passing 2 cm beside the
    footprint otherwise puts a few returns inside the footprint's path in most scans. Any
    obstacle the robot can hit spans many 1-degree beams at the ranges that matter (0.12-0.5 m).
    """
    r = np.asarray(ranges_m, dtype=float)
    n = len(r)
    if median_window > 1 and n >= median_window:
        half = median_window // 2
        full_turn = abs(abs(angle_increment_rad) * n - 2.0 * math.pi) < abs(angle_increment_rad)
        padded = (np.concatenate((r[-half:], r, r[:half])) if full_turn
                  else np.concatenate((np.full(half, r[0]), r, np.full(half, r[-1]))))
        windows = np.lib.stride_tricks.sliding_window_view(padded, median_window)
        r = np.median(windows, axis=1)
    angles = angle_min_rad + angle_increment_rad * np.arange(n)
    keep = np.isfinite(r) & (r >= range_min_m) & (r <= range_max_m)
    r, a = r[keep], angles[keep]
    return np.column_stack((r * np.cos(a), r * np.sin(a)))


def forward_clearance(points: np.ndarray | None, direction: float, cfg: ControllerConfig
                      ) -> float:
    """How far the footprint can drive straight in `direction` (+-1) before it touches
    `obstacle_min_returns` returns (2 by default: one stray return is noise, not an obstacle).

    Points are lidar returns (x, y) in the robot frame (the lidar sits at the robot's centre).
    Only returns in the corridor the disc of radius r sweeps, |y| < r on the side of motion,
    can be hit; one at (x, y) is touched after x - sqrt(r^2 - y^2) of travel. A return beside the
    corridor never counts, however close: the planner's paths pass a few centimetres from the
    inflated obstacles' corners. Inf when nothing is in the way; negative if inside the disc.
    """
    if points is None or len(points) == 0:
        return math.inf
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    r = cfg.robot.footprint_radius_m
    ahead = pts[(pts[:, 0] * direction > 0.0) & (np.abs(pts[:, 1]) < r)]
    k = cfg.obstacle_min_returns
    if len(ahead) < k:
        return math.inf
    travel = ahead[:, 0] * direction - np.sqrt(r * r - ahead[:, 1] ** 2)
    return float(np.partition(travel, k - 1)[k - 1])


def collision_imminent(points: np.ndarray | None, direction: float, cfg: ControllerConfig
                       ) -> tuple[bool, float]:
    """(True, clearance) when returns lie inside the footprint extended by the stop margin in
    the direction of motion: the disc would touch them within `stop_margin_m` of travel."""
    clearance = forward_clearance(points, direction, cfg)
    return clearance < cfg.stop_margin_m, clearance


def rotate_points(points: np.ndarray | None, angle_rad: float) -> np.ndarray | None:
    """Robot-frame points as seen after the robot turns in place by `angle_rad`."""
    if points is None:
        return None
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack((c * pts[:, 0] + s * pts[:, 1], -s * pts[:, 0] + c * pts[:, 1]))
