"""The message codec: every message round-trips; each kind of bad payload raises MessageError
naming the field; JSON goals decode."""

from __future__ import annotations

import dataclasses
import json
import math

import msgpack
import numpy as np
import pytest

from common import codec
from common import messages as m
from common.keys import Keys

RNG = np.random.default_rng(7)


def sample_messages() -> list:
    ranges = RNG.uniform(0.12, 3.5, 360).astype(np.float32)
    ranges[::7] = np.inf
    grid = RNG.choice(np.array([-1, 0, 100], dtype=np.int8), size=(30, 40))
    return [
        m.Clock(stamp=12.5),
        m.Pose2D(stamp=1.0, x=-2.0, y=-0.5, theta=math.pi),
        m.Odometry(stamp=2.0, x=0.1, y=0.2, theta=-0.3, v=0.22, w=-2.84),
        m.PoseWithCovariance(stamp=3.0, x=1.0, y=2.0, theta=0.5, cov=np.diag([0.01, 0.02, 0.003])),
        m.Twist(stamp=4.0, v=0.1, w=0.0),
        m.LaserScan(stamp=5.0, angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12,
                    range_max=3.5, ranges=ranges),
        m.LandmarkObservations(stamp=6.0, observations=[
            m.LandmarkObservation(id=1, range=1.5, bearing=0.25),
            m.LandmarkObservation(id=7, range=3.0, bearing=-3.0)]),
        m.LandmarkObservations(stamp=6.5, observations=[]),
        m.LandmarkMap(stamp=0.0, landmarks=[m.Landmark(id=1, x=1.0, y=2.0)]),
        m.Collision(stamp=7.0, x=0.5, y=0.5),
        m.Collision(stamp=7.5, x=0.5, y=0.5, with_="ped-1", robot_speed=0.12),
        m.Actors(stamp=7.0, actors=[m.Actor(id="ped-1", x=1.0, y=-1.0, theta=0.5, radius=0.25,
                                            vx=0.8, vy=-0.1)]),
        m.WheelState(stamp=7.0, left=m.WheelSample(setpoint=6.6, measured=6.5, effort=0.4),
                     right=m.WheelSample(setpoint=-6.6, measured=-6.4, effort=-0.4)),
        m.OccupancyGrid(stamp=0.0, resolution=0.05, origin_x=-10.0, origin_y=-10.0, width=40,
                        height=30, data=grid),
        m.Goal(x=1.5, y=-0.5),
        m.Goal(x=1.5, y=-0.5, theta=0.0, id="g1", planner="dijkstra", heuristic="euclidean"),
        m.Goal(x=1.5, y=-0.5, id="g3", via=[(0.5, 0.5), (1.0, 0.0, 1.57)], planner="jps"),
        m.Cancel(),
        m.Cancel(id="g1"),
        m.PlanRequest(goal_id="g1", goal=(1.0, 2.0, None), planner="astar", heuristic="diagonal"),
        m.PlanRequest(goal_id="g1", goal=(1.0, 2.0, 0.5), planner="dijkstra",
                      heuristic="manhattan", start=(0.0, 0.0, -3.0)),
        m.PlanFailure(goal_id="g1", state="no_path", reason="the goal is walled off"),
        m.FollowState(stamp=8.5, goal_id="g1", state="blocked", reason="obstacle ahead",
                      distance_remaining=1.2),
        m.Behavior(goal_id="g1", kind="spin", amount=1.57),
        m.MonitorZones(stamp=8.6, goal_id="g1", stop=RNG.normal(size=(7, 2)),
                       slow=RNG.normal(size=(9, 2)), zone="slow"),
        m.MonitorZones(stamp=8.7, goal_id="g1", stop=np.zeros((0, 2)), slow=np.zeros((0, 2))),
        m.Path(stamp=8.0, goal_id="g1", poses=RNG.normal(size=(5, 2)), planner="astar",
               heuristic="diagonal", expanded=120, plan_ms=1.5, length=3.2, cost=64.0),
        m.Path(stamp=8.0, goal_id="g2", poses=np.zeros((0, 2)), planner="astar",
               heuristic="manhattan", expanded=0, plan_ms=0.1, length=0.0, cost=0.0,
               goal_theta=1.0),
        m.NavStatus(stamp=9.0, goal_id="g1", state="following", reason="",
                    distance_remaining=2.5),
        m.NavStatus(stamp=9.0, goal_id="g1", state=m.NavState.RECOVERING, reason="spin",
                    distance_remaining=2.5, waypoint=1),
    ]


