"""What a checkpoint or the weights of a CUDA learner meet on a CPU host (srrl eval, the heat
maps, an actor), and a run resumed on the other device — provoked on a CPU."""

from __future__ import annotations

import copy

import pytest
import torch

from shared.rl.agents import make_agent
from shared.rl.config import agent_config

CUDA_STATE = torch.tensor([7, 0, 0, 0, 0, 0, 0, 0, 32, 0, 0, 0, 0, 0, 0, 0], dtype=torch.uint8)


def agent(name: str = "sac", **kw):
    return make_agent(agent_config(name, "small", device="cpu", **kw), 6, 2, seed=3)


class CudaLikeGenerator:
    """A CUDA generator as `Agent.load_state_dict` sees one: a 16-byte state (seed, offset)."""

    def __init__(self):
        self.calls = []

    def get_state(self):
        return CUDA_STATE.clone()

    def set_state(self, state):
        if state.numel() != 16:  # as CUDAGeneratorImpl::set_state
            raise RuntimeError("RNG state is wrong size")
        self.calls.append("set_state")

    def manual_seed(self, seed):
        self.calls.append(("manual_seed", seed))
        return self


@pytest.mark.parametrize("name", ["sac", "dredq", "wcsac"])
def test_a_cuda_learners_checkpoint_loads_into_a_cpu_agent(name, caplog):
    """A CUDA agent's state_dict holds its generator's 16-byte state; the CPU generator's
    set_state refuses it (RuntimeError: srrl eval said the checkpoint does not fit)."""
    state = copy.deepcopy(agent(name).state_dict())
    state["generator"] = CUDA_STATE.clone()
    fresh, again = agent(name), agent(name)
    with caplog.at_level("WARNING", logger="shared.rl.agents.base"):
        fresh.load_state_dict(state)
    again.load_state_dict(state)
    assert "another device's" in caplog.text
    assert fresh.generator.get_state().equal(again.generator.get_state())  # deterministic
    assert not fresh.generator.get_state().equal(agent(name).generator.get_state())  # not reset
    assert fresh.act_generator.get_state().equal(agent(name).act_generator.get_state())


def test_a_cpu_checkpoint_resumed_on_cuda_seeds_the_cuda_generator():
    state = copy.deepcopy(agent().state_dict())  # a 5056-byte CPU generator state
    resumed = agent()
    resumed.generator = CudaLikeGenerator()
    resumed.load_state_dict(state)
    assert len(resumed.generator.calls) == 1 and resumed.generator.calls[0][0] == "manual_seed"
    same = agent()
    same.generator = CudaLikeGenerator()
    same.load_state_dict(copy.deepcopy(state))
    assert same.generator.calls == resumed.generator.calls
    state["generator"] = CUDA_STATE.clone()  # CUDA to CUDA: the state itself
    resumed.generator = CudaLikeGenerator()
    resumed.load_state_dict(state)
    assert resumed.generator.calls == ["set_state"]


def test_same_device_checkpoint_restores_the_generator_exactly():
    a = agent("dredq")
    a.draw(a_batch())
    state = copy.deepcopy(a.state_dict())
    fresh = agent("dredq")
    fresh.load_state_dict(state)
    assert fresh.generator.get_state().equal(a.generator.get_state())


def a_batch():
    from shared.rl.replay import TorchBatch

    g = torch.Generator().manual_seed(0)
    return TorchBatch(*(torch.rand(4, *s, generator=g) for s in ((6,), (2,), (), (6,), (), ())))


def test_a_cuda_index_the_host_lacks_is_refused_by_name(monkeypatch):
    from shared.rl.agents.base import resolve_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("cuda") == torch.device("cuda")
    assert resolve_device("cuda:0") == torch.device("cuda:0")
    with pytest.raises(ValueError, match="'cuda:1' requested but this host has 1 CUDA device"):
        resolve_device("cuda:1")
