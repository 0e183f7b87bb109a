"""Unit tests of the replay and success-example buffers (shared/rl/replay.py)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import torch

from shared.rl.replay import ExampleBuffer, ReplayBuffer

FIELDS = ("obs", "action", "reward", "next_obs", "done", "cost")
OBS, ACT = 3, 2


def row(i: int) -> dict:
    """Transition i, every field a distinct function of i so rows can be told apart."""
    o, a = np.full(OBS, i, np.float32), np.full(ACT, -i, np.float32)
    return dict(obs=o, action=a, reward=float(i), next_obs=o + 0.5, done=float(i % 2), cost=i / 4)


def rows(ids) -> dict:
    """Transitions `ids` stacked along a leading batch dim, the layout add_batch takes."""
    ids, shape = list(ids), {"obs": (OBS,), "action": (ACT,), "next_obs": (OBS,)}
    return {
        f: np.array([row(i)[f] for i in ids], np.float32).reshape(len(ids), *shape.get(f, ()))
        for f in FIELDS
    }


def filled(n: int, capacity: int = 8, seed: int | None = 0) -> ReplayBuffer:
    buf = ReplayBuffer(capacity, OBS, ACT, seed=seed)
    for i in range(n):
        buf.add(**row(i))
    return buf


def assert_stored(buf: ReplayBuffer, ids: list[int]) -> None:
    """Slot k of `buf` holds transition ids[k]."""
    sd = buf.state_dict()
    for f, want in rows(ids).items():
        np.testing.assert_array_equal(sd[f], want, err_msg=f)


def test_exact_contents_after_adds():
    buf = filled(5)
    assert len(buf) == 5 and buf.capacity == 8
    sd = buf.state_dict()
    assert_stored(buf, [0, 1, 2, 3, 4])
    buf.add(**row(9))
    assert sd["ptr"] == sd["size"] == len(sd["obs"]) == 5  # a snapshot: later adds leave it be


def test_ring_overwrites_oldest_first():
    buf = filled(6, capacity=4)
    assert len(buf) == 4
    assert_stored(buf, [4, 5, 2, 3])  # 0 went first, then 1
    buf.add(**row(6))
    assert_stored(buf, [4, 5, 6, 3])


def test_add_batch_across_the_ring_end():
    buf = filled(3, capacity=5)
    buf.add_batch(**rows([3, 4, 5, 6]))  # slots 3, 4, then wraps to 0, 1
    assert len(buf) == 5
    assert_stored(buf, [5, 6, 2, 3, 4])
    assert buf.state_dict()["ptr"] == 2


@pytest.mark.parametrize("chunks", [[3, 4], [5, 5, 1], [12], [2, 9, 0, 3], [1] * 7])
def test_add_batch_equals_sequential_adds(chunks):
    seq, bat = filled(sum(chunks), capacity=5), ReplayBuffer(5, OBS, ACT, seed=0)
    start = 0
    for n in chunks:
        bat.add_batch(**rows(range(start, start + n)))
        start += n
    a, b = seq.state_dict(), bat.state_dict()
    assert (a["ptr"], a["size"]) == (b["ptr"], b["size"])
    for f in FIELDS:
        np.testing.assert_array_equal(a[f], b[f])


def test_add_batch_cost_defaults_to_zero():
    buf = ReplayBuffer(4, OBS, ACT)
    buf.add_batch(**{f: v for f, v in rows([1, 2]).items() if f != "cost"})
    np.testing.assert_array_equal(buf.state_dict()["cost"], [0.0, 0.0])


def test_sample_rows_are_whole_transitions_drawn_with_replacement():
    b = filled(6).sample(64)
    i = b.reward.astype(int)
    assert set(i) <= set(range(6)) and len(set(i)) < 64  # 64 draws of 6 rows: duplicates
    np.testing.assert_array_equal(b.obs, np.repeat(i[:, None], OBS, 1))
    np.testing.assert_array_equal(b.action, -np.repeat(i[:, None], ACT, 1))
    np.testing.assert_array_equal(b.next_obs[:, 0], i + 0.5)
    np.testing.assert_array_equal(b.done, i % 2)
    np.testing.assert_array_equal(b.cost, 0.25 * i)


def test_sampling_is_uniform_over_stored_only():
    buf = filled(10, capacity=16)  # 6 empty slots that must never be drawn
    counts = np.bincount(
        np.concatenate([buf.sample(1000).reward for _ in range(100)]).astype(int), minlength=16
    )
    assert counts[10:].sum() == 0
    expected = counts.sum() / 10
    chi2 = ((counts[:10] - expected) ** 2 / expected).sum()
    assert chi2 < 27.88  # the 99.9 % quantile of χ² with 9 degrees of freedom


def test_seeded_determinism():
    a, b, c = filled(8, seed=7), filled(8, seed=7), filled(8, seed=8)
    ra, rb, rc = (np.concatenate([x.sample(32).reward for _ in range(4)]) for x in (a, b, c))
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(ra, rc)


def roundtrip_torch(sd: dict) -> dict:
    f = io.BytesIO()
    torch.save(sd, f)
    f.seek(0)
    return torch.load(f, weights_only=False)


def roundtrip_savez(sd: dict) -> dict:
    """Pickle-free: arrays through np.savez, the scalars and the RNG state through JSON."""
    f = io.BytesIO()
    np.savez(f, **{k: sd[k] for k in FIELDS})
    meta = json.dumps({k: v for k, v in sd.items() if k not in FIELDS})
    f.seek(0)
    with np.load(f, allow_pickle=False) as z:
        return {**{k: z[k] for k in FIELDS}, **json.loads(meta)}


@pytest.mark.parametrize("through", [lambda sd: sd, roundtrip_torch, roundtrip_savez])
@pytest.mark.parametrize("n", [0, 5, 11])  # empty, partly filled, wrapped
def test_state_dict_roundtrip_gives_identical_next_samples(through, n):
    src = filled(n, capacity=8, seed=3)
    if n:
        src.sample(16)  # advance the generator off its seeded state
    sd = through(src.state_dict())
    dst = ReplayBuffer(8, OBS, ACT, seed=99)
    dst.add_batch(**rows(range(100, 108)))  # stale rows that must not survive the load
    dst.load_state_dict(sd)
    assert len(dst) == len(src)
    for b in (src, dst):  # both buffers get the same later add
        b.add(**row(50))
    for _ in range(5):
        x, y = src.sample(16), dst.sample(16)
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f))
    a, b = src.state_dict(), dst.state_dict()
    assert a["ptr"] == b["ptr"] and a["rng_state"] == b["rng_state"]


@pytest.mark.parametrize(
    "change",
    [{"capacity": 9}, {"obs_dim": 4}, {"size": 9}, {"ptr": 2}, {"obs": np.zeros((5, 4))}],
)
def test_load_state_dict_rejects_mismatches(change):
    buf = filled(5)
    with pytest.raises(ValueError):
        buf.load_state_dict({**filled(5).state_dict(), **change})
    assert_stored(buf, [0, 1, 2, 3, 4])  # a rejected load changes nothing


BAD_ADD = [("obs", np.zeros(OBS + 1)), ("action", np.zeros((1, ACT))), ("next_obs", np.zeros(1))]
BAD_ADD += [("reward", np.zeros(2)), ("obs", [0, np.nan, 0]), ("next_obs", np.full(OBS, np.inf))]
BAD_ADD += [("reward", np.nan), ("reward", 1e39), ("cost", np.nan), ("done", 0.5)]  # 1e39: f32 inf


@pytest.mark.parametrize(("field", "value"), BAD_ADD)
def test_add_rejects_bad_inputs(field, value):
    buf = ReplayBuffer(4, OBS, ACT)
    with pytest.raises(ValueError, match=field):  # the message names the field
        buf.add(**{**row(1), field: value})
    assert len(buf) == 0


@pytest.mark.parametrize("field", ["obs", "reward", "done"])
def test_add_batch_rejects_bad_inputs(field):
    buf = filled(2)
    bad = rows([3, 4, 5])
    bad[field] = bad[field].copy()
    bad[field][1] = np.nan
    with pytest.raises(ValueError, match=field):
        buf.add_batch(**bad)
    with pytest.raises(ValueError):
        buf.add_batch(**{**rows([3, 4, 5]), field: bad[field][:2]})  # n mismatch
    assert_stored(buf, [0, 1])


@pytest.mark.parametrize(
    "bad", [{"capacity": 0}, {"obs_dim": 0}, {"act_dim": -1}, {"capacity": 2.5}]
)
def test_constructor_rejects_bad_sizes(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):  # the message names the argument
        ReplayBuffer(**{"capacity": 4, "obs_dim": OBS, "act_dim": ACT, **bad})


def test_sample_errors():
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(4, OBS, ACT).sample(1)
    for buf in (filled(2), ExampleBuffer(np.zeros((2, 3)))):
        with pytest.raises(ValueError, match="batch_size"):
            buf.sample(0)


def test_to_torch_cpu():
    b = filled(6).sample(10)
    t = b.to_torch("cpu")
    shapes = {"obs": (10, OBS), "action": (10, ACT), "next_obs": (10, OBS)}
    for f in FIELDS:
        x = getattr(t, f)
        assert x.dtype == torch.float32 and x.device.type == "cpu"
        assert tuple(x.shape) == shapes.get(f, (10,))
        np.testing.assert_array_equal(x.numpy(), getattr(b, f))


def test_example_buffer_samples_from_its_set():
    s_star = np.arange(12, dtype=np.float64).reshape(4, 3)
    ex = ExampleBuffer(s_star, seed=0)
    s_star[0] = -1.0  # the buffer holds its own copy
    x = ex.sample(400)
    assert len(ex) == 4 and ex.obs_dim == 3 and x.shape == (400, 3) and x.dtype == np.float32
    counts = np.bincount((x[:, 0] / 3).astype(int), minlength=4)
    assert counts.sum() == 400 and (counts > 60).all()  # all 4 drawn, about equally
    np.testing.assert_array_equal(x[:, 1:] - x[:, :1], np.tile([1.0, 2.0], (400, 1)))


def test_example_buffer_determinism_and_roundtrip():
    s_star = np.random.default_rng(0).normal(size=(20, 5))
    a, b = ExampleBuffer(s_star, seed=1), ExampleBuffer(s_star, seed=1)
    np.testing.assert_array_equal(a.sample(64), b.sample(64))
    c = ExampleBuffer(np.zeros((3, 5)), seed=2)
    c.load_state_dict(roundtrip_torch(a.state_dict()))
    assert len(c) == 20
    np.testing.assert_array_equal(a.sample(64), c.sample(64))
    with pytest.raises(ValueError, match="obs_dim"):
        ExampleBuffer(np.zeros((3, 4))).load_state_dict(a.state_dict())


@pytest.mark.parametrize(
    "obs", [np.zeros((0, 3)), np.zeros(3), np.zeros((2, 0)), np.array([[0.0, np.nan]])]
)
def test_example_buffer_rejects_bad_observations(obs):
    with pytest.raises(ValueError):
        ExampleBuffer(obs)


def test_both_buffers_say_the_same_of_a_non_finite_value():
    with pytest.raises(ValueError, match=r"obs must be finite, got nan at index \(1,\)"):
        ReplayBuffer(4, OBS, ACT).add(**{**row(1), "obs": [0.0, np.nan, 0.0]})
    with pytest.raises(ValueError, match=r"observations must be finite, got inf at index \(1, 0\)"):
        ExampleBuffer(np.array([[0.0, 0.0], [np.inf, 0.0]]))
