"""navstack <-> ROS conversions (services/ros2/convert.py, core.py, record.py): every message
type through rosbags' CDR and back, and through mcap-ros2-support's own CDR decoder; the
transforms; the inbound checks; the MCAP file."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from common import messages as m
from services.ros2 import convert as c
from services.ros2 import topics as T
from services.ros2.config import Ros2Config
from services.ros2.core import RosView
from services.ros2.record import McapRecorder

rng = np.random.default_rng(16)


def _roundtrip(msg, ros_type):
    raw = c.serialize(msg, ros_type)
    assert raw[:4] == b"\x00\x01\x00\x00"  # CDR little-endian encapsulation header
    return c.deserialize(raw, ros_type), raw


def _mcap_decode(raw: bytes, ros_type: str):
    """Decode with mcap-ros2-support's own CDR reader, from the schema text we record."""
    from mcap.records import Schema

    schema = Schema(id=1, name=ros_type, encoding="ros2msg",
                    data=c.message_definition(ros_type).encode())
    decoder = DecoderFactory().decoder_for("cdr", schema)
    assert decoder is not None
    return decoder(raw)


@pytest.mark.parametrize("stamp", [0.0, 1.5, 12.999999999, 1234.000000001, 7.25])
def test_ros_time(stamp):
    t = c.ros_time(stamp)
    assert 0 <= t.nanosec < 1_000_000_000
    assert c.seconds(t) == pytest.approx(stamp, abs=1e-9)


@pytest.mark.parametrize("theta", [0.0, 0.3, -2.5, math.pi, -math.pi / 2, 3.0])
def test_quaternion_yaw(theta):
    q = c.quaternion(theta)
    assert q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w == pytest.approx(1.0)
    assert math.cos(c.yaw(q) - theta) == pytest.approx(1.0)


def test_clock():
    back, raw = _roundtrip(c.clock(m.Clock(stamp=3.25)), T.CLOCK.ros_type)
    assert c.seconds(back.clock) == 3.25
    assert c.seconds(_mcap_decode(raw, T.CLOCK.ros_type).clock) == 3.25


def test_odometry():
    msg = m.Odometry(stamp=2.5, x=1.2, y=-0.4, theta=0.7, v=0.2, w=-0.3)
    back, raw = _roundtrip(c.odometry(msg), T.ODOM.ros_type)
    for o in (back, _mcap_decode(raw, T.ODOM.ros_type)):
        assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_footprint")
        assert c.seconds(o.header.stamp) == pytest.approx(2.5)
        p = o.pose.pose
        assert (p.position.x, p.position.y) == (1.2, -0.4)
        assert c.yaw(p.orientation) == pytest.approx(0.7)
        assert (o.twist.twist.linear.x, o.twist.twist.angular.z) == (0.2, -0.3)


def test_pose_with_covariance():
    a = rng.normal(size=(3, 3))
    cov = a @ a.T
    msg = m.PoseWithCovariance(stamp=1.0, x=0.5, y=0.25, theta=-1.0, cov=cov)
    back, raw = _roundtrip(c.pose_with_covariance(msg), T.POSE.ros_type)
    assert back.header.frame_id == "map"
    np.testing.assert_array_equal(c.cov3(back.pose.covariance), cov)
    full = np.asarray(back.pose.covariance).reshape(6, 6)
    assert full[2:5].sum() == 0 and full[:, 2:5].sum() == 0  # z, roll, pitch untouched
    dec = _mcap_decode(raw, T.POSE.ros_type)
    assert dec.pose.covariance[35] == cov[2, 2] and dec.pose.covariance[5] == cov[0, 2]
    assert c.yaw(back.pose.pose.orientation) == pytest.approx(-1.0)


def test_laser_scan_keeps_inf():
    ranges = rng.uniform(0.12, 3.5, 360).astype(np.float32)
    ranges[::7] = np.inf
    msg = m.LaserScan(stamp=4.2, angle_min=0.0, angle_increment=2 * math.pi / 360,
                      range_min=0.12, range_max=3.5, ranges=ranges)
    back, raw = _roundtrip(c.laser_scan(msg, 0.2), T.SCAN.ros_type)
    np.testing.assert_array_equal(back.ranges, ranges)
    assert back.angle_max == pytest.approx(2 * math.pi * 359 / 360, rel=1e-6)
    assert back.header.frame_id == "base_scan" and back.scan_time == pytest.approx(0.2)
    dec = _mcap_decode(raw, T.SCAN.ros_type)
    assert np.isinf(dec.ranges[0]) and dec.ranges[1] == pytest.approx(float(ranges[1]))


