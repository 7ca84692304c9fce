"""navstack messages <-> ROS 2 messages (rosbags' Jazzy typestore), and their CDR.

Conventions (REP 103 / REP 105): x forward, y left, yaw counter-clockwise; frames ``map`` (the
EKF's), ``odom`` (the wheel odometry's) and ``base_footprint`` (the robot on the floor), the
LiDAR in ``base_scan`` as on the TurtleBot3. A planar pose (x, y, theta) becomes the 3-D pose
(x, y, 0) with the quaternion of a rotation theta about z::

    q = (x, y, z, w) = (0, 0, sin(theta/2), cos(theta/2))
    theta = atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))                (any unit quaternion)

The EKF's 3x3 covariance over (x, y, theta) fills the 6x6 ROS covariance over (x, y, z, roll,
pitch, yaw) at rows/columns 0, 1 and 5; the rest stays zero.

Stamps are sim time (``<ns>/clock``), the ROS time a ``use_sim_time`` node sees:
``sec = floor(t)``, ``nanosec = round((t - sec) 1e9)``.

CDR comes from rosbags' serializer (little-endian, with the 4-byte encapsulation header
``00 01 00 00``), so no byte of it is written by hand here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from common import messages as m

MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_footprint"
SCAN_FRAME = "base_scan"
COV3_INDEX = (0, 1, 5)
"""Where x, y, theta sit among ROS's (x, y, z, roll, pitch, yaw)."""
MAX_INBOUND_BYTES = 64 * 1024
"""A PoseStamped is about 80 bytes and a PoseWithCovarianceStamped about 380; anything larger on
/goal_pose or /initialpose is dropped before decoding."""
GOAL_FRAMES = ("", MAP_FRAME)
"""Frames a /goal_pose or /initialpose may be in: the map (RViz2's fixed frame) or unset."""


class BadRosMessage(m.MessageError):
    """A ROS payload that does not decode, or decodes into something navstack cannot use."""


@cache
def typestore() -> Typestore:
    """The ROS 2 Jazzy message definitions rosbags ships (one instance per process)."""
    return get_typestore(Stores.ROS2_JAZZY)


@cache
def type_hash(ros_type: str) -> str:
    """The RIHS01 type hash (REP 2011) rosbags computes from the Jazzy definition."""
    return typestore().hash_rihs01(ros_type)


@cache
def message_definition(ros_type: str) -> str:
    """The full ``.msg`` text with its dependencies, as rosbag2 stores it in a bag's schema."""
    text, _md5 = typestore().generate_msgdef(ros_type, ros_version=2)
    return text


def serialize(msg: Any, ros_type: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, ros_type))


def deserialize(payload: bytes, ros_type: str) -> Any:
    """Decode a CDR payload; any problem becomes a `BadRosMessage` naming the type."""
    if len(payload) > MAX_INBOUND_BYTES:
        raise BadRosMessage(f"{ros_type}: {len(payload)} bytes, more than the "
                            f"{MAX_INBOUND_BYTES} allowed")
    if len(payload) < 4 or payload[0] != 0 or payload[1] not in (0, 1):
        raise BadRosMessage(f"{ros_type}: no CDR encapsulation header")
    try:
        return typestore().deserialize_cdr(payload, ros_type)
    except Exception as exc:  # truncated, overlong, bad string: rosbags raises many kinds
        raise BadRosMessage(f"{ros_type}: CDR does not decode ({type(exc).__name__}: "
                            f"{exc})") from None


def _t(name: str) -> Any:
    return typestore().types[name]


# -- small pieces ------------------------------------------------------------------------------


