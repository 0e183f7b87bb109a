"""A robot's site file: how to reach its ROS 2 graph, which topics it speaks, where the corridor
lies in its pose's frame, the lidar's mounting, the platform's limits, the safety margins.
YAML, validated once (unknown keys and bad values are named); defaults are the paper's world.

    ros2:
      connect: tcp/192.168.1.20:7447   # the robot's Zenoh router (rmw_zenoh's default port)
      backend: rmw_zenoh               # or ros2dds (zenoh-bridge-ros2dds)
      domain_id: 0
      scan: /scan
      pose: /odom
      cmd_vel: /cmd_vel
    bay:
      frame_origin: [0.0, 0.0, 0.0]    # the corridor frame's origin (x, y, yaw) in the pose's frame
      bay_x: -10.0                     # g: the bay's left edge, fixed on a real site
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from ..env.config import one_line
from .names import NAME_RULE, is_name
from .settings import ConfigError, read_yaml


def _three(value: Any) -> Any:
    """x, y, yaw: a list or tuple of exactly 3 (pydantic's own error said `.2: Field required`)."""
    if isinstance(value, list | tuple) and len(value) != 3:
        raise ValueError(f"needs 3 numbers (x, y, yaw), got {len(value)}: {list(value)}")
    return value


Triple = Annotated[tuple[float, float, float], BeforeValidator(_three)]
AUTO = "auto"
# The pose and command messages the driver speaks (shared/transport/ros2_types.py encodes them).
POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
)
COMMAND_TYPES = (
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "ackermann_msgs/msg/AckermannDriveStamped",
)


def full_type(name: str, choices: tuple[str, ...]) -> str:
    """`Twist` or `geometry_msgs/msg/Twist` → the full name, one of `choices`."""
    for choice in choices:
        if name in (choice, choice.rsplit("/", 1)[-1]):
            return choice
    raise ValueError(f"type {name!r} is none of {', '.join(choices)}")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Ros2Section(_Section):
    connect: str = Field("tcp/127.0.0.1:7447", description="the robot's Zenoh router")
    backend: Literal["rmw_zenoh", "ros2dds"] = Field("rmw_zenoh", description="wire convention")
    distro: Literal["humble", "jazzy", "kilted"] = Field("jazzy", description="message defs")
    domain_id: int = Field(0, ge=0, le=232, description="ROS_DOMAIN_ID (rmw_zenoh keys)")
    namespace: str = Field("", description="ros2dds: the bridge's namespace; else the node's")
    node: str = Field("srrl_driver", description="the driver's node name in the robot's graph")
    scan: str = Field("/scan", description="sensor_msgs/LaserScan")
    pose: str = Field("/odom", description="Odometry, PoseStamped or PoseWithCovarianceStamped")
    pose_type: str = Field(AUTO, description="auto: from the robot's graph; or pkg/msg/Type")
    speed: str | None = Field(None, description="an Odometry topic for the speed (else pose's)")
    cmd_vel: str = Field("/cmd_vel", description="the base's velocity command")
    cmd_type: str = Field(AUTO, description="auto: from the graph; Twist, TwistStamped, Ackermann")
    bumper: str | None = Field(None, description="std_msgs/Bool: a contact is a collision")
    frame_id: str = Field("base_link", description="frame of stamped commands")

    @field_validator("connect")
    @classmethod
    def _endpoint(cls, v: str) -> str:
        if "/" not in v or ":" not in v:
            raise ValueError(f"an endpoint like tcp/HOST:7447, got {v!r}")
        return v

    @field_validator("scan", "pose", "speed", "cmd_vel", "bumper")
    @classmethod
    def _topic(cls, v: str | None) -> str | None:
        # the robot's graph and rmw_zenoh's keys name topics in full: `cmd_vel` matched nothing
        # there, so the driver fell back to the default types and published where nobody listens
        if v is not None and not (v.startswith("/") and len(v) > 1 and "//" not in v):
            raise ValueError("a topic's full name, starting with / (e.g. /cmd_vel)")
        return v

    @field_validator("pose_type", "cmd_type")
    @classmethod
    def _message_type(cls, v: str, info: Any) -> str:
        if v == AUTO:
            return v
        return full_type(v, POSE_TYPES if info.field_name == "pose_type" else COMMAND_TYPES)


