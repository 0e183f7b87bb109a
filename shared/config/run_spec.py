"""A distributed run as one of its processes sees it: the resolved run, its pacing, and the
digest every process publishes and the supervisor compares (a mismatch is refused).

    spec = run_spec(req, "lockstep", "learner-forward", role="forward")
    spec.digest, spec.agent("forward")
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

from ..rl.config import SACConfig
from ..srrl.config import SRRLRunConfig
from .files import srrl_config_dict
from .resolve import resolve_srrl
from .settings import ConfigError, RunRequest

# Left out of the digest: the length and the reporting cadence may differ between processes,
# and so may the device (a learner on a GPU, its actor on the CPU).
_NOT_DIGESTED = ("steps", "eval_every", "eval_episodes", "checkpoint_every", "log_every")


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """A distributed run as one process sees it: the SRRL run, the agents' configs, the pacing,
    the digest every process publishes (the supervisor refuses a mismatch) and its own name."""

    run: SRRLRunConfig
    forward: SACConfig
    reset: SACConfig | None
    pacing: str
    digest: str
    name: str = ""

    def agent(self, role: str) -> SACConfig | None:
        return self.forward if role == "forward" else self.reset


def digest_of(run: SRRLRunConfig, forward: SACConfig, reset: SACConfig | None, pacing: str) -> str:
    """16 hex digits over everything that must agree between the processes of a run."""
    data = srrl_config_dict(run, forward, reset)
    for key in _NOT_DIGESTED:
        data["run"].pop(key, None)
    for section in ("forward", "reset"):
        if data[section] is not None:
            data[section].pop("device", None)  # the learner may run on a GPU, the actor not
    data["pacing"] = pacing
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def run_spec(req: RunRequest, pacing: str, name: str, role: str | None = None) -> RunSpec:
    """The run a service process `name` (`learner-forward`, `sim-r0`, …) serves."""
    resolved = resolve_srrl(dataclasses.replace(req, resume=None, steps=req.steps or 1))
    if role == "reset" and resolved.reset is None:
        raise ConfigError("--framework external has no reset agent: start no reset actor/learner")
    digest = digest_of(resolved.run, resolved.agent, resolved.reset, pacing)
    return RunSpec(resolved.run, resolved.agent, resolved.reset, pacing, digest, name)
