"""The SRRL state machine driven by a fake robot, for test_machine*.py: state s<n> after the n-th
executed step, action a<n>; `armed` has a reset agent with experience, back in FORWARD."""

from __future__ import annotations

from shared.srrl import (
    MachineConfig,
    Role,
    SRRLMachine,
    StepEvent,
    StepOutcome,
    Transition,
    Verdict,
)

F, R, H = Role.FORWARD, Role.RESET, Role.HOLD


class Rig:
    """A machine plus a fake robot: state s<n> after the n-th executed step, action a<n>."""

    def __init__(self, **config) -> None:
        self.m = SRRLMachine(MachineConfig(**config))
        self.n, self.h, self.obs = 0, 0, "s0"
        self.buffers: dict[Role, list[Transition]] = {F: [], R: []}
        self.roles = [F]
        self.m.start(self.obs)

    def step(self, violation=False, in_t=False, reward=1.0, info=None, **kw) -> StepOutcome:
        self.n += 1
        action, nxt = kw.pop("action", f"a{self.n}"), f"s{self.n}"
        event = StepEvent(self.obs, action, reward, nxt, violation, in_t, info, **kw)
        out = self.m.step(event)
        for t in out.transitions:
            self.buffers[t.role].append(t)
        self.obs = nxt
        self.roles.append(out.role)
        return out

    def steps(self, k: int, **kw) -> list[StepOutcome]:
        return [self.step(**kw) for _ in range(k)]

    def hard_reset(self) -> Transition | None:
        self.h += 1
        self.obs = f"rho{self.h}"
        bridge = self.m.hard_reset_done(self.obs)
        if bridge is not None:
            self.buffers[F].append(bridge)
        self.roles.append(self.m.role)
        return bridge

    def abort(self, first=0.05, second=0.02) -> Verdict:
        assert self.m.abort_check_needed(False)
        assert self.m.judge(first, retried=False, action="proposed") is Verdict.RETRY
        return self.m.judge(second, retried=True, action="noisy")

    def kinds(self) -> list[str]:
        return [e[0] for e in self.m.counters.log]


def armed(**kw) -> Rig:
    """A rig whose reset agent has 2 steps of experience and that is back in FORWARD."""
    cfg = dict(forward_step_limit=3, reset_step_limit=4, abort_min_reset_steps=2)
    rig = Rig(**{**cfg, "abort_min_forward_steps": 1, **kw})
    rig.steps(3)  # the forward limit → RESET
    rig.step()
    assert rig.step(in_t=True).role is F  # 2 reset steps, then T
    rig.step()  # one forward step in the new episode
    return rig
