"""The `srrl` command line: one subcommand per task. The top layer: it parses flags into the
configuration layer's plain requests and calls the trainers, `srrl up`, the evaluation; nothing
in shared/ or services/ imports it. Heavy imports stay inside the commands (`srrl -h` is fast).

    srrl train …       one agent, or an SRRL pairing (train.py)
    srrl config show   an agent's fields (train.py)
    srrl render, srrl plot trajectories|heatmap   figures (figures.py)
    srrl up, srrl router, srrl certs              the services (up.py)
    srrl ros2 check                               a ROS 2 robot's first day (ros2.py)
    srrl eval --run RUN                           a trained policy on the robot (robot_eval.py)
    srrl inspect RUN   nothing lost, nothing twice (inspect_run.py)
    srrl experiment PLAN, srrl report DIR         the paper's evaluation (evaluation.py)
    srrl archive DIR --out DEST                   its finished seeds, small, for git
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from importlib import metadata


def _version() -> str:
    try:
        return metadata.version("srrl")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    from . import evaluation, figures, inspect_run, robot_eval, ros2, train, up

    parser = argparse.ArgumentParser(
        prog="srrl", description="Safe Resetless RL: simulator, agents and services."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument(
        "--log-level",
        default="INFO",
        type=str.upper,
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="logging level (INFO)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    figures.add_render(sub)
    train.add_train(sub)
    train.add_config(sub)
    figures.add_plot(sub)
    up.add_up(sub)
    ros2.add_ros2(sub)
    robot_eval.add_eval(sub)
    inspect_run.add_inspect(sub)
    evaluation.add_experiment(sub)
    evaluation.add_report(sub)
    evaluation.add_archive(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    try:
        return int(args.func(args))
    except BrokenPipeError:  # `srrl config show … | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        return 0
