"""The EKF judged on the real sim, not on its own scenario generator: the sim process (motor
drive: PID, motors, tyres with slip, quantised encoders) and the localization process over a
real router, the robot driven by a scripted cmd_vel (a 1 m square, LAPS laps, open loop, so
neither the planner nor the controller is needed), and the published pose with its covariance
compared with `<ns>/sim/truth`.

The check: over the run, the mean NEES (x, y, theta) lies in [NEES_MEAN_LOW, NEES_MEAN_HIGH]
(3 for a consistent filter). The same check, on the same recorded odometry and landmarks, fails
a filter that trusts its odometry 100 times too much (so the test can fail). Where the bound
comes from: `python bench/bench_localization.py --nees-band` (section 5 of its docstring).
"""

from __future__ import annotations

import math
import threading
from dataclasses import replace

import numpy as np
import pytest
import zenoh

from common import messages as m
from common.geometry import wrap_angle
from common.keys import Keys
from services.localization.config import LocalizationConfig
from services.localization.core import Localizer, Observation
from services.sim.worlds import load_world
from tests.integration.test_localization_node import (PAUSE_S, SIDE_S, SQUARE_START, TURN_S,
                                                      _square_command)
from tests.support import Recorder, wait_alive

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

NEES_MEAN_LOW, NEES_MEAN_HIGH = 1.0, 6.5
"""A lap is 35 s of strongly correlated samples, so one run's mean NEES spreads even when the
filter is right. Over 100 seeded two-lap runs in the sim core (`bench_localization.py
--nees-band`) a consistent filter's mean stayed in 1.98-5.37 and one trusting its odometry 10x
too much in 6.90-21.36; one lap overlapped (up to 6.82 against down to 5.14), and the share of
poses in the 95 % band, asserted at >= 85 % until session 10, failed about one live run in six.
docs/localization.md, "The real-sim NEES test's bound"."""
CHI2_3_95 = (0.2158, 9.3484)
LAP_S = 4 * (SIDE_S + TURN_S + 2 * PAUSE_S)
LAPS = 2


