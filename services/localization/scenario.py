"""Seeded synthetic trajectories for testing and benchmarking the localization core.

A pure-numpy stand-in for the sim's sensors, so the core's tests need no process: the truth is
integrated exactly (circular arcs) at the sim's physics rate from commanded (v, w); the wheel
encoders measure each physics step's travel d as d + N(0, k |d|) per wheel, as the sim's do
(services/sim/config.py, OdomConfig), and odometry reports the measured travel over each 50 Hz
interval as (v, w); the landmark sensor reports range and bearing (robot frame) to every landmark within
range at 10 Hz with Gaussian noise. This is a model of the sim's sensors, not the sim: the
integration test checks the filter against the real sim process.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle, wrap_angles
from common.robot import RobotModel
from services.localization import models
from services.localization.core import Localizer, Observation

PHYSICS_HZ = 200
ODOM_HZ = 50
LANDMARK_HZ = 10


@dataclass(frozen=True)
class SensorNoise:
    """The noise levels the synthetic sensors apply (defaults: the filter's own defaults)."""

    wheel_separation_m: float = RobotModel().wheel_separation_m
    wheel_noise_m2_per_m: float = 2e-5
    range_sigma_m: float = 0.05
    bearing_sigma_rad: float = 0.02
    landmark_max_range_m: float = 3.5


LOOP_LANDMARKS: dict[int, tuple[float, float]] = {
    0: (-0.8, -0.8), 1: (1.8, -0.8), 2: (1.8, 1.8), 3: (-0.8, 1.8),
    4: (0.5, 0.5), 5: (0.5, -1.2), 6: (2.2, 0.5), 7: (-1.2, 0.5),
}
"""Eight landmarks around and inside the 1 m square loop of `square_loop`."""


def square_loop(t_s: float) -> tuple[float, float]:
    """Commanded (v, w): a 1 m square with rounded corners, counter-clockwise, ~30.5 s a lap.

    Each side: 5 s straight at 0.2 m/s, then a 90 degree turn at 0.6 rad/s while rolling at
    0.05 m/s, so the corners are arcs of radius 0.083 m.
    """
    straight_s, turn_s = 5.0, (math.pi / 2) / 0.6
    phase = t_s % (straight_s + turn_s)
    return (0.2, 0.0) if phase < straight_s else (0.05, 0.6)


@dataclass
class Scenario:
    """One synthetic run: odometry, landmark scans and truth, all at odometry stamps."""

    stamps_s: np.ndarray            # (N,) odometry stamps, first one at t = 0
    v_mps: np.ndarray               # (N,) measured v over the interval ending at each stamp
    w_radps: np.ndarray             # (N,) measured w likewise
    truth: np.ndarray               # (N, 3) true pose at each stamp
    scans: dict[int, list[Observation]]  # odometry index -> the observations stamped there
    landmarks: dict[int, tuple[float, float]]
    start: tuple[float, float, float]   # the true start pose


def simulate(seed: int, duration_s: float = 60.0,
             command: Callable[[float], tuple[float, float]] = square_loop,
             noise: SensorNoise = SensorNoise(),
             landmarks: dict[int, tuple[float, float]] | None = None,
             start: tuple[float, float, float] = (0.0, 0.0, 0.0),
             shove: tuple[float, float, float, float] | None = None) -> Scenario:
    """Drive `command` for `duration_s` from `start`; everything seeded by `seed`.

    `shove` = (t_s, dx_m, dy_m, dtheta_rad): at the first odometry stamp at or after t_s the
    true pose jumps by that much (map frame) and the wheels do not see it, as when a pedestrian
    pushes the robot or it is carried (the kidnapped-robot case).
    """
    rng = np.random.default_rng(seed)
    landmarks = LOOP_LANDMARKS if landmarks is None else landmarks
    steps_per_odom = PHYSICS_HZ // ODOM_HZ
    odom_per_scan = ODOM_HZ // LANDMARK_HZ
    n = int(round(duration_s * ODOM_HZ)) + 1
    dt_phys = 1.0 / PHYSICS_HZ
    b = noise.wheel_separation_m

    stamps = np.arange(n) / ODOM_HZ
    truth = np.empty((n, 3))
    v_meas = np.zeros(n)
    w_meas = np.zeros(n)
    x, y, g = start
    truth[0] = start
    ids = np.array(sorted(landmarks))
    lxy = np.array([landmarks[i] for i in ids], dtype=float).reshape(-1, 2)
    scans: dict[int, list[Observation]] = {}
    for k in range(1, n):
        m_r = m_l = 0.0
        for j in range(steps_per_odom):
            v, w = command((k - 1) / ODOM_HZ + j * dt_phys)
            if abs(w) > 1e-12:  # exact arc
                x += v / w * (math.sin(g + w * dt_phys) - math.sin(g))
                y -= v / w * (math.cos(g + w * dt_phys) - math.cos(g))
            else:
                x += v * math.cos(g) * dt_phys
                y += v * math.sin(g) * dt_phys
            g = wrap_angle(g + w * dt_phys)
            d_r, d_l = (v + 0.5 * b * w) * dt_phys, (v - 0.5 * b * w) * dt_phys
            e_r, e_l = rng.standard_normal(2)
            m_r += d_r + e_r * math.sqrt(noise.wheel_noise_m2_per_m * abs(d_r))
            m_l += d_l + e_l * math.sqrt(noise.wheel_noise_m2_per_m * abs(d_l))
        if shove is not None and stamps[k - 1] < shove[0] <= stamps[k]:
            x, y, g = x + shove[1], y + shove[2], wrap_angle(g + shove[3])
        truth[k] = (x, y, g)
        dt_odom = 1.0 / ODOM_HZ
        v_meas[k], w_meas[k] = 0.5 * (m_r + m_l) / dt_odom, (m_r - m_l) / b / dt_odom
        if k % odom_per_scan == 0 and len(ids):
            d = lxy - (x, y)
            r = np.hypot(d[:, 0], d[:, 1])
            seen = np.flatnonzero(r <= noise.landmark_max_range_m)
            rn = r[seen] + noise.range_sigma_m * rng.standard_normal(len(seen))
            bn = wrap_angles(np.arctan2(d[seen, 1], d[seen, 0]) - g
                             + noise.bearing_sigma_rad * rng.standard_normal(len(seen)))
            scans[k] = [Observation(int(ids[i]), float(rr), float(bb))
                        for i, rr, bb in zip(seen, rn, bn)]
    return Scenario(stamps, v_meas, w_meas, truth, scans, dict(landmarks), start)


def run(localizer: Localizer, sc: Scenario, scans_first: bool = False
        ) -> tuple[np.ndarray, np.ndarray]:
    """Feed a scenario to a localizer; the (N, 3) estimates and (N, 3, 3) covariances.

    `scans_first` delivers each scan before the odometry of the same stamp (it then waits for
    it), otherwise after it; a real network may do either.
    """
    n = len(sc.stamps_s)
    est = np.empty((n, 3))
    cov = np.empty((n, 3, 3))
    for k in range(n):
        t = float(sc.stamps_s[k])
        scan = sc.scans.get(k)
        if scan is not None and scans_first:
            localizer.on_landmarks(t, scan)
        localizer.on_odom(t, float(sc.v_mps[k]), float(sc.w_radps[k]))
        if scan is not None and not scans_first:
            localizer.on_landmarks(t, scan)
        est[k] = localizer.pose
        cov[k] = localizer.filter.ekf.P
    return est, cov


def dead_reckon(sc: Scenario, start: tuple[float, float, float]) -> np.ndarray:
    """Integrate the measured odometry alone with the filter's motion model: (N, 3) poses."""
    out = np.empty((len(sc.stamps_s), 3))
    x, y, g = start
    out[0] = start
    for k in range(1, len(sc.stamps_s)):
        dt = float(sc.stamps_s[k] - sc.stamps_s[k - 1])
        x, y, g = models.motion(x, y, g, float(sc.v_mps[k]), float(sc.w_radps[k]), dt)
        out[k] = (x, y, g)
    return out


def errors(est: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample position error (m) and wrapped heading error (rad)."""
    pos = np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1])
    head = wrap_angles(est[:, 2] - truth[:, 2])
    return pos, head
