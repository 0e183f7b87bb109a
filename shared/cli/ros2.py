"""`srrl ros2 check --site FILE [--json]`: is this robot usable? It runs the ROS 2 driver's
check (services/ros2/check.py) as its own process, as `srrl up` runs the services: exit 0 only
when the site's scan, pose and cmd_vel are there with usable types; otherwise 1, with a line
naming each missing or wrong topic; 2 for a bad site file. It never sends a command."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path


def cmd_check(args: argparse.Namespace) -> int:
    cmd = [sys.executable, "-m", "services.ros2.check", "--site", str(args.site)]
    cmd += ["--seconds", str(args.seconds)] + (["--json"] if args.json else [])
    return subprocess.call(cmd)


def add_ros2(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ros2", help="a ROS 2 robot: srrl ros2 check --site FILE")
    s = p.add_subparsers(dest="ros2_command", metavar="COMMAND", required=True)
    c = s.add_parser("check", help="connect, list topics, build one observation; sends nothing")
    c.add_argument("--site", type=Path, required=True, help="the robot's site file")
    c.add_argument("--json", action="store_true", help="the report as JSON")
    c.add_argument("--seconds", type=float, default=2.0, help="how long rates are measured (2)")
    c.set_defaults(func=cmd_check)
