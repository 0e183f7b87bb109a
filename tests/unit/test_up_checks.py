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
    with pytest.raises(ValueError, match="holds no run to go on with"):
        checked(up_args(*side))
    (tmp_path / "metrics.jsonl").write_text("")  # stopped before its first checkpoint
    with pytest.raises(ValueError, match=r"no supervisor checkpoint of robot r0 .* another --out"):
        checked(up_args(*side))


@pytest.mark.parametrize(
    ("extra", "why"),
    [
        (["--set", "eval_every=100"], "--set eval_every: srrl up does not evaluate"),
        (["--set", "checkpoint_every=5"], "checkpoint by time: --checkpoint-every S"),
        (["--max-steps", "0"], "--max-steps 0: give 1 or more"),
        (["--env", "Pendulum-v1"], "env 'Pendulum-v1' takes no keyword argument 'step_limit'"),
        (["--env-set", "lidar_rays=0"], "lidar_rays: Input should be greater than or equal to 1"),
        (["--resume"], "--resume goes on with the run in --out DIR"),
    ],
)
def test_what_the_children_would_die_of_is_refused_first(tmp_path, extra, why):
    with pytest.raises(ValueError) as err:
        checked(up_args("--out", str(tmp_path / "run"), *extra) if extra != ["--resume"]
                else up_args(*extra))  # fmt: skip
    assert why in str(err.value)
    assert not (tmp_path / "run").exists()


HOLDER = """
import sys, time
from pathlib import Path
from shared.storage import in_use
in_use.claim(Path(sys.argv[1]), sys.argv[2])
print("held", flush=True)
time.sleep(60)
"""


@pytest.mark.timeout(60)
def test_a_live_run_folder_is_not_started_again_nor_resumed(tmp_path):
    """`srrl up --resume` on a run still running (as a refusal had suggested) had started a
    second supervisor on the same robot. A side holds its folder for its life; the other side
    may share it (one host); a killed run's folder is free at once."""
    import signal
    import subprocess
    import sys

    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path), "robot"],
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        for side in (["--resume"], [], ["--side", "robot", "--connect", "tcp/gpu:7447"]):
            with pytest.raises(ValueError, match=rf"in use: srrl up \(pid {holder.pid}\) runs its "
                                                 r"robot side now; stop it first"):  # fmt: skip
                checked(up_args("--out", str(tmp_path), *side))
        learner = ["--side", "learner", "--listen", "tcp/0.0.0.0:17447", "--out", str(tmp_path)]
        assert checked(up_args(*learner)) == tmp_path  # the learner side beside it
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert checked(up_args("--side", "robot", "--connect", "tcp/gpu:7447", "--out",
                           str(tmp_path))) == tmp_path  # fmt: skip
