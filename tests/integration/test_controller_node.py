"""The controller server as a real process over a real Zenoh router.

The test process plays the sim and localization: it owns `<ns>/clock` (100 Hz of sim time, run
at 2.5x real time), integrates the controller's `<ns>/cmd_vel` into a unicycle pose and publishes it
on `<ns>/pose` (50 Hz), and optionally a lidar scan of walls on `<ns>/scan` (5 Hz). It plays the
navigator too: it publishes Paths and Behaviors and watches FollowState on
`<ns>/controller/state`.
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
RTF = 2.5
"""Not 5: the controller stops on a pose older than `pose_timeout_s` (0.25 s of sim time), which
at rtf 5 is 50 ms of wall time; on a loaded 2-core machine (load 10-13) a pose stream stalls
that long now and then, and the controller's (correct) stale-pose stop broke the test's "a new
path for the same goal never stops the robot" (issue 15, item 5). At 2.5 it takes a 100 ms stall."""
PHYS_DT_S = 0.01
MAX_DEBT_WALL_S = 0.004
"""The most lag (wall time) the fake robot repays by running steps back to back: 0.01 s of sim
time at rtf 2.5, one step, well under the controller's period (0.05 s)."""


class FakeRobot:
    """Sim + localization stand-in: clock, unicycle integration of cmd_vel, pose, scan."""

    def __init__(self, session: zenoh.Session, x: float = 0.0, y: float = 0.0,
                 theta: float = 0.0, walls: tuple[float, ...] = ()) -> None:
        self.x, self.y, self.theta = x, y, theta
        self.t = 0.0
        self.v = self.w = 0.0
        self.walls = walls
        """Infinite walls x = value, seen by the lidar."""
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
        """A 360-beam scan of the infinite walls x = value, seen from the current pose."""
        angles = -math.pi + np.arange(360) * (2 * math.pi / 360)
        world = self.theta + angles
        c = np.cos(world)
        r = np.full(360, np.inf)
        for wall_x in self.walls:
            with np.errstate(divide="ignore", invalid="ignore"):
                hit = (wall_x - self.x) / c
            r = np.where((np.abs(c) > 1e-6) & (hit > 0), np.minimum(r, hit), r)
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
            if step % 20 == 0:
                self._scan.put(m.encode(self._scan_msg()))
            delay = wall0 + t / RTF - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -MAX_DEBT_WALL_S:
                # Behind (a loaded machine): slow down instead of repaying the debt in a burst.
                # A burst integrates the last Twist over sim time the controller never sees
                # (it cannot answer between steps run flat out): a spin overshot by 2.9 rad.
                wall0 = time.monotonic() - t / RTF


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
        assert wait_alive(zsession, NS, ["controller"]), proc.text()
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


def states(session: zenoh.Session) -> Recorder:
    return Recorder(session, KEYS.controller_state, m.FollowState)


def ended(goal_id: str):
    return lambda s: s.goal_id == goal_id and s.state in ("succeeded", "failed")


