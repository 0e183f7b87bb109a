"""WCSAC-IQN (Yang et al. 2021): SAC plus an IQN safety critic and a worst-case cost constraint.

SAC's reward critics, one IQN critic Z_c of the discounted cost (as in Yang et al. 2023, "Safety-
constrained RL with a distributional safety critic"), and an actor that minimises
α log π − Q_r + λ·CVaR_η(Z_c) over the UPPER (worst) tail of the cost, with a multiplier
λ = exp(log λ) ≥ 0 that rises while CVaR_η exceeds the per-step cost limit.

Follows the public code (tgottwald/srrl `src/WCSAC_IQN.py`, `cfg/wcsac.yaml`) step by step:
critics, then actor, then α, then λ, then the targets (step.py runs them, eager or captured);
the same τ sampler as DREDQ.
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
from ..quantiles import quantile_huber_loss, sample_taus, taus_from_uniform
from ..replay import TorchBatch
from .base import Agent
from .dredq import DREDQ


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

    critic_groups = ("critic", "cost_critic")

    def taus(self, n: int, batch: int):
        return sample_taus(batch, n, self.generator, self.device)

    def upper_tail(self, tau_hats: torch.Tensor) -> torch.Tensor:
        """Fractions of the upper tail τ′ = 1 − η + η·τ̂ ∈ (1 − η, 1), so that with the cells'
        widths p (rows sum to 1) Σ_k p_k Z_c(τ′_k) = CVaR_η of the cost (Y23 Eq. 23). A high
        cost is the bad outcome, hence the upper tail, not DREDQ's lower one (the public
        `_sample_iota`)."""
        eta = self.config.risk_param
        return 1.0 - eta + eta * tau_hats  # (B, K)

    @staticmethod
    def cvar(z: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """CVaR_η(Z_c(s, a)) = Σ_k p_k Z_c(s, a; τ′_k) from the one member's (1, B, K): (B,)."""
        return (weights * z[0]).sum(-1)

    # The update's random numbers are DREDQ's, in the same order (the public code's): the target
    # fractions τ′, a′ ~ π(·|s′), the subset (M = N: drawn, all used), the cost critic's τ, the
    # actor's fractions, a ~ π(·|s).
    uniform = DREDQ.uniform
    draw = DREDQ.draw

    def td_target(self, nets, batch: TorchBatch, draws, alpha) -> dict[str, torch.Tensor]:
        """From one a′ ~ π(·|s′) and the target critics, SAC's target for the reward critics,
        y = r + γ(1 − d)(min_i Q̄_r,i(s′, a′) − α log π(a′|s′)), and the cost critic's
        y_c,j = c + γ_c(1 − d) Z̄_c(s′, a′; τ̂′_j), no entropy term (B, H′), weighted by p′."""
        cfg, done = self.config, batch.done
        _, tau_hats_next, weights_next = taus_from_uniform(draws["u_next"])  # (B, H′)
        next_action, next_log_pi = nets.sample(batch.next_obs, draws["eps_next"])
        q_next = nets.critic_target(batch.next_obs, next_action, members=draws["subset"])
        q_next = q_next.min(0).values  # (B,)
        y = batch.reward + cfg.gamma * (1.0 - done) * (q_next - alpha * next_log_pi)
        z_next = nets.call("cost_critic_target", batch.next_obs, next_action, tau_hats_next)[0]
        y_cost = batch.cost.unsqueeze(-1) + cfg.cost_gamma * (1.0 - done).unsqueeze(-1) * z_next
        return {"y": y, "y_cost": y_cost, "weights": weights_next}

    def critic_loss(self, nets, batch: TorchBatch, draws, target):
        """Huber(Q_r,i(s, a) − y), mean over members and batch, plus the safety critic's
        quantile Huber loss at τ̂ ∈ (0, 1) (Y23 Eq. 7); the two critics' parameters are apart."""
        cfg = self.config
        q = nets.critic(batch.obs, batch.action)  # (N, B)
        loss = F.huber_loss(q, target["y"].expand_as(q), delta=cfg.huber_delta)
        _, tau_hats, _ = taus_from_uniform(draws["u_critic"])  # (B, H)
        z_cost = nets.call("cost_critic", batch.obs, batch.action, tau_hats)  # (1, B, H)
        cost_loss = quantile_huber_loss(
            z_cost, target["y_cost"], tau_hats, target["weights"], cfg.kappa
        )
        stats = {
            "critic_loss": loss.detach(),  # the reward critics' alone
            "cost_critic_loss": cost_loss.detach(),
            "q_mean": q.detach().mean(),
            "z_cost_mean": z_cost.detach().mean(),
        }
        return loss + cost_loss, stats

    def actor_loss(self, nets, batch: TorchBatch, draws, alpha):
        """α log π − min_i Q_r,i + (λ − damp)·CVaR_η(Z_c(s, a)), a ~ π(·|s), the critics'
        parameters frozen. The public code damps λ by how far CVaR sits from d̄ at the buffer's
        actions: damp = s_damp·mean(d̄ − CVaR_η(s, a_buffer)); λ clipped to ≤ 1e2 here only.
        Returns (loss, (log π, stats)); "_cost_gap" = mean(d̄ − CVaR_η) is λ's loss's."""
        cfg = self.config
        _, tau_hats, weights = taus_from_uniform(draws["u_actor"])
        taus_risk = self.upper_tail(tau_hats)  # (B, K) in (1 − η, 1)
        with torch.no_grad():  # CVaR at the buffer's actions: the constraint's current state
            z = nets.call("cost_critic", batch.obs, batch.action, taus_risk)
            cvar_buffer = self.cvar(z, weights)
        a_pi, log_pi = nets.sample(batch.obs, draws["eps_pi"])
        q_pi = nets.critic_frozen(batch.obs, a_pi)  # (N, B)
        cvar_pi = self.cvar(nets.frozen("cost_critic", batch.obs, a_pi, taus_risk), weights)
        q_pi = q_pi.mean(0) if cfg.actor_reduce == "mean" else q_pi.min(0).values  # (B,)
        gap = (self.cost_target - cvar_buffer).mean()
        damp = cfg.damp_scale * gap
        lagrange_eff = self.lagrange.clamp(max=cfg.lagrange_clip) - damp
        loss = (alpha * log_pi - q_pi + lagrange_eff * cvar_pi).mean()
        stats = {
            "damp": damp,
            "cvar_cost": cvar_buffer.mean(),
            "cvar_cost_pi": cvar_pi.detach().mean(),
            "_cost_gap": gap,
        }
        return loss, (log_pi, stats)

    def multipliers(self) -> dict[str, torch.Tensor]:
        return {**super().multipliers(), "lagrange": self.log_lagrange}

    def multiplier_loss(self, name, value, log_pi, aux) -> torch.Tensor:
        """λ descends λ·(d̄ − CVaR_η) in log λ: it grows while CVaR_η > d̄, else shrinks."""
        if name == "lagrange":
            return value.exp() * aux["_cost_gap"]
        return super().multiplier_loss(name, value, log_pi, aux)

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
        _, tau_hats, weights = self.taus(self.config.n_actor_quantiles, obs.shape[0])
        return self.cvar(critic(obs, action, self.upper_tail(tau_hats)), weights)

    # --- checkpoints: the base class's state plus log λ
    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "log_lagrange": self.log_lagrange.detach().clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_lagrange.copy_(state["log_lagrange"])
