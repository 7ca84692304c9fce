"""Configuration of the ros2 service: the ``[ros2]`` table of a stack profile."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from common.config import require

MAX_DOMAIN_ID = 232
"""The largest ROS_DOMAIN_ID ROS 2 accepts (REP 2004's range for DDS; rmw_zenoh follows it)."""
_ROS_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Ros2Config:
    domain_id: int = 0
    """The ROS domain (``ROS_DOMAIN_ID`` of the ROS 2 tools): the first chunk of every key."""
    node_name: str = "navstack"
    """The ROS node that owns every topic of the view (``ros2 node list`` shows it)."""
    mirror_nodes: bool = True
    """Also show each running navstack service as a ROS node of its name (``/sim``,
    ``/localization``, ...), for as long as its ``<ns>/alive/<name>`` token is up."""
    scan_height_m: float = 0.17
    """Height of the LiDAR (``base_scan``) above ``base_footprint`` on the /tf_static transform;
    0.17 m on a TurtleBot3 Burger (its URDF), straight above the wheel axle centre as the sim
    puts it."""
    record_mcap_path: str = ""
    """Write every message of the view to this rosbag2-compatible MCAP file (``--record-mcap``)."""
    mcap_chunk_bytes: int = 1 << 20
    """MCAP chunk size: bigger chunks compress better, smaller ones lose less on a crash."""

    def __post_init__(self) -> None:
        require(isinstance(self.domain_id, int) and 0 <= self.domain_id <= MAX_DOMAIN_ID,
                "ros2.domain_id", f"must be 0..{MAX_DOMAIN_ID}, got {self.domain_id}")
        require(bool(_ROS_NAME.match(self.node_name)), "ros2.node_name",
                f"must be a ROS node name (letters, digits, _), got {self.node_name!r}")
        require(math.isfinite(self.scan_height_m) and abs(self.scan_height_m) < 10.0,
                "ros2.scan_height_m", f"must be a finite height below 10 m, "
                f"got {self.scan_height_m}")
        require(self.mcap_chunk_bytes >= 4096, "ros2.mcap_chunk_bytes",
                f"must be >= 4096, got {self.mcap_chunk_bytes}")


def valid_ros_namespace(ns: str) -> bool:
    """Whether a navstack namespace is also a ROS namespace (chunks of letters, digits, _)."""
    return all(_ROS_NAME.match(chunk) for chunk in ns.split("/"))
