"""The simulated robot, without the bus and without a clock: `SimRobot` executes commands on the
env (each seq at most once; a resend gets the same Observation again), `Pacer` says when a
realtime step is due and when the deadman must stop the robot, given the time. The service
(service.py) feeds both."""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.transport.messages import Command, Observation, encode

INFO_KEYS = (
    "collision",
    "out_of_bounds",
    "in_reset_set",
    "cost",
    "pose",
    "target_pose",
    "bay_x",
    "v",
    "beta",
    "delta_x",
    "delta_y",
    "delta_theta",
    "delta_v",
)


def wire_info(info: dict[str, Any]) -> dict[str, Any]:
    """The env's info as plain values (bools, floats, lists of floats) for the Observation."""
    out: dict[str, Any] = {}
    for key in INFO_KEYS:
        if key not in info:
            continue
        value = info[key]
        if isinstance(value, bool | np.bool_):
            out[key] = bool(value)
        elif np.ndim(value) == 0:
            out[key] = float(value)
        else:
            out[key] = [float(v) for v in np.asarray(value, np.float64).ravel()]
    return out


class SimRobot:
    """The command handler: `handle(cmd)` → the encoded Observation; ValueError for a command it
    refuses (the supervisor gets no answer and resends, or holds)."""

    def __init__(self, robot: str, env: Any, amap: Any):
        self.robot, self.env, self.amap = robot, env, amap
        self.act_dim = int(np.prod(amap.space.shape))
        self.last_seq = -1
        self.last_reply: bytes | None = None
        self.obs: np.ndarray | None = None
        self.info: dict[str, Any] = {}
        self.deadman = 0
        self.steps = 0

    def handle(self, cmd: Command) -> bytes:
        if cmd.kind == "start":  # a (re)started supervisor numbers its commands from 1 again
            self.last_seq = -1
        if cmd.seq <= self.last_seq and self.last_reply is not None:
            return self.last_reply  # a resend: never execute a command twice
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
            if self.obs is None or cmd.action is None:
                raise ValueError("step before start, or without an action")
            if cmd.action.shape != (self.act_dim,) or np.abs(cmd.action).max() > 1.0 + 1e-6:
                raise ValueError(f"action must be {self.act_dim} numbers in [-1, 1]")
            obs, reward, terminated, _, info = self.env.step(self.amap(cmd.action))
            self.steps += 1
        elif cmd.kind == "hold":
            if self.obs is None:
                raise ValueError("hold before start")
            obs, info = self.obs, self.info
        else:
            raise ValueError(f"unknown command kind {cmd.kind!r}")
        self.obs = np.asarray(obs, np.float32).reshape(-1)
        self.info = info
        reply = Observation(
            robot=self.robot,
            seq=cmd.seq,
            kind=cmd.kind,
            obs=self.obs,
            reward=float(reward),
            terminated=bool(terminated),
            info=wire_info(info),
            examples=examples,
            deadman=self.deadman,
        )
        self.last_seq, self.last_reply = cmd.seq, encode(reply)
        return self.last_reply


class Pacer:
    """Realtime pacing of one robot, the time passed in (`now`, seconds on a monotonic clock).

    A step command is applied on the next tick of a fixed 1/dt grid (`due_in`). While the robot
    drives — after a step's observation went out — the deadman runs: no command within
    `deadline` seconds stops the robot (`missed`; on this simulator, time stands still). It
    does not run while the robot stands (after start, a hard reset, or a hold). Lockstep: no
    grid, no deadman."""

    POLL_S = 0.1  # the longest wait for a command while nothing is due

    def __init__(self, realtime: bool, dt: float, deadline: float):
        self.realtime, self.dt, self.deadline = realtime, dt, deadline
        self.driving_since: float | None = None  # the newest step's observation went out
        self._tick: float | None = None

    def wait_s(self, now: float) -> float:
        """How long to wait for the next command: until the deadline itself while driving."""
        if self.realtime and self.driving_since is not None:
            return min(max(self.driving_since + self.deadline - now, 0.0) + 1e-4, self.POLL_S)
        return self.POLL_S

    def missed(self, now: float) -> bool:
        """No command came in time while driving: the robot stops (a new window starts)."""
        late = self.driving_since is not None and now - self.driving_since > self.deadline
        if self.realtime and late:
            self.driving_since = now
            return True
        return False

    def due_in(self, kind: str, now: float) -> float:
        """Seconds until a `kind` command is applied (realtime steps: the next tick)."""
        if not (self.realtime and kind == "step"):
            self._tick = None
            return 0.0
        if self._tick is None:
            self._tick = now
            return 0.0
        self._tick += self.dt
        wait = self._tick - now
        if wait < -self.dt:  # more than a period late (the robot was stopped): a new grid
            self._tick = now
        return max(wait, 0.0)

    def answered(self, kind: str, now: float) -> None:
        """The observation of a `kind` command went out."""
        self.driving_since = now if kind == "step" else None
