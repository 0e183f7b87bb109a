"""How values travel inside a message (messages.py declares the messages): the field kinds,
their validation on decode, and arrays packed as one block. Written for speed: a Transitions
message is decoded per step by a learner, an ActRequest per step by an actor. Pure.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

MAX_MESSAGE_BYTES = 64 << 20  # weights of the paper-size agents are ~10 MB; nothing else is big
MAX_SMALL_BYTES = 4 << 20  # every message but Weights and Examples
MAX_ARRAY_ELEMENTS = 16 << 20
MAX_TEXT = 4096
MAX_RANK = 8
DTYPES = ("float32", "float64", "int64", "bool")
_WIRE_DTYPES = {np.dtype(n).newbyteorder("<"): n for n in DTYPES}  # little-endian on the wire


class WireError(ValueError):
    """A message that must be dropped: `reason` is a short label for the counters."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# --- field kinds: each validates one decoded value ---------------------------------------------
@dataclasses.dataclass(frozen=True)
class Arr:
    """An ndarray field of `dtype` and `rank` (None: any rank); `finite` refuses NaN and inf."""

    dtype: str = "float32"
    rank: int | None = 1
    finite: bool = True
    optional: bool = False


@dataclasses.dataclass(frozen=True)
class Num:
    """int, float (finite), bool or str field; str up to MAX_TEXT characters."""

    kind: type
    optional: bool = False


@dataclasses.dataclass(frozen=True)
class Map:
    """A str → value map: of arrays (`Arr`) or of plain JSON-like numbers/strings/bools."""

    values: Arr | None = None
    max_items: int = 256
    blobs: bool = False  # values are bytes (each an encoded message: TransitionsBatch)


_PLAIN = frozenset((float, int, str, bool, bytes, type(None)))  # exact types: sent as they are


