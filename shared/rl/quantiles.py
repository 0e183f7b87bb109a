"""Quantile fractions for IQN critics and the weighted quantile Huber loss (paper Eq. 3–4)."""

from __future__ import annotations

import torch


def sample_taus(
    batch: int,
    n: int,
    generator: torch.Generator | None,
    device: torch.device | str | None = None,
    scale: float = 1.0,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A random stratified partition of (0, scale) per row: (taus, tau_hats, weights), each (B, n).

    As the public code's `_sample_iota`: p_k ∝ u_k + 0.1 with u ~ U[0, 1) (the 0.1 keeps
    every cell at least 0.1 / (1.1·n) wide), taus = cumsum(p) (ends at 1), tau_hats the cell
    midpoints, weights = p (rows sum to 1). taus and tau_hats are then multiplied by `scale`
    (the CVaR level η for the actor, so the fractions cover the lower tail (0, η)); the
    weights are not, so Σ_k p_k Z(η·τ̂_k) estimates the mean of Z over (0, η).
    `generator`, if given, must live on `device`.
    """
    if batch < 1 or n < 1:
        raise ValueError(f"sample_taus: batch and n must be >= 1, got {batch}, {n}")
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"sample_taus: scale must lie in (0, 1], got {scale}")
    u = torch.rand((batch, n), generator=generator, device=device, dtype=dtype)  # (B, n)
    return taus_from_uniform(u, scale)


def taus_from_uniform(
    u: torch.Tensor, scale: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`sample_taus` from its uniform draws u (B, n): what an update captured as one graph does
    with draws made outside it."""
    weights = u + 0.1
    weights = weights / weights.sum(dim=-1, keepdim=True)  # (B, n), p
    taus = torch.cumsum(weights, dim=-1)  # (B, n)
    # τ̂_0 = τ_0 / 2, τ̂_k = (τ_{k-1} + τ_k) / 2
    tau_prev = torch.nn.functional.pad(taus[:, :-1], (1, 0))  # (B, n), τ_{k-1} with τ_{-1} = 0
    tau_hats = 0.5 * (tau_prev + taus)  # (B, n)
    if scale != 1.0:
        taus = scale * taus
        tau_hats = scale * tau_hats
    return taus, tau_hats, weights


def huber(x: torch.Tensor, kappa: float) -> torch.Tensor:
    """optax.huber_loss's convention: 0.5·x² for |x| ≤ κ, κ·(|x| − 0.5·κ) beyond."""
    abs_x = x.abs()
    quadratic = torch.clamp(abs_x, max=kappa)
    linear = abs_x - quadratic
    return 0.5 * quadratic.square() + kappa * linear


def quantile_huber_loss(
    z: torch.Tensor,
    z_target: torch.Tensor,
    tau_hats: torch.Tensor,
    target_weights: torch.Tensor,
    kappa: float,
) -> torch.Tensor:
    """The critics' weighted quantile Huber loss (Eq. 4, with 1/H' replaced by the weights p').

    z: (N, B, H) the N critics' quantiles at fractions tau_hats (B, H);
    z_target: (B, H') target quantiles shared by all members, or (N, B, H') per member;
    target_weights: (B, H') the target fractions' cell widths p' (rows sum to 1);
    kappa: the Huber threshold κ > 0.

    With δ_ij = z_target_j − z_i, ρ_ij = |τ̂_i − 1{δ_ij < 0}| · huber_κ(δ_ij) / κ, where the
    indicator is 0.5 at δ = 0 (the public code's heaviside(z − z_target, 0.5)). Returns the
    mean over (N, B, i) of Σ_j p'_j ρ_ij, the public code's `rho.sum(-1).mean()`. z_target
    and target_weights are detached: the target network gets no gradient from this loss.
    """
    if kappa <= 0.0:
        raise ValueError(f"quantile_huber_loss: kappa must be > 0, got {kappa}")
    if z.dim() != 3:
        raise ValueError(f"quantile_huber_loss: z must be (N, B, H), got {tuple(z.shape)}")
    n_members, batch, h = z.shape
    if tau_hats.shape != (batch, h):
        raise ValueError(
            f"quantile_huber_loss: tau_hats must be {(batch, h)}, got {tuple(tau_hats.shape)}"
        )
    if z_target.dim() == 2:
        z_target = z_target.unsqueeze(0)  # (1, B, H')
    if z_target.dim() != 3 or z_target.shape[0] not in (1, n_members):
        raise ValueError(
            f"quantile_huber_loss: z_target must be (B, H') or (N, B, H'), "
            f"got {tuple(z_target.shape)} for z {tuple(z.shape)}"
        )
    h_target = z_target.shape[-1]
    if z_target.shape[1] != batch or target_weights.shape != (batch, h_target):
        raise ValueError(
            f"quantile_huber_loss: z_target {tuple(z_target.shape)} and target_weights "
            f"{tuple(target_weights.shape)} must agree on (B, H') = ({batch}, H')"
        )
    z_target = z_target.detach()
    target_weights = target_weights.detach()

    delta = z_target.unsqueeze(-2) - z.unsqueeze(-1)  # (N, B, H, H')
    below = torch.heaviside(-delta.detach(), torch.tensor(0.5, dtype=delta.dtype, device=z.device))
    asymmetry = (tau_hats.detach().unsqueeze(-1) - below).abs()  # (N, B, H, H')
    rho = asymmetry * huber(delta, kappa) / kappa * target_weights.unsqueeze(-2)
    return rho.sum(dim=-1).mean()
