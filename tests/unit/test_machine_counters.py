"""The SRRL machine's counters (external mode, the soft-reset share, the snapshot) and its
config's refusals; the edges of Fig. 1 are test_machine.py's."""

from __future__ import annotations

import json

import pytest
from machine_rig import F, H, R, Rig, armed

from shared.srrl import (
    HardResetCause,
    MachineConfig,
    SRRLMachine,
    Verdict,
)


def test_external_mode_every_episode_end_is_a_hard_reset():
    rig = Rig(mode="external", forward_step_limit=2, abort_min_reset_steps=0)
    rig.step()
    assert not rig.m.abort_check_needed(False)
    out = rig.step(info={"delta_y": 0.3})
    assert (out.role, out.hard_reset) == (H, HardResetCause.EPISODE_END)
    rig.hard_reset()
    assert rig.step(violation=True).hard_reset is HardResetCause.FORWARD_VIOLATION
    k = rig.m.counters
    assert rig.roles == [F, F, H, F, H] and k.reset_steps == 0 and k.resets_requested == 0
    assert k.hard_resets_by_cause == {
        "forward_violation": 1,
        "reset_violation": 0,
        "reset_timeout": 0,
        "episode_end": 1,
    }
    assert k.forward_episodes == 2 and k.forward_final_deviations == [{"delta_y": 0.3}]
    assert k.soft_reset_share_last100 is None and k.steps_per_hard_reset == 1.5


def test_reset_role_stores_its_own_reward_and_trains_alone():
    rig = armed()
    assert rig.abort() is Verdict.ABORT
    out = rig.step(in_t=True, reward=1.5, reset_reward=-1.0)
    assert out.transitions[0].reward == -1.0 and out.transitions[1].reward == 1.5
    assert out.trains is R


def test_share_counts_the_last_100_finished_requested_resets():
    rig = Rig(forward_step_limit=1, reset_step_limit=1)
    rig.steps(2, in_t=True)  # forward limit, then one success
    for _ in range(100):
        rig.step()
        rig.step()  # timeout at once
        rig.hard_reset()
    k = rig.m.counters
    assert (k.soft_reset_successes, k.resets_requested, k.soft_reset_share_last100) == (1, 101, 0.0)
    rig.step()
    rig.step(in_t=True)
    assert k.soft_reset_share_last100 == 0.01
    snap = k.snapshot()
    json.dumps(snap, allow_nan=False)
    assert snap["hard_resets_reset_timeout"] == 100 and snap["executed_steps"] == 204
    assert snap["forward_return_mean_last100"] == 1.0 and snap["final_delta_x_last"] is None


@pytest.mark.parametrize(
    "bad",
    [
        {"forward_step_limit": 0},
        {"reset_step_limit": 2.5},
        {"abort_min_reset_steps": -1},
        {"abort_min_forward_steps": True},
        {"early_abort": 1},
        {"q_min": float("nan")},
        {"q_min": "0.1"},
        {"abort_noise_std": -0.1},
        {"mode": "lnt"},
    ],
)
def test_config_refuses_bad_values_by_name(bad):
    (name,) = bad
    with pytest.raises(ValueError, match=name):
        MachineConfig(**bad)
    with pytest.raises(TypeError, match="MachineConfig"):
        SRRLMachine(bad)
