"""The agents (SPEC §2), one file each; `make_agent` picks one from its configuration."""

from __future__ import annotations

from ..config import SACConfig
from ..perf import route_matmuls
from .base import Agent


def make_agent(config: SACConfig, obs_dim: int, act_dim: int, seed: int = 0) -> Agent:
    """The agent named by `config.agent` (variants share a file: redq/lnt → SAC, dsac → DREDQ).
    First routes this process's fp32 CPU matmuls (rl/perf.py: oneDNN where that is faster and
    exact), so that every process of a run, and the in-process trainer, computes alike."""
    route_matmuls()
    name = config.agent
    if name in ("sac", "redq", "lnt"):
        from .sac import SAC as cls
    elif name in ("dredq", "dsac"):
        from .dredq import DREDQ as cls
    elif name == "wcsac":
        from .wcsac import WCSAC as cls
    elif name == "ebsac":
        from .ebsac import EBSAC as cls
    else:
        raise ValueError(f"unknown agent {name!r}")
    return cls(config, obs_dim, act_dim, seed)


__all__ = ["Agent", "make_agent"]
