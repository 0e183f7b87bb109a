"""The wire codec's refusals (shared/transport/messages.py), each with its reason: the envelope,
the fields, sizes, garbage. Arrays: test_wire_arrays.py.
"""

from __future__ import annotations

import math
import random

import msgpack
import numpy as np
import pytest
from wire_helpers import (
    CLASSES,
    body_of,
    pack,
    reason_of,
    sample,
    tamper_obs,
)

from shared.transport import messages as wire
from shared.transport.messages import (
    MAX_ARRAY_ELEMENTS,
    MAX_MESSAGE_BYTES,
    MAX_SMALL_BYTES,
    MAX_TEXT,
    SCHEMA_VERSION,
    ActReply,
    ActRequest,
    Observation,
    Transitions,
    Weights,
    WireError,
    decode,
    encode,
)


# --- refusals, each with its reason --------------------------------------------------------------
def test_schema_version():
    body = body_of(sample(ActRequest))
    for v in (0, SCHEMA_VERSION - 1, SCHEMA_VERSION + 1, str(SCHEMA_VERSION), None, 1.5):
        assert reason_of(pack({**body, "v": v})) == "schema_version", v
    del body["v"]
    assert reason_of(pack(body)) == "schema_version"


def test_unknown_or_unexpected_type():
    body = body_of(sample(ActRequest))
    for t in ("nope", "", None, 3, "ACT_REQUEST"):
        assert reason_of(pack({**body, "type": t})) == "unexpected_type", t
    raw = encode(sample(ActRequest))
    assert reason_of(raw, Weights) == "unexpected_type"
    assert reason_of(raw, Weights, ActReply) == "unexpected_type"
    assert isinstance(decode(raw, Weights, ActRequest), ActRequest)
    body.pop("type")
    assert reason_of(pack(body)) == "unexpected_type"


def test_unhashable_type_field_is_refused():
    """BUG (see report): REGISTRY.get(<list>) raises TypeError: unhashable type."""
    body = body_of(sample(ActRequest))
    for t in ([1], {"a": 1}, ["act_request"]):
        assert reason_of(pack({**body, "type": t})) == "unexpected_type", t


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_float_fields(bad):
    body = body_of(sample(Observation))
    assert reason_of(pack({**body, "reward": bad})) == "bad_field"
    assert reason_of(pack({**body, "info": {**body["info"], "cost": bad}})) == "bad_field"
    assert reason_of(pack({**body, "info": {**body["info"], "pose": [0.0, bad]}})) == "bad_field"
    score = body_of(sample(wire.ScoreReply))
    assert reason_of(pack({**score, "score": bad})) == "bad_field"


def test_field_kinds():
    body = body_of(sample(Observation))
    for name, bad in [
        ("reward", "1.0"), ("reward", True), ("reward", None), ("reward", [1.0]),
        ("seq", 1.0), ("seq", True), ("seq", "7"), ("seq", None),
        ("terminated", 1), ("terminated", "true"), ("terminated", None),
        ("robot", 5), ("robot", b"r0"), ("robot", None),
        ("info", [1, 2]), ("info", "x"), ("info", None),
        ("deadman", 0.5),
    ]:  # fmt: skip
        assert reason_of(pack({**body, name: bad})) == "bad_field", (name, bad)
    assert decode(pack({**body, "reward": 3}), Observation).reward == 3.0  # an int is a number


def test_map_fields():
    body = body_of(sample(Observation))
    for info in (
        {"nested": {"a": 1}},
        {"bytes": b"\0"},
        {"long_list": [0.0] * 65},
        {"mixed_list": [1.0, "x"]},
        {"k" * 201: 1},
        {str(i): i for i in range(257)},
    ):
        assert reason_of(pack({**body, "info": info})) == "bad_field", list(info)[:1]
    info = {"flag": True, "n": -3, "x": 0.5, "s": "text", "none": None, "pose": [1, 2.5]}
    back = decode(pack({**body, "info": info}), Observation)
    assert back.info == {**info, "pose": [1.0, 2.5]}
    w = body_of(sample(Weights))
    w["tensors"] = {"t": [1.0, 2.0]}
    assert reason_of(pack(w)) == "bad_array"
    w["tensors"] = {str(i): body_of(sample(Weights))["tensors"]["actor.trunk.0.bias"]
                    for i in range(513)}  # fmt: skip
    assert reason_of(pack(w)) == "bad_field"


def test_missing_and_unknown_fields():
    body = body_of(sample(Transitions))
    assert set(body) == Transitions.KEYS
    for name in Transitions.KEYS - {"v", "type"}:  # `reply` too: a default, but not optional
        partial = {k: v for k, v in body.items() if k != name}
        assert reason_of(pack(partial)) == "bad_field", name
    assert reason_of(pack({**body, "extra": 1})) == "bad_field"
    assert reason_of(pack({**body, "extra": None, "more": "x"})) == "bad_field"
    command = body_of(sample(wire.Command, optional_none=True))
    del command["seed"], command["action"]  # optional with defaults: may be left out
    back = decode(pack(command), wire.Command)
    assert back.seed is None and back.action is None


