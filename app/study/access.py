"""Who may call a study route, and how the study's errors become HTTP statuses.

Researcher routes require ``Authorization: Bearer <credential>`` (compared in constant time,
:func:`app.web.security.researcher_dependency`); participant routes the participant's token in
the ``X-Participant-Token`` header (from the link's fragment, which browsers never send, so it
never appears in access logs). Errors: 401 bad credential or token, 404 unknown thing, 409 out of
order or already done, 422 invalid input with ``detail[].loc`` naming the field — nothing is
stored on any error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import Header, HTTPException

from iagf.errors import IAGFError
from participants.questionnaires import QuestionnaireError
from participants.storage import Conflict, NotFound, ParticipantRow
from participants.study_service import StudyService


def unprocessable(field: str, msg: str) -> HTTPException:
    """A 422 whose ``detail[0].loc`` is ``["body", *field.split(".")]``."""
    return HTTPException(422, detail=[{"loc": ["body", *field.split(".")], "msg": msg, "type": "value_error"}])


def participant_dependency(service: StudyService) -> Callable[..., ParticipantRow]:
    """A FastAPI dependency: the participant whose token the request carries (401 otherwise)."""

    def participant(x_participant_token: str | None = Header(default=None)) -> ParticipantRow:
        try:
            return service.authenticate(x_participant_token or "")
        except NotFound:
            raise HTTPException(401, detail="unknown participant token") from None

    return participant


def guard(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` with the study's errors as HTTP errors (see the module)."""
    try:
        return fn(*args, **kwargs)
    except QuestionnaireError as e:
        raise unprocessable(e.field, e.reason) from None
    except Conflict as e:
        raise HTTPException(409, detail=str(e)) from None
    except NotFound as e:
        raise HTTPException(404, detail=str(e)) from None
    except IAGFError as e:
        raise HTTPException(422, detail=str(e)) from None


__all__ = ["guard", "participant_dependency", "unprocessable"]
