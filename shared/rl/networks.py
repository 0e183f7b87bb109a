"""Networks of SPEC §2: the tanh-Gaussian actor and the critic ensembles as batched matmuls."""

from __future__ import annotations

import itertools
import math

import torch
import torch.nn.functional as F
from torch import nn

LOG_2 = math.log(2.0)
SMALL_WIDTH = 8  # an input part this narrow (an action) enters a layer as products, not a matmul


def init_linear_(weight: torch.Tensor, bias: torch.Tensor, fan_in: int, scheme: str) -> None:
    """Initialise in place. Schemes, named after what the public (flax) code uses per layer:
    `lecun` U(±√(3/fan_in)), bias 0; `kaiming` U(±√(6/fan_in)), bias U(±1/√fan_in) (the public
    code's "PyTorchDense"); `torch` torch.nn.Linear's default U(±1/√fan_in) for both."""
    with torch.no_grad():
        if scheme == "lecun":
            weight.uniform_(-math.sqrt(3.0 / fan_in), math.sqrt(3.0 / fan_in))
            bias.zero_()
        elif scheme == "kaiming":
            weight.uniform_(-math.sqrt(6.0 / fan_in), math.sqrt(6.0 / fan_in))
            bias.uniform_(-1.0 / math.sqrt(fan_in), 1.0 / math.sqrt(fan_in))
        elif scheme == "torch":
            weight.uniform_(-1.0 / math.sqrt(fan_in), 1.0 / math.sqrt(fan_in))
            bias.uniform_(-1.0 / math.sqrt(fan_in), 1.0 / math.sqrt(fan_in))
        else:
            raise ValueError(f"unknown init scheme {scheme!r}; expected lecun, kaiming or torch")


class EnsembleLinear(nn.Module):
    """N independent linear layers in one batched matmul.

    x (B, in) is shared by all members, x (N, B, in) is per member; the output is (N, B, out).
    Weights are stacked (N, in, out): one `bmm`/`matmul` call, never a loop over members."""

    def __init__(self, n: int, d_in: int, d_out: int, scheme: str = "lecun"):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, d_in, d_out))
        self.bias = nn.Parameter(torch.empty(n, 1, d_out))
        for i in range(n):
            init_linear_(self.weight.data[i].T, self.bias.data[i, 0], d_in, scheme)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.weight.shape[-1] == 1:  # one output (a critic's value): a dot product per row
            return self.dot(x)
        if x.dim() == 2:  # shared input (B, in): one matmul for all members (`shared_matmul`)
            return shared_matmul(x, self.weight) + self.bias
        # bmm, then the bias: inside a captured update the addition fuses into the ReLU after
        # it, where baddbmm would first copy the broadcast bias into its output (for DREDQ
        # `small`'s (4, 1024, 64) quantile layers ~0.7 ms of a 12 ms update on a CPU)
        # (the bias in the product's dtype: under bf16 autocast the layer stays bf16, as before)
        if x.dim() == 3:
            y = torch.bmm(x, self.weight)
            return y + self.bias.to(y.dtype)
        # (N, B, H, in): flatten the quantile axis into the batch for one bmm
        n, b, h, d = x.shape
        y = torch.bmm(x.reshape(n, b * h, d), self.weight)
        return (y + self.bias.to(y.dtype)).view(n, b, h, -1)

    def dot(self, x: torch.Tensor) -> torch.Tensor:
        """The layer with one output as multiply-and-sum, not a matmul: a (rows, in) × (in, 1)
        batched matmul runs at ~1 % of a CPU core's matmul rate (MKL's bmm; ~290 µs for
        DREDQ `small`'s 4×1024×64 against ~5 µs fused), and summed the rows fuse into the
        ReLU before them."""
        n, d_in, _ = self.weight.shape
        between = [1] * (max(x.dim(), 3) - 2)  # the row axes: (B,) or (B, H)
        w = self.weight.view(n, *between, d_in)  # (N, in, 1) → (N, 1, [1,] in)
        return (x * w).sum(-1, keepdim=True) + self.bias.view(n, *between, 1)

    def forward_cat(self, *parts: torch.Tensor) -> torch.Tensor:
        """`self(torch.cat(parts, -1))` for inputs (B, in_k) shared by the members or (N, B, in_k)
        per member, without the concatenation: a matmul per wide part, products summed for a
        narrow one. The sum is the same up to float rounding; what changes is the backward
        pass: a gradient asked for one small part only (the actor's loss through the critics
        wants ∂Q/∂a, not ∂Q/∂s) costs that part's products, not a matmul over the whole
        (B, obs + act) input (~8 % of a `small` SAC update)."""
        if sum(x.shape[-1] for x in parts) != self.weight.shape[1]:
            raise ValueError(
                f"forward_cat: parts of widths {[x.shape[-1] for x in parts]} do not add up "
                f"to the layer's input {self.weight.shape[1]}"
            )
        out, start = self.bias, 0
        for x in parts:
            if x.dim() not in (2, 3):
                raise ValueError(
                    f"forward_cat: parts must be (B, in) or (N, B, in), got {tuple(x.shape)}"
                )
            width = x.shape[-1]
            w = self.weight[:, start : start + width]  # (N, width, out)
            if width <= SMALL_WIDTH:  # (the action): products summed, not a k = 2 matmul
                out = out + (x.unsqueeze(-1) * w.unsqueeze(1)).sum(-2)  # (N, B, out)
            else:
                out = out + (shared_matmul(x, w) if x.dim() == 2 else torch.bmm(x, w))
            start += width
        return out


