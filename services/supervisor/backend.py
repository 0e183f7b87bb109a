"""The SRRL loop's Backend over the bus: the robot, the actors and the learners as processes.

The loop (shared/srrl/loop.py) calls it exactly as it calls the in-process trainer: reset_robot,
step_robot, act, score, store, learn, flush. Commands carry a sequence number and are resent
until the robot answers that number (the robot never executes one twice). Lockstep: transitions
go as queries and the learner answers after its L updates with its weights version; the
supervisor does its bookkeeping meanwhile and waits for that answer (`settle`) only before the
next action or score request, which asks the actor for at least that version. Realtime:
transitions are published (BLOCK) and nobody waits for the learner. No answer from an actor
raises `NoReply`: the supervisor then stops the robot (fail safe), it never guesses an action.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from typing import Any

import numpy as np

from shared.bus import Bus
from shared.keys import Keys
from shared.srrl.machine import Role, Transition
from shared.wire import (
    ActReply,
    ActRequest,
    Command,
    Decoder,
    Examples,
    LearnerAck,
    Observation,
    ScoreReply,
    ScoreRequest,
    Transitions,
    encode,
)

from .delivery import Delivery, Stopped

__all__ = ["NoReply", "RemoteBackend", "Stopped"]

log = logging.getLogger("srrl.supervisor")


class NoReply(RuntimeError):
    """A process did not answer in time: the robot must be stopped, not guessed for."""


class RemoteBackend:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        pacing: str,
        dt: float,
        act_dim: int,
        stop: threading.Event,
        decoder: Decoder,
        board: Any,
        outbox_dir: Any = None,
    ):
        self.act_dim = act_dim
        self.bus, self.keys, self.stop, self.decoder, self.board = bus, keys, stop, decoder, board
        self.lockstep = pacing == "lockstep"
        self.dt = dt
        self.obs_inbox = bus.subscribe(keys.obs(), control=True)
        self.cmd_pub = bus.publisher(keys.cmd(), "control")
        self.delivery = Delivery(bus, keys, self.lockstep, stop, decoder, board, outbox_dir)
        self.expected = self.delivery.expected  # weights versions the actors must hold
        self.cmd_seq = 0
        self.sim_name, self.sim_pid = f"sim-{keys.robot}", None
        self._start: tuple[int, int] = (0, 0)
        self.pending: dict[str, list[tuple[Transition, float, int]]] = {"forward": [], "reset": []}
        self.train: dict[str, int | None] = {"forward": None, "reset": None}
        self.acted_version = -1  # the weights behind this step's action; -1: warm-up
        self.versions = {"forward": -1, "reset": -1}
        self.latency_ms: list[float] = []  # observation received → next command sent
        self.latency_total = 0
        self._obs_at: float | None = None
        self._missed = 0  # requests that got no answer
        self.req_seq = 0  # actor requests
        self.started = False
        self._executed = False  # the next row stored is the step just executed (not a bridge)
        self.may_move: Any = lambda: True  # the operator's gate: False while Stop holds the robot
        self.deadman = 0
        self.watch: Any = None  # realtime: a PeriodWatch (watchdog.py), told of every command

    # --- the robot ---------------------------------------------------------------------------
    def command(self, kind: str, timeout: float, **fields: Any) -> Observation:
        """Send a command and wait for the robot's Observation of it (resent until answered:
        the robot executes each seq at most once, so a resend never moves it twice)."""
        if kind == "step" and not self.may_move():  # Stop pressed since the decision began
            raise NoReply("held by the operator")
        self.cmd_seq += 1
        raw = encode(Command(self.keys.robot, self.cmd_seq, kind, **fields))
        if not self.cmd_pub.matching and not self.cmd_pub.wait_matching(timeout, self.stop):
            raise NoReply("no robot is subscribed to the command key")
        if self._obs_at is not None and kind == "step":
            self.latency_ms.append((time.monotonic() - self._obs_at) * 1e3)
            self.latency_total += 1
            if len(self.latency_ms) > 20_000:
                del self.latency_ms[:10_000]
        tries = 0
        while True:
            self.cmd_pub.put(raw)
            if self.watch is not None:
                self.watch.commanded()
            self.delivery.send_deferred()  # realtime: the last step's transitions, off the path
            obs = self._wait_obs(self.cmd_seq, timeout)
            if obs is not None:
                self._obs_at = time.monotonic()
                if self.watch is not None and kind == "step":
                    self.watch.driving()  # the robot's deadline runs until the next command
                self.deadman = obs.deadman
                return obs
            tries += 1
            self._missed += 1
            if not self.board.token(self.sim_name):  # the driver is gone: hold, wait for it
                raise NoReply(f"{self.sim_name} is gone")
            if kind != "start" and self.robot_restarted():  # back already: it needs `start`
                raise NoReply(f"{self.sim_name} was restarted")
            log.warning(
                "robot did not answer command %d (%s) in %.1f s: resending (#%d)",
                self.cmd_seq,
                kind,
                timeout,
                tries,
            )

    def _wait_obs(self, seq: int, timeout: float) -> Observation | None:
        deadline = time.monotonic() + timeout
        while True:
            if self.stop.is_set():
                raise Stopped()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                _, key, raw = self.obs_inbox.get(timeout=min(left, 0.1))
            except queue.Empty:
                continue
            msg = self.decoder(raw, Observation, source=key)
            if msg is not None and msg.seq == seq and msg.robot == self.keys.robot:
                return msg

    @property
    def robot_timeout(self) -> float:
        return 5.0 if self.lockstep else max(0.5, 4 * self.dt)

    def start_robot(self, seed: int, n_examples: int) -> Observation:
        obs = self.command("start", self.robot_timeout, seed=seed, n_examples=n_examples)
        self.started, self._start = True, (seed, n_examples)
        self.sim_pid = self.board.pid(self.sim_name)
        return obs

    def robot_restarted(self) -> bool:
        """The robot's driver (the sim) is a new process since `start`: it must be started."""
        return self.started and self.board.pid(self.sim_name) != self.sim_pid

    def restart_robot(self) -> Observation | None:
        """Start a restarted driver again (a sim begins a new episode: as if the robot had been
        moved); its answer is the state to go on from."""
        with contextlib.suppress(NoReply, Stopped):
            seed, _ = self._start
            obs = self.command("start", self.robot_timeout, seed=seed, n_examples=0)
            self.sim_pid = self.board.pid(self.sim_name)
            return obs
        return None

    def hold(self) -> Observation | None:
        """Zero command: the robot stops and stays; its answer is the state it holds in."""
        with contextlib.suppress(NoReply, Stopped):
            return self.command("hold", self.robot_timeout)
        return None

    def hold_now(self) -> None:
        """A hold that waits for nothing (on the way out, even after a crash or a stop)."""
        if not self.started:
            return
        self.cmd_seq += 1
        with contextlib.suppress(Exception):
            self.cmd_pub.put(encode(Command(self.keys.robot, self.cmd_seq, "hold")))

    def reset_robot(self) -> tuple[np.ndarray, dict[str, Any]]:
        obs = self.command("reset", self.robot_timeout)
        return np.array(obs.obs), obs.info

    def step_robot(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        a = np.asarray(action, np.float32)
        obs = self.command("step", self.robot_timeout, action=a)
        self._executed = True
        return np.array(obs.obs), obs.reward, obs.terminated, obs.info

    # --- a supervisor's restart ---------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "cmd_seq": self.cmd_seq,
            "req_seq": self.req_seq,
            "start": list(self._start),
            "sim_pid": self.sim_pid,
            "versions": dict(self.versions),
            "delivery": self.delivery.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any], robot_seq: int) -> None:
        """Go on numbering where the snapshot (and the robot, `robot_seq`: the last command it
        executed, from its heartbeat) left off: a command the robot holds as executed is never
        sent again with new content."""
        self.cmd_seq = max(int(state["cmd_seq"]), int(robot_seq))
        self.req_seq = int(state["req_seq"])
        self._start = tuple(int(v) for v in state["start"])
        self.sim_pid = state["sim_pid"]
        self.versions = {r: int(v) for r, v in state["versions"].items()}
        self.started = True
        self.delivery.load_state_dict(state["delivery"])

    # --- the actors ----------------------------------------------------------------------------
    def _ask(self, key: str, msg: Any, reply_type: type, what: str, actor: str) -> Any:
        """One actor query; anything but a fitting answer raises NoReply (never guessed).
        A lockstep wait ends early when the actor's liveliness token goes (it was killed)."""
        timeout = 60.0 if self.lockstep else 2 * self.dt
        gone = lambda: not self.board.token(actor)  # noqa: E731
        raw = self.bus.ask(key, encode(msg), timeout=timeout).wait(self.stop, give_up=gone)
        if raw is None and self.stop.is_set():
            raise Stopped()
        reply = None if raw is None else self.decoder(raw, reply_type, source=key)
        if reply is None or reply.error is not None:
            self._missed += 1
            why = "no answer" if reply is None else reply.error
            raise NoReply(f"{what}: {why}")
        if reply.seq != msg.seq or reply.robot != self.keys.robot:
            self._missed += 1
            raise NoReply(f"{what}: answered request {reply.seq}, not {msg.seq}")
        if reply.version < msg.min_version:
            self._missed += 1
            raise NoReply(f"{what}: weights {reply.version} older than {msg.min_version}")
        return reply

    def act(self, role: Role, obs: np.ndarray) -> np.ndarray:
        self.settle()
        r = role.value
        self.req_seq += 1
        req = ActRequest(
            self.keys.robot,
            self.req_seq,
            r,
            np.asarray(obs, np.float32),
            self.expected[r] if self.lockstep else 0,
        )
        actor = f"actor-{r}-{self.keys.robot}"
        reply: ActReply = self._ask(self.keys.act(r), req, ActReply, f"{r} actor", actor)
        if reply.action is None or reply.action.shape != (self.act_dim,):
            raise NoReply(f"{r} actor sent no action")
        self.acted_version = self.versions[r] = reply.version
        return np.clip(reply.action, -1.0, 1.0).astype(np.float32)

    def score(self, obs: np.ndarray, action: np.ndarray) -> float:
        self.settle()
        self.req_seq += 1
        req = ScoreRequest(
            self.keys.robot,
            self.req_seq,
            np.asarray(obs, np.float32),
            np.asarray(action, np.float32),
            self.expected["reset"] if self.lockstep else 0,
        )
        actor = f"actor-reset-{self.keys.robot}"
        reply: ScoreReply = self._ask(self.keys.score(), req, ScoreReply, "reset score", actor)
        if reply.score is None:
            raise NoReply("reset actor sent no score")
        return float(reply.score)

    # --- the learners --------------------------------------------------------------------------
    def store(self, t: Transition, cost: float) -> None:
        # The executed row comes first and carries the version that acted; bridging rows -1.
        self.pending[Role(t.role).value].append((t, cost, self.acted_version, self._executed))
        self.acted_version, self._executed = -1, False

    def learn(self, role: Role, role_steps: int) -> None:
        self.train[role.value] = role_steps

    def flush(self) -> None:
        try:
            for role in ("forward", "reset"):
                if self.pending[role]:
                    self._deliver(role, self.pending[role], self.train[role])
        finally:
            self.pending = {"forward": [], "reset": []}
            self.train = {"forward": None, "reset": None}
            self.acted_version = -1

    def _deliver(self, role: str, rows: list, role_steps: int | None) -> None:
        ts = [t for t, _, _, _ in rows]
        msg = Transitions(
            self.keys.robot,
            self.delivery.next_seq(role),
            np.stack([np.asarray(t.obs, np.float32) for t in ts]),
            np.stack([np.asarray(t.action, np.float32) for t in ts]),
            np.array([t.reward for t in ts], np.float32),
            np.stack([np.asarray(t.next_obs, np.float32) for t in ts]),
            np.array([float(t.done) for t in ts], np.float32),
            np.array([c for _, c, _, _ in rows], np.float32),
            np.array([v for _, _, v, _ in rows], np.int64),
            role,
            role_steps is not None,
            role_steps or 0,
            self.lockstep,
        )
        bridges = sum(not executed for *_, executed in rows)
        self.delivery.send(role, msg, bridges, flush_now=not self.started)

    def settle(self) -> None:
        self.delivery.settle()

    def send_deferred(self) -> None:
        self.delivery.send_deferred()

    @property
    def missed(self) -> int:
        return self._missed + self.delivery.missed

    @property
    def unsent_transitions(self) -> int:
        return self.delivery.unsent()

    def send_examples(self, observations: np.ndarray) -> None:
        msg = Examples(self.keys.robot, 1, np.asarray(observations, np.float32))
        while True:
            if self.stop.is_set():
                raise Stopped()
            answer = self.bus.request(self.keys.examples("reset"), encode(msg), 10.0, self.stop)
            ack = None if answer is None else self.decoder(answer, LearnerAck, source="examples")
            if ack is not None:
                return
            log.warning("the reset learner did not acknowledge S*: resending")
            time.sleep(0.5)
