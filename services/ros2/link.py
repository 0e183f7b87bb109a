"""The driver's end of the robot's ROS 2 graph, over a Zenoh session that is a client of the
robot's router: which types the robot's topics have (from its graph's liveliness tokens, or the
site file), the subscriptions to its scan, pose and bumper, the velocity command out (with
rmw_zenoh's attachment), and the driver's own graph tokens, so that `ros2 node list` and
`ros2 topic list` on the robot show it. Readings are decoded here, in the main loop, and turned
into the env's layout and frame (robot.py); anything undecodable or non-finite is counted and
dropped — never a guessed reading."""

from __future__ import annotations

import logging
import math
import os
import queue
import time
from typing import Any

import numpy as np

from shared.config.site import AUTO, Site, full_type
from shared.env.scan import covered_rays, resample
from shared.transport import ros2
from shared.transport.ros2_types import (
    ACKERMANN,
    BOOL,
    COMMAND_TYPES,
    LASER_SCAN,
    ODOMETRY,
    POSE_STAMPED,
    POSE_TYPES,
    TWIST,
    Ros2Types,
)

from .motion import Frame, yaw_of
from .robot import Sensors

log = logging.getLogger("srrl.ros2")
UNHEARD = "nothing hears the commands (zeros, no answers)"


def _robots_type(what: str, topic: str, type_name: str, choices: tuple[str, ...]) -> str:
    """The full name of a type the driver can read (the pose) or send (cmd_vel); a ValueError
    that names the topic (exit 2: a restart would find the same) for any other."""
    try:
        return full_type(type_name, choices)
    except ValueError:
        raise ValueError(
            f"{what}: the robot's {topic} is {type_name}, which the driver cannot "
            f"{'read' if what == 'pose' else 'send'}: it takes {', '.join(choices)} "
            f"(set ros2.{what} to a topic of one of them)"
        ) from None


def by_kind_topic(entities: list[ros2.Entity]) -> dict[str, ros2.Entity]:
    """A graph's entities by kind and topic ("MS /cmd_vel"), as `resolve_types` reads them."""
    return {f"{e.kind} {e.topic}": e for e in entities}


