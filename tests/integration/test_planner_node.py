"""The planner node as a real process over a real Zenoh router.

The test process plays the sim and localization: it answers `get` on `<ns>/map` with the
turtlebot3_world map (../shared/data; skipped when absent), publishes `<ns>/clock` and a
`<ns>/pose`, then sends goals and checks what comes back on `<ns>/path` and `<ns>/nav/status`.
"""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest
import zenoh

from common import grid as gridlib
from common import messages as m
from common.keys import Keys
from tests.support import SHARED_DATA, Recorder, wait_alive, wait_until

pytestmark = pytest.mark.integration

NS = "plantest"
KEYS = Keys(NS)
MAP_YAML = SHARED_DATA / "maps" / "turtlebot3_world" / "map.yaml"
INFLATION_M = 0.105 + 0.05
START = (-2.0, -0.5)            # where the TurtleBot3 examples spawn the robot
ACROSS = (1.6, 0.55)            # the far side of the arena, between the pillars
PILLARS = [(x, y) for x in (-1.1, 0.0, 1.1) for y in (-1.1, 0.0, 1.1)]


def load_world() -> m.OccupancyGrid:
    if not MAP_YAML.exists():
        pytest.skip(f"turtlebot3_world map absent: {MAP_YAML} (../shared/data not checked out)")
    from common.map_io import load_map_yaml
    return load_map_yaml(MAP_YAML)


class FakeWorld:
    """Sim + localization stand-in: the map (queryable and put), clock and pose."""

    def __init__(self, session: zenoh.Session, grid: m.OccupancyGrid | None,
                 pose: tuple[float, float] | None = START) -> None:
        self.session = session
        self.grid = grid
        self.pose = pose
        self.t = 0.0
        self._clock = session.declare_publisher(KEYS.clock)
        self._pose = session.declare_publisher(KEYS.pose)
        self._map = session.declare_publisher(KEYS.map)
        # Blocking, not dropping, under congestion: the flood test counts every goal.
        self._goal = session.declare_publisher(
            KEYS.goal, congestion_control=zenoh.CongestionControl.BLOCK)
        self._queryable = session.declare_queryable(KEYS.map, self._on_query)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_query(self, query: zenoh.Query) -> None:
        if self.grid is not None:
            query.reply(KEYS.map, m.encode(self.grid))

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.t += 0.02
            self._clock.put(m.encode(m.Clock(stamp=self.t)))
            if self.pose is not None:
                x, y = self.pose
                self._pose.put(m.encode(m.PoseWithCovariance(
                    stamp=self.t, x=x, y=y, theta=0.0, cov=np.eye(3) * 1e-4)))

    def put_map(self, grid: m.OccupancyGrid) -> None:
        self.grid = grid
        self._map.put(m.encode(grid))

    def goal(self, x: float, y: float, **kw) -> None:
        self._goal.put(m.encode(m.Goal(x=x, y=y, **kw)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)
        self._queryable.undeclare()


@pytest.fixture
def world(zsession):
    worlds: list[FakeWorld] = []

    def make(grid, pose=START) -> FakeWorld:
        w = FakeWorld(zsession, grid, pose)
        worlds.append(w)
        return w

    yield make
    for w in worlds:
        w.close()


def start_planner(start_service, zsession, config_path=None):
    args = ["--config", str(config_path)] if config_path else []
    proc = start_service("services.planner", args=args, ns=NS)
    assert wait_alive(zsession, NS, ["planner"], timeout_s=30), proc.text()
    return proc


def statuses_for(rec: Recorder, goal_id: str) -> list[m.NavStatus]:
    return [s for s in rec.messages if s.goal_id == goal_id]


def wait_state(rec: Recorder, goal_id: str, states: set[str], timeout_s: float = 10.0):
    return rec.wait_for(lambda s: s.goal_id == goal_id and s.state in states, timeout_s)


def obstacle_centres(grid: m.OccupancyGrid) -> np.ndarray:
    data = np.asarray(grid.data)
    rows, cols = np.nonzero((data >= 50) | (data < 0))
    return np.stack(gridlib.cell_center(grid, rows, cols), axis=1)


def sample(poses: np.ndarray, step_m: float = 0.01) -> np.ndarray:
    out = [poses[:1]]
    for a, b in zip(poses[:-1], poses[1:]):
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / step_m)) + 1)
        out.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    return np.vstack(out)


