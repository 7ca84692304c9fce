"""`ros2`: the ROS 2 view of navstack, in rmw_zenoh's own layout on the same Zenoh router.

ROS 2 tools running with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` against the stack's router see
the robot with no bridge and no DDS: ``ros2 node list`` / ``ros2 topic list`` (liveliness
tokens under ``@ros2_lv/``), ``ros2 topic echo /scan``, RViz2 (/map, /tf, /plan, /pose, and its
"2D Goal Pose" and "2D Pose Estimate" tools), rosbag2 and Foxglove (``--record-mcap``).

    python -m services.ros2 --connect tcp/127.0.0.1:7447 [--record-mcap run.mcap]

The pieces: `layout` (rmw_zenoh's keys, tokens, QoS strings, attachment, GID), `topics` (the
view's topics as data), `convert` (navstack <-> ROS messages, CDR through rosbags), `core` (the
view's state), `record` (the MCAP file), `node` (Zenoh), `config` (the ``[ros2]`` table).
docs/ros2.md has the formats, the versions followed and the measurements.
"""

from __future__ import annotations

import argparse
from typing import Any

from common.runtime import ServiceSpec
from services.ros2.config import Ros2Config
from services.ros2.node import Ros2Node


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
