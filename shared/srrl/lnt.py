"""LNT's reset reward (Eysenbach et al. 2018; paper §6.2), sparse or dense: a pure function of
one executed step, so the in-process trainer and the supervisor compute the same number."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

ResetReward = Literal["sparse", "dense"]


def lnt_reset_reward(
    kind: ResetReward,
    violation: bool,
    in_reset_set: bool,
    pose: Sequence[float] | None,
    inside_reward: float,
    target: Sequence[float],
    x_max: float = 20.0,
    y_max: float = 5.0,
) -> float:
    """−1 on a violation; else sparse: `inside_reward` inside T (the public code's default,
    `lnt_sparse`), 0 outside; dense: Eq. 10 with the target pose moved to `target`, the centre of
    the spawn area (paper §6.2), scaled by `inside_reward` (= h, so both top out at 0.05)."""
    if violation:
        return -1.0
    if kind == "sparse":
        return inside_reward * float(in_reset_set)
    if pose is None:
        raise ValueError("the dense LNT reset reward needs info['pose'] = (x, y, θ)")
    x, y, theta = (float(v) for v in pose[:3])
    lx, uy, alpha = (float(v) for v in target)
    rx = max(0.0, x_max - abs(x - lx)) / x_max
    ry = max(0.0, y_max - abs(y - uy)) / y_max
    return inside_reward * rx * ry * max(0.0, math.cos(theta - alpha))
