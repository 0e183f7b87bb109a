"""Digests that say whether two runs hold the same experience and the same networks: the
services' learners write them at exit, and the lockstep test compares them with the in-process
trainer's checkpoint. Pure: tensors and arrays in, hex strings out."""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import torch

REPLAY_FIELDS = ("obs", "action", "reward", "next_obs", "done", "cost")


def replay_digest(buffer_state: dict[str, Any]) -> str:
    """sha256 over the stored rows of a ReplayBuffer.state_dict(), field by field, in order."""
    h = hashlib.sha256()
    for name in REPLAY_FIELDS:
        arr = np.ascontiguousarray(buffer_state[name], dtype=np.float32)
        h.update(name.encode())
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def weights_digest(nets: dict[str, dict[str, torch.Tensor]]) -> str:
    """sha256 over every network's parameters and buffers (Agent.state_dict()["nets"])."""
    h = hashlib.sha256()
    for net in sorted(nets):
        for name in sorted(nets[net]):
            t = nets[net][name].detach().to("cpu", torch.float32).contiguous()
            h.update(f"{net}.{name}{tuple(t.shape)}".encode())
            h.update(t.numpy().tobytes())
    return h.hexdigest()
