"""Scripted walks through every edge of Fig. 1 on the SRRL state machine (shared/srrl)."""

from __future__ import annotations

import numpy as np
import pytest
from machine_rig import F, H, R, Rig, armed

from shared.srrl import (
    HardResetCause,
    MachineConfig,
    SRRLMachine,
    StepEvent,
    Transition,
    Verdict,
)


def test_start_is_forward_and_not_a_hard_reset():
    m = SRRLMachine(MachineConfig())
    assert m.role is H
    with pytest.raises(RuntimeError, match="must not move"):
        m.step(StepEvent("s", "a", 0.0, "s1", False, False))
    m.start("s0")
    assert (m.role, m.obs, m.counters.hard_resets, m.counters.log) == (F, "s0", 0, [])
    with pytest.raises(RuntimeError, match="twice"):
        m.start("s0")
    with pytest.raises(RuntimeError, match="none was requested"):
        m.hard_reset_done("rho")


def test_forward_limit_requests_soft_reset_then_reset_reaches_T():
    rig = Rig(forward_step_limit=3)
    outs = rig.steps(3, reward=2.0, info={"delta_x": 0.5, "delta_v": 0.1, "other": 9})
    assert [o.role for o in outs] == [F, F, R]
    assert all(o.trains is F and o.hard_reset is None for o in outs)
    k = rig.m.counters
    assert (k.forward_episodes, k.forward_returns, k.resets_requested) == (1, [6.0], 1)
    assert k.forward_final_deviations == [{"delta_x": 0.5, "delta_v": 0.1}]
    assert rig.m.obs == "s3" and rig.m.episode_steps == 0
    outs = [rig.step(), rig.step(in_t=True)]
    assert [o.role for o in outs] == [R, F] and all(o.trains is R for o in outs)
    assert len(outs[1].transitions) == 1  # no abort pending: no bridging row
    assert rig.m.obs == "s5"  # FORWARD resumes where the reset agent ended (Fig. 1 caption)
    assert (k.soft_reset_successes, k.soft_reset_share_last100) == (1, 1.0)
    assert rig.kinds() == ["forward_limit", "soft_reset"]
    assert [t.action for t in rig.buffers[F]] == ["a1", "a2", "a3"]
    assert [t.action for t in rig.buffers[R]] == ["a4", "a5"]
    # §4.3: reaching T is not terminal, and nothing but a violation is.
    assert not any(t.done for b in rig.buffers.values() for t in b)


def test_reaching_T_at_the_reset_limit_is_a_success():
    rig = Rig(forward_step_limit=1, reset_step_limit=2)
    rig.steps(2)
    out = rig.step(in_t=True)
    assert (out.role, out.hard_reset, rig.m.counters.hard_resets) == (F, None, 0)


def test_reset_timeout_is_a_hard_reset():
    rig = Rig(forward_step_limit=1, reset_step_limit=2)
    rig.step()
    outs = rig.steps(2)
    assert [o.hard_reset for o in outs] == [None, HardResetCause.RESET_TIMEOUT]
    assert rig.roles == [F, R, R, H]
    assert rig.hard_reset() is None and rig.m.role is F and rig.m.obs == "rho1"
    k = rig.m.counters
    assert (k.hard_resets, k.hard_resets_by_cause["reset_timeout"], k.reset_violations) == (1, 1, 0)
    assert (k.soft_reset_share_last100, k.resets_requested) == (0.0, 1)
    assert rig.kinds() == ["forward_limit", "hard_reset", "hard_reset_done"]
    assert k.log[1] == ("hard_reset", "reset_timeout", 3)


def test_reset_violation_is_a_hard_reset_and_beats_reaching_T():
    rig = Rig(forward_step_limit=1)
    rig.step()
    out = rig.step(violation=True, in_t=True)
    assert (out.role, out.hard_reset, out.trains) == (H, HardResetCause.RESET_VIOLATION, R)
    assert out.transitions[0].done and out.transitions[0].role is R
    k = rig.m.counters
    assert (k.reset_violations, k.forward_violations, k.soft_reset_successes) == (1, 0, 0)


def test_forward_violation_holds_the_robot_until_the_hard_reset_is_done():
    rig = Rig()
    rig.step()
    out = rig.step(violation=True, reward=-5.0, info={"delta_theta": 0.25})
    assert (out.role, out.hard_reset, out.trains) == (H, HardResetCause.FORWARD_VIOLATION, F)
    assert out.transitions == (Transition(F, "s1", "a2", -5.0, "s2", True),)
    assert not rig.m.abort_check_needed(False)
    with pytest.raises(RuntimeError, match="must not move"):
        rig.step()
    with pytest.raises(RuntimeError, match="judge"):
        rig.m.judge(0.0, retried=False, action="a")
    assert rig.n == 3 and rig.m.counters.forward_steps == 2  # the refused step changed nothing
    assert rig.hard_reset() is None and rig.m.role is F and rig.m.episode_steps == 0
    k = rig.m.counters
    assert (k.forward_violations, k.forward_returns, k.resets_requested) == (1, [-4.0], 0)
    assert k.forward_final_deviations == [{"delta_theta": 0.25}]
    assert k.steps_per_hard_reset == 2.0


