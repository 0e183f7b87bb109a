"""A role's learning from its replay, the same in every wiring (the trainers and the learner
service): L = `utd` updates per executed step once past the warm-up, each on a fresh batch."""

from __future__ import annotations

from collections.abc import Callable

import torch

from .replay import ExampleBuffer, ReplayBuffer


def ready_to_learn(agent, buffer: ReplayBuffer, role_steps: int) -> bool:
    """Past the role's warm-up, with a full batch stored."""
    cfg = agent.config
    return role_steps >= cfg.warmup_steps and len(buffer) >= cfg.batch_size


def update_once(agent, buffer: ReplayBuffer, examples: ExampleBuffer | None) -> dict[str, float]:
    """One gradient update on a fresh replay batch (and, for EBSAC, a batch of S*)."""
    cfg, kwargs = agent.config, {}
    if examples is not None and cfg.agent == "ebsac":
        ex = examples.sample(cfg.batch_size)
        kwargs["examples"] = torch.from_numpy(ex).to(agent.device)
    return agent.update(buffer.sample(cfg.batch_size).to_torch(agent.device), **kwargs)


def learn_step(
    agent,
    buffer: ReplayBuffer,
    role_steps: int,
    examples: ExampleBuffer | None,
    sink: Callable[[dict[str, float]], None] | None = None,
) -> int:
    """One executed step's learning for its role (SPEC §3): L updates once past the warm-up and
    with a full batch stored; each update's stats go to `sink`. Returns the updates done. The
    learner service uses the same two parts (`ready_to_learn` grants L, `update_once` spends
    each), so that a shutdown can cut the L short and its checkpoint keep the rest."""
    if not ready_to_learn(agent, buffer, role_steps):
        return 0
    for _ in range(agent.config.utd):
        stats = update_once(agent, buffer, examples)
        if sink is not None:
            sink(stats)
    return agent.config.utd


def add_stats(sums: dict[str, float], stats: dict[str, float]) -> None:
    """Add one update's stats into running sums, in place (the trainers' `update` lines report
    their means: `mean_stats`)."""
    for k, v in stats.items():
        sums[k] = sums.get(k, 0.0) + v


def mean_stats(sums: dict[str, float], count: int) -> dict[str, float]:
    """The means of `count` updates' summed stats; none after no update."""
    return {k: v / count for k, v in sums.items()} if count else {}
