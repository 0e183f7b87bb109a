"""`srrl ros2 check --site FILE [--json]`: is this robot usable (services/ros2/check.py)? Exit 0
only when the site's scan, pose and cmd_vel are there with usable types; otherwise 1, with a line
naming each missing or wrong topic. It never sends a command."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def cmd_check(args: argparse.Namespace) -> int:
    from services.ros2.check import check
    from shared.config import ConfigError
    from shared.config.site import load_site

    try:
        site = load_site(args.site)
    except ConfigError as err:
        print(f"srrl ros2 check: {err}", file=sys.stderr)
        return 2
    report = check(site, args.seconds)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(table(report))
    return 0 if not report["problems"] else 1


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
    lines += [f"warning: {w}" for w in report["warnings"]]
    lines += [f"PROBLEM: {p}" for p in report["problems"]]
    lines.append("usable" if not report["problems"] else "NOT usable")
    return "\n".join(lines)


def add_ros2(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ros2", help="a ROS 2 robot: srrl ros2 check --site FILE")
    s = p.add_subparsers(dest="ros2_command", metavar="COMMAND", required=True)
    c = s.add_parser("check", help="connect, list topics, build one observation; sends nothing")
    c.add_argument("--site", type=Path, required=True, help="the robot's site file")
    c.add_argument("--json", action="store_true", help="the report as JSON")
    c.add_argument("--seconds", type=float, default=2.0, help="how long rates are measured (2)")
    c.set_defaults(func=cmd_check)
