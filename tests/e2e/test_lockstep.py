"""The services in lockstep reproduce the in-process trainer exactly (docs/style.md, rule 2).

Both runs start from the same command-line flags: `srrl train --framework srrl` in one process,
`srrl up --pacing lockstep` as six processes over Zenoh. The window (800 steps, `small`
profile, Q_min 0.9) holds learning and weight pushes for both roles, soft and hard resets and
early aborts — asserted below, so the comparison cannot pass vacuously.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from shared.srrl.digest import replay_digest, weights_digest
from shared.storage import checkpoint

from .helpers import SRRL, free_port, kill_group, lines

STEPS = 800
FLAGS = ["--profile", "small", "--seed", "3", "--set", "q_min=0.9"]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_services_reproduce_the_in_process_trainer(tmp_path):
    inproc, services = tmp_path / "inproc", tmp_path / "services"
    train = [SRRL, "train", "--framework", "srrl", "--steps", str(STEPS), "--out", str(inproc)]
    up = [SRRL, "up", "--pacing", "lockstep", "--max-steps", str(STEPS), "--auto-ack"]
    up += ["--out", str(services), "--http-port", str(free_port())]
    procs = []
    try:
        for cmd in (train + FLAGS, up + FLAGS):  # one after the other: 2 cores
            procs.append(
                subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True
                )
            )
            out, _ = procs[-1].communicate(timeout=280)
            assert procs[-1].returncode == 0, out.decode()[-3000:]
    finally:
        for p in procs:
            kill_group(p)

    a = lines(inproc / "metrics.jsonl", "episode", "counters")
    b = lines(services / "metrics.jsonl", "episode", "counters")
    assert len(a) > 10
    assert a == b

    final = a[-1] if a[-1]["kind"] == "counters" else None
    assert final is not None and final["executed_steps"] == STEPS
    assert final["rejected_actions"] > 0, "no early abort in the window"
    assert final["soft_reset_successes"] > 0, "no soft reset in the window"
    assert final["hard_resets"] > 0, "no hard reset in the window"

    state = checkpoint.load(inproc / "checkpoints" / "latest.pt", checkpoint.TRAINER)["trainer"]
    for role in ("forward", "reset"):
        learner = json.loads((services / f"learner-{role}.json").read_text())
        assert learner["updates"] > 0, f"the {role} learner never updated"
        assert learner["updates"] == state["agents"][role]["updates"]
        assert learner["replay_digest"] == replay_digest(state["buffers"][role])
        assert learner["weights_digest"] == weights_digest(state["agents"][role]["nets"])
    summary = json.loads((services / "summary.json").read_text())
    assert summary["steps"] == STEPS
    # The same number of updates at every `update` line (the step's own acks counted), and
    # every hard reset counted is one the operator's audit log has, the last step's included.
    count = [(row["step"], row["updates"]) for row in lines(inproc / "metrics.jsonl", "update")]
    assert count == [(r["step"], r["updates"]) for r in lines(services / "metrics.jsonl", "update")]
    assert count[-1][1] == summary["updates"]
    audit = (services / "audit.jsonl").read_text().splitlines()
    requested = [e for e in map(json.loads, audit) if e["event"] == "hard_reset_requested"]
    assert len(requested) == summary["hard_resets"] == final["hard_resets"]
