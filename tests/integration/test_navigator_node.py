"""The navigator node as a real process over a real Zenoh router, with the planner and the
controller played by the test: a queryable on `<ns>/planner/plan` (and `planner/clear`) that
answers PlanRequests with straight paths or PlanFailures, and a controller that reports
FollowState on `<ns>/controller/state` for the paths it receives, each with its liveliness
token. They are real Zenoh on the same router, only their logic is small."""

from __future__ import annotations

import json
import math
import os
import signal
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

NS = "navtest"
KEYS = Keys(NS)
MAP_HALF_M = 50.0
OBSTACLE = (9.0, 9.0)


class FakeWorld:
    """Clock (100 Hz of sim time at 5x real time), a planner server, a controller that follows."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.t = 0.0
        self.lock = threading.Lock()
        self.requests: list[m.PlanRequest] = []
        self.clears = 0
        self.paths: list[m.Path] = []
        self.behaviors: list[m.Behavior] = []
        self.auto_follow = True
        self._clock = session.declare_publisher(KEYS.clock)
        self._state = session.declare_publisher(KEYS.controller_state)
        self._plan = session.declare_queryable(KEYS.plan, self._on_plan)
        self._clear = session.declare_queryable(KEYS.planner_clear, self._on_clear)
        self._path_sub = session.declare_subscriber(KEYS.path, self._on_path)
        self._beh_sub = session.declare_subscriber(KEYS.behavior, self._on_behavior)
        self.planner_token = session.liveliness().declare_token(KEYS.alive("planner"))
        self.controller_token: zenoh.LivelinessToken | None = None
        self.controller_up()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def controller_up(self) -> None:
        self.controller_token = self.session.liveliness().declare_token(KEYS.alive("controller"))

    def controller_down(self) -> None:
        assert self.controller_token is not None
        self.controller_token.undeclare()
        self.controller_token = None

    def _run(self) -> None:
        while not self._stop.wait(0.002):
            with self.lock:
                self.t += 0.01
                t = self.t
            self._clock.put(m.encode(m.Clock(stamp=t)))

    def _on_plan(self, query: zenoh.Query) -> None:
        req = m.decode(m.PlanRequest, query.payload.to_bytes())
        with self.lock:
            self.requests.append(req)
        x, y, theta = req.goal
        fail = None
        if abs(x) > MAP_HALF_M or abs(y) > MAP_HALF_M:
            fail = f"goal ({x:g}, {y:g}) is outside the map"
        elif (x, y) == OBSTACLE:
            fail = f"goal ({x:g}, {y:g}) is inside an obstacle"
        elif req.planner not in ("astar", "dijkstra"):
            fail = f"unknown planner {req.planner!r}"
        if fail:
            query.reply_err(m.encode(m.PlanFailure(goal_id=req.goal_id, state="rejected",
                                                   reason=fail)))
            return
        poses = np.array([[0.0, 0.0], [x, y]])
        query.reply(KEYS.plan, m.encode(m.Path(
            stamp=self.t, goal_id=req.goal_id, poses=poses, planner=req.planner,
            heuristic=req.heuristic, expanded=1, plan_ms=0.1, length=math.hypot(x, y),
            cost=math.hypot(x, y), goal_theta=theta)))

    def _on_clear(self, query: zenoh.Query) -> None:
        with self.lock:
            self.clears += 1
        query.reply(KEYS.planner_clear, "obstacle layer cleared")

    def _on_path(self, sample: zenoh.Sample) -> None:
        p = m.decode(m.Path, sample.payload.to_bytes())
        with self.lock:
            self.paths.append(p)
        if len(p.poses) and self.auto_follow and self.controller_token is not None:
            self.report(p.goal_id, "following", float(p.length))

    def _on_behavior(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.behaviors.append(m.decode(m.Behavior, sample.payload.to_bytes()))

    def report(self, goal_id: str, state: str, distance_m: float = 0.0, reason: str = "") -> None:
        self._state.put(m.encode(m.FollowState(stamp=self.t, goal_id=goal_id, state=state,
                                               reason=reason, distance_remaining=distance_m)))

    def paths_for(self, goal_id: str, nonempty: bool = True) -> list[m.Path]:
        with self.lock:
            return [p for p in self.paths if p.goal_id == goal_id
                    and (len(p.poses) > 0) == nonempty]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for d in (self._plan, self._clear, self._path_sub, self._beh_sub, self.planner_token,
                  self.controller_token):
            if d is not None:
                d.undeclare()


@pytest.fixture
def world(zsession):
    w = FakeWorld(zsession)
    try:
        yield w
    finally:
        w.close()


@pytest.fixture
def config(tmp_path) -> Path:
    p = tmp_path / "profile.toml"
    p.write_text(f"""
