"""The one checkpoint format of srrl: atomic, versioned, loaded without running any pickle code.
The services' learners and supervisor and the in-process trainers all write it.

    save(path, "learner", state)       # write tmp, fsync, rename, fsync the folder
    state = load(path, "learner")      # CheckpointError: missing, truncated, foreign, old format
    save_trainer(run_dir, step, state) # step_<N>.pt and latest.pt (a trainer's resume state)
    state, path = load_trainer(run_dir)  # latest.pt, else the newest whole step_<N>.pt

A file holds {"format": FORMAT, "version": VERSION, "kind": kind, "state": state}. A state with
tensors in it (a learner's, a trainer's) is written by `torch.save` and read by
`torch.load(weights_only=True)`: only tensors, numbers, strings, lists, tuples and dicts come
back (no class is ever constructed from the file); numpy arrays in it travel as tensors tagged
{"__ndarray__": tensor} and come back as arrays. A state without tensors (the supervisor's) is
written as msgpack (packed.py: numbers, strings, bytes, lists, tuples, arrays and dicts with
string or integer keys come back as they went in; anything else is refused when written), so
that its process never imports torch; `load` tells the two apart by the file's first bytes. A
crash or `kill -9` while writing leaves the previous file whole: the new one is complete on disk
before it replaces it. A full disk fails the write (OSError) and leaves the previous file too.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from . import packed
from .run_folder import LATEST, RunFolder

log = logging.getLogger(__name__)

FORMAT = "srrl-checkpoint"
VERSION = 1
_ND = "__ndarray__"


class CheckpointError(ValueError):
    """A checkpoint that must not be used (the message says why and which file)."""


class WrongKind(CheckpointError):
    """A whole, readable checkpoint of another kind (`kind`: what it holds)."""

    def __init__(self, message: str, kind: Any):
        super().__init__(message)
        self.kind = kind


_PLAIN = frozenset((int, float, str, bool, type(None)))


def _pack(value: Any) -> Any:
    """`value` as what `torch.load(weights_only=True)` reads back; TypeError for anything else
    (found when the file is written, not when a resume fails to read it)."""
    import torch  # (a state with tensors in it: torch is loaded already)

    if type(value) in _PLAIN or isinstance(value, torch.Tensor | bytes):
        return value
    if isinstance(value, np.ndarray):  # shared, not copied (the caller's state is its own),
        arr = np.ascontiguousarray(value)  # unless numpy cannot lend it (a decoded message's)
        return {_ND: torch.from_numpy(arr if arr.flags.writeable else arr.copy())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _pack(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        if all(type(v) in _PLAIN for v in value):  # nothing to convert: kept as it is (no
            return value  # copy, no garbage: the supervisor's snapshot writer runs every 100 steps)
        return type(value)(_pack(v) for v in value)
    raise TypeError(
        f"a checkpoint holds numbers, strings, arrays, tensors, lists, tuples and dicts; "
        f"got a {type(value).__module__}.{type(value).__qualname__}"
    )


def _unpack(value: Any) -> Any:
    import torch

    if isinstance(value, dict):
        if set(value) == {_ND} and isinstance(value[_ND], torch.Tensor):
            return value[_ND].numpy()
        return {k: _unpack(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_unpack(v) for v in value)
    return value


def save(path: Path, kind: str, state: dict[str, Any]) -> Path:
    """Write `state` to `path` atomically (tmp → fsync → rename → fsync the folder)."""
    body = {"format": FORMAT, "version": VERSION, "kind": kind, "state": state}
    try:
        data = packed.encode(body)
    except packed.HasTensor:
        return _atomic(Path(path), _torch_writer(path, {**body, "state": _pack(state)}))
    return _atomic(Path(path), lambda f: f.write(data))


def _torch_writer(path: Path, body: dict[str, Any]) -> Any:
    import torch

    def write(f: Any) -> None:
        try:
            torch.save(body, f)
        except RuntimeError as err:  # torch reports a failed write (ENOSPC) this way
            raise OSError(f"writing {path} failed: {str(err).splitlines()[0][:200]}") from None

    return write


def _atomic(path: Path, write: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk: no half file left beside the good one
        raise
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)  # the rename itself is durable
    finally:
        os.close(fd)
    return path


def load(path: Path, kind: str) -> dict[str, Any]:
    """The state saved by `save(path, kind, …)`; CheckpointError for anything else."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    with open(path, "rb") as f:
        in_msgpack = f.read(len(packed.MAGIC)) == packed.MAGIC
    try:
        body = packed.decode(path.read_bytes()) if in_msgpack else _torch_load(path)
    except Exception as err:  # truncated, garbage, a pickle with classes in it, ...
        raise CheckpointError(
            f"{path} is not a readable checkpoint (truncated or corrupt, or an older srrl's "
            "pickle, which is never unpickled): "
            f"{type(err).__name__}: {str(err).splitlines()[0][:200] if str(err) else ''}"
        ) from None
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an srrl checkpoint")
    if body.get("version") != VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format version {body.get('version')!r}; this srrl reads "
            f"version {VERSION} only (start a new run, or use the srrl that wrote it)"
        )
    if body.get("kind") != kind:
        raise WrongKind(
            f"{path} is a {body.get('kind')!r} checkpoint, not a {kind!r} one", body.get("kind")
        )
    if not isinstance(body.get("state"), dict):
        raise CheckpointError(f"{path} holds no state")
    return body["state"] if in_msgpack else _unpack(body["state"])


