"""rmw_zenoh's layout (services/ros2/layout.py) against published values and against parsers
written by others: zenoh-ext's own deserializer for the attachment, zenoh-ros2-sdk's QoS and
attachment parsers."""

from __future__ import annotations

import pytest
import zenoh
from zenoh.ext import Int64, UInt8, z_deserialize

from services.ros2 import convert as c
from services.ros2 import layout as L
from services.ros2 import topics as T

# The Jazzy hashes of two common types as they appear in published rmw_zenoh keys (the
# /chatter and /cmd_vel examples of rmw_zenoh users' code and docs).
KNOWN_HASHES = {
    "std_msgs/msg/String":
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "geometry_msgs/msg/Twist":
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
}


@pytest.mark.parametrize("ros_type", sorted(KNOWN_HASHES))
def test_rosbags_type_hash_matches_the_published_one(ros_type):
    assert c.type_hash(ros_type) == KNOWN_HASHES[ros_type]


def test_every_topic_type_has_a_rihs01_hash():
    for t in T.TOPICS:
        h = c.type_hash(t.ros_type)
        assert h.startswith("RIHS01_") and len(h) == 7 + 64
        int(h[7:], 16)


def test_topic_key_is_rmw_zenohs():
    key = L.topic_key(0, "/cmd_vel", "geometry_msgs/msg/Twist",
                      c.type_hash("geometry_msgs/msg/Twist"))
    assert key == ("0/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
                   "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a")
    assert L.topic_key(7, "/robot2/scan", "sensor_msgs/msg/LaserScan", "RIHS01_x") == \
        "7/robot2/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_x"


def test_tokens_have_rmw_zenohs_chunks():
    node = L.NodeInfo(0, "aabbccdd", 3, "/", "navstack")
    assert node.node_token() == "@ros2_lv/0/aabbccdd/3/3/NN/%/%/navstack"
    tok = node.endpoint_token(5, "MP", "/scan", "sensor_msgs/msg/LaserScan", "RIHS01_ab",
                              L.SENSOR_DATA)
    assert tok == ("@ros2_lv/0/aabbccdd/3/5/MP/%/%/navstack/%scan/"
                   "sensor_msgs::msg::dds_::LaserScan_/RIHS01_ab/2::,5:,:,:,,")
    parts = tok.split("/")
    assert len(parts) == 13 and all(parts)  # what rmw_zenoh's Entity::make requires
    ns = L.NodeInfo(0, "aabbccdd", 0, "/robot2", "navstack")
    assert ns.node_token().endswith("/NN/%/%robot2/navstack")
    with pytest.raises(ValueError):
        node.endpoint_token(1, "SS", "/x", "std_msgs/msg/String", "h", L.Qos())


@pytest.mark.parametrize("qos, text", [
    (L.Qos(), "::,10:,:,:,,"),                               # rclcpp's default QoS(10)
    (L.SENSOR_DATA, "2::,5:,:,:,,"),
    (L.LATCHED, ":1:,1:,:,:,,"),
    (L.RMW_ZENOH_DEFAULT, "::,:,:,:,,"),
    (L.Qos(history=L.History.KEEP_ALL, depth=42), "::2,:,:,:,,"),
])
def test_qos_chunk(qos, text):
    assert L.encode_qos(qos) == text
    assert L.decode_qos(text) == qos


def test_qos_chunk_parses_in_zenoh_ros2_sdk():
    from zenoh_ros2_sdk.qos import QosDurability, QosProfile, QosReliability

    p = QosProfile.decode(L.encode_qos(L.SENSOR_DATA))
    assert p.reliability == QosReliability.BEST_EFFORT and p.history_depth == 5
    p = QosProfile.decode(L.encode_qos(L.LATCHED))
    assert p.durability == QosDurability.TRANSIENT_LOCAL and p.history_depth == 1


def test_attachment_is_zenoh_ext_serialization_of_two_int64_and_16_bytes():
    gid = bytes(range(16))
    raw = L.Attachment(42, 1_700_000_000_123_456_789, gid).encode()
    assert len(raw) == L.ATTACHMENT_SIZE == 33
    seq, stamp, got = z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(raw))
    assert (seq, stamp, bytes(got)) == (42, 1_700_000_000_123_456_789, gid)
    back = L.Attachment.decode(raw)
    assert (back.sequence_number, back.source_timestamp_ns, back.gid) == (
        42, 1_700_000_000_123_456_789, gid)


def test_attachment_parses_in_zenoh_ros2_sdk_and_back():
    from zenoh_ros2_sdk.attachment import Attachment as SdkAttachment

    gid = bytes(range(100, 116))
    sdk = SdkAttachment.from_bytes(L.Attachment(7, 99, gid).encode())
    assert (sdk.sequence_id, sdk.timestamp_ns, sdk.gid) == (7, 99, gid)
    ours = L.Attachment.decode(SdkAttachment(sequence_id=8, timestamp_ns=5, gid=gid).to_bytes())
    assert (ours.sequence_number, ours.source_timestamp_ns, ours.gid) == (8, 5, gid)


@pytest.mark.parametrize("raw, problem", [
    (None, "no attachment"),
    (b"", "0 bytes"),
    (b"\x01" * 32, "32 bytes"),
    (b"\x01" * 34, "34 bytes"),
    (b"\x00" * 16 + b"\x0f" + b"\x00" * 16, "GID length 15"),
])
def test_bad_attachments_raise_a_named_error(raw, problem):
    with pytest.raises(L.AttachmentError, match=problem):
        L.Attachment.decode(raw)


def test_gid_is_the_xxh3_128_of_the_token_little_endian_halves():
    import xxhash

    tok = "@ros2_lv/0/aabbccdd/0/0/NN/%/%/navstack"
    h = xxhash.xxh3_128(tok.encode())
    low, high = h.intdigest() & ((1 << 64) - 1), h.intdigest() >> 64
    assert L.gid_of(tok) == low.to_bytes(8, "little") + high.to_bytes(8, "little")
    assert L.gid_of(tok) != L.gid_of(tok + "x")


def test_namespaces():
    assert T.ros_namespace("tb3", "tb3") == "/"
    assert T.ros_namespace("robot2", "tb3") == "/robot2"
    assert T.qualified("/", "scan") == "/scan"
    assert T.qualified("/robot2", "scan") == "/robot2/scan"
    assert L.dds_type_name("nav_msgs/msg/OccupancyGrid") == "nav_msgs::msg::dds_::OccupancyGrid_"
