"""The EKF on seeded synthetic runs: accuracy, consistency (NEES), outlier rejection."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from services.localization import scenario as S
from services.localization.config import LocalizationConfig
from services.localization.core import Localizer, Observation

CFG = LocalizationConfig()


def _localizer(sc: S.Scenario, cfg: LocalizationConfig = CFG) -> Localizer:
    loc = Localizer(cfg)
    loc.set_landmark_map(sc.landmarks)
    return loc


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def test_loop_past_landmarks_is_accurate_and_beats_odometry() -> None:
    # 60 s, two laps of a 1 m square past eight landmarks, the sim's noise levels.
    sc = S.simulate(seed=7, duration_s=60.0)
    est, _ = S.run(_localizer(sc), sc)
    pos, head = S.errors(est, sc.truth)
    odo_pos, odo_head = S.errors(S.dead_reckon(sc, sc.start), sc.truth)
    assert _rms(pos) < 0.05
    assert math.degrees(_rms(head)) < 2.0
    # Odometry alone drifts measurably more: several times the error, and growing.
    assert _rms(odo_pos) > 3 * _rms(pos)
    assert odo_pos[-500:].mean() > odo_pos[:500].mean() + 0.02
    assert np.isfinite(est).all()


def test_scans_before_or_after_their_odometry_give_the_same_estimate() -> None:
    sc = S.simulate(seed=3, duration_s=10.0)
    after, cov_after = S.run(_localizer(sc), sc, scans_first=False)
    first, cov_first = S.run(_localizer(sc), sc, scans_first=True)
    np.testing.assert_allclose(first, after, atol=1e-12)
    np.testing.assert_allclose(cov_first, cov_after, atol=1e-15)


def _nees_runs(cfg: LocalizationConfig, runs: int, duration_s: float) -> np.ndarray:
    """(runs, N) NEES per run and odometry stamp; the true start drawn from the initial belief."""
    p0 = np.diag([cfg.initial_sigma_xy_m ** 2] * 2 + [cfg.initial_sigma_theta_rad ** 2])
    out = []
    for seed in range(runs):
        rng = np.random.default_rng(10_000 + seed)
        start = tuple(rng.multivariate_normal(np.zeros(3), p0))
        sc = S.simulate(seed=seed, duration_s=duration_s, start=start)
        est, cov = S.run(_localizer(sc, cfg), sc)
        err = est - sc.truth
        err[:, 2] = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
        out.append(np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err))
    return np.array(out)


def test_nees_over_50_monte_carlo_runs_is_consistent() -> None:
    # No timeout of its own (the suite's 300 s hang guard): about 5 s of CPU, it took 53 s of
    # its former 60 s beside two suite runs and a benchmark (session 10).
    runs = 50
    nees = _nees_runs(CFG, runs, duration_s=20.0)
    avg = nees.mean(axis=0)[::S.ODOM_HZ]          # the Monte Carlo average, sampled at 1 Hz
    lo, hi = chi2.ppf([0.025, 0.975], 3 * runs) / runs
    inside = (avg >= lo) & (avg <= hi)
    assert lo <= avg.mean() <= hi, f"time-averaged NEES {avg.mean():.2f} outside [{lo:.2f}, {hi:.2f}]"
    # A consistent filter lands in the 95 % interval at ~95 % of the times; allow a little less.
    assert inside.mean() >= 0.9, f"NEES inside [{lo:.2f}, {hi:.2f}] at only {inside.mean():.0%}"


def test_an_overconfident_filter_fails_the_same_nees_check() -> None:
    # The check has teeth: claim 5x better landmark and wheel sensors than the truth has.
    cfg = dataclasses.replace(CFG, range_sigma_m=CFG.range_sigma_m / 5,
                              bearing_sigma_rad=CFG.bearing_sigma_rad / 5,
                              wheel_noise_m2_per_m=CFG.wheel_noise_m2_per_m / 25)
    runs = 10
    avg = _nees_runs(cfg, runs, duration_s=10.0).mean(axis=0)[::S.ODOM_HZ]
    hi = chi2.ppf(0.975, 3 * runs) / runs
    assert avg[1:].mean() > hi


def test_a_burst_of_corrupted_observations_is_gated_out() -> None:
    sc = S.simulate(seed=21, duration_s=40.0)
    rng = np.random.default_rng(99)
    burst = [k for k in sc.scans if 20.0 <= sc.stamps_s[k] < 23.0]
    corrupted = 0
    for k in burst:
        scan = []
        for ob in sc.scans[k]:
            # Garbage: a random range and bearing, as from a mis-associated or ghost return.
            scan.append(Observation(ob.id, float(rng.uniform(0.2, 3.5)),
                                    float(rng.uniform(-math.pi, math.pi))))
            corrupted += 1
        sc.scans[k] = scan
    loc = _localizer(sc)
    before = loc.counters.observations.rejected
    est, _ = S.run(loc, sc)
    pos, head = S.errors(est, sc.truth)
    rejected = loc.counters.observations.rejected - before
    assert corrupted > 50
    # Nearly every corrupted observation fails the gate (a random one may land inside it by
    # chance: the gate covers well under 1 % of the range x bearing space) ...
    assert rejected >= 0.97 * corrupted
    # ... and the clean ones around it are still used (~1 % of them fail a 99 % gate).
    total = sum(len(v) for v in sc.scans.values())
    assert rejected <= corrupted + 0.03 * (total - corrupted)
    assert pos.max() < 0.1
    assert math.degrees(np.abs(head).max()) < 5.0


def test_without_the_gate_the_same_burst_would_wreck_the_estimate() -> None:
    # Control for the test above: the corruption is strong enough to matter.
    sc = S.simulate(seed=21, duration_s=25.0)
    rng = np.random.default_rng(99)
    for k in [k for k in sc.scans if 20.0 <= sc.stamps_s[k] < 23.0]:
        sc.scans[k] = [Observation(ob.id, float(rng.uniform(0.2, 3.5)),
                                   float(rng.uniform(-math.pi, math.pi))) for ob in sc.scans[k]]
    loc = _localizer(sc)
    loc.filter.gate_d2 = math.inf
    est, _ = S.run(loc, sc)
    pos, _ = S.errors(est, sc.truth)
    assert pos.max() > 0.1
