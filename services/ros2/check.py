"""`srrl ros2 check --site FILE`: the first day on a new robot. Connect to its router, list the
ROS 2 topics it sees (type, hash, measured rate), check that the site's scan, pose and cmd_vel
exist with usable types, and build the observation the driver would (rays, nearest echo, the
pose in the corridor frame, in ρ0 or in T). It declares no publisher: it never sends a command.

`check(site, seconds)` → a report (a dict: JSON as it is); `problems` empty means usable.
`python -m services.ros2.check --site FILE [--json]` (what `srrl ros2 check` runs) prints it.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from shared.config import ConfigError
from shared.config.site import Site, load_site
from shared.env.charging_bay import ChargingBayEnv
from shared.env.config import make_config
from shared.env.world import beyond_walls
from shared.transport import ros2
from shared.transport.bus import Bus, session_config
from shared.transport.ros2_types import COMMAND_TYPES, LASER_SCAN, ODOMETRY, POSE_TYPES, Ros2Types

from .fit import OFF_M, better_origin, disagreement, say_origin, scan_vs_world
from .link import RosLink, by_kind_topic
from .robot import Sensors


def _topic_of(key: str, site: Site) -> str | None:
    """The ROS topic of a data key, None for keys that are not a topic's data."""
    if key.startswith("@"):
        return None
    if site.ros2.backend == "rmw_zenoh":
        parts = key.split("/")  # <domain>/<topic…>/<type>/<hash>
        return "/" + "/".join(parts[1:-2]) if len(parts) >= 4 else None
    ns = site.ros2.namespace.strip("/")
    return "/" + (key[len(ns) + 1 :] if ns and key.startswith(ns + "/") else key)


def check(site: Site, seconds: float = 2.0) -> dict[str, Any]:
    r = site.ros2
    report: dict[str, Any] = {"connect": r.connect, "backend": r.backend, "topics": {},
                              "problems": [], "warnings": []}  # fmt: skip
    problems = report["problems"]
    try:
        bus = Bus("ros2-check", session_config("client", [], [r.connect]))
    except Exception as err:  # zenoh: nothing listens there
        problems.append(f"cannot reach the robot's router at {r.connect}: {err}")
        return report
    try:
        env = ChargingBayEnv(config=make_config("paper", **site.env_settings()))
        env.reset(options={"bay_x": site.bay.bay_x})
        link = RosLink(site, Ros2Types(r.distro), bus, env.lidar)
        entities = link.entities(timeout=min(seconds, 2.0))
        graph = by_kind_topic(entities)
        _list_entities(report, entities, r.cmd_vel)
        try:
            link.resolve_types(graph)
        except ValueError as err:  # a type the driver cannot read or send: the driver refuses
            problems.append(str(err))
            return report
        report["types"] = {"pose": link.pose_type, "cmd_vel": link.cmd_type}
        inbox: queue.Queue = queue.Queue()
        bus.subscribe_samples(f"{r.domain_id}/**" if r.backend == "rmw_zenoh" else "**", inbox)
        counts: Counter = Counter()
        newest: dict[str, bytes] = {}
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                _, key, raw, _ = inbox.get(timeout=left)
            except queue.Empty:
                break
            topic = _topic_of(key, site)
            if topic is not None:
                counts[topic] += 1
                newest[topic] = raw
        for topic, n in counts.items():
            t = report["topics"].setdefault(topic, {"type": None, "hash": None, "publishers": 0,
                                                    "subscriptions": 0})  # fmt: skip
            t["hz"] = round(n / seconds, 1)
        sensors = Sensors.of(site)  # the newest of each reading, decoded once: judged, observed
        _judge_topics(site, link, report, newest, sensors)
        if not problems:
            report["observation"] = o = _observation(env, sensors)
            where = _misplaced(o, env.cfg, site.bay.bay_x)
            if where is not None:  # training would hard-reset at its first step, or never see it
                x, y = o["pose_corridor"][:2]
                problems.append(f"the pose in the corridor frame ({x:.2f}, {y:.2f}) is {where}: "
                                f"check bay.frame_origin (and that the robot stands in the "
                                f"corridor)")  # fmt: skip
            else:
                o["scan_vs_world"] = agree = scan_vs_world(env, sensors.pose, sensors.distances)
                report["warnings"] += [w] if (w := disagreement(agree)) else []
                o["best_fit"] = better = better_origin(env, site.bay.frame_origin, sensors.pose,
                                                       sensors.distances, agree)  # fmt: skip
                report["warnings"] += [say_origin(better, agree["echoes"])] if better else []
    finally:
        bus.close()
    return report


