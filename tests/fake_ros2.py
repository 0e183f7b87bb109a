"""A fake ROS 2 robot for the driver's tests: `python -m tests.fake_ros2 --listen tcp/…:PORT`.

What a Jazzy robot with rmw_zenoh shows a Zenoh client (or, with `backend: ros2dds` in the
site, a DDS robot behind zenoh-bridge-ros2dds: topic keys, raw CDR, no attachment, no graph),
with our simulator's world behind it:
a Zenoh router (the robot's `rmw_zenohd`), the graph's liveliness tokens (a node, publishers of
/scan and /odom, a subscription of /cmd_vel), `sensor_msgs/LaserScan` and `nav_msgs/Odometry`
at the control rate as CDR (rosbags' type store) with rmw_zenoh's attachment, and a
differential base that
- drops a velocity command without the 33-byte attachment (as rmw_zenoh's subscriptions do),
- stops by itself 0.5 s after the last command (ros2_control's diff drive `cmd_vel_timeout`),
- drives (v, ω) through the corridor and sticks where its box touches a wall.

The test steers it with files: `--control FILE` (JSON: `{"scan": "ok"|"off"|"garbage",
"odom": …, "graph": "on"|"off" (its tokens), "teleport": [x, y, yaw] (corridor frame), "shift":
metres along its heading, "n": k}`, read when it changes; a teleport is what the operator does at
a hard reset, a shift a localisation that jumps) and `--stats FILE`,
written every 0.2 s: counters, and the newest commands the base received (time, v, ω, the
sender's GID).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import signal
import threading
import time
from pathlib import Path

import numpy as np

from shared.config.site import Site, load_site
from shared.env.charging_bay import ChargingBayEnv
from shared.env.config import make_config
from shared.transport import ros2
from shared.transport.bus import Bus, session_config
from shared.transport.ros2_types import LASER_SCAN, ODOMETRY, TWIST, Ros2Types

BASE_TIMEOUT_S = 0.5


class Base:
    """The platform: pose in the corridor frame, (v, ω) held until the base's timeout."""

    def __init__(self, env: ChargingBayEnv, pose: tuple[float, float, float]):
        self.env, self.pose = env, pose
        self.v = self.omega = 0.0
        self.cmd_at = -math.inf
        self.stuck = False
        self.timeouts = 0
        self._timed_out = True

    def command(self, v: float, omega: float, now: float) -> None:
        self.v, self.omega, self.cmd_at, self._timed_out = v, omega, now, False

    def tick(self, dt: float, now: float) -> None:
        if now - self.cmd_at > BASE_TIMEOUT_S:
            if not self._timed_out:
                self.timeouts += 1
                self._timed_out = True
            self.v = self.omega = 0.0
        if self.stuck:
            return
        x, y, th = self.pose
        th2 = th + self.omega * dt
        mid = th + self.omega * dt / 2
        self.pose = (x + self.v * math.cos(mid) * dt, y + self.v * math.sin(mid) * dt, th2)
        self.stuck = self.env.world.box_hits_wall(*self.pose)

    def scan(self) -> np.ndarray:
        lidar = self.env.lidar
        d, _ = lidar.scan(*self.pose, self.env.world.walls, None)
        return d


def odom_of(site: Site, pose: tuple[float, float, float]) -> tuple[float, float, float]:
    """The corridor pose in the odometry frame (the site's frame_origin is the corridor's)."""
    x0, y0, yaw0 = site.bay.frame_origin
    x, y, th = pose
    c, s = math.cos(yaw0), math.sin(yaw0)
    return x0 + c * x - s * y, y0 + s * x + c * y, th + yaw0


