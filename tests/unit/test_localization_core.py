"""The localization core's mechanics: stamps, re-initialisation, matching, bad input, config."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from common.config import ConfigError, load_config
from services.localization import models
from services.localization import scenario as S
from services.localization.config import LocalizationConfig
from services.localization.core import (Localizer, Observation, OdomOutcome, PoseFilter,
                                        Verdict)

CFG = LocalizationConfig()
MAP = {1: (2.0, 0.0), 2: (0.0, 2.0), 3: (-1.5, -1.5)}


def _loc(cfg: LocalizationConfig = CFG) -> Localizer:
    loc = Localizer(cfg)
    loc.set_landmark_map(MAP)
    return loc


def _true_obs(pose: tuple[float, float, float], ids=(1, 2, 3)) -> list[Observation]:
    return [Observation(i, *models.observe(*pose, *MAP[i])) for i in ids]


# -- start and re-initialisation ----------------------------------------------------------------

def test_starts_at_the_configured_pose_and_covariance() -> None:
    cfg = dataclasses.replace(CFG, initial_x_m=-2.0, initial_y_m=-0.5, initial_theta_rad=4.0,
                              initial_sigma_xy_m=0.1, initial_sigma_theta_rad=0.2)
    loc = Localizer(cfg)
    assert loc.pose == pytest.approx((-2.0, -0.5, 4.0 - 2 * math.pi))
    np.testing.assert_allclose(loc.covariance, np.diag([0.01, 0.01, 0.04]))


def test_reset_reinitialises_belief_and_drops_pending_scans() -> None:
    loc = _loc()
    loc.on_odom(0.0, 0.0, 0.0)
    for k in range(1, 100):
        loc.on_odom(k * 0.02, 0.2, 0.0)
    loc.on_landmarks(5.0, _true_obs((0.0, 0.0, 0.0)))   # in the future: pending
    loc.reset(1.0, 2.0, -3.0)
    assert loc.pose == pytest.approx((1.0, 2.0, -3.0))
    np.testing.assert_allclose(loc.covariance, np.diag([0.05 ** 2, 0.05 ** 2, 0.05 ** 2]))
    before = loc.counters.observations.accepted
    loc.on_odom(5.0, 0.0, 0.0)
    assert loc.counters.observations.accepted == before   # the stale scan was not fused


# -- odometry stamps ------------------------------------------------------------------------------

def test_predicts_over_the_dt_between_stamps() -> None:
    loc = _loc()
    assert loc.on_odom(10.0, 0.2, 0.0) is OdomOutcome.FIRST
    assert loc.pose == (0.0, 0.0, 0.0)
    assert loc.on_odom(10.5, 0.2, 0.4) is OdomOutcome.PREDICTED
    assert loc.pose == pytest.approx((0.1, 0.0, 0.2))
    assert loc.stamp == 10.5


def test_skips_duplicate_and_out_of_order_stamps() -> None:
    loc = _loc()
    loc.on_odom(1.0, 0.2, 0.0)
    loc.on_odom(1.1, 0.2, 0.0)
    pose, cov = loc.pose, loc.covariance
    assert loc.on_odom(1.1, 0.2, 0.0) is OdomOutcome.DUPLICATE
    assert loc.on_odom(1.05, 0.2, 0.0) is OdomOutcome.OUT_OF_ORDER
    assert not OdomOutcome.DUPLICATE.publishes and not OdomOutcome.OUT_OF_ORDER.publishes
    assert loc.pose == pose and np.array_equal(loc.covariance, cov)
    assert loc.stamp == 1.1 and loc.counters.skipped_odom == 2
    assert loc.on_odom(1.2, 0.2, 0.0) is OdomOutcome.PREDICTED
    assert loc.pose[0] == pytest.approx(0.04)


def test_clamps_a_long_gap_to_max_dt() -> None:
    loc = _loc()
    loc.on_odom(0.0, 0.0, 0.0)
    assert loc.on_odom(5.0, 0.2, 0.0) is OdomOutcome.CLAMPED
    assert loc.pose[0] == pytest.approx(0.2 * CFG.max_dt_s)
    assert loc.stamp == 5.0 and loc.counters.clamped == 1
    assert loc.on_odom(5.02, 0.2, 0.0) is OdomOutcome.PREDICTED
    assert loc.pose[0] == pytest.approx(0.2 * CFG.max_dt_s + 0.004)


def test_reanchors_time_when_the_sim_restarts() -> None:
    loc = _loc()
    loc.on_odom(100.0, 0.0, 0.0)
    loc.on_odom(100.02, 0.1, 0.0)
    assert loc.on_odom(0.0, 0.1, 0.0) is OdomOutcome.RESTARTED
    assert loc.stamp == 0.0
    assert loc.on_odom(0.5, 0.1, 0.0) is OdomOutcome.PREDICTED
    assert loc.pose[0] == pytest.approx(0.002 + 0.05)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_step_that_would_overflow_leaves_the_belief_finite() -> None:
    loc = _loc()
    loc.on_odom(0.0, 0.0, 0.0)
    pose, cov = loc.pose, loc.covariance
    assert loc.on_odom(0.5, 1e308, 1e308) is OdomOutcome.NON_FINITE
    assert loc.pose == pose and np.array_equal(loc.covariance, cov)
    assert loc.on_odom(0.6, 0.1, 0.0) is OdomOutcome.PREDICTED
    assert np.isfinite(loc.covariance).all()


# -- dead reckoning ---------------------------------------------------------------------------

def test_without_landmarks_it_dead_reckons_and_the_covariance_grows() -> None:
    sc = S.simulate(seed=4, duration_s=60.0)
    sc.scans.clear()
    loc = Localizer(CFG)                         # no landmark map either
    est, cov = S.run(loc, sc)
    np.testing.assert_allclose(est, S.dead_reckon(sc, sc.start), atol=1e-12)
    assert np.isfinite(est).all() and np.isfinite(cov).all()
    det = np.linalg.det(cov)
    assert np.all(np.diff(det) > 0)              # the uncertainty volume only grows
    assert np.all(np.diff(cov[:, 2, 2]) > 0)
    assert cov[-1, 0, 0] + cov[-1, 1, 1] > 3 * (cov[0, 0, 0] + cov[0, 1, 1])


def test_covariance_grows_at_rest_but_slowly() -> None:
    # Standing still (facing +x), the wheels' noise floor widens the belief along the heading
    # and in heading; wheels do not slide sideways, so y only widens once the robot moves.
    loc = _loc()
    for k in range(501):
        loc.on_odom(k * 0.02, 0.0, 0.0)
    growth = np.diag(loc.covariance - np.diag([0.05 ** 2] * 3))
    assert growth[0] > 0 and growth[2] > 0 and growth[1] >= 0
    assert math.sqrt(growth[0]) < 0.001 and math.sqrt(growth[2]) < math.radians(0.5)


# -- observations -------------------------------------------------------------------------------

def test_an_observation_between_odometry_stamps_is_fused_at_its_own_time() -> None:
    loc = _loc()
    loc.on_odom(0.0, 0.2, 0.5)
    obs = _true_obs((0.002, 0.0, 0.005))
    loc.on_landmarks(0.01, obs)                  # ahead of the filter: waits
    loc.on_odom(0.02, 0.2, 0.5)
    ref = PoseFilter(CFG)
    ref.predict(0.2, 0.5, 0.01)
    for ob in obs:
        assert ref.update(*MAP[ob.id], ob.range_m, ob.bearing_rad) is Verdict.ACCEPTED
    ref.predict(0.2, 0.5, 0.01)
    np.testing.assert_allclose(loc.pose, ref.pose, atol=1e-15)
    np.testing.assert_allclose(loc.covariance, ref.covariance, atol=1e-18)


def test_landmarks_pull_a_wrong_belief_towards_the_truth() -> None:
    loc = _loc(dataclasses.replace(CFG, initial_sigma_xy_m=0.3, initial_sigma_theta_rad=0.3))
    truth = (0.3, -0.2, 0.25)
    loc.on_odom(0.0, 0.0, 0.0)
    for k in range(1, 20):
        loc.on_odom(k * 0.02, 0.0, 0.0)
        if k % 5 == 0:
            loc.on_landmarks(k * 0.02, _true_obs(truth))
    x, y, th = loc.pose
    assert math.hypot(x - truth[0], y - truth[1]) < 0.02
    assert abs(th - truth[2]) < 0.01


def test_bearing_residual_wraps_across_pi() -> None:
    # The belief faces +x, the landmark is straight behind at a bearing of ~pi: measured
    # bearings on either side of the seam (+3.13 and -3.13) must both be tiny residuals.
    for measured in (math.pi - 0.01, -math.pi + 0.01):
        f = PoseFilter(CFG, 0.0, 0.0, 0.0)
        assert f.update(-2.0, 0.0, 2.0, measured) is Verdict.ACCEPTED
        assert f.last_d2 < 1.0
        assert abs(f.pose[2]) < 0.01


def test_unknown_invalid_and_degenerate_observations_are_counted_not_fused() -> None:
    loc = Localizer(CFG)
    loc.on_odom(0.0, 0.0, 0.0)
    report = loc.on_landmarks(0.0, [Observation(1, 2.0, 0.0)])
    assert report.unknown_ids == [1] and report.accepted == 0      # no map yet
    loc.set_landmark_map({**MAP, 9: (0.0, 0.0)})
    pose = loc.pose
    report = loc.on_landmarks(0.0, [Observation(42, 1.0, 0.0), Observation(1, -1.0, 0.0),
                                    Observation(1, 0.0, 0.0), Observation(9, 0.1, 0.0)])
    assert report.unknown_ids == [42]
    assert report.invalid == 2
    assert report.degenerate == 1                # landmark 9 sits on the robot
    assert loc.pose == pose


def test_a_scan_stamped_long_before_the_belief_is_stale() -> None:
    loc = _loc()
    loc.on_odom(0.0, 0.0, 0.0)
    for k in range(1, 51):
        loc.on_odom(k * 0.02, 0.0, 0.0)
    pose = loc.pose
    report = loc.on_landmarks(1.0 - CFG.max_observation_age_s - 0.04, _true_obs((0.0, 0.0, 0.0)))
    assert report.stale == 3 and report.accepted == 0
    assert loc.pose == pose
    report = loc.on_landmarks(1.0 - CFG.max_observation_age_s + 0.04, _true_obs((0.0, 0.0, 0.0)))
    assert report.accepted == 3


def test_late_scans_are_fused_at_their_own_time_by_replaying_odometry() -> None:
    # Each scan arrives 1 to 20 odometry steps (20-400 ms) late, as on a loaded machine: the
    # filter inserts it at its stamp and replays, ending exactly where on-time delivery ends.
    sc = S.simulate(seed=8, duration_s=12.0)
    on_time = Localizer(CFG)
    on_time.set_landmark_map(sc.landmarks)
    ref, _ = S.run(on_time, sc)
    rng = np.random.default_rng(1)
    late = Localizer(CFG)
    late.set_landmark_map(sc.landmarks)
    due: dict[int, list[int]] = {}
    for k in sc.scans:
        due.setdefault(k + int(rng.integers(1, 21)), []).append(k)
    for k, t in enumerate(sc.stamps_s):
        late.on_odom(float(t), float(sc.v_mps[k]), float(sc.w_radps[k]))
        for j in due.get(k, []):
            late.on_landmarks(float(sc.stamps_s[j]), sc.scans[j])
    for j in [j for kk in sorted(due) if kk >= len(sc.stamps_s) for j in due[kk]]:
        late.on_landmarks(float(sc.stamps_s[j]), sc.scans[j])   # the last ones, after the end
    np.testing.assert_allclose(late.pose, ref[-1], atol=1e-9)
    np.testing.assert_allclose(late.covariance, on_time.covariance, atol=1e-12)
    assert late.counters.observations.stale == 0
    assert late.counters.observations.accepted == on_time.counters.observations.accepted


def test_nothing_before_a_reset_is_replayed() -> None:
    loc = _loc()
    for k in range(11):
        loc.on_odom(k * 0.02, 0.1, 0.0)
    loc.reset(1.0, 1.0, 0.0)
    report = loc.on_landmarks(0.1, _true_obs((0.01, 0.0, 0.0)))
    assert report.stale == 3 and loc.pose == (1.0, 1.0, 0.0)


# -- config ---------------------------------------------------------------------------------

@pytest.mark.parametrize("key, value", [
    ("range_sigma_m", 0.0), ("bearing_sigma_rad", -0.1), ("gate_probability", 1.0),
    ("gate_probability", 0.0), ("max_dt_s", 0.0), ("initial_x_m", math.nan),
    ("initial_sigma_xy_m", math.inf), ("wheel_noise_m2_per_m", -1e-5),
])
def test_bad_config_values_name_their_key(key: str, value: float) -> None:
    with pytest.raises(ConfigError, match=f"localization.{key}"):
        load_config(LocalizationConfig, {key: value}, "localization")


def test_unknown_config_keys_are_errors_and_defaults_load() -> None:
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(LocalizationConfig, {"range_sigma": 0.1}, "localization")
    assert load_config(LocalizationConfig, {}, "localization") == CFG