def _list_entities(report: dict, entities: list, cmd_vel: str) -> None:
    """A row per topic: its publishers and subscriptions, and the type the driver goes by — the
    subscription's for cmd_vel (what the base takes), the publisher's for the readings. A topic
    whose entities disagree on the type (a teleop sending Twist to a base that takes
    TwistStamped) is a warning: rmw_zenoh delivers only between equal types."""
    topics = report["topics"]
    for e in sorted(entities, key=lambda e: e.kind != ("MS" if e.topic == cmd_vel else "MP")):
        t = topics.setdefault(e.topic, {"type": e.type_name, "hash": e.type_hash,
                                        "publishers": 0, "subscriptions": 0, "hz": 0.0,
                                        "types": []})  # fmt: skip
        t["publishers" if e.kind == "MP" else "subscriptions"] += 1
        if e.type_name not in t["types"]:
            t["types"].append(e.type_name)
    for name, t in sorted(topics.items()):
        if len(t["types"]) > 1:
            report["warnings"].append(
                f"{name}: its publishers and subscriptions have different types "
                f"({', '.join(t['types'])}): messages pass only between equal types"
            )


def _judge_topics(site: Site, link: RosLink, report: dict, newest: dict[str, bytes],
                  sensors: Sensors) -> None:  # fmt: skip
    r, topics, problems = site.ros2, report["topics"], report["problems"]
    rmw = r.backend == "rmw_zenoh"
    read = [("scan", r.scan, (LASER_SCAN,)), ("pose", r.pose, POSE_TYPES)]
    read += [("speed", r.speed, (ODOMETRY,))] if r.speed else []  # watched as the others
    for what, topic, types in read:
        t = topics.get(topic)
        if t is None or (t["publishers"] == 0 and topic not in newest):
            alike = sorted(n for n, o in topics.items() if o["publishers"] and o["type"] in types)
            hint = f"; published there: {', '.join(alike)}" if alike else ""
            problems.append(f"{what}: no publisher of {topic} (ros2 topic list on the robot)"
                            f"{hint}")  # fmt: skip
            continue
        if rmw and t["type"] is not None and t["type"] not in types:
            problems.append(f"{what}: {topic} is {t['type']}, not {' or '.join(types)}")
            continue
        if topic not in newest:
            problems.append(f"{what}: {topic} has a publisher but sent nothing in the window")
            continue
        link.take(what, newest[topic], sensors, 0.0)
        if sensors.refused[what]:
            wanted = link.pose_type if what == "pose" else types[0]  # as `take` decodes it
            problems.append(f"{what}: {topic}'s samples do not decode as {wanted}")
            continue
        if what == "scan":
            blind = link.blind_rays(newest[topic])
            report["warnings"] += [blind] if blind else []
        if t["hz"] * site.safety.stale_s < 2.0:  # one a window: any jitter goes stale
            limit = site.safety.stale_s
            problems.append(f"{what}: {topic} at {t['hz']} Hz is too slow for safety.stale_s "
                            f"{limit} s (fewer than 2 samples a window: the driver would stop "
                            f"whenever one comes late)")  # fmt: skip
    cmd = topics.get(r.cmd_vel)
    if not rmw:
        report["warnings"].append(
            f"cmd_vel: through zenoh-bridge-ros2dds its subscription is not visible here; "
            f"check `ros2 topic info {r.cmd_vel} -v` on the robot"
        )
    elif cmd is None or cmd["subscriptions"] == 0:
        problems.append(f"cmd_vel: nothing subscribes to {r.cmd_vel} (is the base's driver up?)")
    elif cmd["type"] not in COMMAND_TYPES:
        problems.append(f"cmd_vel: {r.cmd_vel} takes {cmd['type']}, not one of {COMMAND_TYPES}")
    elif cmd["hash"] not in (link.types.type_hash(cmd["type"]), ros2.NO_TYPE_HASH):
        report["warnings"].append(
            f"cmd_vel: the robot's {cmd['type']} hash {cmd['hash']} is not {r.distro}'s: "
            f"set ros2.distro to the robot's ROS 2 distribution"
        )


