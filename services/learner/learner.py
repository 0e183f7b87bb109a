"""One role's learner state, without the bus: replay (and EBSAC's S*), the agent, the update
budget, what it received and what its checkpoint holds. The service (service.py) feeds it.

Rows are stored in sequence order, each message once: a resend of a stored seq is answered but
not stored again (`duplicates`). A message that does not follow the last stored seq (the learner
restarted from an older checkpoint) is not stored: in lockstep it is refused with `Gap` in the
ack, in realtime the heartbeat says `gap/<robot>` with `last_seq/<robot>`; either way the
supervisor sends again from its outbox, so the replay holds every executed step exactly once
and in order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.rl.agents import make_agent
from shared.rl.learning import ready_to_learn, update_once
from shared.rl.replay import ExampleBuffer, ReplayBuffer
from shared.srrl.wiring import run_seeds
from shared.transport.messages import Examples, LearnerAck, Transitions, Weights, encode

COUNTS = ("received", "duplicates", "missing", "gaps")
STATE_VERSION = 2  # of Learner.state_dict (in the checkpoint file's own format); 2: per robot


class Gap(ValueError):
    """Lockstep: transitions `seq` do not follow the last one stored; resend from `last`."""

    def __init__(self, seq: int, last: int):
        super().__init__(f"gap: transitions {seq} do not follow {last} (resend from {last + 1})")
        self.last = last


class Learner:
    """Replay, agent, update budget; the service feeds it messages."""

    def __init__(
        self,
        spec: Any,
        role: str,
        obs_dim: int,
        act_dim: int,
        device: str | None,
        incarnation: int = 0,
    ):
        cfg = spec.agent(role)
        if device is not None:
            cfg = cfg.model_copy(update={"device": device})
        seeds = run_seeds(spec.run.seed)
        reset = role == "reset"
        self.agent = make_agent(cfg, obs_dim, act_dim, spec.run.seed + int(reset))
        self.buffer = ReplayBuffer(cfg.replay_size, obs_dim, act_dim, seeds[3 if reset else 2])
        self.examples: ExampleBuffer | None = None
        self._examples_seed = seeds[5]
        self.role, self.spec = role, spec
        self.incarnation = incarnation  # this process's start (ns): Weights.incarnation
        self.last_seq: dict[str, int] = {}  # per robot
        self.budget = 0  # updates granted and not yet done (realtime)
        self.received = 0
        self.duplicates = 0
        self.missing = 0
        self.gaps = 0  # messages refused because they did not follow the last one (then resent)
        self.gap_robots: set[str] = set()  # realtime: whose last message did not follow (the
        # heartbeat says so: `gap/<robot>`)
        self.robots: dict[str, dict[str, int]] = {}  # per robot: COUNTS (a fleet's accounting)
        self.example_robots: dict[str, Any] = {}  # EBSAC: each robot's S* (in arrival order)
        self.checkpoint_seq: dict[str, int] = {}  # per robot: the newest seq in the checkpoint
        self.durable = False  # checkpoints are written (else all it holds is in its memory)
        self.policy_lag: list[int] = []  # updates between the acting weights and now

    @property
    def version(self) -> int:
        return self.agent.updates

    def set_examples(self, msg: Examples) -> None:
        """S* of `msg.robot` (drawn once per robot and run; a resend changes nothing). A fleet's
        S* is every robot's (each robot's start area), in the order of their ids."""
        if msg.observations.shape[1:] != (self.agent.obs_dim,) or msg.observations.shape[0] == 0:
            raise ValueError(f"S* of shape {msg.observations.shape}, obs_dim {self.agent.obs_dim}")
        if msg.robot in self.example_robots:
            return
        self.example_robots[msg.robot] = np.array(msg.observations, np.float32)
        self.example_robots = dict(sorted(self.example_robots.items()))  # not arrival order
        rows = np.concatenate(list(self.example_robots.values()))
        state = None if self.examples is None else self.examples.state_dict()
        self.examples = ExampleBuffer(rows, self._examples_seed)
        if state is not None:  # the draws go on where they were (one robot: unchanged)
            self.examples.load_state_dict({**state, "observations": rows})

    def count(self, robot: str, name: str, n: int = 1) -> None:
        """A count in total and for `robot` (COUNTS)."""
        setattr(self, name, getattr(self, name) + n)
        mine = self.robots.setdefault(robot, dict.fromkeys(COUNTS, 0))
        mine[name] += n

    def check(self, msg: Transitions) -> None:
        """Everything a message must be before any row of it is stored (all or nothing)."""
        if msg.role != self.role:
            raise ValueError(f"transitions for role {msg.role!r} reached the {self.role} learner")
        n, d, a = msg.obs.shape[0], self.agent.obs_dim, self.agent.act_dim
        shapes = {"obs": (n, d), "next_obs": (n, d), "action": (n, a)}
        for name, want in shapes.items():
            if getattr(msg, name).shape != want:
                raise ValueError(f"{name} has shape {getattr(msg, name).shape}, expected {want}")
        for name in ("reward", "done", "cost", "policy_version"):
            if getattr(msg, name).shape != (n,):
                raise ValueError(f"{name} has {getattr(msg, name).shape[0]} rows, expected {n}")
        if n == 0 or n > 16:
            raise ValueError(f"{n} rows in one message (one step makes 1 or 2)")

    def receive(self, msg: Transitions, lockstep: bool, stop: Any = None) -> int:
        """Store the rows; lockstep: do the step's updates now. Returns updates done."""
        self.check(msg)
        robot = msg.robot
        last = self.last_seq.get(robot, 0)
        if msg.seq <= last:
            self.count(robot, "duplicates")
            return 0
        if last == 0 and not self.durable and not lockstep:
            self.count(robot, "missing", msg.seq - 1)  # realtime, no checkpoints: taken up
        elif msg.seq != last + 1:  # not stored: the supervisor sends it again, in order
            self.count(robot, "gaps")
            if lockstep:
                raise Gap(msg.seq, last)
            self.gap_robots.add(robot)  # realtime: said in the heartbeat; the supervisor goes back
            return 0
        self.gap_robots.discard(robot)
        self.last_seq[robot] = msg.seq
        for i in range(msg.obs.shape[0]):
            b = (msg.obs[i], msg.action[i], msg.reward[i], msg.next_obs[i], msg.done[i])
            self.buffer.add(*b, msg.cost[i])
            if msg.policy_version[i] >= 0:
                self.policy_lag.append(self.version - int(msg.policy_version[i]))
        self.policy_lag = self.policy_lag[-1000:]
        self.count(robot, "received", msg.obs.shape[0])
        if not msg.train:
            return 0
        if self.agent.config.agent == "ebsac" and self.examples is None:
            raise ValueError("EBSAC learner has no success examples yet: send Examples first")
        if ready_to_learn(self.agent, self.buffer, msg.role_steps):
            self.budget += self.agent.config.utd
        return self.spend(stop) if lockstep else 0  # lockstep: as learn_step, at once

    def spend(self, stop: Any = None) -> int:
        """Do the granted updates now (lockstep; a shutdown may cut them short: the rest stay
        in `budget`, which the checkpoint keeps, and are done first after a restart)."""
        done = 0
        while self.budget > 0 and not (stop is not None and stop.is_set()):
            self.update()
            done += 1
        return done

    def update(self) -> None:
        """One of the granted updates (realtime: one at a time between messages)."""
        update_once(self.agent, self.buffer, self.examples)
        self.budget -= 1

    # --- checkpoint ----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything to go on exactly: agent (networks, targets, optimisers, α, RNGs,
        counters), replay and its RNG, S*, the seqs stored, the budget, the counts."""
        return {
            "state_version": STATE_VERSION,
            "role": self.role,
            "config_digest": self.spec.digest,
            "agent": self.agent.state_dict(),
            "buffer": self.buffer.state_dict(),
            "examples": None if self.examples is None else self.examples.state_dict(),
            "example_robots": {r: len(x) for r, x in self.example_robots.items()},
            "last_seq": dict(self.last_seq),
            "budget": self.budget,
            "counts": {k: getattr(self, k) for k in COUNTS},
            "robots": {r: dict(c) for r, c in self.robots.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Refuses (ValueError) a checkpoint of another role or run configuration."""
        if state.get("state_version") not in (1, STATE_VERSION):
            raise ValueError(f"learner state version {state.get('state_version')!r}")
        if state["role"] != self.role:
            raise ValueError(f"a {state['role']} learner's checkpoint, not a {self.role} one")
        if state["config_digest"] != self.spec.digest:
            raise ValueError(
                f"checkpoint of another run configuration ({state['config_digest']}, this run "
                f"is {self.spec.digest}): give the flags it was started with, or a new --out"
            )
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict(state["buffer"])
        self.last_seq = {str(k): int(v) for k, v in state["last_seq"].items()}
        if state["examples"] is not None:
            self.examples = ExampleBuffer(state["examples"]["observations"], 0)
            self.examples.load_state_dict(state["examples"])
            rows = np.asarray(state["examples"]["observations"], np.float32)
            # version 1 held one robot's S*: the robot whose transitions it holds
            owners = state.get("example_robots") or {next(iter(self.last_seq), "r0"): len(rows)}
            starts = np.cumsum([0, *owners.values()])
            self.example_robots = {
                r: rows[a:b] for r, a, b in zip(owners, starts, starts[1:], strict=False)
            }
        self.budget = int(state["budget"])
        for k in COUNTS:
            setattr(self, k, int(state["counts"][k]))
        robots = state.get("robots")
        if robots is None:  # version 1: one robot held everything
            robots = {r: {k: int(state["counts"][k]) for k in COUNTS} for r in self.last_seq}
        self.robots = {str(r): {k: int(c.get(k, 0)) for k in COUNTS} for r, c in robots.items()}

    def weights(self, robot: str) -> bytes:
        arrays = self.agent.policy_arrays(with_critic_target=self.role == "reset")
        return encode(
            Weights(
                robot=robot,
                seq=self.version,
                role=self.role,
                version=self.version,
                tensors=arrays,
                config_digest=self.spec.digest,
                incarnation=self.incarnation,
            )
        )

    def ack(self, robot: str, seq: int, error: str | None = None) -> bytes:
        return encode(
            LearnerAck(
                robot=robot,
                seq=seq,
                role=self.role,
                updates=self.version,
                weights_version=self.version,
                replay_size=len(self.buffer),
                error=error,
                last_seq=self.last_seq.get(robot, 0),
                checkpoint_seq=self.confirmable(robot),
            )
        )

    def confirmable(self, robot: str) -> int:
        """The newest seq the supervisor may forget: in the checkpoint (or, with no checkpoints,
        in memory: a restart without them starts from nothing anyway)."""
        return (self.checkpoint_seq if self.durable else self.last_seq).get(robot, 0)
