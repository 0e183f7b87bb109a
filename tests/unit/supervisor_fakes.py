"""In-process fakes of the bus, robot, actors and learners for the supervisor's unit tests."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from services.supervisor.peers import Peers, required_services
from shared.srrl import Role, Transition
from shared.transport.keys import Keys
from shared.transport.messages import (
    ActReply,
    ActRequest,
    Command,
    Heartbeat,
    LearnerAck,
    Observation,
    ScoreReply,
    ScoreRequest,
    Transitions,
    TransitionsBatch,
    decode,
    encode,
)

ROBOT = "r0"
KEYS = Keys(ROBOT)


class FakePublisher:
    """Records every payload; `matching` says whether a subscriber is there."""

    def __init__(self, key: str, kind: str, matching: bool = True):
        self.key, self.kind, self.matching = key, kind, matching
        self.sent: list[bytes] = []
        self.waited: list[tuple[float, Any]] = []  # wait_matching's (timeout, stop)
        self.on_put: Callable[[bytes], None] | None = None
        self.fail = False

    def put(self, payload: bytes) -> None:
        if self.fail:
            raise RuntimeError("the session is closed")
        self.sent.append(payload)
        if self.on_put is not None:
            self.on_put(payload)

    def wait_matching(self, timeout: float, stop: Any = None) -> bool:
        self.waited.append((timeout, stop))
        return self.matching


class FakePending:
    """A query in flight: `answer` (bytes or None) once `ready` is set (at once without one);
    while not ready it polls `stop` and `give_up` as the bus's Pending does, and gives None."""

    def __init__(self, answer: bytes | None = None, ready: threading.Event | None = None):
        self.answer, self.ready = answer, ready
        self.waits: list[tuple[Any, Any]] = []

    def wait(self, stop: Any = None, give_up: Callable[[], bool] | None = None) -> bytes | None:
        self.waits.append((stop, give_up))
        while self.ready is not None and not self.ready.is_set():
            if (stop is not None and stop.is_set()) or (give_up is not None and give_up()):
                return None
            time.sleep(0.005)
        return self.answer


NEVER = threading.Event()  # a `ready` that never comes: the pending waits for stop or give_up


class FakeBus:
    """The Bus API the supervisor's components use. `answer[key]` is called with each query's
    payload and gives a FakePending, bytes or None; `asked` records (key, payload, timeout)."""

    def __init__(self) -> None:
        self.pubs: dict[str, FakePublisher] = {}
        self.inboxes: dict[str, list[queue.Queue]] = {}
        self.answer: dict[str, Callable[[bytes], Any]] = {}
        self.asked: list[tuple[str, bytes, float]] = []
        self.matching: dict[str, bool] = {}  # a publisher's `matching` at its creation
        self.on_put: dict[str, Callable[[bytes], None]] = {}  # what a put on a key sets off

    def publisher(self, key: str, kind: str = "data") -> FakePublisher:
        pub = FakePublisher(key, kind, self.matching.get(key, True))
        pub.on_put = self.on_put.get(key)
        self.pubs[key] = pub
        return pub

    def subscribe(self, key: str, inbox=None, tag=None, control: bool = False) -> queue.Queue:
        inbox = queue.Queue() if inbox is None else inbox
        self.inboxes.setdefault(key, []).append(inbox)
        return inbox

    def deliver(self, key: str, payload: bytes, tag: Any = None) -> None:
        for inbox in self.inboxes.get(key, []):
            inbox.put((tag, key, payload))

    def ask(self, key: str, payload: bytes, timeout: float) -> FakePending:
        self.asked.append((key, payload, timeout))
        out = self.answer[key](payload) if key in self.answer else None
        return out if isinstance(out, FakePending) else FakePending(out)

    def request(self, key: str, payload: bytes, timeout: float, stop: Any = None) -> Any:
        return self.ask(key, payload, timeout).wait(stop)

    def asked_on(self, key: str) -> list[bytes]:
        return [payload for k, payload, _ in self.asked if k == key]

    def asked_seqs(self, key: str) -> list[int]:
        """The seqs of the Transitions queries on `key`, in the order they were asked."""
        return [decode(raw, Transitions).seq for raw in self.asked_on(key)]


# --- messages ------------------------------------------------------------------------------------
def obs_bytes(seq: int, kind: str = "step", robot: str = ROBOT, **fields: Any) -> bytes:
    fields.setdefault("obs", np.full(3, float(seq), np.float32))
    fields.setdefault("reward", 0.0)
    fields.setdefault("terminated", False)
    fields.setdefault("info", {})
    return encode(Observation(robot=robot, seq=seq, kind=kind, **fields))


def ack_bytes(role: str, seq: int, version: int = 0, robot: str = ROBOT, **fields: Any) -> bytes:
    fields.setdefault("updates", version)
    fields.setdefault("replay_size", seq)
    msg = LearnerAck(robot=robot, seq=seq, role=role, weights_version=version, **fields)
    return encode(msg)


def act_reply(seq: int, action: Any, version: int = 0, robot: str = ROBOT, **f: Any) -> bytes:
    action = None if action is None else np.asarray(action, np.float32)
    return encode(ActReply(robot=robot, seq=seq, action=action, version=version, **f))


def score_reply(seq: int, score: float | None, version: int = 0, **fields: Any) -> bytes:
    return encode(ScoreReply(robot=ROBOT, seq=seq, score=score, version=version, **fields))


