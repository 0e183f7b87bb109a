"""Who is asking: the operator's name behind an `Authorization: Bearer <token>` header, or the
HTTP error that says why there is none (401 without a token, 403 for a wrong one).

A run with no operator token at all (only allowed with --auto-ack: simulation) has nobody to
authenticate, so there what needs an operator — Resume — is open to anyone, as Stop always is;
otherwise a Stop pressed by anyone would hold the robot until Ctrl-C."""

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


def resumer_name(tokens: Tokens, auto_ack: bool, authorization: str | None) -> str:
    """For Resume: an operator's name; anyone's (as for Stop) in a run without tokens."""
    if anyone_resumes(tokens, auto_ack):
        return caller_name(tokens, authorization)
    return operator_name(tokens, authorization)


def anyone_resumes(tokens: Tokens, auto_ack: bool) -> bool:
    """No token to check (simulation, --auto-ack): Resume needs none, like Stop."""
    return auto_ack and not tokens


def caller_name(tokens: Tokens, authorization: str | None) -> str:
    """For what anyone may do (Stop): the operator's name if a valid token came, else anonymous."""
    return (tokens.who(authorization) if authorization else None) or "anonymous"
