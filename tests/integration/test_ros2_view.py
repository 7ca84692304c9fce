"""The ROS 2 view against a ROS 2 client nobody here wrote: zenoh-ros2-sdk (PyPI), which speaks
rmw_zenoh's layout from plain Python and computes every type hash itself from the ``.msg``
text (tests/ros2_sdk.py), so a key that matches is a key a ROS 2 node would match.

One stack for the module, started through the launcher (`navstack up` with the headless
profile plus the ros2 service, and ``--record-mcap``): the SDK subscribes /scan, /map (late, so
it only gets the map through the transient-local cache), /plan and /cmd_vel; it publishes a
/goal_pose as RViz2's "2D Goal Pose" tool does and the goal arrives on ``<ns>/goal`` and is
driven to; it publishes /initialpose and the EKF re-initialises there. Bad payloads and
attachments on /goal_pose are dropped with one line naming the key. The last test stops the
stack and reads the MCAP back.
"""

from __future__ import annotations

import math
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from common import messages as m
from common.client import alive_services
from services.ros2 import convert as c
from services.ros2 import topics as T
from services.ros2.layout import Attachment, topic_key
from tests.ros2_sdk import offline_sdk
from tests.support import REPO, Recorder, Stack, wait_until

pytestmark = pytest.mark.integration

GOAL = (-1.4, -0.4, math.pi / 2)
"""Half a metre from the spawn (-2, -0.5) of turtlebot3_world, clear of the pillars."""
TYPES = sorted({t.ros_type for t in T.TOPICS})


def _profile(tmp: Path) -> Path:
    """The headless profile (whatever main's navigation services are) plus the ros2 service."""
    text = (REPO / "launch" / "profiles" / "headless.toml").read_text()
    data = tomllib.loads(text)
    services = [*data["stack"]["services"], "ros2"]
    lines = []
    for line in text.splitlines():
        if line.strip().startswith("services ="):
            line = "services = [" + ", ".join(f'"{s}"' for s in services) + "]"
        lines.append(line)
    lines += ["", "[service.ros2]", 'module = "services.ros2"', "", "[ros2]", ""]
    path = tmp / "ros2.toml"
    path.write_text("\n".join(lines))
    return path


class View:
    """The stack, the SDK, and what the SDK received per topic."""

    def __init__(self, tmp: Path) -> None:
        self.mcap = tmp / "view.mcap"
        self.stack = Stack(profile=str(_profile(tmp)), rtf=4.0,
                           extra=["--record-mcap", str(self.mcap)])
        self.port = int(self.stack.endpoint.rsplit(":", 1)[1])
        self.sdk = offline_sdk(tmp / "msgs", TYPES)
        self.lock = threading.Lock()
        self.got: dict[str, list[Any]] = {}
        self.subs: list[Any] = []
        self.stopped = False

    def subscribe(self, name: str, transient_local: bool = False) -> None:
        from zenoh_ros2_sdk.qos import QosDurability, QosProfile

        def on(msg: Any) -> None:
            with self.lock:
                self.got.setdefault(name, []).append(msg)

        qos = QosProfile(durability=QosDurability.TRANSIENT_LOCAL, history_depth=1) \
            if transient_local else None
        self.subs.append(self.sdk.ROS2Subscriber(
            f"/{name}", T.BY_NAME[name].ros_type, on, router_port=self.port, qos=qos))

    def received(self, name: str) -> list[Any]:
        with self.lock:
            return list(self.got.get(name, []))

    def publisher(self, name: str) -> Any:
        return self.sdk.ROS2Publisher(f"/{name}", T.BY_NAME[name].ros_type, router_port=self.port)

    def cls(self, ros_type: str) -> Any:
        return self.sdk.get_message_class(ros_type)

    def stop(self) -> None:
        if self.stopped:
            return
        self.stopped = True
        for s in self.subs:
            s.close()
        try:
            self.sdk.ZenohSession.get_instance().close()
        finally:
            self.stack.close()


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    v = View(tmp_path_factory.mktemp("ros2"))
    try:
        v.subscribe("scan")
        v.subscribe("plan")
        v.subscribe("cmd_vel")
        v.subscribe("tf")
        v.subscribe("pose")
        yield v
    finally:
        v.stop()


def _pose_stamped(v: View, x: float, y: float, theta: float, frame: str = "map") -> dict:
    Header, Time = v.cls("std_msgs/msg/Header"), v.cls("builtin_interfaces/msg/Time")
    Pose, Point = v.cls("geometry_msgs/msg/Pose"), v.cls("geometry_msgs/msg/Point")
    Quaternion = v.cls("geometry_msgs/msg/Quaternion")
    pose = Pose(position=Point(x=x, y=y, z=0.0),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2),
                                       w=math.cos(theta / 2)))
    return {"header": Header(stamp=Time(sec=0, nanosec=0), frame_id=frame), "pose": pose}