class RosLink:
    def __init__(self, site: Site, types: Ros2Types, bus: Any, lidar: Any):
        self.site, self.r, self.types, self.bus, self.lidar = site, site.ros2, types, bus, lidar
        self.frame = Frame(site.bay.frame_origin)
        self.pose_type = self.cmd_type = ""
        self.cmd_hash = ""
        self.cmd_pub: Any = None
        self._seq = 0
        self._gid = os.urandom(ros2.GID_BYTES)
        self._cmd_subs: dict[str, ros2.Entity] = {}  # the base's subscriptions of cmd_vel
        self._base: tuple[str, str] | None = None  # its (namespace, node)
        self._last_pose: tuple[tuple[float, float, float], float] | None = None
        self._cmd_token: Any = None  # our publisher of cmd_vel in the robot's graph
        self._last_speed = 0.0

    # --- the robot's graph ------------------------------------------------------------------------
    def entities(self, timeout: float = 2.0) -> list[ros2.Entity]:
        """Every publisher and subscription in the robot's graph (rmw_zenoh; the bridge's graph
        has another form: the site file names the types there), ours left out."""
        if self.r.backend != "rmw_zenoh":
            return []
        found = []
        for key in self.bus.tokens(ros2.graph_key(self.r.domain_id), timeout):
            entity = ros2.parse_token(key)
            if entity is not None and entity.kind in ("MP", "MS") and entity.zid != self.bus.zid:
                found.append(entity)
        return found

    def discover(self, timeout: float = 2.0) -> dict[str, ros2.Entity]:
        """The robot's publishers and subscriptions by kind and topic (`by_kind_topic`)."""
        return by_kind_topic(self.entities(timeout))

    def missing(self, graph: dict[str, ros2.Entity]) -> list[str]:
        """What the robot's graph (rmw_zenoh) must show before the driver may open: the robot's
        subscription of cmd_vel, whose type and hash are the key its commands must go out on (a
        guess, e.g. Twist to a Jazzy base that takes TwistStamped, would send every command where
        nothing listens: the robot would never move and the training would not know), and, with
        `pose_type: auto`, the publisher of the pose, for its type. Empty through the bridge,
        whose graph is not read (the site file names the types there)."""
        if self.r.backend != "rmw_zenoh":
            return []
        wanted = [("MS", self.r.cmd_vel, "subscription")]
        wanted += [("MP", self.r.pose, "publisher")] if self.r.pose_type == AUTO else []
        return [f"a {what} of {topic}" for kind, topic, what in wanted
                if f"{kind} {topic}" not in graph]  # fmt: skip

    def resolve_types(self, graph: dict[str, ros2.Entity]) -> None:
        """The pose's and the command's types: the site's, else the robot's (its publisher of
        the pose, its subscription of cmd_vel), else Odometry and Twist."""
        r = self.r
        pose = graph.get(f"MP {r.pose}")
        cmd = graph.get(f"MS {r.cmd_vel}")
        self.pose_type = _robots_type(
            "pose",
            r.pose,
            r.pose_type if r.pose_type != AUTO else (pose.type_name if pose else ODOMETRY),
            POSE_TYPES,
        )
        self.cmd_type = _robots_type(
            "cmd_vel",
            r.cmd_vel,
            r.cmd_type if r.cmd_type != AUTO else (cmd.type_name if cmd else TWIST),
            COMMAND_TYPES,
        )
        if self.site.platform.kind == "ackermann" and r.cmd_type == AUTO and cmd is None:
            self.cmd_type = ACKERMANN
        if cmd is not None and r.cmd_type != AUTO and cmd.type_name != self.cmd_type:
            raise ValueError(f"ros2.cmd_type is {self.cmd_type}, but the robot's {r.cmd_vel} "
                             f"takes {cmd.type_name}: give that type, or auto")  # fmt: skip
        # Publish on the key the robot's subscription listens to: its hash, else ours.
        self.cmd_hash = cmd.type_hash if cmd else self.types.type_hash(self.cmd_type)
        self._cmd_subs = {cmd.token(): cmd} if cmd else {}
        # the base: the node whose subscription the commands go to (not a recorder's or an
        # echo's of the same topic), followed by its name across its restarts
        self._base = (cmd.namespace, cmd.node) if cmd else None

    def graph_changed(self, key: str, alive: bool, sensors: Sensors) -> str | None:
        """A token of the robot's graph came or went (rmw_zenoh, while driving): the base's
        subscriptions of cmd_vel are followed (the node the driver found at start). None left:
        nothing hears the commands, so the readings count as stale (`sensors.unheard`: zeros,
        no answers; long enough, an outage and a new start). One back with another type or hash
        (a base restarted with another controller): the commands go out on its key. Returns
        the line to log, if any."""
        e = ros2.parse_token(key)
        if e is None or e.kind != "MS" or e.topic != self.r.cmd_vel or e.zid == self.bus.zid:
            return None
        if (e.namespace, e.node) != self._base:  # another node's (`ros2 bag record`, an echo)
            return None
        if alive:
            self._cmd_subs[key] = e
        else:
            self._cmd_subs.pop(key, None)
        topic = self.r.cmd_vel
        if not self._cmd_subs:
            if sensors.unheard is not None:
                return None
            sensors.unheard = f"the robot's subscription of {topic} is gone"
            return f"{sensors.unheard}: {UNHEARD}"
        was, sensors.unheard = sensors.unheard, None
        sub = next(iter(self._cmd_subs.values()))
        try:
            wanted = _robots_type("cmd_vel", topic, sub.type_name, COMMAND_TYPES)
            if self.r.cmd_type != AUTO and wanted != self.cmd_type:
                raise ValueError(f"the robot's {topic} now takes {wanted}, the site's cmd_type "
                                 f"is {self.cmd_type}")  # fmt: skip
        except ValueError as err:
            sensors.unheard = str(err)
            return f"{err}: {UNHEARD}"
        if (wanted, sub.type_hash) != (self.cmd_type, self.cmd_hash):
            self.cmd_type, self.cmd_hash = wanted, sub.type_hash
            self.bus.undeclare(self.cmd_pub)  # (its key has no subscriber now)
            self.cmd_pub = self.bus.publisher(self.key(topic, wanted, sub.type_hash), "control")
            self._declare_cmd_token()  # the graph shows our publisher with the type it sends
            return f"the robot's {topic} now takes {wanted} ({sub.type_hash}): commands go there"
        return None if was is None else f"the robot's subscription of {topic} is back"

    def key(self, topic: str, type_name: str, type_hash: str = "*") -> str:
        r = self.r
        return ros2.data_key(r.backend, topic, type_name, type_hash, r.domain_id, r.namespace)

    def open(self, inbox: queue.Queue) -> None:
        """Subscriptions (any type hash: Humble has none), the command publisher, our tokens."""
        r = self.r
        topics = [("scan", r.scan, LASER_SCAN), ("pose", r.pose, self.pose_type)]
        if r.speed:
            topics.append(("speed", r.speed, ODOMETRY))
        if r.bumper:
            topics.append(("bumper", r.bumper, BOOL))
        for kind, topic, type_name in topics:
            self.bus.subscribe_samples(self.key(topic, type_name), inbox, kind)
        self.cmd_pub = self.bus.publisher(self.key(r.cmd_vel, self.cmd_type, self.cmd_hash),
                                          "control")  # fmt: skip
        self._declare_graph(topics)

    def _declare_graph(self, topics: list[tuple[str, str, str]]) -> None:
        """Our node in the robot's graph (`ros2 node list`): its publisher of cmd_vel (entity 1,
        `_declare_cmd_token`) and its subscriptions of the readings."""
        if self.r.backend != "rmw_zenoh":
            return
        node = self._entity(0, "NN")
        self.bus.declare_alive(node.token())
        self._declare_cmd_token()
        for i, (_, topic, type_name) in enumerate(topics, start=2):
            e = self._entity(i, "MS", topic, type_name, self.types.type_hash(type_name),
                             ros2.QOS_SENSOR)  # fmt: skip
            self.bus.declare_alive(e.token())

    def _declare_cmd_token(self) -> None:
        if self.r.backend != "rmw_zenoh":
            return
        if self._cmd_token is not None:
            self.bus.undeclare(self._cmd_token)
        e = self._entity(1, "MP", self.r.cmd_vel, self.cmd_type, self.cmd_hash, ros2.QOS_RELIABLE)
        self._cmd_token = self.bus.declare_alive(e.token())

    def _entity(self, i: int, kind: str, *topic: Any) -> ros2.Entity:
        r = self.r
        return ros2.Entity(r.domain_id, self.bus.zid, 0, i, kind, "/", r.namespace or "/", r.node,
                           *topic)  # fmt: skip

    # --- out: the velocity command ----------------------------------------------------------------
    def send(self, v: float, omega: float, steer: float) -> None:
        raw = self.types.command(self.cmd_type, v, omega, steer, time.time_ns(), self.r.frame_id)
        self._seq += 1
        extra = None
        if self.r.backend == "rmw_zenoh":  # its subscriptions drop a sample without it
            extra = ros2.attachment(self._seq, time.time_ns(), self._gid)
        self.cmd_pub.put(raw, extra)

    # --- in: the readings -------------------------------------------------------------------------
    def take(self, kind: str, raw: bytes, sensors: Sensors, now: float) -> None:
        """One sample into `sensors`; a bad one is counted and logged, and changes nothing."""
        try:
            if kind == "scan":
                sensors.distances, sensors.scan_at = self._scan(raw), now
            elif kind == "pose":
                pose, speed, stamp = self._pose(raw, self.pose_type)
                if speed is None:  # a pose without a twist (AMCL, motion capture): differenced
                    speed = self._differenced(pose, stamp if stamp > 0 else now)
                    if speed is None:  # its stamp again: a repeat, not a new measurement (a
                        sensors.received["pose_repeat"] += 1  # relay's): it freshens nothing
                        return
                sensors.pose, sensors.pose_at, sensors.pose_stamp = pose, now, stamp
                if not self.r.speed:
                    sensors.speed = speed
            elif kind == "speed":
                sensors.speed, sensors.speed_at = self._pose(raw, ODOMETRY)[1] or 0.0, now
            elif kind == "bumper":
                sensors.bumper = bool(self.types.decode(raw, BOOL).data)
            sensors.received[kind] += 1
        except ValueError as err:
            sensors.refused[kind] += 1
            if sensors.refused[kind] <= 5 or sensors.refused[kind] % 100 == 0:
                log.warning("%s sample refused (#%d): %s", kind, sensors.refused[kind], err)

    def blind_rays(self, raw: bytes) -> str | None:
        """The env's rays no bin of this scan falls in (by direction), as a warning, if any:
        they read "no echo" always (an obstacle there is never seen) — a field of view under
        360°, or a lidar coarser than the env's rays. The agent learns on what the robot sees,
        but the site may want fewer rays (env.lidar_rays). `srrl ros2 check` and the driver's
        first scan say it."""
        m = self.types.decode(raw, LASER_SCAN)
        size, inc, angles = len(m.ranges), abs(float(m.angle_increment)), self.lidar.angles
        covered = covered_rays(size, m.angle_min, m.angle_increment, angles,
                               self.site.lidar.mount[2])  # fmt: skip
        if covered == len(angles):
            return None
        fov = min(math.degrees(inc * size), 360.0)
        hint = (f"; a ray per bin: env.lidar_rays ≤ {int(2 * math.pi / inc + 1e-3)} in the site "
                f"file" if inc > 2 * math.pi / len(angles) else "")  # fmt: skip
        return (
            f"scan: {len(angles) - covered} of the env's {len(angles)} rays get no bin of the "
            f"robot's scan by direction ({size} bins, {math.degrees(inc):.2f}° apart, over "
            f"{fov:.0f}°): they read no echo whatever is there{hint}"
        )

    def _scan(self, raw: bytes) -> np.ndarray:
        m = self.types.decode(raw, LASER_SCAN)
        ranges = np.asarray(m.ranges, np.float64)
        numbers = (m.angle_min, m.angle_increment, m.range_min, m.range_max)
        if ranges.size == 0 or not all(math.isfinite(v) for v in numbers):
            raise ValueError(f"a scan of {ranges.size} ranges, angles/limits {numbers}")
        lidar = self.lidar
        return resample(ranges, m.angle_min, m.angle_increment, m.range_min, m.range_max,
                        lidar.angles, lidar.range_max, self.site.lidar.mount)  # fmt: skip

    def _differenced(self, pose: tuple[float, float, float], t: float) -> float | None:
        """The speed along the heading between this pose and the last (0 for the first, or
        after a gap); None for a pose of the last one's instant (a repeat: kept as stale as the
        last, else a relay republishing a frozen estimate would hold its speed for ever)."""
        last = self._last_pose
        if last is not None and abs(t - last[1]) <= 1e-3:  # the same instant again
            return None
        self._last_pose = (pose, t)
        if last is None or not 0.0 < t - last[1] < 1.0:  # the first, a gap, a stamp stepped back
            self._last_speed = 0.0
            return 0.0
        (x0, y0, _), (x, y, th) = last[0], pose
        self._last_speed = ((x - x0) * math.cos(th) + (y - y0) * math.sin(th)) / (t - last[1])
        return self._last_speed

    def _pose(self, raw: bytes, type_name: str) -> tuple[tuple[float, float, float], float | None,
                                                        float]:  # fmt: skip
        """(pose in the corridor frame, the twist's speed or None, the header's stamp in s)."""
        m = self.types.decode(raw, type_name)
        pose = m.pose if type_name == POSE_STAMPED else m.pose.pose
        speed = m.twist.twist.linear.x if type_name == ODOMETRY else None
        stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        values = (pose.position.x, pose.position.y, yaw_of(pose.orientation), speed or 0.0)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"a pose with non-finite values {values}")
        return self.frame.to_corridor(*values[:3]), speed, stamp
