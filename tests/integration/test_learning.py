"""Learning checks: SAC and DREDQ (profile small, UTD 1, the captured update) swing up gymnasium's
Pendulum-v1, and SAC drives into the charging bay.

Slow (minutes on 2 CPU cores). The bar is the max over the eval lines (every 500 steps, 5
deterministic episodes each) within 15 000 steps: the best policy seen, not the last, so one
unlucky late evaluation does not fail a run that learned; the curve is in the failure message.
The run stops at the first evaluation that reaches the bar (`stop_at_return`): what the test
asks is whether it learns, and the rest of the steps would only cost CI time.
"""

from __future__ import annotations

import json
import logging
import time

import pytest

from shared.rl.config import TrainConfig, agent_config
from shared.train.standalone import train

log = logging.getLogger(__name__)

STEPS, EVAL_EVERY, SEED, BAR = 15_000, 500, 0, -300.0


@pytest.mark.slow
@pytest.mark.timeout(1500)
@pytest.mark.parametrize("agent", ["sac", "dredq"])
def test_reaches_pendulum_bar(agent, tmp_path):
    run = TrainConfig(
        env_id="Pendulum-v1",
        steps=STEPS,
        seed=SEED,
        eval_every=EVAL_EVERY,
        eval_episodes=5,
        checkpoint_every=STEPS,
        log_every=2_500,
        stop_at_return=BAR,
    )
    started = time.perf_counter()
    train(run, agent_config(agent, "small", utd=1, compile=True), tmp_path)
    wall_s = time.perf_counter() - started
    lines = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    curve = [(e["step"], round(e["return_mean"], 1)) for e in lines if e["kind"] == "eval"]
    log.warning(
        "%s on Pendulum-v1: eval return_mean per step %s, wall %.0f s", agent, curve, wall_s
    )
    best = max(r for _, r in curve)
    reached_at = next((step for step, r in curve if r >= BAR), None)
    assert curve[-1][0] == (reached_at or STEPS)  # it stopped at the bar, or ran all its steps
    assert best >= BAR, f"{agent}: best eval {best} < {BAR}; curve {curve}; wall {wall_s:.0f} s"


# The uniform random policy on the bay (300 episodes of 300 steps, seeds 0-299): return mean 1.25,
# 99th percentile 4.76, max 5.9 of single episodes; a mean of 10 deterministic evaluation
# episodes ≥ 5 is a policy that drives into the bay. Seeds 1-5 of this test's run, 2026-12-25 on
# a 2-core AMD EPYC VM (Zen 5, AVX-512; at 2b56aaa, only BAY_SEED changed): the first eval ≥ 5
# at 30 k, 40 k, 25 k, 40 k, 40 k steps (seed 3: 1.2, 1.6, 2.5, 0.7, then 5.3 at 25 k; 89 s,
# two runs at once). Seed 3 is the quickest there, so CI's 2 cores spend least on it; another
# CPU rounds otherwise and takes another trajectory (seed 2 had reached 5 at ~30 k on an earlier
# VM, at 40 k on this one). The 90 k-step budget is room for that; the test stops at the first
# eval that reaches the bar. Table 1's seed-2 SAC run (5 eval episodes) ended at 9.2 at 150 k.
BAY_STEPS, BAY_BAR, BAY_SEED = 90_000, 5.0, 3


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_sac_drives_into_the_charging_bay(tmp_path):
    run = TrainConfig(
        env_id="srrl/ChargingBay-v0",
        steps=BAY_STEPS,
        seed=BAY_SEED,
        eval_every=5_000,
        eval_episodes=10,
        checkpoint_every=BAY_STEPS,
        log_every=10_000,
        stop_at_return=BAY_BAR,
    )
    started = time.perf_counter()
    train(run, agent_config("sac", "small", compile=True), tmp_path)
    wall_s = time.perf_counter() - started
    lines = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    curve = [
        (e["step"], round(e["return_mean"], 1), round(e["delta_x"], 1))
        for e in lines
        if e["kind"] == "eval"
    ]
    log.warning("sac on the bay: eval (step, return, Δx) %s, wall %.0f s", curve, wall_s)
    best = max(r for _, r, _ in curve)
    assert best >= BAY_BAR, f"best eval {best} < {BAY_BAR}; curve {curve}; wall {wall_s:.0f} s"
