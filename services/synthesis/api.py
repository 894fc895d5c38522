"""The routes of the synthesis service; each one is a few lines over the store or the job manager."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from ._settings import MANIFEST_FILE, NAME_PATTERN, SSE_MAX_SECONDS, SSE_POLL_SECONDS
from .deps import get_jobs, get_store, require_read, require_write
from .jobs import TERMINAL, BusyError, Job, JobManager
from .kinds import registry
from .models import (
    ControllerList,
    ControllerRequest,
    ControllerSummary,
    ErrorBody,
    Health,
    JobLinks,
    JobView,
    KindInfo,
    KindList,
    Manifest,
)
from .pipeline import SpecError, prepare
from .store import ArtefactStore, NotFoundError, TamperedArtefactError

Name = Annotated[str, Path(pattern=NAME_PATTERN, description="Controller name.")]
Version = Annotated[
    str, Path(pattern=r"^([1-9][0-9]{0,8}|latest)$", description="A version number or 'latest'.")
]
FileName = Annotated[
    str, Path(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$", description="A file of the version.")
]
JobId = Annotated[str, Path(pattern=r"^[0-9a-f]{32}$", description="A job id.")]
Jobs = Annotated[JobManager, Depends(get_jobs)]
Store = Annotated[ArtefactStore, Depends(get_store)]

_401 = {401: {"model": ErrorBody, "description": "A bearer token is configured and was not given."}}
_404 = {404: {"model": ErrorBody, "description": "No such controller, version, file or job."}}
_409 = {409: {"model": ErrorBody, "description": "The stored version fails verification (tampered)."}}
_413 = {413: {"model": ErrorBody, "description": "The request body is too large."}}

health = APIRouter(tags=["health"])
v1 = APIRouter(prefix="/v1")


def _job_view(job: Job) -> JobView:
    artefact = f"/v1/controllers/{job.name}/versions/{job.version}" if job.version is not None else None
    return JobView(
        job=job.id,
        state=job.state.value,
        progress=job.progress,
        error=job.error,
        name=job.name,
        kind=job.kind,
        version=job.version,
        reused=job.reused,
        spec_sha256=job.spec_sha256,
        created=job.created,
        started=job.started,
        finished=job.finished,
        links=JobLinks(self=f"/v1/jobs/{job.id}", events=f"/v1/jobs/{job.id}/events", artefact=artefact),
    )


def _store_call(call):  # type: ignore[no-untyped-def]
    try:
        return call()
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    except TamperedArtefactError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None


@health.get("/healthz", response_model=Health)
async def healthz() -> Health:
    """Liveness; answered on the event loop, which never runs a compile."""
    return Health(status="ok")


@v1.get("/kinds", response_model=KindList, dependencies=[Depends(require_read)], responses=_401)
def list_kinds() -> KindList:
    return KindList(
        kinds=[
            KindInfo(name=k.name, summary=k.summary, spec_schema=k.spec_model.model_json_schema())
            for k in registry().values()
        ]
    )


@v1.post(
    "/controllers",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobView,
    tags=["controllers"],
    dependencies=[Depends(require_write)],
    responses={**_401, **_413, 429: {"model": ErrorBody, "description": "Too many jobs waiting."}},
)
def post_controller(body: ControllerRequest, response: Response, jobs: Jobs) -> JobView:
    """Compile a spec into a new version (or find the version it already is).  Poll the Location."""
    try:
        prepared = prepare(body.name, body.kind, body.spec)
    except SpecError as exc:
        raise RequestValidationError([{**e, "loc": ["body", *e["loc"]]} for e in exc.errors]) from None
    try:
        job = jobs.submit(prepared)
    except BusyError as exc:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS, str(exc), headers={"Retry-After": "10"}
        ) from None
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return _job_view(job)


@v1.get(
    "/jobs/{job_id}",
    response_model=JobView,
    tags=["jobs"],
    dependencies=[Depends(require_read)],
    responses={**_401, **_404},
)
def get_job(job_id: JobId, jobs: Jobs) -> JobView:
    job = jobs.get(job_id)
    if job is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"no job {job_id} (jobs are kept in memory and "
            "in the store's journal; it may be from another store)",
        )
    return _job_view(job)


@v1.get(
    "/jobs/{job_id}/events",
    tags=["jobs"],
    dependencies=[Depends(require_read)],
    responses={
        **_401,
        **_404,
        200: {
            "content": {"text/event-stream": {"schema": {"type": "string"}}},
            "description": "Server-sent events: one `progress` per change, then `end`.",
        },
    },
)
async def job_events(job_id: JobId, request: Request, jobs: Jobs) -> StreamingResponse:
    """The job as a stream of server-sent events, until it succeeds or fails."""
    if jobs.get(job_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no job {job_id}")

    async def stream() -> AsyncIterator[bytes]:
        last: tuple[str, int] | None = None
        deadline = time.monotonic() + SSE_MAX_SECONDS
        while time.monotonic() < deadline and not await request.is_disconnected():
            job = jobs.get(job_id)
            if job is None:
                return
            view = _job_view(job)
            if (view.state, view.progress) != last:
                last = (view.state, view.progress)
                event = "end" if job.state in TERMINAL else "progress"
                yield f"event: {event}\ndata: {view.model_dump_json()}\n\n".encode()
                if job.state in TERMINAL:
                    return
            await asyncio.sleep(SSE_POLL_SECONDS)

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})


@v1.get(
    "/controllers",
    response_model=ControllerList,
    tags=["controllers"],
    dependencies=[Depends(require_read)],
    responses=_401,
)
def list_controllers(store: Store) -> ControllerList:
    items = []
    for name in store.names():
        versions = store.versions(name)
        if versions:
            items.append(ControllerSummary(name=name, versions=versions, latest=versions[-1]))
    return ControllerList(controllers=items)


@v1.get(
    "/controllers/{name}",
    response_model=ControllerSummary,
    tags=["controllers"],
    dependencies=[Depends(require_read)],
    responses={**_401, **_404},
)
def get_controller(name: Name, store: Store) -> ControllerSummary:
    versions = store.versions(name)
    if not versions:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no controller named {name!r}")
    return ControllerSummary(name=name, versions=versions, latest=versions[-1])


@v1.get(
    "/controllers/{name}/versions/{version}",
    response_model=Manifest,
    tags=["controllers"],
    dependencies=[Depends(require_read)],
    responses={**_401, **_404, **_409},
)
async def get_manifest(name: Name, version: Version, store: Store) -> Response:
    """The verified manifest; ``latest`` is the highest version."""
    # Served from the event loop when already verified (a few stats); hashing goes to a thread.
    manifest = store.verified_manifest(name, version)
    if manifest is None:
        manifest = await run_in_threadpool(_store_call, lambda: store.manifest(name, version))
    # The manifest was verified against its hashes; send it as stored rather than re-serialised.
    return Response(json.dumps(manifest, sort_keys=True).encode(), media_type="application/json")


_MEDIA = {".json": "application/json", ".c": "text/x-c; charset=utf-8", ".h": "text/x-c; charset=utf-8"}


@v1.get(
    "/controllers/{name}/versions/{version}/files/{file}",
    tags=["controllers"],
    dependencies=[Depends(require_read)],
    responses={
        **_401,
        **_404,
        **_409,
        200: {
            "content": {"application/json": {}, "text/x-c": {}},
            "description": "The file's bytes, verified against its sha256.",
        },
    },
)
def get_file(name: Name, version: Version, file: FileName, store: Store) -> Response:
    data = _store_call(lambda: store.read_file(name, version, file))
    suffix = file[file.rfind(".") :] if "." in file else ""
    media = _MEDIA.get(suffix, "application/octet-stream")
    return Response(
        data,
        media_type=media,
        headers={"Content-Disposition": f'inline; filename="{file}"'} if file != MANIFEST_FILE else None,
    )
