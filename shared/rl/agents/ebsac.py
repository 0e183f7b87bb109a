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
    """SAC's networks and actor loss; the critic target of Eq. 7 instead of the reward's."""

    config: EBSACConfig

    def draw(
        self, batch: TorchBatch, examples: torch.Tensor | None = None, **_
    ) -> dict[str, torch.Tensor]:
        """a′ ~ π(·|s′), the subset M, a* ~ π(·|s*), a ~ π(·|s); and the examples s*."""
        if examples is None:
            raise ValueError(
                "EBSAC.update needs examples=: a batch of success-example "
                "observations (the trainer samples them from S*)"
            )
        b = batch.obs.shape[0]
        eps_next, subset = self.noise(b), self.sample_subset()
        eps_examples = self.noise(examples.shape[0])
        return {
            "eps_next": eps_next,
            "subset": subset,
            "examples": examples,
            "eps_examples": eps_examples,
            "eps_pi": self.noise(b),
        }

    def td_target(self, nets, batch: TorchBatch, draws, alpha) -> dict[str, torch.Tensor]:
        """The combined batch of Eq. 7: observations, actions, targets; replay rows first."""
        cfg = self.config
        examples = draws["examples"]
        # c: −1 on a violation (the only terminal in the reset agent's buffer), else 0 — the
        # extrinsic reward is never used.
        c = cfg.violation_value * batch.done
        y_replay = self.target_q(  # c + γ(1 − d)(min Q̄ − α log π)
            nets, batch.next_obs, c, batch.done, draws["eps_next"], draws["subset"], alpha
        )
        example_actions, _ = nets.sample(examples, draws["eps_examples"])  # a* ~ π(·|s*)
        y_examples = torch.full((examples.shape[0],), cfg.success_target, device=examples.device)
        return {
            "obs": torch.cat([batch.obs, examples]),
            "action": torch.cat([batch.action, example_actions]),
            "y": torch.cat([y_replay, y_examples]),
        }

    def q_stats(self, q: torch.Tensor, b: int) -> dict[str, torch.Tensor]:
        return {"q_mean": q[:, :b].mean(), "q_example_mean": q[:, b:].mean()}

    @torch.no_grad()
    def reset_score(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Early-abort score of SRRL (Eq. 8, SPEC §3): R = (mean_i Q̄_i(s, a) + 1)/(K_ex + 1),
        target critics; ~1 where success is near, ~0 where a violation is certain. (B,)"""
        return (self.q_value(obs, action, target=True) + 1.0) / (self.config.success_target + 1.0)
