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
from ..quantiles import quantile_huber_loss, sample_taus, taus_from_uniform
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

    def uniform(self, batch: int, n: int) -> torch.Tensor:
        """The uniform draws (B, n) of one `sample_taus` (quantiles.taus_from_uniform)."""
        return torch.rand((batch, n), generator=self.generator, device=self.device)

    def draw(self, batch: TorchBatch, **_) -> dict[str, torch.Tensor]:
        """The update's random numbers, in the order it uses them: the target fractions τ′, a′,
        the subset M, the critics' fractions τ, the actor's fractions, a ~ π(·|s)."""
        cfg, b = self.config, batch.obs.shape[0]
        u_next = self.uniform(b, cfg.n_target_quantiles)
        eps_next, subset = self.noise(b), self.sample_subset()
        u_critic = self.uniform(b, cfg.n_quantiles)
        u_actor = self.uniform(b, cfg.n_actor_quantiles)
        return {
            "u_next": u_next,
            "eps_next": eps_next,
            "subset": subset,
            "u_critic": u_critic,
            "u_actor": u_actor,
            "eps_pi": self.noise(b),
        }

    def td_target(self, nets, batch: TorchBatch, draws, alpha) -> dict[str, torch.Tensor]:
        """Eq. 3: y_j = r + γ(1 − d)·[min_{m∈M} Z̄_m(s′, a′; τ̂′_j) − α log π(a′|s′)] with the
        min taken element-wise per quantile; the target (B, H′) and its weights p′ (B, H′)."""
        _, tau_hats_next, weights_next = taus_from_uniform(draws["u_next"])
        next_action, next_log_pi = nets.sample(batch.next_obs, draws["eps_next"])
        z_next = nets.critic_target(
            batch.next_obs, next_action, tau_hats_next, members=draws["subset"]
        )  # (M, B, H′): the subset's members only
        z_next = z_next.min(0).values - alpha * next_log_pi.unsqueeze(-1)
        not_done = (1.0 - batch.done).unsqueeze(-1)
        y = batch.reward.unsqueeze(-1) + self.config.gamma * not_done * z_next
        return {"y": y, "weights": weights_next}

    def critic_loss(self, nets, batch: TorchBatch, draws, target):
        """The quantile Huber loss (Eq. 4), κ = 0.01, the targets weighted by p′."""
        _, tau_hats, _ = taus_from_uniform(draws["u_critic"])  # (B, H)
        z = nets.critic(batch.obs, batch.action, tau_hats)  # (N, B, H)
        loss = quantile_huber_loss(z, target["y"], tau_hats, target["weights"], self.config.kappa)
        return loss, {"q_mean": z.detach().mean()}

    def actor_loss(self, nets, batch: TorchBatch, draws, alpha):
        """Eq. 5–6: α log π − Υ, Υ = Σ_k p_k Z′(s, a; τ′_k), Z′ the mean over the ensemble, τ′ the
        risk measure's fractions (CVaR: K midpoints scaled into (0, η)); the critics' parameters
        get no gradient. Returns (loss, (log π, stats))."""
        cfg = self.config
        _, tau_hats_actor, weights_actor = taus_from_uniform(draws["u_actor"])
        taus_risk = risk_fractions(tau_hats_actor, cfg.risk_measure, cfg.risk_param)
        a_pi, log_pi = nets.sample(batch.obs, draws["eps_pi"])
        z_pi = nets.critic_frozen(batch.obs, a_pi, taus_risk)  # (N, B, K)
        z_pi = z_pi.mean(0) if cfg.actor_reduce == "mean" else z_pi.min(0).values  # (B, K)
        risk = (weights_actor * z_pi).sum(-1)  # Υ(s, a, η): (B,)
        return (alpha * log_pi - risk).mean(), (log_pi, {"risk": risk.detach().mean()})

    @torch.no_grad()
    def q_value(self, obs: torch.Tensor, action: torch.Tensor, target: bool = True) -> torch.Tensor:
        """Risk measure of the ensemble-mean return distribution at (s, a): (B,)."""
        cfg = self.config
        critic = self.critic_target if target else self.critic
        _, tau_hats, weights = self.taus(cfg.n_actor_quantiles, obs.shape[0])
        z = critic(obs, action, risk_fractions(tau_hats, cfg.risk_measure, cfg.risk_param))
        return (weights * z.mean(0)).sum(-1)
