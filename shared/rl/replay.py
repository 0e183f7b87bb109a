"""Replay storage for the agents: a ring buffer of transitions and EBSAC's success-example buffer.

Both sample uniformly with replacement from their own seeded `np.random.Generator`, and both
save their generator state, so a resumed run draws exactly the batches the uninterrupted run would.
Inputs are validated on the way in: a NaN or a mis-shaped row raises ValueError instead of
silently poisoning every later update that samples it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

_FIELDS = ("obs", "action", "reward", "next_obs", "done", "cost")


class TorchBatch(NamedTuple):
    """A `Batch` as torch tensors on one device (same fields, same shapes, float32)."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    done: torch.Tensor
    cost: torch.Tensor


# eq=False: the generated __eq__ would compare arrays elementwise and fail on `bool(...)`.
@dataclass(frozen=True, eq=False)
class Batch:
    """B transitions: obs/next_obs (B, obs_dim), action (B, act_dim), reward/done/cost (B,).

    All float32; done is 1.0 for a terminal transition (no bootstrap), cost 0 when not recorded.
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray
    cost: np.ndarray

    def to_torch(self, device: torch.device | str) -> TorchBatch:
        """The batch as float32 tensors on `device` (sampled arrays are fresh, so no copy here)."""
        return TorchBatch(
            *(torch.from_numpy(getattr(self, f)).to(device, non_blocking=True) for f in _FIELDS)
        )


def _positive_int(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _checked(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """`value` as float32 of exactly `shape`, all finite (checked after the cast: 1e39 -> inf)."""
    arr = np.asarray(value, dtype=np.float32)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return _finite(name, arr)


def _finite(name: str, arr: np.ndarray) -> np.ndarray:
    """`arr` itself, or ValueError naming the first element that is NaN or inf and where."""
    if not np.isfinite(arr).all():
        at = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name} must be finite, got {arr[at]} at index {at}")
    return arr


def _checked_done(value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = _checked("done", value, shape)
    # done multiplies the bootstrap term; anything but 0/1 is a caller bug, not a soft terminal.
    if not ((arr == 0.0) | (arr == 1.0)).all():  # (np.isin: ~10x the time for one row)
        raise ValueError(f"done must be 0 or 1, got {value!r}")
    return arr


class ReplayBuffer:
    """Fixed-capacity ring of transitions; when full, each add overwrites the oldest one."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, seed: int | None = None):
        self._capacity = _positive_int("capacity", capacity)
        self.obs_dim = _positive_int("obs_dim", obs_dim)
        self.act_dim = _positive_int("act_dim", act_dim)
        o, a = (self.obs_dim,), (self.act_dim,)
        self._shapes = dict(obs=o, action=a, reward=(), next_obs=o, done=(), cost=())
        self._data = {
            f: np.zeros((self._capacity, *s), dtype=np.float32) for f, s in self._shapes.items()
        }
        self._ptr = 0  # next slot to write; the oldest transition once the ring is full
        self._size = 0
        self._rng = np.random.default_rng(seed)

    @property
    def capacity(self) -> int:
        return self._capacity

    def __len__(self) -> int:
        return self._size

    def _validated(self, values: dict[str, Any], lead: tuple[int, ...]) -> dict[str, np.ndarray]:
        # An overflowing cast becomes inf and is rejected below; numpy's warning would be noise.
        with np.errstate(over="ignore"):
            return {
                f: _checked_done(v, lead) if f == "done" else _checked(f, v, lead + self._shapes[f])
                for f, v in values.items()
            }

    def add(
        self,
        obs: Any,
        action: Any,
        reward: float,
        next_obs: Any,
        done: float | bool,
        cost: float = 0.0,
    ) -> None:
        """Store one transition (validated first, so a rejected one leaves the buffer unchanged)."""
        rows = self._validated(
            dict(obs=obs, action=action, reward=reward, next_obs=next_obs, done=done, cost=cost),
            (),
        )
        for f, v in rows.items():
            self._data[f][self._ptr] = v
        self._ptr = (self._ptr + 1) % self._capacity
        self._size = min(self._size + 1, self._capacity)

    def add_batch(
        self,
        obs: Any,
        action: Any,
        reward: Any,
        next_obs: Any,
        done: Any,
        cost: Any = None,
    ) -> None:
        """Store n transitions (leading dim n), exactly as n calls of `add` in order would."""
        if np.ndim(reward) != 1:  # reward fixes n; every other field is checked against it
            raise ValueError(f"reward must have shape (n,), got {np.shape(reward)}")
        n = int(np.shape(reward)[0])
        if cost is None:
            cost = np.zeros(n, dtype=np.float32)
        rows = self._validated(
            dict(obs=obs, action=action, reward=reward, next_obs=next_obs, done=done, cost=cost),
            (n,),
        )
        if n == 0:
            return
        # Of more than `capacity` rows only the last `capacity` survive; skip the rest up front so
        # the two slice writes below never hit the same slot twice.
        skip = max(0, n - self._capacity)
        start, m = (self._ptr + skip) % self._capacity, n - skip
        first = min(m, self._capacity - start)  # rows before the ring end, the rest wrap to 0
        for f, v in rows.items():
            self._data[f][start : start + first] = v[skip : skip + first]
            self._data[f][: m - first] = v[skip + first :]
        self._ptr = (start + m) % self._capacity
        self._size = min(self._size + n, self._capacity)

    def sample(self, batch_size: int) -> Batch:
        """`batch_size` transitions drawn uniformly with replacement from those stored."""
        batch_size = _positive_int("batch_size", batch_size)
        if self._size == 0:
            raise ValueError("cannot sample from an empty ReplayBuffer")
        idx = self._rng.integers(0, self._size, batch_size)
        # Fancy indexing returns fresh contiguous arrays (safe to hand to torch); measured as fast
        # as np.take on the rows and ~4x faster on the 1-D fields.
        return Batch(*(self._data[f][idx] for f in _FIELDS))

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly: the stored rows, ring pointer, size and RNG state.

        Only the stored part is saved: before the ring is full it is rows [0, size), after that
        the whole array. Values are numpy arrays, ints and the generator's plain-dict state.
        """
        d: dict[str, Any] = {f: self._data[f][: self._size].copy() for f in _FIELDS}
        d.update(
            capacity=self._capacity,
            obs_dim=self.obs_dim,
            act_dim=self.act_dim,
            ptr=self._ptr,
            size=self._size,
            rng_state=self._rng.bit_generator.state,
        )
        return d

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a `state_dict` of a buffer with the same capacity and dims (validated first)."""
        for key in ("capacity", "obs_dim", "act_dim"):
            if int(d[key]) != getattr(self, "_capacity" if key == "capacity" else key):
                raise ValueError(f"state_dict has {key}={d[key]!r}, this buffer differs")
        size, ptr = int(d["size"]), int(d["ptr"])
        if not 0 <= size <= self._capacity:
            raise ValueError(f"state_dict size must be in [0, {self._capacity}], got {size}")
        # Before the ring fills, the pointer is the size; after, it may be any slot.
        if not (0 <= ptr < self._capacity and (ptr == size or size == self._capacity)):
            raise ValueError(f"state_dict ptr={ptr} is inconsistent with size={size}")
        rows = self._validated({f: d[f] for f in _FIELDS}, (size,))
        rng = np.random.default_rng()
        rng.bit_generator.state = d["rng_state"]  # raises ValueError on a foreign generator state
        for f, v in rows.items():
            self._data[f][:size] = v
            if self._size > size:  # rows a smaller state does not hold; beyond: still untouched
                self._data[f][size : self._size] = 0.0  # (zeroing all would commit every page)
        self._ptr, self._size, self._rng = ptr, size, rng


