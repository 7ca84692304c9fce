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
