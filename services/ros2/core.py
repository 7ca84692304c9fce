"""The ROS 2 view's state, pure: navstack messages in, ROS messages out (and back for goals).

`RosView` holds what one message needs from another: the recent odometry, so that the EKF's pose
at stamp t becomes the map -> odom transform at t (``T_map_odom = T_map_base T_odom_base^-1``,
`convert.map_to_odom`); the scan period, for ``LaserScan.scan_time``; the latest sim time, for
/initialpose stamps and for the time a message is recorded at. Every ``on_*`` returns the
`Outgoing` messages to publish, in order; nothing here touches Zenoh or a clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from common import messages as m
from services.ros2 import convert as c
from services.ros2 import topics as T
from services.ros2.config import Ros2Config

ODOM_HISTORY = 100
"""Odometry samples kept to match pose stamps: 2 s at the sim's 50 Hz."""
MATCH_MAX_DT_S = 0.05
"""A pose whose stamp is further than this from every kept odometry sample gets no map -> odom
transform (rather than one built from the wrong instant)."""


@dataclass(frozen=True)
class Outgoing:
    topic: T.Topic
    msg: Any
    stamp: float
    """Sim time the message stands for (its header stamp; the clock's for /clock)."""


class RosView:
    def __init__(self, config: Ros2Config) -> None:
        self.config = config
        self.sim_time: float | None = None
        self._odom: deque[tuple[float, c.Planar]] = deque(maxlen=ODOM_HISTORY)
        self._last_scan_stamp: float | None = None
        self._scan_period_s = 0.0
        self.static_sent = False

    # -- navstack -> ROS -------------------------------------------------------------------------

    def on_clock(self, msg: m.Clock) -> list[Outgoing]:
        self.sim_time = msg.stamp
        out = [Outgoing(T.CLOCK, c.clock(msg), msg.stamp)]
        if not self.static_sent:
            out.append(self.static_transforms(msg.stamp))
        return out

    def static_transforms(self, stamp: float) -> Outgoing:
        """/tf_static: base_footprint -> base_scan, the LiDAR above the robot's centre."""
        self.static_sent = True
        tf = c.transform_stamped(stamp, c.BASE_FRAME, c.SCAN_FRAME, c.Planar(0.0, 0.0, 0.0),
                                 z=self.config.scan_height_m)
        return Outgoing(T.TF_STATIC, c.tf_message(tf), stamp)

    def on_odom(self, msg: m.Odometry) -> list[Outgoing]:
        odom_base = c.Planar(msg.x, msg.y, msg.theta)
        self._odom.append((msg.stamp, odom_base))
        tf = c.transform_stamped(msg.stamp, c.ODOM_FRAME, c.BASE_FRAME, odom_base)
        return [Outgoing(T.ODOM, c.odometry(msg), msg.stamp),
                Outgoing(T.TF, c.tf_message(tf), msg.stamp)]

    def odom_at(self, stamp: float) -> c.Planar | None:
        """The kept odometry sample nearest in time to `stamp` (within MATCH_MAX_DT_S)."""
        best: tuple[float, c.Planar] | None = None
        for s, pose in reversed(self._odom):
            if best is None or abs(s - stamp) < abs(best[0] - stamp):
                best = (s, pose)
            if s < stamp - MATCH_MAX_DT_S:
                break
        if best is None or abs(best[0] - stamp) > MATCH_MAX_DT_S:
            return None
        return best[1]

    def on_pose(self, msg: m.PoseWithCovariance) -> list[Outgoing]:
        out = [Outgoing(T.POSE, c.pose_with_covariance(msg), msg.stamp)]
        odom_base = self.odom_at(msg.stamp)
        if odom_base is not None:
            t = c.map_to_odom(c.Planar(msg.x, msg.y, msg.theta), odom_base)
            tf = c.transform_stamped(msg.stamp, c.MAP_FRAME, c.ODOM_FRAME, t)
            out.append(Outgoing(T.TF, c.tf_message(tf), msg.stamp))
        return out

    def on_scan(self, msg: m.LaserScan) -> list[Outgoing]:
        if self._last_scan_stamp is not None and msg.stamp > self._last_scan_stamp:
            self._scan_period_s = msg.stamp - self._last_scan_stamp
        self._last_scan_stamp = msg.stamp
        return [Outgoing(T.SCAN, c.laser_scan(msg, self._scan_period_s), msg.stamp)]

    def on_map(self, msg: m.OccupancyGrid) -> list[Outgoing]:
        return [Outgoing(T.MAP, c.occupancy_grid(msg), msg.stamp)]

    def on_path(self, msg: m.Path) -> list[Outgoing]:
        return [Outgoing(T.PLAN, c.path(msg), msg.stamp)]

    def on_cmd_vel(self, msg: m.Twist) -> list[Outgoing]:
        return [Outgoing(T.CMD_VEL, c.twist(msg), msg.stamp)]

    # -- ROS -> navstack -------------------------------------------------------------------------

    def on_goal_pose(self, payload: bytes) -> m.Goal:
        return c.goal(c.deserialize(payload, T.GOAL_POSE.ros_type))

    def on_initialpose(self, payload: bytes) -> m.Pose2D:
        return c.initial_pose(c.deserialize(payload, T.INITIALPOSE.ros_type), self.sim_time)

    def record_time(self, out: Outgoing) -> float:
        """When a recording logs a message: the latest sim time (what rosbag2 with
        use_sim_time logs), else the message's own stamp."""
        return self.sim_time if self.sim_time is not None else out.stamp
