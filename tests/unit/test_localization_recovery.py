"""Lost-estimate recovery: a shoved robot is relocalised from the landmarks; outliers are not.

Issue 13's pedestrian benchmark: a walker pushes the robot, the wheels do not see it, and the
gate then rejects every observation for good. These tests drive the core on the seeded
synthetic scenario with a shove of the truth (no odometry of it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from common.config import ConfigError, load_config
from services.localization import models
from services.localization import scenario as S
from services.localization.config import LocalizationConfig
from services.localization.core import Localizer, LostKind, Observation
from services.localization.relocalize import chi2_quantile, fit_pose

CFG = LocalizationConfig()
SHOVE_T_S = 10.0
SHOVE = (SHOVE_T_S, 0.3, -0.4, 0.8)          # 0.5 m and 0.8 rad, unseen by the wheels


def _localizer(sc: S.Scenario, cfg: LocalizationConfig = CFG) -> Localizer:
    loc = Localizer(cfg)
    loc.set_landmark_map(sc.landmarks)
    return loc


def _run_late(loc: Localizer, sc: S.Scenario, late_steps: int) -> np.ndarray:
    """Feed the scenario with every scan delivered `late_steps` odometry steps late."""
    est = np.empty((len(sc.stamps_s), 3))
    for k, t in enumerate(sc.stamps_s):
        loc.on_odom(float(t), float(sc.v_mps[k]), float(sc.w_radps[k]))
        j = k - late_steps
        if j in sc.scans:
            loc.on_landmarks(float(sc.stamps_s[j]), sc.scans[j])
        est[k] = loc.pose
    return est


# -- (a) the shoved robot recovers ------------------------------------------------------------

@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("delivery", ["after", "first", "late"])
def test_a_shoved_robot_is_relocalised_from_the_landmarks(seed: int, delivery: str) -> None:
    sc = S.simulate(seed=seed, duration_s=20.0, shove=SHOVE)
    loc = _localizer(sc)
    if delivery == "late":
        est = _run_late(loc, sc, late_steps=5)           # 100 ms late: fused by replay
    else:
        est, _ = S.run(loc, sc, scans_first=delivery == "first")
    pos, head = S.errors(est, sc.truth)
    before = sc.stamps_s < SHOVE_T_S
    assert pos[before].max() < 0.05                      # fine before the shove
    events = loc.take_events()
    assert [e.kind for e in events] == [LostKind.LOST, LostKind.RELOCALIZED]
    lost, fixed = events
    # Declared lost after the configured streak (>= 10 scans over >= 1 s), fixed within ~2 s.
    assert lost.stamp - SHOVE_T_S >= CFG.lost_after_s - 0.1
    assert fixed.stamp - SHOVE_T_S < 3.0
    assert fixed.fix is not None and fixed.fix.consistent
    after = sc.stamps_s >= SHOVE_T_S + 3.0
    assert pos[after].max() < 0.05, f"position error {pos[after].max():.3f} m after recovery"
    assert np.abs(head[after]).max() < 0.05, f"heading error {np.abs(head[after]).max():.3f} rad"
    assert loc.relocalizations == 1 and not loc.lost
    # Normal fusion resumed: the observations after the fix are accepted again.
    tail = [k for k in sc.scans if sc.stamps_s[k] >= SHOVE_T_S + 4.0]
    n_tail = sum(len(sc.scans[k]) for k in tail)
    r0 = loc.counters.observations.rejected
    a0 = loc.counters.observations.accepted
    assert n_tail > 100 and r0 < a0


def test_without_relocalisation_the_shove_leaves_the_estimate_off_for_good() -> None:
    # Control for the test above (the symptom): the gate locks the wrong estimate in.
    sc = S.simulate(seed=1, duration_s=20.0, shove=SHOVE)
    loc = _localizer(sc, dataclasses.replace(CFG, relocalize=False))
    est, _ = S.run(loc, sc)
    pos, head = S.errors(est, sc.truth)
    after = sc.stamps_s >= SHOVE_T_S + 3.0
    assert pos[after].min() > 0.3
    assert loc.take_events() == [] and loc.relocalizations == 0


def test_a_fix_needs_the_configured_number_of_landmarks() -> None:
    # Only two landmarks in view (issue 13's corridor has two in view at a time): asking for
    # three, the estimate stays lost; the default (two, once three fixes in a row agree)
    # relocalises.
    two = {0: (-0.8, -0.8), 4: (0.5, 0.5)}
    sc = S.simulate(seed=5, duration_s=16.0, landmarks=two, shove=SHOVE)
    loc = _localizer(sc, dataclasses.replace(CFG, relocalize_min_landmarks=3))
    S.run(loc, sc)
    assert loc.relocalizations == 0
    loc2 = _localizer(sc)
    est, _ = S.run(loc2, sc)
    pos, head = S.errors(est, sc.truth)
    assert loc2.relocalizations == 1
    assert pos[-50:].max() < 0.05 and np.abs(head[-50:]).max() < 0.05


def test_two_landmark_fixes_are_used_only_once_several_agree() -> None:
    # with relocalize_confirm_fixes = 1 the first consistent two-landmark fix is taken; with
    # the default (3), the reset comes batches later, on the robot as well
    two = {0: (-0.8, -0.8), 4: (0.5, 0.5)}
    sc = S.simulate(seed=5, duration_s=16.0, landmarks=two, shove=SHOVE)
    first = _localizer(sc, dataclasses.replace(CFG, relocalize_confirm_fixes=1))
    S.run(first, sc)
    confirmed = _localizer(sc)
    S.run(confirmed, sc)
    (a,) = [e for e in first.take_events() if e.kind == LostKind.RELOCALIZED]
    (b,) = [e for e in confirmed.take_events() if e.kind == LostKind.RELOCALIZED]
    assert b.stamp > a.stamp
    for event in (a, b):  # each reset lands on the robot (truth at the filter's time)
        k = int(np.searchsorted(sc.stamps_s, event.stamp))
        near = [math.hypot(event.pose_after[0] - sc.truth[i][0],
                           event.pose_after[1] - sc.truth[i][1]) for i in range(k, k + 10)]
        assert min(near) < 0.05, near


# -- (b) outliers in normal running are still gated, and are no reason to relocalise ----------

def _converged(seed: int = 4) -> tuple[Localizer, S.Scenario]:
    sc = S.simulate(seed=seed, duration_s=5.0)
    loc = _localizer(sc)
    S.run(loc, sc)
    return loc, sc


def test_a_single_bad_observation_does_not_move_the_estimate() -> None:
    loc, sc = _converged()
    pose, cov = loc.pose, loc.covariance
    x, y, g = sc.truth[-1]
    r, b = models.observe(x, y, g, *sc.landmarks[2])
    report = loc.on_landmarks(loc.stamp, [Observation(2, r + 1.0, b + 0.5)])
    assert report.rejected == 1 and report.accepted == 0
    assert loc.pose == pose and np.array_equal(loc.covariance, cov)
    assert not loc.lost and loc.take_events() == []


def test_single_outliers_in_normal_running_are_gated_and_trigger_nothing() -> None:
    # One observation of every scan is a wild outlier for 40 s: each is rejected, its
    # batch-mates are fused, and the estimate stays as good as without them.
    sc = S.simulate(seed=11, duration_s=40.0)
    clean, _ = S.run(_localizer(sc), sc)
    rng = np.random.default_rng(3)
    outliers = 0
    for k, scan in sc.scans.items():
        if len(scan) >= 3:
            i = int(rng.integers(len(scan)))
            ob = scan[i]
            scan[i] = Observation(ob.id, ob.range_m + 0.8,
                                  ob.bearing_rad + float(rng.uniform(0.3, 1.0)))
            outliers += 1
    loc = _localizer(sc)
    est, _ = S.run(loc, sc)
    pos, head = S.errors(est, sc.truth)
    assert outliers > 350
    assert loc.counters.observations.rejected >= outliers
    assert loc.take_events() == [] and loc.relocalizations == 0 and not loc.lost
    assert pos.max() < 0.05 and math.degrees(np.abs(head).max()) < 2.0
    # Next to the clean run it loses a little information, nothing more.
    assert np.abs(est[:, :2] - clean[:, :2]).max() < 0.03


@pytest.mark.parametrize("landmarks", [None, {0: (-0.8, -0.8), 4: (0.5, 0.5)}],
                         ids=["all", "two"])
def test_a_burst_of_garbage_is_no_fix_and_the_estimate_is_kept(landmarks) -> None:
    # 3 s of random ranges and bearings (all observations): the detector calls the estimate
    # lost, but garbage agrees on no pose, so nothing is re-initialised; the clean scans after
    # the burst are accepted again (regained). With two landmarks in view a garbage pair
    # passes the one-dof check now and then, but such fixes do not agree in a row.
    sc = S.simulate(seed=21, duration_s=30.0, **({"landmarks": landmarks} if landmarks else {}))
    rng = np.random.default_rng(99)
    for k in [k for k in sc.scans if 20.0 <= sc.stamps_s[k] < 23.0]:
        sc.scans[k] = [Observation(ob.id, float(rng.uniform(0.2, 3.5)),
                                   float(rng.uniform(-math.pi, math.pi))) for ob in sc.scans[k]]
    loc = _localizer(sc)
    est, _ = S.run(loc, sc)
    pos, head = S.errors(est, sc.truth)
    kinds = [e.kind for e in loc.take_events()]
    assert kinds == [LostKind.LOST, LostKind.REGAINED]
    assert loc.relocalizations == 0
    assert pos.max() < 0.1 and math.degrees(np.abs(head).max()) < 5.0


def test_initialpose_clears_the_lost_state() -> None:
    sc = S.simulate(seed=1, duration_s=7.9)
    rng = np.random.default_rng(5)
    for k in [k for k in sc.scans if sc.stamps_s[k] >= 5.0]:      # garbage to the end: no fix
        sc.scans[k] = [Observation(ob.id, float(rng.uniform(0.2, 3.5)),
                                   float(rng.uniform(-math.pi, math.pi))) for ob in sc.scans[k]]
    loc = _localizer(sc)
    S.run(loc, sc)
    assert loc.lost and loc.detector.streak > 10
    loc.reset(*sc.truth[-1])
    assert not loc.lost and loc.detector.streak == 0


# -- the fix ---------------------------------------------------------------------------------

def test_fit_pose_recovers_the_pose_from_exact_observations() -> None:
    truth = (0.7, -0.3, 2.9)
    lms = list(S.LOOP_LANDMARKS.values())[:4]
    obs = [(*lm, *models.observe(*truth, *lm)) for lm in lms]
    fix = fit_pose(obs, 0.05, 0.02, 0.99)
    assert fix is not None and fix.consistent and fix.dof == 5
    assert (fix.x_m, fix.y_m, fix.theta_rad) == pytest.approx(truth, abs=1e-9)
    assert fix.chi2 < 1e-12
    assert np.all(np.linalg.eigvalsh(fix.cov) > 0)


def test_fit_pose_covariance_matches_a_monte_carlo() -> None:
    truth = (0.2, 0.4, -1.0)
    lms = list(S.LOOP_LANDMARKS.values())[:3]
    rng = np.random.default_rng(0)
    errs, chis = [], []
    for _ in range(400):
        obs = [(*lm, r + 0.05 * rng.standard_normal(), b + 0.02 * rng.standard_normal())
               for lm in lms for r, b in [models.observe(*truth, *lm)]]
        fix = fit_pose(obs, 0.05, 0.02, 0.99)
        assert fix is not None
        e = np.array([fix.x_m - truth[0], fix.y_m - truth[1],
                      math.remainder(fix.theta_rad - truth[2], 2 * math.pi)])
        errs.append(e @ np.linalg.solve(fix.cov, e))
        chis.append(fix.chi2)
    assert 2.6 < np.mean(errs) < 3.4                  # NEES of the fix ~ 3 (3 states)
    assert 2.6 < np.mean(chis) < 3.4                  # residual chi2 ~ 2n - 3 = 3 dof


def test_fit_pose_refuses_what_fixes_nothing() -> None:
    assert fit_pose([(1.0, 0.0, 1.0, 0.0)], 0.05, 0.02, 0.99) is None         # one landmark
    same = [(1.0, 0.0, 1.0, 0.0), (1.0, 0.0, 1.0, 0.0)]                       # one place
    assert fit_pose(same, 0.05, 0.02, 0.99) is None
    # Observations that agree on no pose: a fix, but not a consistent one.
    bad = [(2.0, 0.0, 2.0, 0.0), (0.0, 2.0, 2.0, math.pi / 2), (-1.5, -1.5, 0.4, 0.0)]
    fix = fit_pose(bad, 0.05, 0.02, 0.99)
    assert fix is not None and not fix.consistent


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 9, 15])
def test_chi2_quantile_against_scipy(dof: int) -> None:
    assert chi2_quantile(dof, 0.99) == pytest.approx(chi2.ppf(0.99, dof), rel=0.01)


# -- (c) config -----------------------------------------------------------------------------

@pytest.mark.parametrize("key, value", [
    ("relocalize_min_landmarks", 1), ("relocalize_min_landmarks", 2.5),
    ("relocalize_min_landmarks", True), ("lost_after_scans", 0), ("lost_after_scans", 1.5),
    ("lost_after_s", -1.0), ("lost_after_s", math.nan), ("lost_rejected_share", 0.0),
    ("lost_rejected_share", 1.5), ("lost_rejected_share", math.nan), ("relocalize", "yes"),
])
def test_bad_recovery_config_values_name_their_key(key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"localization.{key}"):
        load_config(LocalizationConfig, {key: value}, "localization")


def test_recovery_config_loads() -> None:
    cfg = load_config(LocalizationConfig, {"relocalize": False, "lost_after_scans": 5,
                                           "lost_after_s": 0.5, "lost_rejected_share": 1.0,
                                           "relocalize_min_landmarks": 2}, "localization")
    assert (cfg.relocalize, cfg.lost_after_scans, cfg.lost_after_s, cfg.lost_rejected_share,
            cfg.relocalize_min_landmarks) == (False, 5, 0.5, 1.0, 2)


def test_the_node_logs_each_change_once_with_what_happened() -> None:
    from services.localization.node import describe
    sc = S.simulate(seed=1, duration_s=12.0, shove=SHOVE)
    loc = _localizer(sc)
    S.run(loc, sc)
    lines = [describe(e, CFG) for e in loc.take_events()]
    assert len(lines) == 2 and loc.take_events() == []
    assert "estimate lost" in lines[0] and "11 scans in a row" in lines[0]
    assert "relocalised from" in lines[1] and "chi2" in lines[1]


# -- on the real sim's physics ----------------------------------------------------------------

def _shoved_in_the_corridor(relocalize: bool) -> tuple[np.ndarray, Localizer]:
    """The sim core itself (pymunk, motor drive, its encoders and landmark sensor; no process):
    corridor_crowd with the robot standing in the lane of `north_walker`, who does not yield
    and pushes it along the corridor. Rows (t, position error, heading error, truth moved)."""
    from common.geometry import wrap_angle
    from services.sim.config import SimConfig
    from services.sim.core import SimCore
    from services.sim.worlds import load_world

    world = load_world("corridor_crowd")
    spawn = (-1.5, 0.45, 0.0)
    core = SimCore(world, SimConfig(drive="motor"), spawn=spawn)
    loc = Localizer(dataclasses.replace(CFG, relocalize=relocalize, initial_x_m=spawn[0],
                                        initial_y_m=spawn[1], initial_theta_rad=spawn[2]))
    loc.set_landmark_map({lm.id: (lm.x, lm.y) for lm in world.landmarks})
    rows = []
    while core.time_s < 30.0:
        core.command(0.0, 0.0)
        core.step()
        t = round(core.time_s, 6)
        if core.is_due(50.0):
            o = core.odometry()
            loc.on_odom(t, o.v_mps, o.w_radps)
        if core.is_due(10.0):
            loc.on_landmarks(t, [Observation(i, r, b) for i, r, b in core.observe_landmarks()])
            x, y, th = core.truth()
            ex, ey, eth = loc.pose
            rows.append((t, math.hypot(ex - x, ey - y), abs(wrap_angle(eth - th)),
                         math.hypot(x - spawn[0], y - spawn[1])))
    return np.array(rows), loc


def test_a_robot_shoved_by_a_walker_in_the_sim_is_relocalised() -> None:
    rows, loc = _shoved_in_the_corridor(relocalize=True)
    assert rows[:, 3].max() > 1.0                 # the walker did push it (about 1.9 m)
    assert loc.relocalizations >= 1
    last = rows[rows[:, 0] > 25.0]
    assert last[:, 1].max() < 0.05 and last[:, 2].max() < 0.05
    off, _ = _shoved_in_the_corridor(relocalize=False)
    assert off[off[:, 0] > 25.0, 1].min() > 0.5   # control: lost for good without it
