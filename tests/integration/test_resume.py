"""`srrl train --resume` continues a run exactly: a run stopped at step N and resumed to 2N in a
fresh process ends with the same agent, replay and metrics.jsonl as a run that never stopped."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from shared.config.files import read_config
from shared.rl.config import TrainConfig, agent_config
from shared.storage import checkpoint
from shared.train.standalone import train

REPO = Path(__file__).resolve().parents[2]
N = 300

CASES = {
    # stopped on the checkpoint and eval grids (checkpoint_every = N)
    "sac-pendulum": ("Pendulum-v1", {}, "sac", N, N),
    # stopped off both grids: the final checkpoint and eval of the short run are extra
    "sac-pendulum-off-grid": ("Pendulum-v1", {}, "sac", N, 225),
    # the pymunk env replayed from its recorded state, EBSAC's S* and the collision counters
    "ebsac-charging-bay": ("srrl/ChargingBay-v0", {"lidar_rays": 24}, "ebsac", 150, 150),
}


def load(out: Path) -> dict:
    return checkpoint.load(out / "checkpoints" / "latest.pt", checkpoint.TRAINER)  # no pickle


def assert_same_tensors(a: dict, b: dict, where: str = "") -> None:
    assert a.keys() == b.keys(), where
    for k in a:
        if isinstance(a[k], dict):
            assert_same_tensors(a[k], b[k], f"{where}/{k}")
        elif isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), f"{where}/{k} differs"
        else:
            assert a[k] == b[k], f"{where}/{k} differs"


@pytest.mark.timeout(600)
@pytest.mark.parametrize("case", CASES)
def test_resume_is_exact(case, tmp_path):
    env_id, env_kwargs, agent, n, stop = CASES[case]
    run = TrainConfig(
        env_id=env_id,
        env_kwargs=env_kwargs,
        steps=2 * n,
        seed=7,
        eval_every=n // 2,
        eval_episodes=1,
        checkpoint_every=n,
        log_every=n // 6,
    )
    overrides = {"n_examples": 32} if agent == "ebsac" else {}
    cfg = agent_config(agent, "small", warmup_steps=n // 3, **overrides)
    a, b = tmp_path / "a", tmp_path / "b"
    train(run, cfg, a)  # A: 2N steps in one go
    train(run.model_copy(update={"steps": stop}), cfg, b)  # B: stopped at `stop` ...
    cmd = [sys.executable, "-m", "shared.cli", "train", "--resume", str(b), "--steps", str(2 * n)]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=500)
    assert done.returncode == 0, done.stderr  # ... and resumed to 2N in a fresh process

    lines_a = (a / "metrics.jsonl").read_text().splitlines()
    lines_b = (b / "metrics.jsonl").read_text().splitlines()
    evals_a = [json.loads(x) for x in lines_a if '"kind": "eval"' in x]
    evals_b = [json.loads(x) for x in lines_b if '"kind": "eval"' in x]
    assert [e["step"] for e in evals_a] == [n // 2 * k for k in range(1, 5)]
    assert evals_b == evals_a
    assert lines_b == lines_a  # every line: episodes and update stats too

    state_a, state_b = load(a), load(b)
    assert state_a["progress"]["step"] == state_b["progress"]["step"] == 2 * n
    assert_same_tensors(state_a["agent"]["nets"], state_b["agent"]["nets"], "nets")
    assert state_a["agent"]["updates"] == state_b["agent"]["updates"] == (2 * n - n // 3) * cfg.utd
    for f in ("obs", "action", "reward", "done", "cost"):
        np.testing.assert_array_equal(state_a["buffer"][f], state_b["buffer"][f])
    assert read_config(b / "config.yaml")[0]["steps"] == 2 * n  # --steps extended the run


@pytest.mark.timeout(300)
def test_a_damaged_checkpoint_falls_back_to_the_newest_intact_one(tmp_path):
    """latest.pt torn: the resume says which file is bad and goes on, exactly, from the whole
    step_<N>.pt beside it; with every file damaged it refuses in one line (exit 2)."""
    run = TrainConfig(
        env_id="Pendulum-v1",
        steps=300,
        seed=3,
        eval_every=150,
        eval_episodes=1,
        checkpoint_every=150,
        log_every=50,
    )
    cfg = agent_config("sac", "small", warmup_steps=50, hidden=(32, 32))
    a, b = tmp_path / "a", tmp_path / "b"
    train(run.model_copy(update={"steps": 450}), cfg, a)  # never stopped
    train(run, cfg, b)  # stopped at 300
    ckpts = b / "checkpoints"
    assert checkpoint.load(ckpts / "step_300.pt", checkpoint.TRAINER)["step"] == 300  # whole
    older = checkpoint.load(ckpts / "step_150.pt", checkpoint.AGENT_ONLY)  # its weights only
    assert older["step"] == 150 and set(older) == {"step", "agent", "config"}
    latest = ckpts / "latest.pt"
    latest.write_bytes(latest.read_bytes()[:4096])  # torn (a disk error, a bad copy)
    cmd = [sys.executable, "-m", "shared.cli", "train", "--resume", str(b), "--steps", "450"]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=280)
    assert done.returncode == 0, done.stderr
    assert "latest.pt is not a readable checkpoint" in done.stderr
    assert "from step_300.pt" in done.stderr
    assert (b / "metrics.jsonl").read_text() == (a / "metrics.jsonl").read_text()
    for path in ckpts.glob("*.pt"):
        path.write_bytes(path.read_bytes()[:100])
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "no intact checkpoint" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
