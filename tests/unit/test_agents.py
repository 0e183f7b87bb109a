"""Agent maths: targets with the subset min, EBSAC's Eq. 7 targets, α, checkpoints, acting."""

import subprocess
import sys
from itertools import combinations

import numpy as np
import pytest
import torch

from shared.rl.agents import make_agent
from shared.rl.agents.step import ModuleNets
from shared.rl.config import AGENTS, agent_config
from shared.rl.replay import TorchBatch

OBS, ACT, B = 6, 2, 16


def batch(seed=0, b=B, done=None):
    g = torch.Generator().manual_seed(seed)
    return TorchBatch(
        obs=torch.randn(b, OBS, generator=g),
        action=torch.rand(b, ACT, generator=g) * 2 - 1,
        reward=torch.rand(b, generator=g),
        next_obs=torch.randn(b, OBS, generator=g),
        done=torch.zeros(b) if done is None else done,
        cost=torch.zeros(b),
    )


def small(name, **kw):
    return make_agent(agent_config(name, "small", device="cpu", **kw), OBS, ACT, seed=3)


class Fixed(torch.nn.Module):
    """A stand-in target critic: member i outputs `values[i]` for every input (a parameter
    with the members first, as an ensemble's: a target over a subset evaluates those alone)."""

    def __init__(self, values):
        super().__init__()
        self.values = torch.nn.Parameter(values, requires_grad=False)

    def forward(self, obs, action, taus=None):
        v = self.values
        return v.unsqueeze(1).expand(v.shape[0], obs.shape[0], *v.shape[1:])


def deterministic_next_action(agent):
    agent.actor.sample = lambda obs, generator=None, eps=None: (
        torch.zeros(obs.shape[0], ACT),
        torch.full((obs.shape[0],), -2.0),
    )


def target(agent, b, subset=None, **kw):
    """The agent's TD target on its own modules, with the draws of one update (subset fixed)."""
    draws = agent.draw(b, **kw)
    if subset is not None:
        draws["subset"] = torch.tensor(subset)
    return agent.td_target(ModuleNets(agent), b, draws, agent.alpha)


@pytest.mark.parametrize("name", AGENTS)
def test_every_agent_updates_and_acts(name):
    agent = small(name)
    kwargs = {"examples": torch.randn(B, OBS)} if name == "ebsac" else {}
    stats = agent.update(batch(), **kwargs)
    assert stats and all(np.isfinite(v) for v in stats.values()), stats
    assert agent.updates == 1
    a = agent.act(np.zeros(OBS, np.float32))
    assert a.shape == (ACT,) and np.all(np.abs(a) <= 1)
    assert agent.act(np.zeros((4, OBS), np.float32), deterministic=True).shape == (4, ACT)


def test_subset_is_drawn_without_replacement_and_covers_all_pairs():
    agent = small("redq", n_critics=5, target_subset=2)
    seen = set()
    for _ in range(400):
        idx = agent.sample_subset().tolist()
        assert len(idx) == 2 and len(set(idx)) == 2
        seen.add(tuple(sorted(idx)))
    assert seen == set(combinations(range(5), 2))