def test_the_stack_shows_up_as_ros_nodes_and_topics(view):
    sdk = view.sdk
    wait_until(lambda: {"/scan", "/map", "/tf", "/goal_pose"} <= {
        n for n, _ in sdk.get_topic_names_and_types(router_port=view.port)}, 10)
    topics = dict(sdk.get_topic_names_and_types(router_port=view.port))
    for t in T.TOPICS:
        assert topics[f"/{t.name}"] == [t.ros_type], t.name
    info = sdk.get_topic_info("/goal_pose", router_port=view.port, verbose=True)
    assert info is not None and info.subscriber_count >= 1
    assert "navstack" in {e.node_name for e in info.subscribers}
    scan = sdk.get_topic_info("/scan", router_port=view.port, verbose=True)
    assert scan is not None and scan.publisher_count == 1
    assert scan.publishers[0].qos == "2::,5:,:,:,,"  # best effort, depth 5
    tokens = [str(r.ok.key_expr) for r in
              view.stack.session.liveliness().get("@ros2_lv/0/**", timeout=2) if r.ok]
    nodes = {t.rsplit("/", 1)[-1] for t in tokens if "/NN/" in t}
    assert {"navstack", "sim", "localization", "planner", "controller"} <= nodes


def test_scan_decodes_as_laserscan_stamped_in_sim_time(view):
    raw = Recorder(view.stack.session, view.stack.keys.scan, m.LaserScan)
    try:
        # The newest /scan the ROS client holds that the raw recorder holds too: the recorder
        # starts after the view, and the ROS side lags it by the view's hop (under load the
        # client's newest scan was older than the recorder's first, a failed run of session 9).
        def pair() -> tuple[Any, m.LaserScan] | None:
            raw_by_stamp = {round(s.stamp, 6): s for s in raw.messages}
            for ros in reversed(view.received("scan")):
                ns = raw_by_stamp.get(round(c.seconds(ros.header.stamp), 6))
                if ns is not None:
                    return ros, ns
            return None

        assert wait_until(lambda: pair() is not None, 15), (
            f"no /scan stamped as a {view.stack.keys.scan} the test received: ROS stamps "
            f"{[c.seconds(r.header.stamp) for r in view.received('scan')][-5:]}, raw stamps "
            f"{[s.stamp for s in raw.messages][:5]}")
        found = pair()
        assert found is not None
        ros, ns = found
        assert ros.header.frame_id == "base_scan"
        assert len(ros.ranges) == len(ns.ranges)
        assert ros.angle_min == pytest.approx(ns.angle_min, abs=1e-6)
        assert ros.angle_max == pytest.approx(ns.angle_min + ns.angle_increment *
                                              (len(ns.ranges) - 1), abs=1e-5)
        assert list(ros.ranges) == list(ns.ranges)  # float32 both sides, inf kept
        assert 0.15 < ros.scan_time < 0.25  # 5 Hz
    finally:
        raw.close()


def test_tf_tree_map_odom_base_footprint_lands_on_the_ekf_pose(view):
    def by_stamp(parent: str) -> dict[float, Any]:
        return {c.seconds(t.header.stamp): t for msg in view.received("tf")
                for t in msg.transforms if t.header.frame_id == parent}

    wait_until(lambda: len(set(by_stamp("map")) & set(by_stamp("odom"))) >= 3, 15)
    map_odom, odom_base = by_stamp("map"), by_stamp("odom")
    poses = {c.seconds(p.header.stamp): p.pose.pose for p in view.received("pose")}
    common = sorted(set(map_odom) & set(odom_base) & set(poses))
    assert common, "no stamp with map -> odom, odom -> base_footprint and /pose"

    def planar(t: Any) -> c.Planar:
        tr = t.transform
        return c.Planar(tr.translation.x, tr.translation.y, c.yaw(tr.rotation))

    for stamp in common[-3:]:
        assert map_odom[stamp].child_frame_id == "odom"
        assert odom_base[stamp].child_frame_id == "base_footprint"
        chain = planar(map_odom[stamp]).compose(planar(odom_base[stamp]))
        pose = poses[stamp]
        assert (chain.x, chain.y) == pytest.approx((pose.position.x, pose.position.y), abs=1e-6)
        assert math.cos(chain.theta - c.yaw(pose.orientation)) == pytest.approx(1.0, abs=1e-9)