def _misplaced(o: dict, cfg: Any, bay_x: float) -> str | None:
    """Where the observed pose cannot be: the env's violations, and beyond the walls — the
    corridor's, or the bay's recess behind its +y wall (the env has no wall out there to
    collide with: a frame origin off sideways passed as free)."""
    if o["collision"]:
        return "in collision"
    if o["terminated"]:
        return "out of the world's bounds"
    if beyond_walls(cfg, bay_x, *o["pose_corridor"][:2]):
        return f"beyond the walls (|y| > {cfg.corridor_half_width} m, outside the bay)"
    return None


def _observation(env: ChargingBayEnv, sensors: Sensors) -> dict:
    _, _, terminated, info = env.measure(sensors.pose, sensors.speed, 0.0, sensors.distances)
    d = sensors.distances
    echo = d >= 0
    nearest = float(d[echo].min()) if echo.any() else None
    angle = float(env.lidar.angles[echo][np.argmin(d[echo])]) if echo.any() else None
    x, y, th = sensors.pose
    cfg = env.cfg
    in_rho0 = (cfg.start_x_range[0] <= x <= cfg.start_x_range[1]
               and cfg.start_y_range[0] <= y <= cfg.start_y_range[1]
               and abs(th) <= cfg.start_theta_max)  # fmt: skip
    return {
        "rays": int(d.size),
        "echoes": int(echo.sum()),
        "nearest_echo_m": nearest,
        "nearest_echo_deg": None if angle is None else math.degrees(angle),
        "pose_corridor": [round(v, 4) for v in sensors.pose],
        "speed": sensors.speed,
        "in_rho0": bool(in_rho0),
        "in_T": bool(info["in_reset_set"]),
        "collision": bool(info["collision"]),
        "terminated": bool(terminated),
    }


def table(report: dict) -> str:
    lines = [f"router {report['connect']} ({report['backend']})"]
    topics = report["topics"]
    if topics:
        lines.append(f"{'topic':<28} {'type':<42} {'hash':<16} pubs subs     Hz")
        for name, t in sorted(topics.items()):
            h = (t.get("hash") or "-")[:15]
            lines.append(f"{name:<28} {t.get('type') or '?':<42} {h:<16} {t['publishers']:>4} "
                         f"{t['subscriptions']:>4} {t.get('hz', 0.0):>6.1f}")  # fmt: skip
    o = report.get("observation")
    if o:
        near = "no echo" if o["nearest_echo_m"] is None else (
            f"nearest {o['nearest_echo_m']:.2f} m at {o['nearest_echo_deg']:.0f}°")  # fmt: skip
        x, y, th = o["pose_corridor"]
        lines.append(f"observation: {o['rays']} rays, {o['echoes']} echoes, {near}; pose in the "
                     f"corridor x {x:.2f} m, y {y:.2f} m, θ {th:.3f} rad, v {o['speed']:.2f} m/s; "
                     f"in ρ0: {'yes' if o['in_rho0'] else 'no'}, in T: "
                     f"{'yes' if o['in_T'] else 'no'}"
                     + ("; COLLISION" if o["collision"] else ""))  # fmt: skip
        agree = o.get("scan_vs_world")
        if agree and agree["share_off"] is not None:
            lines.append(f"scan against the world at this pose: {agree['off']} of "
                         f"{agree['echoes']} echoes off by > {OFF_M} m, median |Δ| "
                         f"{agree['median_abs_m']} m")  # fmt: skip
    lines += [f"warning: {w}" for w in report["warnings"]]
    lines += [f"PROBLEM: {p}" for p in report["problems"]]
    lines.append("usable" if not report["problems"] else "NOT usable")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser("srrl ros2 check", description=__doc__.split("\n\n")[0])
    p.add_argument("--site", type=Path, required=True, help="the robot's site file")
    p.add_argument("--json", action="store_true", help="the report as JSON")
    p.add_argument("--seconds", type=float, default=2.0, help="how long rates are measured (2)")
    args = p.parse_args(argv)
    try:
        site = load_site(args.site)
    except ConfigError as err:
        print(f"srrl ros2 check: {err}", file=sys.stderr)
        return 2
    report = check(site, args.seconds)
    print(json.dumps(report, indent=1) if args.json else table(report))
    return 0 if not report["problems"] else 1


if __name__ == "__main__":
    sys.exit(main())
