"""Fuzzing the wire codec (shared/transport/messages.py): substituted fields, mutated bytes,
mutated structures; every outcome a message or a WireError.
"""

from __future__ import annotations

import copy
import math
import random
from typing import Any

from wire_helpers import (
    CLASSES,
    body_of,
    pack,
    paper_transitions,
    sample,
)

from shared.transport.messages import (
    MAX_TEXT,
    REGISTRY,
    Message,
    WireError,
    decode,
    encode,
)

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