def clearance_m(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    near = obstacles[(np.abs(obstacles[:, 0] - points[:, 0].mean()) < 6.0)]
    d = np.full(len(points), np.inf)
    for chunk in np.array_split(np.arange(len(points)), max(1, len(points) // 256)):
        diff = points[chunk, None, :] - near[None, :, :]
        d[chunk] = np.sqrt((diff ** 2).sum(axis=-1)).min(axis=1)
    return d


@pytest.mark.timeout(90)
def test_path_keeps_clear_of_the_pillars_and_bad_goals_are_rejected(router, zsession,
                                                                    start_service, world):
    grid = load_world()
    w = world(grid)
    paths = Recorder(zsession, KEYS.path, m.Path)
    status = Recorder(zsession, KEYS.nav_status, m.NavStatus)
    start_planner(start_service, zsession)

    w.goal(*ACROSS, theta=1.0, id="across", heuristic="euclidean")
    planned = wait_state(status, "across", {"planned", "rejected", "no_path"})
    assert planned is not None and planned.state == "planned", status.messages
    assert [s.state for s in statuses_for(status, "across")][:2] == ["accepted", "planned"]
    path = paths.wait_for(lambda p: p.goal_id == "across", 5)
    assert path is not None
    assert path.planner == "astar" and path.heuristic == "euclidean" and path.goal_theta == 1.0
    assert tuple(path.poses[-1]) == ACROSS
    assert math.dist(path.poses[0], START) <= grid.resolution
    assert path.expanded > 0 and path.plan_ms > 0 and path.cost >= math.dist(START, ACROSS)
    pts = sample(path.poses)
    assert path.length == pytest.approx(np.hypot(*np.diff(path.poses, axis=0).T).sum())
    assert planned.distance_remaining == pytest.approx(path.length)
    # Every point keeps the inflation clearance from every obstacle cell (walls, pillars),
    # up to the half diagonal of a cell (the C-space is made of whole cells).
    clear = clearance_m(pts, obstacle_centres(grid))
    assert clear.min() >= INFLATION_M - grid.resolution / math.sqrt(2), clear.min()
    # ...and it does pass between pillars, so the check means something.
    nearest_pillar = min(clearance_m(pts, np.array([p])).min() for p in PILLARS)
    assert nearest_pillar < 0.5

    # A goal inside a pillar (its interior is unknown in the SLAM map, its rim occupied).
    w.goal(0.0, 0.0, id="pillar")
    rejected = wait_state(status, "pillar", {"rejected", "planned", "no_path"})
    assert rejected is not None and rejected.state == "rejected"
    assert "the goal (0.00, 0.00) is" in rejected.reason
    assert "nearest free cell is" in rejected.reason and "tolerance" in rejected.reason

    # Outside the map, as JSON from any Zenoh client; no id: the planner assigns one.
    zsession.put(KEYS.goal, json.dumps({"x": 50.0, "y": 0.0}).encode())
    out = status.wait_for(lambda s: s.state == "rejected" and "outside the map" in s.reason, 5)
    assert out is not None and out.goal_id.startswith("g")

    # Garbage on the goal key: dropped with a log line; the node keeps working.
    zsession.put(KEYS.goal, b"\x00not a goal")
    w.goal(0.55, 0.55, id="after-garbage", planner="dijkstra")
    ok = wait_state(status, "after-garbage", {"planned", "rejected", "no_path"})
    assert ok is not None and ok.state == "planned"
    p = paths.wait_for(lambda p: p.goal_id == "after-garbage", 5)
    assert p.planner == "dijkstra" and p.heuristic == "none"
    assert len(paths.messages) == 2  # nothing was planned for the rejected goals


@pytest.mark.timeout(90)
def test_replans_when_the_robot_strays_or_the_map_changes(router, zsession, start_service,
                                                          world):
    grid = load_world()
    w = world(grid)
    paths = Recorder(zsession, KEYS.path, m.Path)
    status = Recorder(zsession, KEYS.nav_status, m.NavStatus)
    start_planner(start_service, zsession)

    w.goal(*ACROSS, id="g-replan")
    first = paths.wait_for(lambda p: p.goal_id == "g-replan", 10)
    assert first is not None

    # The robot is pushed 0.8 m off its path: a new path from where it is now.
    w.pose = (-2.0, 0.3)
    second = paths.wait_for(lambda p: p.goal_id == "g-replan" and p is not first, 10)
    assert second is not None
    assert math.dist(second.poses[0], w.pose) <= grid.resolution
    replanned = status.wait_for(lambda s: s.state == "planned" and "replanned" in s.reason, 5)
    assert replanned is not None and "from its path" in replanned.reason

    # A new obstacle across the current path: the map changes, a path around it follows.
    data = np.array(grid.data)
    mid = sample(second.poses)[len(sample(second.poses)) // 2]
    r, c = gridlib.world_to_cell(grid, *mid)
    data[r - 6:r + 7, c - 6:c + 7] = 100
    changed = gridlib.make_grid(data, grid.resolution, grid.origin_x, grid.origin_y)
    n_before = len(paths.messages)
    w.put_map(changed)
    third = paths.wait_for(lambda p: p.goal_id == "g-replan" and len(paths.messages) > n_before,
                           10)
    assert third is not None
    clear = clearance_m(sample(third.poses), obstacle_centres(changed))
    assert clear.min() >= INFLATION_M - grid.resolution / math.sqrt(2)
    assert status.wait_for(lambda s: "the map changed" in s.reason, 5) is not None

    # The controller reports the goal done: no more replans for it, even if the robot strays.
    zsession.put(KEYS.nav_status, m.encode(m.NavStatus(stamp=w.t, goal_id="g-replan",
                                                       state="succeeded")))
    time.sleep(0.3)
    n_before = len(paths.messages)
    w.pose = (-2.0, -0.9)
    time.sleep(1.0)
    assert len(paths.messages) == n_before

    # A cancel with no active goal is only logged; a new goal still plans.
    zsession.put(KEYS.goal_cancel, m.encode(m.Cancel(id="nope")))
    w.goal(0.55, 0.55, id="g-next")
    assert wait_state(status, "g-next", {"planned"}) is not None


@pytest.mark.timeout(90)
def test_flood_of_goals_plans_only_the_newest(router, zsession, start_service, world):
    grid = load_world()
    w = world(grid)
    paths = Recorder(zsession, KEYS.path, m.Path)
    status = Recorder(zsession, KEYS.nav_status, m.NavStatus)
    start_planner(start_service, zsession)
    targets = [ACROSS, (0.55, 0.55), (1.6, -0.55), (-0.55, 1.6), (0.55, -1.6)]

    t0 = time.monotonic()
    for i in range(1000):
        w.goal(*targets[i % len(targets)], id=f"f{i}")
    sent_s = time.monotonic() - t0
    assert sent_s < 1.0
    last = wait_state(status, "f999", {"planned", "rejected", "no_path"}, timeout_s=20)
    assert last is not None and last.state == "planned", last
    assert wait_until(lambda: len([s for s in status.messages if s.state == "accepted"]) == 1000,
                      10)
    time.sleep(0.5)
    planned = {p.goal_id for p in paths.messages}
    assert "f999" in planned
    assert paths.messages[-1].goal_id == "f999"
    # It planned only a handful of them (whatever was newest each time it looked), not 1000.
    assert len(planned) <= 100, len(planned)
    # Every goal it skipped was told so: preempted, never left hanging.
    ended = {s.goal_id for s in status.messages if s.state == "canceled"}
    assert ended | planned == {f"f{i}" for i in range(1000)}
    assert all("preempted" in s.reason for s in status.messages if s.state == "canceled")


def serpentine(n: int) -> np.ndarray:
    """An n x n maze of one corridor folded back and forth: a search must visit most of it."""
    data = np.zeros((n, n), np.int8)
    data[::4, :] = 100
    data[:, 0] = data[:, -1] = 100
    data[4:-1:8, -2] = 0      # the gaps alternate between the right and the left end
    data[8:-1:8, 1] = 0
    return data


@pytest.mark.timeout(90)
def test_without_map_or_pose_goals_are_rejected_saying_what_to_do(router, zsession,
                                                                 start_service, world, tmp_path):
    profile = tmp_path / "profile.toml"
    profile.write_text("[planner]\nmap_wait_log_s = 0.5\ninflation_radius_m = 0.0\n"
                       "time_limit_s = 20.0\n")
    w = world(None, pose=None)
    status = Recorder(zsession, KEYS.nav_status, m.NavStatus)
    paths = Recorder(zsession, KEYS.path, m.Path)
    proc = start_planner(start_service, zsession, profile)
    assert proc.wait_for_output("waiting for a map on plantest/map", 10), proc.text()

    w.goal(0.5, 0.5, id="no-map")
    r = wait_state(status, "no-map", {"rejected"})
    assert r is not None and "no map yet" in r.reason and "start the sim" in r.reason

    n = 1201
    grid = gridlib.make_grid(serpentine(n), 0.05, 0.0, 0.0)
    w.put_map(grid)
    assert proc.wait_for_output("configuration space ready", 20), proc.text()
    far = gridlib.cell_center(grid, n - 3, n // 2)
    w.goal(*far, id="no-pose")
    r = wait_state(status, "no-pose", {"rejected"})
    assert r is not None and "no robot pose yet" in r.reason and "localization" in r.reason

    # A long Dijkstra (about a million cells) canceled before it finishes: the planner
    # answers the cancel itself and never publishes a path for that goal.
    w.pose = gridlib.cell_center(grid, 2, 2)
    time.sleep(0.3)
    w.goal(*far, id="to-cancel", planner="dijkstra")
    # Each subscription has its own callback thread, so a cancel sent in the same instant
    # could overtake the goal; a moment later the search (~0.1-1 s) is under way.
    time.sleep(0.05)
    zsession.put(KEYS.goal_cancel, json.dumps({"id": "to-cancel"}).encode())
    end = wait_state(status, "to-cancel", {"canceled", "planned", "no_path"})
    assert end is not None and end.state == "canceled" and "before a path" in end.reason
    w.goal(*far, id="completes", planner="astar")
    done = wait_state(status, "completes", {"planned", "no_path"}, timeout_s=20)
    assert done is not None and done.state == "planned", done
    assert [p.goal_id for p in paths.messages] == ["completes"]
    assert paths.messages[0].length > 0.9 * 0.05 * n * (n // 4)  # it went all the way round
    assert proc.alive()


@pytest.mark.timeout(60)
def test_bad_configuration_stops_the_planner_naming_the_key(router, start_service, tmp_path):
    profile = tmp_path / "bad.toml"
    profile.write_text("[planner]\ninflation_radius_m = -1.0\n")
    proc = start_service("services.planner", args=["--config", str(profile)], ns=NS)
    assert wait_until(lambda: not proc.alive(), 30), proc.text()
    assert proc.proc.returncode == 2
    assert "planner.inflation_radius_m: must be >= 0" in proc.text()