def test_map_reaches_a_late_subscriber_through_the_transient_local_cache(view):
    view.subscribe("map", transient_local=True)  # long after the view published it
    wait_until(lambda: bool(view.received("map")), 10)
    grid = view.received("map")[0]
    ns_map = view.stack.session.get(view.stack.keys.map, timeout=2)
    latched = next(m.decode(m.OccupancyGrid, r.ok.payload.to_bytes()) for r in ns_map if r.ok)
    assert grid.header.frame_id == "map"
    assert (grid.info.width, grid.info.height) == (latched.width, latched.height)
    assert grid.info.resolution == pytest.approx(latched.resolution)
    assert grid.info.origin.position.x == pytest.approx(latched.origin_x)
    assert bytes(grid.data.astype("i1")) == latched.data.tobytes()


def test_bad_goal_pose_payloads_are_dropped_with_the_key_and_the_view_keeps_serving(view):
    key = topic_key(0, "/goal_pose", T.GOAL_POSE.ros_type, c.type_hash(T.GOAL_POSE.ros_type))
    goals = Recorder(view.stack.session, view.stack.keys.goal, m.Goal)
    good = c.serialize(c.typestore().types["geometry_msgs/msg/PoseStamped"](
        header=c.header(0.0, "map"), pose=c.pose3(0.1, 0.2, 0.0)), T.GOAL_POSE.ros_type)
    att = Attachment(1, time.time_ns(), bytes(16)).encode()
    try:
        s = view.stack.session
        s.put(key, b"\x00\x01\x00\x00\xff\xff\xff", attachment=att)  # truncated CDR
        s.put(key, b"not cdr at all", attachment=att)
        s.put(key, good)                                             # no attachment
        s.put(key, good, attachment=b"\x01\x02\x03")                 # attachment too short
        ip_key = topic_key(0, "/initialpose", T.INITIALPOSE.ros_type,
                           c.type_hash(T.INITIALPOSE.ros_type))
        s.put(ip_key, good, attachment=att)            # a PoseStamped is no PoseWithCov...
        wait_until(lambda: view.stack.launcher.text().count(f"{key}: dropped message") >= 4
                   and f"{ip_key}: dropped message" in view.stack.launcher.text(), 10)
        time.sleep(0.3)
        assert not goals.messages  # none of them became a goal (nor an initial pose)
        log = view.stack.launcher.text()
        assert "CDR does not decode" in log and "no CDR encapsulation header" in log
        assert "no attachment" in log and "attachment of 3 bytes" in log
        assert "ros2" in {n for n in _alive(view)}
    finally:
        goals.close()


def _alive(view: View) -> set[str]:
    return alive_services(view.stack.session, "tb3")


def test_goal_pose_from_rviz_becomes_a_goal_the_robot_drives_to(view):
    keys = view.stack.keys
    goals = Recorder(view.stack.session, keys.goal, m.Goal)
    statuses = Recorder(view.stack.session, keys.nav_status, m.NavStatus)
    pub = view.publisher("goal_pose")
    try:
        time.sleep(0.5)  # let the view's subscriber see the SDK publisher's session
        pub.publish(**_pose_stamped(view, *GOAL))
        assert goals.wait_for(timeout_s=10)
        goal = goals.messages[0]
        assert (goal.x, goal.y) == pytest.approx(GOAL[:2], abs=1e-9)
        assert goal.theta == pytest.approx(GOAL[2], abs=1e-9)
        wait_until(lambda: any(s.state == "accepted" for s in statuses.messages), 10)
        goal_id = next(s.goal_id for s in statuses.messages if s.state == "accepted")
        end = statuses.wait_for(lambda s: s.goal_id == goal_id and s.state in (
            "succeeded", "failed", "no_path", "rejected", "canceled"), timeout_s=60)
        assert end is not None and end.state == "succeeded", end
        truth = view.stack.truth()
        assert truth is not None and math.hypot(truth.x - GOAL[0], truth.y - GOAL[1]) < 0.15
        # The plan and the commands that drove it, as a ROS 2 node sees them.
        plans = [p for p in view.received("plan") if p.poses]
        assert plans, "no /plan"
        last = plans[-1].poses[-1].pose
        assert (last.position.x, last.position.y) == pytest.approx(GOAL[:2], abs=0.1)
        assert c.yaw(last.orientation) == pytest.approx(GOAL[2], abs=1e-6)  # goal heading
        assert plans[-1].header.frame_id == "map"
        cmds = view.received("cmd_vel")
        assert any(abs(t.linear.x) > 0.01 for t in cmds)
        assert all(abs(t.linear.x) <= 0.22 + 1e-6 and abs(t.angular.z) <= 2.84 + 1e-6
                   for t in cmds)
    finally:
        pub.close()
        goals.close()
        statuses.close()


