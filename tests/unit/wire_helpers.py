"""Valid wire messages built from each class's FIELDS, and the checks the wire codec's tests share
(test_wire.py, test_wire_refusals.py, test_wire_arrays.py, test_wire_fuzz.py).

The decoder's contract: bytes from the bus are untrusted (SPEC §4: any client can publish on any
key), so `decode` either returns a valid message of an expected type or raises `WireError` with a
short `reason` — never any other exception, which would escape `Decoder` and kill a service loop.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np
import pytest

from shared.transport.messages import (
    REGISTRY,
    ActRequest,
    Arr,
    Map,
    Message,
    Num,
    Transitions,
    WireError,
    decode,
    encode,
)

OBS_DIM, ACT_DIM = 302, 2


def array_for(spec: Arr, rng: np.random.Generator, rows: int = 3) -> np.ndarray:
    """A valid array for `spec`: rank 1 → (5,), rank 2 → (rows, 4), any rank → (2, 3, 1)."""
    shape = {1: (5,), 2: (rows, 4), None: (2, 3, 1)}.get(spec.rank, (2,) * (spec.rank or 1))
    if spec.rank == 1 and rows != 3:  # a row field of a block: one value per row
        shape = (rows,)
    if spec.dtype in ("float32", "float64"):
        return rng.standard_normal(shape).astype(spec.dtype)
    if spec.dtype == "int64":
        return np.arange(math.prod(shape), dtype=np.int64).reshape(shape) - 2
    return (np.arange(math.prod(shape)) % 2 == 0).reshape(shape)


def value_for(name: str, spec: Arr | Num | Map, rng: np.random.Generator) -> Any:
    if isinstance(spec, Arr):
        return array_for(spec, rng)
    if isinstance(spec, Map):
        if spec.blobs:
            return {"7": b"\x81\xa1v\x04", "8": bytes(rng.integers(0, 256, 5, dtype=np.uint8))}
        if spec.values is not None:
            return {
                "actor.trunk.0.weight": array_for(spec.values, rng),
                "actor.trunk.0.bias": rng.standard_normal(4).astype(spec.values.dtype),
            }
        return {"collision": False, "cost": 0.25, "steps": 3, "pose": [1.0, -2.0, 0.5],
                "mode": "forward", "bay_x": None}  # fmt: skip
    return {str: f"{name}-value", int: 3, float: -0.75, bool: True}[spec.kind]


def sample(cls: type[Message], seed: int = 0, optional_none: bool = False) -> Message:
    """A valid instance of `cls` built from its FIELDS (so a new message class is covered too)."""
    rng = np.random.default_rng(seed)
    values: dict[str, Any] = {}
    for name, spec in cls.FIELDS.items():
        if optional_none and getattr(spec, "optional", False):
            values[name] = None
        elif name in cls.BLOCK or (cls.BLOCK and isinstance(spec, Arr)):  # rows of one step
            values[name] = array_for(spec, rng, rows=2)
        else:
            values[name] = value_for(name, spec, rng)
    values["robot"], values["seq"] = "r0", 7
    return cls(**values)


def paper_transitions(rows: int = 1) -> Transitions:
    rng = np.random.default_rng(1)
    return Transitions(
        robot="r0",
        seq=11,
        obs=rng.uniform(-1, 1, (rows, OBS_DIM)).astype(np.float32),
        action=rng.uniform(-1, 1, (rows, ACT_DIM)).astype(np.float32),
        reward=np.full(rows, 0.5, np.float32),
        next_obs=rng.uniform(-1, 1, (rows, OBS_DIM)).astype(np.float32),
        done=np.zeros(rows, np.float32),
        cost=np.ones(rows, np.float32),
        policy_version=np.arange(rows, dtype=np.int64),
        role="forward",
        train=True,
        role_steps=100,
    )


def assert_same(a: Any, b: Any, where: str = "") -> None:
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert a.dtype == b.dtype and a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), where
        for k in a:
            assert_same(a[k], b[k], f"{where}.{k}")
    else:
        assert a == b and type(a) is type(b), f"{where}: {a!r} != {b!r}"


def assert_messages_equal(a: Message, b: Message) -> None:
    assert type(a) is type(b)
    for name in a.FIELDS:
        assert_same(getattr(a, name), getattr(b, name), f"{a.TYPE}.{name}")


def body_of(msg: Message) -> dict:
    """The decoded msgpack map of `msg`, to tamper with."""
    return msgpack.unpackb(encode(msg), raw=False)


def pack(body: Any) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def reason_of(raw: bytes, *expected: type[Message]) -> str:
    with pytest.raises(WireError) as info:
        decode(raw, *expected)
    return info.value.reason


def tamper_obs(**changes: Any) -> bytes:
    """An ActRequest whose `obs` array has `changes` (shape, dtype, data) applied."""
    body = body_of(sample(ActRequest))
    body["obs"] = {**body["obs"], **changes}
    return pack(body)


CLASSES = sorted(REGISTRY.values(), key=lambda c: c.TYPE)