def assert_same(a, b) -> None:
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and va.shape == vb.shape
            np.testing.assert_array_equal(va, vb)
        elif isinstance(va, list):
            assert len(va) == len(vb)
            for x, y in zip(va, vb):
                if dataclasses.is_dataclass(x):
                    assert_same(x, y)
                else:
                    assert tuple(x) == tuple(y)
        elif dataclasses.is_dataclass(va):
            assert_same(va, vb)
        else:
            assert va == vb, f.name


@pytest.mark.parametrize("msg", sample_messages(), ids=lambda msg: type(msg).__name__)
def test_every_message_round_trips(msg):
    assert_same(msg, m.decode(type(msg), m.encode(msg)))


def test_every_message_type_is_covered_and_has_a_key():
    covered = {type(x) for x in sample_messages()}
    assert covered >= set(m.MESSAGE_TYPES)
    # PlanRequest and PlanFailure travel as the query and reply of <ns>/planner/plan, not as puts.
    query_messages = {m.PlanRequest, m.PlanFailure}
    assert set(Keys("tb3").message_types().values()) == set(m.MESSAGE_TYPES) - query_messages


def test_collision_with_travels_as_with():
    raw = msgpack.unpackb(m.encode(m.Collision(stamp=1.0, x=0.0, y=0.0, with_="ped-2",
                                               robot_speed=0.2)))
    assert raw["with"] == "ped-2" and "with_" not in raw


@pytest.mark.parametrize("payload, problem", [
    (b'{"x": 1, "y": 2, "via": [[1]]}', "Goal.via[0]: expected a list of 2 or 3 numbers"),
    (b'{"x": 1, "y": 2, "via": [[1, "a"]]}', "Goal.via[0][1]: expected a number"),
    (b'{"x": 1, "y": 2, "via": [[1, true]]}', "Goal.via[0][1]: expected a number"),
    (b'{"x": 1, "y": 2, "via": 3}', "Goal.via: expected a list of points"),
])
def test_bad_waypoints_name_the_entry(payload, problem):
    with pytest.raises(m.MessageError, match=problem.replace("[", r"\[").replace("]", r"\]")):
        m.decode(m.Goal, payload)


def test_plan_request_goal_heading_may_be_null_but_start_may_not():
    ok = msgpack.packb({"goal_id": "g", "goal": [1.0, 2.0, None], "planner": "astar",
                        "heuristic": "diagonal"})
    assert m.decode(m.PlanRequest, ok).goal == (1.0, 2.0, None)
    bad = msgpack.packb({"goal_id": "g", "goal": [1.0, 2.0, 0.0], "planner": "astar",
                         "heuristic": "diagonal", "start": [0.0, None, 0.0]})
    with pytest.raises(m.MessageError, match="PlanRequest.start"):
        m.decode(m.PlanRequest, bad)


def test_nav_states_are_one_enum():
    assert set(m.NAV_STATES) == {s.value for s in m.NavState}
    assert {s for s in m.NavState if s.terminal} == set(m.TERMINAL_STATES)
    assert m.NavState.CANCELED.terminal and not m.NavState.RECOVERING.terminal


def test_arrays_travel_as_dtype_shape_data_maps():
    raw = msgpack.unpackb(m.encode(m.PoseWithCovariance(1.0, 0, 0, 0, np.eye(3))))
    assert raw["cov"]["dtype"] == "<f8" and raw["cov"]["shape"] == [3, 3]
    assert len(raw["cov"]["data"]) == 72
    assert raw["stamp"] == 1.0 and isinstance(raw["x"], float)


def scan_dict(**over):
    d = {"stamp": 1.0, "angle_min": 0.0, "angle_increment": 0.1, "range_min": 0.12,
         "range_max": 3.5,
         "ranges": {"dtype": "<f4", "shape": [3], "data": np.ones(3, np.float32).tobytes()}}
    d.update(over)
    return d


def arr(dtype, shape, values):
    return {"dtype": dtype, "shape": shape, "data": np.asarray(values, dtype=dtype).tobytes()}


