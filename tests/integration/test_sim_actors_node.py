"""The sim process with actors and unmapped obstacles: <ns>/sim/actors at 10 Hz of sim time,
the scan seeing what the map does not show, an actor collision naming the actor, and a bad
[[actors]] entry refused at start naming the file, the entry and the field."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from common import messages as m
from common.keys import Keys
from services.sim.worlds import WORLDS_DIR
from tests.support import Recorder, wait_alive

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
KEYS = Keys("tb3")


def test_actors_published_and_seen_and_a_collision_names_the_actor(zsession, start_service,
                                                                   tmp_path: Path) -> None:
    # the doorway world, with the robot spawned on the crosser's line: it walks into it
    actors = Recorder(zsession, KEYS.actors, m.Actors)
    collisions = Recorder(zsession, KEYS.collision, m.Collision)
    scans = Recorder(zsession, KEYS.scan, m.LaserScan)
    proc = start_service("services.sim", ["--world", "doorway_crossing", "--rtf", "8",
                                          "--spawn", "0.9,-0.6,0"])
    assert wait_alive(zsession, "tb3", ["sim"]), proc.text()
    assert collisions.wait_for(lambda c: c.with_ == "crosser", timeout_s=30) is not None, \
        proc.text()
    time.sleep(1.0)
    msgs = actors.messages
    assert len(msgs) > 20 and not actors.errors
    stamps = np.array([a.stamp for a in msgs])
    assert np.allclose(np.diff(stamps), 0.1, atol=1e-6)            # 10 Hz of sim time
    assert {a.id for a in msgs[-1].actors} == {"crosser", "polite_crosser"}
    hit = next(c for c in collisions.messages if c.with_ == "crosser")
    assert hit.robot_speed == 0.0                                   # the robot stood still


def test_the_scan_sees_an_unmapped_box_the_map_does_not_show(zsession, start_service) -> None:
    scans = Recorder(zsession, KEYS.scan, m.LaserScan)
    maps = Recorder(zsession, KEYS.map, m.OccupancyGrid)
    proc = start_service("services.sim", ["--world", "corridor_blocked", "--rtf", "4"])
    assert wait_alive(zsession, "tb3", ["sim"]), proc.text()
    scan = scans.wait_for(timeout_s=15)
    assert scan is not None, proc.text()
    # the crate's west face is at x = -0.2, the robot at x = -3.3 facing +x (beam 0)
    assert scan.ranges[0] == pytest.approx(3.1, abs=0.05)
    grid = maps.wait_for(timeout_s=5)
    if grid is None:
        replies = list(zsession.get(KEYS.map, timeout=5.0))
        grid = m.decode(m.OccupancyGrid, replies[0].ok.payload.to_bytes())
    col = math.floor((0.0 - grid.origin_x) / grid.resolution)
    row = math.floor((0.0 - grid.origin_y) / grid.resolution)
    assert grid.data[row, col] == 0                                 # not on the map


def test_a_bad_actor_is_refused_at_start_naming_file_entry_field(start_service,
                                                                tmp_path: Path) -> None:
    text = (WORLDS_DIR / "doorway_crossing.toml").read_text()
    bad = tmp_path / "fast.toml"
    bad.write_text(text.replace("speed_mps = 0.5", "speed_mps = 5.0"))
    proc = start_service("services.sim", ["--world", str(bad)])
    proc.proc.wait(timeout=30)
    assert proc.proc.returncode != 0
    out = proc.text()
    assert "fast.toml" in out and "actors[1].speed_mps" in out, out
