"""The planner's obstacle layer as a real process over a real router: scans of a box the map
does not show are marked in <ns>/costmap and planned round; the box taken away is cleared by
the next scans; <ns>/planner/clear empties the layer. The test plays the sim and localization
(a map, the clock, a pose, and scans from the sim's own lidar model) and the navigator."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from common import grid as gridlib
from common import messages as m
from common.robot import LidarModel
from services.planner.costmap import LETHAL
from services.sim.sensors import Lidar, NumpyCaster
from services.sim.shapes import box
from tests.integration.test_planner_node import (KEYS, FakeWorld, ask, request,  # noqa: F401
                                               start_planner, world)
from tests.support import Recorder, wait_until

pytestmark = pytest.mark.integration

RES = 0.05
ROBOT = (0.5, 1.5)
GOAL = (5.5, 1.5)
BOX = box(3.0, 1.5, 0.4, 1.2)                   # x 2.8..3.2, y 0.9..2.1: across the way


def room() -> m.OccupancyGrid:
    data = np.zeros((60, 120), np.int8)         # 6 m x 3 m
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return gridlib.make_grid(data, RES, 0.0, 0.0)


class Scanner:
    """Publishes 5 Hz scans (sim lidar model) from ROBOT, with or without the box."""

    def __init__(self, session, world: FakeWorld) -> None:
        self.world = world
        self.with_box = True
        self._pub = session.declare_publisher(KEYS.scan)
        walls = (box(3.0, 0.025, 6.0, 0.05), box(3.0, 2.975, 6.0, 0.05),
                 box(0.025, 1.5, 0.05, 3.0), box(5.975, 1.5, 0.05, 3.0))
        model = LidarModel()
        self._cfg = model
        self._lidars = {flag: Lidar(model, NumpyCaster(walls + ((BOX,) if flag else ()), ()),
                                    np.random.default_rng(1)) for flag in (True, False)}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            lidar = self._lidars[self.with_box]
            self._pub.put(m.encode(m.LaserScan(
                stamp=self.world.t, angle_min=self._cfg.angle_min_rad,
                angle_increment=lidar.angle_increment, range_min=self._cfg.range_min_m,
                range_max=self._cfg.range_max_m, ranges=lidar.scan(*ROBOT, 0.0))))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)


def cost_at(grid: m.OccupancyGrid, x: float, y: float) -> int:
    r, c = gridlib.world_to_cell(grid, x, y)
    return int(grid.data[r, c])


def min_distance_to_seen_face(poses: np.ndarray) -> float:
    """From the path to the box's west face (x = 2.8, y 0.9..2.1), the side the lidar sees;
    its far side is unseen, so the layer cannot know it (nor can any costmap)."""
    pts = np.concatenate([np.linspace(a, b, 50) for a, b in zip(poses[:-1], poses[1:])])
    dx = np.abs(pts[:, 0] - 2.8)
    dy = np.maximum(np.abs(pts[:, 1] - 1.5) - 0.6, 0.0)
    return float(np.min(np.hypot(dx, dy)))


def test_scans_mark_plan_round_clear_and_forget(zsession, start_service, world):
    fake = world(room(), ROBOT)
    costmaps = Recorder(zsession, KEYS.costmap, m.OccupancyGrid)
    proc = start_planner(start_service, zsession)
    scanner = Scanner(zsession, fake)
    try:
        # the box's west face (x = 2.8) is marked lethal in the published costmap
        marked = costmaps.wait_for(lambda g: cost_at(g, 2.82, 1.5) == LETHAL, timeout_s=20)
        assert marked is not None, proc.text()
        assert cost_at(marked, 1.5, 1.5) == 0                     # free space stays free
        path = ask(zsession, request("round", *GOAL))
        assert isinstance(path, m.Path), path
        # round the box, never closer than the inflation radius to what the scans showed
        assert min_distance_to_seen_face(path.poses) >= 0.155 - RES
        assert np.abs(path.poses[:, 1] - 1.5).max() > 0.6

        # the box goes away: beams through where it stood clear it, and plans go straight
        scanner.with_box = False
        gone = costmaps.wait_for(lambda g: g.stamp > marked.stamp
                                 and cost_at(g, 2.82, 1.5) == 0, timeout_s=20)
        assert gone is not None
        # no live mark is left anywhere: the costmap is the map's alone again
        assert int((np.asarray(gone.data) == LETHAL).sum()) == int((room().data >= 50).sum())
        straight = ask(zsession, request("straight", *GOAL))
        assert isinstance(straight, m.Path), straight
        assert np.abs(straight.poses[:, 1] - 1.5).max() < 0.05
        assert straight.length == pytest.approx(5.0, abs=0.1)

        # marked again, then cleared by <ns>/planner/clear (scans stopped, so it stays clear)
        scanner.with_box = True
        costmaps.clear()
        assert costmaps.wait_for(lambda g: cost_at(g, 2.82, 1.5) == LETHAL, timeout_s=20)
        scanner.close()
        replies = list(zsession.get(KEYS.planner_clear, timeout=5))
        assert replies and replies[0].ok is not None
        assert replies[0].ok.payload.to_bytes().decode() == "obstacle layer cleared"
        after = ask(zsession, request("after-clear", *GOAL))
        assert isinstance(after, m.Path) and after.length == pytest.approx(5.0, abs=0.1)
        assert wait_until(lambda: costmaps.latest() is not None
                          and cost_at(costmaps.latest(), 2.82, 1.5) == 0, 10)
        replies = list(zsession.get(KEYS.planner_clear, timeout=5))
        assert "nothing to clear" in replies[0].ok.payload.to_bytes().decode()
    finally:
        scanner.close()
        costmaps.close()


def grown_room() -> m.OccupancyGrid:
    """The room as mapping would republish it grown by 1 m to the west (origin x -1)."""
    data = np.zeros((60, 140), np.int8)         # 7 m x 3 m, x in [-1, 6)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return gridlib.make_grid(data, RES, -1.0, 0.0)


def test_marks_survive_a_new_map_and_table_planners_fall_back(zsession, start_service, world):
    fake = world(room(), ROBOT)
    costmaps = Recorder(zsession, KEYS.costmap, m.OccupancyGrid)
    proc = start_planner(start_service, zsession)
    scanner = Scanner(zsession, fake)
    try:
        assert costmaps.wait_for(lambda g: cost_at(g, 2.82, 1.5) == LETHAL,
                                 timeout_s=20) is not None, proc.text()
        scanner.close()                          # no more scans: only carrying keeps the box
        before = ask(zsession, request("table", *GOAL, planner="jps_packed"))
        assert isinstance(before, m.Path), before
        assert before.planner == "jps"           # the layer changed the grid: no tables
        fake.put_map(grown_room())
        carried = costmaps.wait_for(lambda g: g.origin_x == -1.0, timeout_s=20)
        assert carried is not None, proc.text()
        assert cost_at(carried, 2.82, 1.5) == LETHAL    # the box, at its world place
        # the old map's west wall (x = 0) was the map's, not a mark: gone with that map
        assert cost_at(carried, 0.025, 1.5) < 99
        path = ask(zsession, request("after-map", *GOAL))
        assert isinstance(path, m.Path), path
        assert min_distance_to_seen_face(path.poses) >= 0.155 - RES
        assert np.abs(path.poses[:, 1] - 1.5).max() > 0.6
        assert "obstacle-layer marks carried over" in proc.text()
    finally:
        scanner.close()
        costmaps.close()
