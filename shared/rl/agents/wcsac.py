"""WCSAC-IQN (Yang et al. 2021): SAC plus an IQN safety critic and a worst-case cost constraint.

SAC's reward critics, one IQN critic Z_c of the discounted cost (as in Yang et al. 2023, "Safety-
constrained RL with a distributional safety critic"), and an actor that minimises
α log π − Q_r + λ·CVaR_η(Z_c) over the UPPER (worst) tail of the cost, with a multiplier
λ = exp(log λ) ≥ 0 that rises while CVaR_η exceeds the per-step cost limit.

Follows the public code (tgottwald/srrl `src/WCSAC_IQN.py`, `cfg/wcsac.yaml`) step by step:
critics, then actor, then α, then λ, then the targets; the same τ sampler as DREDQ.
"Y23 Eq. 7 / Eq. 23" below are the equations the public code's comments cite."""

from __future__ import annotations

import copy
import math
from typing import Any

import torch
import torch.nn.functional as F

from ..config import WCSACConfig
from ..networks import EnsembleCritic, EnsembleIQNCritic
from ..optim import make_optimizer
from ..quantiles import quantile_huber_loss, sample_taus
from ..replay import TorchBatch
from .base import Agent


def cost_limit_per_step(cost_limit: float, cost_gamma: float, steps: int) -> float:
    """The episode limit d spread evenly over T steps and discounted, the scale of Z_c:
    d̄ = d·(1 − γ_c^T) / (T·(1 − γ_c)) (the public code's `target_cost`; d̄ = d when γ_c = 1)."""
    if cost_gamma == 1.0:
        return cost_limit
    return cost_limit * (1.0 - cost_gamma**steps) / (steps * (1.0 - cost_gamma))


