"""The supervisor's end of the actors: action queries to the acting role's actor, early-abort
score queries to the reset actor (Eq. 8).

    action, version = actors.act("forward", obs, min_version)   # NoReply: hold the robot
    score = actors.score(obs, action, min_version)

Anything but a fitting answer in time raises `NoReply` — no answer, an error answer, an answer
to another request or from older weights than `min_version` — and is counted: the supervisor
holds the robot, it never guesses an action. Realtime queries wait at most 2 control periods;
lockstep ones until the actor answers or its liveliness token goes (it was killed).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.transport.messages import (
    ActReply,
    ActRequest,
    ScoreReply,
    ScoreRequest,
    encode,
)

from .peers import actor_name
from .robot_link import NoReply, Stopped
from .wiring import Link, Wiring

ACT_LOCKSTEP_S = 60.0  # lockstep: an actor may wait for its weights (it asks the learner)


class ActorClient(Link):
    def __init__(self, wiring: Wiring, dt: float, act_dim: int):
        super().__init__(wiring)
        self.timeout = ACT_LOCKSTEP_S if self.lockstep else 2 * dt
        self.act_dim = act_dim
        self.seq = 0  # requests, both roles
        self.missed = 0  # requests that got no fitting answer

    def act(self, role: str, obs: np.ndarray, min_version: int = 0) -> tuple[np.ndarray, int]:
        """The role's action in [−1, 1]^A for `obs`, and the weights version behind it."""
        self.seq += 1
        req = ActRequest(
            robot=self.keys.robot,
            seq=self.seq,
            role=role,
            obs=np.asarray(obs, np.float32),
            min_version=min_version,
        )
        reply = self._ask(self.keys.act(role), req, ActReply, f"{role} actor", role)
        if reply.action is None or reply.action.shape != (self.act_dim,):
            self.missed += 1
            raise NoReply(f"{role} actor sent no action")
        return np.clip(reply.action, -1.0, 1.0).astype(np.float32), reply.version

    def score(self, obs: np.ndarray, action: np.ndarray, min_version: int = 0) -> float:
        """The reset agent's R(s, a) of the forward agent's proposed action."""
        self.seq += 1
        req = ScoreRequest(
            robot=self.keys.robot,
            seq=self.seq,
            obs=np.asarray(obs, np.float32),
            action=np.asarray(action, np.float32),
            min_version=min_version,
        )
        reply = self._ask(self.keys.score(), req, ScoreReply, "reset score", "reset")
        if reply.score is None:
            self.missed += 1
            raise NoReply("reset actor sent no score")
        return float(reply.score)

    def _ask(self, key: str, msg: Any, reply_type: type, what: str, role: str) -> Any:
        actor = actor_name(role, self.keys.robot, self.fleet)
        gone = lambda: not self.peers.token(actor)  # noqa: E731
        raw = self.bus.ask(key, encode(msg), timeout=self.timeout).wait(self.stop, give_up=gone)
        if raw is None and self.stop.is_set():
            raise Stopped()
        reply = None if raw is None else self.decoder(raw, reply_type, source=key)
        why = None
        if reply is None or reply.error is not None:
            why = "no answer" if reply is None else reply.error
        elif reply.seq != msg.seq or reply.robot != self.keys.robot:
            why = f"answered request {reply.seq}, not {msg.seq}"
        elif reply.version < msg.min_version:
            why = f"weights {reply.version} older than {msg.min_version}"
        if why is not None:
            self.missed += 1
            raise NoReply(f"{what}: {why}")
        return reply

    def state_dict(self) -> dict[str, Any]:
        return {"req_seq": self.seq}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.seq = int(state["req_seq"])
