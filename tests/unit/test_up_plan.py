"""`srrl up`'s process list (shared/up.py `plan`): what each child is started with."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from shared import cli
from shared.cli.up import LEARNER_NICE, plan


def children(*flags: str) -> dict[str, list[str]]:
    args = cli.build_parser().parse_args(["up", *flags])
    assert isinstance(args, argparse.Namespace)
    return dict(plan(args, Path("/tmp/srrl-up-plan")))


def test_learners_yield_the_cores_only_in_realtime_beside_the_robot():
    rt = children("--pacing", "realtime", "--profile", "small")
    for role in ("forward", "reset"):
        cmd = rt[f"learner-{role}"]
        assert cmd[cmd.index("--nice") + 1] == str(LEARNER_NICE)
        assert cmd[cmd.index("--threads") + 1] == "1"
    assert "--nice" not in rt["sim-r0"] and "--nice" not in rt["supervisor-r0"]
    lockstep = children("--pacing", "lockstep", "--profile", "small")
    assert all("--nice" not in c for c in lockstep.values())
    far = children("--pacing", "realtime", "--side", "learner", "--listen", "tcp/0.0.0.0:7447")
    assert "--nice" not in far["learner-forward"]  # on its own GPU host: full speed


def test_a_ros2_robot_takes_the_sims_place_with_the_sites_env(tmp_path):
    from shared.cli.up_options import with_site

    site = tmp_path / "site.yaml"
    site.write_text("robot: lab1\nbay:\n  bay_x: -8.0\nenv:\n  lidar_range: 12.0\n")
    args = cli.build_parser().parse_args(
        ["up", "--robot-driver", "ros2", "--site", str(site), "--pacing", "realtime"]
    )
    with_site(args)
    assert args.robot == "lab1" and "bay_x_range=[-8.0, -8.0]" in args.env_set
    kids = dict(plan(args, tmp_path / "run"))
    driver = kids["ros2-lab1"]
    assert driver[2] == "services.ros2" and str(site) in driver and "sim-lab1" not in kids
    assert all("lidar_range=12.0" in cmd for name, cmd in kids.items() if name != "router")


def test_a_ros2_robot_is_refused_in_lockstep_and_without_a_site(tmp_path):
    from shared.cli.up_options import with_site

    site = tmp_path / "site.yaml"
    site.write_text("robot: r0\n")
    lockstep = cli.build_parser().parse_args(["up", "--robot-driver", "ros2", "--site", str(site)])
    with pytest.raises(ValueError, match="realtime"):
        with_site(lockstep)
    with pytest.raises(ValueError, match="--site FILE"):
        with_site(cli.build_parser().parse_args(["up", "--robot-driver", "ros2"]))
    clash = cli.build_parser().parse_args(
        ["up", "--robot-driver", "ros2", "--site", str(site), "--pacing", "realtime",
         "--env-set", "bay_x_range=[-9, -9]"]
    )  # fmt: skip
    with pytest.raises(ValueError, match="the site file sets it"):
        with_site(clash)
