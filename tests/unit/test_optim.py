"""Unit tests of the optimisers (shared/rl/optim.py): AdaBelief against optax's formula."""

from __future__ import annotations

import copy
import io

import numpy as np
import pytest
import torch

from shared.rl.optim import AdaBelief, Adam, make_optimizer

GRADS = np.array(
    [
        [[0.5, -1.0, 2.0], [0.0, 3e-3, -0.25]],
        [[0.4, 1.0, 1.5], [0.0, -2e-3, -0.5]],
        [[-0.3, -0.7, 1.9], [0.0, 5e-3, 0.1]],
        [[0.2, 0.1, -2.2], [0.0, 4e-3, -0.3]],
        [[0.6, -0.4, 0.8], [0.0, -1e-3, 0.2]],
    ]
)  # (steps, 2, 3); a column of zero gradients exercises eps_root / eps


@np.errstate(invalid="ignore")  # eps = eps_root = 0 with a zero gradient is 0/0, as in optax
def reference_adabelief(x0, grads, lr, b1, b2, eps, eps_root, new_mu):
    """optax 0.1.9 scale_by_belief + scale_by_learning_rate, written out in numpy."""
    x, mu, nu = x0.copy(), np.zeros_like(x0), np.zeros_like(x0)
    path = []
    for t, g in enumerate(grads, start=1):
        mu_prev = mu
        mu = b1 * mu + (1 - b1) * g
        err = g - (mu if new_mu else mu_prev)
        nu = b2 * nu + (1 - b2) * err**2 + eps_root
        mu_hat = mu / (1 - b1**t)
        nu_hat = nu / (1 - b2**t)
        x = x - lr * mu_hat / (np.sqrt(nu_hat) + eps)
        path.append(x.copy())
    return path


def run_torch(x0, grads, **kw):
    x = torch.tensor(x0, dtype=torch.float64, requires_grad=True)
    opt = AdaBelief([x], **kw)
    path = []
    for g in grads:
        x.grad = torch.tensor(g, dtype=torch.float64)
        opt.step()
        path.append(x.detach().numpy().copy())
    return path


@pytest.mark.parametrize("new_mu", [False, True])
@pytest.mark.parametrize(
    ("eps", "eps_root"), [(1e-16, 1e-16), (1e-3, 1e-4), (0.0, 0.0)], ids=["default", "big", "zero"]
)
def test_adabelief_matches_hand_formula(eps, eps_root, new_mu):
    x0 = np.linspace(-1.0, 1.0, 6).reshape(2, 3)
    kw = dict(lr=0.1, b1=0.9, b2=0.999, eps=eps, eps_root=eps_root)
    want = reference_adabelief(x0, GRADS, new_mu=new_mu, **kw)
    got = run_torch(x0, GRADS, new_mu_in_belief=new_mu, **kw)
    if eps == 0.0 and eps_root == 0.0:
        # zero gradients give 0/0 in both: only compare the non-degenerate entries
        mask = GRADS[0] != 0.0
        want, got = [w[mask] for w in want], [g[mask] for g in got]
    for w, g in zip(want, got, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)


def test_belief_term_uses_previous_mean_by_default():
    # g = 1 twice, lr = 1, no eps: step 1 has error g − mu_0 = 1 (optax 0.1.9) vs g − mu_1 = 0.9,
    # so the first update is −mu_hat/sqrt(nu_hat) = −1 vs −1/0.9.
    x0 = np.zeros((1,))
    grads = [np.array([1.0]), np.array([1.0])]
    old = run_torch(x0, grads, lr=1.0, eps=0.0, eps_root=0.0)
    new = run_torch(x0, grads, lr=1.0, eps=0.0, eps_root=0.0, new_mu_in_belief=True)
    assert old[0][0] == pytest.approx(-1.0) and new[0][0] == pytest.approx(-1.0 / 0.9)
    assert old[1][0] != pytest.approx(new[1][0])


def test_defaults_are_optax():
    opt = AdaBelief([torch.zeros(1, requires_grad=True)])
    group = opt.param_groups[0]
    assert (group["lr"], group["b1"], group["b2"]) == (3e-4, 0.9, 0.999)
    assert (group["eps"], group["eps_root"]) == (1e-16, 1e-16)


