"""What the fleet's gatherer takes from a robot's supervisor, checked once as it comes: the
fields of `/api/status` that the fleet page sums, compares and sorts, and the items of
`/api/hard-resets`. Whatever answers on a robot's port (a supervisor of another version, another
service, garbage) is then shown as that robot's error, never a 500 of the whole fleet's page.
Fields the fleet does not read pass as they came (extra="allow"); a NaN or an infinity is no
number here (the page's JSON could not carry it)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

STRICT = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)


class _Part(BaseModel):
    model_config = STRICT


class Counters(_Part):
    hard_resets: int = 0
    forward_return_mean_last100: float | None = None


class Sim(_Part):
    deadman: int = 0
    latency_ms_p50: float | None = None
    latency_ms_p99: float | None = None


class Dropped(_Part):
    total: int = 0


class HardReset(_Part):
    id: str = ""
    requested_at: float = 0.0


class RobotStatus(_Part):
    steps: int = Field(0, ge=0)
    max_steps: int | None = None
    mode: str = "unknown"
    held_reason: str | None = None
    hard_resets: int = 0
    deadman: int | None = None
    counters: Counters = Field(default_factory=Counters)
    sim: Sim = Field(default_factory=Sim)
    pending_hard_resets: list[HardReset] = Field(default_factory=list)
    stopped: dict[str, Any] | None = None
    resume_needs_token: bool = True
    services: dict[str, dict[str, Any]] = Field(default_factory=dict)
    learner: dict[str, Any] = Field(default_factory=dict)
    actors: dict[str, Any] = Field(default_factory=dict)
    dropped_messages: Dropped = Field(default_factory=Dropped)
    pacing: str | None = None
    config_digest: str | None = None


def status_error(answer: Any) -> str | None:
    """Why a robot's `/api/status` answer is not one the fleet may read; None if it is."""
    if not isinstance(answer, dict):
        return "its /api/status is not a JSON object"
    try:
        RobotStatus.model_validate(answer)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(x) for x in first["loc"])
        return f"a malformed /api/status ({where}: {first['msg']})"
    return None


def valid_hard_resets(answer: Any) -> list[dict[str, Any]]:
    """The items of a robot's `/api/hard-resets` that are hard resets (the rest left out)."""
    if not isinstance(answer, list):
        return []
    out = []
    for item in answer:
        try:
            HardReset.model_validate(item)
        except ValidationError:
            continue
        out.append(item)
    return out
