"""One gradient update of an actor-critic agent (Algorithm 1 of the paper): critics, then actor,
then α (and WCSAC's λ), then the targets follow — run eagerly, or captured once as one graph.

An agent supplies four pure pieces (SAC, EBSAC, DREDQ and WCSAC each write theirs):

    draws = agent.draw(batch, **kw)                          # every random number of the update
    target = agent.td_target(nets, batch, draws, alpha)      # no gradient
    loss, stats = agent.critic_loss(nets, batch, draws, target)
    loss, (log_pi, stats) = agent.actor_loss(nets, batch, draws, alpha)

and names its critic groups (`agent.critic_groups`: SAC's ("critic",), WCSAC's reward and cost
critics) and the scalars stepped after the actor, each by the optimiser of its name
(`agent.multipliers()`: log α, WCSAC's log λ too, with `agent.multiplier_loss`; Adam when
captured). The critic loss is the sum over the groups (their parameters are disjoint, so each
gets its own loss's gradient); the actor loss's stats whose name begins with "_" are handed to
the multipliers' losses, and no stat so named is reported.

`nets` calls the agent's networks: the modules themselves (eager, `ModuleNets`), or the same
modules on given parameter tensors (`ParamNets`, inside the captured graph). The draws are made
on the host, in the order the eager code always drew them, so one seed gives one run either way.

Eager (`compile: false`) is autograd's `backward()` and the optimisers' own `step()`: exactly
the updates checked against the public JAX code. Captured (`compile: true`) is the same update as
one `torch.compile(fullgraph=True)` graph — gradients by `torch.func.grad_and_value`, the
optimisers' formulas on their own state tensors (optim.adabelief_, optim.adam_), the Polyak step —
so that Inductor fuses the element-wise work of all parameters into a few kernels and no Python
runs per operation. It equals eager to float rounding (tests/unit/test_update_step.py); the
first update pays the compilation (tens of seconds on a CPU; its host code is C++ there).
"""

from __future__ import annotations

import logging
import types
from functools import partial
from typing import Any

import torch
from torch.func import functional_call, grad_and_value

from ..networks import squash
from ..optim import AdaBelief, adabelief_, adam_, adam_prepare, polyak_
from ..perf import cuda_matmul_precision

log = logging.getLogger(__name__)


def pick(params: dict[str, torch.Tensor], members: torch.Tensor | None) -> dict[str, torch.Tensor]:
    """An ensemble's parameters (N, …) reduced to `members` (M indices): the M critics alone,
    so that a target over a subset (REDQ's min over M of N) evaluates M critics, not N (the
    same numbers; DREDQ `small`: half its target critics' work, ~8 % of an update). With no
    members given or all N (SAC's M = N = 2) `params` itself: the min does not depend on order."""
    if members is None or members.shape[0] == next(iter(params.values())).shape[0]:
        return params
    return {k: v[members] for k, v in params.items()}


class ModuleNets:
    """The agent's networks as they are (eager)."""

    def __init__(self, agent):
        self.agent = agent

    def sample(self, obs: torch.Tensor, eps: torch.Tensor):
        return self.agent.actor.sample(obs, eps=eps)

    def call(self, name: str, *args, members: torch.Tensor | None = None):
        """Network `name` of `agent.nets` on `args`; an ensemble's `members` only if given (REDQ's
        target subset M)."""
        module = getattr(self.agent, name)  # (tests swap the attribute for a stand-in)
        if members is None:
            return module(*args)
        params = dict(module.named_parameters())
        picked = pick(params, members)
        return module(*args) if picked is params else functional_call(module, picked, args)

    def frozen(self, name: str, *args):
        """Network `name` with no gradient into its parameters (the actor's loss)."""
        module = getattr(self.agent, name)  # (tests swap the attribute for a stand-in)
        module.requires_grad_(False)
        try:
            return module(*args)
        finally:
            module.requires_grad_(True)

    def critic(self, *args):
        return self.call("critic", *args)

    def critic_target(self, *args, members: torch.Tensor | None = None):
        """The target critics, or only the ensemble `members` given (REDQ's subset M)."""
        return self.call("critic_target", *args, members=members)

    def critic_frozen(self, *args):
        return self.frozen("critic", *args)


class ParamNets(ModuleNets):
    """The agent's modules on given parameters: {"actor", "critic", …} → name → tensor."""

    def __init__(self, agent, params: dict[str, dict[str, torch.Tensor]]):
        self.agent, self.params = agent, params

    def sample(self, obs: torch.Tensor, eps: torch.Tensor):
        mean, log_std = functional_call(self.agent.actor, self.params["actor"], (obs,))
        return squash(mean, log_std, eps)

    def call(self, name: str, *args, members: torch.Tensor | None = None):
        params = pick(self.params[name], members)
        return functional_call(getattr(self.agent, name), params, args)

    def frozen(self, name: str, *args):
        return self.call(name, *args)  # the parameters given are plain tensors: no gradient