def of(rec: Recorder, goal_id: str) -> list[m.FollowState]:
    return [s for s in rec.messages if s.goal_id == goal_id]


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@pytest.mark.timeout(60)
def test_follows_a_path_to_succeeded_then_idle(controller, robot_factory, zsession):
    proc = controller()
    rec = states(zsession)
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    path = make_path([(0.0, 0.0), (1.0, 0.0), (1.0, 0.6)], "g1", goal_theta=math.pi)
    t0 = robot.t
    put(zsession, KEYS.path, path)
    end = rec.wait_for(ended("g1"), timeout_s=30)
    assert end is not None, proc.text()
    assert end.state == "succeeded", end
    idle = rec.wait_for(lambda s: s.goal_id == "g1" and s.state == "idle", 5)
    assert idle is not None
    x, y, th = robot.pose()
    assert math.hypot(x - 1.0, y - 0.6) <= 0.10
    assert abs(wrap(th - math.pi)) <= 0.10
    elapsed = end.stamp - t0
    assert elapsed <= 1.5 * path.length / 0.22 + 10.0

    mine = of(rec, "g1")
    seq = [s.state for s in mine]
    assert seq[0] == "following" and seq[-2:] == ["succeeded", "idle"]
    assert seq.count("succeeded") == 1 and "failed" not in seq and "blocked" not in seq
    assert "rotating" in seq  # the corner and the final alignment are turns in place
    driving = [s for s in mine if s.state in ("following", "rotating")]
    # 10 Hz of sim time while active (plus one per change of state).
    assert abs(len(driving) - 10.0 * elapsed) <= 0.15 * 10.0 * elapsed + 5, (len(driving),
                                                                             elapsed)
    assert driving[0].distance_remaining == pytest.approx(path.length, abs=0.05)
    assert driving[-1].distance_remaining < 0.5
    # Idle: nothing more is reported.
    time.sleep(0.5)
    assert of(rec, "g1")[-1].state == "idle" and len(of(rec, "g1")) == len(mine)

    twists = [tw for _, tw in robot.twists]
    assert max(abs(tw.v) for tw in twists) <= 0.22 + 1e-9
    assert max(abs(tw.w) for tw in twists) <= 2.84 + 1e-9
    assert twists[-1].v == 0.0 and twists[-1].w == 0.0
    stamps = [tw.stamp for tw in twists]
    gaps = np.diff(stamps)
    assert gaps.max() <= 0.10 + 1e-6 and gaps.min() >= 0.0
    # 20 Hz of sim time; a moving command carries the stamp of its pose (50 Hz here), so a gap
    # is 0.05 s give or take one pose period, and they average 0.05 s.
    assert np.count_nonzero(np.abs(gaps - 0.05) <= 0.02 + 1e-6) >= 0.9 * len(gaps)
    assert abs((stamps[-1] - stamps[0]) / len(gaps) - 0.05) < 0.005
    assert proc.alive()


@pytest.mark.timeout(60)
def test_empty_path_stops_at_once_and_same_goal_replaces_without_stop(controller,
                                                                       robot_factory, zsession):
    proc = controller()
    rec = states(zsession)
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (3.0, 0.0)], "a"))
    assert wait_until(lambda: robot.pose()[0] > 0.3, 15)
    # A new path for the same goal (from where the robot is): no stop, no new start.
    x, y, _ = robot.pose()
    n_before = len(robot.speeds)
    n_log = len(proc.output)
    put(zsession, KEYS.path, make_path([(x, y), (3.0, 0.2)], "a"))
    assert wait_until(lambda: robot.pose()[0] > x + 0.3, 15)
    with robot.lock:
        since = [v for _, v, _ in robot.speeds[n_before:]]
    # It never stopped for the new path. A stop for a stale pose (the controller's safety: no
    # pose for 0.25 s of sim time, 100 ms of wall time here, which a loaded machine can stall
    # a stream for) is not one: each stop must be one of those the controller logged.
    stops = sum(1 for a, b in zip(since, since[1:]) if a > 0.1 and b <= 0.1)
    stale = sum("waiting for a fresh pose" in line for line in proc.output[n_log:])
    assert stops <= stale, (stops, stale, proc.text()[-2000:])
    assert [s.state for s in of(rec, "a")].count("following") >= 2
    assert {s.state for s in of(rec, "a")} <= {"following", "rotating"}

    # An empty path: the controller stops at once (no Twist that drives is stamped later than
    # 0.5 s of sim time after the path, and a zero one follows), then idle and silence. Judged on
    # the stamps the publishers wrote: the Path's (this process's clock when it put it) and the
    # Twists' (the controller's clock when it sent them). The sim time at which a Twist
    # *arrived here* is not used: each 10 ms of wall time a message spends queued on a loaded
    # machine counts as 0.05 s of sim time at rtf 5 (0.81 s was seen under load), which is the
    # machine's scheduling, not the controller's reaction. Nor is "the first zero Twist after
    # the put": a stale-pose stop just before it is one too.
    with robot.lock:
        t_stop = robot.t
        n_twists = len(robot.twists)
    put(zsession, KEYS.path, m.Path(stamp=t_stop, goal_id="a", poses=np.zeros((0, 2)),
                                    planner="astar", heuristic="diagonal", expanded=0,
                                    plan_ms=0.0, length=0.0, cost=0.0))
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 15)  # a hang guard only
    idle = rec.wait_for(lambda s: s.goal_id == "a" and s.state == "idle", 15)
    assert idle is not None
    time.sleep(0.5)
    with robot.lock:
        since_put = [tw for _, tw in robot.twists[n_twists:]]
    driving = [i for i, tw in enumerate(since_put) if tw.v != 0.0 or tw.w != 0.0]
    late = [tw.stamp for tw in since_put if (tw.v != 0.0 or tw.w != 0.0)
            and tw.stamp - t_stop > 0.5]
    assert not late, (t_stop, late, proc.text()[-2000:])
    zeros_after = since_put[driving[-1] + 1:] if driving else since_put
    assert 1 <= len(zeros_after) <= 2, (t_stop, since_put)  # the stop, then silence

    # A different goal starts over.
    x, y, _ = robot.pose()
    put(zsession, KEYS.path, make_path([(x, y), (x + 0.5, y)], "b"))
    end = rec.wait_for(ended("b"), timeout_s=30)
    assert end is not None and end.state == "succeeded"


