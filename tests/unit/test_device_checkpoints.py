"""What a checkpoint or the weights of a CUDA learner meet on a CPU host (srrl eval, the heat
maps, an actor), and a run resumed on the other device — provoked on a CPU."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from shared.rl.agents import make_agent
from shared.rl.config import agent_config
from shared.rl.replay import TorchBatch
from shared.storage import checkpoint

SHAPES = ((6,), (2,), (), (6,), (), ())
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
    g = torch.Generator().manual_seed(0)
    return TorchBatch(*(torch.rand(4, *s, generator=g) for s in SHAPES))


def test_a_cuda_index_the_host_lacks_is_refused_by_name(monkeypatch):
    from shared.rl.agents.base import resolve_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("cuda") == torch.device("cuda")
    assert resolve_device("cuda:0") == torch.device("cuda:0")
    with pytest.raises(ValueError, match="'cuda:1' requested but this host has 1 CUDA device"):
        resolve_device("cuda:1")


CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
DEVICES = ["cpu", pytest.param("cuda", marks=[CUDA, pytest.mark.cuda])]


def updates(a, name: str, device: str, first: int, n: int) -> list[dict]:
    out = []
    for i in range(first, first + n):
        g = torch.Generator().manual_seed(i)
        b = TorchBatch(*(torch.rand(8, *s, generator=g).to(device) for s in SHAPES))
        kw = {"examples": torch.rand(8, 6, generator=g).to(device)} if name == "ebsac" else {}
        out.append(a.update(b, **kw))
    return out


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", ["sac", "ebsac", "dredq", "wcsac"])
def test_a_learner_goes_to_a_cpu_host_and_on(name, device, tmp_path):
    """A (CUDA) learner's checkpoint file: read by a CPU agent (srrl eval, the heat maps), which
    then acts as the learner does; resumed on the learner's device, the same updates as the
    learner's next. Its weights on the wire load into a CPU actor."""
    learner = make_agent(agent_config(name, "small", device=device), 6, 2, seed=3)
    updates(learner, name, device, 0, 2)
    state = {"agent": learner.state_dict()}
    state = checkpoint.load(checkpoint.save(tmp_path / "l.ckpt", "learner", state), "learner")
    obs = torch.rand(5, 6, generator=torch.Generator().manual_seed(9)).numpy()
    cpu = agent(name)
    cpu.load_state_dict(copy.deepcopy(state["agent"]))
    assert cpu.updates == learner.updates == 2
    np.testing.assert_allclose(cpu.act(obs, True), learner.act(obs, True), atol=1e-5)
    actor = agent(name)
    actor.load_policy_arrays(learner.policy_arrays(with_critic_target=True), learner.updates)
    np.testing.assert_allclose(actor.act(obs, True), learner.act(obs, True), atol=1e-5)
    resumed = make_agent(agent_config(name, "small", device=device), 6, 2, seed=0)
    resumed.load_state_dict(copy.deepcopy(state["agent"]))
    assert resumed.generator.get_state().equal(learner.generator.get_state())
    assert updates(resumed, name, device, 2, 2) == updates(learner, name, device, 2, 2)
