"""The checkpoint container for states without tensors (the supervisor's): msgpack, so that a
process that never touches a tensor need not import torch (~1.7 s of CPU at every start) to
write or read its checkpoint. checkpoint.py chooses it by content and tells the two containers
apart by their first bytes; the body ({"format", "version", "kind", "state"}) is the same.

    data = encode(body)          # HasTensor: a torch.Tensor is inside; TypeError: anything
                                 # else it cannot hold (a class, a lone surrogate, a cycle)
    body = decode(data)          # ValueError: not this container, truncated, damaged

A file is MAGIC, the CRC-32 of the payload (4 bytes, big-endian) and the payload: msgpack with
three extension types, so that what comes back equals what went in — a tuple stays a tuple, an
array keeps its dtype and shape, an integer beyond 64 bits (a PCG64 generator's state) stays
exact (its two's-complement bytes). Nothing is ever constructed from the file but numbers,
strings, bytes, lists, tuples, dicts and arrays.
"""

from __future__ import annotations

import sys
import zlib
from typing import Any

import msgpack
import numpy as np

MAGIC = b"SRRLMPK\x01"
_TUPLE, _ARRAY, _BIGINT = 1, 2, 3
_PLAIN = (int, float, str, bool, type(None), bytes)


class HasTensor(Exception):
    """The state holds a torch.Tensor: it goes into torch's container."""


def encode(body: dict[str, Any]) -> bytes:
    try:
        return _encode(body)
    except (ValueError, OverflowError, RecursionError) as err:  # UnicodeEncodeError among them
        raise TypeError(
            f"a checkpoint cannot hold this state: {type(err).__name__}: {err}"
        ) from None


def _encode(body: dict[str, Any]) -> bytes:
    torch = sys.modules.get("torch")  # no tensor exists where torch was never imported
    if torch is not None and _holds(body, torch.Tensor):  # looked for first: a learner's
        raise HasTensor  # replay (arrays, ~0.7 GB at the paper's sizes) is not copied here
    payload = msgpack.packb(_ext(body), use_bin_type=True)
    return MAGIC + zlib.crc32(payload).to_bytes(4, "big") + payload


def decode(data: bytes) -> Any:
    if not data.startswith(MAGIC) or len(data) < len(MAGIC) + 4:
        raise ValueError("not a msgpack checkpoint")
    crc, payload = data[len(MAGIC) : len(MAGIC) + 4], data[len(MAGIC) + 4 :]
    if zlib.crc32(payload).to_bytes(4, "big") != crc:
        raise ValueError("its checksum does not match (truncated or damaged)")
    return _unpack(payload)


def _unpack(payload: bytes) -> Any:
    return msgpack.unpackb(payload, raw=False, strict_map_key=False, ext_hook=_from_ext)


def _ext(value: Any) -> Any:
    kind = type(value)
    if kind is int and not _fits(value):
        return msgpack.ExtType(
            _BIGINT, value.to_bytes(value.bit_length() // 8 + 1, "big", signed=True)
        )
    if kind in _PLAIN:
        return value
    if isinstance(value, dict):
        return {_key(k): _ext(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_ext(v) for v in value]
    if isinstance(value, tuple):
        return msgpack.ExtType(_TUPLE, msgpack.packb([_ext(v) for v in value], use_bin_type=True))
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject or value.dtype.fields is not None:
            raise TypeError(f"a checkpoint holds arrays of numbers, not of {value.dtype}")
        head = [value.dtype.str, list(value.shape)]
        raw = np.ascontiguousarray(value).tobytes()
        return msgpack.ExtType(_ARRAY, msgpack.packb([*head, raw], use_bin_type=True))
    if isinstance(value, np.generic):
        item = value.item()  # a Python number; np.longdouble's stays itself
        if isinstance(item, np.generic):
            raise TypeError(f"a checkpoint holds numbers Python has, not a {value.dtype}")
        return _ext(item)
    raise TypeError(
        f"a checkpoint holds numbers, strings, arrays, tensors, lists, tuples and dicts; "
        f"got a {kind.__module__}.{kind.__qualname__}"
    )


def _fits(n: int) -> bool:
    """Is `n` one of msgpack's integers (int64 or uint64)?"""
    return -(2**63) <= n < 2**64


def _key(key: Any) -> Any:
    if type(key) is str or (type(key) is int and _fits(key)):
        return key
    raise TypeError(f"a checkpoint's dicts have string or integer keys, not {key!r}")


def _holds(value: Any, tensor: type) -> bool:
    if isinstance(value, dict):
        return any(_holds(v, tensor) for v in value.values())
    if isinstance(value, list | tuple):
        return any(_holds(v, tensor) for v in value if type(v) not in _PLAIN)
    return isinstance(value, tensor)


def _from_ext(code: int, data: bytes) -> Any:
    if code == _TUPLE:
        return tuple(_unpack(data))
    if code == _ARRAY:
        dtype, shape, raw = _unpack(data)
        return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape).copy()
    if code == _BIGINT:
        return int.from_bytes(data, "big", signed=True)
    raise ValueError(f"unknown extension type {code}")