def test_initialpose_from_rviz_reinitialises_the_ekf(view):
    keys = view.stack.keys
    poses = Recorder(view.stack.session, keys.pose, m.PoseWithCovariance)
    initial = Recorder(view.stack.session, keys.initialpose, m.Pose2D)
    pub = view.publisher("initialpose")
    try:
        assert poses.wait_for(timeout_s=5)
        here = poses.latest()
        target = (here.x + 0.4, here.y - 0.3, here.theta + 0.5)
        PWC = view.cls("geometry_msgs/msg/PoseWithCovariance")
        ps = _pose_stamped(view, *target)
        cov = np.zeros(36)
        cov[0] = cov[7] = 0.25
        cov[35] = 0.07
        time.sleep(0.5)
        pub.publish(header=ps["header"], pose=PWC(pose=ps["pose"], covariance=cov))
        sent = initial.wait_for(timeout_s=10)
        assert sent is not None
        assert (sent.x, sent.y, sent.theta) == pytest.approx(target, abs=1e-9)
        jumped = poses.wait_for(lambda p: math.hypot(p.x - target[0], p.y - target[1]) < 0.05,
                                timeout_s=10)
        assert jumped is not None, f"pose stayed near ({here.x:.2f}, {here.y:.2f})"
        assert jumped.stamp >= here.stamp
    finally:
        pub.close()
        poses.close()
        initial.close()


def test_the_mcap_recording_has_every_topic_with_its_type_and_count(view):
    view.stop()  # the launcher stops the ros2 service, which finishes the file
    log = view.stack.launcher.text()
    line = next(ln for ln in log.splitlines() if f"MCAP {view.mcap}:" in ln)
    logged = {}
    for part in line.split(f"MCAP {view.mcap}: ", 1)[1].split(", "):
        topic, n = part.rsplit(" ", 1)
        logged[topic] = int(n)
    with open(view.mcap, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and reader.get_header().profile == "ros2"
        channels = {ch.topic: ch for ch in summary.channels.values()}
        schemas = summary.schemas
        assert set(channels) == {f"/{t.name}" for t in T.TOPICS}
        for t in T.TOPICS:
            ch = channels[f"/{t.name}"]
            assert ch.message_encoding == "cdr"
            assert schemas[ch.schema_id].name == t.ros_type
            assert schemas[ch.schema_id].encoding == "ros2msg"
            assert ch.metadata["topic_type_hash"] == c.type_hash(t.ros_type)
        assert summary.statistics is not None
        counts = {summary.channels[cid].topic: n
                  for cid, n in summary.statistics.channel_message_counts.items() if n}
        assert counts == {k: v for k, v in logged.items() if v}
        assert logged["/goal_pose"] == 1 and logged["/initialpose"] == 1
        assert logged["/tf_static"] == 1 and logged["/map"] >= 1
        for topic in ("/clock", "/scan", "/odom", "/tf", "/pose", "/plan", "/cmd_vel"):
            assert logged[topic] > 0, topic
        # Every message decodes with mcap's own ROS 2 decoder (its CDR reader, not rosbags').
        seen: dict[str, int] = {}
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=["/goal_pose", "/map", "/tf_static"]):
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == "/goal_pose":
                assert decoded.pose.position.x == pytest.approx(GOAL[0])
            if channel.topic == "/tf_static":
                assert decoded.transforms[0].child_frame_id == "base_scan"
        assert seen == {t: logged[t] for t in ("/goal_pose", "/map", "/tf_static")}


def test_a_namespace_other_than_the_default_becomes_the_ros_namespace(router, start_service,
                                                                       zsession):
    """``--ns robot2``: topics under /robot2, the node in namespace /robot2 (plain Zenoh here,
    rosbags decoding: the SDK's session belongs to the module's stack)."""
    svc = start_service("services.ros2", ns="robot2")
    key = topic_key(0, "/robot2/cmd_vel", T.CMD_VEL.ros_type, c.type_hash(T.CMD_VEL.ros_type))
    got = Recorder(zsession, key)
    try:
        def tokens() -> list[str]:
            return [str(r.ok.key_expr) for r in zsession.liveliness().get("@ros2_lv/0/**",
                                                                          timeout=1) if r.ok]

        # Once the service is alive, all its tokens are declared (they come first).
        assert wait_until(lambda: "ros2" in alive_services(zsession, "robot2"), 20), svc.text()
        toks = tokens()
        assert any(t.endswith("/NN/%/%robot2/navstack") for t in toks), toks
        assert any("/MP/%/%robot2/navstack/%robot2%scan/" in t for t in toks), toks
        pub = zsession.declare_publisher("robot2/cmd_vel")
        assert wait_until(lambda: (pub.put(m.encode(m.Twist(stamp=1.5, v=0.1, w=0.2)))
                                   or bool(got.messages)), 10)
        _key, raw = got.messages[0]
        twist = c.deserialize(raw, T.CMD_VEL.ros_type)
        assert (twist.linear.x, twist.angular.z) == (0.1, 0.2)
        pub.undeclare()
    finally:
        got.close()
