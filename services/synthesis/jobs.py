"""Compile jobs: a pool of worker processes, the job table, and the journal that outlives a restart.

Jobs are not persisted: a restart loses the work in flight.  What it does not lose is the
knowledge that there was work: every state change is appended to ``<store>/.jobs/journal.jsonl``,
and a new service reads it and reports every job that was queued or running under a process
that is gone as *failed*, with the reason, so a client polling it learns to post again.
"""

from __future__ import annotations

import concurrent.futures
import datetime
import enum
import fcntl
import json
import multiprocessing
import os
import pathlib
import queue
import resource
import secrets
import threading
from collections import OrderedDict
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from typing import Any

from ._settings import MAX_FINISHED_JOBS, MAX_PENDING_JOBS, WORKER_MEMORY_LIMIT, ServiceSettings
from .pipeline import CompileFailure, Prepared, compile_artefact, compiler_fingerprint
from .store import ArtefactStore, StoreError, pid_alive

JOURNAL_DIR = ".jobs"
JOURNAL_FILE = "journal.jsonl"


class JobState(enum.StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"


TERMINAL = (JobState.succeeded, JobState.failed)


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass
class Job:
    """One compile request and what became of it."""

    id: str
    name: str
    kind: str
    spec_sha256: str
    state: JobState = JobState.queued
    progress: int = 0
    error: str | None = None
    version: int | None = None
    reused: bool = False
    created: str = field(default_factory=_now)
    started: str | None = None
    finished: str | None = None
    pid: int = field(default_factory=os.getpid)

    def record(self) -> dict[str, Any]:
        return {**asdict(self), "state": self.state.value}


class BusyError(Exception):
    """Too many jobs waiting for a worker."""


# ------------------------------------------------------------------------ worker side
# Per-worker-process state: the queue back to the service, set by the pool initializer.
_worker_queue: Any = None


def _init_worker(progress_queue: Any) -> None:
    global _worker_queue
    _worker_queue = progress_queue
    # Compiles are batch work: let the API process win the CPU so /healthz stays fast.
    os.nice(5)
    _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = WORKER_MEMORY_LIMIT if hard == resource.RLIM_INFINITY else min(WORKER_MEMORY_LIMIT, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    import services.explicit  # noqa: F401  (pay the import once per worker, not per job)


def _warm() -> int:
    return os.getpid()


def _run_job(
    job_id: str, name: str, kind: str, spec: dict[str, Any], samples: int
) -> tuple[dict[str, Any], dict[str, bytes]]:
    _worker_queue.put(("running", job_id, 0))

    def progress(regions: int) -> None:
        _worker_queue.put(("progress", job_id, regions))

    return compile_artefact(name, kind, spec, validation_samples=samples, progress=progress)


# ------------------------------------------------------------------------ journal
class Journal:
    """Append-only JSON lines, one per job state change, under ``flock`` (services may share a store)."""

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)

    def append(self, record: dict[str, Any]) -> None:
        line = (json.dumps(record, sort_keys=True) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.write(fd, line)
        finally:
            os.close(fd)

    def recover(self, keep: int) -> list[Job]:
        """The last state of every journalled job; orphans become failed; the journal is compacted."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            latest: OrderedDict[str, dict[str, Any]] = OrderedDict()
            with open(self.path, encoding="utf-8", errors="replace") as handle:
                for line in handle:
                    try:
                        record = json.loads(line)
                        latest[record["id"]] = record
                        latest.move_to_end(record["id"])
                    except (ValueError, KeyError, TypeError):
                        continue  # a line torn by a crash mid-append
            jobs: list[Job] = []
            for record in list(latest.values())[-keep:]:
                try:
                    job = Job(**{**record, "state": JobState(record["state"])})
                except (TypeError, ValueError):
                    continue
                if job.state not in TERMINAL and not _pid_alive(job.pid):
                    was = job.state.value
                    job.state = JobState.failed
                    job.finished = _now()
                    job.error = (
                        f"the synthesis service was restarted while this job was {was} (process {job.pid} "
                        "is gone); jobs are not persisted across restarts, so POST the spec again"
                    )
                    job.pid = os.getpid()
                jobs.append(job)
            tmp = self.path.with_suffix(".tmp")
            with open(tmp, "w", encoding="utf-8") as handle:
                for job in jobs:
                    handle.write(json.dumps(job.record(), sort_keys=True) + "\n")
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, self.path)
            return jobs
        finally:
            os.close(fd)


def _pid_alive(pid: int) -> bool:
    # Our own pid in the journal is a previous life of this pid (containers reuse pid 1): dead.
    return pid != os.getpid() and pid_alive(pid)


# ------------------------------------------------------------------------ the manager
class JobManager:
    """Owns the worker pool and the job table of one service process."""

    def __init__(self, store: ArtefactStore, settings: ServiceSettings) -> None:
        self.store = store
        self.settings = settings
        self._ctx = multiprocessing.get_context("spawn")  # never fork a process that runs threads
        self._queue = self._ctx.Queue()
        self._lock = threading.Lock()
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._journal = Journal(store.root / JOURNAL_DIR / JOURNAL_FILE)
        for job in self._journal.recover(MAX_FINISHED_JOBS):
            self._jobs[job.id] = job
        self._pool = self._new_pool()
        self._closed = False
        self._drain = threading.Thread(target=self._drain_queue, name="job-progress", daemon=True)
        self._drain.start()

    def _new_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=self.settings.workers,
            mp_context=self._ctx,
            initializer=_init_worker,
            initargs=(self._queue,),
        )
        for _ in range(self.settings.workers):
            pool.submit(_warm)  # start the workers now, not on the first request
        return pool

    # -------------------------------------------------------------- public
    def get(self, job_id: str) -> Job | None:
        with self._lock:
            job = self._jobs.get(job_id)
            return None if job is None else Job(**asdict(job))

    def submit(self, prepared: Prepared) -> Job:
        """A job for this request: an existing version, an identical job in flight, or a new compile."""
        existing = self.store.find(
            prepared.name, spec_sha256=prepared.spec_sha256, compiler_sha256=compiler_fingerprint()
        )
        regions = (
            int(self.store.manifest(prepared.name, existing)["n_regions"]) if existing is not None else 0
        )
        with self._lock:
            if existing is not None:
                job = self._new_job(
                    prepared, state=JobState.succeeded, version=existing, reused=True, progress=regions
                )
                return Job(**asdict(job))
            for job in self._jobs.values():
                if (
                    job.state not in TERMINAL
                    and job.pid == os.getpid()
                    and job.name == prepared.name
                    and job.spec_sha256 == prepared.spec_sha256
                ):
                    return Job(**asdict(job))
            pending = sum(1 for job in self._jobs.values() if job.state == JobState.queued)
            if pending >= MAX_PENDING_JOBS:
                raise BusyError(f"{pending} jobs are waiting for a worker; retry later")
            job = self._new_job(prepared)
        future = self._pool.submit(
            _run_job,
            job.id,
            prepared.name,
            prepared.kind.name,
            prepared.spec_json,
            self.settings.validation_samples,
        )
        future.add_done_callback(lambda f, job_id=job.id: self._finish(job_id, f))
        return Job(**asdict(job))

    def close(self) -> None:
        """Stop the workers (a compile in flight is abandoned and journalled as failed)."""
        self._closed = True
        processes = list(getattr(self._pool, "_processes", {}).values())  # no public handle on them
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=5)
        with self._lock:
            for job in self._jobs.values():
                if job.state not in TERMINAL and job.pid == os.getpid():
                    self._set(
                        job,
                        JobState.failed,
                        error="the synthesis service shut down before this job finished; POST the spec again",
                    )
        self._queue.put(None)
        self._drain.join(timeout=2)
        self._queue.close()
        self._queue.join_thread()

    # -------------------------------------------------------------- internals
    def _new_job(
        self,
        prepared: Prepared,
        state: JobState = JobState.queued,
        version: int | None = None,
        reused: bool = False,
        progress: int = 0,
    ) -> Job:
        job = Job(
            id=secrets.token_hex(16),
            name=prepared.name,
            kind=prepared.kind.name,
            spec_sha256=prepared.spec_sha256,
            state=state,
            version=version,
            reused=reused,
            progress=progress,
        )
        if state in TERMINAL:
            job.finished = job.created
        self._jobs[job.id] = job
        while len(self._jobs) > MAX_FINISHED_JOBS:
            oldest = next((k for k, j in self._jobs.items() if j.state in TERMINAL), None)
            if oldest is None:
                break
            del self._jobs[oldest]
        self._journal.append(job.record())
        return job

    def _set(self, job: Job, state: JobState, **changes: Any) -> None:
        job.state = state
        for key, value in changes.items():
            setattr(job, key, value)
        if state == JobState.running:
            job.started = _now()
        if state in TERMINAL:
            job.finished = _now()
        self._journal.append(job.record())

    def _drain_queue(self) -> None:
        while True:
            try:
                message = self._queue.get(timeout=1.0)
            except queue.Empty:
                if self._closed:
                    return
                continue
            except (EOFError, OSError):
                return
            if message is None:
                return
            event, job_id, regions = message
            with self._lock:
                job = self._jobs.get(job_id)
                if job is None or job.state in TERMINAL:
                    continue  # a late message of a finished job
                if event == "running" and job.state == JobState.queued:
                    self._set(job, JobState.running)
                job.progress = max(job.progress, int(regions))

    def _finish(self, job_id: str, future: concurrent.futures.Future) -> None:
        # Runs in the pool's management thread: the store write never blocks the event loop.
        error: str | None = None
        version: int | None = None
        regions: int | None = None
        if future.cancelled():
            error = "the job was cancelled because the synthesis service shut down; POST the spec again"
        else:
            try:
                manifest, files = future.result()
                version, _created = self.store.write(manifest["name"], manifest, files)
                regions = int(manifest["n_regions"])
            except CompileFailure as exc:
                error = str(exc)
            except BrokenProcessPool:
                error = (
                    "the compile worker process died (killed, or out of memory); lower "
                    "spec.limits.max_regions or simplify the problem, then POST again"
                )
                with self._lock:
                    # Every future of a broken pool lands here; only the first replaces the pool.
                    if not self._closed and getattr(self._pool, "_broken", False):
                        self._pool = self._new_pool()
            except StoreError as exc:
                error = f"the artefact could not be stored: {exc}"
            except Exception as exc:  # the job must end in a state, whatever happened
                error = f"internal error ({type(exc).__name__}: {exc}); this is a bug, please report it"
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                return
            if error is None:
                self._set(job, JobState.succeeded, version=version, progress=regions or job.progress)
            else:
                self._set(job, JobState.failed, error=error)
