"""Benchmark of the localization core: throughput and pose error on a standard trajectory.

    python bench/bench_localization.py [--seeds 20] [--repeat 5]

1. Throughput: predict+update steps per second of `core.PoseFilter` (filterpy's EKF doing the
   algebra) beside a plain-numpy EKF with the same equations (the peer: what filterpy costs),
   and the whole `Localizer` on the synthetic 60 s loop (odometry at 50 Hz, landmarks at 10 Hz),
   in odometry messages per second. Target: >= 5 kHz predict+update, so the filter is never the
   bottleneck at 50 Hz odometry times any real-time factor a test uses.
2. Accuracy: pose error over `--seeds` seeded runs of the standard trajectory (two laps of a
   1 m square past eight landmarks, the sim's noise levels): the EKF beside odometry alone,
   plus the mean NEES (3 is consistent).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.geometry import wrap_angle  # noqa: E402
from services.localization import models  # noqa: E402
from services.localization import scenario as S  # noqa: E402
from services.localization.config import LocalizationConfig  # noqa: E402
from services.localization.core import Localizer, PoseFilter  # noqa: E402

TARGET_HZ = 5000.0


class NumpyEKF:
    """The same EKF (models, gate, Joseph update) in plain numpy, without filterpy: the peer."""

    def __init__(self, cfg: LocalizationConfig) -> None:
        self.cfg = cfg
        self.x = np.array([cfg.initial_x_m, cfg.initial_y_m, cfg.initial_theta_rad])
        self.P = np.diag([cfg.initial_sigma_xy_m ** 2] * 2 + [cfg.initial_sigma_theta_rad ** 2])
        self.R = np.diag([cfg.range_sigma_m ** 2, cfg.bearing_sigma_rad ** 2])
        self.gate = models.gate_threshold(cfg.gate_probability)
        self.A = np.eye(3)
        self.Q = np.empty((3, 3))
        self.H = np.empty((2, 3))
        self.I = np.eye(3)

    def predict(self, v: float, w: float, dt: float) -> None:
        c = self.cfg
        g = self.x[2]
        models.motion_jacobian(g, v, dt, out=self.A)
        var_r, var_l = models.wheel_travel_variances(v, w, dt, c.robot.wheel_separation_m,
                                                     c.wheel_noise_m2_per_m,
                                                     c.wheel_noise_floor_m2_per_s)
        models.process_noise(g, var_r, var_l, c.robot.wheel_separation_m, out=self.Q)
        self.x[:] = models.motion(self.x[0], self.x[1], g, v, w, dt)
        self.P = self.A @ self.P @ self.A.T + self.Q

    def update(self, lx: float, ly: float, r: float, b: float) -> bool:
        x, y, g = self.x
        r_hat, b_hat = models.observe(x, y, g, lx, ly)
        H = models.observation_jacobian(x, y, lx, ly, out=self.H)
        S_ = H @ self.P @ H.T + self.R
        e = np.array([r - r_hat, wrap_angle(b - b_hat)])
        Si = np.linalg.inv(S_)
        if e @ Si @ e > self.gate:
            return False
        K = self.P @ H.T @ Si
        self.x = self.x + K @ e
        self.x[2] = wrap_angle(self.x[2])
        ikh = self.I - K @ H
        self.P = ikh @ self.P @ ikh.T + K @ self.R @ K.T
        return True


def _steps_per_s(filt, repeat: int, n: int = 4000) -> tuple[float, float, float]:
    """Best-of-`repeat` rates (per second) of predict alone, update alone, predict+update."""
    lx, ly = 1.5, 0.7
    rng = np.random.default_rng(0)
    v = rng.uniform(0.0, 0.22, n)
    w = rng.uniform(-1.0, 1.0, n)
    best = [0.0, 0.0, 0.0]
    for _ in range(repeat):
        t0 = time.perf_counter()
        for i in range(n):
            filt.predict(v[i], w[i], 0.02)
        t1 = time.perf_counter()
        for i in range(n):
            r, b = models.observe(*_pose(filt), lx, ly)
            filt.update(lx, ly, r, b)
        t2 = time.perf_counter()
        for i in range(n):
            filt.predict(v[i], w[i], 0.02)
            r, b = models.observe(*_pose(filt), lx, ly)
            filt.update(lx, ly, r, b)
        t3 = time.perf_counter()
        best = [max(best[0], n / (t1 - t0)), max(best[1], n / (t2 - t1)),
                max(best[2], n / (t3 - t2))]
    return best[0], best[1], best[2]


def _pose(filt) -> tuple[float, float, float]:
    if isinstance(filt, PoseFilter):
        return filt.pose
    return float(filt.x[0]), float(filt.x[1]), float(filt.x[2])


def _scenario_rate(repeat: int) -> tuple[float, int, int]:
    sc = S.simulate(seed=1)
    n_obs = sum(len(v) for v in sc.scans.values())
    best = 0.0
    for _ in range(repeat):
        loc = Localizer(LocalizationConfig())
        loc.set_landmark_map(sc.landmarks)
        t0 = time.perf_counter()
        S.run(loc, sc)
        best = max(best, len(sc.stamps_s) / (time.perf_counter() - t0))
    return best, len(sc.stamps_s), n_obs


def _accuracy(seeds: int) -> dict[str, np.ndarray]:
    cfg = LocalizationConfig()
    rows: dict[str, list[float]] = {k: [] for k in (
        "ekf_rmse_m", "ekf_max_m", "ekf_p95_m", "ekf_head_rmse_deg", "odo_rmse_m", "odo_max_m",
        "odo_head_rmse_deg", "nees", "rejected_pct")}
    for seed in range(seeds):
        sc = S.simulate(seed=seed, duration_s=60.0)
        loc = Localizer(cfg)
        loc.set_landmark_map(sc.landmarks)
        est, cov = S.run(loc, sc)
        pos, head = S.errors(est, sc.truth)
        opos, ohead = S.errors(S.dead_reckon(sc, sc.start), sc.truth)
        err = est - sc.truth
        err[:, 2] = np.vectorize(wrap_angle)(err[:, 2])
        nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
        o = loc.counters.observations
        rows["ekf_rmse_m"].append(math.sqrt(np.mean(pos ** 2)))
        rows["ekf_max_m"].append(pos.max())
        rows["ekf_p95_m"].append(np.percentile(pos, 95))
        rows["ekf_head_rmse_deg"].append(math.degrees(math.sqrt(np.mean(head ** 2))))
        rows["odo_rmse_m"].append(math.sqrt(np.mean(opos ** 2)))
        rows["odo_max_m"].append(opos.max())
        rows["odo_head_rmse_deg"].append(math.degrees(math.sqrt(np.mean(ohead ** 2))))
        rows["nees"].append(nees.mean())
        rows["rejected_pct"].append(100.0 * o.rejected / max(o.accepted + o.rejected, 1))
    return {k: np.array(v) for k, v in rows.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cfg = LocalizationConfig()

    print("Throughput (best of %d; steps per second)" % args.repeat)
    print(f"{'filter':<28}{'predict':>12}{'update':>12}{'pred+upd':>12}{'vs target':>11}")
    ours = _steps_per_s(PoseFilter(cfg), args.repeat)
    peer = _steps_per_s(NumpyEKF(cfg), args.repeat)
    for name, rates in (("PoseFilter (filterpy)", ours), ("plain numpy EKF (peer)", peer)):
        print(f"{name:<28}{rates[0]:>12,.0f}{rates[1]:>12,.0f}{rates[2]:>12,.0f}"
              f"{rates[2] / TARGET_HZ:>10.1f}x")
    print(f"{'ratio filterpy / numpy':<28}{ours[0] / peer[0]:>12.2f}{ours[1] / peer[1]:>12.2f}"
          f"{ours[2] / peer[2]:>12.2f}")
    rate, n_odom, n_obs = _scenario_rate(args.repeat)
    print(f"Localizer on the 60 s loop: {n_odom} odometry + {n_obs} landmark observations; "
          f"{rate:,.0f} odometry msgs/s = {rate / S.ODOM_HZ:,.0f}x real time at 50 Hz")
    print(f"target predict+update >= {TARGET_HZ:,.0f}/s: "
          f"{'MET' if ours[2] >= TARGET_HZ else 'NOT MET'}")

    print()
    print(f"Accuracy over {args.seeds} seeds of the standard 60 s loop (mean / worst seed)")
    acc = _accuracy(args.seeds)
    print(f"{'':<22}{'EKF':>16}{'odometry alone':>18}{'ratio odo/EKF':>15}")
    for label, ek, od, worst in (("position RMSE (m)", "ekf_rmse_m", "odo_rmse_m", max),
                                 ("position max (m)", "ekf_max_m", "odo_max_m", max),
                                 ("heading RMSE (deg)", "ekf_head_rmse_deg",
                                  "odo_head_rmse_deg", max)):
        e, o = acc[ek], acc[od]
        print(f"{label:<22}{e.mean():>8.4f} / {worst(e):<6.4f}{o.mean():>9.4f} / {worst(o):<6.4f}"
              f"{o.mean() / e.mean():>11.1f}x")
    print(f"{'position p95 (m)':<22}{acc['ekf_p95_m'].mean():>8.4f} / "
          f"{acc['ekf_p95_m'].max():<6.4f}")
    print(f"{'mean NEES (3 = ok)':<22}{acc['nees'].mean():>8.2f} / {acc['nees'].max():<6.2f}")
    print(f"{'gated out (%)':<22}{acc['rejected_pct'].mean():>8.2f} / "
          f"{acc['rejected_pct'].max():<6.2f}   (99 % gate: ~1 % of clean data)")


if __name__ == "__main__":
    main()
