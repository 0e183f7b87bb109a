"""optim.Adam is torch.optim.Adam (its update bit for bit on a CPU, its state_dict key for key,
checkpoints loading either way), and optim_base.Optimizer keeps torch.optim's refusals; neither
imports torch._dynamo, which torch.optim's methods import at their first call (~1.7 s of CPU at
every learner's and actor's start)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from shared.rl.optim import AdaBelief, Adam

ROOT = Path(__file__).resolve().parents[2]


def params() -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    shapes = [(), (3, 4), (5,)]  # a 0-d one: log α
    return [torch.randn(s, generator=g).requires_grad_(True) for s in shapes]


def grads(n: int, seed: int = 1) -> list[list[torch.Tensor | None]]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for step in range(n):
        row = [torch.randn(p.shape, generator=g) * 10 ** (step % 3 - 1) for p in params()]
        if step % 4 == 3:
            row[2] = None  # a parameter without a gradient this step: skipped, not counted
        out.append(row)
    return out


def steps(opt, ps, rows) -> None:
    for row in rows:
        for p, g in zip(ps, row, strict=True):
            p.grad = None if g is None else g.clone()
        opt.step()


def same(a, pa, b, pb) -> None:
    for x, y in zip(pa, pb, strict=True):
        assert torch.equal(x, y)
        assert a.state[x].keys() == b.state[y].keys()
        for k in a.state[x]:
            assert torch.equal(a.state[x][k], b.state[y][k]), k


def test_adam_is_torch_adam_bit_for_bit():
    ours, theirs = params(), params()
    a, b = Adam(ours, lr=3e-3), torch.optim.Adam(theirs, lr=3e-3)
    for row in grads(40):
        steps(a, ours, [row])
        steps(b, theirs, [row])
        same(a, ours, b, theirs)
    sa, sb = a.state_dict(), b.state_dict()
    assert sa["param_groups"] == sb["param_groups"] and sa["state"].keys() == sb["state"].keys()


def test_each_group_its_own_settings_and_a_closure_as_torch():
    def groups(ps):
        return [{"params": ps[:2]}, {"params": ps[2:], "lr": 0.5, "betas": (0.5, 0.9)}]

    ours, theirs = params(), params()
    a, b = Adam(groups(ours), lr=1e-3), torch.optim.Adam(groups(theirs), lr=1e-3)
    for row in grads(6):
        for opt, ps in ((a, ours), (b, theirs)):
            for p, g in zip(ps, row, strict=True):
                p.grad = None if g is None else g.clone()
            assert opt.step(lambda: torch.tensor(2.0)) == 2.0
        same(a, ours, b, theirs)


def test_a_step_count_saved_as_a_number_becomes_a_tensor_as_in_torch():
    p = torch.zeros(2, requires_grad=True)
    old = Adam([p]).state_dict()
    old["state"] = {0: {"step": 3, "exp_avg": torch.ones(2), "exp_avg_sq": torch.ones(2)}}
    del old["param_groups"][0]["decoupled_weight_decay"]  # a key an older torch did not write
    opt = Adam([p])
    opt.load_state_dict(old)
    assert torch.equal(opt.state[p]["step"], torch.tensor(3.0))
    assert opt.param_groups[0]["decoupled_weight_decay"] is False
    p.grad = torch.ones(2)
    opt.step()
    assert opt.state[p]["step"].item() == 4.0


def saved(opt) -> dict:
    buf = io.BytesIO()
    torch.save(opt.state_dict(), buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)  # as a checkpoint holds it


@pytest.mark.parametrize("first, then", [(torch.optim.Adam, Adam), (Adam, torch.optim.Adam)])
def test_a_checkpoint_of_either_goes_on_in_the_other(first, then):
    rows = grads(12)
    ps, ref = params(), params()
    opt, want = first(ps, lr=1e-2), torch.optim.Adam(ref, lr=1e-2)
    steps(opt, ps, rows[:6])
    steps(want, ref, rows[:6])
    ps2 = [p.detach().clone().requires_grad_(True) for p in ps]
    resumed = then(ps2, lr=5.0)  # lr comes back from the state dict
    resumed.load_state_dict(saved(opt))
    assert resumed.param_groups[0]["lr"] == 1e-2
    steps(resumed, ps2, rows[6:])
    steps(want, ref, rows[6:])
    same(resumed, ps2, want, ref)


def test_the_base_keeps_torch_optims_refusals():
    p, q = torch.zeros(2, requires_grad=True), torch.zeros(3, requires_grad=True)
    with pytest.raises(ValueError, match="empty parameter list"):
        Adam([])
    with pytest.raises(TypeError, match="iterable"):
        Adam(p)
    with pytest.raises(ValueError, match="more than one parameter group"):
        AdaBelief([{"params": [p]}, {"params": [p]}])
    with pytest.raises(ValueError, match="number of parameter groups"):
        Adam([{"params": [p]}, {"params": [q]}]).load_state_dict(Adam([p]).state_dict())
    with pytest.raises(ValueError, match="doesn't match the size"):
        Adam([p, q]).load_state_dict(Adam([p]).state_dict())
    for optimizer in (Adam, AdaBelief):
        with pytest.raises(ValueError, match="non-leaf"):
            optimizer([p * 1.0])  # it would never move
        with pytest.raises(TypeError, match="not a set"):
            optimizer([{"params": {p, q}}])  # its order, which a checkpoint's state follows
        with pytest.raises(TypeError, match="not a set"):
            optimizer({p, q})
        with pytest.raises(TypeError, match="optimizes tensors"):
            optimizer([p, 1.0])
    # settings of torch.optim.Adam that this one has not: refused before any parameter moves
    for setting in ({"weight_decay": 0.1}, {"amsgrad": True}, {"maximize": True}):
        with pytest.raises(ValueError, match=f"no {next(iter(setting))}"):
            Adam([{"params": [p]}, {"params": [q], **setting}])
        theirs = torch.optim.Adam([p], **setting).state_dict()
        ours = Adam([p])
        with pytest.raises(ValueError, match=f"no {next(iter(setting))}"):
            ours.load_state_dict(theirs)
        assert ours.param_groups[0]["weight_decay"] == 0 and not ours.param_groups[0]["amsgrad"]
    opt = Adam([p])
    p.grad = torch.ones(2)
    opt.zero_grad(set_to_none=False)
    assert torch.equal(p.grad, torch.zeros(2))
    opt.zero_grad()
    assert p.grad is None


PROBE = """
import json, sys
import torch
from shared.rl.agents import make_agent
from shared.rl.config import agent_config
from shared.rl.replay import TorchBatch
for name in ("dredq", "ebsac", "wcsac"):
    a = make_agent(agent_config(name, "small", device="cpu"), 6, 2, seed=0)
    b = TorchBatch(torch.randn(8, 6), torch.rand(8, 2), torch.rand(8), torch.randn(8, 6),
                   torch.zeros(8), torch.zeros(8))
    a.update(b, **({"examples": torch.randn(8, 6)} if name == "ebsac" else {}))
    a.load_state_dict(a.state_dict())
print(json.dumps("torch._dynamo" in sys.modules))
"""


@pytest.mark.timeout(120)
def test_an_eager_agent_never_imports_dynamo():
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.splitlines()[-1]) is False