@pytest.mark.timeout(90)
def test_spin_and_backup_behaviors_preempt_the_path_and_check_the_scan(controller,
                                                                     robot_factory, zsession):
    proc = controller()
    rec = states(zsession)
    robot = robot_factory(walls=(-0.6,))  # a wall 0.6 m behind the start
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (3.0, 0.0)], "p"))
    assert wait_until(lambda: robot.speed()[0] > 0.1, 15)

    # Spin a quarter turn counter-clockwise (preempting the path), then three quarters back.
    _, _, th0 = robot.pose()
    put(zsession, KEYS.behavior, m.Behavior(goal_id="p", kind="spin", amount=math.pi / 2))
    first = rec.wait_for(lambda s: s.goal_id == "p" and s.state == "recovering", 5)
    assert first is not None and first.reason == "spin 1.5708", first  # Behavior.started
    end = rec.wait_for(ended("p"), timeout_s=20)
    assert end is not None and end.state == "succeeded", (end, proc.text())
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    x1, y1, th1 = robot.pose()
    assert abs(wrap(th1 - th0 - math.pi / 2)) <= 0.1, (th0, th1)
    rec.clear()
    put(zsession, KEYS.behavior, m.Behavior(goal_id="s2", kind="spin", amount=-1.5 * math.pi))
    end = rec.wait_for(ended("s2"), timeout_s=30)
    assert end is not None and end.state == "succeeded", end
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    _, _, th2 = robot.pose()
    assert abs(wrap(th2 - (th1 - 1.5 * math.pi))) <= 0.1, (th1, th2)
    assert rec.wait_for(lambda s: s.goal_id == "s2" and s.state == "idle", 5) is not None

    # Face +x again (a spin), then back up 0.2 m: about that far, straight back.
    put(zsession, KEYS.behavior, m.Behavior(goal_id="s3", kind="spin", amount=wrap(-th2)))
    assert rec.wait_for(ended("s3"), timeout_s=20).state == "succeeded"
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    xb, yb, thb = robot.pose()
    put(zsession, KEYS.behavior, m.Behavior(goal_id="b1", kind="backup", amount=0.2))
    end = rec.wait_for(ended("b1"), timeout_s=20)
    assert end is not None and end.state == "succeeded", end
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    xa, ya, tha = robot.pose()
    assert math.hypot(xa - xb, ya - yb) == pytest.approx(0.2, abs=0.03)
    assert xa < xb and abs(wrap(tha - thb)) < 0.05  # backwards, not turning

    # Backing up into the wall behind: it stops before touching it and fails, saying why.
    put(zsession, KEYS.behavior, m.Behavior(goal_id="b2", kind="backup", amount=2.0))
    end = rec.wait_for(ended("b2"), timeout_s=30)
    assert end is not None and end.state == "failed" and "behind" in end.reason, end
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    assert robot.pose()[0] - 0.105 > -0.6  # the footprint never reached the wall

    # Wait: zero Twist for its sim time, then succeeded; a bad amount fails at once.
    t_wait = robot.t
    put(zsession, KEYS.behavior, m.Behavior(goal_id="w", kind="wait", amount=1.0))
    end = rec.wait_for(ended("w"), timeout_s=10)
    assert end is not None and end.state == "succeeded" and end.stamp - t_wait >= 1.0 - 0.1
    put(zsession, KEYS.behavior, m.Behavior(goal_id="bad", kind="backup", amount=-1.0))
    end = rec.wait_for(ended("bad"), timeout_s=5)
    assert end is not None and end.state == "failed" and ">= 0" in end.reason
    # a refusal too comes after the recovering that names the behavior (the navigator's match)
    said = [(s.state, s.reason) for s in rec.messages if s.goal_id == "bad"]
    assert said[:2] == [("recovering", "backup -1"), ("failed", end.reason)], said

    # Stop drops everything: a path being followed stops at once, idle.
    put(zsession, KEYS.path, make_path([robot.pose()[:2], (2.0, 0.0)], "q"))
    assert wait_until(lambda: robot.speed()[0] > 0.1, 15)
    put(zsession, KEYS.behavior, m.Behavior(goal_id="q", kind="stop"))
    assert wait_until(lambda: robot.speed() == (0.0, 0.0), 5)
    idle = rec.wait_for(lambda s: s.goal_id == "q" and s.state == "idle", 5)
    assert idle is not None
    assert proc.alive()


