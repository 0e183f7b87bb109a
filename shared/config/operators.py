"""The operator tokens: who may acknowledge a hard reset or resume a stopped robot. Read from
`--token-file` (lines `name:token`, or one bare token) and `SRRL_OPERATOR_TOKEN`, validated once —
by `srrl up` before it starts anything, and by the supervisor.

The rules both operator pages apply (training's, services/supervisor/web/; the evaluation's,
services/evaluator/web.py), free of the web stack: who is asking (`operator_of`, `caller_of`) and
what a Stop's body says (`stop_reason`: a Stop is never refused, whatever its body)."""

from __future__ import annotations

import hmac
import json
import os
from pathlib import Path

from .settings import ConfigError

TOKEN_ENV = "SRRL_OPERATOR_TOKEN"
MIN_TOKEN_LEN = 16
NEW_TOKEN = "python3 -c 'import secrets; print(secrets.token_urlsafe())'"


class Tokens:
    """name → token; `who(header)` compares a Bearer token to each in constant time."""

    def __init__(self, tokens: dict[str, str]):
        for name, token in tokens.items():
            if len(token) < MIN_TOKEN_LEN:
                raise ConfigError(
                    f"operator token {name!r} is too short: use at least {MIN_TOKEN_LEN} "
                    f"characters (e.g. `{NEW_TOKEN}`)"
                )
        self._tokens = dict(tokens)

    @classmethod
    def load(cls, token_file: Path | None) -> Tokens:
        """From --token-file (lines `name:token`, or one bare token) and/or SRRL_OPERATOR_TOKEN."""
        tokens: dict[str, str] = {}
        if token_file is not None:
            try:
                text = Path(token_file).read_text()
            except OSError as err:
                raise ConfigError(f"cannot read --token-file {token_file}: {err}") from None
            for n, line in enumerate(text.splitlines(), 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                name, sep, token = line.partition(":")
                name, token = (name.strip(), token.strip()) if sep else (f"token-{n}", name)
                if name in tokens:  # the audit log names who acked: one name, one person
                    raise ConfigError(f"--token-file {token_file}:{n}: {name!r} is named twice")
                if token in tokens.values():
                    raise ConfigError(
                        f"--token-file {token_file}:{n}: {name!r} has the token of "
                        f"{next(k for k, v in tokens.items() if v == token)!r}"
                    )
                tokens[name] = token
        if os.environ.get(TOKEN_ENV):
            tokens.setdefault("operator", os.environ[TOKEN_ENV])
        return cls(tokens)

    def __bool__(self) -> bool:
        return bool(self._tokens)

    def who(self, authorization: str | None) -> str | None:
        """The name of the token in an `Authorization: Bearer <token>` header, or None."""
        if not authorization or not authorization.startswith("Bearer "):
            return None
        given = authorization[len("Bearer ") :].strip().encode()
        found = None
        for name, token in self._tokens.items():  # no early exit: constant time over tokens
            if hmac.compare_digest(given, token.encode()):
                found = name
        return found


def operator_tokens(token_file: Path | None, auto_ack: bool) -> Tokens:
    """The run's tokens; ConfigError when one is too short, or when there is none and hard
    resets are not acknowledged automatically (simulation)."""
    tokens = Tokens.load(token_file)
    if not auto_ack and not tokens:
        raise ConfigError(
            f"no operator token: hard resets need one to be acknowledged. Set {TOKEN_ENV}=<secret> "
            f"({MIN_TOKEN_LEN}+ characters) or pass --token-file FILE (lines name:token); in "
            "simulation pass --auto-ack instead"
        )
    return tokens


class Refused(Exception):
    """No operator behind the request: `status` 401 (no Bearer token) or 403 (a wrong one)."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None


def operator_of(tokens: Tokens, authorization: str | None) -> str:
    """The operator's name behind an `Authorization: Bearer <token>` header, or Refused."""
    if not authorization or not authorization.startswith("Bearer "):
        raise Refused(401, "operator token required: Authorization: Bearer <token>")
    who = tokens.who(authorization)
    if who is None:
        raise Refused(403, "this token is not an operator token")
    return who


def caller_of(tokens: Tokens, authorization: str | None) -> str:
    """For what anyone may do (Stop): the operator's name if a valid token came, else anonymous."""
    return (tokens.who(authorization) if authorization else None) or "anonymous"


STOP_REASON = "stop requested"
MAX_REASON = 500
STOP_BODY = {  # a Stop's body in the pages' OpenAPI schema (FastAPI's route `openapi_extra`):
    # any body, as the route takes any (a schema narrower than that would be untrue)
    "requestBody": {"required": False, "content": {"application/json": {"schema": {
        "title": "StopIn", "example": {"reason": "a person in the corridor"},
        "description": f'Optional: {{"reason": "…"}}, 1–{MAX_REASON} characters. Never refused: '
        "any other body stops the robot too, and the answer's `note` says what was wrong.",
    }}}},
}  # fmt: skip


def stop_reason(body: bytes) -> tuple[str, str | None]:
    """A Stop's reason from its body (`{"reason": "…"}`, 1–500 characters, or none at all), and
    what was wrong with the body if anything. A Stop is never refused, so this never raises: a
    body it cannot read still stops the robot, with the default reason and a short note saying
    why the body was ignored."""
    try:
        return _read_stop(body)
    except Exception as err:  # any body at all: the robot is stopped regardless
        return STOP_REASON, f"the body cannot be read ({type(err).__name__}): ignored"


def _read_stop(body: bytes) -> tuple[str, str | None]:
    if not body.strip():
        return STOP_REASON, None
    try:
        given = json.loads(body)
    except (UnicodeDecodeError, ValueError, RecursionError):  # (nested ~1000 deep: RecursionError)
        return STOP_REASON, "the body cannot be read as JSON: ignored"
    if given is None:
        return STOP_REASON, None
    if not isinstance(given, dict):
        return STOP_REASON, 'the body is not a JSON object {"reason": "…"}: ignored'
    notes, reason = [], given.get("reason")
    if extra := sorted(repr(k) for k in given if k != "reason"):
        more = f" and {len(extra) - 3} more" if len(extra) > 3 else ""  # (a short note, any body)
        notes.append(f"unknown field(s) {', '.join(x[:40] for x in extra[:3])}{more} ignored")
    if reason is not None and not (isinstance(reason, str) and reason.strip() and _utf8(reason)):
        notes.append(f"reason must be a text of 1–{MAX_REASON} characters (valid Unicode): ignored")
        reason = None
    if reason is not None and len(reason) > MAX_REASON:
        notes.append(f"reason cut to its first {MAX_REASON} characters")
        reason = reason[:MAX_REASON]
    return reason or STOP_REASON, "; ".join(notes) or None


def _utf8(text: str) -> bool:
    """A lone surrogate ("\\ud800" in JSON) is valid JSON but no text: every answer and status
    page showing it would fail to encode."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True
