"""What `srrl up` checks before it starts a process (shared/cli/up_options.py), for the two
sides of a two-host run: each side's folder holds its own part of a run."""

from __future__ import annotations

import pytest

from shared import cli
from shared.cli.up_options import checked


def up_args(*argv: str):
    return cli.build_parser().parse_args(["up", "--profile", "small", "--auto-ack", *argv])


def test_the_learner_side_resumes_from_its_learners_checkpoints(tmp_path):
    side = ["--side", "learner", "--listen", "tcp/0.0.0.0:17447", "--out", str(tmp_path)]
    with pytest.raises(ValueError, match="holds no run to go on with"):
        checked(up_args(*side, "--resume"))
    assert checked(up_args(*side)) == tmp_path  # a new run there
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "learner-forward.ckpt").write_bytes(b"")
    assert checked(up_args(*side, "--resume")) == tmp_path  # (each learner reads its own)
    with pytest.raises(ValueError, match=r"already holds a run: .* with --resume"):
        checked(up_args(*side))


def test_the_robot_side_resumes_only_with_a_supervisor_checkpoint(tmp_path):
    side = ["--side", "robot", "--connect", "tcp/gpu:7447", "--out", str(tmp_path), "--resume"]
    (tmp_path / "metrics.jsonl").write_text("")  # stopped before its first checkpoint
    with pytest.raises(ValueError, match=r"no supervisor checkpoint of robot r0 .* another --out"):
        checked(up_args(*side))
