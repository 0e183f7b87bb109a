"""Who is asking: the operator's name behind an `Authorization: Bearer <token>` header, or the
HTTP error that says why there is none (401 without a token, 403 for a wrong one)."""

from __future__ import annotations

from fastapi import HTTPException

from shared.config.operators import Tokens


def operator_name(tokens: Tokens, authorization: str | None) -> str:
    if not authorization or not authorization.startswith("Bearer "):
        raise HTTPException(
            401,
            "operator token required: Authorization: Bearer <token>",
            headers={"WWW-Authenticate": "Bearer"},
        )
    who = tokens.who(authorization)
    if who is None:
        raise HTTPException(403, "this token is not an operator token")
    return who


def caller_name(tokens: Tokens, authorization: str | None) -> str:
    """For what anyone may do (Stop): the operator's name if a valid token came, else anonymous."""
    return (tokens.who(authorization) if authorization else None) or "anonymous"
