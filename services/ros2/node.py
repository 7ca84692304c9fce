"""The ros2 node: navstack keys -> ROS 2 keys in rmw_zenoh's layout, on the same Zenoh session.

For each topic of `topics.OUTPUTS` it declares what an rmw_zenoh publisher declares: a Zenoh
publisher on the topic's data key (an AdvancedPublisher with a cache of `depth` samples and
publisher detection for transient-local topics, as rmw_zenoh does, so a late subscriber's query
gets the latest /map) and an ``MP`` liveliness token; for each of `topics.INPUTS` a subscriber
and an ``MS`` token; one ``NN`` token for the node, plus (``mirror_nodes``) one per running
navstack service. Every sample goes out with rmw_zenoh's attachment (sequence number from 1,
source timestamp in wall-clock ns as rmw_zenoh stamps it, the publisher's GID).
"""

from __future__ import annotations

import argparse
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh
import zenoh.ext

from common import messages as m
from common.keys import DEFAULT_NS
from common.runtime import Service, ServiceSpec
from services.ros2 import convert as c
from services.ros2 import topics as T
from services.ros2.config import Ros2Config, valid_ros_namespace
from services.ros2.core import Outgoing, RosView
from services.ros2.layout import Attachment, AttachmentError, NodeInfo, gid_of, topic_key
from services.ros2.record import McapRecorder

SAMPLE_MISS_HEARTBEAT_S = 0.5
"""rmw_zenoh's SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD for reliable transient-local publishers."""


@dataclass
class RosPublisher:
    topic: T.Topic
    name: str
    """Fully qualified ROS name."""
    key: str
    pub: Any
    gid: bytes
    seq: int = 1

    def put(self, cdr: bytes) -> None:
        att = Attachment(self.seq, time.time_ns(), self.gid).encode()
        self.seq += 1
        self.pub.put(cdr, attachment=att)


