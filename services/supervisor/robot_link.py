"""The supervisor's end of the robot-driver contract (docs/robot-driver.md): numbered commands
out, the robot's Observation of each back.

    seq = link.send("step", action=a)    # the command goes out (the watchdog is told)
    obs = link.wait(seq)                 # its Observation; resent until the robot answers
    obs = link.command("hold")           # send and wait, for everything but a step

A command is resent until the robot answers its number (the robot executes each number at most
once, so a resend never moves it twice). No answer because the driver is gone or was restarted
raises `NoReply`: the caller holds the robot and waits for it, it never guesses. A step is sent
only while the operator's gate is open (`may_move`, checked at the moment of sending).
"""

from __future__ import annotations

import contextlib
import logging
import queue
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.runtime.driver import identity
from shared.transport.keys import service_name
from shared.transport.messages import Command, Observation, encode

from .wiring import Link, Wiring

log = logging.getLogger("srrl.supervisor")
LATENCIES_KEPT = 20_000  # observation → next step command, ms; the newest are shown


class NoReply(RuntimeError):
    """A process did not answer in time: the robot must be stopped, not guessed for."""


class Stopped(RuntimeError):
    """The supervisor was asked to stop while waiting."""


class RobotLink(Link):
    def __init__(
        self,
        wiring: Wiring,
        dt: float,
        may_move: Callable[[], bool] = lambda: True,
        watch: Any = None,
    ):
        super().__init__(wiring)
        keys, bus = self.keys, self.bus
        self.dt = dt
        self.may_move = may_move  # the operator's gate: False while a Stop holds the robot
        self.watch = watch  # realtime: a PeriodWatch (watchdog.py), told of every command
        self.inbox = bus.subscribe(keys.obs(), control=True)
        self.pub = bus.publisher(keys.cmd(), "control")
        self.name = service_name("sim", robot=keys.robot)
        self.seq = 0
        # the driver that was started: its process and its epoch (a ROS 2 driver's heartbeat
        # counts its outages: readings lost for `safety.outage_s`, after which it needs `start`)
        self.pid: int | None = None
        self.epoch = 0
        self.started = False
        self.start_args: tuple[int, int] = (0, 0)  # (seed, n_examples) of `start`
        self.missed = 0  # commands resent for want of an answer
        self.deadman = 0  # the robot's deadman count, from its newest Observation
        self.latency_ms: list[float] = []  # a step's observation received → next step sent
        self.latency_total = 0
        self._obs_at: float | None = None  # when the newest step's observation came (the
        # control path: a hold, start or reset in between ends it)
        self._sent: dict[int, bytes] = {}

    @property
    def timeout(self) -> float:
        return 5.0 if self.lockstep else max(0.5, 4 * self.dt)

    # --- one command ----------------------------------------------------------------------------
    def send(self, kind: str, **fields: Any) -> int | None:
        """Send a command now; its number. A step only while the operator's gate is open (else
        nothing is sent: None). NoReply when no robot is subscribed to the key."""
        if kind == "step" and not self.may_move():
            return None
        self.seq += 1
        raw = encode(Command(robot=self.keys.robot, seq=self.seq, kind=kind, **fields))
        if not self.pub.matching and not self.pub.wait_matching(self.timeout, self.stop):
            raise NoReply("no robot is subscribed to the command key")
        if self._obs_at is not None and kind == "step":
            self.latency_ms.append((time.monotonic() - self._obs_at) * 1e3)
            self.latency_total += 1
            if len(self.latency_ms) > LATENCIES_KEPT:
                del self.latency_ms[: LATENCIES_KEPT // 2]
        self._sent = {self.seq: raw}
        self._put(raw)
        return self.seq

    def _put(self, raw: bytes) -> None:
        self.pub.put(raw)
        if self.watch is not None:
            self.watch.commanded()

    def wait(self, seq: int, kind: str = "step") -> Observation:
        """The robot's Observation of command `seq`, resent after each timeout until it comes."""
        tries = 0
        while True:
            obs = self._wait_obs(seq, self.timeout)
            if obs is not None:
                self._obs_at = time.monotonic() if kind == "step" else None
                if self.watch is not None and kind == "step":
                    self.watch.driving()  # the robot's deadline runs until the next command
                self.deadman = obs.deadman
                return obs
            tries += 1
            self.missed += 1
            if not self.peers.token(self.name):  # the driver is gone: hold, wait for it
                raise NoReply(f"{self.name} is gone")
            if kind != "start" and self.restarted():  # back already: it needs `start`
                pid, epoch = self._driver()
                why = "was restarted" if pid != self.pid else (
                    f"needs a new start (epoch {epoch}: its readings were lost or its pose "
                    f"jumped, its log says which)")  # fmt: skip
                raise NoReply(f"{self.name} {why}")
            log.warning(
                "robot did not answer command %d (%s) in %.1f s: resending (#%d)",
                *(seq, kind, self.timeout, tries),
            )
            self._put(self._sent[seq])

    def command(self, kind: str, **fields: Any) -> Observation:
        """Send and wait (the control loop's steps go by `send`, then `wait`)."""
        seq = self.send(kind, **fields)
        if seq is None:
            raise NoReply("held by the operator")
        return self.wait(seq, kind)

    def _wait_obs(self, seq: int, timeout: float) -> Observation | None:
        deadline = time.monotonic() + timeout
        while True:
            if self.stop.is_set():
                raise Stopped()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                _, key, raw = self.inbox.get(timeout=min(left, 0.1))
            except queue.Empty:
                continue
            msg = self.decoder(raw, Observation, source=key)
            if msg is not None and msg.seq == seq and msg.robot == self.keys.robot:
                return msg

    # --- what the loop and the supervisor ask of the robot ---------------------------------------
    def start(self, seed: int, n_examples: int) -> Observation:
        obs = self.command("start", seed=seed, n_examples=n_examples)
        self.started, self.start_args = True, (seed, n_examples)
        self.pid, self.epoch = self._driver()
        return obs

    def _driver(self) -> tuple[int | None, int]:
        return identity(self.peers.pid(self.name), self.peers.stats(self.name))

    def restarted(self) -> bool:
        """The robot's driver (the sim) is a new process since `start`, or the same one after an
        outage of its readings (a new epoch): it must be started again."""
        return self.started and self._driver() != (self.pid, self.epoch)

    def restart(self) -> Observation | None:
        """Start a restarted driver again (a sim begins a new episode: as if the robot had been
        moved); its answer is the state to go on from."""
        with contextlib.suppress(NoReply, Stopped):
            obs = self.command("start", seed=self.start_args[0], n_examples=0)
            self.pid, self.epoch = self._driver()
            return obs
        return None

    def hold(self) -> Observation | None:
        """Zero command: the robot stops and stays; its answer is the state it holds in."""
        with contextlib.suppress(NoReply, Stopped):
            return self.command("hold")
        return None

    def hold_now(self) -> None:
        """A hold that waits for nothing (on the way out, even after a crash or a stop)."""
        if not self.started:
            return
        self.seq += 1
        with contextlib.suppress(Exception):
            self._put(encode(Command(robot=self.keys.robot, seq=self.seq, kind="hold")))

    def reset(self) -> tuple[np.ndarray, dict[str, Any]]:
        """A hard reset was done: the robot's new state."""
        obs = self.command("reset")
        return np.array(obs.obs), obs.info

    # --- a supervisor's restart -----------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {"cmd_seq": self.seq, "start": list(self.start_args), "sim_pid": self.pid,
                "sim_epoch": self.epoch}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any], robot_seq: int) -> None:
        """Go on numbering where the snapshot (and the robot, `robot_seq`: the last command it
        executed, from its heartbeat) left off: a command the robot holds as executed is never
        sent again with new content."""
        self.seq = max(int(state["cmd_seq"]), int(robot_seq))
        self.start_args = tuple(int(v) for v in state["start"])
        self.pid = state["sim_pid"]
        self.epoch = int(state.get("sim_epoch", 0))  # (a snapshot of before epochs: none)
        self.started = True
