"""The wire codec's refusals of bad arrays (shared/transport/messages.py): shapes, the block of
rows, dtypes, containers, non-finite values.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from wire_helpers import (
    ACT_DIM,
    OBS_DIM,
    assert_messages_equal,
    body_of,
    pack,
    paper_transitions,
    reason_of,
    sample,
    tamper_obs,
)

from shared.transport.messages import (
    ActRequest,
    Transitions,
    Weights,
    WireError,
    decode,
    encode,
)


# --- refusals: arrays ---------------------------------------------------------------------------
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
