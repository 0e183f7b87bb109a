"""What both wirings of the SRRL loop (the in-process trainer, the services) derive the same way
outside the machine: the run's seeds, and the reset agent's early-abort score R(s, a) (Eq. 8)."""

from __future__ import annotations

from typing import Any

import numpy as np

N_SEEDS = 7


def run_seeds(seed: int) -> list[int]:
    """The run's derived seeds: 0 env, 1 eval env, 2/3 forward/reset replay, 4 the loop's
    generator (warm-up actions, retry noise), 5 S* sampling, 6 spare. Agents use seed, seed + 1."""
    return [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(seed).spawn(N_SEEDS)]


def robot_seeds(seed: int, index: int = 0) -> list[int]:
    """The seeds of robot `index` of a fleet (its env, its loop's generator): robot 0's are the
    run's (`run_seeds`: one robot runs as before), every other robot's its own stream."""
    if index == 0:
        return run_seeds(seed)
    streams = np.random.SeedSequence((seed, index)).spawn(N_SEEDS)
    return [int(c.generate_state(1)[0]) for c in streams]


def abort_score(agent: Any, obs: np.ndarray, action: np.ndarray, lnt_max_return: float) -> float:
    """R(s, a) ∈ [0, 1] of the reset agent's target critics (Eq. 8): EBSAC's
    (mean Q̄ + 1)/(K_ex + 1); LNT's (mean Q̄ + 1)/(K + 1) with K = `lnt_max_return`, the largest
    cumulative reset reward (public code: 15 = 300 steps × 0.05), not 0.05/(1 − γ)."""
    import torch  # here, not above: the supervisor imports this module for the seeds only

    o = torch.as_tensor(np.array(obs, np.float32), device=agent.device).unsqueeze(0)
    a = torch.as_tensor(np.array(action, np.float32), device=agent.device).unsqueeze(0)
    if hasattr(agent, "reset_score"):
        return float(agent.reset_score(o, a)[0])
    return float((agent.q_value(o, a)[0] + 1.0) / (lnt_max_return + 1.0))