class ExampleBuffer:
    """EBSAC's fixed set of success-example observations S*, sampled uniformly with replacement."""

    def __init__(self, observations: np.ndarray, seed: int | None = None):
        self._obs = self._checked_examples(observations)
        self._rng = np.random.default_rng(seed)

    @staticmethod
    def _checked_examples(observations: Any) -> np.ndarray:
        with np.errstate(over="ignore"):  # an overflow becomes inf, rejected below
            arr = np.array(observations, dtype=np.float32)  # a copy: the caller's edits are moot
        if arr.ndim != 2 or 0 in arr.shape:
            raise ValueError(f"observations must be (n >= 1, obs_dim >= 1), got {arr.shape}")
        return _finite("observations", arr)

    @property
    def obs_dim(self) -> int:
        return self._obs.shape[1]

    def __len__(self) -> int:
        return self._obs.shape[0]

    def sample(self, batch_size: int) -> np.ndarray:
        """(batch_size, obs_dim) float32 examples drawn uniformly with replacement."""
        batch_size = _positive_int("batch_size", batch_size)
        return self._obs[self._rng.integers(0, len(self), batch_size)]

    def state_dict(self) -> dict[str, Any]:
        return {"observations": self._obs.copy(), "rng_state": self._rng.bit_generator.state}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore the examples and generator; the observation width must match this buffer's."""
        obs = self._checked_examples(d["observations"])
        if obs.shape[1] != self.obs_dim:
            raise ValueError(f"state_dict obs_dim={obs.shape[1]}, this buffer has {self.obs_dim}")
        rng = np.random.default_rng()
        rng.bit_generator.state = d["rng_state"]
        self._obs, self._rng = obs, rng