[navigator]
state_file = "{tmp_path / 'navigator-state.json'}"
replan_period_s = 0.0
follow_start_timeout_s = 2.0
""")
    return p


@pytest.fixture
def navigator(start_service, zsession, config, world):
    def start():
        proc = start_service("services.navigator", args=["--config", str(config)], ns=NS)
        assert wait_alive(zsession, NS, ["navigator"]), proc.text()
        time.sleep(0.3)  # its subscriptions reach the router
        return proc
    return start


@pytest.fixture
def statuses(zsession):
    r = Recorder(zsession, KEYS.nav_status, m.NavStatus)
    try:
        yield r
    finally:
        r.close()


def put_goal(session: zenoh.Session, **fields) -> None:
    session.put(KEYS.goal, m.encode(m.Goal(**fields)))


def states_of(rec: Recorder, goal_id: str) -> list[str]:
    out = []
    for s in rec.messages:
        if s.goal_id == goal_id and (not out or out[-1] != s.state):
            out.append(s.state)
    return out


def terminal(rec: Recorder, goal_id: str, timeout_s: float = 10.0) -> m.NavStatus | None:
    return rec.wait_for(lambda s: s.goal_id == goal_id and s.state in m.TERMINAL_STATES,
                        timeout_s)


def terminals(rec: Recorder, goal_id: str) -> list[m.NavStatus]:
    return [s for s in rec.messages if s.goal_id == goal_id and s.state in m.TERMINAL_STATES]


@pytest.mark.timeout(60)
def test_accepted_planned_following_succeeded_then_the_robot_is_stopped(zsession, world,
                                                                       navigator, statuses):
    proc = navigator()
    put_goal(zsession, x=2.0, y=1.0, theta=0.5, id="g1")
    assert wait_until(lambda: world.paths_for("g1"), 10), proc.text()
    assert statuses.wait_for(lambda s: s.goal_id == "g1" and s.state == m.NavState.FOLLOWING, 10)
    (req,) = world.requests
    assert req.goal == (2.0, 1.0, 0.5) and req.goal_id == "g1" and req.start is None
    world.report("g1", "succeeded", 0.01)
    end = terminal(statuses, "g1")
    assert end is not None and end.state == m.NavState.SUCCEEDED, proc.text()
    assert states_of(statuses, "g1") == ["accepted", "planned", "following", "succeeded"]
    assert wait_until(lambda: world.paths_for("g1", nonempty=False), 5)  # stop
    time.sleep(0.5)
    assert len(terminals(statuses, "g1")) == 1


@pytest.mark.timeout(60)
def test_a_goal_with_via_drives_each_leg_in_order(zsession, world, navigator, statuses):
    navigator()
    put_goal(zsession, x=3.0, y=0.0, via=[(1.0, 0.0), (2.0, 1.0, 1.57)], id="via1")
    for i, target in enumerate([(1.0, 0.0, None), (2.0, 1.0, 1.57), (3.0, 0.0, None)]):
        assert wait_until(lambda: len(world.paths_for("via1")) == i + 1, 10), i
        assert world.requests[-1].goal == target
        assert statuses.wait_for(lambda s: s.goal_id == "via1" and s.state == m.NavState.FOLLOWING
                                 and s.waypoint == i, 10)
        world.report("via1", "succeeded")
    end = terminal(statuses, "via1")
    assert end is not None and end.state == m.NavState.SUCCEEDED and end.waypoint == 2


@pytest.mark.timeout(60)
def test_a_newer_goal_preempts_and_the_older_ends_canceled_preempted(zsession, world, navigator,
                                                                    statuses):
    navigator()
    put_goal(zsession, x=2.0, y=0.0, id="old")
    assert statuses.wait_for(lambda s: s.goal_id == "old" and s.state == m.NavState.FOLLOWING, 10)
    put_goal(zsession, x=-2.0, y=0.0, id="new")
    end = terminal(statuses, "old")
    assert end is not None and (end.state, end.reason) == (m.NavState.CANCELED, "preempted")
    assert statuses.wait_for(lambda s: s.goal_id == "new" and s.state == m.NavState.FOLLOWING, 10)
    assert world.paths_for("old", nonempty=False)  # the old path was dropped first
    # cancel by id, then cancel of the active goal (none left): one terminal each
    zsession.put(KEYS.goal_cancel, m.encode(m.Cancel(id="new")))
    end = terminal(statuses, "new")
    assert end is not None and (end.state, end.reason) == (m.NavState.CANCELED, "canceled on request")
    put_goal(zsession, x=1.0, y=1.0, id="third")
    assert statuses.wait_for(lambda s: s.goal_id == "third" and s.state == m.NavState.FOLLOWING, 10)
    zsession.put(KEYS.goal_cancel, json.dumps({}))
    end = terminal(statuses, "third")
    assert end is not None and end.state == m.NavState.CANCELED
    time.sleep(0.5)
    for gid in ("old", "new", "third"):
        assert len(terminals(statuses, gid)) == 1, gid


BAD_GOALS = [
    # (payload, goal id expected on the rejection, words in the reason)
    (b"\x93\xa4junk", "", "undecodable"),
    (json.dumps({"id": "str-x", "x": "one", "y": 0}).encode(), "str-x", "Goal.x"),
    (b'{"id": "nan-x", "x": NaN, "y": 0}', "nan-x", "not valid"),
    (msgpack.packb({"id": "huge", "x": 1.0e9, "y": 0.0}), "huge", "beyond"),
    (m.encode(m.Goal(x=60.0, y=0.0, id="outside")), "outside", "outside the map"),
    (m.encode(m.Goal(x=OBSTACLE[0], y=OBSTACLE[1], id="wall")), "wall", "inside an obstacle"),
    (m.encode(m.Goal(x=1.0, y=0.0, id="planner", planner="nope")), "planner", "unknown planner"),
    (msgpack.packb({"id": "heur", "x": 1.0, "y": 0.0, "heuristic": "bogus"}), "heur",
     "heuristic"),
]


@pytest.mark.timeout(90)
def test_every_bad_goal_is_rejected_with_its_reason_and_the_navigator_keeps_serving(
        zsession, world, navigator, statuses):
    proc = navigator()
    for payload, gid, words in BAD_GOALS:
        statuses.clear()
        zsession.put(KEYS.goal, payload)
        end = terminal(statuses, gid)
        assert end is not None, (gid, proc.text()[-2000:])
        assert end.state == m.NavState.REJECTED and words in end.reason, (gid, end)
    assert world.paths_for("wall") == [] and world.paths_for("outside") == []
    put_goal(zsession, x=1.0, y=0.0, id="fine")
    assert statuses.wait_for(lambda s: s.goal_id == "fine" and s.state == m.NavState.FOLLOWING, 10)
    assert proc.alive()


@pytest.mark.timeout(90)
def test_a_navigator_killed_mid_goal_ends_it_failed_navigator_restarted_when_back(
        zsession, world, navigator, statuses):
    proc = navigator()
    put_goal(zsession, x=2.0, y=0.0, id="held")
    assert statuses.wait_for(lambda s: s.goal_id == "held" and s.state == m.NavState.FOLLOWING, 10)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.proc.wait(timeout=5)
    with world.lock:
        world.paths.clear()
    navigator()
    end = terminal(statuses, "held", 15)
    assert end is not None and (end.state, end.reason) == (m.NavState.FAILED, "navigator restarted")
    assert wait_until(lambda: world.paths_for("held", nonempty=False), 5)  # the robot stops
    time.sleep(0.5)
    assert len(terminals(statuses, "held")) == 1


@pytest.mark.timeout(60)
def test_a_controller_token_lost_and_back_gets_the_path_again(zsession, world, navigator,
                                                             statuses):
    navigator()
    put_goal(zsession, x=2.0, y=0.0, id="ctl")
    assert statuses.wait_for(lambda s: s.goal_id == "ctl" and s.state == m.NavState.FOLLOWING, 10)
    sent = len(world.paths_for("ctl"))
    world.controller_down()
    time.sleep(1.0)
    assert len(world.paths_for("ctl")) == sent
    world.controller_up()
    assert wait_until(lambda: len(world.paths_for("ctl")) > sent, 5)
    assert terminals(statuses, "ctl") == []  # the goal carries on
    world.report("ctl", "succeeded")
    end = terminal(statuses, "ctl")
    assert end is not None and end.state == m.NavState.SUCCEEDED


@pytest.mark.timeout(60)
def test_blocked_runs_the_recoveries_then_fails_naming_them(zsession, world, navigator,
                                                            statuses, config):
    config.write_text(config.read_text() + "blocked_timeout_s = 0.5\nwait_s = 0.5\n")
    proc = navigator()
    world.auto_follow = False
    put_goal(zsession, x=2.0, y=0.0, id="stuck")
    seen_behaviors = 0
    deadline = time.monotonic() + 40
    while terminal(statuses, "stuck", 0.0) is None and time.monotonic() < deadline:
        with world.lock:
            behaviors = list(world.behaviors)
        if len(behaviors) > seen_behaviors:  # a recovery motion: done at once
            seen_behaviors = len(behaviors)
            if behaviors[-1].kind != "stop":
                world.report("stuck", "recovering")
                time.sleep(0.05)
                world.report("stuck", "succeeded")
        else:
            world.report("stuck", "blocked", 1.0, "obstacle ahead")
        time.sleep(0.05)
    end = terminal(statuses, "stuck", 0.0)
    assert end is not None and end.state == m.NavState.FAILED, proc.text()[-3000:]
    assert "blocked" in end.reason and "tried: clear, spin" in end.reason, end.reason
    assert [b.kind for b in world.behaviors if b.kind != "stop"] == ["spin", "backup", "wait"]
    assert world.clears >= 1
    assert "recovering" in states_of(statuses, "stuck")


@pytest.mark.timeout(60)
def test_the_tree_queryable_names_the_active_goal_and_the_running_node(zsession, world,
                                                                      navigator):
    navigator()
    put_goal(zsession, x=2.0, y=0.0, id="seen")
    assert wait_until(lambda: world.paths_for("seen"), 10)
    time.sleep(0.3)
    (reply,) = list(zsession.get(KEYS.navigator_tree, timeout=2.0))
    info = json.loads(reply.ok.payload.to_bytes())
    assert info["goal"]["id"] == "seen" and info["goal"]["state"] == "following"
    assert info["running"] == "follow 1"
    assert info["tree"]["name"] == "navigate"


@pytest.mark.timeout(60)
def test_a_costmap_blocking_the_path_ahead_replans_at_once(zsession, world, navigator, statuses):
    navigator()
    pose = zsession.declare_publisher(KEYS.pose)
    costmap = zsession.declare_publisher(KEYS.costmap)
    try:
        pose.put(m.encode(m.PoseWithCovariance(stamp=world.t, x=0.0, y=0.0, theta=0.0,
                                               cov=np.eye(3) * 0.01)))
        put_goal(zsession, x=2.0, y=0.0, id="cm")
        assert statuses.wait_for(lambda s: s.goal_id == "cm" and s.state == m.NavState.FOLLOWING, 10)
        asked = len(world.requests)
        data = np.zeros((40, 60), dtype=np.int8)  # 0.1 m cells, origin (-1, -2)
        grid = m.OccupancyGrid(stamp=world.t, resolution=0.1, origin_x=-1.0, origin_y=-2.0,
                               width=60, height=40, data=data)
        costmap.put(m.encode(grid))  # all free: no replan
        time.sleep(0.5)
        assert len(world.requests) == asked
        data = data.copy()
        data[20, 20] = 100  # (1.05, 0.05): on the path ahead
        costmap.put(m.encode(m.OccupancyGrid(stamp=world.t, resolution=0.1, origin_x=-1.0,
                                             origin_y=-2.0, width=60, height=40, data=data)))
        assert wait_until(lambda: len(world.requests) > asked, 5)
        assert world.requests[-1].goal_id == "cm" and world.requests[-1].start is None
    finally:
        pose.undeclare()
        costmap.undeclare()


@pytest.mark.timeout(60)
def test_a_goal_times_out_on_sim_time(zsession, world, navigator, statuses, config):
    config.write_text(config.read_text() + "goal_timeout_s = 3.0\n")
    navigator()
    put_goal(zsession, x=2.0, y=0.0, id="slow")
    end = terminal(statuses, "slow", 20)
    assert end is not None and end.state == m.NavState.FAILED and "timed out after 3 s" in end.reason
    # 3 s of the navigator's sim time from its acceptance: its own stamps, not the test's clock
    # (under load 13 the navigator's clock trailed the one the test publishes by 0.2 s)
    accepted = next(s for s in statuses.messages if s.goal_id == "slow")
    assert accepted.state == m.NavState.ACCEPTED, accepted
    assert end.stamp - accepted.stamp >= 3.0 - 1e-6, (accepted, end)
    assert wait_until(lambda: world.paths_for("slow", nonempty=False), 5)


def test_planner_defaults_come_from_the_planner_tables_algorithm(tmp_path: Path):
    """The navigator reads `[planner] algorithm` and `heuristic` as data (issue 12); its own
    `[navigator]` keys win; without either, the contract's defaults."""
    from services.navigator.config import NavigatorConfig
    from services.navigator.node import planner_defaults

    profile = tmp_path / "p.toml"
    profile.write_text('[planner]\nalgorithm = "jps"\nheuristic = "euclidean"\n')
    assert planner_defaults(NavigatorConfig(), str(profile)) == ("jps", "euclidean")
    assert planner_defaults(NavigatorConfig(planner="dijkstra"), str(profile)) == (
        "dijkstra", "euclidean")
    assert planner_defaults(NavigatorConfig(), None) == (m.DEFAULT_PLANNER, m.DEFAULT_HEURISTIC)
    profile.write_text('[planner]\nplanner = "jps"\n')  # the old key: the planner refuses it
    assert planner_defaults(NavigatorConfig(), str(profile))[0] == m.DEFAULT_PLANNER