def own_code(method):
    """`method` on a copy of its function's code object. Dynamo keeps compiled graphs on the code
    object, so every Update's `graph` would share one cache, its limits (8 graphs a function,
    256 with `isolate_recompiles`) and its memory: in one process (a test worker, a sweep) the
    9th agent of another configuration failed to compile (fullgraph), and an agent's graphs
    outlived it. On its own code each Update's cache is its own, freed with it."""
    f = method.__func__
    code = f.__code__.replace()  # equal, not the same object
    fn = types.FunctionType(code, f.__globals__, f.__name__, f.__defaults__, f.__closure__)
    return types.MethodType(fn, method.__self__)


class Update:
    """Runs `agent`'s update, eagerly or through the captured graph (`agent.config.compile`)."""

    def __init__(self, agent):
        self.agent = agent
        self.groups = tuple(agent.critic_groups)
        self.captured = None
        self.signature: tuple | None = None  # the batch and draws of the first captured call
        # amp=tf32: the update's fp32 matmuls in TF32 on CUDA; elsewhere fp32, said once here
        # (an Update is built at the first update: an agent that only acts says nothing)
        self.tf32 = agent.config.amp == "tf32" and agent.device.type == "cuda"
        if agent.config.amp == "tf32" and not self.tf32:
            log.warning("amp=tf32 is a CUDA mode: on %s the updates run in fp32", agent.device)
        if agent.config.compile:  # (the config allows it only with AdaBelief and Adam for α)
            # On a CPU the graph's host code is C++ too (`cpp_wrapper`): Inductor then builds
            # one shared library per graph instead of one per kernel, which cuts the first
            # update's compilation by a third on 2 cores; the kernels, so the numbers, are
            # the same.
            options = {"cpp_wrapper": True} if agent.device.type == "cpu" else None
            self.captured = torch.compile(
                own_code(self.graph), fullgraph=True, dynamic=False, options=options
            )
            # Plain-tensor aliases of the parameters (same storage, updated in place).
            names = ("actor", *self.groups, *(f"{g}_target" for g in self.groups))
            self.aliases = {
                name: {k: v.detach() for k, v in agent.nets[name].named_parameters()}
                for name in names
            }
            for name in ("actor", *self.groups):  # optimiser states pair with aliases by order
                optimised = agent.optims[name].param_groups[0]["params"]
                if [id(p) for p in optimised] != [id(p) for p in agent.nets[name].parameters()]:
                    raise ValueError(
                        f"compile: the {name} optimiser does not hold its net's parameters"
                    )

    def __call__(self, batch, **kwargs: Any) -> dict[str, float]:
        agent = self.agent
        draws = agent.draw(batch, **kwargs)
        with cuda_matmul_precision("tf32" if self.tf32 else None):
            if self.captured is None:
                stats = self.eager(batch, draws)
            else:
                stats = self.run_captured(batch, draws)
        agent.updates += 1
        return agent.stats(**stats)

    def eager(self, batch, draws) -> dict[str, torch.Tensor]:
        agent, nets = self.agent, ModuleNets(self.agent)
        alpha = agent.alpha
        with torch.no_grad():
            target = agent.td_target(nets, batch, draws, alpha)
        critic_loss, critic_stats = agent.critic_loss(nets, batch, draws, target)
        for g in self.groups:
            agent.optims[g].zero_grad(set_to_none=True)
        critic_loss.backward()
        for g in self.groups:
            agent.optims[g].step()
        actor_loss, (log_pi, actor_stats) = agent.actor_loss(nets, batch, draws, alpha)
        agent.step_actor(actor_loss)
        losses = agent.step_multipliers(log_pi, actor_stats)  # α, then WCSAC's λ
        for g in self.groups:
            agent.soft_update(agent.nets[g], agent.nets[f"{g}_target"])
        return self.summary(critic_loss, actor_loss, losses, log_pi, critic_stats, actor_stats)

    def summary(self, critic_loss, actor_loss, losses, log_pi, critic_stats, actor_stats):
        """The update's stats: the losses, α, the entropy, then the agent's own (a stat of the
        agent's named "critic_loss" replaces the summed one: WCSAC's reward critics' alone)."""
        agent = self.agent
        zero = torch.zeros((), device=log_pi.device)
        out = dict(
            critic_loss=critic_loss.detach(),
            actor_loss=actor_loss.detach(),
            alpha_loss=losses.get("alpha", zero),
            alpha=agent.log_alpha.detach().exp(),
            entropy=-log_pi.detach().mean(),
        )
        for name, value in agent.multipliers().items():
            if name != "alpha":
                out[f"{name}_loss"], out[name] = losses[name], value.detach().exp()
        out.update(critic_stats)
        out.update(actor_stats)
        return {k: v for k, v in out.items() if not k.startswith("_")}

    # --- captured --------------------------------------------------------------------------------
    def run_captured(self, batch, draws) -> dict[str, torch.Tensor]:
        """The graph on this update's tensors. Dynamo's guards re-check all ~60 inputs on every
        call (~0.3 ms, ~10 % of a `small` SAC update on a CPU); only the batch and the draws can
        change between updates, so while their shapes, dtypes and devices (and grad mode and
        autocast) are those of the first call, the one compiled graph runs without its guards;
        anything else goes through them (and compiles anew if it must), and so does a call
        after a global setting changed, which Dynamo still checks without the guards. The
        agent's config — constants of the graph — is frozen."""
        tensors = [*batch, *draws.values()]
        signature = (
            torch.is_grad_enabled(),
            torch.is_autocast_enabled(),
            *((t.shape, t.dtype, t.device) for t in tensors),
        )
        state = self.state()
        if signature != self.signature:  # the first call compiles; a new shape is checked
            if self.signature is None:
                self.signature = signature
            return self.captured(self.aliases, state, batch, draws)
        try:
            with torch.compiler.set_stance("default", skip_guard_eval_unsafe=True):
                return self.captured(self.aliases, state, batch, draws)
        except RuntimeError as err:
            # A global setting the graph was compiled under changed (e.g. a matmul precision
            # flag): Dynamo refuses to recompile under that stance, before the graph runs, so
            # nothing has moved; through the guards it compiles for the new setting.
            if "skip_guard_eval_unsafe" not in str(err):
                raise
            return self.captured(self.aliases, state, batch, draws)

    def state(self) -> dict[str, Any]:
        """The optimisers' state tensors and this step's scalars, counted on the host as the
        optimisers count (read anew each update: load_state_dict replaces the tensors). The
        scalars: two per critic group, two for the actor, two per multiplier, in that order."""
        agent = self.agent
        out: dict[str, Any] = {}
        scalars = []
        for name in (*self.groups, "actor"):
            optim = agent.optims[name]
            group = optim.param_groups[0]
            states = [optim.init_state(p) for p in group["params"]]
            counts = {s["step"] for s in states}
            if len(counts) != 1:
                raise ValueError(f"compile: the {name} parameters are at different step counts")
            count = counts.pop() + 1
            for s in states:
                s["step"] = count
            out[name] = ([s["mu"] for s in states], [s["nu"] for s in states])
            scalars += AdaBelief.scalars(group, count)
        for name, value in agent.multipliers().items():
            adam, step_size, bc2_sqrt = adam_prepare(agent.optims[name], value)
            out[name] = ([adam["exp_avg"]], [adam["exp_avg_sq"]])
            scalars += [step_size, bc2_sqrt]
        out["scalars"] = torch.tensor(scalars, dtype=torch.float32).to(agent.device)
        return out

    def graph(self, params, state, batch, draws) -> dict[str, torch.Tensor]:
        """The whole update as one function of tensors (what torch.compile captures)."""
        agent, groups = self.agent, self.groups
        alpha = agent.log_alpha.detach().exp()
        s = iter(state["scalars"].unbind())
        with torch.no_grad():
            target = agent.td_target(ParamNets(agent, params), batch, draws, alpha)

        def critic_loss(critics):
            nets = ParamNets(agent, {**params, **critics})
            return agent.critic_loss(nets, batch, draws, target)

        critics = {g: params[g] for g in groups}
        grads, (loss_c, critic_stats) = grad_and_value(critic_loss, has_aux=True)(critics)
        for g in groups:
            self.apply(g, params[g], grads[g], state[g], next(s), next(s))

        def actor_loss(actor):
            nets = ParamNets(agent, {**params, "actor": actor})
            return agent.actor_loss(nets, batch, draws, alpha)

        grads, (loss_a, (log_pi, actor_stats)) = grad_and_value(actor_loss, has_aux=True)(
            params["actor"]
        )
        self.apply("actor", params["actor"], grads, state["actor"], next(s), next(s))
        log_pi = log_pi.detach()
        losses = {}
        for name, value in agent.multipliers().items():  # e.g. α ← α − λ_α ∇ α·(H(π) − H̄)
            value = value.detach()  # the same storage: adam_ steps it in place
            objective = partial(agent.multiplier_loss, name, log_pi=log_pi, aux=actor_stats)
            grad, losses[name] = grad_and_value(objective)(value)
            with torch.no_grad():
                group = agent.optims[name].param_groups[0]
                adam_([value], [grad], *state[name], next(s), next(s), group)
        with torch.no_grad():
            for g in groups:
                polyak_(params[f"{g}_target"].values(), params[g].values(), agent.config.tau)
        return self.summary(loss_c, loss_a, losses, log_pi, critic_stats, actor_stats)

    def apply(self, name, params, grads, state, step_size, bc2) -> None:
        group = self.agent.optims[name].param_groups[0]
        keys = list(params)
        with torch.no_grad():
            adabelief_(
                [params[k] for k in keys], [grads[k] for k in keys], *state, step_size, bc2, group
            )
