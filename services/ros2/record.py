"""A rosbag2-compatible MCAP recording of the ROS 2 view (``--record-mcap FILE.mcap``).

The file is what rosbag2's MCAP storage plugin writes on Jazzy, so ``ros2 bag play FILE.mcap``,
``ros2 bag info`` and Foxglove open it: profile ``ros2``; one schema per type, named
``pkg/msg/Type``, encoding ``ros2msg``, whose data is the ``.msg`` text with its dependencies
(``MSG: pkg/Type`` sections, rosbags' `generate_msgdef`); one channel per topic, encoding
``cdr``, with the metadata rosbag2 reads back: ``offered_qos_profiles`` (YAML, so a replayed
/map and /tf_static stay transient local) and ``topic_type_hash``. Messages carry the CDR bytes
published on Zenoh, logged at sim time (nanoseconds), as ``ros2 bag record --use-sim-time`` logs.
"""

from __future__ import annotations

from typing import BinaryIO

from mcap.writer import CompressionType, Writer

from services.ros2 import convert as c
from services.ros2.layout import Qos

INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
"""RMW_DURATION_INFINITE as rosbag2 (Jazzy) writes it in offered_qos_profiles."""


def qos_yaml(qos: Qos) -> str:
    """rosbag2's offered_qos_profiles for one publisher: a YAML list of one profile."""
    inf = f"\n    sec: {INFINITE_SEC}\n    nsec: {INFINITE_NSEC}"
    return (f"- history: {int(qos.history)}\n  depth: {qos.depth}\n"
            f"  reliability: {int(qos.reliability)}\n  durability: {int(qos.durability)}\n"
            f"  deadline:{inf}\n  lifespan:{inf}\n  liveliness: 1\n"
            f"  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false\n")


def to_ns(stamp_s: float) -> int:
    return max(0, round(stamp_s * 1e9))


class McapRecorder:
    """Append CDR messages per topic; `close` writes the summary (without it, the file still
    holds every finished chunk, but readers need the summary to seek)."""

    def __init__(self, path: str, chunk_bytes: int = 1 << 20) -> None:
        self.path = path
        self._fh: BinaryIO = open(path, "wb")
        self._writer = Writer(self._fh, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="navstack ros2 view")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, int]] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, ros_type: str, qos: Qos) -> None:
        if topic in self._channels:
            return
        if ros_type not in self._schemas:
            self._schemas[ros_type] = self._writer.register_schema(
                name=ros_type, encoding="ros2msg", data=c.message_definition(ros_type).encode())
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[ros_type],
            metadata={"offered_qos_profiles": qos_yaml(qos),
                      "topic_type_hash": c.type_hash(ros_type)})
        self._channels[topic] = (channel, 0)
        self.counts[topic] = 0

    def write(self, topic: str, cdr: bytes, stamp_s: float) -> None:
        if self.closed:
            return
        channel, seq = self._channels[topic]
        t = to_ns(stamp_s)
        self._writer.add_message(channel, log_time=t, data=cdr, publish_time=t, sequence=seq)
        self._channels[topic] = (channel, seq + 1)
        self.counts[topic] += 1

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._fh.close()