@pytest.mark.timeout(60)
def test_blocked_path_stops_and_reports_blocked_until_the_way_clears(controller,
                                                                     robot_factory, zsession):
    controller()
    rec = states(zsession)
    robot = robot_factory(walls=(1.0,))
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (2.0, 0.0)], "wall"))
    first = rec.wait_for(lambda s: s.goal_id == "wall" and s.state == "blocked", 30)
    assert first is not None and "blocked" in first.reason
    # It stays blocked (stopped, reporting at 10 Hz) well past the old 5 s give-up and the
    # 10 s no-progress window: the navigator decides, not the controller.
    assert wait_until(lambda: robot.t > first.stamp + 12.0, 30)
    x, _, _ = robot.pose()
    assert x + 0.105 < 1.0 and x > 0.6  # drove up to the wall, never into it
    assert robot.speed() == (0.0, 0.0)
    blocked = [s for s in of(rec, "wall") if s.state == "blocked"]
    assert blocked[-1].stamp - blocked[0].stamp >= 11.0
    assert len(blocked) >= 0.8 * 10 * (blocked[-1].stamp - blocked[0].stamp)
    assert not [s for s in of(rec, "wall") if s.state in ("failed", "succeeded")]
    # The obstacle goes away: it drives on to the goal.
    robot.walls = ()
    end = rec.wait_for(ended("wall"), timeout_s=30)
    assert end is not None and end.state == "succeeded", end
    assert abs(robot.pose()[0] - 2.0) <= 0.10


@pytest.mark.timeout(60)
def test_stale_pose_gives_zero_twists_and_resumes(controller, robot_factory, zsession):
    controller()
    rec = states(zsession)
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
    assert any(v == 0.0 for _, v in speeds)
    # ... and every tick since was a zero Twist, at 20 Hz of sim time.
    zeros = [tw.stamp for _, tw in twists if tw.stamp >= first_zero.stamp]
    assert all(tw.v == 0.0 and tw.w == 0.0 for _, tw in twists if tw.stamp >= first_zero.stamp)
    assert zeros[-1] - zeros[0] > 1.5 and np.diff(zeros).max() <= 0.10 + 1e-6
    assert len(zeros) >= 0.9 * 20 * (zeros[-1] - zeros[0])
    waiting = rec.wait_for(lambda s: s.goal_id == "stale" and "pose" in s.reason, 5)
    assert waiting is not None and waiting.state == "following"
    robot.publish_pose = True
    end = rec.wait_for(ended("stale"), timeout_s=30)
    assert end is not None and end.state == "succeeded", end
    assert abs(robot.pose()[0] - 2.5) <= 0.10


