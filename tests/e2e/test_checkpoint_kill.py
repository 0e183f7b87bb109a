"""A learner process SIGKILLed while it writes a checkpoint (issue 9): the previous checkpoint
still loads, and the learner service started on that folder resumes from it by itself.

The writer is a real process using the learner's own classes (`Learner`, `Checkpoints`, built
from the same flags as the service): it writes checkpoint 1 (7 rows), stores 120 000 rows
more, and is killed as soon as the second write's temporary file holds data, while the process
is still writing it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.storage import checkpoint

from .helpers import kill_group, start, wait_for

FLAGS = ["--role", "forward", "--profile", "small", "--seed", "3", "--pacing", "realtime"]
WRITER = r"""
import sys
from pathlib import Path

import numpy as np

from services.learner.learner import Learner
from services.learner.checkpoints import Checkpoints
from shared.runtime.flags import service_parser, spec_of
from shared.runtime.service import env_dims
from shared.transport.messages import Transitions

folder, flags = Path(sys.argv[1]), sys.argv[2:]
spec = spec_of(service_parser("t", "t", role=True).parse_args(flags), "learner")
dims = env_dims(spec.run)
obs_dim, act_dim = dims.obs_dim, dims.act_dim
learner = Learner(spec, "forward", obs_dim, act_dim, "cpu", 1)
learner.durable = True
ckpt = Checkpoints(learner, folder, 1e9)
rng = np.random.default_rng(0)


def rows(seq, n):
    f = lambda *shape: rng.uniform(-1, 1, shape).astype(np.float32)  # noqa: E731
    z = np.zeros(n, np.float32)
    return Transitions(
        "r0", seq, f(n, obs_dim), f(n, act_dim), z, f(n, obs_dim), z, z,
        np.full(n, -1, np.int64), "forward", False, 0,
    )


learner.receive(rows(1, 7), lockstep=False)
ckpt.write()
print("first written", flush=True)
for seq in range(2, 60_002):  # 2 rows a message at most (an executed step and its bridge)
    learner.receive(rows(seq, 2), lockstep=False)
print("second being written", flush=True)
ckpt.write()
print("second written", flush=True)
"""


def writing(writer: subprocess.Popen, log: Path) -> bool:
    if writer.poll() is not None:
        raise AssertionError(f"the writer ended early:\n{log.read_text()[-3000:]}")
    return "second being written" in log.read_text()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_sigkill_mid_checkpoint_write_keeps_the_previous_one_and_the_learner_resumes(tmp_path):
    folder = tmp_path / "checkpoints"
    path, tmp = folder / "learner-forward.ckpt", folder / "learner-forward.ckpt.tmp"
    log = tmp_path / "writer.log"
    with open(log, "w") as f:
        writer = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(folder), *FLAGS], stdout=f, stderr=subprocess.STDOUT
        )
    try:
        wait_for(lambda: writing(writer, log), 240, "the second write")
        wait_for(lambda: tmp.exists() and tmp.stat().st_size > 0, 60, "the temporary file", 0.005)
        assert writer.poll() is None, log.read_text()  # still writing
        os.kill(writer.pid, signal.SIGKILL)
        writer.wait(timeout=10)
    finally:
        if writer.poll() is None:
            writer.kill()
    text = log.read_text()
    assert "first written" in text and "second written" not in text, text
    assert tmp.exists()  # the half-written file is there, beside the previous checkpoint
    state = checkpoint.load(path, "learner")  # the previous one loads (garbage would raise)
    assert state["last_seq"] == {"r0": 1}, state["last_seq"]

    service_log = tmp_path / "learner.log"
    cmd = [sys.executable, "-m", "services.learner", *FLAGS, "--checkpoint-dir", str(folder)]
    proc = start([*cmd, "--listen", "tcp/127.0.0.1:0"], service_log)
    try:
        wait_for(lambda: "learner on cpu" in service_log.read_text(), 120, "the learner's start")
        assert "replay 7 rows, last seqs {'r0': 1}" in service_log.read_text()
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, service_log.read_text()[-3000:]
    finally:
        kill_group(proc)
    assert checkpoint.load(path, "learner")["last_seq"] == {"r0": 1}  # its exit checkpoint
    assert Path(path).stat().st_size < 50 << 20  # (the 120 000 rows never reached it)