def test_unknown_field_with_a_binary_key_is_refused():
    """BUG (see report): sorted() of {str, bytes} keys raises TypeError."""
    body = body_of(sample(ActRequest))
    assert reason_of(pack({**body, b"extra": 1, "more": 2})) == "bad_field"


@pytest.mark.parametrize(
    "cls,field", [(ActReply, "action"), (wire.ScoreReply, "score")], ids=["action", "score"]
)
def test_missing_optional_field_without_a_default(cls, field):
    """BUG (see report): an optional field left out is skipped, and the dataclass then raises
    TypeError (missing positional argument). Either None or a WireError is fine."""
    body = body_of(sample(cls))
    del body[field]
    try:
        msg = decode(pack(body), cls)
    except WireError:
        return
    assert getattr(msg, field) is None


def test_text_too_long():
    body = body_of(sample(ActRequest))
    assert decode(pack({**body, "robot": "x" * MAX_TEXT}), ActRequest).robot == "x" * MAX_TEXT
    assert reason_of(pack({**body, "robot": "x" * (MAX_TEXT + 1)})) == "oversize"


def test_oversize():
    big = pack({**body_of(sample(ActRequest)), "pad": b"\0" * MAX_SMALL_BYTES})
    assert reason_of(big, ActRequest) == "oversize"
    assert reason_of(b"\0" * (MAX_MESSAGE_BYTES + 1)) == "oversize"
    assert reason_of(b"\0" * (MAX_MESSAGE_BYTES + 1), Weights) == "oversize"
    # an array that claims more elements than allowed is refused before its bytes are looked at
    assert reason_of(tamper_obs(shape=[MAX_ARRAY_ELEMENTS + 1], data=b"")) == "oversize"
    w = body_of(sample(Weights))
    w["tensors"]["big"] = {"dtype": "float32", "shape": [1 << 13, 1 << 12, 1], "data": b""}
    assert reason_of(pack(w)) == "oversize"


def test_each_type_keeps_its_own_size_limit():
    """BUG (see report): the limit is the largest of the *expected* types, checked before the type
    is known, so an 8 MB ActRequest passes `decode(raw)` or `decode(raw, ActRequest, Weights)`."""
    obs = np.zeros(2_000_000, np.float32)
    raw = encode(ActRequest(robot="r0", seq=1, role="forward", obs=obs))
    assert len(raw) > MAX_SMALL_BYTES
    assert reason_of(raw, ActRequest) == "oversize"
    assert reason_of(raw, ActRequest, Weights) == "oversize"
    assert reason_of(raw) == "oversize"


def test_absurd_shapes_are_refused():
    """BUG (see report): numpy's reshape raises ValueError for rank > 64 or a dimension beyond
    intp, even with zero elements (count 0 matches empty data)."""
    w = body_of(sample(Weights))
    for shape, data in (([1] * 65, b"\0" * 4), ([0, 2**63], b""), ([0, 2**62], b""),
                        ([2**64 - 1, 0], b"")):  # fmt: skip
        w["tensors"] = {"t": {"dtype": "float32", "shape": shape, "data": data}}
        with pytest.raises(WireError):
            decode(pack(w), Weights)
    assert reason_of(tamper_obs(shape=[2**64 - 1], data=b"")) == "oversize"


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.TYPE)
def test_truncated_bytes(cls):
    raw = encode(sample(cls))
    cuts = sorted({0, 1, 2, 3, len(raw) // 4, len(raw) // 2, len(raw) - 2, len(raw) - 1,
                   *range(0, len(raw), max(1, len(raw) // 40))})  # fmt: skip
    for cut in cuts:
        assert reason_of(raw[:cut]) == "undecodable", cut


def test_garbage_and_non_map_top_level():
    rng = random.Random(5)
    for _ in range(200):
        raw = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
        with pytest.raises(WireError):
            decode(raw)
    for top in ([1, 2], 5, "act_request", None, True, 1.5, b"bytes", []):
        assert reason_of(pack(top)) == "undecodable", top
    assert reason_of(b"\xc1") == "undecodable"  # the one byte msgpack never uses
    assert reason_of(pack({1: 2})) == "undecodable"  # non-string map keys
    assert reason_of(encode(sample(ActRequest)) + b"\x00") == "undecodable"  # trailing bytes
    body = body_of(sample(ActRequest))
    raw = pack({**body, "robot": "RRRR"}).replace(b"RRRR", b"\xff\xfe\xff\xfe")
    assert reason_of(raw) == "undecodable"  # invalid UTF-8 in a str


def test_ext_types_are_refused():
    body = body_of(sample(ActRequest))
    for value in (msgpack.ExtType(5, b"x"), msgpack.Timestamp(1, 0)):
        assert reason_of(pack({**body, "robot": value})) == "bad_field"
