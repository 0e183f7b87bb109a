"""The operator tokens: who may acknowledge a hard reset or resume a stopped robot. Read from
`--token-file` (lines `name:token`, or one bare token) and `SRRL_OPERATOR_TOKEN`, validated once —
by `srrl up` before it starts anything, and by the supervisor."""

from __future__ import annotations

import hmac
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
