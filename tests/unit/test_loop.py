"""The shared SRRL loop's gate, with a scripted backend: what the supervisor relies on."""

from __future__ import annotations

import numpy as np

from shared.srrl.config import SRRLRunConfig
from shared.srrl.events import Role
from shared.srrl.loop import SRRLLoop


class Scripted:
    """A robot that violates the constraint at chosen steps; records every call."""

    def __init__(self, violate_at: set[int]):
        self.calls: list[str] = []
        self.violate_at, self.n = violate_at, 0

    def reset_robot(self):
        self.calls.append("reset")
        return np.zeros(3, np.float32), {"in_reset_set": False}

    def step_robot(self, action):
        self.calls.append("step")
        self.n += 1
        return np.full(3, self.n, np.float32), 0.01, self.n in self.violate_at, {}

    def act(self, role, obs):
        self.calls.append(f"act:{role.value}")
        return np.array([5.0, -5.0], np.float32)  # whatever an actor sends

    def score(self, obs, action):
        self.calls.append("score")
        return 1.0

    def store(self, t, cost):
        self.calls.append(f"store:{t.role.value}")

    def learn(self, role, steps):
        self.calls.append(f"learn:{role.value}")

    def flush(self):
        self.calls.append("flush")


def make(violate_at: set[int], warmup: int = 0) -> tuple[SRRLLoop, Scripted]:
    run = SRRLRunConfig(steps=100, abort_min_reset_steps=10**6)
    backend = Scripted(violate_at)
    loop = SRRLLoop(run, 2, warmup, False, backend)
    loop.start(np.zeros(3, np.float32), {"in_reset_set": False})
    return loop, backend


def test_during_a_hard_reset_nothing_moves_and_no_actor_is_asked():
    loop, b = make({2})
    loop.step()
    loop.step()  # the violation: HOLD
    assert loop.machine.role is Role.HOLD
    b.calls.clear()
    loop.step()  # held: the only thing that happens is the hard reset being done
    assert b.calls == ["reset", "flush"]
    assert loop.machine.role is Role.FORWARD


def test_warm_up_actions_come_from_the_loop_not_the_actor():
    loop, b = make(set(), warmup=3)
    for _ in range(4):
        loop.step()
    acts = [c for c in b.calls if c.startswith("act")]
    assert acts == ["act:forward"]  # only the 4th step, after 3 warm-up steps
    assert b.calls.count("flush") == 4 and b.calls.count("step") == 4


def test_every_step_is_stored_then_learned_then_flushed():
    loop, b = make(set())
    loop.step()
    assert b.calls == ["act:forward", "step", "store:forward", "learn:forward", "flush"]