def encode_value(value: Any) -> Any:
    if type(value) in _PLAIN:  # the common case first (an Observation's info: ~30 floats)
        return value
    if isinstance(value, np.ndarray):
        name = _WIRE_DTYPES.get(value.dtype)  # dtype.name is a slow Python property
        if name is None:
            if value.dtype.name not in DTYPES:
                raise TypeError(f"cannot send dtype {value.dtype}")
            value, name = value.astype(value.dtype.newbyteorder("<")), value.dtype.name
        arr = np.ascontiguousarray(value)
        return {"dtype": name, "shape": list(arr.shape), "data": arr.tobytes()}
    if isinstance(value, dict):
        return {str(k): encode_value(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | list):
        return [encode_value(v) for v in value]
    return value


_LITTLE = {name: np.dtype(name).newbyteorder("<") for name in DTYPES}
_ARRAY_KEYS = frozenset(("dtype", "shape", "data"))


def decode_array(name: str, raw: Any, spec: Arr, unchecked: list | None = None) -> np.ndarray:
    """The array `raw` holds, validated. Written for speed (it runs for every array of every
    message a learner or actor gets): plain type checks, one dtype lookup. Finiteness: checked
    here, or, given `unchecked`, left to `check_finite` over all of a message's float arrays."""
    if type(raw) is not dict or raw.keys() != _ARRAY_KEYS:
        raise WireError("bad_array", f"{name}: expected {{dtype, shape, data}}")
    dtype, shape, data = raw["dtype"], raw["shape"], raw["data"]
    if dtype != spec.dtype:
        raise WireError("bad_dtype", f"{name}: dtype {dtype!r}, expected {spec.dtype}")
    if type(shape) is not list:
        raise WireError("bad_shape", f"{name}: shape {shape!r}")
    rank = len(shape)
    if spec.rank is not None and rank != spec.rank:
        raise WireError("bad_shape", f"{name}: rank {rank}, expected {spec.rank}")
    if rank > MAX_RANK:
        raise WireError("bad_shape", f"{name}: rank {rank} > {MAX_RANK}")
    count = 1
    for n in shape:
        if type(n) is not int or n < 0:
            raise WireError("bad_shape", f"{name}: shape {shape!r}")
        if n > MAX_ARRAY_ELEMENTS:
            raise WireError("oversize", f"{name}: shape {shape}")
        count *= n
    if count > MAX_ARRAY_ELEMENTS:
        raise WireError("oversize", f"{name}: shape {shape}")
    if type(data) is not bytes:
        raise WireError("bad_array", f"{name}: data is {type(data).__name__}, not bytes")
    little = _LITTLE[dtype]
    if len(data) != count * little.itemsize:
        raise WireError("bad_shape", f"{name}: {len(data)} bytes do not hold shape {shape}")
    arr = np.frombuffer(data, dtype=little)
    if rank != 1:
        arr = arr.reshape(shape)
    if spec.finite and little.kind == "f" and count:
        if unchecked is None:
            check_finite([(name, arr)])
        else:
            unchecked.append((name, arr))
    return arr


def check_finite(arrays: list[tuple[str, np.ndarray]]) -> None:
    """WireError unless every element of every array is finite. Small arrays are checked in one
    numpy pass per dtype (a pass per array costs more than their data); big ones each alone
    (joining them would copy megabytes). The culprit is named only on failure."""
    small: dict[np.dtype, list] = {}
    ok = True
    for _, arr in arrays:
        if arr.size > 4096 or len(arrays) == 1:
            ok = ok and bool(np.isfinite(arr).all())
        else:
            small.setdefault(arr.dtype, []).append(arr.data)
    for dtype, parts in small.items():
        ok = ok and bool(np.isfinite(np.frombuffer(b"".join(parts), dtype)).all())
    if not ok:
        bad = next(name for name, arr in arrays if not np.isfinite(arr).all())
        raise WireError("not_finite", f"{bad}: NaN or inf")


def is_finite_number(value: Any) -> bool:
    """An int or float that is finite; not a bool (a number off the wire or in a peer's stats)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _plain(name: str, raw: Any, kind: type) -> Any:
    if kind is float:
        if not is_finite_number(raw):
            raise WireError("bad_field", f"{name}: expected a finite number, got {raw!r}")
        return float(raw)
    if kind is int and (isinstance(raw, bool) or not isinstance(raw, int)):
        raise WireError("bad_field", f"{name}: expected an integer, got {raw!r}")
    if kind in (bool, str) and not isinstance(raw, kind):
        raise WireError("bad_field", f"{name}: expected {kind.__name__}, got {raw!r}")
    if kind is str and len(raw) > MAX_TEXT:
        raise WireError("oversize", f"{name}: {len(raw)} characters")
    return raw


def decode_field(name: str, raw: Any, spec: Arr | Num | Map, unchecked: list) -> Any:
    if raw is None and getattr(spec, "optional", False):
        return None
    if isinstance(spec, Arr):
        return decode_array(name, raw, spec, unchecked)
    if isinstance(spec, Num):
        return _plain(name, raw, spec.kind)
    if not isinstance(raw, dict) or len(raw) > spec.max_items:
        raise WireError("bad_field", f"{name}: expected a map of at most {spec.max_items}")
    out = {}
    for k, v in raw.items():
        if not isinstance(k, str) or len(k) > 200:
            raise WireError("bad_field", f"{name}: bad key {k!r}")
        if spec.blobs:
            if not isinstance(v, bytes):
                raise WireError("bad_field", f"{name}.{k}: expected bytes")
            out[k] = v
        elif spec.values is not None:
            out[k] = decode_array(f"{name}.{k}", v, spec.values, unchecked)
        elif isinstance(v, bool | str) or v is None:
            out[k] = _plain(f"{name}.{k}", v, type(v)) if v is not None else None
        elif isinstance(v, int | float):
            out[k] = _plain(f"{name}.{k}", v, float if isinstance(v, float) else int)
        elif isinstance(v, list) and len(v) <= 64 and all(isinstance(x, int | float) for x in v):
            out[k] = [_plain(f"{name}.{k}", float(x), float) for x in v]
        else:
            raise WireError("bad_field", f"{name}.{k}: unsupported value {type(v).__name__}")
    return out


def encode_block(msg: Any) -> tuple[dict[str, Any], list[int]]:
    columns = []
    for name in msg.BLOCK:
        arr = getattr(msg, name)
        rank = msg.FIELDS[name].rank
        if not isinstance(arr, np.ndarray) or arr.dtype.kind != "f" or arr.dtype.itemsize != 4:
            raise TypeError(f"{msg.TYPE}.{name} must be a float32 array")
        if arr.ndim != rank:
            raise ValueError(f"{msg.TYPE}.{name} has rank {arr.ndim}, expected {rank}")
        columns.append(arr if rank == 2 else arr[:, None])
    rows = {len(c) for c in columns}
    if len(rows) != 1:
        raise ValueError(f"{msg.TYPE}: the fields {msg.BLOCK} differ in rows: {sorted(rows)}")
    block = np.concatenate(columns, axis=1, dtype=_LITTLE["float32"])
    wire = {"dtype": "float32", "shape": list(block.shape), "data": block.tobytes()}
    return wire, [c.shape[1] for c in columns]


_BLOCK = Arr("float32", 2)


def decode_block(cls: Any, body: dict, unchecked: list) -> dict[str, np.ndarray]:
    """The `cls.BLOCK` fields as views of the one array, each as wide as "widths" says."""
    if "block" not in body or "widths" not in body:
        raise WireError("bad_field", f"{cls.TYPE}: missing block or widths")
    block, widths = decode_array("block", body["block"], _BLOCK, unchecked), body["widths"]
    if (
        type(widths) is not list
        or len(widths) != len(cls.BLOCK)
        or any(type(w) is not int or w < 0 for w in widths)
        or sum(widths) != block.shape[1]
    ):
        raise WireError("bad_shape", f"{cls.TYPE}: widths {widths!r} for block {block.shape}")
    out, at = {}, 0
    for name, width in zip(cls.BLOCK, widths, strict=True):
        if cls.FIELDS[name].rank == 1:
            if width != 1:
                raise WireError("bad_shape", f"{cls.TYPE}.{name}: width {width}, expected 1")
            out[name] = block[:, at]
        else:
            out[name] = block[:, at : at + width]
        at += width
    return out
