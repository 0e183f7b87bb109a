"""One role's learner state, without the bus: replay (and EBSAC's S*), the agent, the update
budget, what it received and what its checkpoint holds. The service (service.py) feeds it.

Rows are stored in sequence order, each message once: a resend of a stored seq is answered but
not stored again (`duplicates`). A message that does not follow the last stored seq (the learner
restarted from an older checkpoint) is not stored: in lockstep it is refused with `Gap` in the
ack, in realtime the heartbeat says `gap` with `last_seq`; either way the supervisor sends again
from its outbox, so the replay holds every executed step exactly once and in order.
"""

from __future__ import annotations

from typing import Any

from shared.rl.agents import make_agent
from shared.rl.learning import ready_to_learn, update_once
from shared.rl.replay import ExampleBuffer, ReplayBuffer
from shared.srrl.wiring import run_seeds
from shared.transport.messages import Examples, LearnerAck, Transitions, Weights, encode

COUNTS = ("received", "duplicates", "missing", "gaps")
STATE_VERSION = 1  # of Learner.state_dict (inside the checkpoint file's own format version)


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
        self.gap = False  # realtime: the last message did not follow (the heartbeat says so)
        self.checkpoint_seq: dict[str, int] = {}  # per robot: the newest seq in the checkpoint
        self.durable = False  # checkpoints are written (else all it holds is in its memory)
        self.policy_lag: list[int] = []  # updates between the acting weights and now

    @property
    def version(self) -> int:
        return self.agent.updates

    def set_examples(self, msg: Examples) -> None:
        if msg.observations.shape[1:] != (self.agent.obs_dim,) or msg.observations.shape[0] == 0:
            raise ValueError(f"S* of shape {msg.observations.shape}, obs_dim {self.agent.obs_dim}")
        if self.examples is None:  # S* is drawn once per run; a resend changes nothing
            self.examples = ExampleBuffer(msg.observations, self._examples_seed)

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
        last = self.last_seq.get(msg.robot, 0)
        if msg.seq <= last:
            self.duplicates += 1
            return 0
        if last == 0 and not self.durable and not lockstep:
            self.missing += msg.seq - 1  # realtime, no checkpoints: a fresh start takes it up
        elif msg.seq != last + 1:  # not stored: the supervisor sends it again, in order
            self.gaps += 1
            if lockstep:
                raise Gap(msg.seq, last)
            self.gap = True  # realtime: said in the heartbeat; the supervisor goes back
            return 0
        self.gap = False
        self.last_seq[msg.robot] = msg.seq
        for i in range(msg.obs.shape[0]):
            b = (msg.obs[i], msg.action[i], msg.reward[i], msg.next_obs[i], msg.done[i])
            self.buffer.add(*b, msg.cost[i])
            if msg.policy_version[i] >= 0:
                self.policy_lag.append(self.version - int(msg.policy_version[i]))
        self.policy_lag = self.policy_lag[-1000:]
        self.received += msg.obs.shape[0]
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
            "last_seq": dict(self.last_seq),
            "budget": self.budget,
            "counts": {k: getattr(self, k) for k in COUNTS},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Refuses (ValueError) a checkpoint of another role or run configuration."""
        if state.get("state_version") != STATE_VERSION:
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
        if state["examples"] is not None:
            self.examples = ExampleBuffer(state["examples"]["observations"], 0)
            self.examples.load_state_dict(state["examples"])
        self.last_seq = {str(k): int(v) for k, v in state["last_seq"].items()}
        self.budget = int(state["budget"])
        for k in COUNTS:
            setattr(self, k, int(state["counts"][k]))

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