def _torch_load(path: Path) -> Any:
    import torch

    return torch.load(path, map_location="cpu", weights_only=True)


# --- the in-process trainers' checkpoints (`srrl train`, `srrl train --resume`) ------------------
TRAINER = "trainer"  # everything a resume needs: agents, replays, RNGs, the env's way here
AGENT_ONLY = "trainer-agent"  # {"step", "agent", "config"}: weights for evaluation
_AGENT_KEYS = ("step", "agent", "config")


def save_trainer(run_dir: Path, step: int, state: dict[str, Any]) -> Path:
    """step_<step>.pt ← the whole resume `state`, latest.pt ← a copy of it; the step files
    before it keep their agent alone from now on. So two whole copies of the newest state exist
    (a damaged latest.pt falls back to step_<step>.pt), and older steps cost their weights only:
    at the paper's sizes a whole state holds a ~0.7 GB replay buffer."""
    run = RunFolder(run_dir)
    older = [path for s, path in run.step_checkpoints() if s < step]
    path = save(run.step_checkpoint(step), TRAINER, {"step": step, **state})
    with open(path, "rb") as src:
        _atomic(run.latest, lambda f: shutil.copyfileobj(src, f, 1 << 20))
    whole = path.stat().st_size
    for old in older:
        if old.stat().st_size > whole // 2:  # still whole (a replay in it), not yet thinned
            _thin(old)
    return run.latest


def _thin(path: Path) -> None:
    try:
        state = load(path, TRAINER)
    except CheckpointError:
        return  # thinned already (or damaged: left as it is)
    save(path, AGENT_ONLY, {k: state[k] for k in _AGENT_KEYS if k in state})


def load_trainer(run_dir: Path) -> tuple[dict[str, Any], Path]:
    """The newest intact resume state: latest.pt or a whole step_<N>.pt, newest written first
    (a crash between a step file and its copy leaves latest.pt the older); each file that
    cannot be used is logged with the reason; CheckpointError when none is intact."""
    run = RunFolder(run_dir)
    files = [run.latest, *(path for _, path in run.step_checkpoints())]
    candidates = sorted((p for p in files if p.exists()), key=_written_at, reverse=True)
    reasons = []
    for path in candidates:
        try:
            return load(path, TRAINER), path
        except WrongKind as err:
            only = f"{path.name} holds the agent's weights only"
            reasons.append(only if err.kind == AGENT_ONLY else str(err))
        except CheckpointError as err:
            reasons.append(str(err))
            log.warning("%s: trying an older checkpoint", err)
    if not reasons:
        raise CheckpointError(f"nothing to resume in {run_dir}: {run.latest} does not exist")
    raise CheckpointError(f"no intact checkpoint to resume {run_dir} from: {'; '.join(reasons)}")


def _written_at(path: Path) -> tuple[int, bool]:
    return path.stat().st_mtime_ns, path.name == LATEST  # a tie: latest.pt first
