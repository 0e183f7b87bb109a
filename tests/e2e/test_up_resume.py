"""`srrl up --resume`: a stopped run goes on from every process's checkpoint in its folder (the
same flags, a larger --max-steps), nothing lost and nothing twice; what cannot go on is refused
before anything starts, in one line."""

from __future__ import annotations

import json
import subprocess

import pytest

from .helpers import SRRL, free_port, lines

UP = [SRRL, "up", "--profile", "small", "--auto-ack"]


def up(out, steps: int, *extra: str) -> subprocess.CompletedProcess:
    cmd = [*UP, "--max-steps", str(steps), "--out", str(out), "--http-port", str(free_port())]
    return subprocess.run([*cmd, *extra], capture_output=True, text=True, timeout=150)


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_stopped_run_goes_on_with_resume_and_loses_nothing(tmp_path):
    out = tmp_path / "run"
    first = up(out, 100)  # (the supervisor checkpoints every 100 steps and at the end)
    assert first.returncode == 0, first.stderr[-3000:]
    # refused before anything starts (`srrl up`'s checks, here in this process: no children)
    from shared import cli
    from shared.cli.up_options import checked

    refused = {
        "already holds a run": [],  # without --resume: never written into
        "was started with other run flags": ["--resume", "--seed", "3"],
        "already ran 100 steps": ["--resume", "--max-steps", "100"],
    }
    for why, extra in refused.items():
        argv = ["up", *UP[2:], "--max-steps", "200", "--out", str(out), *extra]
        with pytest.raises(ValueError, match=why):
            checked(cli.build_parser().parse_args(argv))
    before = json.loads((out / "summary.json").read_text())
    again = up(out, 200, "--resume")
    assert again.returncode == 0, again.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 200 and summary["uncounted_steps"] == 0
    assert summary["hard_resets"] >= before["hard_resets"]
    assert summary["forward_steps"] + summary["reset_steps"] == 200
    steps = [r["step"] for r in lines(out / "metrics.jsonl", "counters")]
    assert steps == [100, 200]  # one run, continued
    log = (out / "logs" / "supervisor-r0.log").read_text()
    assert "resuming" in log and "from its checkpoint at step 100" in log
    check = subprocess.run([SRRL, "inspect", str(out)], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0 and "nothing lost, nothing twice" in check.stdout, check.stdout
