"""The controller node as a real process over a real Zenoh router.

The test process plays the sim and localization: it owns `<ns>/clock` (100 Hz of sim time, run
at 5x real time), integrates the controller's `<ns>/cmd_vel` into a unicycle pose and publishes it
on `<ns>/pose` (50 Hz), and optionally a lidar scan of a wall on `<ns>/scan` (5 Hz).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from common import messages as m
from common.keys import Keys
from tests.support import Recorder, wait_alive, wait_until

pytestmark = pytest.mark.integration

NS = "ctltest"
KEYS = Keys(NS)
RTF = 5.0
PHYS_DT_S = 0.01


class FakeRobot:
    """Sim + localization stand-in: clock, unicycle integration of cmd_vel, pose, scan."""

    def __init__(self, session: zenoh.Session, x: float = 0.0, y: float = 0.0,
                 theta: float = 0.0, wall_x: float | None = None) -> None:
        self.x, self.y, self.theta = x, y, theta
        self.t = 0.0
        self.v = self.w = 0.0
        self.wall_x = wall_x
        self.publish_pose = True
        self.last_pose_t = 0.0
        self.lock = threading.Lock()
        self.twists: list[tuple[float, m.Twist]] = []  # (sim time at receipt, twist)
        self.speeds: list[tuple[float, float, float]] = []  # (sim time, v, w) applied
        self._clock = session.declare_publisher(KEYS.clock)
        self._pose = session.declare_publisher(KEYS.pose)
        self._scan = session.declare_publisher(KEYS.scan)
        self._sub = session.declare_subscriber(KEYS.cmd_vel, self._on_cmd)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        try:
            tw = m.decode(m.Twist, sample.payload.to_bytes())
        except m.MessageError:
            return
        with self.lock:
            self.twists.append((self.t, tw))
            self.v, self.w = tw.v, tw.w

    def start(self) -> "FakeRobot":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._sub.undeclare()

    def pose(self) -> tuple[float, float, float]:
        with self.lock:
            return self.x, self.y, self.theta

    def speed(self) -> tuple[float, float]:
        with self.lock:
            return self.v, self.w

    def _scan_msg(self) -> m.LaserScan:
        """A 360-beam scan of the infinite wall x = wall_x, seen from the current pose."""
        angles = -math.pi + np.arange(360) * (2 * math.pi / 360)
        world = self.theta + angles
        c = np.cos(world)
        with np.errstate(divide="ignore"):
            r = np.where(c > 1e-6, (self.wall_x - self.x) / c, np.inf)
        r = np.where((r >= 0.12) & (r <= 3.5), r, np.inf).astype("<f4")
        return m.LaserScan(stamp=self.t, angle_min=-math.pi, angle_increment=2 * math.pi / 360,
                           range_min=0.12, range_max=3.5, ranges=r)

    def _run(self) -> None:
        step = 0
        wall0 = time.monotonic()
        while not self._stop.is_set():
            with self.lock:
                self.x += self.v * math.cos(self.theta) * PHYS_DT_S
                self.y += self.v * math.sin(self.theta) * PHYS_DT_S
                self.theta = math.atan2(math.sin(self.theta + self.w * PHYS_DT_S),
                                        math.cos(self.theta + self.w * PHYS_DT_S))
                self.t = round(self.t + PHYS_DT_S, 6)
                self.speeds.append((self.t, self.v, self.w))
                t, x, y, th = self.t, self.x, self.y, self.theta
            step += 1
            self._clock.put(m.encode(m.Clock(stamp=t)))
            if step % 2 == 0 and self.publish_pose:
                self._pose.put(m.encode(m.PoseWithCovariance(
                    stamp=t, x=x, y=y, theta=th, cov=np.eye(3) * 1e-4)))
                self.last_pose_t = t
            if self.wall_x is not None and step % 20 == 0:
                self._scan.put(m.encode(self._scan_msg()))
            delay = wall0 + t / RTF - time.monotonic()
            if delay > 0:
                time.sleep(delay)


def make_path(points: list[tuple[float, float]], goal_id: str,
              goal_theta: float | None = None) -> m.Path:
    pts = np.array(points, dtype=float)
    length = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
    return m.Path(stamp=0.0, goal_id=goal_id, poses=pts, planner="astar", heuristic="euclidean",
                  expanded=0, plan_ms=0.0, length=length, cost=length, goal_theta=goal_theta)


@pytest.fixture
def controller(start_service, zsession, tmp_path: Path):
    """Start the controller (optionally with a [controller] table) and wait for it to be up."""

    def start(**config: float):
        args = []
        if config:
            toml = tmp_path / "controller.toml"
            toml.write_text("[controller]\n" + "".join(f"{k} = {v!r}\n" for k, v in config.items()))
            args = ["--config", str(toml)]
        proc = start_service("services.controller", args=args, ns=NS)
        assert wait_alive(zsession, NS, ["controller"], timeout_s=20), proc.text()
        return proc

    return start


@pytest.fixture
def robot_factory(zsession):
    robots: list[FakeRobot] = []

    def make(**kw) -> FakeRobot:
        r = FakeRobot(zsession, **kw).start()
        robots.append(r)
        return r

    yield make
    for r in robots:
        r.stop()


def put(session: zenoh.Session, key: str, msg) -> None:
    session.put(key, m.encode(msg))


def _status(session: zenoh.Session) -> Recorder:
    return Recorder(session, KEYS.nav_status, m.NavStatus)


def terminal(goal_id: str):
    return lambda s: s.goal_id == goal_id and s.state in m.TERMINAL_STATES


@pytest.mark.timeout(60)
def test_follows_an_l_shaped_path_to_the_goal_and_heading(controller, robot_factory, zsession):
    proc = controller()
    status = _status(zsession)
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    path = make_path([(0.0, 0.0), (1.0, 0.0), (1.0, 0.6)], "g1", goal_theta=math.pi)
    t0 = robot.t
    put(zsession, KEYS.path, path)
    end = status.wait_for(terminal("g1"), timeout_s=30)
    assert end is not None, proc.text()
    assert end.state == "succeeded", end
    x, y, th = robot.pose()
    assert math.hypot(x - 1.0, y - 0.6) <= 0.10
    assert abs(math.atan2(math.sin(th - math.pi), math.cos(th - math.pi))) <= 0.10
    elapsed = end.stamp - t0
    assert elapsed <= 1.5 * path.length / 0.22 + 10.0

    following = [s for s in status.messages if s.goal_id == "g1" and s.state == "following"]
    # 2 Hz of sim time while active (plus the one on acceptance), distance decreasing overall.
    assert abs(len(following) - (1 + 2.0 * elapsed)) <= 3, (len(following), elapsed)
    assert following[0].distance_remaining == pytest.approx(path.length, abs=0.05)
    assert following[-1].distance_remaining < 0.5
    assert len([s for s in status.messages if s.goal_id == "g1" and s.state != "following"]) == 1

    twists = [tw for _, tw in robot.twists]
    assert max(abs(tw.v) for tw in twists) <= 0.22 + 1e-9
    assert max(abs(tw.w) for tw in twists) <= 2.84 + 1e-9
    assert twists[-1].v == 0.0 and twists[-1].w == 0.0
    # 20 Hz of sim time while active (an extra zero Twist between ticks is allowed: the watchdog
    # stops at once on a stale pose; a longer gap only if a clock message was lost under load).
    stamps = [tw.stamp for tw in twists]
    gaps = np.diff(stamps)
    assert gaps.max() <= 0.10 + 1e-6 and gaps.min() >= 0.0
    assert np.count_nonzero(np.isclose(gaps, 0.05)) >= 0.9 * len(gaps)
    assert proc.alive()


@pytest.mark.timeout(60)
def test_cancel_stops_at_once_and_reports_canceled(controller, robot_factory, zsession):
    controller()
    status = _status(zsession)
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (4.0, 0.0)], "long"))
    assert wait_until(lambda: robot.speed()[0] > 0.15, 15), "never got up to speed"
    t_cancel = robot.t
    zsession.put(KEYS.goal_cancel, b'{}')  # JSON, as a user would send it
    end = status.wait_for(terminal("long"), timeout_s=10)
    assert end is not None and end.state == "canceled"
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    with robot.lock:
        k = next(i for i, (t, tw) in enumerate(robot.twists) if t >= t_cancel and tw.v == 0.0)
    zero = robot.twists[k][1]
    # "At once": the zero Twist went out with the `canceled` status, in the cancel's callback
    # (not at the next tick), and nothing but zeros after it.
    assert zero.stamp == end.stamp
    time.sleep(0.5)
    with robot.lock:
        after = [tw for _, tw in robot.twists[k:]]
    assert len(after) == 1  # and nothing after it: the goal is over


@pytest.mark.timeout(60)
def test_a_failed_replan_from_the_planner_stops_the_robot(controller, robot_factory, zsession):
    proc = controller()
    status = _status(zsession)
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (4.0, 0.0)], "replan"))
    assert wait_until(lambda: robot.speed()[0] > 0.15, 15), "never got up to speed"
    # What the planner says when a replan finds no path: the goal is over.
    put(zsession, KEYS.nav_status, m.NavStatus(stamp=robot.t, goal_id="replan", state="no_path",
                                               reason="the map changed: no path"))
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    assert proc.wait_for_output("the planner says no_path", 5)
    time.sleep(0.5)
    ends = [s for s in status.messages if s.goal_id == "replan" and s.state in m.TERMINAL_STATES]
    assert [s.state for s in ends] == ["no_path"]  # the controller adds no second end state


@pytest.mark.timeout(60)
def test_stale_pose_gives_zero_twists_and_resumes(controller, robot_factory, zsession):
    controller()
    status = _status(zsession)
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (2.5, 0.0)], "stale"))
    assert wait_until(lambda: robot.speed()[0] > 0.15, 15)
    robot.publish_pose = False
    t_lost = robot.t
    assert wait_until(lambda: robot.t > t_lost + 2.0, 5)
    time.sleep(0.2)
    with robot.lock:
        last_pose = robot.last_pose_t
        twists = [(t, tw) for t, tw in robot.twists if t > t_lost]
        speeds = [(t, v) for t, v, _ in robot.speeds if t > t_lost]
    # The controller decided to stop once the pose was 0.25 s old (it checks on every 0.01 s
    # clock message, not only on ticks) ...
    first_zero = next(tw for _, tw in twists if tw.v == 0.0 and tw.w == 0.0)
    assert 0.25 < first_zero.stamp - last_pose <= 0.25 + 0.011 + 1e-6
    # ... the robot stopped (how soon in sim time also depends on transport and CPU load: the
    # end-to-end tests judge that) ...
    assert any(v == 0.0 for _, v in speeds)
    # ... and every tick since was a zero Twist, at 20 Hz of sim time.
    zeros = [tw.stamp for _, tw in twists if tw.stamp >= first_zero.stamp]
    assert all(tw.v == 0.0 and tw.w == 0.0 for _, tw in twists if tw.stamp >= first_zero.stamp)
    assert zeros[-1] - zeros[0] > 1.5 and np.diff(zeros).max() <= 0.10 + 1e-6
    assert len(zeros) >= 0.9 * 20 * (zeros[-1] - zeros[0])
    waiting = status.wait_for(lambda s: s.goal_id == "stale" and "pose" in s.reason, 5)
    assert waiting is not None and waiting.state == "following"
    robot.publish_pose = True
    end = status.wait_for(terminal("stale"), timeout_s=30)
    assert end is not None and end.state == "succeeded", end
    assert abs(robot.pose()[0] - 2.5) <= 0.10


@pytest.mark.timeout(60)
def test_wall_ahead_stops_the_robot_then_fails_blocked(controller, robot_factory, zsession):
    controller(blocked_timeout_s=1.5)
    status = _status(zsession)
    robot = robot_factory(wall_x=1.0)
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (2.0, 0.0)], "wall"))
    end = status.wait_for(terminal("wall"), timeout_s=30)
    assert end is not None and end.state == "failed", end
    assert "blocked" in end.reason
    x, _, _ = robot.pose()
    # Stopped short of the wall: the footprint (0.105 m) never reached it.
    assert x + 0.105 < 1.0
    assert x > 0.6  # ... but it did drive up to it
    assert robot.speed() == (0.0, 0.0)


@pytest.mark.timeout(60)
def test_new_goal_preempts_and_replan_keeps_the_goal(controller, robot_factory, zsession):
    controller()
    status = _status(zsession)
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (3.0, 0.0)], "a"))
    assert wait_until(lambda: robot.pose()[0] > 0.3, 15)
    x, y, _ = robot.pose()
    # A replan of the same goal (from the current position) does not restart the goal.
    put(zsession, KEYS.path, make_path([(x, y), (3.0, 0.0)], "a"))
    assert wait_until(lambda: robot.pose()[0] > 0.6, 15)
    assert not [s for s in status.messages if s.goal_id == "a" and s.state != "following"]
    # A new goal preempts: zero velocity and `canceled` for the old goal at once.
    put(zsession, KEYS.goal, m.Goal(x=0.0, y=0.0))
    end = status.wait_for(terminal("a"), timeout_s=10)
    assert end is not None and end.state == "canceled" and "preempted" in end.reason
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    x, y, _ = robot.pose()
    # A late path for the old goal is ignored; the new goal's path is followed.
    put(zsession, KEYS.path, make_path([(x, y), (3.0, 0.0)], "a"))
    time.sleep(0.5)
    assert robot.speed() == (0.0, 0.0)
    put(zsession, KEYS.path, make_path([(x, y), (0.0, 0.0)], "b"))
    end = status.wait_for(terminal("b"), timeout_s=30)
    assert end is not None and end.state == "succeeded", end
    assert math.hypot(*robot.pose()[:2]) <= 0.10


@pytest.mark.timeout(60)
def test_garbage_on_every_input_leaves_it_running(controller, robot_factory, zsession):
    proc = controller()
    status = _status(zsession)
    # Well-formed but meaningless: an empty path, a scan without angular spacing (sent first:
    # the drop log is rate-limited per key).
    put(zsession, KEYS.path, m.Path(stamp=0.0, goal_id="empty", poses=np.zeros((0, 2)),
                                    planner="astar", heuristic="euclidean", expanded=0,
                                    plan_ms=0.0, length=0.0, cost=0.0))
    zsession.put(KEYS.scan, msgpack.packb({  # LaserScan refuses to be built this way
        "stamp": 0.0, "angle_min": 0.0, "angle_increment": 0.0, "range_min": 0.12,
        "range_max": 3.5, "ranges": {"dtype": "<f4", "shape": [4],
                                     "data": np.ones(4, dtype="<f4").tobytes()}}))
    garbage = [b"\xc1", b"not msgpack at all", m.encode(m.Clock(stamp=1.0)), b"{\"x\": 1}",
               m.encode(m.Twist(stamp=0.0, v=math.nan, w=0.0))]
    for key in (KEYS.path, KEYS.pose, KEYS.scan, KEYS.goal, KEYS.goal_cancel, KEYS.clock):
        for payload in garbage:
            zsession.put(key, payload)
    assert proc.wait_for_output("no poses", 5)
    assert proc.wait_for_output("LaserScan.angle_increment: 0.0 rad does not make a scan", 5)
    assert proc.wait_for_output("not MessagePack", 5)
    assert proc.alive()
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (0.8, 0.3)], "after"))
    end = status.wait_for(terminal("after"), timeout_s=30)
    assert end is not None and end.state == "succeeded", (end, proc.text())
    assert not [s for s in status.messages if s.goal_id == "empty"]
    assert "Traceback" not in proc.text()
    assert proc.alive()
