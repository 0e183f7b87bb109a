"""`srrl up`'s process list (shared/up.py `plan`): what each child is started with."""

from __future__ import annotations

import argparse
from pathlib import Path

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
