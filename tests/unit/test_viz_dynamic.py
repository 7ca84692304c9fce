"""Actors with trails and the costmap, to a real .rrd file read back with rerun's reader."""

from __future__ import annotations

import numpy as np
import pytest

from common import messages as m
from common.grid import make_grid
from services.viz.config import VizConfig
from services.viz.dynamic import DynamicLayers
from services.viz.scene import open_recording
from tests.integration.test_viz import column, read_entities, sim_times_s

# viz writes its recording without a footer (scene.py: the footer's manifest grows in memory
# for the whole run), so rerun's reader warns that it scans the whole file: as in
# test_viz_scene.py.
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")


def test_actors_trails_and_costmap_are_recorded(tmp_path):
    rec, _ = open_recording(VizConfig(save_path=str(tmp_path / "d.rrd")))
    layers = DynamicLayers(rec)
    for k in range(5):
        layers.on_actors(m.Actors(stamp=0.1 * k, actors=[
            m.Actor(id="bob", x=0.1 * k, y=0.0, theta=0.0, radius=0.25, vx=1.0, vy=0.0),
            m.Actor(id="ann", x=1.0, y=0.05 * k, theta=1.57, radius=0.2, vx=0.0, vy=0.5)]),
            0.1 * k)
    cost = np.zeros((10, 20), np.int8)
    cost[3, 4], cost[3, 5], cost[0, 0] = 100, 99, -1
    layers.on_costmap(make_grid(cost, 0.05, -1.0, -0.5, stamp=0.4), 0.4)
    rec.flush(timeout_sec=5.0)
    rec.disconnect()
    ent = read_entities(tmp_path / "d.rrd")
    assert sim_times_s(ent["/world/actors"]) == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    labels = column(ent["/world/actors"], "LineStrips3D:labels")
    assert labels[-1] == ["bob", "ann"]
    strips = column(ent["/world/actors"], "LineStrips3D:strips")[-1]
    bob = np.array(strips[0])
    assert np.hypot(bob[:, 0] - 0.4, bob[:, 1]).max() == pytest.approx(0.25, abs=1e-4)
    trails = column(ent["/world/actors/trails"], "LineStrips3D:strips")[-1]
    assert len(trails) == 2 and len(trails[0]) == 5
    assert sim_times_s(ent["/world/map/costmap"]) == [pytest.approx(0.4)]


def test_zones_are_drawn_coloured_under_the_robot_and_cleared(tmp_path):
    from services.viz.dynamic import ACTIVE_ZONE_RADIUS_M, SLOW_COLOR, STOP_COLOR, Z_ZONES
    from services.viz.scene import Z_ROBOT

    rec, _ = open_recording(VizConfig(save_path=str(tmp_path / "z.rrd")))
    layers = DynamicLayers(rec)
    a = np.linspace(0.0, 2 * np.pi, 17)
    stop = np.column_stack((1.0 + 0.2 * np.cos(a), 2.0 + 0.2 * np.sin(a)))
    slow = np.column_stack((1.3 + 0.5 * np.cos(a), 2.0 + 0.2 * np.sin(a)))
    layers.on_zones(m.MonitorZones(stamp=1.0, goal_id="g", stop=stop, slow=slow, zone="slow"),
                    1.0)
    empty = np.zeros((0, 2))
    layers.on_zones(m.MonitorZones(stamp=1.5, goal_id="g", stop=empty, slow=empty), 1.5)
    rec.flush(timeout_sec=5.0)
    rec.disconnect()
    ent = read_entities(tmp_path / "z.rrd")
    for name, outline, color in (("stop", stop, STOP_COLOR), ("slow", slow, SLOW_COLOR)):
        batches = ent[f"/world/zones/{name}"]
        assert sim_times_s(batches) == pytest.approx([1.0, 1.5])
        strip = np.array(column(batches, "LineStrips3D:strips")[0][0])
        np.testing.assert_allclose(strip[:, :2], outline, atol=1e-6)
        assert np.all(strip[:, 2] == pytest.approx(Z_ZONES)) and Z_ZONES < Z_ROBOT
        rgba = column(batches, "LineStrips3D:colors")[0][0]
        assert (rgba >> 24 & 255, rgba >> 16 & 255, rgba >> 8 & 255) == color
        radius = column(batches, "LineStrips3D:radii")[0][0]
        assert (radius == pytest.approx(ACTIVE_ZONE_RADIUS_M)) == (name == "slow")
        # the empty message clears the entity (rerun's Clear: its "is recursive" marker)
        assert column(batches, "Clear:is_recursive") == [[False]]


def test_actor_trails_end_with_the_actor_and_a_restarted_sim(tmp_path):
    rec, _ = open_recording(VizConfig(save_path=str(tmp_path / "t.rrd")))
    layers = DynamicLayers(rec)
    for k in range(4):
        actors = [m.Actor(id="bob", x=0.1 * k, y=0.0, theta=0.0, radius=0.2, vx=1.0, vy=0.0)]
        if k < 2:
            actors.append(m.Actor(id="ann", x=1.0, y=0.1 * k, theta=0.0, radius=0.2, vx=0.0,
                                  vy=1.0))
        layers.on_actors(m.Actors(stamp=10.0 + 0.1 * k, actors=actors), 10.0 + 0.1 * k)
    assert set(layers.trails) == {"bob"} and len(layers.trails["bob"]) == 4
    layers.on_actors(m.Actors(stamp=0.1, actors=[
        m.Actor(id="bob", x=5.0, y=5.0, theta=0.0, radius=0.2, vx=0.0, vy=0.0)]), 0.1)
    assert list(layers.trails["bob"]) == [(5.0, 5.0)]
    rec.disconnect()
