"""Real in-process SRRL runs: DREDQ + EBSAC, the baselines, the run folder and --resume."""

import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import torch

from shared.rl.config import agent_config
from shared.srrl.config import SRRLRunConfig
from shared.srrl.events import Role
from shared.storage import checkpoint
from shared.train.srrl import SRRLTrainer
from shared.train.srrl_run import train_srrl

FAST_ENV = {"lidar_rays": 32}  # the algorithm is unchanged; the network inputs are smaller
EVAL_KEYS = {
    "hard_resets",
    "forward_return_mean",
    "soft_reset_share_last100",
    "forward_violations",
    "reset_violations",
}


def short_run(steps=1500, **overrides):
    return SRRLRunConfig(
        steps=steps,
        seed=3,
        env_kwargs=FAST_ENV,
        eval_every=500,
        eval_episodes=1,
        log_every=250,
        checkpoint_every=500,
        forward_step_limit=60,
        reset_step_limit=60,
        abort_min_reset_steps=150,
        abort_min_forward_steps=5,
        **overrides,
    )


def lines(folder: Path) -> list[dict]:
    return [json.loads(s) for s in (folder / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.timeout(900)
def test_dredq_ebsac_run_counters_match_the_event_log(tmp_path):
    forward = agent_config("dredq", "small", warmup_steps=200, device="cpu")
    reset = agent_config("ebsac", "small", warmup_steps=100, device="cpu", n_examples=50)
    run = short_run()
    tr = SRRLTrainer(run, forward, reset)
    tr.start()
    while tr.steps < run.steps:
        tr.step()
    c = tr.machine.counters
    events = Counter(e[0] for e in c.log)
    causes = Counter(e[1] for e in c.log if e[0] == "hard_reset")
    assert c.forward_episodes > 5 and c.resets_requested > 3 and c.hard_resets > 0
    assert c.forward_steps + c.reset_steps == run.steps
    assert events["soft_reset"] == c.soft_reset_successes
    assert events["abort"] == c.rejected_actions
    assert events["abort"] + events["forward_limit"] == c.resets_requested
    assert sum(causes.values()) == c.hard_resets
    assert dict(causes) == {k: v for k, v in c.hard_resets_by_cause.items() if v}
    assert len(c.forward_returns) == c.forward_episodes
    # every executed step is in exactly one buffer; the forward buffer also holds the bridges
    assert len(tr.buffers[Role.RESET]) == c.reset_steps
    assert len(tr.buffers[Role.FORWARD]) - c.forward_steps in range(c.rejected_actions + 1)
    assert tr.agents[Role.FORWARD].updates > 0 and tr.agents[Role.RESET].updates > 0


@pytest.mark.timeout(900)
def test_run_folder_eval_lines_plot_and_baselines(tmp_path):
    out = tmp_path / "srrl"
    forward = agent_config("sac", "small", warmup_steps=100, device="cpu")
    reset = agent_config("ebsac", "small", warmup_steps=100, device="cpu", n_examples=50)
    summary = train_srrl(short_run(600), forward, reset, out)
    assert summary["step"] == 600
    evals = [m for m in lines(out) if m["kind"] == "eval"]
    assert [m["step"] for m in evals] == [500, 600]
    assert all(m.keys() >= EVAL_KEYS for m in evals)
    assert {m["kind"] for m in lines(out)} >= {"episode", "counters", "eval"}
    for name in ("config.yaml", "trajectories.json", "checkpoints/latest.pt"):
        assert (out / name).exists(), name
    assert list((out / "tb").iterdir())
    subprocess.run(
        [sys.executable, "-m", "shared.cli", "plot", "trajectories", str(out)],
        check=True,
        timeout=120,
    )
    assert (out / "trajectories.png").stat().st_size > 10_000
    # the baselines are configurations of the same loop
    ext = train_srrl(short_run(300, framework="external"), forward, None, tmp_path / "ext")
    assert ext["reset_steps"] == 0 and ext["hard_resets_episode_end"] > 0
    lnt_reset = agent_config("lnt", "small", warmup_steps=50, device="cpu")
    lnt = train_srrl(short_run(400), forward, lnt_reset, tmp_path / "lnt")
    assert lnt["reset_steps"] > 0
    # stop_at_return: the first eval whose forward return reaches the bar ends the run there,
    # checkpointed (as the standalone trainer; until 2026-12-24 SRRL runs ignored it)
    stop = tmp_path / "stop"
    summary = train_srrl(short_run(1500, stop_at_return=-1e9), forward, reset, stop)
    evals = [m["step"] for m in lines(stop) if m["kind"] == "eval"]
    assert summary["step"] == 500 and evals == [500]
    assert checkpoint.load(stop / "checkpoints/latest.pt", checkpoint.TRAINER)["step"] == 500


def _cli(*args):
    cmd = [sys.executable, "-m", "shared.cli", "--log-level", "WARNING", "train", *args]
    subprocess.run(cmd, check=True, timeout=600)


@pytest.mark.timeout(900)
def test_resume_continues_exactly(tmp_path):
    common = [
        "--framework",
        "srrl",
        "--forward",
        "sac",
        "--reset",
        "ebsac",
        "--profile",
        "small",
        "--seed",
        "5",
        "--env-kwargs",
        json.dumps(FAST_ENV),
        "--set",
        "forward.warmup_steps=100",
        "--set",
        "reset.warmup_steps=50",
        "--set",
        "reset.n_examples=40",
        "--set",
        "forward_step_limit=50",
        "--set",
        "reset_step_limit=50",
        "--set",
        "abort_min_reset_steps=100",
        "--set",
        "eval_every=200",
        "--set",
        "eval_episodes=1",
        "--set",
        "checkpoint_every=300",
        "--set",
        "log_every=120",  # not a divisor of checkpoint_every: stats sums cross the checkpoint
    ]
    _cli(*common, "--steps", "600", "--out", str(tmp_path / "a"))
    _cli(*common, "--steps", "300", "--out", str(tmp_path / "b"))
    _cli("--resume", str(tmp_path / "b"), "--steps", "600")
    assert lines(tmp_path / "a") == lines(tmp_path / "b")
    # the update lines carry each role's mean update stats (the 360 line: 241-360, across it)
    updates = {e["step"]: e for e in lines(tmp_path / "a") if e["kind"] == "update"}
    assert {"forward/critic_loss", "forward/alpha", "reset/q_example_mean"} <= set(updates[360])
    assert all(math.isfinite(v) for k, v in updates[360].items() if "/" in k)
    a = checkpoint.load(tmp_path / "a/checkpoints/latest.pt", checkpoint.TRAINER)["trainer"]
    b = checkpoint.load(tmp_path / "b/checkpoints/latest.pt", checkpoint.TRAINER)["trainer"]
    for role in ("forward", "reset"):
        for name, net in a["agents"][role]["nets"].items():
            for key, value in net.items():
                torch.testing.assert_close(
                    value, b["agents"][role]["nets"][name][key], rtol=0, atol=0
                )
    assert a["loop"]["machine"]["counters"] == b["loop"]["machine"]["counters"]
    assert a["loop"]["machine"]["role"] == b["loop"]["machine"]["role"]
    assert a["loop"]["rng"] == b["loop"]["rng"]
    assert a["envs"]["train"]["rng"] == b["envs"]["train"]["rng"]  # the env replayed exactly