class WCSAC(Agent):
    def __init__(self, config: WCSACConfig, obs_dim: int, act_dim: int, seed: int = 0):
        super().__init__(config, obs_dim, act_dim, seed)
        scheme = "lecun" if config.init == "public" else "torch"
        # reward critics Q_r,i(s, a), i = 1..N (SAC's, N = 2)
        self.critic = self.init_module(
            lambda: EnsembleCritic(config.n_critics, obs_dim, act_dim, config.hidden, scheme)
        )
        # safety critic Z_c(s, a; τ): one IQN member, its quantiles of the discounted cost
        self.cost_critic = self.init_module(
            lambda: EnsembleIQNCritic.from_config(1, obs_dim, act_dim, config)
        )
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)  # θ̄ ← θ
        self.cost_critic_target = copy.deepcopy(self.cost_critic).requires_grad_(False)
        # The public code steps both critics with one AdaBelief on the summed loss; the update is
        # per element and the parameters are disjoint, so two optimisers give the same steps.
        self.critic_optim = make_optimizer(
            config.optimizer, self.critic.parameters(), config.critic_lr
        )
        self.cost_critic_optim = make_optimizer(
            config.optimizer, self.cost_critic.parameters(), config.critic_lr
        )
        # safety multiplier λ = exp(log λ), Adam as in the public code
        self.log_lagrange = torch.tensor(
            math.log(config.init_lagrange), device=self.device, requires_grad=True
        )
        self.lagrange_optim = make_optimizer("adam", [self.log_lagrange], config.lagrange_lr)
        self.cost_target = cost_limit_per_step(
            config.cost_limit, config.cost_gamma, config.episode_steps
        )  # d̄
        self.accelerate(self.critic, self.critic_target, self.cost_critic, self.cost_critic_target)
        self.nets.update(
            critic=self.critic,
            critic_target=self.critic_target,
            cost_critic=self.cost_critic,
            cost_critic_target=self.cost_critic_target,
        )
        self.optims.update(
            critic=self.critic_optim,
            cost_critic=self.cost_critic_optim,
            lagrange=self.lagrange_optim,
        )

    @property
    def lagrange(self) -> torch.Tensor:
        return self.log_lagrange.detach().exp()

    def taus(self, n: int, batch: int):
        return sample_taus(batch, n, self.generator, self.device)

    def worst_case_taus(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Fractions of the upper tail τ′ = 1 − η + η·τ̂ ∈ (1 − η, 1) and their widths p (rows
        sum to 1), so Σ_k p_k Z_c(τ′_k) = CVaR_η of the cost (Y23 Eq. 23). A high cost is the
        bad outcome, hence the upper tail, not DREDQ's lower one (the public `_sample_iota`)."""
        eta = self.config.risk_param
        _, tau_hats, weights = self.taus(self.config.n_actor_quantiles, batch)
        return 1.0 - eta + eta * tau_hats, weights  # (B, K), (B, K)

    def cvar_cost(
        self,
        critic: EnsembleIQNCritic,
        obs: torch.Tensor,
        action: torch.Tensor,
        taus_risk: torch.Tensor,
        weights: torch.Tensor,
    ) -> torch.Tensor:
        """CVaR_η(Z_c(s, a)) = Σ_k p_k Z_c(s, a; τ′_k): (B,)."""
        return (weights * critic(obs, action, taus_risk)[0]).sum(-1)

    def update(self, batch: TorchBatch, **_) -> dict[str, float]:
        cfg = self.config
        obs, action, done = batch.obs, batch.action, batch.done
        b = obs.shape[0]
        # --- targets, from one a′ ~ π(·|s′) and the target critics
        with torch.no_grad():
            _, tau_hats_next, weights_next = self.taus(cfg.n_target_quantiles, b)  # (B, H′)
            next_action, next_log_pi = self.actor.sample(batch.next_obs, self.generator)
            subset = self.sample_subset()
            q_next = self.critic_target(batch.next_obs, next_action)[subset].min(0).values  # (B,)
            # y = r + γ(1 − d)(min_i Q̄_r,i(s′, a′) − α log π(a′|s′))   (SAC)
            y = batch.reward + cfg.gamma * (1.0 - done) * (q_next - self.alpha * next_log_pi)
            z_cost_next = self.cost_critic_target(batch.next_obs, next_action, tau_hats_next)[0]
            # y_c,j = c + γ_c(1 − d) Z̄_c(s′, a′; τ̂′_j), no entropy term   (B, H′)
            z_cost_target = (
                batch.cost.unsqueeze(-1) + cfg.cost_gamma * (1.0 - done).unsqueeze(-1) * z_cost_next
            )
        # --- reward critics: Huber(Q_r,i(s, a) − y), mean over members and batch
        q = self.critic(obs, action)  # (N, B)
        critic_loss = F.huber_loss(q, y.expand_as(q), delta=cfg.huber_delta)
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optim.step()
        # --- safety critic: quantile Huber loss, τ̂ ∈ (0, 1), targets y_c weighted by p′ (Y23 Eq. 7)
        _, tau_hats, _ = self.taus(cfg.n_quantiles, b)  # (B, H)
        z_cost = self.cost_critic(obs, action, tau_hats)  # (1, B, H)
        cost_critic_loss = quantile_huber_loss(
            z_cost, z_cost_target, tau_hats, weights_next, cfg.kappa
        )
        self.cost_critic_optim.zero_grad(set_to_none=True)
        cost_critic_loss.backward()
        self.cost_critic_optim.step()
        # --- actor: minimise α log π − min_i Q_r,i + (λ − damp)·CVaR_η(Z_c(s, a)), a ~ π(·|s)
        taus_risk, weights_risk = self.worst_case_taus(b)  # (B, K) in (1 − η, 1)
        with torch.no_grad():  # CVaR at the buffer's actions: the constraint's current state
            cvar_buffer = self.cvar_cost(self.cost_critic, obs, action, taus_risk, weights_risk)
        a_pi, log_pi = self.actor.sample(obs, self.generator)
        self.critic.requires_grad_(False)  # gradients flow to a, not into the critics
        self.cost_critic.requires_grad_(False)
        q_pi = self.critic(obs, a_pi)  # (N, B)
        cvar_pi = self.cvar_cost(self.cost_critic, obs, a_pi, taus_risk, weights_risk)  # (B,)
        self.critic.requires_grad_(True)
        self.cost_critic.requires_grad_(True)
        q_pi = q_pi.mean(0) if cfg.actor_reduce == "mean" else q_pi.min(0).values  # (B,)
        # The public code damps λ by how far CVaR sits from d̄:
        # damp = s_damp·mean(d̄ − CVaR_η(s, a_buffer)); λ clipped to ≤ 1e2 here only.
        damp = cfg.damp_scale * (self.cost_target - cvar_buffer).mean()
        lagrange_eff = self.lagrange.clamp(max=cfg.lagrange_clip) - damp
        actor_loss = (self.alpha * log_pi - q_pi + lagrange_eff * cvar_pi).mean()
        self.step_actor(actor_loss)
        alpha_loss = self.step_alpha(log_pi)
        # --- multiplier: descend λ·(d̄ − CVaR_η) in log λ: λ grows while CVaR_η > d̄, else shrinks
        lagrange_loss = self.log_lagrange.exp() * (self.cost_target - cvar_buffer).mean()
        self.lagrange_optim.zero_grad(set_to_none=True)
        lagrange_loss.backward()
        self.lagrange_optim.step()
        self.soft_update(self.cost_critic, self.cost_critic_target)
        return self.finish_update(
            critic_loss,
            actor_loss,
            alpha_loss,
            log_pi,
            cost_critic_loss=cost_critic_loss,
            lagrange_loss=lagrange_loss.detach(),
            lagrange=self.lagrange,
            damp=damp,
            q_mean=q.mean(),
            z_cost_mean=z_cost.mean(),
            cvar_cost=cvar_buffer.mean(),
            cvar_cost_pi=cvar_pi.mean(),
        )

    @torch.no_grad()
    def q_value(self, obs: torch.Tensor, action: torch.Tensor, target: bool = True) -> torch.Tensor:
        """Mean over the reward critics of Q̄_r(s, a) (target critics by default): (B,)."""
        critic = self.critic_target if target else self.critic
        return critic(obs, action).mean(0)

    @torch.no_grad()
    def cost_value(
        self, obs: torch.Tensor, action: torch.Tensor, target: bool = True
    ) -> torch.Tensor:
        """CVaR_η of the discounted cost at (s, a), the quantity held below d̄: (B,)."""
        critic = self.cost_critic_target if target else self.cost_critic
        return self.cvar_cost(critic, obs, action, *self.worst_case_taus(obs.shape[0]))

    # --- checkpoints: the base class's state plus log λ
    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "log_lagrange": self.log_lagrange.detach().clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_lagrange.copy_(state["log_lagrange"])