def test_several_tensors_and_missing_grads():
    torch.manual_seed(0)
    shapes = [(4, 3), (5,), (2,)]
    a, b, c = (torch.randn(s, dtype=torch.float64, requires_grad=True) for s in shapes)
    before = [t.detach().numpy().copy() for t in (a, b, c)]
    opt = AdaBelief([a, b, c], lr=0.01)
    grads = [
        [torch.randn(4, 3, dtype=torch.float64), torch.randn(5, dtype=torch.float64)]
        for _ in range(3)
    ]
    for ga, gb in grads:
        a.grad, b.grad = ga, gb  # c never gets a gradient
        opt.step()
    for t, x0, k in ((a, before[0], 0), (b, before[1], 1)):
        want = reference_adabelief(
            x0, [g[k].numpy() for g in grads], 0.01, 0.9, 0.999, 1e-16, 1e-16, False
        )
        np.testing.assert_allclose(t.detach().numpy(), want[-1], rtol=1e-12)
        assert opt.state[t]["step"] == 3
    np.testing.assert_array_equal(c.detach().numpy(), before[2])
    assert c not in opt.state


def test_minimises_a_quadratic():
    target = torch.tensor([3.0, -2.0, 0.5, 10.0])
    x = torch.zeros(4, requires_grad=True)
    opt = AdaBelief([x], lr=0.05)
    for _ in range(2000):
        opt.zero_grad()
        loss = ((x - target) ** 2).sum()
        loss.backward()
        opt.step()
    np.testing.assert_allclose(x.detach().numpy(), target.numpy(), atol=1e-2)


def test_state_dict_round_trip_continues_identically():
    torch.manual_seed(1)
    grads = [torch.randn(3, 4) for _ in range(6)]
    x = torch.randn(3, 4, requires_grad=True)
    opt = AdaBelief([x], lr=1e-2)
    for g in grads[:3]:
        x.grad = g.clone()
        opt.step()
    buf = io.BytesIO()
    torch.save(opt.state_dict(), buf)
    buf.seek(0)
    saved = torch.load(buf, weights_only=True)

    y = x.detach().clone().requires_grad_(True)
    opt2 = AdaBelief([y], lr=123.0)  # lr comes back from the state dict
    opt2.load_state_dict(copy.deepcopy(saved))
    assert opt2.param_groups[0]["lr"] == 1e-2 and opt2.state[y]["step"] == 3
    for g in grads[3:]:
        x.grad, y.grad = g.clone(), g.clone()
        opt.step()
        opt2.step()
        assert torch.equal(x, y)
    assert torch.equal(opt.state[x]["nu"], opt2.state[y]["nu"])


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    x0 = np.linspace(-1.0, 1.0, 6).reshape(2, 3)
    want = run_torch(x0, GRADS, lr=0.1)
    x = torch.tensor(x0, dtype=torch.float64, device="cuda", requires_grad=True)
    opt = AdaBelief([x], lr=0.1)
    for g in GRADS:
        x.grad = torch.tensor(g, dtype=torch.float64, device="cuda")
        opt.step()
    np.testing.assert_allclose(x.detach().cpu().numpy(), want[-1], rtol=1e-10)


def test_make_optimizer():
    p = [torch.zeros(2, requires_grad=True)]
    assert isinstance(make_optimizer("adabelief", p, 1e-3), AdaBelief)
    adam = make_optimizer("adam", p, 1e-3)
    assert type(adam) is Adam and adam.param_groups[0]["lr"] == 1e-3
    with pytest.raises(ValueError, match="adabelief, adam"):
        make_optimizer("sgd", p, 1e-3)


@pytest.mark.parametrize("kw", [dict(lr=-1.0), dict(b1=1.0), dict(b2=-0.1), dict(eps=-1.0)])
def test_bad_hyperparameters_raise(kw):
    with pytest.raises(ValueError):
        AdaBelief([torch.zeros(1, requires_grad=True)], **kw)
