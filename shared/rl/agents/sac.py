"""SAC with an ensemble of N critics and a random-subset target: SAC (N = M = 2), REDQ
(Chen et al. 2021: N = 10, M = 2, UTD 10, actor on the mean of all N) and LNT's reset agent
(SAC on the reset reward) are all this file, configured (SPEC §2)."""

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

    def td_loss(self, q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Mean over members and batch; Huber(δ) by default, as the public code."""
        y = y.expand_as(q)
        if self.config.td_loss == "huber":
            return F.huber_loss(q, y, delta=self.config.huber_delta)
        return F.mse_loss(q, y)

    def target_q(
        self, next_obs: torch.Tensor, reward: torch.Tensor, done: torch.Tensor
    ) -> torch.Tensor:
        """y = r + γ(1 − d)·(min_{m∈M} Q̄_m(s′, a′) − α log π(a′|s′)), a′ ~ π(·|s′)."""
        cfg = self.config
        next_action, next_log_pi = self.actor.sample(next_obs, self.generator)
        subset = self.sample_subset()  # M of N, without replacement
        q_next = self.critic_target(next_obs, next_action)[subset].min(0).values  # (B,)
        return reward + cfg.gamma * (1.0 - done) * (q_next - self.alpha * next_log_pi)

    def update(self, batch: TorchBatch, **_) -> dict[str, float]:
        obs, action = batch.obs, batch.action
        # --- critics
        with torch.no_grad():
            y = self.target_q(batch.next_obs, batch.reward, batch.done)  # (B,)
        q = self.critic(obs, action)  # (N, B)
        critic_loss = self.td_loss(q, y)
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optim.step()
        actor_loss, alpha_loss, log_pi = self.update_actor(obs)
        return self.finish_update(critic_loss, actor_loss, alpha_loss, log_pi, q_mean=q.mean())

    def update_actor(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Minimise α log π(a|s) − Q(s, a), a ~ π(·|s), Q the mean (REDQ) or min of the critics;
        then α. Returns (actor loss, α loss, log π)."""
        a_pi, log_pi = self.actor.sample(obs, self.generator)
        self.critic.requires_grad_(False)  # gradients flow to a, not into the critics
        q_pi = self.critic(obs, a_pi)
        self.critic.requires_grad_(True)
        q_pi = q_pi.mean(0) if self.config.actor_reduce == "mean" else q_pi.min(0).values
        actor_loss = (self.alpha * log_pi - q_pi).mean()
        self.step_actor(actor_loss)
        return actor_loss.detach(), self.step_alpha(log_pi), log_pi.detach()

    @torch.no_grad()
    def q_value(self, obs: torch.Tensor, action: torch.Tensor, target: bool = True) -> torch.Tensor:
        """Mean over the ensemble of Q̄(s, a) (target critics by default): (B,)."""
        critic = self.critic_target if target else self.critic
        return critic(obs, action).mean(0)
