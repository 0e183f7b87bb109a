"""The ROS 2 messages a mobile base speaks, as CDR bytes: through `rosbags`' type store, which
ships the Humble, Jazzy and Kilted definitions and computes their RIHS01 type hashes (pure Python,
Apache-2.0; no hand-written CDR here). `ackermann_msgs` is not in the stores: its definitions
(ros-drivers/ackermann_msgs, unchanged since ROS 1) are registered here.

    types = Ros2Types("jazzy")
    raw = types.twist(0.4, 0.1)                        # geometry_msgs/msg/Twist, 52 bytes
    scan = types.decode(raw_scan, "sensor_msgs/msg/LaserScan")
    types.type_hash("nav_msgs/msg/Odometry")           # RIHS01_3cc9… (Humble: TypeHashNotSupported)
"""

from __future__ import annotations

from typing import Any

from ..config.site import COMMAND_TYPES, POSE_TYPES  # what a site file may name
from .ros2 import NO_TYPE_HASH

DISTROS = ("humble", "jazzy", "kilted")
TWIST, TWIST_STAMPED, ACKERMANN = COMMAND_TYPES
ODOMETRY, POSE_STAMPED, POSE_COVARIANCE = POSE_TYPES
LASER_SCAN = "sensor_msgs/msg/LaserScan"
BOOL = "std_msgs/msg/Bool"

_ACKERMANN_MSGS = {
    "ackermann_msgs/msg/AckermannDrive": (
        "float32 steering_angle\nfloat32 steering_angle_velocity\nfloat32 speed\n"
        "float32 acceleration\nfloat32 jerk\n"
    ),
    ACKERMANN: "std_msgs/Header header\nackermann_msgs/AckermannDrive drive\n",
}


class Ros2Types:
    """One distribution's message definitions: encode, decode, type hashes."""

    def __init__(self, distro: str = "jazzy"):
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        if distro not in DISTROS:
            raise ValueError(f"ROS 2 distribution must be one of {DISTROS}, got {distro!r}")
        self.distro = distro
        self.store = get_typestore(getattr(Stores, f"ROS2_{distro.upper()}"))
        for name, text in _ACKERMANN_MSGS.items():
            self.store.register(get_types_from_msg(text, name))
        t = self.store.types
        self._Time, self._Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self._Vector3, self._Twist = t["geometry_msgs/msg/Vector3"], t[TWIST]

    def type_hash(self, name: str) -> str:
        """The RIHS01 hash rmw_zenoh puts in the key (Humble's rmw_zenoh has none)."""
        return NO_TYPE_HASH if self.distro == "humble" else self.store.hash_rihs01(name)

    def encode(self, msg: Any, name: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, name))

    def decode(self, raw: bytes, name: str) -> Any:
        """The message; ValueError for bytes that are not one (never a guessed message)."""
        try:
            return self.store.deserialize_cdr(bytes(raw), name)
        except Exception as err:  # rosbags raises several kinds for truncated or foreign bytes
            raise ValueError(f"not a {name}: {type(err).__name__}: {err}") from None

    # --- what the driver sends ------------------------------------------------------------------
    def header(self, stamp_ns: int, frame_id: str) -> Any:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self._Header(stamp=self._Time(sec=sec, nanosec=nanosec), frame_id=frame_id)

    def twist(self, v: float, omega: float) -> Any:
        vec = self._Vector3
        return self._Twist(linear=vec(x=float(v), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0,
                           z=float(omega)))  # fmt: skip

    def command(self, kind: str, v: float, omega: float, steer: float, stamp_ns: int,
                frame_id: str = "base_link") -> bytes:  # fmt: skip
        """The velocity command in the base's message type: Twist, TwistStamped or (an
        Ackermann car) AckermannDriveStamped with the steering angle."""
        if kind == TWIST:
            return self.encode(self.twist(v, omega), TWIST)
        if kind == TWIST_STAMPED:
            msg = self.store.types[TWIST_STAMPED](
                header=self.header(stamp_ns, frame_id), twist=self.twist(v, omega)
            )
            return self.encode(msg, TWIST_STAMPED)
        if kind == ACKERMANN:
            drive = self.store.types["ackermann_msgs/msg/AckermannDrive"](
                steering_angle=float(steer), steering_angle_velocity=0.0, speed=float(v),
                acceleration=0.0, jerk=0.0,
            )  # fmt: skip
            msg = self.store.types[ACKERMANN](header=self.header(stamp_ns, frame_id), drive=drive)
            return self.encode(msg, ACKERMANN)
        raise ValueError(f"command type must be one of {COMMAND_TYPES}, got {kind!r}")
