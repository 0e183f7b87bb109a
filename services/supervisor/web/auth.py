"""Who is asking: the operator's name behind an `Authorization: Bearer <token>` header, or the
HTTP error that says why there is none (401 without a token, 403 for a wrong one). The rule is
shared/config/operators.py's, which the evaluation's page applies too; this is its HTTP face.

A run with no operator token at all (only allowed with --auto-ack: simulation) has nobody to
authenticate, so there what needs an operator — Resume — is open to anyone, as Stop always is;
otherwise a Stop pressed by anyone would hold the robot until Ctrl-C."""

from __future__ import annotations

from fastapi import HTTPException

from shared.config.operators import Refused, Tokens, caller_of, operator_of


def http_refusal(err: Refused) -> HTTPException:
    return HTTPException(err.status, str(err), headers=err.headers)


def operator_name(tokens: Tokens, authorization: str | None) -> str:
    try:
        return operator_of(tokens, authorization)
    except Refused as err:
        raise http_refusal(err) from None


def resumer_name(tokens: Tokens, auto_ack: bool, authorization: str | None) -> str:
    """For Resume: an operator's name; anyone's (as for Stop) in a run without tokens."""
    if anyone_resumes(tokens, auto_ack):
        return caller_of(tokens, authorization)
    return operator_name(tokens, authorization)


def anyone_resumes(tokens: Tokens, auto_ack: bool) -> bool:
    """No token to check (simulation, --auto-ack): Resume needs none, like Stop."""
    return auto_ack and not tokens
