"""FastAPI dependencies: settings, store, jobs and the bearer-token checks (no module globals).

They are ``async`` because they only read ``app.state``: a sync dependency would cost a thread-pool
hop per request, which is most of the latency of a manifest GET.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from ._settings import ServiceSettings
from .jobs import JobManager
from .store import ArtefactStore

_bearer = HTTPBearer(auto_error=False, description="Required when the service has EMPC_API_TOKEN set.")


async def get_settings(request: Request) -> ServiceSettings:
    return request.app.state.settings


async def get_store(request: Request) -> ArtefactStore:
    return request.app.state.store


async def get_jobs(request: Request) -> JobManager:
    return request.app.state.jobs


def _check(token: str | None, credentials: HTTPAuthorizationCredentials | None) -> None:
    if token is None:
        return
    given = credentials.credentials if credentials is not None else ""
    # Constant-time comparison, so the response time does not leak how much of a guess was right.
    if not hmac.compare_digest(given.encode(), token.encode()):
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail="missing or wrong bearer token: send 'Authorization: Bearer <EMPC_API_TOKEN>'",
            headers={"WWW-Authenticate": "Bearer"},
        )


async def require_write(
    settings: Annotated[ServiceSettings, Depends(get_settings)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Mutating endpoints: the token, when one is configured."""
    _check(settings.api_token, credentials)


async def require_read(
    settings: Annotated[ServiceSettings, Depends(get_settings)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Reads: open unless EMPC_READS_REQUIRE_TOKEN closes them."""
    if settings.reads_require_token:
        _check(settings.api_token, credentials)
