"""Input caps (common/limits.py): byte caps per key, bounded MessagePack and JSON decoding."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from common import limits as L
from common import messages as m
from common.keys import Keys

K = Keys("tb3")


def test_every_key_of_the_contract_has_its_own_caps():
    for key in K.message_types():
        assert key.partition("/")[2] in L.KEY_LIMITS, key
    assert L.for_key(K.map).max_bytes > L.for_key(K.scan).max_bytes > L.for_key(
        K.goal).max_bytes > L.for_key(K.cmd_vel).max_bytes
    assert L.for_key("tb3/not/a/key") is L.DEFAULT
    assert L.for_key("robot7/cmd_vel") is L.COMMAND  # whatever the namespace


def test_the_largest_legitimate_messages_fit_their_key():
    grid = m.OccupancyGrid(stamp=0.0, resolution=0.05, origin_x=0.0, origin_y=0.0, width=4096,
                           height=4096, data=np.zeros((4096, 4096), np.int8))
    raw = m.encode(grid)
    assert m.decode(m.OccupancyGrid, raw, L.check_size(K.map, len(raw))).width == 4096
    goal = m.Goal(x=1.0, y=2.0, via=[(float(i), 0.5, 0.0) for i in range(1024)])
    raw = m.encode(goal)
    assert len(m.decode(m.Goal, raw, L.check_size(K.goal, len(raw))).via) == 1024
    marks = m.LandmarkMap(stamp=0.0, landmarks=[m.Landmark(id=i, x=0.0, y=0.0)
                                                for i in range(10_000)])
    raw = m.encode(marks)
    assert len(m.decode(m.LandmarkMap, raw, L.check_size(K.landmark_map, len(raw))).landmarks
               ) == 10_000


def test_over_size_payload_is_refused_before_decoding():
    for key in (K.map, K.scan, K.pose, K.cmd_vel, K.goal):
        cap = L.for_key(key).max_bytes
        L.check_size(key, cap)
        with pytest.raises(L.PayloadError, match=f"more than the {cap}"):
            L.check_size(key, cap + 1)


@pytest.mark.parametrize("raw, problem", [
    (b'{"x": ' + b"1" * 400 + b', "y": 0}', "integer of 400 digits"),
    (b'{"x": -' + b"9" * 30 + b', "y": 0}', "integer of 30 digits"),
    (b'{"x": 0.' + b"1" * 100 + b', "y": 0}', "written with 102 characters"),
    (b'{"x": 1, "y": 2, "via": ' + b"[" * 10_000 + b"]" * 10_000 + b"}", "deeper than 16"),
])
def test_json_numbers_and_depth_are_bounded(raw, problem):
    with pytest.raises(m.MessageError, match=problem):
        m.decode(m.Goal, raw, L.GOAL)


def test_json_depth_is_measured_by_a_loop():
    goal = m.decode(m.Goal, b'{"x": 1, "y": 2, "id": "' + b"[" * 10_000 + b'"}', L.GOAL)
    assert goal.id == "[" * 10_000  # brackets inside a string are not nesting
    assert L.json_depth('{"a": [[1], {"b": "[[[["}]}') == 3
    assert L.json_depth("[" * 100_000) == 100_000  # no recursion, no RecursionError


@pytest.mark.parametrize("raw, problem", [
    (b"\x91" * 10_000 + b"\xc0", "deeper than 16"),
    (b"\x81\xa1a" * 10_000 + b"\xc0", "deeper than 16"),
    (msgpack.packb([{}] * (2 * 1024 * 1024)), "more than"),
    (msgpack.packb({"stamp": 1.0, "x": [None] * 100}), "exceeds max_array_len"),  # msgpack's
    (msgpack.packb({"stamp": 1.0, "x": [[None] * 40] * 60}), "more than 64"),  # the pre-scan
    (msgpack.packb({"stamp": "s" * 70_000}), "is 70"),
])
def test_msgpack_structure_is_bounded(raw, problem):
    limit = L.STATE if len(raw) < L.STATE.max_bytes else L.LARGEST
    with pytest.raises(m.MessageError, match=problem):
        m.decode(m.Clock, raw, limit if "is 70" not in problem else L.STATE)


def test_msgpack_scan_counts_every_container_kind():
    nested = {"a": [1, 2, {"b": [3] * 300}], "c": {"d": b"\x00" * 70_000, "e": "x" * 40}}
    raw = msgpack.packb(nested)
    L.scan_msgpack(raw, max_items=308, max_depth=4)
    with pytest.raises(L.PayloadError, match="items"):
        L.scan_msgpack(raw, max_items=307, max_depth=4)
    with pytest.raises(L.PayloadError, match="deeper"):
        L.scan_msgpack(raw, max_items=1000, max_depth=3)
    assert L.unpack_msgpack(raw) == nested


def test_truncated_and_malformed_msgpack_are_payload_errors():
    raw = msgpack.packb({"stamp": 1.0})
    for bad in (raw[:-3], b"\xc1", raw + b"\x00", b"\xdd\xff\xff\xff\xff"):
        with pytest.raises(L.PayloadError):
            L.unpack_msgpack(bad, L.STATE)


def test_describe_names_any_failure():
    assert L.describe(m.MessageError("Twist.v: bad")) == "Twist.v: bad"
    assert L.describe(RecursionError("maximum recursion depth")) == (
        "RecursionError: maximum recursion depth")