class BaySection(_Section):
    frame_origin: Triple = Field((0.0, 0.0, 0.0), description="corridor origin in pose's frame")
    bay_x: float = Field(-10.0, description="g: the bay's left edge (corridor frame, m)")


class LidarSection(_Section):
    mount: Triple = Field((0.0, 0.0, 0.0), description="x, y, yaw of the lidar on the platform")


class PlatformSection(_Section):
    kind: Literal["differential", "ackermann"] = Field("differential", description="the base")
    wheelbase: float = Field(2.4, gt=0, description="m: ω = v·tan β / wheelbase (and Ackermann)")
    max_speed: float = Field(0.5, gt=0, description="m/s, the command's |v| limit")
    max_yaw_rate: float = Field(1.0, gt=0, description="rad/s, the command's |ω| limit")


class SafetySection(_Section):
    stale_s: float = Field(0.25, gt=0, description="a scan, pose or speed older: zeros")
    outage_s: float = Field(1.0, gt=0, description="stale this long: a new start is needed")
    zero_burst: int = Field(10, ge=1, description="zero commands sent on exit")
    jump_m: float = Field(0.3, gt=0, description="a pose farther than max_speed·Δt + this "
                          "from the last: a jump (relocalised): a new start")  # fmt: skip
    jump_rad: float = Field(0.5, gt=0, description="a heading turned more than the yaw rate "
                            "allows in Δt + this: a jump as well")  # fmt: skip

    @model_validator(mode="after")
    def _outage_after_stale(self) -> SafetySection:
        if self.outage_s < self.stale_s:
            raise ValueError(f"safety.outage_s ({self.outage_s}) must be ≥ stale_s "
                             f"({self.stale_s})")  # fmt: skip
        return self


class Site(_Section):
    robot: str = Field("r0", description="the robot's id in srrl (keys, run folders)")
    ros2: Ros2Section = Field(default_factory=Ros2Section)
    bay: BaySection = Field(default_factory=BaySection)
    lidar: LidarSection = Field(default_factory=LidarSection)
    platform: PlatformSection = Field(default_factory=PlatformSection)
    safety: SafetySection = Field(default_factory=SafetySection)
    env: dict[str, Any] = Field(default_factory=dict, description="EnvConfig fields (--env-set)")

    @field_validator("robot", mode="after")
    @classmethod
    def _robot_id(cls, robot: str) -> str:
        """A part of the bus's keys: names.py's rule, as for `--robot` (the value: one_line's)."""
        if not is_name(robot):
            raise ValueError(f"must be {NAME_RULE} (a part of the bus's keys)")
        return robot

    @field_validator("bay", "lidar", mode="after")
    @classmethod
    def _finite(cls, section: Any) -> Any:
        values = [*getattr(section, "frame_origin", ()), *getattr(section, "mount", ())]
        if not all(math.isfinite(v) for v in values):
            raise ValueError("poses must be finite numbers")
        return section

    def env_settings(self) -> dict[str, Any]:
        """The run's env on this site (every process of the run resolves it: `srrl up` passes
        it as --env-set): the site's env fields, and g fixed where the bay is."""
        return {**self.env, "bay_x_range": [self.bay.bay_x, self.bay.bay_x]}

    def env_pairs(self) -> list[str]:
        """`env_settings` as --env-set KEY=VALUE strings (JSON values: YAML reads them back)."""
        import json

        return [f"{k}={json.dumps(v)}" for k, v in self.env_settings().items()]


def load_site(path: Path) -> Site:
    """The site file at `path`; ConfigError naming the file and each bad key or value."""
    data = read_yaml(Path(path), "--site")
    try:
        site = Site(**data)
    except ValidationError as err:
        raise ConfigError(f"--site {path}: {one_line(err, Site)}") from None
    from ..env.config import make_config

    try:
        make_config("paper", **site.env_settings())  # the env's own checks name a bad field
    except ValueError as err:
        raise ConfigError(f"--site {path}: env: {err}") from None
    return site
