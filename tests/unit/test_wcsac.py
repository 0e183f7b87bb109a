"""Unit tests of the WCSAC agent (shared/rl/agents/wcsac.py): its wiring, the safety critic, the
multiplier λ, checkpoints and acting."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from shared.rl.agents import make_agent
from shared.rl.agents.wcsac import WCSAC, cost_limit_per_step
from shared.rl.config import agent_config
from shared.rl.replay import TorchBatch

OBS, ACT, B = 6, 2, 32


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny networks: one intra-op thread is ~50× faster than two on a loaded 2-CPU runner."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def config(**overrides):
    return agent_config("wcsac", "small", device="cpu", **overrides)


def random_batch(g: torch.Generator, cost: float | None = None, done: float | None = None):
    """B random transitions; `cost` / `done`, if given, the same for every row."""

    def u(*shape):
        return torch.rand(*shape, generator=g) * 2 - 1

    c = torch.rand(B, generator=g) if cost is None else torch.full((B,), cost)
    d = (torch.rand(B, generator=g) < 0.1).float() if done is None else torch.full((B,), done)
    return TorchBatch(u(B, OBS), u(B, ACT), u(B), u(B, OBS), d, c)


def train(agent: WCSAC, n: int, **batch_kw) -> dict[str, float]:
    g = torch.Generator().manual_seed(123)
    for _ in range(n):
        stats = agent.update(random_batch(g, **batch_kw))
    return stats


def test_make_agent_builds_wcsac_with_one_iqn_cost_critic():
    agent = make_agent(config(), OBS, ACT, seed=0)
    assert isinstance(agent, WCSAC)
    assert agent.critic.out.weight.shape[0] == 2  # N = 2 reward critics
    assert agent.cost_critic.w1.weight.shape[0] == 1  # one safety critic
    assert {"actor", "critic", "critic_target", "cost_critic", "cost_critic_target"} <= set(
        agent.nets
    )
    assert {"actor", "alpha", "critic", "cost_critic", "lagrange"} <= set(agent.optims)
    assert agent.lagrange.item() == pytest.approx(agent.config.init_lagrange)


def test_cost_limit_is_spread_over_the_episode_and_discounted():
    # d̄ = d(1 − γ^T)/(T(1 − γ)): T steps of cost d/T, discounted
    expected = sum(0.99**t for t in range(300)) / 300
    assert cost_limit_per_step(1.0, 0.99, 300) == pytest.approx(expected)
    assert cost_limit_per_step(2.0, 1.0, 300) == 2.0


def test_worst_case_fractions_lie_in_the_upper_tail():
    agent = make_agent(config(risk_param=0.25), OBS, ACT, seed=0)
    _, tau_hats, weights = agent.taus(agent.config.n_actor_quantiles, 64)
    taus = agent.upper_tail(tau_hats)
    assert taus.shape == weights.shape == (64, agent.config.n_actor_quantiles)
    assert (taus > 0.75).all() and (taus < 1.0).all()
    torch.testing.assert_close(weights.sum(-1), torch.ones(64))


def test_one_update_returns_finite_stats_including_the_multiplier():
    agent = make_agent(config(), OBS, ACT, seed=0)
    stats = agent.update(random_batch(torch.Generator().manual_seed(0)))
    for key in ("critic_loss", "cost_critic_loss", "actor_loss", "lagrange", "lagrange_loss"):
        assert key in stats
    assert all(math.isfinite(v) for v in stats.values()), stats
    assert stats["lagrange"] > 0
    assert agent.updates == 1


def test_multiplier_rises_when_the_cost_is_high():
    agent = make_agent(config(lagrange_lr=1e-2), OBS, ACT, seed=0)
    # done = 1: Z_c regresses straight onto c = 1, far above d̄ ≈ 0.32
    stats = train(agent, 150, cost=1.0, done=1.0)
    assert stats["cvar_cost"] > agent.cost_target
    assert agent.lagrange.item() > 1.5 * agent.config.init_lagrange


def test_multiplier_falls_toward_zero_when_there_is_no_cost():
    agent = make_agent(config(lagrange_lr=1e-2), OBS, ACT, seed=0)
    train(agent, 60, cost=0.0, done=1.0)
    assert 0.0 <= agent.lagrange.item() < 0.8 * agent.config.init_lagrange


def test_cost_quantiles_move_to_a_constant_cost():
    agent = make_agent(config(), OBS, ACT, seed=0)
    g = torch.Generator().manual_seed(7)
    probe = random_batch(g)
    taus = torch.linspace(0.05, 0.95, 8).expand(B, 8)

    def error() -> float:
        with torch.no_grad():
            z_cost = agent.cost_critic(probe.obs, probe.action, taus)  # (1, B, 8)
        return (z_cost - 0.5).abs().mean().item()

    before = error()
    train(agent, 150, cost=0.5, done=1.0)  # every return is exactly 0.5
    after = error()
    assert after < before / 3 and after < 0.1, (before, after)


def test_state_dict_round_trip_gives_identical_next_update():
    cfg = config()
    agent = make_agent(cfg, OBS, ACT, seed=0)
    train(agent, 5)
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)
    buf.seek(0)
    fresh = make_agent(cfg, OBS, ACT, seed=99)
    fresh.load_state_dict(torch.load(buf, weights_only=False))
    assert fresh.lagrange.item() == agent.lagrange.item() != cfg.init_lagrange
    batch = random_batch(torch.Generator().manual_seed(5))
    assert agent.update(batch) == fresh.update(batch)
    for name, net in agent.nets.items():
        for p, q in zip(net.parameters(), fresh.nets[name].parameters(), strict=True):
            torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_act_returns_actions_in_the_unit_box():
    agent = make_agent(config(), OBS, ACT, seed=0)
    rng = np.random.default_rng(0)
    one = agent.act(rng.normal(size=OBS) * 10)
    many = agent.act(rng.normal(size=(16, OBS)) * 10)
    greedy = agent.act(rng.normal(size=(16, OBS)) * 10, deterministic=True)
    assert one.shape == (ACT,) and many.shape == greedy.shape == (16, ACT)
    for a in (one, many, greedy):
        assert np.all(np.abs(a) <= 1.0)


def test_q_value_and_cost_value_shapes():
    agent = make_agent(config(), OBS, ACT, seed=0)
    batch = random_batch(torch.Generator().manual_seed(1))
    assert agent.q_value(batch.obs, batch.action).shape == (B,)
    assert agent.q_value(batch.obs, batch.action, target=False).shape == (B,)
    assert agent.cost_value(batch.obs, batch.action).shape == (B,)