def ros_time(stamp_s: float) -> Any:
    sec = math.floor(stamp_s)
    nanosec = round((stamp_s - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return _t("builtin_interfaces/msg/Time")(sec=int(sec), nanosec=int(nanosec))


def seconds(time_msg: Any) -> float:
    return float(time_msg.sec) + float(time_msg.nanosec) * 1e-9


def header(stamp_s: float, frame_id: str) -> Any:
    return _t("std_msgs/msg/Header")(stamp=ros_time(stamp_s), frame_id=frame_id)


def quaternion(theta: float) -> Any:
    return _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(theta / 2.0),
                                              w=math.cos(theta / 2.0))


def yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose3(x: float, y: float, theta: float) -> Any:
    point = _t("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0)
    return _t("geometry_msgs/msg/Pose")(position=point, orientation=quaternion(theta))


def vector3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _t("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def cov6(cov3: np.ndarray) -> np.ndarray:
    out = np.zeros((6, 6), dtype=np.float64)
    out[np.ix_(COV3_INDEX, COV3_INDEX)] = cov3
    return out.reshape(36)


def cov3(cov36: np.ndarray) -> np.ndarray:
    return np.asarray(cov36, dtype=np.float64).reshape(6, 6)[np.ix_(COV3_INDEX, COV3_INDEX)]


# -- planar transforms -------------------------------------------------------------------------


@dataclass(frozen=True)
class Planar:
    """A planar rigid transform (x, y, theta): p_parent = R(theta) p_child + (x, y)."""

    x: float
    y: float
    theta: float

    def compose(self, other: Planar) -> Planar:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Planar(self.x + c * other.x - s * other.y, self.y + s * other.x + c * other.y,
                      _wrap(self.theta + other.theta))

    def inverse(self) -> Planar:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Planar(-c * self.x - s * self.y, s * self.x - c * self.y, _wrap(-self.theta))


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def map_to_odom(map_base: Planar, odom_base: Planar) -> Planar:
    """T_map_odom = T_map_base T_odom_base^-1: the transform that places the odometry frame in
    the map so that map -> odom -> base_footprint lands on the EKF's pose."""
    return map_base.compose(odom_base.inverse())


def transform_stamped(stamp_s: float, parent: str, child: str, t: Planar, z: float = 0.0) -> Any:
    tr = _t("geometry_msgs/msg/Transform")(translation=vector3(t.x, t.y, z),
                                           rotation=quaternion(t.theta))
    return _t("geometry_msgs/msg/TransformStamped")(header=header(stamp_s, parent),
                                                    child_frame_id=child, transform=tr)


def tf_message(*transforms: Any) -> Any:
    return _t("tf2_msgs/msg/TFMessage")(transforms=list(transforms))


# -- navstack -> ROS ---------------------------------------------------------------------------


def clock(msg: m.Clock) -> Any:
    return _t("rosgraph_msgs/msg/Clock")(clock=ros_time(msg.stamp))


def odometry(msg: m.Odometry) -> Any:
    zeros = np.zeros(36, dtype=np.float64)
    pose = _t("geometry_msgs/msg/PoseWithCovariance")(pose=pose3(msg.x, msg.y, msg.theta),
                                                      covariance=zeros)
    twist = _t("geometry_msgs/msg/Twist")(linear=vector3(msg.v), angular=vector3(z=msg.w))
    twist_cov = _t("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=zeros.copy())
    return _t("nav_msgs/msg/Odometry")(header=header(msg.stamp, ODOM_FRAME),
                                       child_frame_id=BASE_FRAME, pose=pose, twist=twist_cov)


def pose_with_covariance(msg: m.PoseWithCovariance) -> Any:
    pwc = _t("geometry_msgs/msg/PoseWithCovariance")(pose=pose3(msg.x, msg.y, msg.theta),
                                                     covariance=cov6(msg.cov))
    return _t("geometry_msgs/msg/PoseWithCovarianceStamped")(header=header(msg.stamp, MAP_FRAME),
                                                             pose=pwc)


def laser_scan(msg: m.LaserScan, scan_time_s: float = 0.0) -> Any:
    n = len(msg.ranges)
    return _t("sensor_msgs/msg/LaserScan")(
        header=header(msg.stamp, SCAN_FRAME), angle_min=float(msg.angle_min),
        angle_max=float(msg.angle_min + msg.angle_increment * max(n - 1, 0)),
        angle_increment=float(msg.angle_increment), time_increment=0.0,
        scan_time=float(scan_time_s), range_min=float(msg.range_min),
        range_max=float(msg.range_max), ranges=np.asarray(msg.ranges, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32))


def occupancy_grid(msg: m.OccupancyGrid) -> Any:
    """Same layout both sides: row-major from cell (0, 0) at the origin, -1 unknown, 0..100."""
    info = _t("nav_msgs/msg/MapMetaData")(
        map_load_time=ros_time(msg.stamp), resolution=float(msg.resolution),
        width=int(msg.width), height=int(msg.height),
        origin=pose3(msg.origin_x, msg.origin_y, 0.0))
    data = np.ascontiguousarray(msg.data, dtype=np.int8).reshape(-1)
    return _t("nav_msgs/msg/OccupancyGrid")(header=header(msg.stamp, MAP_FRAME), info=info,
                                            data=data)


def path_headings(points: np.ndarray, goal_theta: float | None) -> list[float]:
    """The heading at each path point: towards the next one; at the end the goal's heading
    (or the last segment's, when the goal leaves it free), as Nav2's planners orient poses."""
    n = len(points)
    if n == 0:
        return []
    d = np.diff(points, axis=0)
    seg = [math.atan2(float(dy), float(dx)) for dx, dy in d]
    last = goal_theta if goal_theta is not None else (seg[-1] if seg else 0.0)
    return [*seg, last]


def path(msg: m.Path) -> Any:
    hdr = header(msg.stamp, MAP_FRAME)
    stamped = _t("geometry_msgs/msg/PoseStamped")
    poses = [stamped(header=hdr, pose=pose3(float(x), float(y), th))
             for (x, y), th in zip(msg.poses, path_headings(msg.poses, msg.goal_theta))]
    return _t("nav_msgs/msg/Path")(header=hdr, poses=poses)


def twist(msg: m.Twist) -> Any:
    return _t("geometry_msgs/msg/Twist")(linear=vector3(msg.v), angular=vector3(z=msg.w))


# -- ROS -> navstack ---------------------------------------------------------------------------


def _planar_pose(pose: Any, frame_id: str, what: str) -> tuple[float, float, float]:
    if frame_id not in GOAL_FRAMES:
        raise BadRosMessage(f"{what} in frame {frame_id!r}: only {MAP_FRAME!r} is supported "
                            "(set RViz2's fixed frame to map)")
    p, q = pose.position, pose.orientation
    values = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise BadRosMessage(f"{what}: NaN or infinite coordinates")
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if norm < 1e-6:
        raise BadRosMessage(f"{what}: zero quaternion")
    if max(abs(p.x), abs(p.y)) > 1e6:
        raise BadRosMessage(f"{what}: coordinates beyond 1e6 m")
    return float(p.x), float(p.y), yaw(q)


def goal(msg: Any) -> m.Goal:
    """RViz2's "2D Goal Pose" (geometry_msgs/PoseStamped in map) -> a Goal with that heading."""
    x, y, theta = _planar_pose(msg.pose, msg.header.frame_id, "goal_pose")
    return m.Goal(x=x, y=y, theta=theta)


def initial_pose(msg: Any, stamp_s: float | None) -> m.Pose2D:
    """RViz2's "2D Pose Estimate" -> the Pose2D that re-initialises the EKF, stamped with the
    latest sim time (the header's stamp when no clock was seen yet)."""
    x, y, theta = _planar_pose(msg.pose.pose, msg.header.frame_id, "initialpose")
    stamp = seconds(msg.header.stamp) if stamp_s is None else stamp_s
    return m.Pose2D(stamp=stamp, x=x, y=y, theta=theta)