BAD = [
    ("not msgpack", m.LaserScan, b"\xc1\xc1", "LaserScan: payload is not MessagePack"),
    ("truncated", m.LaserScan, m.encode(sample_messages()[5])[:-10], "LaserScan: payload is not"),
    ("not a map", m.Pose2D, msgpack.packb([1, 2, 3]), "Pose2D: expected a map, got array"),
    ("missing field", m.LaserScan, msgpack.packb({k: v for k, v in scan_dict().items()
                                                  if k != "ranges"}), "LaserScan.ranges: missing"),
    ("wrong type", m.LaserScan, msgpack.packb(scan_dict(ranges="x")),
     "LaserScan.ranges: expected array of float32, got str"),
    ("wrong scalar type", m.Twist, msgpack.packb({"stamp": 1.0, "v": "fast", "w": 0.0}),
     "Twist.v: expected float, got str"),
    ("bool is not a number", m.Twist, msgpack.packb({"stamp": 1.0, "v": True, "w": 0.0}),
     "Twist.v: expected float, got bool"),
    ("NaN scalar", m.Pose2D, msgpack.packb({"stamp": 1.0, "x": float("nan"), "y": 0.0,
                                            "theta": 0.0}), "Pose2D.x: nan is not valid"),
    ("Inf scalar", m.Twist, msgpack.packb({"stamp": float("inf"), "v": 0.0, "w": 0.0}),
     "Twist.stamp: inf is not valid"),
    ("NaN in array", m.LaserScan, msgpack.packb(scan_dict(ranges=arr("<f4", [2], [1, np.nan]))),
     "LaserScan.ranges: NaN and -inf are not valid"),
    ("-inf in ranges", m.LaserScan, msgpack.packb(scan_dict(ranges=arr("<f4", [2], [1, -np.inf]))),
     "LaserScan.ranges: NaN and -inf are not valid"),
    ("inf in cov", m.PoseWithCovariance,
     msgpack.packb({"stamp": 1.0, "x": 0.0, "y": 0.0, "theta": 0.0,
                    "cov": arr("<f8", [3, 3], [np.inf] * 9)}),
     "PoseWithCovariance.cov: NaN and inf are not valid"),
    ("wrong dtype", m.LaserScan, msgpack.packb(scan_dict(ranges=arr("<f8", [3], [1, 2, 3]))),
     "LaserScan.ranges: expected dtype <f4, got '<f8'"),
    ("big-endian dtype", m.LaserScan,
     msgpack.packb(scan_dict(ranges={"dtype": ">f4", "shape": [1], "data": b"\0\0\0\0"})),
     "LaserScan.ranges: expected dtype <f4"),
    ("nonsense dtype", m.LaserScan,
     msgpack.packb(scan_dict(ranges={"dtype": "zz", "shape": [1], "data": b"\0\0\0\0"})),
     "LaserScan.ranges: expected dtype <f4"),
    ("wrong shape rank", m.LaserScan, msgpack.packb(scan_dict(ranges=arr("<f4", [1, 3], [[1, 2, 3]]))),
     "LaserScan.ranges: expected a shape of 1 non-negative ints"),
    ("wrong fixed shape", m.PoseWithCovariance,
     msgpack.packb({"stamp": 1.0, "x": 0.0, "y": 0.0, "theta": 0.0,
                    "cov": arr("<f8", [2, 2], np.eye(2))}),
     "PoseWithCovariance.cov: expected shape [3, 3], got [2, 2]"),
    ("data does not fill shape", m.LaserScan,
     msgpack.packb(scan_dict(ranges={"dtype": "<f4", "shape": [4], "data": b"\0" * 12})),
     "LaserScan.ranges: 12 bytes of data do not fill shape [4]"),
    ("oversized array", m.LaserScan,
     msgpack.packb(scan_dict(ranges={"dtype": "<f4", "shape": [m.MAX_ARRAY_ELEMENTS + 1],
                                     "data": b""})),
     "LaserScan.ranges: array of 16777217 elements exceeds the limit"),
    ("grid shape disagrees", m.OccupancyGrid,
     msgpack.packb({"stamp": 0.0, "resolution": 0.05, "origin_x": 0.0, "origin_y": 0.0,
                    "width": 3, "height": 3, "data": arr("|i1", [2, 2], [[0, 0], [0, 0]])}),
     "OccupancyGrid.data: shape [2, 2] does not match height x width 3 x 3"),
    ("scan without beams", m.LaserScan, msgpack.packb(scan_dict(ranges=arr("<f4", [0], []))),
     "LaserScan.ranges: no beams"),
    ("scan with zero increment", m.LaserScan, msgpack.packb(scan_dict(angle_increment=0.0)),
     "LaserScan.angle_increment: 0.0 rad does not make a scan of 3 beams"),
    ("scan over more than a turn", m.LaserScan, msgpack.packb(scan_dict(angle_increment=3.0)),
     "LaserScan.angle_increment: 3.0 rad does not make a scan of 3 beams"),
    ("scan range limits reversed", m.LaserScan,
     msgpack.packb(scan_dict(range_min=2.0, range_max=1.0)),
     "LaserScan.range_min: range limits [2.0, 1.0] are not usable"),
    ("scan range_min zero", m.LaserScan, msgpack.packb(scan_dict(range_min=0.0)),
     "LaserScan.range_min: range limits [0.0, 3.5] are not usable"),
    ("nested item wrong", m.LandmarkObservations,
     msgpack.packb({"stamp": 1.0, "observations": [{"id": 1, "range": 1.0, "bearing": 0.0},
                                                   {"id": "two", "range": 1.0, "bearing": 0.0}]}),
     "LandmarkObservations.observations[1].id: expected int, got str"),
    # (an unknown planner name decodes: the planner server's registry rejects it)
    ("unknown heuristic", m.Goal, msgpack.packb({"x": 1.0, "y": 2.0, "heuristic": "l3"}),
     "Goal.heuristic: expected one of ['diagonal', 'euclidean', 'manhattan'], got 'l3'"),
    ("unknown state", m.NavStatus, msgpack.packb({"stamp": 1.0, "goal_id": "g", "state": "lost"}),
     "NavStatus.state: expected one of"),
    ("bad JSON goal", m.Goal, b'{"x": 1.0, "y":', "Goal: payload is not valid JSON"),
    ("JSON goal missing y", m.Goal, b'{"x": 1.0}', "Goal.y: missing"),
    ("JSON goal NaN", m.Goal, b'{"x": NaN, "y": 0}', "Goal.x: nan is not valid"),
    ("JSON goal wrong type", m.Goal, b'{"x": "1", "y": 0}', "Goal.x: expected float, got str"),
]