class Ros2Node:
    def __init__(self, svc: Service[Ros2Config]) -> None:
        self.svc = svc
        cfg = svc.config
        if not valid_ros_namespace(svc.ns):
            raise ValueError(f"namespace {svc.ns!r} is not a ROS namespace (letters, digits, _)")
        self.view = RosView(cfg)
        self.namespace = T.ros_namespace(svc.ns, DEFAULT_NS)
        session = svc.session
        self._lv = session.liveliness()
        zid = str(session.info.zid())
        self._next_id = 0
        self.node = NodeInfo(cfg.domain_id, zid, self._new_id(), self.namespace, cfg.node_name)
        self._tokens: list[Any] = [self._lv.declare_token(self.node.node_token())]
        self._declared: list[Any] = []
        self.recorder = (McapRecorder(cfg.record_mcap_path, cfg.mcap_chunk_bytes)
                         if cfg.record_mcap_path else None)
        self.pubs: dict[str, RosPublisher] = {}
        for topic in T.OUTPUTS:
            self.pubs[topic.name] = self._declare_publisher(topic)
        for topic, handler in ((T.GOAL_POSE, self._on_goal_pose),
                               (T.INITIALPOSE, self._on_initialpose)):
            self._declare_subscription(topic, handler)
        self._goal = svc.publisher(svc.keys.goal, reliable=True)
        self._initialpose = svc.publisher(svc.keys.initialpose, reliable=True)

        k = svc.keys
        svc.on_clock(lambda stamp: self._emit(self.view.on_clock(m.Clock(stamp=stamp))))
        svc.subscribe(k.odom, m.Odometry, lambda msg: self._emit(self.view.on_odom(msg)))
        svc.subscribe(k.pose, m.PoseWithCovariance,
                      lambda msg: self._emit(self.view.on_pose(msg)))
        svc.subscribe(k.scan, m.LaserScan, lambda msg: self._emit(self.view.on_scan(msg)))
        svc.subscribe(k.map, m.OccupancyGrid, lambda msg: self._emit(self.view.on_map(msg)))
        svc.subscribe(k.path, m.Path, lambda msg: self._emit(self.view.on_path(msg)))
        svc.subscribe(k.cmd_vel, m.Twist, lambda msg: self._emit(self.view.on_cmd_vel(msg)))

        self._mirror_lock = threading.Lock()
        self._mirrored: dict[str, Any] = {}
        if cfg.mirror_nodes:
            self._declared.append(self._lv.declare_subscriber(k.alive_all, self._on_alive,
                                                              history=True))
        latched = svc.get(k.map, m.OccupancyGrid, timeout_s=1.0)
        if latched is not None:  # callbacks wait for the constructor: nothing runs beside this
            self._emit(self.view.on_map(latched))
        svc.log.info("ROS 2 view: domain %d, namespace %s, node %s; %d topics (%s)%s",
                     cfg.domain_id, self.namespace, cfg.node_name, len(T.TOPICS),
                     ", ".join(p.name for p in self.pubs.values()),
                     f"; recording to {cfg.record_mcap_path}" if self.recorder else "")

    def _new_id(self) -> int:
        i = self._next_id
        self._next_id += 1
        return i

    def _declare_publisher(self, topic: T.Topic) -> RosPublisher:
        name = T.qualified(self.namespace, topic.name)
        h = c.type_hash(topic.ros_type)
        key = topic_key(self.node.domain_id, name, topic.ros_type, h)
        token = self.node.endpoint_token(self._new_id(), "MP", name, topic.ros_type, h, topic.qos)
        reliability = (zenoh.Reliability.BEST_EFFORT if topic.qos.best_effort
                       else zenoh.Reliability.RELIABLE)
        pub: Any
        if topic.qos.transient_local:
            miss = (zenoh.ext.MissDetectionConfig(heartbeat=None,
                                                  sporadic_heartbeat=SAMPLE_MISS_HEARTBEAT_S)
                    if not topic.qos.best_effort else None)
            pub = zenoh.ext.declare_advanced_publisher(
                self.svc.session, key, congestion_control=zenoh.CongestionControl.DROP,
                reliability=reliability,
                cache=zenoh.ext.CacheConfig(max_samples=topic.qos.depth),
                publisher_detection=True, sample_miss_detection=miss)
        else:
            pub = self.svc.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.DROP, reliability=reliability)
        self._declared.append(pub)
        self._tokens.append(self._lv.declare_token(token))
        self.svc.publishes.append(key)
        if self.recorder is not None:
            self.recorder.add_topic(name, topic.ros_type, topic.qos)
        return RosPublisher(topic, name, key, pub, gid_of(token))

    def _declare_subscription(self, topic: T.Topic, handler: Any) -> None:
        name = T.qualified(self.namespace, topic.name)
        h = c.type_hash(topic.ros_type)
        key = topic_key(self.node.domain_id, name, topic.ros_type, h)
        token = self.node.endpoint_token(self._new_id(), "MS", name, topic.ros_type, h, topic.qos)
        self.svc.subscribe_attached(key, handler)
        self._tokens.append(self._lv.declare_token(token))
        if self.recorder is not None:
            self.recorder.add_topic(name, topic.ros_type, topic.qos)

    # -- out ---------------------------------------------------------------------------------

    def _emit(self, outs: list[Outgoing]) -> None:
        for out in outs:
            p = self.pubs[out.topic.name]
            cdr = c.serialize(out.msg, out.topic.ros_type)
            p.put(cdr)
            if self.recorder is not None:
                self.recorder.write(p.name, cdr, self.view.record_time(out))

    # -- in ----------------------------------------------------------------------------------

    @staticmethod
    def _check(attachment: bytes | None) -> None:
        try:
            Attachment.decode(attachment)
        except AttachmentError as exc:
            raise c.BadRosMessage(str(exc)) from None

    def _record_in(self, topic: T.Topic, payload: bytes) -> None:
        if self.recorder is not None:
            stamp = self.view.sim_time or 0.0
            self.recorder.write(T.qualified(self.namespace, topic.name), payload, stamp)

    def _on_goal_pose(self, key: str, payload: bytes, attachment: bytes | None) -> None:
        self._check(attachment)
        goal = self.view.on_goal_pose(payload)
        self._record_in(T.GOAL_POSE, payload)
        self._goal.put(goal)
        self.svc.log.info("%s -> %s: goal (%.3f, %.3f, theta %.3f)", key, self._goal.key,
                          goal.x, goal.y, goal.theta)

    def _on_initialpose(self, key: str, payload: bytes, attachment: bytes | None) -> None:
        self._check(attachment)
        pose = self.view.on_initialpose(payload)
        self._record_in(T.INITIALPOSE, payload)
        self._initialpose.put(pose)
        self.svc.log.info("%s -> %s: (%.3f, %.3f, theta %.3f)", key, self._initialpose.key,
                          pose.x, pose.y, pose.theta)

    # -- graph -------------------------------------------------------------------------------

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if name == self.svc.name or not valid_ros_namespace(name):
            return
        with self._mirror_lock:
            if sample.kind == zenoh.SampleKind.PUT and name not in self._mirrored:
                info = NodeInfo(self.node.domain_id, self.node.zid, self._new_id(),
                                self.namespace, name)
                self._mirrored[name] = self._lv.declare_token(info.node_token())
            elif sample.kind == zenoh.SampleKind.DELETE and name in self._mirrored:
                self._mirrored.pop(name).undeclare()

    def close(self) -> None:
        with self._mirror_lock:
            for tok in self._mirrored.values():
                tok.undeclare()
            self._mirrored.clear()
        for d in [*self._tokens, *reversed(self._declared)]:
            try:
                d.undeclare()
            except Exception:
                pass
        if self.recorder is not None:
            with self.svc.lock:
                self.recorder.close()
            self.svc.log.info("MCAP %s: %s", self.recorder.path, ", ".join(
                f"{t} {n}" for t, n in self.recorder.counts.items()))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--record-mcap", metavar="FILE.mcap", default=None,
                        help="record the ROS 2 view to a rosbag2-compatible MCAP file")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS domain id (default: [ros2] domain_id, 0)")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"record_mcap_path": args.record_mcap, "domain_id": args.domain_id}


SPEC = ServiceSpec("ros2", Ros2Config, Ros2Node, add_arguments=add_arguments,
                   overrides=overrides,
                   description="The ROS 2 view of navstack in rmw_zenoh's layout (no bridge).")