def test_abort_after_failed_retry_then_soft_success_bridges_to_forward():
    rig = armed()
    k = rig.m.counters
    assert rig.abort() is Verdict.ABORT
    assert (rig.m.role, rig.m.obs, k.rejected_actions, k.resets_requested) == (R, "s6", 1, 2)
    assert k.forward_returns == [3.0, 1.0] and ("abort", 6) in k.log
    assert not rig.m.abort_check_needed(False)  # RESET acts now
    rig.step(reward=0.5)
    out = rig.step(in_t=True, reward=-0.25)
    assert out.role is F and out.trains is R
    bridge = Transition(F, "s6", "noisy", -0.25, "s8", False)  # the step's reward, as the code
    assert out.transitions == (Transition(R, "s7", "a8", -0.25, "s8", False), bridge)
    assert rig.buffers[F][-1] == bridge and rig.m.obs == "s8"
    assert rig.kinds() == ["forward_limit", "soft_reset", "abort", "soft_reset"]
    assert rig.m.episode_steps == 0  # a fresh forward episode: no abort check yet
    assert not rig.m.abort_check_needed(False)


@pytest.mark.parametrize("violation", [False, True])
def test_abort_then_hard_reset_bridges_to_rho0(violation):
    rig = armed(reset_step_limit=2)
    assert rig.abort() is Verdict.ABORT
    rig.step()
    out = rig.step(violation=violation, reward=7.0)
    expected = HardResetCause.RESET_VIOLATION if violation else HardResetCause.RESET_TIMEOUT
    assert (out.role, out.hard_reset, len(out.transitions)) == (H, expected, 1)
    assert rig.hard_reset() == Transition(F, "s6", "noisy", 7.0, "rho1", False)
    assert rig.m.role is F
    rig.step(violation=True)
    assert rig.hard_reset() is None  # emitted once only
    assert sum(t.action == "noisy" for t in rig.buffers[F]) == 1


def test_noisy_retry_that_passes_is_executed():
    rig = armed()
    assert rig.abort(second=0.1) is Verdict.EXECUTE  # ≥ Q_min executes
    out = rig.step(action="noisy")
    assert out.transitions[0].action == "noisy" and out.role is F
    assert (rig.m.counters.rejected_actions, "abort" in rig.kinds()) == (0, False)


def test_score_at_threshold_executes_without_retry():
    rig = armed()
    assert rig.m.abort_check_needed(False)
    assert rig.m.judge(np.float32(0.5), retried=False, action="x") is Verdict.EXECUTE
    with pytest.raises(RuntimeError, match="abort_check_needed"):
        rig.m.judge(0.5, retried=False, action="x")  # the check was consumed


def test_abort_check_preconditions():
    rig = armed(abort_min_forward_steps=2)  # one forward step so far: too few
    assert not rig.m.abort_check_needed(False)
    rig.step()
    assert rig.m.abort_check_needed(False)  # ≥ 2 forward steps, ≥ 2 reset steps, outside T
    assert not rig.m.abort_check_needed(True)  # inside T
    assert not armed(abort_min_reset_steps=3).m.abort_check_needed(False)  # 2 reset steps
    assert not armed(early_abort=False).m.abort_check_needed(False)
    rig = Rig(forward_step_limit=1, abort_min_reset_steps=0, abort_min_forward_steps=0)
    assert rig.m.abort_check_needed(False)  # 0 ≥ 0 everywhere
    assert rig.m.judge(0.9, retried=False, action="a1") is Verdict.EXECUTE
    rig.step()
    assert rig.m.role is R and not rig.m.abort_check_needed(False)  # only FORWARD is screened


def test_judge_and_step_refuse_out_of_order_calls():
    rig = armed()
    with pytest.raises(RuntimeError, match="abort_check_needed"):
        rig.m.judge(0.0, retried=False, action="a")
    assert rig.m.abort_check_needed(False)
    with pytest.raises(RuntimeError, match="only after RETRY"):
        rig.m.judge(0.0, retried=True, action="a")
    with pytest.raises(RuntimeError, match="judge it"):
        rig.step()  # an unscreened action must not run
    with pytest.raises(ValueError, match="nan"):
        rig.m.judge(float("nan"), retried=False, action="a")
    with pytest.raises(TypeError, match=r"StepEvent\.violation"):
        Rig().step(violation=None)
    with pytest.raises(ValueError, match="inf"):
        Rig().step(reward=float("inf"))