def test_occupancy_grid_same_cells():
    data = rng.choice(np.array([-1, 0, 50, 100], dtype=np.int8), size=(7, 11))
    msg = m.OccupancyGrid(stamp=0.0, resolution=0.05, origin_x=-2.5, origin_y=-1.0, width=11,
                          height=7, data=data)
    back, raw = _roundtrip(c.occupancy_grid(msg), T.MAP.ros_type)
    info = back.info
    assert (info.width, info.height) == (11, 7)
    assert info.resolution == pytest.approx(0.05)
    assert (info.origin.position.x, info.origin.position.y) == (-2.5, -1.0)
    # ROS: data[row * width + col], row 0 at the origin: the same cell order as navstack's.
    np.testing.assert_array_equal(np.asarray(back.data).reshape(7, 11), data)
    assert list(_mcap_decode(raw, T.MAP.ros_type).data)[:11] == list(data[0])


def test_path_orients_poses_along_it_and_ends_on_the_goal_heading():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    msg = m.Path(stamp=3.0, goal_id="g", poses=pts, planner="astar", heuristic="euclidean",
                 expanded=1, plan_ms=1.0, length=2.0, cost=2.0, goal_theta=math.pi)
    back, raw = _roundtrip(c.path(msg), T.PLAN.ros_type)
    assert [(p.pose.position.x, p.pose.position.y) for p in back.poses] == [
        (0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]
    yaws = [c.yaw(p.pose.orientation) for p in back.poses]
    assert yaws[0] == pytest.approx(0.0) and yaws[1] == pytest.approx(math.pi / 2)
    assert abs(yaws[2]) == pytest.approx(math.pi)
    free = c.path_headings(pts, None)
    assert free[-1] == pytest.approx(math.pi / 2)  # any heading: keep the last segment's
    empty = m.Path(stamp=3.0, goal_id="g", poses=np.zeros((0, 2)), planner="astar",
                   heuristic="euclidean", expanded=0, plan_ms=0.0, length=0.0, cost=0.0)
    assert _roundtrip(c.path(empty), T.PLAN.ros_type)[0].poses == []
    assert len(_mcap_decode(raw, T.PLAN.ros_type).poses) == 3


def test_twist():
    back, raw = _roundtrip(c.twist(m.Twist(stamp=1.0, v=0.21, w=-1.5)), T.CMD_VEL.ros_type)
    assert (back.linear.x, back.angular.z) == (0.21, -1.5)
    assert _mcap_decode(raw, T.CMD_VEL.ros_type).angular.z == -1.5


def test_map_odom_base_chain_lands_on_the_ekf_pose():
    for _ in range(50):
        mb = c.Planar(*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi))
        ob = c.Planar(*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi))
        chain = c.map_to_odom(mb, ob).compose(ob)
        assert (chain.x, chain.y) == pytest.approx((mb.x, mb.y), abs=1e-9)
        assert math.cos(chain.theta - mb.theta) == pytest.approx(1.0)


def test_view_tf_tree_and_static():
    view = RosView(Ros2Config())
    out = view.on_clock(m.Clock(stamp=0.01))
    assert [o.topic.name for o in out] == ["clock", "tf_static"]
    st = out[1].msg.transforms[0]
    assert (st.header.frame_id, st.child_frame_id) == ("base_footprint", "base_scan")
    assert st.transform.translation.z == pytest.approx(0.17)
    assert [o.topic.name for o in view.on_clock(m.Clock(stamp=0.02))] == ["clock"]
    cov = np.eye(3) * 0.01
    # No odometry yet: the pose goes out, but no map -> odom from a wrong instant.
    assert [o.topic.name for o in view.on_pose(m.PoseWithCovariance(
        stamp=1.0, x=0, y=0, theta=0, cov=cov))] == ["pose"]
    for k in range(10):
        odom = view.on_odom(m.Odometry(stamp=1.0 + 0.02 * k, x=0.1 * k, y=0, theta=0, v=0, w=0))
        tf = odom[1].msg.transforms[0]
        assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "base_footprint")
    out = view.on_pose(m.PoseWithCovariance(stamp=1.1, x=2.0, y=1.0, theta=0.5, cov=cov))
    assert [o.topic.name for o in out] == ["pose", "tf"]
    tf = out[1].msg.transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("map", "odom")
    t_mo = c.Planar(tf.transform.translation.x, tf.transform.translation.y,
                    c.yaw(tf.transform.rotation))
    chain = t_mo.compose(c.Planar(0.5, 0.0, 0.0))  # the odometry at stamp 1.1 (k = 5)
    assert (chain.x, chain.y) == pytest.approx((2.0, 1.0))
    assert view.odom_at(5.0) is None


