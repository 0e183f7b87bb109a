"""One SRRL control loop for both wirings (docs/style.md, rule 2: "wired twice"): the in-process
trainer and the supervisor service drive the same `SRRLLoop`, each through its own `Backend`.

    loop = SRRLLoop(run, act_dim, forward_warmup, lnt, backend)
    loop.start(obs, info)
    while loop.steps < run.steps:
        loop.step()          # a hard reset, an abort, or one executed step

The loop owns what must be identical in both: the machine, the warm-up actions and the retry
noise (one generator), the order of calls into the backend, and the trajectories of Fig. 5.
The backend owns the robot (an env, or the robot over the bus), the policies and the learners.
"""

from __future__ import annotations

import copy
import dataclasses
from collections import deque
from typing import Any, Protocol

import numpy as np

from .events import Role, StepEvent, Transition, Verdict
from .lnt import reset_reward_fn
from .machine import SRRLMachine
from .wiring import robot_seeds


class Backend(Protocol):
    """What the loop needs from its wiring; called in the order the in-process trainer did."""

    def reset_robot(self) -> tuple[np.ndarray, dict[str, Any]]:
        """A hard reset was done (by a human, or at once in simulation): the new (obs, info)."""

    def step_robot(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, dict[str, Any]] | None:
        """Execute `action` ∈ [−1, 1]^A once: (next_obs, reward, terminated, info); None when
        the robot may not move now (held by its operator): nothing was executed."""

    def act(self, role: Role, obs: np.ndarray) -> np.ndarray:
        """The role's stochastic action in [−1, 1]^A."""

    def score(self, obs: np.ndarray, action: np.ndarray) -> float:
        """The reset agent's early-abort score R(s, a)."""

    def store(self, transition: Transition, cost: float) -> None:
        """Add a row to its role's replay buffer."""

    def learn(self, role: Role, role_steps: int) -> None:
        """The role that executed the step trains (L updates once past its warm-up)."""

    def flush(self) -> None:
        """The end of one `SRRLLoop.step`: everything stored or learned so far is delivered."""


@dataclasses.dataclass
class Phase:
    """The trajectory of the phase in progress (one forward or reset episode), for Fig. 5."""

    role: str
    bay_x: float
    poses: list[list[float]] = dataclasses.field(default_factory=list)
    end: str = ""


