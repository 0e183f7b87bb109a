"""What the agents use of `torch.optim.Optimizer`, without torch.optim: parameter groups,
per-parameter state, `zero_grad`, and `state_dict` / `load_state_dict` in torch's own layout
(so a checkpoint written with torch.optim's optimisers loads, and the reverse).

Why not torch.optim: its `add_param_group`, `zero_grad`, `state_dict` and `load_state_dict` are
wrapped in `torch._disable_dynamo`, which imports torch._dynamo at the first call — ~1.7 s of CPU
(as much as importing torch) at the start of every learner, actor and trainer, which never
compile anything unless `compile: true`. A captured update (step.py) never calls these methods
inside its graph: it reads the state tensors on the host and runs the optimisers' formulas.
"""

from __future__ import annotations

import copy
from collections import defaultdict
from collections.abc import Iterable
from typing import Any

import torch


class Optimizer:
    """A subclass sets `defaults` (its hyperparameters) and implements `_step_group` (one group's
    update); parameters and their state live in `param_groups` and `state`, as in torch.optim."""

    def __init__(self, params: Iterable[Any], defaults: dict[str, Any]) -> None:
        self.defaults = defaults
        self.state: defaultdict[torch.Tensor, dict[str, Any]] = defaultdict(dict)
        self.param_groups: list[dict[str, Any]] = []
        if isinstance(params, torch.Tensor):
            raise TypeError("an optimizer takes an iterable of tensors or of dicts, not a tensor")
        _ordered(params)
        groups = list(params)
        if not groups:
            raise ValueError("optimizer got an empty parameter list")
        for group in groups if isinstance(groups[0], dict) else [{"params": groups}]:
            self.add_param_group(group)

    def add_param_group(self, group: dict[str, Any]) -> None:
        """`group` with this optimiser's defaults for the keys it lacks; refused, as torch.optim
        refuses it, where a parameter is not a leaf tensor (it would never move), the params are
        a set (their order, by which a checkpoint's state is matched, changes between runs), or
        a parameter is in another group — and where the subclass's update has not a setting."""
        group = dict(group)
        params = group["params"]
        _ordered(params)
        group["params"] = [params] if isinstance(params, torch.Tensor) else list(params)
        for p in group["params"]:
            if not isinstance(p, torch.Tensor):
                raise TypeError(f"an optimizer optimizes tensors, got a {type(p).__name__}")
            if not p.is_leaf:
                raise ValueError("can't optimize a non-leaf tensor (it has a grad_fn)")
        seen = {id(p) for g in self.param_groups for p in g["params"]}
        if any(id(p) in seen for p in group["params"]):
            raise ValueError("some parameters appear in more than one parameter group")
        for key, value in self.defaults.items():
            group.setdefault(key, value)
        self._check_group(group)
        self.param_groups.append(group)

    def _check_group(self, group: dict[str, Any]) -> None:
        """Refuse a group's setting that `_step_group` does not implement (a subclass's), before
        any parameter moves: when the group is added and when a state_dict brings it."""

    @torch.no_grad()
    def step(self, closure: Any = None) -> Any:
        """One update of every parameter that has a gradient; returns closure()'s loss if given."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            self._step_group(group)
        return loss

    def _step_group(self, group: dict[str, Any]) -> None:
        raise NotImplementedError

    def zero_grad(self, set_to_none: bool = True) -> None:
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                if set_to_none:
                    p.grad = None
                else:
                    if p.grad.grad_fn is not None:
                        p.grad.detach_()
                    else:
                        p.grad.requires_grad_(False)
                    p.grad.zero_()

    def state_dict(self) -> dict[str, Any]:
        """{"state": {index: state}, "param_groups": [{…, "params": [index, …]}]}, parameters
        numbered in group order, as torch.optim's; the state's tensors are shared, not copied."""
        index: dict[int, int] = {}
        groups = []
        for group in self.param_groups:
            for p in group["params"]:
                index.setdefault(id(p), len(index))
            packed = {k: v for k, v in group.items() if k != "params"}
            packed["params"] = [index[id(p)] for p in group["params"]]
            groups.append(packed)
        state = {index[id(p)]: s for p, s in self.state.items() if id(p) in index}
        return {"state": state, "param_groups": groups}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """The state of `state_dict` onto this optimiser's parameters, matched by position; its
        tensors moved to each parameter's device (and floating dtype; a step count stays as it
        is), as torch.optim does."""
        saved = copy.deepcopy(state_dict["param_groups"])
        if len(saved) != len(self.param_groups):
            raise ValueError("loaded state dict has a different number of parameter groups")
        pairs = list(zip(saved, self.param_groups, strict=True))
        if any(len(s["params"]) != len(g["params"]) for s, g in pairs):
            raise ValueError(
                "loaded state dict contains a parameter group that doesn't match the size of "
                "optimizer's group"
            )
        params = {i: p for s, g in pairs for i, p in zip(s["params"], g["params"], strict=True)}
        state: defaultdict[torch.Tensor, dict[str, Any]] = defaultdict(dict)
        for i, value in state_dict["state"].items():
            if i in params:
                p = params[i]
                state[p] = {k: _cast(p, k, v) for k, v in value.items()}
        for s, g in pairs:
            s["params"] = g["params"]
            for key, value in self.defaults.items():  # a key an older file lacks: the default
                s.setdefault(key, value)
            self._check_group(s)
        self.state, self.param_groups = state, saved


def _ordered(params: Any) -> None:
    if isinstance(params, set | frozenset):
        raise TypeError(
            "optimizer parameters must be an ordered collection (a list), not a set: a "
            "checkpoint's state is matched to them by position"
        )


def _cast(p: torch.Tensor, key: str, value: Any) -> Any:
    if not isinstance(value, torch.Tensor) or key == "step":  # (torch.optim: the step as it is)
        return value
    if p.is_floating_point():
        return value.to(dtype=p.dtype, device=p.device)
    return value.to(device=p.device)
