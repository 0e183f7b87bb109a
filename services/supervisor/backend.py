"""The SRRL loop's Backend over the bus: the robot, the actors and the learners as processes.

The loop (shared/srrl/loop.py) calls it exactly as it calls the in-process trainer: reset_robot,
step_robot, act, score, store, learn, flush. Each call is a few lines over the three links, with
its waits where they happen:

- act / score: `feed.settle()` first (lockstep: the last step's learner acks, whose weights
  version the actor is asked for), then the actor's answer;
- step_robot: the command goes out, the last step's transitions are published behind it
  (realtime), then the robot's observation is awaited; while the operator's Stop holds the robot
  no step is sent and the decision is dropped (`None`: a state, not an error);
- store / learn / flush: the step's rows, numbered and handed to the learner feed.

No answer from an actor or the robot raises `NoReply`: the supervisor holds the robot (fail
safe), it never guesses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.srrl import Role, Transition

from .actor_client import ActorClient
from .learner_feed import LearnerFeed
from .robot_link import NoReply, RobotLink, Stopped

__all__ = ["NoReply", "RemoteBackend", "Stopped"]


class RemoteBackend:
    def __init__(self, robot: RobotLink, actors: ActorClient, feed: LearnerFeed, lockstep: bool):
        self.robot, self.actors, self.feed, self.lockstep = robot, actors, feed, lockstep
        self.acted_version = -1  # the weights behind this step's action; -1: warm-up
        self.versions = {"forward": -1, "reset": -1}  # the newest each actor acted with
        self._executed = False  # the next row stored is the step just executed (not a bridge)

    # --- the robot ------------------------------------------------------------------------------
    def reset_robot(self) -> tuple[np.ndarray, dict[str, Any]]:
        return self.robot.reset()

    def step_robot(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, dict] | None:
        seq = self.robot.send("step", action=np.asarray(action, np.float32))
        if seq is None:  # the operator's Stop since this decision began: nothing was sent
            return None
        self.feed.publish_due()  # realtime: the last step's transitions, behind the command
        obs = self.robot.wait(seq)
        self._executed = True
        return np.array(obs.obs), obs.reward, obs.terminated, obs.info

    # --- the actors -----------------------------------------------------------------------------
    def act(self, role: Role, obs: np.ndarray) -> np.ndarray:
        self.feed.settle()
        r = role.value
        action, version = self.actors.act(r, obs, self._min_version(r))
        self.acted_version = self.versions[r] = version
        return action

    def score(self, obs: np.ndarray, action: np.ndarray) -> float:
        self.feed.settle()
        return self.actors.score(obs, action, self._min_version("reset"))

    def _min_version(self, role: str) -> int:
        """Lockstep: the weights the learner's last ack named (the in-process agent's now)."""
        return self.feed.expected[role] if self.lockstep else 0

    # --- the learners ---------------------------------------------------------------------------
    def store(self, t: Transition, cost: float) -> None:
        # The executed row comes first and carries the version that acted; bridging rows -1.
        self.feed.add(t, cost, self.acted_version, self._executed)
        self.acted_version, self._executed = -1, False

    def learn(self, role: Role, role_steps: int) -> None:
        self.feed.train(role.value, role_steps)

    def flush(self) -> None:
        self.acted_version = -1
        self.feed.end_step(publish_now=not self.robot.started)

    # --- accounting and a supervisor's restart --------------------------------------------------
    @property
    def missed(self) -> int:
        return self.robot.missed + self.actors.missed + self.feed.missed

    def state_dict(self) -> dict[str, Any]:
        return {
            **self.robot.state_dict(),
            **self.actors.state_dict(),
            "versions": dict(self.versions),
            "delivery": self.feed.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any], robot_seq: int) -> None:
        self.robot.load_state_dict(state, robot_seq)
        self.actors.load_state_dict(state)
        self.versions = {r: int(v) for r, v in state["versions"].items()}
        self.feed.load_state_dict(state["delivery"])
