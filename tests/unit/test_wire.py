"""Unit tests of the wire codec (shared/transport/messages.py): round trips, every refusal and its
reason, fuzz.

The decoder's contract: bytes from the bus are untrusted (SPEC §4: any client can publish on any
key), so `decode` either returns a valid message of an expected type or raises `WireError` with a
short `reason` — never any other exception, which would escape `Decoder` and kill a service loop.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import random
from typing import Any

import msgpack
import numpy as np
import pytest

from shared.transport import messages as wire
from shared.transport.messages import (
    MAX_ARRAY_ELEMENTS,
    MAX_MESSAGE_BYTES,
    MAX_SMALL_BYTES,
    MAX_TEXT,
    REGISTRY,
    SCHEMA_VERSION,
    ActReply,
    ActRequest,
    Arr,
    Decoder,
    Map,
    Message,
    Num,
    Observation,
    Transitions,
    Weights,
    WireError,
    decode,
    encode,
)

OBS_DIM, ACT_DIM = 302, 2


# --- building valid messages ---------------------------------------------------------------------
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


CLASSES = sorted(REGISTRY.values(), key=lambda c: c.TYPE)


# --- round trips ---------------------------------------------------------------------------------
def test_registry_lists_every_message_class():
    assert {c.__name__ for c in CLASSES} >= {
        "Command", "Observation", "Transitions", "Examples", "LearnerAck", "Weights",
        "ActRequest", "ActReply", "ScoreRequest", "ScoreReply", "Heartbeat",
    }  # fmt: skip
    for type_name, cls in REGISTRY.items():
        assert type_name == cls.TYPE and list(cls.FIELDS)[:2] == ["robot", "seq"]


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.TYPE)
def test_round_trip_every_message(cls):
    msg = sample(cls)
    raw = encode(msg)
    assert isinstance(raw, bytes)
    assert_messages_equal(decode(raw), msg)
    assert_messages_equal(decode(raw, cls), msg)
    assert_messages_equal(decode(bytearray(raw), cls), msg)
    assert_messages_equal(decode(memoryview(raw), cls), msg)


@pytest.mark.parametrize(
    "cls", [c for c in CLASSES if any(getattr(s, "optional", False) for s in c.FIELDS.values())],
    ids=lambda c: c.TYPE,
)  # fmt: skip
def test_round_trip_with_optional_fields_none(cls):
    msg = sample(cls, optional_none=True)
    assert_messages_equal(decode(encode(msg), cls), msg)


def test_round_trip_paper_size_transitions():
    msg = paper_transitions(rows=4)
    back = decode(encode(msg), Transitions)
    assert_messages_equal(back, msg)
    assert back.obs.dtype == np.float32 and back.obs.shape == (4, OBS_DIM)
    assert back.policy_version.dtype == np.int64


def test_round_trip_edge_values():
    rng = np.random.default_rng(3)
    obs = rng.standard_normal(OBS_DIM).astype(np.float32)
    obs[:4] = [np.finfo(np.float32).max, np.finfo(np.float32).tiny, -0.0, 0.0]
    msg = ActRequest(robot="a" * 64, seq=2**63 - 1, role="reset", obs=obs, min_version=-1)
    assert_messages_equal(decode(encode(msg), ActRequest), msg)
    empty = ActRequest(robot="r0", seq=0, role="forward", obs=np.zeros(0, np.float32))
    assert decode(encode(empty)).obs.shape == (0,)


def test_encode_accepts_non_contiguous_and_numpy_scalars():
    obs = np.arange(20, dtype=np.float32)[::2]  # a strided view
    msg = ActRequest(robot="r0", seq=np.int64(4), role="forward", obs=obs, min_version=0)
    back = decode(encode(msg), ActRequest)
    np.testing.assert_array_equal(back.obs, obs)
    assert back.seq == 4 and type(back.seq) is int


def test_encode_refuses_dtypes_the_wire_does_not_carry():
    with pytest.raises(TypeError):
        encode(ActRequest(robot="r0", seq=1, role="forward", obs=np.zeros(3, np.int32)))


def test_encode_sends_big_endian_arrays_by_value():
    """BUG (see report): a '>f4' array has dtype name 'float32', so its big-endian bytes go out
    labelled float32 and decode as garbage on a little-endian host."""
    obs = np.arange(4, dtype=">f4")
    back = decode(encode(ActRequest(robot="r0", seq=1, role="forward", obs=obs)), ActRequest)
    np.testing.assert_array_equal(back.obs, [0.0, 1.0, 2.0, 3.0])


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


def tamper_obs(**changes: Any) -> bytes:
    body = body_of(sample(ActRequest))
    body["obs"] = {**body["obs"], **changes}
    return pack(body)


def test_bad_shape():
    good = sample(ActRequest).obs  # (5,) float32
    data = good.tobytes()
    assert reason_of(tamper_obs(shape=[5, 1])) == "bad_shape"  # rank 2 for a rank-1 field
    assert reason_of(tamper_obs(shape=[])) == "bad_shape"
    assert reason_of(tamper_obs(shape=[4])) == "bad_shape"  # bytes for 5, shape says 4
    assert reason_of(tamper_obs(shape=[6])) == "bad_shape"
    assert reason_of(tamper_obs(data=data[:-1])) == "bad_shape"
    assert reason_of(tamper_obs(data=data + b"\0")) == "bad_shape"
    assert reason_of(tamper_obs(data=b"")) == "bad_shape"
    for shape in ([-5], [5.0], [True], ["5"], 5, "5", None, {"0": 5}, [None]):
        assert reason_of(tamper_obs(shape=shape)) == "bad_shape", shape
    body = body_of(paper_transitions(rows=2))
    block = body["block"]
    assert block["shape"] == [2, 2 * OBS_DIM + ACT_DIM + 3]
    assert body["widths"] == [OBS_DIM, ACT_DIM, 1, OBS_DIM, 1, 1]
    flat = {**block, "shape": [block["shape"][0] * block["shape"][1]]}  # rank 1 for rank 2
    assert reason_of(pack({**body, "block": flat})) == "bad_shape"
    for widths in (
        [OBS_DIM, ACT_DIM, 1, OBS_DIM, 1],  # one short
        [OBS_DIM, ACT_DIM, 1, OBS_DIM, 1, 2],  # sums past the block
        [OBS_DIM, ACT_DIM + 1, 0, OBS_DIM, 1, 1],  # the sum fits, a row field is not 1 wide
        [OBS_DIM, ACT_DIM, 1, OBS_DIM, 1.0, 1],
        [OBS_DIM + 4, ACT_DIM, 1, OBS_DIM - 4, -1, 2],
        "widths", None, 5,
    ):  # fmt: skip
        assert reason_of(pack({**body, "widths": widths})) == "bad_shape", widths


def test_transitions_travel_as_one_block():
    """Six per-row fields, one array: decoded as views of it, with the values sent."""
    msg = paper_transitions(rows=3)
    body = body_of(msg)
    assert {"obs", "action", "reward", "next_obs", "done", "cost"}.isdisjoint(body)
    block = np.frombuffer(body["block"]["data"], np.float32).reshape(body["block"]["shape"])
    np.testing.assert_array_equal(block[:, :OBS_DIM], msg.obs)
    np.testing.assert_array_equal(block[:, -1], msg.cost)
    back = decode(encode(msg), Transitions)
    assert back.reward.shape == (3,) and back.next_obs.shape == (3, OBS_DIM)
    assert_messages_equal(back, msg)
    with pytest.raises(ValueError, match="rows"):  # the fields of one block share their rows
        encode(dataclasses.replace(msg, cost=np.ones(2, np.float32)))
    with pytest.raises(TypeError):
        encode(dataclasses.replace(msg, reward=msg.reward.astype(np.float64)))


def test_the_old_layout_is_refused_by_its_version():
    """Schema 1 sent each per-row field as its own array: a message of it (an outbox of an
    older srrl) is refused as such, not misread."""
    msg = paper_transitions(rows=1)
    body = {k: v for k, v in body_of(msg).items() if k not in ("block", "widths")}
    for name in Transitions.BLOCK:
        arr = getattr(msg, name)
        body[name] = {"dtype": "float32", "shape": list(arr.shape), "data": arr.tobytes()}
    assert reason_of(pack({**body, "v": 1})) == "schema_version"
    assert reason_of(pack(body)) == "bad_field"  # and never as the new one


def test_array_data_of_the_wrong_kind_is_refused():
    """BUG (see report): `len(data)` in the error message raises TypeError for a non-bytes data."""
    for data in (5, None, 1.5, [0.0] * 5):
        with pytest.raises(WireError):
            decode(tamper_obs(data=data), ActRequest)
    assert reason_of(tamper_obs(data="\0" * 20)) in ("bad_array", "bad_shape")  # a str


def test_bad_dtype():
    f64 = sample(ActRequest).obs.astype(np.float64)
    for dtype in ("float64", "int64", "bool", "complex64", "float16", "", None, 4, b"float32"):
        assert reason_of(tamper_obs(dtype=dtype)) == "bad_dtype", dtype
    assert reason_of(tamper_obs(dtype="float64", data=f64.tobytes())) == "bad_dtype"
    body = body_of(sample(Transitions))
    pv = body["policy_version"]
    body["policy_version"] = {**pv, "dtype": "float64"}  # an int64 field
    assert reason_of(pack(body)) == "bad_dtype"


def test_bad_array_container():
    good = body_of(sample(ActRequest))["obs"]
    for raw in (
        [1.0, 2.0],
        b"\0" * 20,
        "obs",
        {"dtype": "float32", "shape": [5]},
        {**good, "extra": 1},
        {"dtype": "float32", "shape": [5], "bytes": good["data"]},
    ):
        body = {**body_of(sample(ActRequest)), "obs": raw}
        assert reason_of(pack(body)) == "bad_array", raw


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_arrays(bad):
    msg = sample(ActRequest)
    obs = msg.obs.copy()
    obs[2] = bad
    assert reason_of(tamper_obs(data=obs.tobytes())) == "not_finite"
    t = paper_transitions(rows=2)
    for name, row, col in (("next_obs", 1, 300), ("reward", 0, None), ("cost", 1, None)):
        values = getattr(t, name).copy()
        values[(row, col) if col is not None else row] = bad
        body = body_of(dataclasses.replace(t, **{name: values}))
        assert reason_of(pack(body)) == "not_finite", name
    body = body_of(t)
    pv = body["policy_version"]  # int64: no NaN to send; the float fields' check passes it
    assert decode(pack({**body, "policy_version": pv}), Transitions).seq == t.seq
    w = body_of(sample(Weights))
    tensor = w["tensors"]["actor.trunk.0.bias"]
    arr = np.frombuffer(tensor["data"], np.float32).copy()
    arr[0] = bad
    tensor["data"] = arr.tobytes()
    assert reason_of(pack(w)) == "not_finite"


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


# --- fuzz ----------------------------------------------------------------------------------------
POOL: list[Any] = [None, True, False, 0, -1, 2**64 - 1, -(2**63), 1.5, math.nan, math.inf, "",
                   "x" * (MAX_TEXT + 1), b"", b"\0" * 8, [], [1], [[]], {}, {"a": 1},
                   {"dtype": "float32", "shape": [2], "data": b"\0" * 8}]  # fmt: skip


def check_one(raw: bytes, escaped: list, what: Any, *expected: type[Message]) -> None:
    try:
        msg = decode(raw, *expected)
    except WireError as err:
        assert isinstance(err.reason, str) and err.reason
    except Exception as err:  # collected, so one run reports every kind that escapes
        escaped.append((type(err).__name__, str(err)[:100], what))
    else:
        assert type(msg) in REGISTRY.values()


def paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path into a decoded body (maps only: arrays' dtype/shape/data included)."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*prefix, k))
            out.extend(paths(v, (*prefix, k)))
    return out


def test_fuzz_field_substitution():
    """Every key of every message (nested ones too) replaced by each awkward value."""
    escaped: list = []
    for cls in CLASSES:
        body = body_of(sample(cls))
        for path in paths(body):
            for value in POOL:
                tampered = copy.deepcopy(body)
                node = tampered
                for k in path[:-1]:
                    node = node[k]
                node[path[-1]] = value
                check_one(pack(tampered), escaped, (cls.TYPE, path, repr(value)[:30]))
                check_one(pack(tampered), escaped, (cls.TYPE, path, repr(value)[:30]), cls)
    assert not escaped, f"{len(escaped)} non-WireError exceptions, e.g. {escaped[:5]}"


def mutate(raw: bytes, rng: random.Random) -> bytes:
    buf = bytearray(raw)
    for _ in range(rng.choice((1, 1, 2, 3, 8))):
        op, i = rng.randrange(5), rng.randrange(len(buf)) if buf else 0
        if not buf:
            buf.append(rng.randrange(256))
        elif op == 0:  # flip bits
            buf[i] ^= 1 << rng.randrange(8)
        elif op == 1:  # a random byte
            buf[i] = rng.randrange(256)
        elif op == 2:  # a msgpack type marker (container, bin, str, nil, float...)
            buf[i] = rng.choice((0x80, 0x81, 0x90, 0x91, 0xA0, 0xC0, 0xC2, 0xC4, 0xCA, 0xCB,
                                 0xD9, 0xDC, 0xDE, 0xDF, 0xFF, 0x00, 0x7F))  # fmt: skip
        elif op == 3:  # insert
            buf.insert(i, rng.randrange(256))
        else:  # delete a short run
            del buf[i : i + rng.randrange(1, 4)]
    return bytes(buf)


def test_fuzz_byte_mutations():
    rng = random.Random(20240601)
    seeds = [encode(sample(cls, seed=i)) for i, cls in enumerate(CLASSES)]
    seeds += [encode(sample(cls, optional_none=True)) for cls in CLASSES]
    seeds.append(encode(paper_transitions(rows=1)))
    escaped: list = []
    for n in range(4000):
        raw = mutate(rng.choice(seeds), rng)
        check_one(raw, escaped, n)
        if n % 4 == 0:
            check_one(raw, escaped, n, rng.choice(CLASSES))
    assert not escaped, f"{len(escaped)} non-WireError exceptions, e.g. {escaped[:5]}"


def random_value(rng: random.Random, depth: int = 0) -> Any:
    """Any msgpack value: scalars at their edges, text, bytes, lists and maps (str/bytes keys)."""
    kind = rng.randrange(10 if depth < 3 else 7)
    if kind == 0:
        return rng.choice(POOL[:10])
    if kind == 1:
        return rng.choice((rng.randrange(-(2**63), 2**64), rng.randrange(-3, 70)))
    if kind == 2:
        return rng.choice((rng.uniform(-1e9, 1e9), math.nan, -math.inf, -0.0))
    if kind == 3:
        return rng.choice(("float32", "int64", "bool", "forward", "act_request", "x" * 300))
    if kind == 4:
        return bytes(rng.randrange(256) for _ in range(rng.choice((0, 1, 4, 8, 20, 2424))))
    if kind in (5, 6):
        return [rng.randrange(-2, 2**31) for _ in range(rng.randrange(4))]
    if kind in (7, 8):
        return [random_value(rng, depth + 1) for _ in range(rng.randrange(4))]
    keys = ["dtype", "shape", "data", "x", b"data", "v", "type"]
    return {rng.choice(keys): random_value(rng, depth + 1) for _ in range(rng.randrange(5))}


def test_fuzz_structured_mutations():
    """Random values at random places of valid bodies (framing intact, so decoding goes deep)."""
    rng = random.Random(7)
    bodies = [(cls, body_of(sample(cls, seed=i))) for i, cls in enumerate(CLASSES)]
    escaped: list = []
    for n in range(3000):
        cls, body = rng.choice(bodies)
        tampered = copy.deepcopy(body)
        for _ in range(rng.choice((1, 1, 2, 3))):
            path = rng.choice(paths(tampered) or [("x",)])
            node = tampered
            for k in path[:-1]:
                node = node[k] if isinstance(node, dict) and k in node else tampered
            if rng.random() < 0.15 and isinstance(node, dict):
                node[rng.choice(("extra", b"extra", path[-1]))] = random_value(rng)
            elif isinstance(node, dict):
                node[path[-1]] = random_value(rng)
        check_one(pack(tampered), escaped, (n, cls.TYPE), *([cls] if n % 2 else []))
    assert not escaped, f"{len(escaped)} non-WireError exceptions, e.g. {escaped[:5]}"


# --- Decoder -------------------------------------------------------------------------------------
def test_decoder_counts_drops_by_reason(caplog):
    dec = Decoder()
    good = encode(sample(ActRequest))
    assert isinstance(dec(good, ActRequest, source="k"), ActRequest)
    assert dec.total == 0 and not dec.dropped
    with caplog.at_level(logging.WARNING, logger="shared.transport.messages"):
        assert dec(good[:-3], ActRequest, source="srrl/r0/actor/forward/act") is None
        assert dec(good, Weights) is None
        assert dec(good, Weights) is None
        assert dec(pack({**body_of(sample(ActRequest)), "v": 9})) is None
        assert dec(b"\xc1") is None
    assert dec.dropped == {"undecodable": 2, "unexpected_type": 2, "schema_version": 1}
    assert dec.total == 5
    assert "srrl/r0/actor/forward/act" in caplog.text and "dropped" in caplog.text
    assert isinstance(dec(good), ActRequest) and dec.total == 5


def test_decoder_logging_is_bounded(caplog):
    dec = Decoder()
    with caplog.at_level(logging.WARNING, logger="shared.transport.messages"):
        for _ in range(3000):
            assert dec(b"\xc1") is None
    assert dec.dropped["undecodable"] == 3000
    assert 20 <= len(caplog.records) <= 30  # the first 20, then one per thousand


def test_wire_error_is_a_value_error_with_a_reason():
    err = WireError("bad_shape", "obs: rank 2")
    assert isinstance(err, ValueError) and err.reason == "bad_shape" and "obs: rank 2" in str(err)
