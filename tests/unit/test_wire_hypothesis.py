"""The wire decoder under Hypothesis (issue 9): ≥ 10 000 generated inputs through `Decoder`, the
way every service receives bytes. Each input is either accepted as a valid message of an expected
type or rejected and counted (one more in `Decoder.total`, under a non-empty reason); no exception
escapes. Three generators: any bytes; any msgpack value (so framing is intact and decoding goes
deep); valid message bodies with one to three fields replaced by any msgpack value.
"""

from __future__ import annotations

from typing import Any

import msgpack
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wire_helpers import CLASSES, body_of, sample

from shared.transport.messages import REGISTRY, Decoder, encode

SETTINGS = settings(
    max_examples=3500,  # × 3 tests: ≥ 10 000 inputs
    deadline=None,
    derandomize=True,  # the same inputs on every run (CI is reproducible)
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)

# Any msgpack value, with the wire's own words and the edges of every kind among the leaves.
LEAVES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(["float32", "float64", "int64", "bool", "forward", "reset", "x" * 5000]),
    st.binary(max_size=64),
    st.sampled_from([*REGISTRY]),
)
KEYS = st.one_of(st.sampled_from(["dtype", "shape", "data", "v", "type"]), st.text(max_size=8))
VALUES = st.recursive(
    LEAVES,
    lambda children: st.one_of(
        st.lists(children, max_size=4),
        st.dictionaries(KEYS, children, max_size=4),
    ),
    max_leaves=12,
)
BODIES = [(cls, body_of(sample(cls, seed=i))) for i, cls in enumerate(CLASSES)]


def check(raw: bytes, *expected: type) -> None:
    """Accepted as one of `expected` (any registered type if none), or counted as dropped."""
    decoder = Decoder()
    msg = decoder(raw, *expected, source="fuzz")  # an escaping exception fails the test
    if msg is None:
        assert decoder.total == 1 and all(reason for reason in decoder.dropped)
    else:
        assert decoder.total == 0
        assert type(msg) in (expected or tuple(REGISTRY.values()))
        assert isinstance(encode(msg), bytes)  # what was accepted is a whole message


@SETTINGS
@given(raw=st.binary(max_size=4096), which=st.integers(0, len(CLASSES)))
def test_any_bytes(raw: bytes, which: int) -> None:
    check(raw, *CLASSES[which : which + 1])


@SETTINGS
@given(value=VALUES, which=st.integers(0, len(CLASSES)))
def test_any_msgpack_value(value: Any, which: int) -> None:
    check(msgpack.packb(value, use_bin_type=True), *CLASSES[which : which + 1])


@SETTINGS
@given(
    which=st.integers(0, len(BODIES) - 1),
    changes=st.lists(st.tuples(st.integers(0, 63), VALUES), min_size=1, max_size=3),
    as_expected=st.booleans(),
)
def test_valid_bodies_with_fields_replaced(which: int, changes: list, as_expected: bool) -> None:
    cls, body = BODIES[which]
    tampered = dict(body)
    names = sorted(tampered)
    for index, value in changes:
        tampered[names[index % len(names)]] = value
    check(msgpack.packb(tampered, use_bin_type=True), *([cls] if as_expected else []))
