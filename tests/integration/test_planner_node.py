"""The planner server as a real process over a real Zenoh router.

The test process plays the sim and localization: it answers `get` on `<ns>/map` with the
turtlebot3_world map (../shared/data; skipped when absent) or a synthetic grid, publishes
`<ns>/clock` and a `<ns>/pose`, then plays the navigator: it `get`s `<ns>/planner/plan` with
PlanRequests (well formed, or raw MessagePack that is not) and decodes the Path or PlanFailure.
"""

from __future__ import annotations

import math
import threading
import time

import msgpack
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
    assert wait_alive(zsession, NS, ["planner"]), proc.text()
    return proc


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


def clearance_m(points: np.ndarray, obstacles: np.ndarray, reach_m: float = 1.0) -> np.ndarray:
    """Each point's distance to the nearest obstacle centre: exact below `reach_m`, at least
    `reach_m` (or inf) beyond. Only obstacles within `reach_m` of the points' bounding box
    count (every one within `reach_m` of a point is): the whole map's 84,000 cells against a
    path's 400 samples took over 90 s at load 10."""
    lo, hi = points.min(axis=0) - reach_m, points.max(axis=0) + reach_m
    near = obstacles[np.all((obstacles >= lo) & (obstacles <= hi), axis=1)]
    d = np.full(len(points), np.inf)
    if len(near) == 0:
        return d
    for chunk in np.array_split(np.arange(len(points)), max(1, len(points) // 256)):
        diff = points[chunk, None, :] - near[None, :, :]
        d[chunk] = np.sqrt((diff ** 2).sum(axis=-1)).min(axis=1)
    return d


def serpentine(n: int) -> np.ndarray:
    """An n x n maze of one corridor folded back and forth: a search must visit most of it."""
    data = np.zeros((n, n), np.int8)
    data[::4, :] = 100
    data[:, 0] = data[:, -1] = 100
    data[4:-1:8, -2] = 0      # the gaps alternate between the right and the left end
    data[8:-1:8, 1] = 0
    return data


def ask(session: zenoh.Session, request: m.PlanRequest | bytes | None,
        timeout_s: float = 10.0) -> m.Path | m.PlanFailure:
    """One `get` on <ns>/planner/plan, as the navigator does: the Path or the PlanFailure."""
    payload = m.encode(request) if isinstance(request, m.PlanRequest) else request
    replies = list(session.get(KEYS.plan, payload=payload, timeout=timeout_s))
    assert len(replies) == 1, f"expected exactly one reply, got {len(replies)}"
    reply = replies[0]
    if reply.ok is not None:
        return m.decode(m.Path, reply.ok.payload.to_bytes())
    return m.decode(m.PlanFailure, reply.err.payload.to_bytes())


def request(goal_id: str, x: float, y: float, theta: float | None = None, *,
            planner: str = "astar", heuristic: str = "diagonal",
            start: tuple[float, float, float] | None = None) -> m.PlanRequest:
    return m.PlanRequest(goal_id=goal_id, goal=(x, y, theta), planner=planner,
                         heuristic=heuristic, start=start)


def raw(**fields) -> bytes:
    """A PlanRequest as raw MessagePack, so it can carry what the codec would refuse to send."""
    base = {"goal_id": "raw", "goal": [0.55, 0.55, None], "planner": "astar",
            "heuristic": "diagonal"}
    base.update(fields)
    return msgpack.packb(base)


def failure(answer, goal_id: str, state: str, *needles: str) -> m.PlanFailure:
    assert isinstance(answer, m.PlanFailure), answer
    assert answer.goal_id == goal_id and answer.state == state, answer
    for needle in needles:
        assert needle in answer.reason, answer.reason
    return answer


@pytest.mark.timeout(90)
def test_plans_and_rejects_and_answers_after_every_bad_request(router, zsession, start_service,
                                                               world):
    grid = load_world()
    world(grid)
    costmaps = Recorder(zsession, KEYS.costmap, m.OccupancyGrid)
    proc = start_planner(start_service, zsession)

    # A plan from the latest pose: goal_id and goal_theta echoed, collision-free.
    path = None
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:  # until the planner has the map and a pose
        path = ask(zsession, request("across", *ACROSS, 1.0, heuristic="euclidean"))
        if isinstance(path, m.Path):
            break
        assert path.state == "rejected" and "yet" in path.reason, path
        time.sleep(0.2)
    assert isinstance(path, m.Path), path
    assert path.goal_id == "across" and path.goal_theta == 1.0
    assert path.planner == "astar" and path.heuristic == "euclidean"
    assert tuple(path.poses[-1]) == ACROSS
    assert math.dist(path.poses[0], START) <= grid.resolution
    assert path.expanded > 0 and path.plan_ms > 0 and path.cost >= math.dist(START, ACROSS)
    assert path.length == pytest.approx(np.hypot(*np.diff(path.poses, axis=0).T).sum())
    pts = sample(path.poses)
    clear = clearance_m(pts, obstacle_centres(grid))
    assert clear.min() >= INFLATION_M - grid.resolution / math.sqrt(2), clear.min()
    nearest_pillar = min(clearance_m(pts, np.array([p])).min() for p in PILLARS)
    assert nearest_pillar < 0.5  # it does pass between pillars, so the check means something

    # The costmap came out once the map was in: lethal, inscribed and free cells, same frame.
    cm = costmaps.wait_for(timeout_s=5)
    assert cm is not None and cm.data.shape == np.asarray(grid.data).shape
    assert cm.origin_x == grid.origin_x and cm.resolution == grid.resolution
    values = set(np.unique(cm.data).tolist())
    assert {100, 99} <= values and any(0 <= v < 99 for v in values), values
    assert (cm.data[np.asarray(grid.data) >= 50] == 100).all()
    got = [r.ok for r in zsession.get(KEYS.costmap, timeout=5) if r.ok is not None]
    assert len(got) == 1  # a late joiner `get`s it
    late = m.decode(m.OccupancyGrid, got[0].payload.to_bytes())
    assert np.array_equal(late.data, cm.data)

    def still_plans(tag: str) -> None:
        ok = ask(zsession, request(f"after-{tag}", 0.55, 0.55, planner="dijkstra"))
        assert isinstance(ok, m.Path) and ok.goal_id == f"after-{tag}", (tag, ok)
        assert ok.planner == "dijkstra" and ok.heuristic == "none"

    cases = [
        ("outside", request("outside", 50.0, 0.0), "outside", "rejected",
         ("the goal (50.00, 0.00) is outside the map",)),
        ("pillar", request("pillar", 0.0, 0.0), "pillar", "rejected",
         ("the goal (0.00, 0.00) is", "nearest free cell is", "tolerance")),
        ("start-outside", request("start-outside", 0.55, 0.55, start=(-40.0, 0.0, 0.0)),
         "start-outside", "rejected", ("the robot (-40.00, 0.00) is outside the map",)),
        ("planner", request("planner", 0.55, 0.55, planner="bogo"), "planner", "rejected",
         ("unknown planner 'bogo'", "registered: astar, dijkstra")),
        ("heuristic", raw(goal_id="heuristic", heuristic="zigzag"), "heuristic", "rejected",
         ("PlanRequest.heuristic", "zigzag")),
        ("nan", raw(goal_id="nan", goal=[float("nan"), 0.0, None]), "nan", "rejected",
         ("undecodable", "PlanRequest.goal")),
        ("huge", raw(goal_id="huge", goal=[1e300, 0.5, None]), "huge", "rejected",
         ("more than 1e+06 m",)),
        ("huge-start", raw(goal_id="huge-start", start=[0.0, -1e12, 0.0]), "huge-start",
         "rejected", ("the start", "more than 1e+06 m")),
        ("garbage", b"\x00not a plan request", "", "rejected", ("undecodable",)),
        ("empty", None, "", "rejected", ("undecodable",)),
        ("missing", raw(goal_id="missing", planner=None), "missing", "rejected",
         ("PlanRequest.planner",)),
    ]
    for tag, req, goal_id, state, needles in cases:
        failure(ask(zsession, req), goal_id, state, *needles)
        still_plans(tag)

    # Many requests at once: every one answered, in order, none lost.
    import concurrent.futures as cf
    with cf.ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(lambda i: ask(zsession, request(f"burst{i}", 0.55, 0.55)),
                                range(24)))
    assert [a.goal_id for a in answers] == [f"burst{i}" for i in range(24)]
    assert all(isinstance(a, m.Path) for a in answers)

    # The clear queryable answers (no obstacle layer yet: nothing to clear).
    replies = list(zsession.get(KEYS.planner_clear, timeout=5))
    assert len(replies) == 1 and replies[0].ok is not None
    assert "nothing to clear" in replies[0].ok.payload.to_bytes().decode()
    still_plans("clear")
    assert proc.alive()
    assert "goal nan rejected" in proc.text() or "goal nan" in proc.text()


def walled(n: int = 60) -> m.OccupancyGrid:
    """An empty 3 m square with a closed box around (2.25, 2.25): the goal inside is free space
    the robot can never reach."""
    data = np.zeros((n, n), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[38:53, 38] = data[38:53, 52] = 100
    data[38, 38:53] = data[52, 38:53] = 100
    return gridlib.make_grid(data, 0.05, 0.0, 0.0)


@pytest.mark.timeout(90)
def test_no_map_no_pose_no_path_and_time_limit(router, zsession, start_service, world,
                                               tmp_path):
    profile = tmp_path / "profile.toml"
    profile.write_text("[planner]\nmap_wait_log_s = 0.5\ninflation_radius_m = 0.0\n"
                       "time_limit_s = 0.005\n")
    w = world(None, pose=None)
    costmaps = Recorder(zsession, KEYS.costmap, m.OccupancyGrid)
    proc = start_planner(start_service, zsession, profile)
    assert proc.wait_for_output("waiting for a map on plantest/map", 10), proc.text()

    failure(ask(zsession, request("no-map", 0.5, 0.5)), "no-map", "rejected", "no map yet",
            "start the sim")

    grid = walled()
    w.put_map(grid)
    assert proc.wait_for_output("configuration space ready", 20), proc.text()
    assert costmaps.wait_for(timeout_s=5) is not None
    failure(ask(zsession, request("no-pose", 0.5, 0.5)), "no-pose", "rejected",
            "no pose yet", "localization")
    # A start in the request needs no pose.
    ok = ask(zsession, request("given-start", 1.0, 1.0, start=(0.5, 0.5, 0.0)))
    assert isinstance(ok, m.Path) and math.dist(ok.poses[0], (0.5, 0.5)) <= 0.05

    w.pose = (0.5, 0.5)
    time.sleep(0.3)
    failure(ask(zsession, request("boxed", 2.25, 2.25)), "boxed", "no_path", "not connected")
    ok = ask(zsession, request("after-boxed", 1.5, 0.5))
    assert isinstance(ok, m.Path) and ok.goal_id == "after-boxed"

    # A search that cannot finish within 5 ms on a big serpentine: no_path, time limit. (The
    # uniform-cost Dijkstra settles its 1.08 M cells in 27-36 ms; the shortcut of the
    # 18 km path after it takes the rest of a 280 ms plan, and the limit is the search's.)
    n = 1201
    big = gridlib.make_grid(serpentine(n), 0.05, 0.0, 0.0)
    w.put_map(big)
    w.pose = gridlib.cell_center(big, 2, 2)
    time.sleep(0.5)
    far = gridlib.cell_center(big, n - 3, n // 2)
    answer = ask(zsession, request("slow", *far, planner="dijkstra"), timeout_s=20)
    failure(answer, "slow", "no_path", "time limit of 0.005 s")
    near = gridlib.cell_center(big, 2, 40)
    ok = ask(zsession, request("after-slow", *near))
    assert isinstance(ok, m.Path) and ok.goal_id == "after-slow"
    assert proc.alive()


@pytest.mark.timeout(60)
def test_bad_configuration_stops_the_planner_naming_the_key(router, start_service, tmp_path):
    for text, needle in (("inflation_radius_m = -1.0", "planner.inflation_radius_m: must be >= 0"),
                         ('algorithm = "bogo"', "planner.algorithm: expected one of the "
                                                "registered planners astar, dijkstra"),
                         ('planner = "astar"', "planner.planner: renamed planner.algorithm")):
        profile = tmp_path / "bad.toml"
        profile.write_text(f"[planner]\n{text}\n")
        proc = start_service("services.planner", args=["--config", str(profile)], ns=NS)
        assert wait_until(lambda: not proc.alive(), 30), proc.text()
        assert proc.proc.returncode == 2
        assert needle in proc.text()


@pytest.mark.timeout(60)
def test_a_wildcard_get_reaches_both_queryables(router, zsession, start_service, world):
    """A client that asks `<ns>/planner/*` gets concrete keys back: the plan and the clear."""
    world(walled(), pose=(0.5, 0.5))
    proc = start_planner(start_service, zsession)
    assert proc.wait_for_output("configuration space ready", 20), proc.text()
    time.sleep(0.3)
    t0 = time.monotonic()
    replies = list(zsession.get(f"{NS}/planner/*", payload=m.encode(request("w", 1.0, 1.0)),
                                timeout=10))
    assert time.monotonic() - t0 < 9  # each query finalised once answered, not at the 10 s timeout
    keys = sorted(str(r.ok.key_expr) if r.ok is not None else "err" for r in replies)
    assert keys == sorted([KEYS.plan, KEYS.planner_clear]), keys
