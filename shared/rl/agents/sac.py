"""SAC with an ensemble of N critics and a random-subset target: SAC (N = M = 2), REDQ
(Chen et al. 2021: N = 10, M = 2, UTD 10, actor on the mean of all N) and LNT's reset agent
(SAC on the reset reward) are all this file, configured (SPEC §2). The update's order (critics,
actor, α, targets) is step.py's; this file gives its targets and losses."""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from ..config import SACConfig
from ..networks import EnsembleCritic
from ..optim import make_optimizer
from ..replay import TorchBatch
from .base import Agent


class SAC(Agent):
    def __init__(self, config: SACConfig, obs_dim: int, act_dim: int, seed: int = 0):
        super().__init__(config, obs_dim, act_dim, seed)
        scheme = "lecun" if config.init == "public" else "torch"
        self.critic = self.init_module(
            lambda: EnsembleCritic(config.n_critics, obs_dim, act_dim, config.hidden, scheme)
        )
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)  # θ̄ ← θ
        self.critic_optim = make_optimizer(
            config.optimizer, self.critic.parameters(), config.critic_lr
        )
        self.accelerate(self.critic, self.critic_target)
        self.nets.update(critic=self.critic, critic_target=self.critic_target)
        self.optims["critic"] = self.critic_optim

    def draw(self, batch: TorchBatch, **_) -> dict[str, torch.Tensor]:
        """The update's random numbers, in the order it uses them: a′ ~ π(·|s′), the subset M,
        a ~ π(·|s)."""
        b = batch.obs.shape[0]
        return {"eps_next": self.noise(b), "subset": self.sample_subset(), "eps_pi": self.noise(b)}

    def td_loss(self, q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Mean over members and batch; Huber(δ) by default, as the public code."""
        y = y.expand_as(q)
        if self.config.td_loss == "huber":
            return F.huber_loss(q, y, delta=self.config.huber_delta)
        return F.mse_loss(q, y)

    def target_q(self, nets, next_obs, reward, done, eps, subset, alpha) -> torch.Tensor:
        """y = r + γ(1 − d)·(min_{m∈M} Q̄_m(s′, a′) − α log π(a′|s′)), a′ ~ π(·|s′)."""
        next_action, next_log_pi = nets.sample(next_obs, eps)
        q_next = nets.critic_target(next_obs, next_action, members=subset).min(0).values  # (B,)
        return reward + self.config.gamma * (1.0 - done) * (q_next - alpha * next_log_pi)

    def td_target(self, nets, batch: TorchBatch, draws, alpha) -> dict[str, torch.Tensor]:
        """The critics' regression batch: observations, actions and their targets y (EBSAC's
        Eq. 7 adds its success examples here)."""
        eps, subset = draws["eps_next"], draws["subset"]
        y = self.target_q(nets, batch.next_obs, batch.reward, batch.done, eps, subset, alpha)
        return {"obs": batch.obs, "action": batch.action, "y": y}

    def critic_loss(self, nets, batch: TorchBatch, draws, target):
        q = nets.critic(target["obs"], target["action"])  # (N, B)
        return self.td_loss(q, target["y"]), self.q_stats(q.detach(), batch.obs.shape[0])

    def q_stats(self, q: torch.Tensor, b: int) -> dict[str, torch.Tensor]:
        return {"q_mean": q.mean()}

    def actor_loss(self, nets, batch: TorchBatch, draws, alpha):
        """α log π(a|s) − Q(s, a), a ~ π(·|s), Q the mean (REDQ) or min of the critics, whose
        parameters get no gradient. Returns (loss, (log π, stats))."""
        a_pi, log_pi = nets.sample(batch.obs, draws["eps_pi"])
        q_pi = nets.critic_frozen(batch.obs, a_pi)
        q_pi = q_pi.mean(0) if self.config.actor_reduce == "mean" else q_pi.min(0).values
        return (alpha * log_pi - q_pi).mean(), (log_pi, {})

    @torch.no_grad()
    def q_value(self, obs: torch.Tensor, action: torch.Tensor, target: bool = True) -> torch.Tensor:
        """Mean over the ensemble of Q̄(s, a) (target critics by default): (B,)."""
        critic = self.critic_target if target else self.critic
        return critic(obs, action).mean(0)
