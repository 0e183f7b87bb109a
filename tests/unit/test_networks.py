"""Batched ensembles equal a per-member loop; the tanh-Gaussian log-prob equals its density."""

import math

import pytest
import torch
import torch.nn.functional as F

from shared.rl.networks import (
    Actor,
    EnsembleCritic,
    EnsembleIQNCritic,
    EnsembleLinear,
    narrow_linear,
    shared_matmul,
)

torch.manual_seed(0)


def member_linear(layer: EnsembleLinear, i: int, x: torch.Tensor) -> torch.Tensor:
    return x @ layer.weight[i] + layer.bias[i, 0]


def grads(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.grad.clone() for p in module.parameters()]


def test_ensemble_critic_equals_a_loop_over_members():
    n, obs_dim, act_dim, b = 5, 7, 2, 11
    critic = EnsembleCritic(n, obs_dim, act_dim, (16, 8))
    obs, act = torch.randn(b, obs_dim), torch.randn(b, act_dim)
    batched = critic(obs, act)  # (N, B)
    batched.sum().backward()
    g_batched = grads(critic)
    critic.zero_grad()
    looped = []
    for i in range(n):
        x = torch.cat([obs, act], -1)
        for layer in critic.layers:
            x = F.relu(member_linear(layer, i, x))
        looped.append(member_linear(critic.out, i, x).squeeze(-1))
    looped = torch.stack(looped)
    looped.sum().backward()
    torch.testing.assert_close(batched, looped)
    for gb, gl in zip(g_batched, grads(critic), strict=True):
        torch.testing.assert_close(gb, gl)


def test_ensemble_iqn_critic_equals_a_loop_over_members():
    n, obs_dim, act_dim, b, h, e = 3, 6, 2, 5, 4, 16
    critic = EnsembleIQNCritic(n, obs_dim, act_dim, hidden=12, embedding_dim=e, merge_hidden=10)
    obs, act, taus = torch.randn(b, obs_dim), torch.randn(b, act_dim), torch.rand(b, h)
    batched = critic(obs, act, taus)  # (N, B, H)
    assert batched.shape == (n, b, h)
    (batched**2).sum().backward()
    g_batched = grads(critic)
    critic.zero_grad()
    j_pi = torch.arange(1, e + 1) * math.pi
    looped = []
    for i in range(n):
        psi = F.relu(
            member_linear(
                critic.w2, i, F.relu(member_linear(critic.w1, i, torch.cat([obs, act], -1)))
            )
        )
        emb = torch.sigmoid(member_linear(critic.w3, i, torch.cos(taus[..., None] * j_pi)))
        x = F.relu(member_linear(critic.w4, i, psi[:, None, :] * emb))  # (B, H, merge)
        looped.append(member_linear(critic.w5, i, x).squeeze(-1))
    looped = torch.stack(looped)
    (looped**2).sum().backward()
    torch.testing.assert_close(batched, looped)
    for gb, gl in zip(g_batched, grads(critic), strict=True):
        torch.testing.assert_close(gb, gl)


def test_ensemble_linear_per_member_inputs():
    layer = EnsembleLinear(4, 3, 2)
    x = torch.randn(4, 6, 3)
    out = layer(x)
    for i in range(4):
        torch.testing.assert_close(out[i], member_linear(layer, i, x[i]))


def test_tanh_gaussian_log_prob_matches_the_numerical_density():
    actor = Actor(3, 1, (8,))
    obs = torch.randn(200, 3)
    with torch.no_grad():
        a, log_pi = actor.sample(obs, torch.Generator().manual_seed(1))
        mean, log_std = actor(obs)
    a64, mean64, std64 = a.double(), mean.double(), log_std.double().exp()

    def cdf(x):  # P(tanh(u) ≤ x), u ~ N(mean, std)
        return 0.5 * (1 + torch.erf((torch.atanh(x) - mean64) / (std64 * math.sqrt(2))))

    inside = (a64.abs() < 0.999).squeeze(-1)
    h = 1e-6
    density = (cdf(a64 + h) - cdf(a64 - h)) / (2 * h)
    torch.testing.assert_close(
        log_pi.double()[inside], density.log().squeeze(-1)[inside], rtol=1e-4, atol=1e-4
    )


