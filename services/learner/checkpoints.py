"""A learner's files: its checkpoint (DIR/learner-<role>.ckpt, every `every` seconds, right
after S* arrives and at a clean stop; read at start) and what it ended with (learner-<role>.json:
updates, replay and weights digests, for `srrl up`'s run folder and the lockstep test)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from shared.rl.perf import trim_heap
from shared.srrl.digest import replay_digest, weights_digest
from shared.storage import checkpoint
from shared.storage.run_folder import RunFolder, learner_checkpoint_in, write_json_atomic
from shared.transport.keys import service_name

from .learner import Learner

log = logging.getLogger("srrl.learner")
KIND = "learner"


class Checkpoints:
    def __init__(self, learner: Learner, folder: Path | None, every: float):
        self.learner, self.every = learner, every
        self.path = None if folder is None else learner_checkpoint_in(folder, learner.role)
        self.at, self.written, self.failures = time.monotonic(), 0, 0
        learner.durable = self.path is not None

    def resume(self) -> None:
        """Go on from the newest complete checkpoint; one that does not fit stops the start."""
        if self.path is None or not self.path.exists():
            return
        try:
            self.learner.load_state_dict(checkpoint.load(self.path, KIND))
        except (checkpoint.CheckpointError, KeyError, TypeError) as err:
            raise ValueError(f"cannot resume: {err}") from None
        self.learner.checkpoint_seq = dict(self.learner.last_seq)
        trim_heap()  # the file's copy of the replay is gone: give its pages back
        log.info(
            "resumed from %s: %d updates, replay %d rows, last seqs %s",
            self.path,
            self.learner.version,
            len(self.learner.buffer),
            self.learner.last_seq,
        )

    def due(self) -> bool:
        return self.path is not None and time.monotonic() - self.at >= self.every

    def write(self) -> None:
        if self.path is None:
            return
        self.at = time.monotonic()
        try:
            checkpoint.save(self.path, KIND, self.learner.state_dict())
        except OSError as err:  # a full disk: the previous checkpoint stays; training goes on
            self.failures += 1
            log.error("checkpoint %s not written (the previous one stays): %s", self.path, err)
            return
        self.written += 1
        self.learner.checkpoint_seq = dict(self.learner.last_seq)
        trim_heap()  # the state's copies for the file: give their pages back


def write_final(learner: Learner, out: Path) -> None:
    """RUN/learner-<role>.json: what this learner ended with."""
    summary = {
        "role": learner.role,
        "updates": learner.version,
        "replay_size": len(learner.buffer),
        "received": learner.received,
        "duplicates": learner.duplicates,
        "missing": learner.missing,
        "gaps": learner.gaps,
        "last_seq": learner.last_seq,
        "replay_digest": replay_digest(learner.buffer.state_dict()),
        "weights_digest": weights_digest(learner.agent.state_dict()["nets"]),
    }
    path = RunFolder(out).process_summary(service_name("learner", learner.role))
    write_json_atomic(path, summary, indent=1)