def _pose_stamped(x, y, theta, frame="map"):
    t = c.typestore().types["geometry_msgs/msg/PoseStamped"]
    return c.serialize(t(header=c.header(9.0, frame), pose=c.pose3(x, y, theta)),
                       T.GOAL_POSE.ros_type)


def test_goal_pose_becomes_a_goal():
    view = RosView(Ros2Config())
    g = view.on_goal_pose(_pose_stamped(1.5, -0.5, 0.8))
    assert (g.x, g.y) == (1.5, -0.5) and g.theta == pytest.approx(0.8)
    assert g.id is None  # the navigator assigns one
    m.decode(m.Goal, m.encode(g))  # a valid contract message


def test_initialpose_stamped_with_sim_time():
    view = RosView(Ros2Config())
    t = c.typestore().types
    msg = t["geometry_msgs/msg/PoseWithCovarianceStamped"](
        header=c.header(100.0, "map"),
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=c.pose3(1.0, 2.0, -0.5),
                                                       covariance=np.zeros(36)))
    raw = c.serialize(msg, T.INITIALPOSE.ros_type)
    assert view.on_initialpose(raw).stamp == 100.0  # no clock yet: the header's
    view.on_clock(m.Clock(stamp=12.5))
    p = view.on_initialpose(raw)
    assert (p.stamp, p.x, p.y) == (12.5, 1.0, 2.0) and p.theta == pytest.approx(-0.5)


@pytest.mark.parametrize("payload, problem", [
    (b"", "no CDR encapsulation header"),
    (b"\x01\x00\x00\x00" + b"\x00" * 60, "no CDR encapsulation header"),
    (b"\x00\x01\x00\x00\x05", "CDR does not decode"),
    (_pose_stamped(1, 2, 0)[:30], "CDR does not decode"),
    (b"\x00\x01\x00\x00" + b"\xff" * 80, "CDR does not decode"),
    (b"\x00\x01\x00\x00" + b"\x00" * 70_000, "more than the 65536 allowed"),
    (_pose_stamped(1, 2, 0, frame="odom"), "frame 'odom'"),
    (_pose_stamped(float("nan"), 2, 0), "NaN"),
    (_pose_stamped(1e9, 2, 0), "beyond 1e6"),
])
def test_bad_goal_pose_raises_a_message_error(payload, problem):
    with pytest.raises(m.MessageError, match=problem):
        RosView(Ros2Config()).on_goal_pose(payload)


def test_zero_quaternion_is_refused():
    t = c.typestore().types
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                       orientation=t["geometry_msgs/msg/Quaternion"](
                                           x=0.0, y=0.0, z=0.0, w=0.0))
    raw = c.serialize(t["geometry_msgs/msg/PoseStamped"](header=c.header(0, "map"), pose=pose),
                      T.GOAL_POSE.ros_type)
    with pytest.raises(c.BadRosMessage, match="zero quaternion"):
        c.goal(c.deserialize(raw, T.GOAL_POSE.ros_type))


def test_mcap_recording_reads_back(tmp_path):
    path = tmp_path / "r.mcap"
    rec = McapRecorder(str(path), chunk_bytes=4096)
    for t in T.TOPICS:
        rec.add_topic("/" + t.name, t.ros_type, t.qos)
    for k in range(30):
        rec.write("/clock", c.serialize(c.clock(m.Clock(stamp=k * 0.01)), T.CLOCK.ros_type),
                  k * 0.01)
    rec.write("/cmd_vel", c.serialize(c.twist(m.Twist(stamp=0.1, v=0.1, w=0.0)),
                                      T.CMD_VEL.ros_type), 0.1)
    rec.close()
    rec.close()
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        by_topic = {ch.topic: ch for ch in summary.channels.values()}
        assert set(by_topic) == {"/" + t.name for t in T.TOPICS}
        assert "durability: 1" in by_topic["/map"].metadata["offered_qos_profiles"]
        assert "reliability: 2" in by_topic["/scan"].metadata["offered_qos_profiles"]
        counts = {summary.channels[i].topic: n
                  for i, n in summary.statistics.channel_message_counts.items()}
        assert counts["/clock"] == 30 and counts["/cmd_vel"] == 1
        stamps = [c.seconds(d.clock) for _s, _c, _m, d in
                  reader.iter_decoded_messages(topics=["/clock"])]
        assert stamps == pytest.approx([k * 0.01 for k in range(30)])
