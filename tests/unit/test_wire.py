"""Unit tests of the wire codec (shared/transport/messages.py): round trips and the Decoder.
Every refusal and its reason: test_wire_refusals.py, test_wire_arrays.py; fuzz: test_wire_fuzz.py.
The decoder's contract they all check: wire_helpers.py.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from wire_helpers import (
    CLASSES,
    OBS_DIM,
    assert_messages_equal,
    body_of,
    pack,
    paper_transitions,
    sample,
)

from shared.transport.messages import (
    REGISTRY,
    ActRequest,
    Decoder,
    Transitions,
    Weights,
    WireError,
    decode,
    encode,
)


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
