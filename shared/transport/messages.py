"""The one codec for every message the services exchange (msgpack; no pickle).

    raw = encode(ActRequest(robot="r0", seq=7, role="forward", obs=obs, min_version=0))
    msg = decode(raw, ActRequest)           # WireError on anything malformed: never trusted

A message is a msgpack map: {"v": SCHEMA_VERSION, "type": <name>, <field>: <value>, ...}. Arrays
travel as {"dtype": "float32", "shape": [...], "data": <bytes>}; the per-row float fields of a
Transitions message as one such array, "block", with their "widths" (one copy and one finiteness
pass for six fields instead of six: the learner decodes one per step). Decoding checks
the schema version, the type, every field's kind, every array's dtype, rank, element count and
finiteness, and the total size, before a message object exists; callers count and drop what
fails (`Decoder`). The messages are declared in message_types.py (re-exported here); the
values' codec is codec.py. Pure: no clock, no socket.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

import msgpack
import numpy as np

from shared.transport.codec import (
    DTYPES,
    MAX_ARRAY_ELEMENTS,
    MAX_MESSAGE_BYTES,
    MAX_RANK,
    MAX_SMALL_BYTES,
    MAX_TEXT,
    Arr,
    Map,
    Num,
    WireError,
    check_finite,
    decode_block,
    decode_field,
    encode_block,
    encode_value,
    is_finite_number,
)
from shared.transport.message_types import (
    MAX_BATCH,
    REGISTRY,
    SCHEMA_VERSION,
    ActReply,
    ActRequest,
    Command,
    Examples,
    Heartbeat,
    LearnerAck,
    Message,
    Observation,
    ScoreReply,
    ScoreRequest,
    Transitions,
    TransitionsBatch,
    Turn,
    Weights,
)

__all__ = [
    "DTYPES",
    "MAX_ARRAY_ELEMENTS",
    "MAX_BATCH",
    "MAX_MESSAGE_BYTES",
    "MAX_RANK",
    "MAX_SMALL_BYTES",
    "MAX_TEXT",
    "REGISTRY",
    "SCHEMA_VERSION",
    "ActReply",
    "ActRequest",
    "Arr",
    "Command",
    "Decoder",
    "Examples",
    "Heartbeat",
    "LearnerAck",
    "Map",
    "Message",
    "Num",
    "Observation",
    "ScoreReply",
    "ScoreRequest",
    "Transitions",
    "TransitionsBatch",
    "Turn",
    "Weights",
    "WireError",
    "decode",
    "encode",
    "is_finite_number",
    "schema_of",
    "wire_info",
]  # fmt: skip

log = logging.getLogger(__name__)


def encode(msg: Message) -> bytes:
    body = {"v": SCHEMA_VERSION, "type": msg.TYPE}
    if msg.BLOCK:
        body["block"], body["widths"] = encode_block(msg)
    for name in msg.FIELDS:
        if name not in msg.BLOCK:
            body[name] = encode_value(getattr(msg, name))
    return msgpack.packb(body, use_bin_type=True)


def decode(raw: bytes | bytearray | memoryview, *expected: type[Message]) -> Message:
    """Validate and build a message of one of the `expected` types; WireError otherwise."""
    raw = bytes(raw)
    limit = max(t.MAX_BYTES for t in expected) if expected else MAX_MESSAGE_BYTES
    if len(raw) > limit:
        raise WireError("oversize", f"{len(raw)} bytes > {limit}")
    try:
        body = msgpack.unpackb(raw, raw=False, strict_map_key=True, max_bin_len=limit)
    except Exception as err:  # msgpack raises several types for truncated or garbage bytes
        raise WireError("undecodable", f"{type(err).__name__}: {err}") from None
    if not isinstance(body, dict):
        raise WireError("undecodable", f"top level is {type(body).__name__}, not a map")
    if body.get("v") != SCHEMA_VERSION:
        raise WireError("schema_version", f"v={body.get('v')!r}, expected {SCHEMA_VERSION}")
    type_name = body.get("type")
    cls = REGISTRY.get(type_name) if isinstance(type_name, str) else None
    if cls is None or (expected and cls not in expected):
        names = ", ".join(t.TYPE for t in expected)
        raise WireError("unexpected_type", f"type {type_name!r}, expected {names}")
    if len(raw) > cls.MAX_BYTES:
        raise WireError("oversize", f"{cls.TYPE}: {len(raw)} bytes > {cls.MAX_BYTES}")
    unknown = body.keys() - cls.KEYS
    if unknown:
        raise WireError("bad_field", f"{cls.TYPE}: unknown fields {sorted(map(repr, unknown))}")
    unchecked: list[tuple[str, np.ndarray]] = []
    values = decode_block(cls, body, unchecked) if cls.BLOCK else {}
    for name, spec in cls.FIELDS.items():
        if name in values:
            continue
        if name not in body:
            if getattr(spec, "optional", False):
                values[name] = None
                continue
            raise WireError("bad_field", f"{cls.TYPE}: missing {name}")
        values[name] = decode_field(name, body[name], spec, unchecked)
    if unchecked:
        check_finite(unchecked)
    msg = object.__new__(cls)  # every field is in `values`: the frozen __init__'s per-field
    msg.__dict__.update(values)  # object.__setattr__ calls are a third of a small decode
    return msg


def schema_of(raw: bytes) -> int | None:
    """The schema version a message was encoded with (None: not a message of any)."""
    try:
        v = msgpack.unpackb(raw, raw=False).get("v")
    except Exception:  # garbage: no version
        return None
    return v if type(v) is int else None


class Decoder:
    """Decode-or-drop with counts by reason: what /api/status shows as `dropped_messages`."""

    def __init__(self) -> None:
        self.dropped: Counter[str] = Counter()

    def __call__(self, raw: Any, *expected: type[Message], source: str = "") -> Message | None:
        try:
            return decode(raw, *expected)
        except WireError as err:
            self.dropped[err.reason] += 1
            if sum(self.dropped.values()) <= 20 or self.dropped[err.reason] % 1000 == 1:
                log.warning("dropped a malformed message on %s: %s", source or "?", err)
            return None

    @property
    def total(self) -> int:
        return sum(self.dropped.values())


# --- the Observation's info: the env's fields as plain values -----------------------------------
INFO_KEYS = (
    "collision",
    "out_of_bounds",
    "in_reset_set",
    "cost",
    "pose",
    "target_pose",
    "bay_x",
    "v",
    "beta",
    "delta_x",
    "delta_y",
    "delta_theta",
    "delta_v",
)


def wire_info(info: dict[str, Any]) -> dict[str, Any]:
    """The env's info as plain values (bools, floats, lists of floats) for the Observation."""
    out: dict[str, Any] = {}
    for key in INFO_KEYS:
        if key not in info:
            continue
        value = info[key]
        if isinstance(value, bool | np.bool_):
            out[key] = bool(value)
        elif isinstance(value, int | float | np.number) or np.ndim(value) == 0:  # np.ndim: slow
            out[key] = float(value)
        else:
            out[key] = [float(v) for v in np.asarray(value, np.float64).ravel()]
    return out
