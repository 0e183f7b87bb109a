"""EBSAC — the paper's example-based reset agent (§4.2, Eq. 7): SAC with N critics and no
reward. The critics regress to K_ex on success examples s* ∈ S* (actions from the current policy)
and to c + γ(1 − d)·(min Q̄(s′, a′) − α log π(a′|s′)) on replay, with c = −1 on a safety violation
and 0 otherwise. Replay and example batches have equal size. The replay's `done` marks violations
only: reaching T is never a terminal (paper §4.3), so the "value trace" of S* propagates."""

from __future__ import annotations

import torch

from ..config import EBSACConfig
from ..replay import TorchBatch
from .sac import SAC


class EBSAC(SAC):
    """SAC's networks and actor update; the critic target of Eq. 7 instead of the reward's."""

    config: EBSACConfig

    def critic_targets(
        self, batch: TorchBatch, examples: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The combined batch of Eq. 7: (observations, actions, targets), replay rows first."""
        cfg = self.config
        # c: −1 on a violation (the only terminal in the reset agent's buffer), else 0 — the
        # extrinsic reward is never used.
        c = cfg.violation_value * batch.done
        y_replay = self.target_q(batch.next_obs, c, batch.done)  # c + γ(1 − d)(min Q̄ − α log π)
        example_actions, _ = self.actor.sample(examples, self.generator)  # a* ~ π(·|s*)
        y_examples = torch.full((examples.shape[0],), cfg.success_target, device=self.device)
        obs = torch.cat([batch.obs, examples])
        actions = torch.cat([batch.action, example_actions])
        return obs, actions, torch.cat([y_replay, y_examples])

    def update(
        self, batch: TorchBatch, examples: torch.Tensor | None = None, **_
    ) -> dict[str, float]:
        if examples is None:
            raise ValueError(
                "EBSAC.update needs examples=: a batch of success-example "
                "observations (the trainer samples them from S*)"
            )
        b = batch.obs.shape[0]
        # --- critics on replay ∪ examples (Eq. 7; Huber by default, as the public code)
        with torch.no_grad():
            obs, actions, y = self.critic_targets(batch, examples)
        q = self.critic(obs, actions)  # (N, B + B_ex)
        critic_loss = self.td_loss(q, y)
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optim.step()
        # --- actor and α exactly as SAC, on the replay observations
        actor_loss, alpha_loss, log_pi = self.update_actor(batch.obs)
        q = q.detach()
        return self.finish_update(
            critic_loss,
            actor_loss,
            alpha_loss,
            log_pi,
            q_mean=q[:, :b].mean(),
            q_example_mean=q[:, b:].mean(),
        )

    @torch.no_grad()
    def reset_score(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Early-abort score of SRRL (Eq. 8, SPEC §3): R = (mean_i Q̄_i(s, a) + 1)/(K_ex + 1),
        target critics; ~1 where success is near, ~0 where a violation is certain. (B,)"""
        return (self.q_value(obs, action, target=True) + 1.0) / (self.config.success_target + 1.0)
