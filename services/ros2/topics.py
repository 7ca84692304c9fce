"""The ROS 2 view as data: each topic's name, type, QoS and the navstack key it mirrors.

Names and QoS follow what the TurtleBot3 / Nav2 nodes offer on Jazzy: the LiDAR driver's
``/scan`` is SensorDataQoS (best effort, depth 5); map_server's ``/map`` and tf2's
``/tf_static`` are transient local, depth 1, so a late RViz2 still gets them; tf2's ``/tf`` has
depth 100; the rest are rclcpp's default (reliable, volatile, depth 10). ``/goal_pose`` and
``/initialpose`` are subscriptions, with the default QoS RViz2's tools publish with.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from services.ros2.layout import LATCHED, SENSOR_DATA, Qos


class Direction(StrEnum):
    OUT = "out"
    """navstack -> ROS: the view publishes it."""
    IN = "in"
    """ROS -> navstack: the view subscribes to it."""


@dataclass(frozen=True)
class Topic:
    name: str
    """Relative ROS name; the namespace, if any, goes in front (``scan`` -> ``/tb3_1/scan``)."""
    ros_type: str
    qos: Qos
    direction: Direction
    source: str
    """The navstack key (suffix after ``<ns>/``) it is made from or put on."""


CLOCK = Topic("clock", "rosgraph_msgs/msg/Clock", Qos(), Direction.OUT, "clock")
SCAN = Topic("scan", "sensor_msgs/msg/LaserScan", SENSOR_DATA, Direction.OUT, "scan")
ODOM = Topic("odom", "nav_msgs/msg/Odometry", Qos(), Direction.OUT, "odom")
TF = Topic("tf", "tf2_msgs/msg/TFMessage", Qos(depth=100), Direction.OUT, "odom, pose")
TF_STATIC = Topic("tf_static", "tf2_msgs/msg/TFMessage", LATCHED, Direction.OUT, "-")
MAP = Topic("map", "nav_msgs/msg/OccupancyGrid", LATCHED, Direction.OUT, "map")
POSE = Topic("pose", "geometry_msgs/msg/PoseWithCovarianceStamped", Qos(), Direction.OUT,
             "pose")
PLAN = Topic("plan", "nav_msgs/msg/Path", Qos(), Direction.OUT, "path")
CMD_VEL = Topic("cmd_vel", "geometry_msgs/msg/Twist", Qos(), Direction.OUT, "cmd_vel")
GOAL_POSE = Topic("goal_pose", "geometry_msgs/msg/PoseStamped", Qos(), Direction.IN, "goal")
INITIALPOSE = Topic("initialpose", "geometry_msgs/msg/PoseWithCovarianceStamped", Qos(),
                    Direction.IN, "initialpose")

TOPICS: tuple[Topic, ...] = (CLOCK, SCAN, ODOM, TF, TF_STATIC, MAP, POSE, PLAN, CMD_VEL,
                             GOAL_POSE, INITIALPOSE)
OUTPUTS = tuple(t for t in TOPICS if t.direction == Direction.OUT)
INPUTS = tuple(t for t in TOPICS if t.direction == Direction.IN)
BY_NAME = {t.name: t for t in TOPICS}


def ros_namespace(navstack_ns: str, default_ns: str) -> str:
    """The ROS namespace of a navstack namespace: ``/`` for the default one (``tb3``, so the
    topics are the plain TurtleBot3 names), ``/<ns>`` otherwise (``robot2`` -> ``/robot2``)."""
    return "/" if navstack_ns == default_ns else "/" + navstack_ns


def qualified(namespace: str, name: str) -> str:
    """``('/', 'scan')`` -> ``/scan``; ``('/robot2', 'scan')`` -> ``/robot2/scan``."""
    return f"{namespace.rstrip('/')}/{name}"
