"""The synthesis service's FastAPI application: ``create_app(settings)``.

Steps at start-up: open the store (which removes what a crashed writer left), read the job
journal (reporting orphaned jobs as failed), start the worker pool.  At shutdown: stop the
workers and journal what they abandoned.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import AsyncIterator

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ._settings import ServiceSettings
from .api import health, v1
from .jobs import JobManager
from .pipeline import solver_version
from .store import ArtefactStore


class _TooLarge(Exception):
    pass


class BodyLimit:
    """Answer 413 to a request whose body exceeds ``limit`` bytes, declared or streamed."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.limit):
            await self._reject(send)
            return
        seen = 0
        exceeded = False
        replied = False

        async def limited_receive() -> Message:
            nonlocal seen, exceeded
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    exceeded = True
                    raise _TooLarge
            return message

        async def guarded_send(message: Message) -> None:
            # FastAPI turns an error while reading the body into its own 400; answer 413 instead.
            nonlocal replied
            if exceeded:
                if not replied:
                    replied = True
                    await self._reject(send)
                return
            replied = replied or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except _TooLarge:
            if not replied:
                await self._reject(send)

    async def _reject(self, send: Send) -> None:
        body = json.dumps({"detail": f"request body larger than {self.limit} bytes"}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


async def _bad_body_is_422(request: Request, exc: StarletteHTTPException) -> Response:
    # FastAPI answers 400 to a body it cannot decode (bytes that are not UTF-8 JSON); that is bad input
    # like any other, so it gets the same 422 with the path of the offending part: the body.
    if exc.status_code == 400 and request.method in ("POST", "PUT", "PATCH"):
        return JSONResponse(
            status_code=422,
            content={
                "detail": [
                    {
                        "loc": ["body"],
                        "msg": f"the body is not valid UTF-8 JSON ({exc.detail})",
                        "type": "json_invalid",
                    }
                ]
            },
        )
    return await http_exception_handler(request, exc)


def create_app(settings: ServiceSettings | None = None) -> FastAPI:
    """The application for ``settings`` (default: from the environment)."""
    settings = settings or ServiceSettings.from_env()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.store = ArtefactStore(settings.store)
        app.state.jobs = JobManager(app.state.store, settings)
        try:
            yield
        finally:
            app.state.jobs.close()

    app = FastAPI(
        title="empc synthesis service",
        version=solver_version(),
        description="Controller specs in, versioned and verified explicit-MPC artefacts out.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.include_router(health)
    app.include_router(v1)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_exception_handler(StarletteHTTPException, _bad_body_is_422)  # type: ignore[arg-type]
    return app
