"""The agents' optimisers: AdaBelief with optax's exact update, torch.optim.Adam's update, and a
by-name factory; both on optim_base.Optimizer (torch.optim's layout, without torch.optim)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch

from .optim_base import Optimizer

OPTIMIZERS = ("adabelief", "adam")


class AdaBelief(Optimizer):
    """`optax.adabelief` (= chain(scale_by_belief, scale_by_learning_rate)) as a torch optimiser.

    The public reference (tgottwald/srrl, environment.yaml) pins optax==0.1.9, whose
    `optax/_src/transform.py::scale_by_belief` computes, per element, with t the step count:

        mu_t = b1·mu_{t-1} + (1 − b1)·g_t
        s_t  = b2·s_{t-1} + (1 − b2)·(g_t − mu_{t-1})² + eps_root      # eps_root is stored in s
        update = −lr · (mu_t / (1 − b1^t)) / (sqrt(s_t / (1 − b2^t)) + eps)

    The belief term of optax 0.1.9 uses the *previous* mean mu_{t-1}; optax PR #1130
    (Nov 2024, optax ≥ 0.2.4) switched to the new mean mu_t, as in Algorithm 2 of Zhuang
    et al. (2020). `new_mu_in_belief=True` selects that later form; the default reproduces
    the reference's runs. Neither form has weight decay (optax.adabelief has none).
    """

    def __init__(
        self,
        params: Iterable[torch.Tensor] | Iterable[dict[str, Any]],
        lr: float = 3e-4,
        b1: float = 0.9,
        b2: float = 0.999,
        eps: float = 1e-16,
        eps_root: float = 1e-16,
        new_mu_in_belief: bool = False,
    ) -> None:
        if not lr >= 0.0:
            raise ValueError(f"AdaBelief: lr must be >= 0, got {lr}")
        if not (0.0 <= b1 < 1.0 and 0.0 <= b2 < 1.0):
            raise ValueError(f"AdaBelief: b1, b2 must lie in [0, 1), got {b1}, {b2}")
        if not (eps >= 0.0 and eps_root >= 0.0):
            raise ValueError(f"AdaBelief: eps, eps_root must be >= 0, got {eps}, {eps_root}")
        defaults = dict(
            lr=lr, b1=b1, b2=b2, eps=eps, eps_root=eps_root, new_mu_in_belief=new_mu_in_belief
        )
        super().__init__(params, defaults)

    def prepare(self, group: dict[str, Any]) -> tuple[list, list, list, list, list[int]]:
        """Count one more step for every parameter of `group` that has a gradient (creating its
        state on the first); returns (params, grads, mus, nus, counts)."""
        params, grads, mus, nus, counts = [], [], [], [], []
        for p in group["params"]:
            if p.grad is None:
                continue
            if p.grad.is_sparse:
                raise RuntimeError("AdaBelief does not support sparse gradients")
            state = self.init_state(p)
            state["step"] += 1
            params.append(p)
            grads.append(p.grad)
            mus.append(state["mu"])
            nus.append(state["nu"])
            counts.append(state["step"])
        return params, grads, mus, nus, counts

    def init_state(self, p: torch.Tensor) -> dict[str, Any]:
        state = self.state[p]
        if not state:
            # `step` is a Python int: exact bias corrections, no device sync, and
            # load_state_dict leaves the "step" key untouched.
            state["step"] = 0
            state["mu"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["nu"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        return state

    @staticmethod
    def scalars(group: dict[str, Any], count: int) -> tuple[float, float]:
        """(step size −lr/(1 − b1^t), bias correction 1 − b2^t) at step count t."""
        return -group["lr"] / (1.0 - group["b1"] ** count), 1.0 - group["b2"] ** count

    def _step_group(self, group: dict[str, Any]) -> None:
        params, grads, mus, nus, counts = self.prepare(group)
        # Counts only differ for parameters added mid-run: one update per distinct count.
        for count in sorted(set(counts)):
            pick = [i for i, c in enumerate(counts) if c == count]
            step_size, bc2 = self.scalars(group, count)
            adabelief_(
                [params[i] for i in pick],
                [grads[i] for i in pick],
                [mus[i] for i in pick],
                [nus[i] for i in pick],
                step_size,
                bc2,
                group,
            )


def adabelief_(params, grads, mus, nus, step_size, bc2, group: dict[str, Any]) -> None:
    """AdaBelief's update of `params` in place (the formula in `AdaBelief`'s docstring).

    `step_size` = −lr/(1 − b1^t) and `bc2` = 1 − b2^t are Python floats (eager) or 0-d tensors
    (inside a captured update, where a float would be a constant of the graph)."""
    b1, b2 = group["b1"], group["b2"]
    if group["new_mu_in_belief"]:
        torch._foreach_mul_(mus, b1)
        torch._foreach_add_(mus, grads, alpha=1.0 - b1)
        belief = torch._foreach_sub(grads, mus)  # g_t − mu_t
    else:
        belief = torch._foreach_sub(grads, mus)  # g_t − mu_{t-1} (optax 0.1.9)
        torch._foreach_mul_(mus, b1)
        torch._foreach_add_(mus, grads, alpha=1.0 - b1)
    torch._foreach_mul_(nus, b2)
    torch._foreach_addcmul_(nus, belief, belief, value=1.0 - b2)
    torch._foreach_add_(nus, group["eps_root"])
    del belief
    denom = torch._foreach_div(nus, bc2)  # nu_hat
    torch._foreach_sqrt_(denom)
    torch._foreach_add_(denom, group["eps"])
    # p ← p + (−lr / bc1) · mu / (sqrt(nu_hat) + eps)
    if not isinstance(step_size, torch.Tensor):  # eager: the one fused op of the checked update
        torch._foreach_addcdiv_(params, mus, denom, step_size)
        return
    step = torch._foreach_mul(mus, step_size)  # captured: (value · t1) / t2, as addcdiv on a CPU
    torch._foreach_div_(step, denom)
    torch._foreach_add_(params, step)


def adam_(params, grads, exp_avgs, exp_avg_sqs, step_size, bc2_sqrt, group: dict[str, Any]) -> None:
    """torch.optim.Adam's single-tensor update (no weight decay, amsgrad or maximize), for a
    captured update: `step_size` = lr/(1 − b1^t), `bc2_sqrt` = √(1 − b2^t), both 0-d tensors."""
    b1, b2 = group["betas"]
    torch._foreach_lerp_(exp_avgs, grads, 1.0 - b1)
    torch._foreach_mul_(exp_avg_sqs, b2)
    torch._foreach_addcmul_(exp_avg_sqs, grads, grads, value=1.0 - b2)
    denom = torch._foreach_sqrt(exp_avg_sqs)
    torch._foreach_div_(denom, bc2_sqrt)
    torch._foreach_add_(denom, group["eps"])
    step = torch._foreach_mul(exp_avgs, step_size)
    torch._foreach_div_(step, denom)
    torch._foreach_sub_(params, step)


class Adam(Optimizer):
    """torch.optim.Adam without weight decay, amsgrad or maximize: the same update, op for op, as
    its single-tensor step (the one it takes on a CPU), the same state and state_dict."""

    def __init__(self, params: Iterable[Any], lr: float = 1e-3, betas=(0.9, 0.999), eps=1e-8):
        if not (lr >= 0.0 and eps >= 0.0 and all(0.0 <= b < 1.0 for b in betas)):
            raise ValueError(f"Adam: lr, eps >= 0 and betas in [0, 1), got {lr}, {eps}, {betas}")
        # torch.optim.Adam's keys: its checkpoints load here, and the reverse
        defaults = dict(
            lr=lr,
            betas=tuple(betas),
            eps=eps,
            weight_decay=0,
            amsgrad=False,
            maximize=False,
            foreach=None,
            capturable=False,
            differentiable=False,
            fused=None,
            decoupled_weight_decay=False,
        )
        super().__init__(params, defaults)

    def _check_group(self, group: dict[str, Any]) -> None:
        unsupported = [k for k in ("weight_decay", "amsgrad", "maximize") if group.get(k)]
        if unsupported:
            raise ValueError(f"Adam here has no {', '.join(unsupported)} (torch.optim.Adam has)")

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        for state in self.state.values():  # an older torch's step count, a number: as torch does
            if "step" in state and not isinstance(state["step"], torch.Tensor):
                state["step"] = torch.tensor(float(state["step"]), dtype=_scalar_dtype())

    def _step_group(self, group: dict[str, Any]) -> None:
        b1, b2 = group["betas"]
        for p in group["params"]:
            if p.grad is None:
                continue
            state, step_size, bc2_sqrt = adam_prepare(self, p, group)
            state["exp_avg"].lerp_(p.grad, 1 - b1)
            state["exp_avg_sq"].mul_(b2).addcmul_(p.grad, p.grad, value=1 - b2)
            denom = (state["exp_avg_sq"].sqrt() / bc2_sqrt).add_(group["eps"])
            p.addcdiv_(state["exp_avg"], denom, value=-step_size)


def _scalar_dtype() -> torch.dtype:
    """The dtype of Adam's step count, as torch.optim chooses it."""
    return torch.float64 if torch.get_default_dtype() == torch.float64 else torch.float32