def shared_matmul(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """x (B, in) @ w (N, in, out) → (N, B, out) as one (B, in) @ (in, N·out) matmul. The
    broadcasting `torch.matmul(x, w)` is a `bmm` on x expanded N times, and its backward a `bmm`
    on that expansion transposed: MKL reads it in place, oneDNN (rl/perf.py) copies it first
    (profiled: 4 such copies in a captured SAC `small` update, about a quarter of its time).
    Here the copy is of w, permuted, a tenth of that."""
    n, d_in, d_out = w.shape
    y = x @ w.transpose(0, 1).reshape(d_in, n * d_out)  # (B, N·out)
    return y.view(-1, n, d_out).transpose(0, 1)


def narrow_linear(layer: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """`layer(x)` for a layer with few outputs (the actor's heads: the action's width) as
    products summed: a matmul with 2 columns costs oneDNN's fixed ~10 µs per call (and its
    backward two more), where the products fuse into the kernels around them."""
    return (x.unsqueeze(-2) * layer.weight).sum(-1) + layer.bias


class Actor(nn.Module):
    """MLP 256-256 ReLU with separate mean and log-std heads; tanh-squashed Gaussian."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...] = (256, 256),
        log_std_min: float = -5.0,
        log_std_max: float = 2.0,
        scheme: str = "lecun",
    ):
        super().__init__()
        layers: list[nn.Module] = []
        d = obs_dim
        for h in hidden:
            layers += [_linear(d, h, scheme), nn.ReLU()]
            d = h
        self.trunk = nn.Sequential(*layers)
        self.mean = _linear(d, act_dim, scheme)
        self.log_std = _linear(d, act_dim, scheme)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.trunk(obs)
        log_std = narrow_linear(self.log_std, features).clamp(self.log_std_min, self.log_std_max)
        return narrow_linear(self.mean, features), log_std

    def sample(
        self,
        obs: torch.Tensor,
        generator: torch.Generator | None = None,
        eps: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """a = tanh(u), u = mean + std·ε, ε ~ N(0, I) (reparameterised) drawn from `generator`
        or given as `eps`; returns (a, log π(a|s)) with log π summed over action dimensions."""
        mean, log_std = self(obs)
        if eps is None:
            eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return squash(mean, log_std, eps)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self(obs)[0])


def squash(
    mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(a, log π(a|s)) for a = tanh(mean + std·ε): `Actor.sample` from given noise ε."""
    u = mean + log_std.exp() * eps
    return torch.tanh(u), tanh_gaussian_log_prob(u, mean, log_std)


def tanh_gaussian_log_prob(
    u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
) -> torch.Tensor:
    """log π(tanh u) = log N(u; mean, std) − Σ log(1 − tanh² u), with the stable form
    log(1 − tanh² u) = 2·(log 2 − u − softplus(−2u)) (no log of a number near 0)."""
    normal = -0.5 * ((u - mean) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    correction = 2.0 * (LOG_2 - u - F.softplus(-2.0 * u))
    return (normal - correction).sum(-1)


class EnsembleCritic(nn.Module):
    """N MLP critics Q_i(s, a), 256-256-1 ReLU; forward returns (N, B)."""

    def __init__(
        self,
        n: int,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...] = (256, 256),
        scheme: str = "lecun",
    ):
        super().__init__()
        dims = (obs_dim + act_dim, *hidden)
        self.layers = nn.ModuleList(
            EnsembleLinear(n, a, b, scheme) for a, b in itertools.pairwise(dims)
        )
        self.out = EnsembleLinear(n, dims[-1], 1, scheme)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        if not self.layers:  # no hidden layer: Q is linear in [s, a]
            return self.out(torch.cat([obs, action], dim=-1)).squeeze(-1)
        first, *rest = self.layers
        x = F.relu(first.forward_cat(obs, action))  # [s, a] (B, obs+act), shared by the members
        for layer in rest:
            x = F.relu(layer(x))  # (N, B, hidden)
        return self.out(x).squeeze(-1)  # (N, B)


class EnsembleIQNCritic(nn.Module):
    """N IQN critics (SPEC §2, the paper's Eq. 3–4 critic): ψ = ReLU(W2·ReLU(W1·[s, a]));
    e(τ) = sigmoid(W3·[cos(π·j·τ)]_{j=1..E}); Z_i(s, a; τ) = W5·ReLU(W4·(ψ ⊙ e(τ))).

    The τ are shared by all members (as in the public code), so the cosine features are computed
    once; every layer is one batched matmul over the members. forward returns (N, B, H)."""

    def __init__(
        self,
        n: int,
        obs_dim: int,
        act_dim: int,
        hidden: int = 256,
        embedding_dim: int = 512,
        merge_hidden: int = 256,
        init: str = "public",
    ):
        super().__init__()
        trunk, merge = ("kaiming", "lecun") if init == "public" else (init, init)
        self.w1 = EnsembleLinear(n, obs_dim + act_dim, hidden, trunk)
        self.w2 = EnsembleLinear(n, hidden, embedding_dim, trunk)
        self.w3 = EnsembleLinear(n, embedding_dim, embedding_dim, trunk)
        self.w4 = EnsembleLinear(n, embedding_dim, merge_hidden, merge)
        self.w5 = EnsembleLinear(n, merge_hidden, 1, merge)
        self.register_buffer("j_pi", torch.arange(1, embedding_dim + 1) * math.pi, persistent=False)
        self.amp_dtype: torch.dtype | None = None  # bf16: autocast the E-wide layers only

    @classmethod
    def from_config(cls, n: int, obs_dim: int, act_dim: int, config) -> EnsembleIQNCritic:
        """N members with a distributional config's sizes (DREDQConfig and its variants)."""
        init = "public" if config.init == "public" else "torch"
        return cls(
            n,
            obs_dim,
            act_dim,
            config.critic_hidden,
            config.embedding_dim,
            config.merge_hidden,
            init,
        )

    def forward(self, obs: torch.Tensor, action: torch.Tensor, taus: torch.Tensor) -> torch.Tensor:
        n = self.w1.weight.shape[0]
        b, h = taus.shape
        psi = F.relu(self.w2(F.relu(self.w1.forward_cat(obs, action))))  # ψ(s, a): (N, B, E)
        cos = torch.cos(taus.unsqueeze(-1) * self.j_pi)  # (B, H, E), shared by the members
        with torch.autocast(
            obs.device.type, self.amp_dtype or torch.bfloat16, enabled=self.amp_dtype is not None
        ):
            e = torch.sigmoid(self.w3(cos.reshape(b * h, -1)))  # (N, B·H, E)
            x = psi.unsqueeze(2) * e.view(n, b, h, -1)  # (N, B, H, E)
            x = F.relu(self.w4(x))  # (N, B, H, merge)
        # the quantile values themselves stay fp32: κ = 0.01 is finer than bf16's resolution
        return self.w5(x.float()).squeeze(-1)  # (N, B, H)


def _linear(d_in: int, d_out: int, scheme: str) -> nn.Linear:
    layer = nn.Linear(d_in, d_out)
    init_linear_(layer.weight, layer.bias, d_in, scheme)
    return layer
