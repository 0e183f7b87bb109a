"""The messages the services exchange, as frozen dataclasses with their wire schema (each field's
kind, dtype and rank): declared once here, encoded and validated by `messages.encode`/`decode`.
Every message carries `robot` and `seq`; the SCHEMA_VERSION travels in each. Pure: no clock, no
socket.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from shared.transport.codec import MAX_MESSAGE_BYTES, MAX_SMALL_BYTES, Arr, Map, Num

SCHEMA_VERSION = 4  # 2: Transitions' per-row arrays travel as one block; 3: no `reply` field;
# 4: TransitionsBatch (realtime: the messages due together in one)


# --- the messages --------------------------------------------------------------------------------
class Message:
    """Base of every message: `robot` names the robot, `seq` orders messages of one stream."""

    TYPE: ClassVar[str]
    FIELDS: ClassVar[dict[str, Arr | Num | Map]]
    KEYS: ClassVar[frozenset[str]]  # the map keys of its wire form
    BLOCK: ClassVar[tuple[str, ...]] = ()  # fields sent together as one array (`_message`)
    MAX_BYTES: ClassVar[int] = MAX_SMALL_BYTES


def _message(
    type_name: str,
    max_bytes: int = MAX_SMALL_BYTES,
    block: tuple[str, ...] = (),
    **fields: Arr | Num | Map,
):
    """Declare a message class: `robot: str`, `seq: int` and the given fields, in that order.
    `block`: float32 fields with one row per item (rank 2, or rank 1: one column) that travel
    as one array, "block" (rows × the sum of their widths), with "widths": one buffer to copy
    and one finiteness pass instead of one per field (a Transitions message has six)."""

    def wrap(cls):
        cls.TYPE, cls.MAX_BYTES, cls.BLOCK = type_name, max_bytes, block
        cls.FIELDS = {"robot": Num(str), "seq": Num(int), **fields}
        for name in block:
            spec = cls.FIELDS[name]
            assert isinstance(spec, Arr) and spec.dtype == "float32" and spec.rank in (1, 2)
            assert spec.finite and not spec.optional, name
        cls.KEYS = (frozenset(cls.FIELDS) - set(block)) | {"v", "type"}
        if block:
            cls.KEYS |= {"block", "widths"}
        cls = dataclasses.dataclass(frozen=True, eq=False)(cls)
        REGISTRY[type_name] = cls
        return cls

    return wrap


REGISTRY: dict[str, type[Message]] = {}
_OBS = Arr("float32", 1)
_ACTION = Arr("float32", 1)


@_message(
    "command",
    kind=Num(str),
    action=Arr(optional=True),
    seed=Num(int, optional=True),
    n_examples=Num(int),
)
class Command(Message):
    """Supervisor → robot. kind: `start` (first reset, with `seed`; `n_examples` success
    examples wanted), `step` (execute `action` ∈ [−1, 1]^A once), `reset` (a hard reset was
    done: report the new state), `hold` (zero command: do not move)."""

    robot: str
    seq: int
    kind: str
    action: np.ndarray | None = None
    seed: int | None = None
    n_examples: int = 0

    KINDS: ClassVar[tuple[str, ...]] = ("start", "step", "reset", "hold")


@_message(
    "observation",
    MAX_MESSAGE_BYTES,
    kind=Num(str),
    obs=_OBS,
    reward=Num(float),
    terminated=Num(bool),
    info=Map(),
    examples=Arr("float32", 2, optional=True),
    deadman=Num(int),
)
class Observation(Message):
    """Robot → supervisor: the state after command `seq` (kind echoes the command's), the step's
    reward and termination, the `info` fields the machine needs (collision, in_reset_set, cost,
    pose, bay_x, delta_*), S* after a `start` that asked for it, and the robot's deadman count."""

    robot: str
    seq: int
    kind: str
    obs: np.ndarray
    reward: float
    terminated: bool
    info: dict[str, Any]
    examples: np.ndarray | None = None
    deadman: int = 0


@_message(
    "transitions",
    block=("obs", "action", "reward", "next_obs", "done", "cost"),
    obs=Arr(rank=2),
    action=Arr(rank=2),
    reward=Arr(),
    next_obs=Arr(rank=2),
    done=Arr(),
    cost=Arr(),
    policy_version=Arr("int64"),
    role=Num(str),
    train=Num(bool),
    role_steps=Num(int),
)
class Transitions(Message):
    """Supervisor → learner of `role`: rows to store in order (seq numbers the messages of one
    role), then, if `train`, the executed step's L updates; `role_steps` is the role's executed
    steps so far (its warm-up). Sent as a query (lockstep), it is answered with a `LearnerAck`
    after those updates; published (realtime), it is not answered."""

    robot: str
    seq: int
    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray
    cost: np.ndarray
    policy_version: np.ndarray
    role: str
    train: bool
    role_steps: int


@_message("turn", forward_version=Num(int), reset_version=Num(int), done=Num(bool))
class Turn(Message):
    """Supervisor → the fleet's other supervisors (lockstep): robot `robot` has executed `seq`
    steps, and after its last one the learners' weights were these versions (acked); `done`:
    it finished its run (the round goes on without it). The robots step in a fixed round-robin
    by these counts (services/supervisor/turns.py)."""

    robot: str
    seq: int
    forward_version: int
    reset_version: int
    done: bool = False


MAX_BATCH = 64  # Transitions messages in one TransitionsBatch


_BLOBS = Map(max_items=MAX_BATCH, blobs=True)


@_message("transitions_batch", MAX_MESSAGE_BYTES, role=Num(str), items=_BLOBS)
class TransitionsBatch(Message):
    """Supervisor → learner of `role` (realtime): several Transitions messages of one robot that
    were due together, each still the encoded message the outbox holds (`items`: str(seq) →
    its bytes; a resend keeps its seq). `seq` is the first one's. The learner decodes each
    item as a Transitions message of this robot and role, in seq order; a bad item is dropped
    and counted like any malformed message, the others are kept."""

    robot: str
    seq: int
    role: str
    items: dict[str, Any]


@_message("examples", MAX_MESSAGE_BYTES, observations=Arr(rank=2))
class Examples(Message):
    """Robot side → the reset learner: EBSAC's success examples S* (drawn by the robot)."""

    robot: str
    seq: int
    observations: np.ndarray


@_message(
    "learner_ack",
    role=Num(str),
    updates=Num(int),
    weights_version=Num(int),
    replay_size=Num(int),
    error=Num(str, optional=True),
    last_seq=Num(int, optional=True),
    checkpoint_seq=Num(int, optional=True),
)
class LearnerAck(Message):
    """Learner → supervisor: transitions (or examples) `seq` are stored and their updates done.
    `last_seq`: the newest transitions seq it holds from this robot; `checkpoint_seq`: the newest
    in its newest checkpoint (the supervisor's outbox may forget up to there). The error "gap"
    says `seq` does not follow `last_seq` (a restart from a checkpoint): resend from there."""

    robot: str
    seq: int
    role: str
    updates: int
    weights_version: int
    replay_size: int
    error: str | None = None
    last_seq: int | None = None
    checkpoint_seq: int | None = None


@_message(
    "weights",
    MAX_MESSAGE_BYTES,
    role=Num(str),
    version=Num(int),
    tensors=Map(Arr(rank=None), max_items=512),
    config_digest=Num(str),
    incarnation=Num(int),
)
class Weights(Message):
    """Learner → actors: what acting needs (policy; the reset role adds its target critics),
    `version` = the learner's update count when they were taken, `incarnation` = when that
    learner process started (ns): a learner restarted from an older checkpoint counts from a
    lower version, and its weights are still the newest (actors order by (incarnation, version))."""

    robot: str
    seq: int
    role: str
    version: int
    tensors: dict[str, np.ndarray]
    config_digest: str
    incarnation: int = 0


@_message("act_request", role=Num(str), obs=_OBS, min_version=Num(int))
class ActRequest(Message):
    """Supervisor → actor: an action for `obs`; wait (bounded) for weights ≥ `min_version`."""

    robot: str
    seq: int
    role: str
    obs: np.ndarray
    min_version: int = 0


@_message("act_reply", action=Arr(optional=True), version=Num(int), error=Num(str, optional=True))
class ActReply(Message):
    """Actor → supervisor: the action (None with `error`) and the weights version behind it."""

    robot: str
    seq: int
    action: np.ndarray | None
    version: int
    error: str | None = None


@_message("score_request", obs=_OBS, action=_ACTION, min_version=Num(int))
class ScoreRequest(Message):
    """Supervisor → reset actor: the early-abort score R(s, a) of Eq. 8."""

    robot: str
    seq: int
    obs: np.ndarray
    action: np.ndarray
    min_version: int = 0


@_message(
    "score_reply", score=Num(float, optional=True), version=Num(int), error=Num(str, optional=True)
)
class ScoreReply(Message):
    robot: str
    seq: int
    score: float | None
    version: int
    error: str | None = None


@_message("heartbeat", service=Num(str), pid=Num(int), config_digest=Num(str), stats=Map())
class Heartbeat(Message):
    """Every process, twice a second: it is alive *and* its loop turns (liveliness alone misses
    a stuck process). `stats` carries what /api/status shows of it."""

    robot: str
    seq: int
    service: str
    pid: int
    config_digest: str
    stats: dict[str, Any]
