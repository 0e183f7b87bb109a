"""The update of step.py: eager is the update checked against the public JAX code (a fixture of
its numbers, taken before the update was split into draw/target/losses), and the captured graph
(`compile: true`) equals eager to float rounding, also after a checkpoint is loaded into it."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import torch

from shared.rl.agents import make_agent
from shared.rl.config import agent_config
from shared.rl.replay import TorchBatch

# What the update gave at commit 53f168a, before step.py (the update checked against the public JAX
# code): written by this file's `agent`, `run` and `sums` at that commit, 3 updates per agent.
FIXTURE = Path(__file__).parents[1] / "data" / "agent_updates.json"
OBS, ACT, B = 6, 2, 16
AGENTS = ("sac", "redq", "lnt", "ebsac", "dsac", "dredq", "wcsac")


def batch(seed: int, b: int = B) -> TorchBatch:
    g = torch.Generator().manual_seed(seed)
    return TorchBatch(
        torch.randn(b, OBS, generator=g),
        torch.rand(b, ACT, generator=g) * 2 - 1,
        torch.rand(b, generator=g),
        torch.randn(b, OBS, generator=g),
        (torch.rand(b, generator=g) < 0.2).float(),
        (torch.rand(b, generator=g) < 0.3).float(),
    )


def examples(i: int, b: int = B) -> dict:
    return {"examples": torch.randn(b, OBS, generator=torch.Generator().manual_seed(100 + i))}


def agent(name: str, **kw):
    kw = {"device": "cpu", **kw}
    return make_agent(agent_config(name, "small", **kw), OBS, ACT, seed=3)


def run(a, name: str, first: int, n: int, device: str = "cpu") -> list[dict]:
    """Updates on batches first … first + n − 1 (on `device`), EBSAC with its examples."""
    out = []
    for i in range(first, first + n):
        kw = {"examples": examples(i)["examples"].to(device)} if name == "ebsac" else {}
        out.append(a.update(to(batch(i), device), **kw))
    return out


def to(b: TorchBatch, device: str) -> TorchBatch:
    return TorchBatch(*(t.to(device) for t in b))


def sums(a) -> dict[str, list[float]]:
    """Per tensor of every network: (sum, sum of |·|); and log α."""
    out = {}
    for net, module in a.nets.items():
        for k, t in module.state_dict().items():
            out[f"{net}.{k}"] = [float(t.double().sum()), float(t.double().abs().sum())]
    out["log_alpha"] = [float(a.log_alpha.detach())]
    return out


def close(got: dict, want: dict, rtol: float, atol: float = 1e-6) -> None:
    assert sorted(got) == sorted(want)  # the same names (WCSAC's come in step.py's order now)
    for k in want:
        torch.testing.assert_close(
            torch.tensor(got[k], dtype=torch.float64),
            torch.tensor(want[k], dtype=torch.float64),
            rtol=rtol,
            atol=atol,
            msg=lambda m, k=k: f"{k}: {m}",
        )


@pytest.mark.parametrize("name", AGENTS)
def test_eager_update_is_the_checked_one(name):
    """Three updates give what they gave before step.py (float rounding of another CPU aside)."""
    want = json.loads(FIXTURE.read_text())[name]
    a = agent(name)
    stats = run(a, name, 0, 3)
    for got, expected in zip(stats, want["stats"], strict=True):
        close(got, expected, rtol=1e-4)
    close(sums(a), want["sums"], rtol=1e-4)


CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
DEVICES = ["cpu", pytest.param("cuda", marks=[CUDA, pytest.mark.cuda])]


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", ["sac", "ebsac", "dredq", "wcsac"])
def test_captured_update_equals_eager(name, device):
    eager, captured = agent(name, device=device), agent(name, device=device, compile=True)
    runs = zip(run(captured, name, 0, 3, device), run(eager, name, 0, 3, device), strict=True)
    for got, want in runs:
        close(got, want, rtol=1e-4)
    # AdaBelief moves a parameter with a steady gradient (an output bias) by ~lr a step whatever
    # the gradient's size, so the gradient's float rounding shows there as a fraction of lr
    # (lr = 3e-4; WCSAC's cost critic's bias sum: 2e-6 after 3 updates): atol 1e-5 on its sums.
    atol = 1e-5 if name == "wcsac" else 1e-6
    close(sums(captured), sums(eager), rtol=1e-4, atol=atol)
    if name == "wcsac":
        torch.testing.assert_close(captured.log_lagrange, eager.log_lagrange, rtol=1e-5, atol=0)
    assert captured.generator.get_state().equal(eager.generator.get_state())
    # a checkpoint loaded into the captured agent: its optimisers' state tensors are new objects
    saved = copy.deepcopy(captured.state_dict())  # (state_dict shares the live tensors)
    after = run(captured, name, 3, 2, device)
    captured.load_state_dict(saved)
    assert run(captured, name, 3, 2, device) == after
    run(eager, name, 3, 2, device)
    close(sums(captured), sums(eager), rtol=1e-4, atol=atol)
    if name == "sac":  # a batch of another size is compiled anew, not run on the old graph
        for b in (to(batch(7, b=9), device), to(batch(8), device)):
            close(captured.update(b), eager.update(b), rtol=1e-4)
        # a global setting the graph depends on changed between updates (here the CUDA matmuls'
        # precision flag, which Dynamo checks; inert on a CPU): compiled anew, not an error
        before = torch.backends.cuda.matmul.fp32_precision
        torch.backends.cuda.matmul.fp32_precision = "tf32" if before != "tf32" else "ieee"
        try:
            close(captured.update(to(batch(9), device)), eager.update(to(batch(9), device)), 1e-4)
        finally:
            torch.backends.cuda.matmul.fp32_precision = before
        close(captured.update(to(batch(10), device)), eager.update(to(batch(10), device)), 1e-4)


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("device", DEVICES)
def test_captured_update_with_bf16_layers_is_bf16_and_close_to_fp32(device):
    """`amp=bf16` inside the captured graph: the E-wide layers compute in bf16 (the parameters
    move off the fp32 update's by far more than fp32 rounding), and the update stays within
    bf16's rounding of it: the stats to 5e-3 absolute, the parameter sums to 2 % (measured:
    ≤ 7.6e-3, where the eager bf16 update is off by as much). The fp32 update is the eager one
    (the captured one equals it to ~1e-6, the test above; one compilation less)."""
    fp32 = agent("dredq", device=device)
    bf16 = agent("dredq", device=device, compile=True, amp="bf16")
    runs = zip(run(bf16, "dredq", 0, 3, device), run(fp32, "dredq", 0, 3, device), strict=True)
    for got, want in runs:
        close(got, want, rtol=0, atol=5e-3)
    got, want = sums(bf16), sums(fp32)
    close(got, want, rtol=2e-2, atol=1e-5)
    moved = max(abs(got[k][0] - want[k][0]) / max(abs(want[k][0]), 1e-3) for k in want)
    assert moved > 1e-4, f"bf16 layers gave the fp32 update (largest relative move {moved:.1e})"


@pytest.mark.slow
@pytest.mark.timeout(600)
@CUDA
@pytest.mark.cuda
def test_tf32_runs_the_update_in_tf32_and_close_to_fp32():
    """`amp=tf32` (CUDA): the update's matmuls in TF32 — the flag is on inside the update only —
    and the captured TF32 update within TF32's rounding of the fp32 one (TF32 keeps 10 mantissa
    bits: ~5e-4 relative per product, bf16's 7 bits ~4e-3; bounds as the bf16 test's)."""
    before = torch.backends.cuda.matmul.fp32_precision
    seen = []
    eager = agent("dredq", device="cuda", amp="tf32")
    eager.critic.register_forward_pre_hook(
        lambda *_: seen.append(torch.backends.cuda.matmul.fp32_precision)
    )
    run(eager, "dredq", 0, 1, "cuda")
    assert seen and set(seen) == {"tf32"} and torch.backends.cuda.matmul.fp32_precision == before
    fp32 = agent("dredq", device="cuda")
    tf32 = agent("dredq", device="cuda", compile=True, amp="tf32")
    runs = zip(run(tf32, "dredq", 0, 3, "cuda"), run(fp32, "dredq", 0, 3, "cuda"), strict=True)
    for got, want in runs:
        close(got, want, rtol=0, atol=5e-3)
    close(sums(tf32), sums(fp32), rtol=2e-2, atol=1e-5)
    assert torch.backends.cuda.matmul.fp32_precision == before


def test_tf32_off_cuda_is_fp32_and_says_so(caplog):
    """An agent that only acts on a CPU host (an actor, an evaluation) may carry the run's
    `amp=tf32`; one that updates there runs fp32, bit for bit, and logs that once."""
    want = run(agent("sac"), "sac", 0, 2)
    with caplog.at_level("WARNING", logger="shared.rl.agents.step"):
        assert run(agent("sac", amp="tf32"), "sac", 0, 2) == want
    assert caplog.text.count("amp=tf32 is a CUDA mode: on cpu the updates run in fp32") == 1


def test_configurations_the_captured_update_does_not_cover_are_refused():
    with pytest.raises(ValueError, match="adabelief"):
        agent_config("sac", "small", compile=True, optimizer="adam")


@pytest.mark.timeout(300)
def test_agents_of_other_configurations_compile_in_one_process(monkeypatch):
    """Dynamo keeps compiled graphs on the code object: on one shared `graph` every agent's
    captured update shared one cache, and the agent after `recompile_limit` (8) others of another
    configuration in one process (a test worker, a sweep) failed to compile; isolated, after
    `accumulated_recompile_limit` (256); and their graphs outlived the agents. Here both limits
    are 2 and three SAC agents, each with its own τ (a constant of its graph), compile and update
    in one process, each equal to its eager twin, and each one's graph goes with it. Dynamo's own
    "eager" backend runs the graphs: the cache is Dynamo's, Inductor's kernels do not matter here
    (~1.5 s an agent instead of ~20)."""
    import gc
    import weakref

    import torch._dynamo

    real = torch.compile

    def traced_only(fn, **kw):
        return real(fn, **{**kw, "backend": "eager", "options": None})

    monkeypatch.setattr(torch, "compile", traced_only)
    monkeypatch.setattr(torch._dynamo.config, "recompile_limit", 2)
    monkeypatch.setattr(torch._dynamo.config, "accumulated_recompile_limit", 2)
    graphs = []
    for i in range(3):
        tau = 0.005 + 1e-3 * i
        captured, eager = agent("sac", compile=True, tau=tau), agent("sac", tau=tau)
        for got, want in zip(run(captured, "sac", 0, 2), run(eager, "sac", 0, 2), strict=True):
            close(got, want, rtol=1e-4)
        close(sums(captured), sums(eager), rtol=1e-4)
        graphs.append(weakref.ref(captured._update.captured._torchdynamo_orig_callable.__func__))
        del captured
        gc.collect()
        assert graphs[-1]() is None  # the agent's graph function, and its cache, are gone
