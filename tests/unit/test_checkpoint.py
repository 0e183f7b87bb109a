"""Checkpoints (shared/storage/checkpoint.py) and the learner's state in them
(services/learner/learner.py): atomic, versioned, loaded without unpickling code; a learner
restored from one goes on exactly; the trainers' step files and their fallback."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import torch

from services.learner.learner import Gap, Learner
from services.learner.service import main as learner_main
from shared.runtime.flags import service_parser, spec_of
from shared.runtime.service import env_dims
from shared.srrl.digest import replay_digest, weights_digest
from shared.storage import checkpoint
from shared.storage.checkpoint import CheckpointError
from shared.transport.messages import Examples, Transitions


def test_round_trip_keeps_arrays_tensors_and_numbers(tmp_path):
    state = {
        "a": np.arange(6, dtype=np.float32).reshape(2, 3),
        "b": torch.ones(3),
        "rng": np.random.default_rng(3).bit_generator.state,
        "nested": {"t": (1, 2.5, "x"), "flags": np.array([True, False]), "n": np.int64(7)},
    }
    checkpoint.save(tmp_path / "x.ckpt", "learner", state)
    back = checkpoint.load(tmp_path / "x.ckpt", "learner")
    np.testing.assert_array_equal(back["a"], state["a"])
    assert isinstance(back["a"], np.ndarray) and back["a"].dtype == np.float32
    assert torch.equal(back["b"], state["b"])
    assert back["rng"] == state["rng"]
    assert back["nested"]["t"] == (1, 2.5, "x") and back["nested"]["n"] == 7
    assert back["nested"]["flags"].dtype == bool
    assert not (tmp_path / "x.ckpt.tmp").exists()


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda p: p.write_bytes(b""), "not a readable checkpoint"),
        (lambda p: p.write_bytes(b"garbage" * 100), "not a readable checkpoint"),
        (lambda p: p.write_bytes(pickle.dumps({"format": "srrl-checkpoint"})), "not a readable"),
        (lambda p: torch.save({"x": 1}, p), "not an srrl checkpoint"),
        (lambda p: torch.save({"format": "srrl-checkpoint", "version": 99}, p), "version 99"),
        (
            lambda p: torch.save({"format": "srrl-checkpoint", "version": 1, "kind": "actor"}, p),
            "not a 'learner' one",
        ),
    ],
)
def test_foreign_or_broken_files_are_refused_clearly(tmp_path, make, words):
    path = tmp_path / "learner-forward.ckpt"
    make(path)
    with pytest.raises(CheckpointError, match=words):
        checkpoint.load(path, "learner")


def test_truncated_checkpoint_is_refused(tmp_path):
    path = checkpoint.save(tmp_path / "c.ckpt", "learner", {"w": torch.randn(1000)})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        checkpoint.load(path, "learner")


def test_a_class_inside_is_never_constructed(tmp_path):
    class Boom:
        def __reduce__(self):
            return (print, ("code ran",))

    path = tmp_path / "evil.ckpt"
    torch.save({"format": "srrl-checkpoint", "version": 1, "kind": "learner", "s": Boom()}, path)
    with pytest.raises(CheckpointError, match="not a readable"):
        checkpoint.load(path, "learner")


def test_a_crash_mid_write_or_a_full_disk_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    path = checkpoint.save(tmp_path / "c.ckpt", "learner", {"v": torch.ones(1)})  # torch's zip
    (tmp_path / "c.ckpt.tmp").write_bytes(b"half a file")  # kill -9 during the next write
    assert checkpoint.load(path, "learner")["v"].item() == 1

    def full_disk(*_a, **_k):  # what torch.save raises when a write fails with ENOSPC
        raise RuntimeError("[enforce fail at inline_container.cc:783] . PytorchStreamWriter failed")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(OSError, match="PytorchStreamWriter failed"):
        checkpoint.save(path, "learner", {"v": torch.full((1,), 2.0)})
    assert checkpoint.load(path, "learner")["v"].item() == 1
    assert not (tmp_path / "c.ckpt.tmp").exists()


# --- the learner's state -------------------------------------------------------------------------
def make_learner(role: str = "reset", extra: list[str] = ()) -> Learner:
    flags = ["--role", role, "--profile", "small", "--seed", "4", "--pacing", "lockstep"]
    flags += ["--set", "reset.warmup_steps=4", "--set", "reset.batch_size=8", *extra]
    args = service_parser("t", "t", role=True).parse_args(flags)
    spec = spec_of(args, "learner")
    dims = env_dims(spec.run)
    obs_dim, act_dim = dims.obs_dim, dims.act_dim
    return Learner(spec, role, obs_dim, act_dim, "cpu")


def rows(learner: Learner, seq: int, n: int = 1) -> Transitions:
    rng = np.random.default_rng(seq)
    d, a = learner.agent.obs_dim, learner.agent.act_dim
    return Transitions(
        "r0", seq, rng.uniform(-1, 1, (n, d)).astype(np.float32),
        rng.uniform(-1, 1, (n, a)).astype(np.float32), np.full(n, 0.1, np.float32),
        rng.uniform(-1, 1, (n, d)).astype(np.float32), np.zeros(n, np.float32),
        np.zeros(n, np.float32), np.full(n, -1, np.int64), learner.role, True, seq,
    )  # fmt: skip


def feed(learner: Learner, seqs) -> None:
    for seq in seqs:
        learner.receive(rows(learner, seq), lockstep=True)


def test_a_restored_learner_goes_on_exactly(tmp_path):
    a = make_learner()
    a.set_examples(Examples("r0", 1, np.random.default_rng(0).uniform(-1, 1, (5, a.agent.obs_dim))))
    feed(a, range(1, 9))
    checkpoint.save(tmp_path / "l.ckpt", "learner", a.state_dict())
    b = make_learner()
    b.load_state_dict(checkpoint.load(tmp_path / "l.ckpt", "learner"))
    assert b.version == a.version > 0 and b.last_seq == {"r0": 8}
    feed(a, range(9, 13))
    feed(b, range(9, 13))
    assert replay_digest(a.buffer.state_dict()) == replay_digest(b.buffer.state_dict())
    assert weights_digest(a.agent.state_dict()["nets"]) == weights_digest(
        b.agent.state_dict()["nets"]
    )


def test_lockstep_refuses_a_gap_and_ignores_a_resend():
    learner = make_learner()
    learner.set_examples(Examples("r0", 1, np.zeros((3, learner.agent.obs_dim), np.float32)))
    feed(learner, [1, 2])
    with pytest.raises(Gap) as err:
        feed(learner, [4])
    assert err.value.last == 2 and learner.gaps == 1 and len(learner.buffer) == 2
    feed(learner, [2])  # a resend: answered, not stored again
    assert learner.duplicates == 1 and len(learner.buffer) == 2


def test_a_checkpoint_of_another_configuration_or_role_is_refused(tmp_path):
    a = make_learner()
    other = make_learner(extra=["--set", "reset.batch_size=16"])
    with pytest.raises(ValueError, match="another run configuration"):
        other.load_state_dict(a.state_dict())
    with pytest.raises(ValueError, match="not a forward one"):
        make_learner("forward").load_state_dict(a.state_dict())


def test_the_learner_does_not_start_on_a_corrupt_checkpoint(tmp_path, caplog):
    (tmp_path / "learner-forward.ckpt").write_bytes(b"\0" * 64)
    flags = ["--role", "forward", "--profile", "small", "--checkpoint-dir", str(tmp_path)]
    assert learner_main([*flags, "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "cannot resume" in caplog.text and "truncated or corrupt" in caplog.text


def test_a_state_that_could_not_be_read_back_is_refused_when_written(tmp_path):
    class Thing:
        pass

    with pytest.raises(TypeError, match="Thing"):
        checkpoint.save(tmp_path / "x.ckpt", "learner", {"ok": 1, "bad": [1, Thing()]})
    assert not (tmp_path / "x.ckpt").exists()


def trainer_state(step: int) -> dict:
    replay = np.full((2000, 8), step, np.float32)  # what makes a whole state big
    return {"agent": {"w": torch.full((3,), float(step))}, "config": {"s": step}, "buffer": replay}


def test_trainer_step_files_the_newest_whole_older_ones_the_agent_alone(tmp_path):
    for step in (100, 200, 300):
        checkpoint.save_trainer(tmp_path, step, trainer_state(step))
    ckpts = tmp_path / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir()) == [
        "latest.pt", "step_100.pt", "step_200.pt", "step_300.pt"
    ]  # fmt: skip
    for step in (100, 200):
        older = checkpoint.load(ckpts / f"step_{step}.pt", checkpoint.AGENT_ONLY)
        assert set(older) == {"step", "agent", "config"} and older["step"] == step
    state, path = checkpoint.load_trainer(tmp_path)
    assert path.name == "latest.pt" and state["step"] == 300 and state["buffer"][0, 0] == 300
    assert checkpoint.load(ckpts / "step_300.pt", checkpoint.TRAINER)["step"] == 300


def test_trainer_resume_takes_the_newest_written_whole_file(tmp_path):
    checkpoint.save_trainer(tmp_path, 100, trainer_state(100))
    ckpts = tmp_path / "checkpoints"
    stale = (ckpts / "latest.pt").read_bytes()
    checkpoint.save_trainer(tmp_path, 200, trainer_state(200))
    (ckpts / "latest.pt").write_bytes(stale)  # as if the copy of step 200 never happened
    past = (ckpts / "step_200.pt").stat().st_mtime_ns - 10**9
    os.utime(ckpts / "latest.pt", ns=(past, past))
    state, path = checkpoint.load_trainer(tmp_path)
    assert (path.name, state["step"]) == ("step_200.pt", 200)
    for p in ckpts.iterdir():
        p.write_bytes(p.read_bytes()[:50])
    with pytest.raises(CheckpointError, match="no intact checkpoint") as err:
        checkpoint.load_trainer(tmp_path)
    assert "latest.pt" in str(err.value) and "step_200.pt" in str(err.value)
    for p in ckpts.iterdir():
        p.unlink()
    with pytest.raises(CheckpointError, match="nothing to resume"):
        checkpoint.load_trainer(tmp_path)
