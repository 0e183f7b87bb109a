"""The agent contract shared by every agent: act, update, policy weights, full state.

    agent = make_agent(config, obs_dim, act_dim, seed)
    a = agent.act(obs)                                # stochastic; act(obs, True): tanh(mean)
    stats = agent.update(batch)                       # one gradient update; dict of floats
    actor.load_policy_state(agent.policy_state())     # what acting needs (actors, services)
    fresh.load_state_dict(agent.state_dict())         # everything (checkpoints)

The in-process trainer calls `update` L times per environment step; so does the learner service.
"""

from __future__ import annotations

import hashlib
import logging
import math
from typing import Any

import numpy as np
import torch

from ..config import SACConfig
from ..networks import Actor
from ..optim import make_optimizer, polyak_
from ..optim_base import Optimizer
from ..replay import TorchBatch
from .step import Update

log = logging.getLogger(__name__)

ACT_SEED_OFFSET = 7_919  # the acting generator's seed is the agent's seed + this


def resolve_device(name: str) -> torch.device:
    """`auto`: CUDA if present, else CPU; anything else is passed to torch.device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as err:
        raise ValueError(f"bad device {name!r}: {err}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} requested but CUDA is not available")
    if device.type == "cuda" and (device.index or 0) >= torch.cuda.device_count():
        n = torch.cuda.device_count()
        raise ValueError(f"device {name!r} requested but this host has {n} CUDA device(s)")
    return device


class Agent:
    """Actor, entropy temperature and the bookkeeping every agent shares. Subclasses build their
    critics in `__init__`, register them in `self.nets` / `self.optims`, and supply the pieces
    step.py runs as the update: `draw`, `td_target`, `critic_loss`, `actor_loss`, and name their
    critic groups (each with its target "<name>_target")."""

    critic_groups: tuple[str, ...] = ("critic",)

    def __init__(self, config: SACConfig, obs_dim: int, act_dim: int, seed: int = 0):
        self.config = config
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.device = resolve_device(config.device)
        # One generator for the learner's sampling (a′, subsets, τ) and one for acting, so that
        # an actor process and a learner process draw what one in-process agent draws: both
        # checkpointed. Acting runs on the CPU (actors are CPU processes next to the robot).
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.act_generator = torch.Generator().manual_seed(seed + ACT_SEED_OFFSET)
        self._init_rng = torch.Generator().manual_seed(seed + 1)  # for weight init only
        scheme = "lecun" if config.init == "public" else "torch"
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(torch.randint(0, 2**62, (1,), generator=self._init_rng)))
            self.actor = Actor(
                obs_dim, act_dim, config.hidden, config.log_std_min, config.log_std_max, scheme
            ).to(self.device)
        self.log_alpha = torch.tensor(
            math.log(config.init_alpha), device=self.device, requires_grad=True
        )
        self.target_entropy = (
            -float(act_dim) if config.target_entropy is None else config.target_entropy
        )
        self.actor_optim = make_optimizer(
            config.optimizer, self.actor.parameters(), config.actor_lr
        )
        self.alpha_optim = make_optimizer(config.alpha_optimizer, [self.log_alpha], config.alpha_lr)
        self.nets: dict[str, torch.nn.Module] = {"actor": self.actor}
        self.optims: dict[str, Optimizer] = {
            "actor": self.actor_optim,
            "alpha": self.alpha_optim,
        }
        self.updates = 0  # gradient updates done: also the policy version
        self._update = None  # step.Update, built on the first update (the critics exist then)

    def init_module(self, factory):
        """Build a module with weights drawn from the agent's own init generator."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(torch.randint(0, 2**62, (1,), generator=self._init_rng)))
            return factory().to(self.device)

    def accelerate(self, *modules: torch.nn.Module) -> None:
        """bf16 autocast inside the critics' big layers (distributional critics only), in place:
        in the eager update and inside the captured one (`compile`) alike."""
        for module in modules:
            if self.config.amp == "bf16" and hasattr(module, "amp_dtype"):
                module.amp_dtype = torch.bfloat16

    def noise(self, batch: int) -> torch.Tensor:
        """ε ~ N(0, I), (batch, |A|), for one `Actor.sample`: from the learner's generator."""
        return torch.randn((batch, self.act_dim), generator=self.generator, device=self.device)

    def sample_subset(self) -> torch.Tensor:
        """M of the N critic indices, drawn without replacement, once per update (REDQ)."""
        perm = torch.randperm(self.config.n_critics, generator=self.generator, device=self.device)
        return perm[: self.config.target_subset]

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    # --- acting ----------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action(s) in [−1, 1]^|A| for one observation (obs_dim,) or a batch (B, obs_dim)."""
        x = torch.as_tensor(np.asarray(obs, np.float32), device=self.device)
        single = x.dim() == 1
        x = x.unsqueeze(0) if single else x
        if deterministic:
            a = self.actor.deterministic(x)
        else:  # the noise is drawn on the CPU from the acting generator (device-independent)
            mean, log_std = self.actor(x)
            eps = torch.randn(mean.shape, generator=self.act_generator).to(mean.device)
            a = torch.tanh(mean + log_std.exp() * eps)  # = Actor.sample's action
        a = a.cpu().numpy()
        return a[0] if single else a

    # --- the shared tail of every update (Algorithm 1: actor, then α, then targets) --------------
    def step_actor(self, actor_loss: torch.Tensor) -> None:
        self.actor_optim.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optim.step()

    def multipliers(self) -> dict[str, torch.Tensor]:
        """The scalars stepped after the actor, each by the optimiser of its name: log α (when
        tuned); WCSAC adds log λ."""
        return {"alpha": self.log_alpha} if self.config.autotune_alpha else {}

    def multiplier_loss(
        self, name: str, value: torch.Tensor, log_pi: torch.Tensor, aux: dict
    ) -> torch.Tensor:
        """The objective multiplier `name` descends, as a function of its `value`; `aux` holds
        the actor loss's stats (its "_"-names included)."""
        return self.alpha_objective(value, log_pi)

    def step_multipliers(self, log_pi: torch.Tensor, aux: dict) -> dict[str, torch.Tensor]:
        """One optimiser step of each multiplier (eager); their losses, detached."""
        losses = {}
        for name, value in self.multipliers().items():
            loss = self.multiplier_loss(name, value, log_pi.detach(), aux)
            optim = self.optims[name]
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            losses[name] = loss.detach()
        return losses

    def alpha_objective(self, log_alpha: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
        """α·(H(π) − H̄) as a function of log α, the entropy H(π) = −mean log π taken as given."""
        return log_alpha.exp() * (-log_pi.detach().mean() - self.target_entropy)

    @torch.no_grad()
    def soft_update(self, net: torch.nn.Module, target: torch.nn.Module) -> None:
        """θ̄ ← τ θ + (1 − τ) θ̄."""
        polyak_(target.parameters(), net.parameters(), self.config.tau)

    def update(self, batch: TorchBatch, **kwargs: Any) -> dict[str, float]:
        """One gradient update (step.py runs the agent's draw/td_target/critic_loss/actor_loss,
        eagerly or captured); returns its stats as floats."""
        if self._update is None:
            self._update = Update(self)
        return self._update(batch, **kwargs)

    @staticmethod
    def stats(**values: torch.Tensor) -> dict[str, float]:
        """Named 0-d tensors → floats (as float32 values). On a GPU with a single device sync
        (not one `.item()` each); on a CPU there is no sync to save, and one `.item()` each is
        ~6× cheaper than stacking them first (8 against 50 µs for 13 stats: ~1 % of a `small`
        update there)."""
        if all(v.device.type == "cpu" for v in values.values()):
            return {k: v.float().item() for k, v in values.items()}
        numbers = torch.stack([v.detach().float().reshape(()) for v in values.values()]).tolist()
        return dict(zip(values, numbers, strict=True))

    # --- weights out and in ----------------------------------------------------------------------
    def policy_state(self, with_critic_target: bool = False) -> dict[str, Any]:
        """What an actor process needs: the actor's weights (on CPU) and their version; the
        reset role's actor also scores actions (Eq. 8), which needs the target critics."""
        nets = ["actor"] + (["critic_target"] if with_critic_target else [])
        state: dict[str, Any] = {"version": self.updates}
        for name in nets:
            module = self.nets[name]
            state[name] = {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}
        return state

    def load_policy_state(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        if "critic_target" in state:
            self.nets["critic_target"].load_state_dict(state["critic_target"])
        self.updates = int(state["version"])

    def policy_arrays(self, with_critic_target: bool = False) -> dict[str, np.ndarray]:
        """`policy_state` flattened for the wire: "actor.trunk.0.weight" → float32 array."""
        state = self.policy_state(with_critic_target)
        return {
            f"{net}.{name}": t.numpy()
            for net, tensors in state.items()
            if net != "version"
            for name, t in tensors.items()
        }

    def load_policy_arrays(self, arrays: dict[str, np.ndarray], version: int) -> None:
        """The inverse of `policy_arrays`; names or shapes that do not fit raise ValueError."""
        state: dict[str, Any] = {"version": version}
        for key, value in arrays.items():
            net, _, name = key.partition(".")
            if net not in ("actor", "critic_target") or not name:
                raise ValueError(f"unexpected weights entry {key!r}")
            state.setdefault(net, {})[name] = torch.from_numpy(np.array(value, copy=True))
        if "actor" not in state:
            raise ValueError("weights carry no actor")
        try:
            self.load_policy_state(state)
        except RuntimeError as err:  # missing/unexpected keys or shape mismatch
            raise ValueError(f"weights do not fit this agent: {err}") from None

    def state_dict(self) -> dict[str, Any]:
        """Everything to continue exactly: networks, targets, optimisers, α, RNG, counters."""
        return {
            "config": self.config.model_dump(mode="json"),
            "dims": (self.obs_dim, self.act_dim),
            "nets": {k: m.state_dict() for k, m in self.nets.items()},
            "optims": {k: o.state_dict() for k, o in self.optims.items()},
            "log_alpha": self.log_alpha.detach().clone(),
            "generator": self.generator.get_state(),
            "act_generator": self.act_generator.get_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if tuple(state["dims"]) != (self.obs_dim, self.act_dim):
            raise ValueError(
                f"checkpoint is for (obs, act) dims {state['dims']}, "
                f"this agent has {(self.obs_dim, self.act_dim)}"
            )
        for k, m in self.nets.items():
            m.load_state_dict(state["nets"][k])
        for k, o in self.optims.items():
            o.load_state_dict(state["optims"][k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.load_generator(state["generator"].cpu())  # a CPU tensor, even for CUDA
        if "act_generator" in state:  # checkpoints from before the split have none
            self.act_generator.set_state(state["act_generator"].cpu())
        self.updates = int(state["updates"])

    def load_generator(self, saved: torch.Tensor) -> None:
        """The learner's generator from a checkpoint. A CUDA generator's state (seed, offset: 16
        bytes) and a CPU one's (5056) do not fit each other: a CUDA learner's checkpoint read by
        a CPU agent (srrl eval, the heat maps), or a run resumed on the other device, seeds this
        generator from the saved state instead (its draws go on, not the same numbers)."""
        if saved.numel() == self.generator.get_state().numel():
            self.generator.set_state(saved)
            return
        digest = hashlib.sha256(saved.numpy().tobytes()).digest()
        self.generator.manual_seed(int.from_bytes(digest[:8], "little") >> 1)
        log.warning(
            "the checkpoint's learner generator is another device's: %s's is seeded from it",
            self.device,
        )