@pytest.mark.parametrize("name,cls,payload,expected", BAD, ids=[b[0] for b in BAD])
def test_bad_payloads_raise_message_error_naming_the_field(name, cls, payload, expected):
    with pytest.raises(m.MessageError) as info:
        m.decode(cls, payload)
    assert str(info.value).startswith(expected), str(info.value)


def test_json_goals_decode():
    g = m.decode(m.Goal, json.dumps({"x": 1.5, "y": -0.5, "theta": 0.0}).encode())
    assert (g.x, g.y, g.theta, g.id, g.planner) == (1.5, -0.5, 0.0, None, None)
    g = m.decode(m.Goal, b'  {"x": 2, "y": 3, "theta": null, "id": "a", "heuristic": "manhattan"}')
    assert (g.x, g.y, g.theta, g.id, g.heuristic) == (2.0, 3.0, None, "a", "manhattan")
    assert m.decode(m.Cancel, b"{}") == m.Cancel(id=None)
    p = m.decode(m.Pose2D, b'{"stamp": 0, "x": -2.0, "y": -0.5, "theta": 0}')
    assert (p.x, p.y) == (-2.0, -0.5)


def test_json_is_only_for_user_facing_messages():
    with pytest.raises(m.MessageError, match="Twist: payload is not MessagePack"):
        m.decode(m.Twist, b'{"stamp": 1, "v": 0, "w": 0}')


def test_unknown_extra_fields_are_ignored_for_forward_compatibility():
    payload = msgpack.packb({"stamp": 1.0, "v": 0.5, "w": 0.0, "frame": "base_link"})
    assert m.decode(m.Twist, payload) == m.Twist(stamp=1.0, v=0.5, w=0.0)


def test_decoded_arrays_are_read_only_views():
    scan = m.decode(m.LaserScan, m.encode(sample_messages()[5]))
    with pytest.raises(ValueError):
        scan.ranges[0] = 1.0


def test_encode_refuses_a_missing_required_field():
    with pytest.raises(m.MessageError, match="Pose2D.x: missing"):
        m.encode(m.Pose2D(stamp=1.0, x=None, y=0.0, theta=0.0))  # type: ignore[arg-type]


def test_to_dict_is_json_serialisable_with_inf():
    scan = sample_messages()[5]
    text = json.dumps(m.to_dict(scan))
    assert '"inf"' in text


def test_fast_and_generic_decoders_agree_on_valid_messages():
    # The generated fast path declines anything unusual (ints for floats here) and the generic
    # path decides; both must give the same message.
    for msg in sample_messages():
        plain = codec._to_plain(msg)
        slow = codec._from_plain(type(msg), plain, type(msg).__name__)
        assert_same(slow, m.decode(type(msg), m.encode(msg)))
    twist = msgpack.packb({"stamp": 1, "v": 0, "w": 2})
    assert m.decode(m.Twist, twist) == m.Twist(stamp=1.0, v=0.0, w=2.0)