class SRRLLoop:
    """Fig. 1's loop around the pure machine; `step` executes at most one robot step."""

    def __init__(self, run: Any, act_dim: int, forward_warmup: int, lnt: bool, backend: Backend,
                 robot_index: int = 0):  # fmt: skip
        self.run, self.act_dim = run, int(act_dim)
        self.forward_warmup, self.lnt = int(forward_warmup), bool(lnt)
        self._lnt_reward = reset_reward_fn(run) if self.lnt else None
        self.backend = backend
        seeds = robot_seeds(run.seed, robot_index)  # a fleet's robot: its own
        self.rng = np.random.default_rng(seeds[4])  # warm-up and retry noise
        self.machine = SRRLMachine(run.machine_config())
        self.obs = np.zeros(0, np.float32)
        self.info: dict[str, Any] = {}
        self.phase: Phase | None = None
        self.trajectories = {r: deque(maxlen=run.trajectories_kept) for r in ("forward", "reset")}
        self._packer = _Packer()

    @property
    def steps(self) -> int:
        return self.machine.counters.executed_steps

    def start(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.obs, self.info = obs, info
        self.machine.start(self.obs)
        self._begin_phase()

    def step(self) -> None:
        """Advance the machine by one decision: a hard reset, an abort, one executed step, or
        nothing (the backend's robot is held by its operator)."""
        try:
            self._step()
        finally:
            self.backend.flush()

    def _step(self) -> None:
        m, b = self.machine, self.backend
        if m.role is Role.HOLD:  # the robot is held until its hard reset is done
            self.obs, self.info = b.reset_robot()
            bridge = m.hard_reset_done(self.obs)
            if bridge is not None:
                self._store(bridge)
            self._begin_phase()
            return
        role = m.role
        action = self._act(role)
        if role is Role.FORWARD and m.abort_check_needed(bool(self.info.get("in_reset_set"))):
            verdict = m.judge(b.score(self.obs, action), retried=False, action=action)
            if verdict is Verdict.RETRY:
                noise = self.rng.normal(0.0, self.run.abort_noise_std, self.act_dim)
                action = np.clip(action + noise, -1.0, 1.0).astype(np.float32)
                verdict = m.judge(b.score(self.obs, action), retried=True, action=action)
            if verdict is Verdict.ABORT:  # not executed; RESET takes over from this state
                self._end_phase("abort")
                self._begin_phase()
                return
        executed = b.step_robot(action)
        if executed is None:  # held by the operator: this decision is dropped, nothing moved
            return
        next_obs, reward, terminated, info = executed
        self.info = info
        violation = bool(terminated)  # the charging bay terminates on violations only
        in_t = bool(info.get("in_reset_set", False))
        lnt_reward = None if self._lnt_reward is None else self._lnt_reward(violation, info)
        if self.phase is not None and "pose" in info:
            self.phase.poses.append([float(v) for v in np.asarray(info["pose"])[:2]])
        out = m.step(
            StepEvent(self.obs, action, reward, next_obs, violation, in_t, info, lnt_reward)
        )
        for transition in out.transitions:
            self._store(transition)
        c = m.counters
        b.learn(out.trains, c.forward_steps if out.trains is Role.FORWARD else c.reset_steps)
        self.obs = next_obs
        if out.role is not role:
            end = "soft_reset" if role is Role.RESET else "step_limit"
            self._end_phase(out.hard_reset.value if out.hard_reset else end)
            if out.role is not Role.HOLD:
                self._begin_phase()

    def _act(self, role: Role) -> np.ndarray:
        if role is Role.FORWARD and self.machine.counters.forward_steps < self.forward_warmup:
            return self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        return self.backend.act(role, self.obs)  # the reset agent acts with its policy at once

    def _store(self, t: Transition) -> None:
        self.backend.store(t, float(self.info.get("cost", 0.0)))

    def _begin_phase(self) -> None:
        self.phase = Phase(self.machine.role.value, float(self.info.get("bay_x", 0.0)))
        if "pose" in self.info:
            self.phase.poses.append([float(v) for v in np.asarray(self.info["pose"])[:2]])

    def _end_phase(self, end: str) -> None:
        if self.phase is not None and self.phase.role in self.trajectories:
            self.phase.end = end
            self.trajectories[self.phase.role].append(dataclasses.asdict(self.phase))
        self.phase = None

    # --- state as plain data (both wirings' checkpoints; no pickle) ----------------------------
    def state_dict(self) -> dict[str, Any]:
        """The machine, the generator, the observation and info, the phase in progress and the
        kept trajectories, copied: the loop may go on while it is written (the supervisor's
        snapshots are written by a thread)."""
        return {
            "machine": self.machine.state_dict(),  # fresh containers; items never change
            "rng": self.rng.bit_generator.state,
            "obs": np.array(self.obs),
            "info": copy.deepcopy(self.info),
            "phase": None if self.phase is None else _pack_phase(dataclasses.asdict(self.phase)),
            "trajectories": {r: self._packer.pack(d) for r, d in self.trajectories.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Put a `state_dict` back into a loop built with the same run configuration."""
        self.machine.load_state_dict(state["machine"])
        self.rng.bit_generator.state = state["rng"]
        self.obs, self.info = np.array(state["obs"], np.float32), dict(state["info"])
        self.phase = None if state["phase"] is None else _unpack_phase(state["phase"])
        for role, phases in state["trajectories"].items():
            self.trajectories[role].clear()
            self.trajectories[role].extend(dataclasses.asdict(_unpack_phase(p)) for p in phases)


class _Packer:
    """Finished phases never change: each is packed (its poses as one array) once, not at every
    snapshot (100 kept trajectories of ~300 poses: a walk the control thread must not repeat)."""

    def __init__(self) -> None:
        self._packed: dict[int, tuple[dict, dict]] = {}

    def pack(self, phases: Any) -> list[dict]:
        out, keep = [], {}
        for p in phases:
            hit = self._packed.get(id(p))
            packed = hit[1] if hit is not None and hit[0] is p else _pack_phase(p)
            keep[id(p)] = (p, packed)
            out.append(packed)
        self._packed.update(keep)
        if len(self._packed) > 4 * len(keep) + 16:
            self._packed = keep
        return out


def _pack_phase(p: dict[str, Any]) -> dict[str, Any]:
    return {**p, "poses": np.array(p["poses"], np.float64).reshape(-1, 2)}


def _unpack_phase(p: dict[str, Any]) -> Phase:
    poses = [[float(x), float(y)] for x, y in np.asarray(p["poses"]).reshape(-1, 2)]
    return Phase(p["role"], float(p["bay_x"]), poses, p["end"])
