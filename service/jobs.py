"""The jobs table as a work queue: enqueue, claim with a lease, heartbeat, finish, retry, cancel.

Any number of workers may claim jobs concurrently. On PostgreSQL a claim is ``SELECT … FOR UPDATE
SKIP LOCKED``, so two workers never take the same job and neither waits for the other; on SQLite the
claim runs inside the single writer's ``BEGIN IMMEDIATE`` transaction, which serialises it. A claimed
job carries a lease (``lease_until_s``) that the worker's heartbeat extends; a job whose lease has
expired — its worker died — is claimable again, until ``max_attempts`` claims have been used.
Results are written in the same transaction that marks the job done, and only by the worker that
still holds the lease, so a job completes once with one result.
"""

from __future__ import annotations

import datetime as dt
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine, func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.models import Job, JobStatus


class JobCancelled(Exception):
    """Raised inside a handler when the job's cancellation was requested."""


@dataclass
class JobContext:
    """What a handler gets: the engine, the job's id and payload, progress and cancellation."""

    engine: Engine
    job_id: int
    payload: dict[str, Any]
    fleet_id: int | None
    _cancelled: threading.Event
    _progress: list[float]

    def progress(self, fraction: float) -> None:
        self._progress[0] = max(0.0, min(1.0, float(fraction)))
        if self._cancelled.is_set():
            raise JobCancelled(f"job {self.job_id} cancelled")

    @property
    def cancelled(self) -> bool:
        return self._cancelled.is_set()


Handler = Callable[[JobContext], dict[str, Any]]


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def enqueue(
    session: Session,
    kind: str,
    payload: dict[str, Any],
    *,
    fleet_id: int | None = None,
    dedupe_key: str | None = None,
    priority: int = 100,
    max_attempts: int = 3,
    run_after_s: float | None = None,
) -> Job:
    """Add a job; with ``dedupe_key``, an identical job still queued or running is returned instead.

    ``run_after_s`` delays the job; enqueueing a duplicate pushes a queued job's start back to the
    later time (a debounce: a trip's pipeline runs once late packets have stopped arriving).
    """
    if dedupe_key is not None:
        existing = session.scalar(select(Job).where(Job.dedupe_key == dedupe_key))
        if existing is not None:
            if existing.status == JobStatus.RUNNING:
                # the running instance may miss the newest data: queue a rerun once it finishes
                existing.payload = {**existing.payload, "rerun": True, "rerun_after_s": run_after_s}
            elif run_after_s is not None:
                existing.run_after_s = max(existing.run_after_s or 0.0, run_after_s)
            return existing
    job = Job(
        kind=kind,
        payload=payload,
        fleet_id=fleet_id,
        dedupe_key=dedupe_key,
        priority=priority,
        max_attempts=max_attempts,
        status=JobStatus.QUEUED,
        run_after_s=run_after_s,
    )
    try:
        with session.begin_nested():
            session.add(job)
            session.flush()
    except IntegrityError:
        existing = session.scalar(select(Job).where(Job.dedupe_key == dedupe_key))
        if existing is None:
            raise
        return existing
    return job


def claim(
    session: Session,
    worker_id: str,
    *,
    kinds: list[str] | None = None,
    lease_s: float = 60.0,
    now_s: float | None = None,
) -> Job | None:
    """Claim the next runnable job (queued, or running with an expired lease) for ``worker_id``."""
    now_s = time.time() if now_s is None else now_s
    q = (
        select(Job)
        .where(
            or_(
                (Job.status == JobStatus.QUEUED) & or_(Job.run_after_s.is_(None), Job.run_after_s <= now_s),
                (Job.status == JobStatus.RUNNING) & (Job.lease_until_s < now_s),
            )
        )
        .order_by(Job.priority, Job.id)
        .limit(1)
    )
    if kinds:
        q = q.where(Job.kind.in_(kinds))
    if session.get_bind().dialect.name == "postgresql":
        q = q.with_for_update(skip_locked=True)
    job = session.scalar(q)
    if job is None:
        return None
    if job.cancel_requested:
        job.status = JobStatus.CANCELLED
        job.finished_at = _now()
        job.dedupe_key = None
        return None
    if job.attempts >= job.max_attempts:
        job.status = JobStatus.FAILED
        job.error = (job.error or "") + f"\ngave up after {job.attempts} attempts (lease expired)"
        job.finished_at = _now()
        job.dedupe_key = None
        return None
    job.status = JobStatus.RUNNING
    job.worker_id = worker_id
    job.attempts += 1
    job.lease_until_s = now_s + lease_s
    job.started_at = _now()
    return job


def heartbeat(
    session: Session, job_id: int, worker_id: str, *, lease_s: float = 60.0, progress: float | None = None
) -> bool:
    """Extend the lease; returns False if the job was taken over, finished or cancellation was requested."""
    values: dict[str, Any] = {"lease_until_s": time.time() + lease_s}
    if progress is not None:
        values["progress"] = progress
    res = session.execute(
        update(Job)
        .where(Job.id == job_id, Job.worker_id == worker_id, Job.status == JobStatus.RUNNING)
        .values(**values)
    )
    if res.rowcount != 1:  # type: ignore[attr-defined]
        return False
    return not bool(session.scalar(select(Job.cancel_requested).where(Job.id == job_id)))


def finish(
    session: Session, job_id: int, worker_id: str, *, result: dict[str, Any] | None = None, error: str | None = None
) -> bool:
    """Record the outcome if ``worker_id`` still holds the job; a failure is retried until max_attempts.

    Returns False (and writes nothing) when the job was taken over by another worker meanwhile.
    """
    job = session.scalar(select(Job).where(Job.id == job_id).with_for_update())
    if job is None or job.worker_id != worker_id or job.status != JobStatus.RUNNING:
        return False
    if error is None:
        rerun = bool(job.payload.get("rerun"))
        job.status = JobStatus.DONE
        job.result = result or {}
        job.progress = 1.0
        job.finished_at = _now()
        key = job.dedupe_key
        job.dedupe_key = None
        if rerun:
            session.flush()
            enqueue(
                session,
                job.kind,
                {k: v for k, v in job.payload.items() if k not in ("rerun", "rerun_after_s")},
                fleet_id=job.fleet_id,
                dedupe_key=key,
                priority=job.priority,
                max_attempts=job.max_attempts,
                run_after_s=job.payload.get("rerun_after_s"),
            )
    elif job.cancel_requested:
        job.status = JobStatus.CANCELLED
        job.error = error
        job.finished_at = _now()
        job.dedupe_key = None
    elif job.attempts >= job.max_attempts:
        job.status = JobStatus.FAILED
        job.error = error
        job.finished_at = _now()
        job.dedupe_key = None
    else:
        job.status = JobStatus.QUEUED
        job.error = error
        job.worker_id = None
        job.lease_until_s = None
    return True


def request_cancel(session: Session, job: Job) -> Job:
    """Cancel a queued job now, or ask its worker to stop a running one."""
    if job.status == JobStatus.QUEUED:
        job.status = JobStatus.CANCELLED
        job.finished_at = _now()
        job.dedupe_key = None
    elif job.status == JobStatus.RUNNING:
        job.cancel_requested = True
    return job


def pending_count(session: Session, kinds: list[str]) -> int:
    """Jobs of ``kinds`` queued or running."""
    n = session.scalar(
        select(func.count())
        .select_from(Job)
        .where(Job.status.in_([JobStatus.QUEUED, JobStatus.RUNNING]), Job.kind.in_(kinds))
    )
    return int(n or 0)
