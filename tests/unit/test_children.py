"""`srrl up`'s children (shared/cli/children.py): restarted with a backoff when they die, not
when they refuse their flags (exit 2) or fail at start the same way again and again."""

from __future__ import annotations

import sys
import time

import pytest

from shared.cli import children as kids
from shared.cli.children import Children


def py(code: str) -> list[str]:
    return [sys.executable, "-c", code]


@pytest.fixture(autouse=True)
def quick(monkeypatch):
    """Backoffs of 0.05, 0.1, 0.2 … s (srrl up's: 1, 2, 4 … s): the same decisions, sooner."""
    monkeypatch.setattr(kids, "BACKOFF_S", 0.05)


def until_given_up(c: Children, max_restarts: int = 10, seconds: float = 20.0) -> float:
    """Call restart_or_give_up as `srrl up` does until it gives up; the time that took."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if not c.restart_or_give_up(c.dead(), max_restarts):
            return time.monotonic() - t0
        time.sleep(0.05)
    raise AssertionError(f"still restarting after {seconds} s: {c.restarts}")


@pytest.mark.timeout(60)
def test_a_child_failing_alike_at_start_is_given_up_after_three(tmp_path, caplog):
    c = Children(tmp_path)
    c.start("sim-r0", py("raise TypeError('unexpected keyword argument step_limit')"))
    took = until_given_up(c)
    assert c.restarts["sim-r0"] == kids.SAME_EARLY - 1 and took < 5
    assert "failed 3 times in a row" in caplog.text and "step_limit" in caplog.text
    c.stop()


@pytest.mark.timeout(60)
def test_refused_flags_are_not_restarted_and_other_failures_are(tmp_path, caplog):
    c = Children(tmp_path)
    c.start("learner-forward", py("import sys; sys.exit(2)"))
    assert until_given_up(c) < 3 and c.restarts.get("learner-forward", 0) == 0
    assert "refused to start" in caplog.text
    # failing differently each time (here: a counter in a file) is restarted up to the cap
    n = tmp_path / "n"
    code = (
        f"import pathlib; p = pathlib.Path({str(n)!r}); k = int(p.read_text() or 0) "
        "if p.exists() else 0; p.write_text(str(k + 1)); raise RuntimeError(f'k={k}')"
    )
    d = Children(tmp_path / "d")
    d.start("sim-r0", py(code))
    until_given_up(d, max_restarts=3)
    assert d.restarts["sim-r0"] == 3 and n.read_text() == "4"  # never 3 alike: the cap
    c.stop()
    d.stop()


@pytest.mark.timeout(60)
def test_a_killed_child_is_restarted(tmp_path):
    c = Children(tmp_path)
    c.start("actor-forward-r0", py("import time; time.sleep(60)"))
    c.procs["actor-forward-r0"].kill()  # a signal is never "failing at start"
    for _ in range(kids.SAME_EARLY):
        c.procs["actor-forward-r0"].wait(5)
        deadline = time.monotonic() + 10
        while "actor-forward-r0" in c.due or c.procs["actor-forward-r0"].poll() is not None:
            assert c.restart_or_give_up(c.dead(), 10) and time.monotonic() < deadline
            time.sleep(0.05)
        c.procs["actor-forward-r0"].kill()
    assert c.restarts["actor-forward-r0"] == kids.SAME_EARLY
    c.stop()


@pytest.mark.timeout(60)
def test_logged_errors_alike_but_for_their_time_are_alike(tmp_path, caplog):
    c = Children(tmp_path)
    log_line = (
        "import logging, sys; logging.basicConfig(format='%(asctime)s %(levelname)s x: "
        "%(message)s'); logging.error('bad setting'); sys.exit(1)"
    )
    c.start("sim-r0", py(log_line))
    until_given_up(c)
    assert c.restarts["sim-r0"] == kids.SAME_EARLY - 1 and "bad setting" in caplog.text
    c.stop()


@pytest.mark.timeout(60)
def test_a_child_whose_router_is_not_up_yet_is_restarted_until_the_cap(tmp_path):
    """Exit 75 (TRY_AGAIN, what a service says when its router is not there yet: the other
    host starts later) is never a failure alike: restarted up to --max-restarts, as before."""
    from shared.runtime.service import TRY_AGAIN

    assert kids.TRY_AGAIN == TRY_AGAIN
    c = Children(tmp_path)
    c.start("sim-r0", py(f"print('cannot reach tcp/gpu:7447'); raise SystemExit({TRY_AGAIN})"))
    until_given_up(c, max_restarts=kids.SAME_EARLY)  # one more than "alike" would allow
    assert c.restarts["sim-r0"] == kids.SAME_EARLY
    c.stop()


@pytest.mark.timeout(60)
def test_the_router_is_stopped_after_the_others_have_exited(tmp_path):
    """A client whose router went first hangs in its session's close (a `--side learner
    --listen` run's learners were SIGKILLed at the deadline): the router gets SIGTERM last."""
    events = tmp_path / "events"

    def child(name: str, linger: float) -> list[str]:
        say = f"open({str(events)!r}, 'a').write({name!r} + ' %s\\n' % w)"
        return py(
            "import signal, sys, time\n"
            f"def bye(*_):\n    w = 'term'; {say}; time.sleep({linger}); w = 'exit'; {say}\n"
            "    sys.exit(0)\n"
            "signal.signal(signal.SIGTERM, bye)\n"
            f"w = 'up'; {say}\n"
            "while True: time.sleep(0.05)"
        )

    c = Children(tmp_path / "logs")
    c.start("router", child("router", 0.0))
    c.start("learner-forward", child("learner", 0.5))
    deadline = time.monotonic() + 20
    while (events.read_text() if events.exists() else "").count(" up") < 2:
        assert time.monotonic() < deadline, "the children did not start"
        time.sleep(0.05)
    c.stop()
    lines = events.read_text().split()[4:]  # after the two "up"s
    order = [" ".join(p) for p in zip(lines[::2], lines[1::2], strict=True)]
    assert order == ["learner term", "learner exit", "router term", "router exit"], order
