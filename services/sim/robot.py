"""The simulated robot, without the bus and without a clock: `SimRobot` executes commands on the
env (each seq at most once; a resend gets the same Observation again). The realtime pacing is
the driver contract's `Pacer` (shared/runtime/driver.py). The service (service.py) feeds both."""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.runtime.driver import NotStarted, Replies
from shared.transport.messages import Command


class SimRobot:
    """The command handler: `handle(cmd)` → the encoded Observation; ValueError for a command it
    refuses (the supervisor gets no answer and resends, or holds)."""

    def __init__(self, robot: str, env: Any, amap: Any):
        self.robot, self.env, self.amap = robot, env, amap
        self.act_dim = int(np.prod(amap.space.shape))
        self.replies = Replies()
        self.obs: np.ndarray | None = None
        self.info: dict[str, Any] = {}
        self.deadman = 0
        self.steps = 0

    @property
    def last_seq(self) -> int:
        return self.replies.last_seq

    def handle(self, cmd: Command) -> bytes:
        resent = self.replies.resend_of(cmd)
        if resent is not None:
            return resent  # a resend: never execute a command twice
        reward, terminated, examples = 0.0, False, None
        if cmd.kind == "start":
            obs, info = self.env.reset(seed=cmd.seed)
            if cmd.n_examples > 0:
                examples = np.asarray(
                    self.env.unwrapped.sample_success_examples(cmd.n_examples), np.float32
                ).reshape(cmd.n_examples, -1)
        elif cmd.kind == "reset":
            obs, info = self.env.reset()
        elif cmd.kind == "step":
            if self.obs is None:
                raise NotStarted("step before start (this simulator's first): a start is needed")
            if cmd.action is None:
                raise ValueError("step without an action")
            if cmd.action.shape != (self.act_dim,) or np.abs(cmd.action).max() > 1.0 + 1e-6:
                raise ValueError(f"action must be {self.act_dim} numbers in [-1, 1]")
            obs, reward, terminated, _, info = self.env.step(self.amap(cmd.action))
            self.steps += 1
        elif cmd.kind == "hold":
            if self.obs is None:
                raise NotStarted("hold before start (this simulator's first): its robot stands")
            obs, info = self.obs, self.info
        else:
            raise ValueError(f"unknown command kind {cmd.kind!r}")
        self.obs = np.asarray(obs, np.float32).reshape(-1)
        self.info = info
        return self.replies.executed(cmd, self.robot, self.obs, reward, terminated, info,
                                     examples, self.deadman)  # fmt: skip
