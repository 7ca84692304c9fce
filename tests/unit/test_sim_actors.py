"""Sim actors: the walking model, [[unmapped]] / [[actors]] parsing and its refusals, the lidar
seeing them, collisions naming what was hit. Pure: no Zenoh."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.grid import values_at
from common.robot import LidarModel, RobotModel
from services.sim.actors import Actor, ActorSpec, cast_discs
from services.sim.config import LidarConfig, SimConfig
from services.sim.core import SimCore
from services.sim.worlds import WorldError, load_world, parse_world

HALF_M = 3.0


def room(**extra: object) -> dict[str, object]:
    data: dict[str, object] = {
        "spawn": [-2.0, 0.0, 0.0],
        "walls": [{"points": [[-HALF_M, -HALF_M], [HALF_M, -HALF_M], [HALF_M, HALF_M],
                              [-HALF_M, HALF_M]], "thickness_m": 0.1, "closed": True}]}
    data.update(extra)
    return data


def world(**extra: object):
    return parse_world(room(**extra), "room.toml", Path("."))


def walker(**kw: object) -> dict[str, object]:
    out: dict[str, object] = {"id": "p1", "radius_m": 0.25, "speed_mps": 1.0,
                              "waypoints": [[0.0, -2.0], [0.0, 2.0]]}
    out.update(kw)
    return out


# -- the model ----------------------------------------------------------------------------------

def test_loop_walks_at_its_speed_and_comes_back():
    a = Actor(ActorSpec("a", 0.25, 0.5, ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))))
    dt = 0.005
    for _ in range(200):                    # 1 s at 0.5 m/s along the first leg
        a.step(dt)
    assert (a.x, a.y) == pytest.approx((0.5, 0.0), abs=1e-9)
    assert (a.vx, a.vy) == pytest.approx((0.5, 0.0)) and a.theta == pytest.approx(0.0)
    for _ in range(6 * 200):                # 3 m more: round the corner, the 4 m round ends
        a.step(dt)
    assert (a.x, a.y) == pytest.approx((0.0, 0.5), abs=1e-9)
    assert a.theta == pytest.approx(-math.pi / 2)
    for _ in range(200):
        a.step(dt)
    assert (a.x, a.y) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_cross_goes_back_and_forth():
    a = Actor(ActorSpec("a", 0.25, 1.0, ((0.0, 0.0), (2.0, 0.0)), mode="cross"))
    xs = []
    for _ in range(5 * 100):
        a.step(0.01)
        xs.append(a.x)
    assert max(xs) == pytest.approx(2.0) and xs[-1] == pytest.approx(1.0, abs=1e-9)
    assert min(xs[250:]) == pytest.approx(0.0, abs=1e-9)


def test_a_yielding_actor_stops_for_the_robot_and_an_ignoring_one_walks_on():
    spec = dict(radius_m=0.25, speed_mps=1.0, waypoints=((0.0, 0.0), (4.0, 0.0)))
    polite = Actor(ActorSpec("p", yields=True, yield_distance_m=0.5,
                             **spec))  # type: ignore[arg-type]
    rude = Actor(ActorSpec("r", yields=False, **spec))  # type: ignore[arg-type]
    robot = (2.0, 0.0)
    for _ in range(300):
        polite.step(0.01, robot, 0.105)
        rude.step(0.01, robot, 0.105)
    gap = robot[0] - polite.x - 0.25 - 0.105
    assert 0.49 <= gap <= 0.5 + 0.011 and polite.waiting and polite.vx == 0.0
    assert rude.x == pytest.approx(3.0) and not rude.waiting
    for _ in range(100):                         # the robot leaves: it walks on
        polite.step(0.01, (2.0, 3.0), 0.105)
    assert not polite.waiting and polite.x > 1.3


def test_start_delay_keeps_it_at_the_first_waypoint():
    a = Actor(ActorSpec("a", 0.25, 1.0, ((0.0, 0.0), (1.0, 0.0)), start_delay_s=0.5))
    for _ in range(40):
        a.step(0.01)
    assert a.x == 0.0 and a.waiting
    for _ in range(20):
        a.step(0.01)
    assert a.x == pytest.approx(0.1, abs=0.0101)


def test_start_within_waits_for_the_robot_to_come_near():
    a = Actor(ActorSpec("a", 0.25, 1.0, ((0.0, 0.0), (1.0, 0.0)), start_within_m=2.0))
    for _ in range(100):
        a.step(0.01, (-3.0, 0.0), 0.105)
    assert a.x == 0.0 and a.waiting
    a.step(0.01, (-1.9, 0.0), 0.105)
    for _ in range(10):
        a.step(0.01, (-5.0, 0.0), 0.105)                      # once started, it walks on
    assert a.x == pytest.approx(0.11, abs=1e-9) and not a.waiting


def test_cast_discs_hits_the_near_face():
    d = cast_discs(0.0, 0.0, np.array([0.0, math.pi / 2, math.pi]),
                   np.array([[2.0, 0.0]]), np.array([0.25]), 3.5)
    assert d[0] == pytest.approx(1.75) and np.isinf(d[1:]).all()


# -- the world format ----------------------------------------------------------------------------

def test_unmapped_obstacles_are_not_on_the_map_but_are_in_the_world():
    w = world(unmapped=[{"shape": "box", "center": [1.0, 1.0], "size": [0.4, 0.4]},
                        {"shape": "cylinder", "center": [1.0, -1.0], "radius_m": 0.2}],
              actors=[walker()])
    assert len(w.unmapped_polygons) == 1 and len(w.unmapped_circles) == 1
    grid = w.occupancy_grid()
    assert values_at(grid, np.array([1.0, 1.0]), np.array([1.0, -1.0])).tolist() == [0, 0]
    assert w.actors[0].id == "p1" and w.actors[0].mode == "loop" and not w.actors[0].yields


BAD = [
    ({"unmapped": [{"shape": "cone", "center": [1, 1]}]}, "unmapped[0].shape"),
    ({"unmapped": [{"shape": "box", "center": [9, 1], "size": [0.4, 0.4]}]},
     "unmapped[0].center"),
    ({"unmapped": [{"shape": "box", "center": [1, 1], "size": [0.0, 0.4]}]},
     "unmapped[0].size"),
    ({"unmapped": [{"shape": "cylinder", "center": [1, 1], "radius_m": -1}]},
     "unmapped[0].radius_m"),
    ({"unmapped": [{"shape": "box", "center": [-2.0, 0.1], "size": [0.3, 0.3]}]},
     "unmapped[0].center"),                                    # on the spawn
    ({"actors": [walker(speed_mps=3.0)]}, "actors[0].speed_mps"),
    ({"actors": [walker(radius_m=0.5)]}, "actors[0].radius_m"),
    ({"actors": [walker(mode="zigzag")]}, "actors[0].mode"),
    ({"actors": [walker(yields="yes")]}, "actors[0].yields"),
    ({"actors": [walker(yield_distance_m=0)]}, "actors[0].yield_distance_m"),
    ({"actors": [walker(waypoints=[[0, 0]])]}, "actors[0].waypoints"),
    ({"actors": [walker(waypoints=[[0, 0], [7, 0]])]}, "actors[0].waypoints[1]"),
    ({"actors": [walker(waypoints=[[0, 0], [2.9, 0]])]}, "actors[0].waypoints[1]"),  # in the wall
    ({"actors": [walker(), walker()]}, "actors[1].id"),
    ({"actors": [walker(waypoints=[[-2.0, 0.2], [0, 0]])]}, "actors[0].waypoints[0]"),
    ({"actors": [walker(colour="red")]}, "actors[0]: unknown key"),
    ({"actors": [walker(start_within_m=-1.0)]}, "actors[0].start_within_m"),
    ({"unmapped": [{"shape": "box", "center": [0, 0], "size": [1, 1]}],
      "actors": [walker(waypoints=[[0, -2], [0, 2]])]}, "actors[0].waypoints[0] -> [1]"),
]


@pytest.mark.parametrize("extra, field", BAD, ids=[f for _, f in BAD])
def test_bad_entries_are_refused_naming_file_entry_and_field(extra, field):
    with pytest.raises(WorldError) as err:
        world(**extra)
    assert "room.toml" in str(err.value) and field in str(err.value), str(err.value)


@pytest.mark.parametrize("name", ["house_boxes", "corridor_crowd", "doorway_crossing",
                                  "pillars_wanderers"])
def test_scenario_worlds_load(name):
    w = load_world(name)
    assert w.unmapped_polygons or w.unmapped_circles or w.actors
    SimCore(w, SimConfig())                                    # the spawn is free


# -- in the sim ---------------------------------------------------------------------------------

@pytest.mark.parametrize("caster", ["numpy", "pymunk"])
def test_lidar_sees_unmapped_boxes_and_actors(caster):
    w = world(unmapped=[{"shape": "box", "center": [-1.0, 0.0], "size": [0.2, 0.2]}],
              actors=[walker(waypoints=[[-2.0, 1.5], [-2.0, 2.5]], speed_mps=0.3)])
    core = SimCore(w, SimConfig(lidar=LidarConfig(caster=caster),
                                robot=RobotModel(lidar=LidarModel(range_sigma_m=0.0))))
    core.step()
    ranges = core.scan()
    assert ranges[0] == pytest.approx(0.9, abs=0.005)         # box's near face at x = -1.1
    n = len(ranges)
    # straight up (+y): the actor's disc, centre about 1.5 m away, radius 0.25
    assert ranges[n // 4] == pytest.approx(1.25, abs=0.01)


def test_an_actor_walking_into_the_robot_is_a_collision_naming_it():
    w = world(actors=[walker(id="bob", waypoints=[[0.0, 0.0], [-2.5, 0.0]], mode="cross",
                             speed_mps=0.5)])
    core = SimCore(w, SimConfig())
    events = []
    for _ in range(int(4 * core.cfg.physics_rate_hz)):
        e = core.step()
        if e is not None:
            events.append(e)
    assert events and events[0].with_ == "bob" and events[0].robot_speed_mps == 0.0
    assert events[0].stamp == pytest.approx((2.0 - 0.25 - 0.105) / 0.5, abs=0.05)
    assert len({e.with_ for e in events}) == 1


def test_driving_into_a_wall_reports_map_and_speed():
    core = SimCore(world(), SimConfig())
    events = []
    for k in range(int(30 * core.cfg.physics_rate_hz)):
        if k % 10 == 0:
            core.command(-0.2, 0.0)                            # backwards into x = -3
        e = core.step()
        if e is not None:
            events.append(e)
            break
    assert events and events[0].with_ == "map"
    assert events[0].robot_speed_mps == pytest.approx(0.2, abs=0.01)


def test_actors_state_is_reported():
    core = SimCore(load_world("corridor_crowd"), SimConfig())
    for _ in range(100):
        core.step()
    states = core.actors()
    assert len(states) >= 2 and len({s.id for s in states}) == len(states)
    assert all(0.2 <= s.radius_m <= 0.3 for s in states)
    assert any(math.hypot(s.vx, s.vy) > 0.2 for s in states)