def nees_check(pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """(mean NEES, share inside CHI2_3_95) of (estimate, covariance, truth) triples."""
    values = []
    for est, cov, truth in pairs:
        e = est - truth
        e[2] = wrap_angle(float(e[2]))
        values.append(float(e @ np.linalg.solve(cov, e)))
    v = np.array(values)
    return float(v.mean()), float(np.mean((v >= CHI2_3_95[0]) & (v <= CHI2_3_95[1])))


def test_real_sim_nees_stays_in_its_band(zsession, start_service) -> None:
    keys = Keys("nees")
    x0, y0, th0 = SQUARE_START
    start = f"{x0},{y0},{th0}"
    poses = Recorder(zsession, keys.pose, m.PoseWithCovariance)
    truths = Recorder(zsession, keys.truth, m.Pose2D)
    odoms = Recorder(zsession, keys.odom, m.Odometry)
    scans = Recorder(zsession, keys.landmarks, m.LandmarkObservations)
    collisions = Recorder(zsession, keys.collision, m.Collision)
    # rtf 4: LAPS laps in about 18 s of wall time
    sim = start_service("services.sim", ["--world", "turtlebot3_world", f"--spawn={start}",
                                         "--rtf", "4", "--seed", "7", "--drive", "motor"],
                        ns=keys.ns)
    loc = start_service("services.localization", ["--initial-pose", start], ns=keys.ns)
    assert wait_alive(zsession, keys.ns, ["sim", "localization"]), (
        sim.text() + loc.text())
    assert loc.wait_for_output("landmark map with", 10), loc.text()

    t_begin: list[float] = []
    done = threading.Event()

    def on_clock(sample: zenoh.Sample) -> None:
        try:
            stamp = m.decode(m.Clock, sample.payload.to_bytes()).stamp
        except m.MessageError:
            return
        if not t_begin:
            t_begin.append(stamp + 0.5)
        t = stamp - t_begin[0]
        if t > LAPS * LAP_S + 1.0:
            done.set()
        if not done.is_set():
            v, w = _square_command(t % LAP_S) if t < LAPS * LAP_S else (0.0, 0.0)
            zsession.put(keys.cmd_vel, m.encode(m.Twist(stamp=stamp, v=v, w=w)))

    clock = zsession.declare_subscriber(keys.clock, on_clock)
    assert done.wait(120), f"the square did not finish\n{sim.text()}\n{loc.text()}"
    clock.undeclare()

    truth_at = {round(t.stamp, 4): np.array([t.x, t.y, t.theta]) for t in truths.messages}
    # A contact makes the wheels slip against what they push (odometry wrong by design, issue
    # 17): the band is the filter's claim for driving, so the poses after a first contact (an
    # open-loop square knocked off course when a loaded machine delays the script's commands
    # past the sim's watchdog) are not judged, and most of the lap must come before it.
    first_contact = min((c.stamp for c in collisions.messages), default=math.inf)
    pairs = [(np.array([p.x, p.y, p.theta]), np.asarray(p.cov, float).reshape(3, 3),
              truth_at[round(p.stamp, 4)]) for p in poses.messages
             if t_begin[0] <= p.stamp < first_contact and round(p.stamp, 4) in truth_at]
    assert len(pairs) > 0.6 * 50 * LAPS * LAP_S, (len(pairs), first_contact)
    moved = np.array([t for _, _, t in pairs])
    assert np.ptp(moved[:, 0]) > 0.8 and np.ptp(moved[:, 1]) > 0.8  # it drove the square
    mean, share = nees_check(pairs)
    context = (f"NEES mean {mean:.2f}, {share:.1%} in band; collisions "
               f"{[(c.stamp, c.x, c.y) for c in collisions.messages]}; sim warnings: "
               + " | ".join(line for line in sim.text().splitlines() if "WARNING" in line)
               + " | localization: " + " | ".join(loc.text().splitlines()[-4:]))
    assert NEES_MEAN_LOW <= mean <= NEES_MEAN_HIGH, context

    # The same check fails an overconfident filter fed the same odometry and landmarks.
    cfg = LocalizationConfig()
    tight = Localizer(replace(cfg, initial_x_m=x0, initial_y_m=y0, initial_theta_rad=th0,
                              wheel_noise_m2_per_m=cfg.wheel_noise_m2_per_m / 100,
                              wheel_noise_floor_m2_per_s=cfg.wheel_noise_floor_m2_per_s / 100))
    world = load_world("turtlebot3_world")
    tight.set_landmark_map({lm.id: (lm.x, lm.y) for lm in world.landmarks})
    scans_at = {round(s.stamp, 4): s for s in scans.messages}
    replayed = []
    for o in sorted(odoms.messages, key=lambda o: o.stamp):
        tight.on_odom(o.stamp, o.v, o.w)
        s = scans_at.get(round(o.stamp, 4))
        if s is not None:
            tight.on_landmarks(s.stamp, [Observation(ob.id, ob.range, ob.bearing)
                                         for ob in s.observations])
        truth = truth_at.get(round(o.stamp, 4))
        if o.stamp >= t_begin[0] and truth is not None:
            replayed.append((np.array(tight.pose), tight.covariance.copy(), truth))
    tight_mean, tight_share = nees_check(replayed)
    assert not NEES_MEAN_LOW <= tight_mean <= NEES_MEAN_HIGH, (tight_mean, tight_share)
    print(f"real-sim NEES mean {mean:.2f}, {share:.1%} in band over {len(pairs)} poses; "
          f"overconfident filter {tight_mean:.2f}, {tight_share:.1%}; "
          f"{sim.text().count('stopping the robot')} command-watchdog stops")
    assert "callback failed" not in loc.text()
    assert not math.isnan(mean)