def messages(types: Ros2Types, env: ChargingBayEnv, site: Site, base: Base, stamp_ns: int):
    t = types.store.types
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    header = lambda frame: t["std_msgs/msg/Header"](  # noqa: E731
        stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame
    )
    d = base.scan()
    ranges = np.where(d < 0, np.inf, d).astype(np.float32)
    angles = env.lidar.angles
    scan = t[LASER_SCAN](
        header=header("laser"), angle_min=float(angles[0]), angle_max=float(angles[-1]),
        angle_increment=float(angles[1] - angles[0]), time_increment=0.0, scan_time=0.05,
        range_min=0.05, range_max=float(env.lidar.range_max), ranges=ranges,
        intensities=np.zeros(0, np.float32),
    )  # fmt: skip
    x, y, th = odom_of(site, base.pose)
    g = "geometry_msgs/msg/"
    pose = t[g + "Pose"](
        position=t[g + "Point"](x=x, y=y, z=0.0),
        orientation=t[g + "Quaternion"](x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)),
    )
    vec = t[g + "Vector3"]
    twist = t[g + "Twist"](linear=vec(x=base.v, y=0.0, z=0.0),
                           angular=vec(x=0.0, y=0.0, z=base.omega))  # fmt: skip
    odom = t[ODOMETRY](
        header=header("odom"), child_frame_id="base_link",
        pose=t[g + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t[g + "TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )  # fmt: skip
    return types.encode(scan, LASER_SCAN), types.encode(odom, ODOMETRY)


def declare_graph(bus: Bus, types: Ros2Types, d: int, zid: str, graph: list) -> list:
    """rmw_zenoh's graph: the node and its entities' liveliness tokens (undeclared again by
    the control file's `"graph": "off"`: the robot's nodes not up yet, or gone)."""
    tokens = [ros2.Entity(d, zid, 0, 0, "NN", "/", "/", "fake_base").token()]
    for i, (kind, topic, name, qos) in enumerate(graph, start=1):
        tokens.append(ros2.Entity(d, zid, 0, i, kind, "/", "/", "fake_base", topic, name,
                                  types.type_hash(name), qos).token())  # fmt: skip
    return [bus.session.liveliness().declare_token(t) for t in tokens]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser("fake_ros2")
    p.add_argument("--listen", required=True)
    p.add_argument("--site", type=Path, default=None)
    p.add_argument("--control", type=Path, default=None)
    p.add_argument("--stats", type=Path, default=None)
    p.add_argument("--pose", type=float, nargs=3, default=(-2.0, 0.0, 0.0))
    args = p.parse_args(argv)
    site = load_site(args.site) if args.site else Site()
    env = ChargingBayEnv(config=make_config("paper", **site.env_settings()))
    env.reset(options={"bay_x": site.bay.bay_x})
    types, base, dt = Ros2Types(site.ros2.distro), Base(env, tuple(args.pose)), env.cfg.dt
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    bus = Bus("fake-ros2", session_config("router", [args.listen], []))
    r, zid, d = site.ros2, bus.zid, site.ros2.domain_id
    bridge = r.backend == "ros2dds"  # zenoh-bridge-ros2dds: topic keys, raw CDR, no attachment
    key = lambda topic, name: ros2.data_key(  # noqa: E731
        r.backend, topic, name, types.type_hash(name), d, r.namespace
    )
    graph = [("MP", r.scan, LASER_SCAN, ros2.QOS_SENSOR), ("MP", r.pose, ODOMETRY, ros2.QOS_SENSOR),
             ("MS", r.cmd_vel, TWIST, ros2.QOS_RELIABLE)]  # fmt: skip
    declared: list = []  # the graph's tokens, declared at the first tick unless "graph": "off"
    scan_pub = bus.publisher(key(r.scan, LASER_SCAN))
    odom_pub = bus.publisher(key(r.pose, ODOMETRY))
    inbox: queue.Queue = queue.Queue()
    bus.subscribe_samples(key(r.cmd_vel, TWIST), inbox, "cmd")
    gid, seq = os.urandom(16), 0
    faults: dict = {"scan": "ok", "odom": "ok", "graph": "on"}
    control_n = -1
    stats = {"received": 0, "dropped_no_attachment": 0, "undecodable": 0, "published": 0}
    recent: list = []
    next_tick = last_stats = time.monotonic()
    try:
        while not stop.is_set():
            now = time.monotonic()
            while True:
                try:
                    _, _, raw, extra = inbox.get(timeout=max(next_tick - time.monotonic(), 0.0))
                except queue.Empty:
                    break
                att = ros2.parse_attachment(extra)
                if att is None and not bridge:  # rmw_zenoh's subscriptions drop it
                    stats["dropped_no_attachment"] += 1
                    continue
                try:
                    m = types.decode(raw, TWIST)
                except ValueError:
                    stats["undecodable"] += 1
                    continue
                stats["received"] += 1
                base.command(float(m.linear.x), float(m.angular.z), time.monotonic())
                sender = att.gid.hex() if att is not None else "bridge"
                recent.append((time.time(), m.linear.x, m.angular.z, sender))
                del recent[:-400]
            now = time.monotonic()
            next_tick += dt
            if next_tick < now:
                next_tick = now + dt
            if args.control and args.control.exists():
                try:
                    control = json.loads(args.control.read_text())
                except (OSError, ValueError):
                    control = {}
                if control.get("n", -1) != control_n:
                    control_n = control.get("n", -1)
                    faults.update({k: control[k] for k in faults if k in control})
                    if "teleport" in control:
                        base.pose, base.stuck = tuple(control["teleport"]), False
                    if "shift" in control:  # the pose jumps along its heading (relocalised)
                        x, y, th = base.pose
                        ds = float(control["shift"])
                        base.pose = (x + ds * math.cos(th), y + ds * math.sin(th), th)
                        base.stuck = env.world.box_hits_wall(*base.pose)
                    stats["control_n"], stats["control_at"] = control_n, time.time()
            if not bridge and (faults["graph"] == "on") != bool(declared):
                if declared:
                    for t in declared:
                        t.undeclare()
                    declared = []
                else:
                    declared = declare_graph(bus, types, d, zid, graph)
            base.tick(dt, now)
            raw_scan, raw_odom = messages(types, env, site, base, time.time_ns())
            for fault, raw, pub in (("scan", raw_scan, scan_pub), ("odom", raw_odom, odom_pub)):
                mode = faults[fault]
                if mode == "off":
                    continue
                if mode == "garbage":
                    raw = os.urandom(7)
                seq += 1
                pub.put(raw, None if bridge else ros2.attachment(seq, time.time_ns(), gid))
                stats["published"] += 1
            if args.stats and now - last_stats >= 0.2:
                last_stats = now
                out = {**stats, "timeouts": base.timeouts, "stuck": base.stuck,
                       "pose": base.pose, "commands": recent}  # fmt: skip
                tmp = args.stats.with_suffix(".tmp")
                tmp.write_text(json.dumps(out))
                tmp.replace(args.stats)
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