def test_tanh_gaussian_log_prob_is_finite_at_saturation():
    actor = Actor(2, 2, (4,))
    u = torch.tensor([[30.0, -30.0]])
    from shared.rl.networks import tanh_gaussian_log_prob

    lp = tanh_gaussian_log_prob(u, torch.zeros(1, 2), torch.zeros(1, 2))
    assert torch.isfinite(lp).all()
    assert actor.deterministic(torch.zeros(1, 2)).abs().max() < 1


def test_one_output_layer_is_the_matmul_for_shared_per_member_and_quantile_inputs():
    layer = EnsembleLinear(3, 5, 1)
    for x in (torch.randn(4, 5), torch.randn(3, 4, 5), torch.randn(3, 4, 6, 5)):
        w = layer.weight if x.dim() < 4 else layer.weight.unsqueeze(1)  # (N, [1,] in, 1)
        b = layer.bias if x.dim() < 4 else layer.bias.unsqueeze(1)
        torch.testing.assert_close(layer(x), torch.matmul(x, w) + b)


def test_forward_cat_is_the_layer_on_the_concatenation_and_asks_no_gradient_of_the_obs():
    layer = EnsembleLinear(3, 9 + 2, 4)
    obs, act = torch.randn(6, 9), torch.randn(6, 2, requires_grad=True)
    out = layer.forward_cat(obs, act)
    torch.testing.assert_close(out, layer(torch.cat([obs, act], -1)))
    (grad,) = torch.autograd.grad(out.square().sum(), act)
    act_ref = act.detach().requires_grad_(True)
    (want,) = torch.autograd.grad(layer(torch.cat([obs, act_ref], -1)).square().sum(), act_ref)
    torch.testing.assert_close(grad, want)
    per_member = torch.randn(3, 6, 9)  # (N, B, in): per-member inputs as the layer takes them
    torch.testing.assert_close(
        layer.forward_cat(per_member, act), layer(torch.cat([per_member, act.expand(3, 6, 2)], -1))
    )
    with pytest.raises(ValueError, match="do not add up"):
        layer.forward_cat(obs, torch.randn(6, 3))


def test_a_critic_without_hidden_layers_is_linear_in_obs_and_action():
    critic = EnsembleCritic(2, 4, 2, ())
    obs, act = torch.randn(5, 4), torch.randn(5, 2)
    want = torch.matmul(torch.cat([obs, act], -1), critic.out.weight) + critic.out.bias
    torch.testing.assert_close(critic(obs, act), want.squeeze(-1))


def test_shared_matmul_is_the_broadcast_matmul_values_and_gradients():
    # sizes above torch's 16³ floor, so that the products take the route (oneDNN on AMD AVX-512)
    x = torch.randn(64, 302, requires_grad=True)
    w = torch.randn(4, 302, 64, requires_grad=True)
    got = shared_matmul(x, w)
    ref = torch.matmul(x, w)  # (B, in) @ (N, in, out) broadcast: (N, B, out)
    torch.testing.assert_close(got, ref)
    seed = torch.randn_like(ref)
    gx, gw = torch.autograd.grad((got * seed).sum(), (x, w))
    rx, rw = torch.autograd.grad((ref * seed).sum(), (x, w))
    torch.testing.assert_close(gx, rx)
    torch.testing.assert_close(gw, rw)


def test_narrow_linear_is_the_layer_values_and_gradients():
    layer = torch.nn.Linear(128, 2)
    x = torch.randn(64, 128, requires_grad=True)
    got, ref = narrow_linear(layer, x), layer(x)
    torch.testing.assert_close(got, ref)
    seed = torch.randn_like(ref)
    got_grads = torch.autograd.grad((got * seed).sum(), (x, *layer.parameters()))
    ref_grads = torch.autograd.grad((ref * seed).sum(), (x, *layer.parameters()))
    for g, r in zip(got_grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r)
    actor = Actor(128, 2, (8,))
    features = actor.trunk(x)
    mean, log_std = actor(x)
    torch.testing.assert_close(mean, actor.mean(features))
    torch.testing.assert_close(log_std, actor.log_std(features).clamp(-5.0, 2.0))
