"""The supervisor's run from start to end, around the loop that service.py wires: wait until
every service is alive with this run's configuration, go on from a checkpoint, and at the end
(or a SIGTERM) hold the robot, write the state a restart goes on from, let the learners have the
last transitions, and write the summary."""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

from shared.srrl.loop import SRRLLoop
from shared.storage import checkpoint
from shared.storage.metrics import MetricsWriter, write_trajectories
from shared.storage.run_folder import RunFolder

from .backend import RemoteBackend
from .operator import Operator
from .peers import Peers
from .robot_link import Stopped
from .snapshot import Snapshots

log = logging.getLogger("srrl.supervisor")
DRAIN_S = 10.0
STOP_DRAIN_S = 2.0  # stopped mid-run: `srrl up` gives the supervisor 4 s before the learners


def finish(folder: RunFolder, loop: SRRLLoop, backend: RemoteBackend, peers: Peers,
           op: Operator, metrics: MetricsWriter, snaps: Snapshots, stop: Any) -> None:  # fmt: skip
    """The end of the run, or a SIGTERM: hold the robot, write the state a restart would go on
    from, let the learners have the last transitions, and write the summary."""
    robot, feed = backend.robot, backend.feed
    if not backend.lockstep and stop.is_set():  # the robot stops on purpose first (held, no
        robot.hold_now()  # deadman runs while the state is written)
    elif not backend.lockstep:
        robot.hold()
    snaps.now()
    if not stop.is_set() and backend.lockstep:
        feed.settle()  # the learners' last updates are done before the summary
    elif not stop.is_set():
        feed.drain(DRAIN_S)  # realtime: the learners hold the last transitions
    elif not backend.lockstep:
        feed.drain(STOP_DRAIN_S, stopping=True)
    write_trajectories(folder.root, loop.trajectories)
    o = op.snapshot()
    robot_steps = feed.executed_steps()
    summary = {
        "steps": loop.steps,
        # Executed by the robot, per the outbox; more than `steps` when the supervisor was
        # killed: the steps since its last checkpoint reached the learners but not the
        # counters (snapshot.py).
        "robot_steps": robot_steps,
        "uncounted_steps": robot_steps - loop.steps,
        "updates": peers.total_updates(),
        "held_s": o["held_s"],
        "stopped_s": o["stopped_s"],
        **loop.machine.counters.snapshot(),
        # Of `hard_resets`: still waiting for a person's ack (one the last step asked for
        # without --auto-ack, or a run stopped while held); the audit log lists them.
        "hard_resets_pending": len(o["pending_hard_resets"]),
    }
    metrics.write("operator", loop.steps, held_s=o["held_s"], stopped_s=o["stopped_s"])
    folder.summary.write_text(json.dumps(summary, indent=1))
    log.info(
        "done: %d steps, %d hard resets, %.1f s held for a human",
        *(loop.steps, loop.machine.counters.hard_resets, o["held_s"]),
    )


def wait_ready(peers: Peers, beat: Any, stop: threading.Event, timeout: float) -> None:
    """Until every required service is alive with this run's configuration (heartbeating
    meanwhile, so that `srrl up` and the page see the supervisor waiting)."""
    deadline, said = time.monotonic() + timeout, 0.0
    while not peers.ready():
        if peers.mismatched():
            raise ValueError(
                f"run configuration differs on {', '.join(peers.mismatched())}: start every "
                "process with the same --profile/--seed/--set/--pacing flags"
            )
        if stop.is_set():
            raise Stopped()
        if time.monotonic() > deadline:
            raise RuntimeError(f"services not alive after {timeout:.0f} s: {peers.missing()}")
        if time.monotonic() - said > 5.0:
            log.info("waiting for %s", ", ".join(peers.missing()))
            said = time.monotonic()
        beat.tick({"phase": "waiting for services"})
        time.sleep(0.05)


def load_snapshot(folder: RunFolder, robot: str, digest: str) -> dict[str, Any] | None:
    """The run folder's supervisor checkpoint (None: a new run); refused when it does not fit."""
    path = folder.supervisor_checkpoint(robot)
    if not path.exists():
        if folder.metrics.exists():
            raise ValueError(
                f"{folder.root} already holds a run but no supervisor checkpoint ({path}): pick "
                "another --out"
            )
        return None
    state = checkpoint.load(path, "supervisor")  # CheckpointError (a ValueError): exit 2
    if state.get("digest") != digest:
        raise ValueError(
            f"{path} belongs to a run of another configuration: start the supervisor with that "
            "run's flags, or pick another --out"
        )
    return state


def resume(backend: RemoteBackend, loop: SRRLLoop, state: dict, peers: Peers, stop: Any,
           examples: Any) -> Any:  # fmt: skip
    """Go on from a checkpoint: number commands after the robot's last one (its heartbeat says
    which), restore the loop, send S* again (a learner that holds it ignores it), and ask the
    robot where it is now — a sim restarted meanwhile is started again."""
    robot, sim = backend.robot, backend.robot.name
    while "cmd_seq" not in peers.stats(sim):
        if stop.wait(0.1):
            raise Stopped()
    backend.load_state_dict(state["backend"], int(peers.stats(sim)["cmd_seq"]))
    loop.load_state_dict(state)
    later = backend.feed.executed_steps() - loop.steps
    if later:
        log.warning(
            "%d steps executed after the checkpoint are in the outbox (the learners get them) "
            "but not in the counters: summary.json's uncounted_steps",
            later,
        )
    if examples is not None:
        backend.feed.send_examples(examples)
    return robot.restart() if robot.restarted() else robot.hold()