def adam_prepare(
    optim: Adam, p: torch.Tensor, group: dict | None = None
) -> tuple[dict, float, float]:
    """Count one more Adam step for `p` (creating its state as torch does on the first); returns
    (state, lr/(1 − b1^t), √(1 − b2^t)) as torch.optim.Adam computes them."""
    group = optim.param_groups[0] if group is None else group  # (p's group: the agents have one)
    optim._check_group(group)  # (a group edited since it was added)
    state = optim.state[p]
    if not state:
        state["step"] = torch.tensor(0.0, dtype=_scalar_dtype())
        state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
    state["step"] += 1
    t = state["step"].item()
    b1, b2 = group["betas"]
    return state, group["lr"] / (1 - b1**t), (1 - b2**t) ** 0.5


def polyak_(targets, sources, tau: float) -> None:
    """θ̄ ← τ θ + (1 − τ) θ̄ in place, for every target tensor θ̄ and its source θ."""
    torch._foreach_lerp_(list(targets), list(sources), tau)


def make_optimizer(name: str, params, lr: float) -> Optimizer:
    """The optimiser `name` ∈ OPTIMIZERS at learning rate `lr`, all else at its defaults.

    "adabelief" is `AdaBelief` (optax.adabelief's defaults, as the public code uses for actor
    and critics); "adam" is `Adam`, torch.optim.Adam's update with torch's defaults (the public
    code's entropy-coefficient optimiser, optax.adam, has the same b1, b2, eps = 1e-8).
    """
    if name == "adabelief":
        return AdaBelief(params, lr=lr)
    if name == "adam":
        return Adam(params, lr=lr)
    raise ValueError(f"unknown optimizer {name!r}; choose one of {', '.join(OPTIMIZERS)}")