def row(role: str = "forward", i: int = 0) -> Transition:
    """A transition row whose values tell `i` apart."""
    o = np.full(3, float(i), np.float32)
    return Transition(Role(role), o, np.full(2, 0.5, np.float32), 0.25 * i, o + 1, False)


def commands(pub: FakePublisher) -> list[Command]:
    return [decode(raw, Command) for raw in pub.sent]


def seqs(pub: FakePublisher) -> list[int]:
    """The transitions seqs published, in order (a TransitionsBatch counts as its items)."""
    out = []
    for raw in pub.sent:
        msg = decode(raw, Transitions, TransitionsBatch)
        if isinstance(msg, TransitionsBatch):
            items = [decode(msg.items[k], Transitions) for k in sorted(msg.items, key=int)]
            assert [t.seq for t in items] == sorted(map(int, msg.items)) and items[0].seq == msg.seq
            out += [t.seq for t in items]
        else:
            out.append(msg.seq)
    return out


# --- processes ----------------------------------------------------------------------------------
def beat(peers: Peers, name: str, pid: int = 100, **stats: Any) -> None:
    """A heartbeat of `name` (stats: last_seq, gap, checkpoint_seq, cmd_seq …). A learner's
    last_seq, gap and checkpoint_seq are of ROBOT's transitions: `last_seq/r0`, …"""
    if name.startswith("learner"):
        per_robot = ("last_seq", "gap", "checkpoint_seq")
        stats = {(f"{k}/{ROBOT}" if k in per_robot else k): v for k, v in stats.items()}
        stats.setdefault("updates", 0)
    msg = Heartbeat(robot=ROBOT, seq=1, service=name, pid=pid, config_digest="d", stats=stats)
    peers.on_heartbeat(msg)


def up(peers: Peers, name: str, pid: int = 100, **stats: Any) -> None:
    """`name` alive: its liveliness token and a fresh heartbeat."""
    peers.on_alive(name, True)
    beat(peers, name, pid, **stats)


def all_up(with_reset: bool = True) -> Peers:
    """Every process of the run alive. Its clock stands still: a heartbeat never goes stale on
    a loaded machine; who is gone is told by liveliness (`on_alive(name, False)`)."""
    names = required_services(ROBOT, with_reset)
    peers = Peers(names, "d", clock=lambda: 0.0)
    for i, name in enumerate(names):
        up(peers, name, pid=100 + i)
    return peers


def wait_for(cond: Callable[[], bool], timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.005)


class FakeRobot:
    """The robot's driver: answers every command on the bus with its Observation at once
    (`silent`: that many commands go unanswered; `violate_at`: steps that terminate)."""

    def __init__(self, bus: FakeBus, keys: Keys = KEYS, violate_at: set[int] = frozenset()):
        self.bus, self.keys, self.violate_at = bus, keys, set(violate_at)
        self.silent, self.steps, self.deadman = 0, 0, 0
        self.held_obs = np.array([9.0, 9.0, 9.0], np.float32)
        self.received: list[Command] = []
        bus.on_put[keys.cmd()] = self.on_command

    @property
    def kinds(self) -> list[str]:
        return [c.kind for c in list(self.received)]

    def on_command(self, raw: bytes) -> None:
        cmd = decode(raw, Command)
        self.received.append(cmd)
        if self.silent > 0:
            self.silent -= 1
            return
        fields: dict[str, Any] = {"deadman": self.deadman, "info": {"in_reset_set": False}}
        if cmd.kind == "step":
            self.steps += 1
            fields["terminated"] = self.steps in self.violate_at
        elif cmd.kind == "hold":
            fields["obs"] = self.held_obs
        self.bus.deliver(self.keys.obs(), obs_bytes(cmd.seq, cmd.kind, **fields))


class FakeActors:
    """Both actors: an action (or score) for every request, with the weights asked for."""

    def __init__(self, bus: FakeBus, keys: Keys = KEYS, action=(0.25, -0.5)):
        self.action = np.asarray(action, np.float32)
        self.requests: list[ActRequest] = []
        self.answers: Callable[[ActRequest], bool] = lambda req: True  # False: no answer
        for role in ("forward", "reset"):
            bus.answer[keys.act(role)] = self.act
        bus.answer[keys.score()] = self.score

    def act(self, raw: bytes) -> bytes | None:
        req = decode(raw, ActRequest)
        self.requests.append(req)
        if not self.answers(req):
            return None
        return act_reply(req.seq, self.action, req.min_version)

    def score(self, raw: bytes) -> bytes:
        req = decode(raw, ScoreRequest)
        return score_reply(req.seq, 1.0, req.min_version)


class FakeLearners:
    """Both learners for lockstep: every Transitions query is acked at once, the weights
    version one more per trained message."""

    def __init__(self, bus: FakeBus, keys: Keys = KEYS):
        self.received: dict[str, list[int]] = {"forward": [], "reset": []}
        self.version = {"forward": 0, "reset": 0}
        for role in ("forward", "reset"):
            bus.answer[keys.transitions(role)] = lambda raw, r=role: self.ack(r, raw)

    def ack(self, role: str, raw: bytes) -> bytes:
        msg = decode(raw, Transitions)
        self.received[role].append(msg.seq)
        self.version[role] += int(msg.train)
        return ack_bytes(role, msg.seq, self.version[role], last_seq=msg.seq)


class FakeWatch:
    def __init__(self) -> None:
        self.calls: list[str] = []

    def commanded(self) -> None:
        self.calls.append("commanded")

    def driving(self) -> None:
        self.calls.append("driving")
