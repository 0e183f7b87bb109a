"""The checkpoint container for states without tensors (shared/storage/packed.py: msgpack): what
goes in comes back equal, type for type; a damaged or truncated file is refused; a state with a
tensor still goes to torch's container. (That the supervisor then never imports torch:
tests/unit/test_startup.py.)"""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest
import torch

from shared.storage import checkpoint, packed
from shared.storage.checkpoint import CheckpointError


def supervisor_like() -> dict:
    return {
        "steps": 1200,
        "rng": np.random.default_rng(7).bit_generator.state,  # 128-bit integers in it
        "counters": {"hard_resets": [(3, "collision"), (9, "timeout")], "by_step": {12: 1.5}},
        "obs": np.linspace(-1, 1, 40, dtype=np.float32).reshape(2, 20),
        "flags": np.array([True, False]),
        "ids": np.arange(3, dtype=np.int64),
        "scalar": np.float64(2.5),
        "empty": np.zeros((0, 4), np.float32),
        "none": None,
        "raw": b"\x00\xff",
        "nan": float("nan"),
        "nested": [[1, (2, "x")], {"k": ()}],
    }


def test_a_state_without_tensors_is_msgpack_and_comes_back_equal(tmp_path):
    state = supervisor_like()
    path = checkpoint.save(tmp_path / "supervisor-r0.ckpt", "supervisor", state)
    assert path.read_bytes().startswith(packed.MAGIC)
    back = checkpoint.load(path, "supervisor")
    assert back["rng"] == state["rng"] and back["counters"] == state["counters"]
    assert isinstance(back["counters"]["hard_resets"][0], tuple)
    assert back["nested"] == [[1, (2, "x")], {"k": ()}] and back["raw"] == b"\x00\xff"
    for key in ("obs", "flags", "ids", "empty"):
        assert back[key].dtype == state[key].dtype and back[key].shape == state[key].shape
        np.testing.assert_array_equal(back[key], state[key])
        assert back[key].flags.writeable  # a restored loop may write into its arrays
    assert back["scalar"] == 2.5 and back["none"] is None and np.isnan(back["nan"])
    generator = np.random.default_rng()
    generator.bit_generator.state = back["rng"]  # the restored generator draws as the saved one
    assert generator.random() == np.random.default_rng(7).random()


def test_a_state_with_a_tensor_goes_to_torch_s_container(tmp_path):
    path = checkpoint.save(tmp_path / "x.ckpt", "learner", {"w": torch.ones(2), "n": [1, 2]})
    assert path.read_bytes()[:2] == b"PK"  # torch's zip
    assert torch.equal(checkpoint.load(path, "learner")["w"], torch.ones(2))


def test_a_supervisor_checkpoint_of_an_older_srrl_torch_s_zip_still_loads(tmp_path):
    path = tmp_path / "supervisor-r0.ckpt"
    state = {"steps": 5, "t": (1, 2), "obs": {"__ndarray__": torch.arange(3.0)}}
    torch.save(
        {"format": "srrl-checkpoint", "version": 1, "kind": "supervisor", "state": state}, path
    )
    back = checkpoint.load(path, "supervisor")
    assert back["steps"] == 5 and back["t"] == (1, 2)
    np.testing.assert_array_equal(back["obs"], np.arange(3.0, dtype=np.float32))


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda b: b[: len(b) // 2], "checksum"),
        (lambda b: b[:-1] + bytes([b[-1] ^ 1]), "checksum"),
        (lambda b: b[: len(packed.MAGIC) + 2], "not a msgpack checkpoint"),
    ],
)
def test_a_damaged_msgpack_checkpoint_is_refused(tmp_path, damage, words):
    path = checkpoint.save(tmp_path / "s.ckpt", "supervisor", supervisor_like())
    path.write_bytes(damage(path.read_bytes()))
    with pytest.raises(CheckpointError, match=f"truncated or corrupt.*{words}"):
        checkpoint.load(path, "supervisor")


def test_what_msgpack_could_not_give_back_is_refused_when_written(tmp_path):
    for bad, words in [
        ({(1, 2): 3}, "string or integer keys"),
        (np.array([object()]), "not of object"),
        (np.zeros(2, dtype=[("a", "f4")]), "not of"),
        ({1: {2**70: 1}}, "string or integer keys"),
        ("\udc80", "UnicodeEncodeError"),  # a lone surrogate: no UTF-8 for it
        (_nested(2000), "RecursionError"),
        *[(np.longdouble(1.5), "numbers Python has")] * _LONG,  # its .item() is itself
    ]:
        with pytest.raises(TypeError, match=words):
            checkpoint.save(tmp_path / "s.ckpt", "supervisor", {"x": bad})
    assert not list(tmp_path.iterdir())
    ints = {"big": -(2**90), "small": 2**64 - 1, "edge": -(2**63) - 1, "huge": 7**9000}
    back = checkpoint.load(checkpoint.save(tmp_path / "s.ckpt", "supervisor", ints), "supervisor")
    assert back == ints  # 7**9000: 7 600 digits, beyond int()'s 4 300 from a string


_LONG = np.finfo(np.longdouble).bits > 64  # x86's 80-bit long double (elsewhere a float64)


def _nested(depth: int) -> list:
    out: list = []
    for _ in range(depth):
        out = [out]
    return out


def test_a_full_disk_keeps_the_previous_msgpack_checkpoint(tmp_path, monkeypatch):
    path = checkpoint.save(tmp_path / "s.ckpt", "supervisor", {"v": 1})

    def full_disk(_fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError, match="No space"):
        checkpoint.save(path, "supervisor", {"v": 2})
    monkeypatch.undo()
    assert checkpoint.load(path, "supervisor") == {"v": 1}
    assert not (tmp_path / "s.ckpt.tmp").exists()
