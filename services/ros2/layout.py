"""rmw_zenoh's wire layout, as plain functions: key expressions, liveliness tokens, QoS strings,
the attachment and the GID. No Zenoh import.

The layout is the one rmw_zenoh_cpp 0.2.x writes (the ROS 2 Jazzy release, zenoh 1.x; source
files ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``, ``attachment_helpers.cpp``,
``qos.cpp``, ``rmw_publisher_data.cpp``); docs/ros2.md lists the version and what differs.

Data key of a topic (``TopicInfo``)::

    <domain_id>/<topic name without its outer slashes>/<DDS type name>/<type hash>
    0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16...

Liveliness token of an entity (``Entity``), one '/'-separated chunk each, '/' inside a chunk
mangled to '%'::

    @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS|SS|SC>/<enclave>/<namespace>/<node>
        [/<topic>/<DDS type>/<type hash>/<qos>]            (the last four for MP, MS, SS, SC)

QoS chunk (``qos_to_keyexpr``): ``reliability:durability:history,depth:deadline_s,deadline_ns:
lifespan_s,lifespan_ns:liveliness,lease_s,lease_ns``, every field left empty when it equals
rmw_zenoh's default (reliable, volatile, keep-last 42, infinite durations, automatic).

Attachment of every sample (``AttachmentData::serialize_to_zbytes``, zenoh-ext serialization,
little-endian)::

    int64 sequence_number | int64 source_timestamp (ns) | varint 16 | 16 bytes source GID

The GID of an entity is the XXH3-128 hash of its liveliness token (low 64 bits, then high 64
bits, each little-endian).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

import xxhash

ADMIN_SPACE = "@ros2_lv"
GID_SIZE = 16
DEFAULT_ENCLAVE = "/"
_ATTACHMENT = struct.Struct("<qqB")
ATTACHMENT_SIZE = _ATTACHMENT.size + GID_SIZE
"""33 bytes: two int64, the one-byte varint length 16, the GID."""


class AttachmentError(ValueError):
    """An attachment that is not rmw_zenoh's (absent, wrong length, wrong GID length)."""


class Reliability(IntEnum):
    """``rmw_qos_reliability_policy_e`` values (0 is SYSTEM_DEFAULT)."""

    RELIABLE = 1
    BEST_EFFORT = 2


class Durability(IntEnum):
    """``rmw_qos_durability_policy_e`` values."""

    TRANSIENT_LOCAL = 1
    VOLATILE = 2


class History(IntEnum):
    KEEP_LAST = 1
    KEEP_ALL = 2


@dataclass(frozen=True)
class Qos:
    """The QoS policies rmw_zenoh puts in a token; durations stay infinite (the default)."""

    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    history: History = History.KEEP_LAST
    depth: int = 10

    @property
    def transient_local(self) -> bool:
        return self.durability == Durability.TRANSIENT_LOCAL

    @property
    def best_effort(self) -> bool:
        return self.reliability == Reliability.BEST_EFFORT


RMW_ZENOH_DEFAULT = Qos(depth=42)
"""rmw_zenoh's ``QoS::default_qos()``: the reference a token's fields are elided against."""
SENSOR_DATA = Qos(Reliability.BEST_EFFORT, depth=5)
"""rclcpp's ``SensorDataQoS`` (what a LiDAR driver offers on /scan)."""
LATCHED = Qos(durability=Durability.TRANSIENT_LOCAL, depth=1)
"""Reliable, transient local, depth 1: map_server's /map and /tf_static."""


def encode_qos(qos: Qos, default: Qos = RMW_ZENOH_DEFAULT) -> str:
    """The token's QoS chunk; durations are infinite, so their fields are empty."""

    def field_(value: int, ref: int) -> str:
        return "" if value == ref else str(int(value))

    return (f"{field_(qos.reliability, default.reliability)}:"
            f"{field_(qos.durability, default.durability)}:"
            f"{field_(qos.history, default.history)},{field_(qos.depth, default.depth)}:"
            ",:,:,,")


def decode_qos(text: str, default: Qos = RMW_ZENOH_DEFAULT) -> Qos:
    """Inverse of `encode_qos` for the policies `Qos` carries (durations must be default)."""
    parts = text.split(":")
    if len(parts) != 6:
        raise ValueError(f"QoS chunk {text!r}: expected 6 ':'-separated fields")
    hist = parts[2].split(",")
    if len(hist) != 2:
        raise ValueError(f"QoS chunk {text!r}: history must be 'kind,depth'")
    return Qos(Reliability(int(parts[0])) if parts[0] else default.reliability,
               Durability(int(parts[1])) if parts[1] else default.durability,
               History(int(hist[0])) if hist[0] else default.history,
               int(hist[1]) if hist[1] else default.depth)


def dds_type_name(ros_type: str) -> str:
    """``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_`` (rosidl's DDS name)."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def mangle(name: str) -> str:
    """A name as one key chunk: every '/' becomes '%' (``/`` -> ``%``, ``/scan`` -> ``%scan``)."""
    return name.replace("/", "%")


def topic_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The data key of a topic (its fully qualified name, e.g. ``/tb3_1/scan``)."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True)
class NodeInfo:
    """Where a node's tokens live: its domain, session, id, namespace and name."""

    domain_id: int
    zid: str
    node_id: int
    namespace: str
    name: str
    enclave: str = DEFAULT_ENCLAVE

    def _prefix(self, entity_id: int, kind: str) -> str:
        return (f"{ADMIN_SPACE}/{self.domain_id}/{self.zid}/{self.node_id}/{entity_id}/{kind}/"
                f"{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.name)}")

    def node_token(self) -> str:
        """The ``NN`` token: its entity id is the node id, as rmw_zenoh declares it."""
        return self._prefix(self.node_id, "NN")

    def endpoint_token(self, entity_id: int, kind: str, topic: str, ros_type: str,
                       type_hash: str, qos: Qos) -> str:
        """An ``MP`` (publisher) or ``MS`` (subscription) token for a fully qualified topic."""
        if kind not in ("MP", "MS"):
            raise ValueError(f"endpoint kind {kind!r}: expected MP or MS")
        return (f"{self._prefix(entity_id, kind)}/{mangle(topic)}/"
                f"{mangle(dds_type_name(ros_type))}/{type_hash}/{encode_qos(qos)}")


def gid_of(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh derives from an entity's liveliness token (XXH3-128)."""
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


@dataclass(frozen=True)
class Attachment:
    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        if len(self.gid) != GID_SIZE:
            raise ValueError(f"GID must be {GID_SIZE} bytes, got {len(self.gid)}")
        return _ATTACHMENT.pack(self.sequence_number, self.source_timestamp_ns, GID_SIZE) + \
            self.gid

    @staticmethod
    def decode(raw: bytes | None) -> Attachment:
        """Parse an attachment; `AttachmentError` says what is wrong with it."""
        if raw is None:
            raise AttachmentError("no attachment (rmw_zenoh sends sequence number, source "
                                  "timestamp and GID with every sample)")
        if len(raw) != ATTACHMENT_SIZE:
            raise AttachmentError(f"attachment of {len(raw)} bytes, expected {ATTACHMENT_SIZE}")
        seq, stamp_ns, gid_len = _ATTACHMENT.unpack_from(raw)
        if gid_len != GID_SIZE:
            raise AttachmentError(f"attachment GID length {gid_len}, expected {GID_SIZE}")
        return Attachment(seq, stamp_ns, bytes(raw[_ATTACHMENT.size:]))
