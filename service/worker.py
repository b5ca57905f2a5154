"""``haulwise worker``: claims jobs from the jobs table and runs them; closes idle trips.

Each job runs in a thread of this process with a heartbeat thread extending its lease; the job's
handler receives a ``JobContext`` to report progress and learn about cancellation. Results are
written by :func:`service.jobs.finish` in one transaction, and only while this worker still holds
the lease, so a job that another worker took over (after this one stalled) is not written twice.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import traceback
from typing import Any

from sqlalchemy import Engine

from service import jobs
from service.db import get_engine, session_scope
from service.jobs import Handler, JobCancelled, JobContext
from service.settings import get_settings

log = logging.getLogger("haulwise.worker")


def handlers() -> dict[str, Handler]:
    """Job kind → handler. Imported lazily so the worker starts fast."""
    from service.tasks import HANDLERS

    return HANDLERS


class Worker:
    def __init__(
        self,
        engine: Engine,
        *,
        concurrency: int = 1,
        lease_s: float = 30.0,
        poll_s: float = 1.0,
        worker_id: str | None = None,
    ) -> None:
        self.engine = engine
        self.concurrency = concurrency
        self.lease_s = lease_s
        self.poll_s = poll_s
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}"
        self.stop = threading.Event()
        self._last_sweep = 0.0

    def sweep(self) -> None:
        """Close idle trips (no data for the idle gap) and queue their pipeline runs."""
        from service.ingest.service import close_idle_trips, enqueue_pipeline
        from service.trips.repository import get_trip

        s = get_settings()
        with session_scope(self.engine) as session:
            for trip_id in close_idle_trips(session, time.time(), s.trip_idle_gap_s):
                trip = get_trip(session, trip_id)
                if trip is not None:
                    enqueue_pipeline(session, trip_id, trip.fleet_id)

    def run_one(self) -> bool:
        """Claim and run one job; False when the queue had nothing runnable."""
        with session_scope(self.engine) as session:
            job = jobs.claim(session, self.worker_id, kinds=list(handlers()), lease_s=self.lease_s)
            if job is None:
                return False
            job_id, kind, payload, fleet_id = job.id, job.kind, dict(job.payload), job.fleet_id
        log.info("job %s (%s) claimed", job_id, kind, extra={"hw_job": job_id, "hw_kind": kind})
        cancelled = threading.Event()
        progress = [0.0]
        done = threading.Event()

        def beat() -> None:
            while not done.wait(self.lease_s / 3):
                try:
                    with session_scope(self.engine) as s:
                        if not jobs.heartbeat(s, job_id, self.worker_id, lease_s=self.lease_s, progress=progress[0]):
                            cancelled.set()
                except Exception:  # noqa: BLE001 - a failed heartbeat is retried on the next beat
                    log.warning("heartbeat for job %s failed", job_id)

        hb = threading.Thread(target=beat, daemon=True)
        hb.start()
        ctx = JobContext(self.engine, job_id, payload, fleet_id, cancelled, progress)
        result: dict[str, Any] | None = None
        error: str | None = None
        try:
            result = handlers()[kind](ctx)
            if cancelled.is_set():  # cancellation arrived while the handler ran: discard its result
                result, error = None, "cancelled"
        except JobCancelled:
            error = "cancelled"
        except Exception as exc:  # noqa: BLE001 - any handler failure is recorded on the job
            error = f"{exc.__class__.__name__}: {exc}\n{traceback.format_exc(limit=8)}"
            log.warning("job %s failed: %s", job_id, exc)
        finally:
            done.set()
            hb.join()
        for attempt in range(5):
            try:
                with session_scope(self.engine) as session:
                    jobs.finish(session, job_id, self.worker_id, result=result, error=error)
                break
            except Exception:  # noqa: BLE001 - database restarts: retry, else the lease expires
                time.sleep(0.5 * (attempt + 1))
        return True

    def _loop(self, once: bool) -> None:
        while not self.stop.is_set():
            try:
                claimed = self.run_one()
            except Exception:  # noqa: BLE001 - database unavailable: back off and retry
                log.warning("claim failed; retrying")
                claimed = False
            if not claimed:
                if once and not self._has_work():
                    return
                self.stop.wait(self.poll_s)

    def run(self, *, once: bool = False) -> None:
        """Run ``concurrency`` claim loops until stopped (or, with ``once``, until no work is left)."""
        threads = [threading.Thread(target=self._loop, args=(once,), daemon=True) for _ in range(self.concurrency)]
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            if time.monotonic() - self._last_sweep > 30 and not once:
                try:
                    self.sweep()
                except Exception:  # noqa: BLE001
                    log.warning("idle-trip sweep failed")
                self._last_sweep = time.monotonic()
            for t in threads:
                t.join(timeout=0.5)

    def _has_work(self) -> bool:
        with session_scope(self.engine) as session:
            return jobs.pending_count(session, list(handlers())) > 0


def run_worker(*, concurrency: int = 1, once: bool = False, poll_s: float = 1.0) -> int:
    from threadpoolctl import threadpool_limits

    from service.observability import configure_logging

    s = get_settings()
    configure_logging(s.log_level, s.log_json)
    # jobs run small dense solves (MPC gains, map fits): multi-threaded BLAS only adds contention
    threadpool_limits(1)
    w = Worker(get_engine(), concurrency=concurrency, poll_s=poll_s)

    def _stop(*_: object) -> None:
        w.stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    log.info("worker %s started (concurrency %d)", w.worker_id, concurrency)
    w.run(once=once)
    return 0
