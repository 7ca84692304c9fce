"""The localization node as a real process over a real Zenoh router.

Two tiers: the test process plays the sensors (odometry, landmarks and the latched landmark map
from the seeded synthetic scenario of `services.localization.scenario`), and the real sim
process drives a 1 m square under open-loop commands while the published pose is compared with
`<ns>/sim/truth`.
"""

from __future__ import annotations

import importlib.util
import json
import math
import threading
import time

import numpy as np
import pytest
import zenoh

from common import messages as m
from common.keys import Keys
from services.localization import scenario as S
from services.localization.config import LocalizationConfig
from services.localization.core import Localizer
from tests.support import Recorder, wait_alive, wait_until

pytestmark = pytest.mark.integration

MODULE = "services.localization"


def _landmark_map(landmarks: dict[int, tuple[float, float]], stamp: float = 0.0) -> m.LandmarkMap:
    return m.LandmarkMap(stamp=stamp, landmarks=[m.Landmark(id=i, x=x, y=y)
                                                 for i, (x, y) in sorted(landmarks.items())])


def _put(session: zenoh.Session, key: str, msg) -> None:
    session.put(key, m.encode(msg))


def _wait_pose_stamp(poses: Recorder, stamp: float, timeout_s: float) -> bool:
    """Wait (polling finely: this runs once per odometry message) for a pose stamped `stamp`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        latest = poses.latest()
        if latest is not None and latest.stamp >= stamp:
            return True
        time.sleep(0.0005)
    return False


def _feed(session: zenoh.Session, keys: Keys, sc: S.Scenario, poses: Recorder) -> None:
    """Publish a scenario's odometry and scans in stamp order, each scan right after its
    odometry, in lockstep: the next odometry goes out once the pose for this one is back (so a
    loaded machine cannot make a scan later than the filter's replay history)."""
    odom = session.declare_publisher(keys.odom)
    scans = session.declare_publisher(keys.landmarks)
    for k, t in enumerate(sc.stamps_s):
        t = float(t)
        x, y, th = sc.truth[k]
        odom.put(m.encode(m.Odometry(stamp=t, x=x, y=y, theta=th, v=float(sc.v_mps[k]),
                                     w=float(sc.w_radps[k]))))
        if k in sc.scans:
            scans.put(m.encode(m.LandmarkObservations(stamp=t, observations=[
                m.LandmarkObservation(id=o.id, range=o.range_m, bearing=o.bearing_rad)
                for o in sc.scans[k]])))
        assert _wait_pose_stamp(poses, t, timeout_s=5), t
    odom.undeclare()
    scans.undeclare()


@pytest.mark.timeout(60)
def test_node_fuses_odometry_and_landmarks_like_the_core(router, zsession, start_service) -> None:
    keys = Keys("loc1")
    sc = S.simulate(seed=5, duration_s=10.0)
    lmap = _landmark_map(sc.landmarks)
    # The latched landmark map, as the sim serves it: a queryable the node `get`s at start.
    queryable = zsession.declare_queryable(
        keys.landmark_map, lambda q: q.reply(keys.landmark_map, m.encode(lmap)))
    poses = Recorder(zsession, keys.pose, m.PoseWithCovariance)
    proc = start_service(MODULE, ["--initial-pose", "0,0,0"], ns=keys.ns)
    assert wait_alive(zsession, keys.ns, ["localization"], timeout_s=20), proc.text()
    assert proc.wait_for_output("got the landmark map with 8 landmarks", 5), proc.text()

    _feed(zsession, keys, sc, poses)
    n = len(sc.stamps_s)
    assert wait_until(lambda: len(poses.messages) >= n, 15), (len(poses.messages), proc.text())
    msgs = poses.messages
    # One pose per odometry message (the first anchors time), stamped with its stamp.
    assert [p.stamp for p in msgs] == pytest.approx(list(sc.stamps_s))
    est = np.array([[p.x, p.y, p.theta] for p in msgs])
    pos, head = S.errors(est, sc.truth)
    assert pos.max() < 0.05 and math.degrees(np.abs(head).max()) < 2.0
    for p in msgs:
        assert np.isfinite(p.cov).all() and np.allclose(p.cov, p.cov.T)
        assert np.linalg.eigvalsh(p.cov).min() > 0
    # The same scenario through the pure core ends in exactly the same place, however the
    # network interleaved scans and odometry (late scans are replayed at their own stamps).
    # One more odometry message gets a pose out that includes the last scan.
    ref = Localizer(LocalizationConfig())
    ref.set_landmark_map(sc.landmarks)
    S.run(ref, sc)
    t_end = float(sc.stamps_s[-1]) + 0.02
    ref.on_odom(t_end, 0.0, 0.0)
    # (at rest where the scenario ended: odometry whose pose jumps is dropped by the gate)
    x_end, y_end, th_end = (float(v) for v in sc.truth[-1])
    _put(zsession, keys.odom, m.Odometry(stamp=t_end, x=x_end, y=y_end, theta=th_end, v=0.0,
                                         w=0.0))
    last = poses.wait_for(lambda p: p.stamp == t_end, timeout_s=5)
    assert last is not None
    np.testing.assert_allclose((last.x, last.y, last.theta), ref.pose, atol=1e-9)
    np.testing.assert_allclose(last.cov, ref.covariance, atol=1e-12)
    assert "callback failed" not in proc.text()
    queryable.undeclare()


@pytest.mark.timeout(60)
def test_bad_input_reinitialisation_and_a_late_landmark_map(router, zsession,
                                                            start_service) -> None:
    keys = Keys("loc2")
    poses = Recorder(zsession, keys.pose, m.PoseWithCovariance)
    # A negative x, passed the way the launcher passes it (a separate argument).
    proc = start_service(MODULE, ["--initial-pose", "-1.5,0.25,3.0"], ns=keys.ns)
    assert wait_alive(zsession, keys.ns, ["localization"], timeout_s=20), proc.text()
    assert proc.wait_for_output("no landmark map yet", 5), proc.text()

    def odom(t: float, v: float = 0.0, w: float = 0.0) -> None:
        _put(zsession, keys.odom, m.Odometry(stamp=t, x=0.0, y=0.0, theta=0.0, v=v, w=w))

    odom(1.0)
    first = poses.wait_for(timeout_s=5)
    assert first is not None and (first.x, first.y, first.theta) == pytest.approx((-1.5, 0.25, 3.0))
    sigma = LocalizationConfig().initial_sigma_xy_m
    assert first.cov[0, 0] == pytest.approx(sigma ** 2)

    # Garbage and semantically bad input: each dropped with a line naming the key.
    zsession.put(keys.odom, b"\x93not msgpack")
    _put(zsession, keys.odom, m.Odometry(stamp=1.02, x=0.0, y=0.0, theta=0.0, v=1e6, w=0.0))
    odom(0.98)                                                # out of order
    _put(zsession, keys.landmark_map, m.LandmarkMap(stamp=0.0, landmarks=[
        m.Landmark(id=1, x=0.0, y=0.0), m.Landmark(id=1, x=1.0, y=0.0)]))
    assert proc.wait_for_output("loc2/odom: dropped message", 5), proc.text()
    assert proc.wait_for_output("implausible", 5), proc.text()
    assert proc.wait_for_output("skipped out-of-order stamp 0.980", 5), proc.text()
    assert proc.wait_for_output("duplicate id(s) [1]", 5), proc.text()

    # A good landmark map published late is picked up from the key.
    _put(zsession, keys.landmark_map, _landmark_map({1: (0.0, 0.25), 2: (-1.5, 2.0)}))
    assert proc.wait_for_output("got the landmark map with 2 landmarks", 5), proc.text()
    _put(zsession, keys.landmarks, m.LandmarkObservations(stamp=1.0, observations=[
        m.LandmarkObservation(id=7, range=1.0, bearing=0.0),
        m.LandmarkObservation(id=1, range=-1.0, bearing=0.0)]))
    assert proc.wait_for_output("id(s) [7] not in the landmark map", 5), proc.text()
    assert proc.wait_for_output("range <= 0", 5), proc.text()

    # A gap longer than max_dt_s is clamped and said so.
    odom(3.5, v=0.1)
    assert proc.wait_for_output("predicted over max_dt_s", 5), proc.text()
    p = poses.wait_for(lambda p: p.stamp == 3.5, timeout_s=5)
    assert p is not None
    assert p.x == pytest.approx(-1.5 + 0.1 * math.cos(3.0), abs=1e-9)   # 1 s of 0.1 m/s

    # Re-initialisation, as MessagePack and as JSON (any Zenoh client can send it).
    _put(zsession, keys.initialpose, m.Pose2D(stamp=3.5, x=2.0, y=-1.0, theta=0.5))
    p = poses.wait_for(lambda p: p.x == 2.0, timeout_s=5)
    assert p is not None and (p.y, p.theta) == pytest.approx((-1.0, 0.5))
    assert p.cov[0, 0] == pytest.approx(sigma ** 2)
    zsession.put(keys.initialpose, json.dumps({"stamp": 3.5, "x": 0.5, "y": 0.5,
                                               "theta": -1.0}).encode())
    assert poses.wait_for(lambda p: (p.x, p.y, p.theta) == (0.5, 0.5, -1.0), 5) is not None
    odom(3.52)
    assert poses.wait_for(lambda p: p.stamp == 3.52, timeout_s=5) is not None
    assert proc.alive() and "callback failed" not in proc.text()
    # Nothing it published was NaN (the Recorder would have failed to decode it).
    assert not poses.errors


# -- with the real sim -------------------------------------------------------------------------

SIM_AVAILABLE = importlib.util.find_spec("services.sim.__main__") is not None
SQUARE_START = (-1.6, -0.5, 0.0)
"""turtlebot3_world: a 1 m square around the pillar at (-1.1, 0), clear of the others."""
SIDE_S, TURN_S, PAUSE_S, V_MPS = 5.0, math.pi / 2, 1.0, 0.2
"""Each side: 5 s at 0.2 m/s, a pause, a left turn at 1 rad/s for pi/2 s, a pause."""


def _square_command(t_s: float) -> tuple[float, float]:
    """Open-loop (v, w) at `t_s` seconds into the square; (0, 0) when done."""
    leg = SIDE_S + PAUSE_S + TURN_S + PAUSE_S
    if t_s < 0 or t_s >= 4 * leg:
        return 0.0, 0.0
    phase = t_s % leg
    if phase < SIDE_S:
        return V_MPS, 0.0
    if SIDE_S + PAUSE_S <= phase < SIDE_S + PAUSE_S + TURN_S:
        return 0.0, 1.0
    return 0.0, 0.0


@pytest.mark.skipif(not SIM_AVAILABLE, reason="services.sim cannot be imported (not written yet)")
@pytest.mark.timeout(120)
def test_pose_tracks_sim_truth_around_a_1m_square(router, zsession, start_service) -> None:
    keys = Keys("loc3")
    x0, y0, th0 = SQUARE_START
    start = f"{x0},{y0},{th0}"
    poses = Recorder(zsession, keys.pose, m.PoseWithCovariance)
    truths = Recorder(zsession, keys.truth, m.Pose2D)
    sim = start_service("services.sim", ["--world", "turtlebot3_world", f"--spawn={start}",
                                         "--rtf", "4", "--seed", "3"], ns=keys.ns)
    loc = start_service(MODULE, ["--initial-pose", start], ns=keys.ns)
    assert wait_alive(zsession, keys.ns, ["sim", "localization"], timeout_s=30), (
        sim.text() + loc.text())
    assert loc.wait_for_output("landmark map with", 10), loc.text()

    # Drive by sim time: a command on every clock tick, from the test's own session.
    t_begin: list[float] = []
    done = threading.Event()

    def on_clock(sample: zenoh.Sample) -> None:
        try:
            stamp = m.decode(m.Clock, sample.payload.to_bytes()).stamp
        except m.MessageError:
            return
        if not t_begin:
            t_begin.append(stamp + 0.5)
        v, w = _square_command(stamp - t_begin[0])
        if stamp - t_begin[0] > 4 * (SIDE_S + TURN_S + 2 * PAUSE_S) + 0.5:
            done.set()
        if not done.is_set():
            zsession.put(keys.cmd_vel, m.encode(m.Twist(stamp=stamp, v=v, w=w)))

    clock = zsession.declare_subscriber(keys.clock, on_clock)
    assert done.wait(60), f"the square did not finish\n{sim.text()}\n{loc.text()}"
    clock.undeclare()

    truth_at = {round(t.stamp, 4): t for t in truths.messages}
    pairs = [(p, truth_at.get(round(p.stamp, 4))) for p in poses.messages
             if p.stamp >= t_begin[0]]
    pairs = [(p, t) for p, t in pairs if t is not None]
    assert len(pairs) > 0.8 * 50 * 4 * (SIDE_S + TURN_S + 2 * PAUSE_S), len(pairs)
    err = np.array([math.hypot(p.x - t.x, p.y - t.y) for p, t in pairs])
    head = np.array([abs(math.remainder(p.theta - t.theta, 2 * math.pi)) for p, t in pairs])
    # The robot really drove the square (the truth moved about 4 m around the pillar) ...
    xs = np.array([t.x for _, t in pairs])
    ys = np.array([t.y for _, t in pairs])
    assert xs.max() - xs.min() > 0.8 and ys.max() - ys.min() > 0.8
    # ... and the published pose stayed within 0.1 m of the truth all the way.
    assert err.max() < 0.1, f"max error {err.max():.3f} m, rms {np.sqrt(np.mean(err ** 2)):.3f}"
    assert math.degrees(head.max()) < 5.0
    assert "callback failed" not in loc.text()