@pytest.mark.timeout(60)
def test_pose_outage_fails_and_garbage_leaves_it_running(controller, robot_factory, zsession):
    proc = controller(pose_outage_timeout_s=1.5)
    rec = states(zsession)
    zsession.put(KEYS.scan, msgpack.packb({  # LaserScan refuses to be built this way
        "stamp": 0.0, "angle_min": 0.0, "angle_increment": 0.0, "range_min": 0.12,
        "range_max": 3.5, "ranges": {"dtype": "<f4", "shape": [4],
                                     "data": np.ones(4, dtype="<f4").tobytes()}}))
    zsession.put(KEYS.behavior, msgpack.packb({"goal_id": "x", "kind": "dance", "amount": 1.0}))
    garbage = [b"\xc1", b"not msgpack at all", m.encode(m.Clock(stamp=1.0)), b"{\"x\": 1}",
               m.encode(m.Twist(stamp=0.0, v=math.nan, w=0.0))]
    for key in (KEYS.path, KEYS.pose, KEYS.scan, KEYS.behavior, KEYS.clock):
        for payload in garbage:
            zsession.put(key, payload)
    assert proc.wait_for_output("LaserScan.angle_increment: 0.0 rad does not make a scan", 5)
    assert proc.wait_for_output("Behavior.kind", 5)
    assert proc.wait_for_output("not MessagePack", 5)
    assert proc.alive()
    robot = robot_factory()
    assert wait_until(lambda: robot.t > 0.5, 5)
    put(zsession, KEYS.path, make_path([(0.0, 0.0), (2.5, 0.0)], "outage"))
    assert wait_until(lambda: robot.speed()[0] > 0.1, 15)
    robot.publish_pose = False
    end = rec.wait_for(ended("outage"), timeout_s=20)
    assert end is not None and end.state == "failed" and "no pose" in end.reason, end
    assert robot.speed() == (0.0, 0.0)
    assert rec.wait_for(lambda s: s.goal_id == "outage" and s.state == "idle", 5) is not None
    robot.publish_pose = True
    x, y, _ = robot.pose()
    put(zsession, KEYS.path, make_path([(x, y), (x + 0.6, y + 0.2)], "after"))
    end = rec.wait_for(ended("after"), timeout_s=30)
    assert end is not None and end.state == "succeeded", (end, proc.text())
    assert "Traceback" not in proc.text()
    assert proc.alive()


@pytest.mark.timeout(90)
def test_bad_algorithm_or_table_stops_the_controller_naming_the_key(start_service, tmp_path):
    for text, needle in (
            ('[controller]\nalgorithm = "dwa"\n',
             "controller.algorithm: expected one of the registered controllers rpp"),
            ('[controller]\nalgorithm = "rpp"\n[controller.rpp]\nlookahead_m = 2.0\n',
             "controller.rpp.lookahead_m: must lie in [min_lookahead_m, max_lookahead_m]"),
            ('[controller]\nlookahead_m = 0.3\n',  # RPP's keys live in [controller.rpp]
             "controller.lookahead_m: a parameter of the controller algorithm 'rpp': set it "
             "under [controller.rpp]")):
        toml = tmp_path / "bad.toml"
        toml.write_text(text)
        proc = start_service("services.controller", args=["--config", str(toml)], ns=NS)
        assert wait_until(lambda: not proc.alive(), 30), proc.text()
        assert proc.proc.returncode == 2
        assert needle in proc.text()