def test_sac_target_is_the_min_over_the_sampled_subset():
    agent = small("redq", n_critics=4, target_subset=2)
    agent.critic_target = Fixed(torch.tensor([5.0, 1.0, 3.0, 2.0]))
    deterministic_next_action(agent)
    b = batch(done=torch.tensor([0.0, 1.0] * (B // 2)))
    y = target(agent, b, subset=[0, 2])["y"]
    alpha = agent.alpha.item()
    expected = b.reward + 0.99 * (1 - b.done) * (3.0 + 2.0 * alpha)  # min(5, 3) − α·(−2)
    torch.testing.assert_close(y, expected)


def test_dredq_target_is_the_elementwise_min_per_quantile():
    agent = small("dredq", n_critics=3, target_subset=2, n_target_quantiles=3)
    # member 0 is low on quantile 0, member 1 low on quantile 2: the min mixes members
    values = torch.tensor([[0.0, 5.0, 9.0], [4.0, 6.0, 1.0], [-9.0, -9.0, -9.0]])
    agent.critic_target = Fixed(values)
    deterministic_next_action(agent)
    b = batch()
    t = target(agent, b, subset=[0, 1])
    y, weights = t["y"], t["weights"]
    alpha = agent.alpha.item()
    expected = b.reward[:, None] + 0.99 * (torch.tensor([0.0, 5.0, 1.0]) + 2.0 * alpha)
    torch.testing.assert_close(y, expected)
    torch.testing.assert_close(weights.sum(-1), torch.ones(B))


def test_ebsac_targets_follow_eq_7():
    agent = small("ebsac", n_critics=2, success_target=1.0)
    agent.critic_target = Fixed(torch.tensor([0.4, 0.6]))
    deterministic_next_action(agent)
    done = torch.zeros(B)
    done[:4] = 1.0  # violations
    b = batch(done=done)
    b = b._replace(reward=torch.full((B,), 0.05)) if hasattr(b, "_replace") else b
    examples = torch.randn(5, OBS)
    t = target(agent, b, examples=examples)
    obs, actions, y = t["obs"], t["action"], t["y"]
    assert obs.shape == (B + 5, OBS) and actions.shape == (B + 5, ACT)
    alpha = agent.alpha.item()
    torch.testing.assert_close(y[:4], torch.full((4,), -1.0))  # −1 on a violation, no bootstrap
    # no reward is used, and a non-violation (e.g. reaching T) bootstraps: no done flag
    torch.testing.assert_close(y[4:B], torch.full((B - 4,), 0.99 * (0.4 + 2.0 * alpha)))
    torch.testing.assert_close(y[B:], torch.ones(5))  # K_ex on the success examples
    with pytest.raises(ValueError, match="examples"):
        agent.update(b)


def test_ebsac_reset_score():
    agent = small("ebsac", success_target=1.0)
    agent.critic_target = Fixed(torch.tensor([1.0, 1.0]))
    assert agent.reset_score(torch.zeros(3, OBS), torch.zeros(3, ACT)).tolist() == [1.0] * 3
    agent.critic_target = Fixed(torch.tensor([-1.0, -1.0]))
    assert agent.reset_score(torch.zeros(1, OBS), torch.zeros(1, ACT)).tolist() == [0.0]


@pytest.mark.parametrize("entropy_gap, direction", [(+1.0, -1), (-1.0, +1)])
def test_entropy_temperature_moves_toward_the_target(entropy_gap, direction):
    agent = small("sac")
    target = agent.target_entropy
    log_pi = torch.full((B,), -(target + entropy_gap))  # entropy = target + gap
    before = agent.alpha.item()
    for _ in range(20):
        agent.step_multipliers(log_pi, {})
    assert np.sign(agent.alpha.item() - before) == direction


def test_deterministic_action_is_tanh_of_the_mean():
    agent = small("sac")
    obs = np.random.default_rng(0).normal(size=(3, OBS)).astype(np.float32)
    with torch.no_grad():
        mean, _ = agent.actor(torch.from_numpy(obs))
    np.testing.assert_allclose(
        agent.act(obs, deterministic=True), torch.tanh(mean).numpy(), rtol=1e-6
    )


def test_policy_state_moves_only_the_actor():
    learner, acting = small("dredq"), small("dredq")
    learner.update(batch())
    acting.load_policy_state(learner.policy_state())
    obs = np.ones(OBS, np.float32)
    np.testing.assert_array_equal(acting.act(obs, True), learner.act(obs, True))
    assert acting.updates == 1


CHILD = """
import sys, torch, numpy as np
from shared.rl.agents import make_agent
from shared.rl.config import agent_config
state = torch.load(sys.argv[1], weights_only=False)
agent = make_agent(agent_config(state["name"], "small", device="cpu"), state["dims"][0],
                   state["dims"][1], seed=999)  # another seed: the checkpoint must override it
agent.load_state_dict(state["agent"])
out = {"action": agent.act(state["obs"]), "stats": agent.update(state["batch"], **state["kw"]),
       "params": [p.detach().clone() for p in agent.critic.parameters()]}
torch.save(out, sys.argv[2])
"""


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["sac", "dredq", "ebsac"])
def test_checkpoint_round_trip_in_a_fresh_process(name, tmp_path):
    agent = small(name)
    kw = {"examples": torch.randn(B, OBS)} if name == "ebsac" else {}
    for seed in range(3):
        agent.update(batch(seed), **kw)
    obs, next_batch = np.full(OBS, 0.3, np.float32), batch(7)
    torch.save(
        {
            "name": name,
            "dims": (OBS, ACT),
            "agent": agent.state_dict(),
            "obs": obs,
            "batch": next_batch,
            "kw": kw,
        },
        tmp_path / "ckpt.pt",
    )
    subprocess.run(
        [sys.executable, "-c", CHILD, str(tmp_path / "ckpt.pt"), str(tmp_path / "out.pt")],
        check=True,
        timeout=110,
    )
    child = torch.load(tmp_path / "out.pt", weights_only=False)
    np.testing.assert_array_equal(child["action"], agent.act(obs))  # same RNG stream
    stats = agent.update(next_batch, **kw)
    assert child["stats"] == stats
    for a, b in zip(child["params"], agent.critic.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_bad_configuration():
    with pytest.raises(ValueError, match="unknown agent"):
        agent_config("ppo")
    with pytest.raises(ValueError, match="target_subset"):
        agent_config("redq", target_subset=11)
    with pytest.raises(ValueError, match="n_critic"):
        agent_config("sac", n_critic=3)
    with pytest.raises(ValueError, match="device 'tpu': expected auto, cpu, cuda"):
        agent_config("sac", device="tpu")  # the spelling, where the config is made
    assert agent_config("sac", device="cuda:1").device == "cuda:1"  # may exist where it runs
