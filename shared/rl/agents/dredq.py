"""DREDQ — the paper's agent (Algorithm 1, Eq. 3–6): REDQ's ensemble of N critics, each an IQN
quantile critic, an element-wise min over a random subset of M in the target, and an actor that
maximises a distortion risk measure (CVaR_η by default) of the ensemble-mean quantiles.
DSAC is this file with N = M = 2, UTD 1 and the actor on the min of both (the public code)."""

from __future__ import annotations

import copy

import torch

from ..config import DREDQConfig
from ..networks import EnsembleIQNCritic
from ..optim import make_optimizer
from ..quantiles import quantile_huber_loss, sample_taus
from ..replay import TorchBatch
from ..risk import risk_fractions
from .base import Agent


class DREDQ(Agent):
    def __init__(self, config: DREDQConfig, obs_dim: int, act_dim: int, seed: int = 0):
        super().__init__(config, obs_dim, act_dim, seed)
        self.critic = self.init_module(
            lambda: EnsembleIQNCritic.from_config(config.n_critics, obs_dim, act_dim, config)
        )
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)  # θ̄ ← θ
        self.critic_optim = make_optimizer(
            config.optimizer, self.critic.parameters(), config.critic_lr
        )
        self.accelerate(self.critic, self.critic_target)
        self.nets.update(critic=self.critic, critic_target=self.critic_target)
        self.optims["critic"] = self.critic_optim

    def taus(self, n: int, batch: int, scale: float = 1.0):
        return sample_taus(batch, n, self.generator, self.device, scale)

    def target_quantiles(
        self, next_obs: torch.Tensor, reward: torch.Tensor, done: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. 3: y_j = r + γ(1 − d)·[min_{m∈M} Z̄_m(s′, a′; τ̂′_j) − α log π(a′|s′)] with the
        min taken element-wise per quantile; returns (y (B, H′), the weights p′ (B, H′))."""
        cfg = self.config
        _, tau_hats_next, weights_next = self.taus(cfg.n_target_quantiles, next_obs.shape[0])
        next_action, next_log_pi = self.actor.sample(next_obs, self.generator)
        subset = self.sample_subset()  # M of N, without replacement
        z_next = self.critic_target(next_obs, next_action, tau_hats_next)  # (N, B, H′)
        z_next = z_next[subset].min(0).values - self.alpha * next_log_pi.unsqueeze(-1)
        y = reward.unsqueeze(-1) + cfg.gamma * (1.0 - done).unsqueeze(-1) * z_next
        return y, weights_next

    def update(self, batch: TorchBatch, **_) -> dict[str, float]:
        cfg = self.config
        obs, action = batch.obs, batch.action
        b = obs.shape[0]
        # --- critics: quantile Huber loss (Eq. 4), κ = 0.01, targets weighted by p′
        with torch.no_grad():
            z_target, weights_next = self.target_quantiles(
                batch.next_obs, batch.reward, batch.done
            )  # (B, H′)
        _, tau_hats, _ = self.taus(cfg.n_quantiles, b)  # (B, H)
        z = self.critic(obs, action, tau_hats)  # (N, B, H)
        critic_loss = quantile_huber_loss(z, z_target, tau_hats, weights_next, cfg.kappa)
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optim.step()
        # --- actor (Eq. 5–6): minimise α log π − Υ, Υ = Σ_k p_k Z′(s, a; τ′_k), Z′ the mean
        # over the ensemble, τ′ the risk measure's fractions (CVaR: K midpoints scaled into (0, η))
        _, tau_hats_actor, weights_actor = self.taus(cfg.n_actor_quantiles, b)
        taus_risk = risk_fractions(tau_hats_actor, cfg.risk_measure, cfg.risk_param)
        a_pi, log_pi = self.actor.sample(obs, self.generator)
        self.critic.requires_grad_(False)  # gradients flow to a, not into the critics
        z_pi = self.critic(obs, a_pi, taus_risk)  # (N, B, K)
        self.critic.requires_grad_(True)
        z_pi = z_pi.mean(0) if cfg.actor_reduce == "mean" else z_pi.min(0).values  # (B, K)
        risk = (weights_actor * z_pi).sum(-1)  # Υ(s, a, η): (B,)
        actor_loss = (self.alpha * log_pi - risk).mean()
        self.step_actor(actor_loss)
        alpha_loss = self.step_alpha(log_pi)
        return self.finish_update(
            critic_loss, actor_loss, alpha_loss, log_pi, q_mean=z.mean(), risk=risk.mean()
        )

    @torch.no_grad()
    def q_value(self, obs: torch.Tensor, action: torch.Tensor, target: bool = True) -> torch.Tensor:
        """Risk measure of the ensemble-mean return distribution at (s, a): (B,)."""
        cfg = self.config
        critic = self.critic_target if target else self.critic
        _, tau_hats, weights = self.taus(cfg.n_actor_quantiles, obs.shape[0])
        z = critic(obs, action, risk_fractions(tau_hats, cfg.risk_measure, cfg.risk_param))
        return (weights * z.mean(0)).sum(-1)
