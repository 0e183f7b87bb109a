"""ROS 2's wire facts, pinned without our encoder: CDR bytes against an independent `struct`
encoding, the RIHS01 type hashes against the values real ROS 2 prints (`ros2 topic info -v`),
rmw_zenoh's key expressions, attachment and graph tokens against its documented form."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from shared.transport import ros2
from shared.transport.ros2_types import (
    ACKERMANN,
    LASER_SCAN,
    ODOMETRY,
    TWIST,
    TWIST_STAMPED,
    Ros2Types,
)

# What `ros2 topic info -v` prints for these types on Jazzy and Kilted (docs/ros2.md).
HASHES = {
    TWIST: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    TWIST_STAMPED: "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    LASER_SCAN: "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    ODOMETRY: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}


class Cdr:
    """A little-endian XCDR1 writer, written from the spec for these tests (alignment relative
    to the first byte after the 4-byte encapsulation header)."""

    def __init__(self) -> None:
        self.data = bytearray()

    def _align(self, n: int) -> None:
        self.data += b"\0" * (-len(self.data) % n)

    def put(self, fmt: str, *values) -> Cdr:
        self._align(struct.calcsize(fmt[-1]))
        self.data += struct.pack("<" + fmt, *values)
        return self

    def string(self, text: str) -> Cdr:
        raw = text.encode() + b"\0"
        return self.put("I", len(raw))._raw(raw)

    def _raw(self, raw: bytes) -> Cdr:
        self.data += raw
        return self

    def bytes(self) -> bytes:
        return b"\x00\x01\x00\x00" + bytes(self.data)


@pytest.mark.parametrize("distro", ["jazzy", "kilted"])
def test_type_hashes_are_the_ones_ros2_prints(distro):
    types = Ros2Types(distro)
    for name, want in HASHES.items():
        assert types.type_hash(name) == want, name
    assert Ros2Types("humble").type_hash(TWIST) == ros2.NO_TYPE_HASH


def test_twist_is_52_bytes_of_six_doubles():
    raw = Ros2Types().command(TWIST, 0.5, -0.25, 0.0, 0)
    assert raw == b"\x00\x01\x00\x00" + struct.pack("<6d", 0.5, 0, 0, 0, 0, -0.25)
    assert len(raw) == 52


def test_twist_stamped_and_ackermann_carry_a_header():
    types = Ros2Types()
    raw = types.command(TWIST_STAMPED, 0.5, 0.1, 0.0, 2_000_000_007, "base_link")
    want = Cdr().put("iI", 2, 7).string("base_link").put("6d", 0.5, 0, 0, 0, 0, 0.1)
    assert raw == want.bytes()
    raw = types.command(ACKERMANN, 0.4, 0.0, -0.2, 5, "base_link")
    want = Cdr().put("iI", 0, 5).string("base_link").put("5f", -0.2, 0.0, 0.4, 0.0, 0.0)
    assert raw == want.bytes()


def test_laser_scan_and_odometry_decode_independent_bytes():
    types = Ros2Types()
    ranges = np.array([1.0, np.inf, 0.25], np.float32)
    scan = Cdr().put("iI", 3, 500).string("laser").put("7f", -1.5, 1.5, 1.5, 0, 0.1, 0.1, 12)
    scan.put("I", 3).put("3f", *ranges).put("I", 0)
    msg = types.decode(scan.bytes(), LASER_SCAN)
    assert (msg.header.stamp.sec, msg.header.frame_id, msg.angle_increment) == (3, "laser", 1.5)
    np.testing.assert_array_equal(msg.ranges, ranges)
    assert types.encode(msg, LASER_SCAN) == scan.bytes()
    odom = Cdr().put("iI", 1, 0).string("odom").string("base_link")
    odom.put("7d", 2.0, -1.0, 0.0, 0.0, 0.0, 0.38268343, 0.92387953).put("36d", *[0.0] * 36)
    odom.put("6d", 0.3, 0, 0, 0, 0, 0.2).put("36d", *[0.0] * 36)
    msg = types.decode(odom.bytes(), ODOMETRY)
    assert msg.child_frame_id == "base_link" and msg.pose.pose.position.x == 2.0
    assert msg.twist.twist.linear.x == 0.3 and msg.twist.twist.angular.z == 0.2
    assert len(odom.bytes()) == 724


def test_garbage_is_refused_not_guessed():
    types = Ros2Types()
    with pytest.raises(ValueError, match="not a sensor_msgs/msg/LaserScan"):
        types.decode(b"\x00\x01\x00\x00\xff\xff", LASER_SCAN)


def test_rmw_zenoh_data_keys():
    key = ros2.data_key("rmw_zenoh", "/robot1/cmd_vel", TWIST, HASHES[TWIST], domain=0)
    assert key == f"0/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/{HASHES[TWIST]}"
    assert ros2.data_key("rmw_zenoh", "/scan", LASER_SCAN, "", domain=7).startswith(
        "7/scan/sensor_msgs::msg::dds_::LaserScan_/TypeHashNotSupported"
    )
    assert ros2.data_key("ros2dds", "/cmd_vel") == "cmd_vel"
    assert ros2.data_key("ros2dds", "/cmd_vel", namespace="/bot1") == "bot1/cmd_vel"
    for bad in ("", "/", "a//b", "scan*"):
        with pytest.raises(ValueError):
            ros2.data_key("rmw_zenoh", bad, TWIST)
    assert ros2.ros_type(ros2.dds_type(ODOMETRY)) == ODOMETRY


def test_the_attachment_is_33_bytes_seq_time_and_gid():
    gid = bytes(range(16))
    raw = ros2.attachment(7, 1_700_000_000_123_456_789, gid)
    stamp = struct.pack("<q", 1_700_000_000_123_456_789)
    assert raw == struct.pack("<q", 7) + stamp + b"\x10" + gid
    assert ros2.parse_attachment(raw) == ros2.Attachment(7, 1_700_000_000_123_456_789, gid)
    assert ros2.parse_attachment(None) is None and ros2.parse_attachment(raw[:-1]) is None
    assert ros2.parse_attachment(raw[:16] + b"\x0f" + gid) is None


def test_graph_tokens_round_trip_in_rmw_zenohs_form():
    pub = ros2.Entity(0, "aa11", 3, 10, "MS", "/", "/", "srrl_driver", "/cmd_vel", TWIST,
                      HASHES[TWIST], ros2.QOS_RELIABLE)  # fmt: skip
    token = pub.token()
    assert token == (
        "@ros2_lv/0/aa11/3/10/MS/%/%/srrl_driver/%cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        f"{HASHES[TWIST]}/::,10:,:,:,,"
    )
    parsed = ros2.parse_token(token)
    assert parsed == ros2.Entity(0, "aa11", 3, 10, "MS", "", "", "srrl_driver", "/cmd_vel",
                                 TWIST, HASHES[TWIST], "::,10:,:,:,,")  # fmt: skip
    node = ros2.Entity(0, "aa11", 3, 3, "NN", "/", "/robot1", "srrl_driver")
    assert node.token() == "@ros2_lv/0/aa11/3/3/NN/%/%robot1/srrl_driver"
    assert ros2.parse_token(node.token()).namespace == "/robot1"
    scan = ros2.parse_token(
        "@ros2_lv/0/bb/1/2/MP/%/%robot1/lidar/%robot1%scan/sensor_msgs::msg::dds_::LaserScan_/"
        f"{HASHES[LASER_SCAN]}/2::,1:,:,:,,"
    )
    assert (scan.topic, scan.type_name, scan.kind) == ("/robot1/scan", LASER_SCAN, "MP")
    for other in ("@ros2_lv/0/bb/1/2/SS/%/%/n/%srv/x::srv::dds_::Y_/h/q", "srrl/alive/x", "a/b"):
        assert ros2.parse_token(other) is None
    assert ros2.graph_key(0) == "@ros2_lv/0/**"
