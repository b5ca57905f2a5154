"""Fault injection against the real processes: SIGKILL the API, restart PostgreSQL, SIGKILL workers mid-job.

A steady ingest load from emulated loggers (threads with :class:`service.loggerclient.LoggerClient`, which
retries with the same ``seq``) runs against a ``haulwise serve`` process on a fresh PostgreSQL database
while slow jobs run on two workers. During the load the API is SIGKILLed and restarted, PostgreSQL (the
test's own private cluster, never the machine's) is restarted and a worker holding a running job is
SIGKILLed and restarted — at least three times each.
Afterwards the database is audited against what the loggers were told:

* every acknowledged packet is stored exactly once, with the content the logger sent;
* every packet a logger did not get acknowledged is reported by it as given up (none silently lost),
  and a stored but unacknowledged packet is one whose reply was lost;
* no trip is corrupted: its sample count equals the sum of its blocks and what the read path returns, its
  packet count the number of packets with blocks in it, and every block decodes;
* every job completes once, with one result written by the worker holding its lease.

The audit figures are printed (``-s`` shows them).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, select

from service import jobs
from service.admin import service as svc
from service.db import make_engine, session_scope
from service.ingest.blocks import decode_block
from service.loggerclient import LoggerClient, SendReport
from service.models import Job, JobStatus, Packet, SampleBlock, Trip
from service.trips.repository import read_samples
from tests.e2e.pgcluster import PrivateCluster
from tests.e2e.procs import PYTHON, ROOT, api_proc, fresh_database, restart_postgres, service_env, worker_proc
from tests.service.factories import make_packet

pytestmark = [pytest.mark.faults, pytest.mark.postgres, pytest.mark.slow]

SIGNALS = ("wheel_speed", "engine_speed", "brake_switch")
PACKETS_PER_TRIP = 12
N_LOGGERS = 4
N_JOBS_FIRST = 6  # queued at the start; KILLS_EACH more are queued before each worker kill
JOBS_PER_ROUND = 3
KILLS_EACH = 3


@dataclass
class Logger:
    """One emulated in-cab logger: generates packets, sends them, remembers what it was told."""

    index: int
    device_id: int
    key: str
    url_ref: list[str]
    max_retries: int
    sent: dict[int, int] = field(default_factory=dict)  # seq → samples in the packet as generated
    report: SendReport = field(default_factory=SendReport)

    def run(self, stop: threading.Event) -> None:
        rng = np.random.default_rng(self.index)
        t0 = time.time() - 12 * 3600 + self.index * 1000.0
        seq = 0
        with LoggerClient(
            self.url_ref[0], self.key, max_retries=self.max_retries, backoff_s=0.2, max_backoff_s=2.0, timeout_s=5.0
        ) as client:
            while not stop.is_set():
                k = seq % PACKETS_PER_TRIP
                trip_gap = (seq // PACKETS_PER_TRIP) * 60.0  # ignition off → on: parked a minute
                pkt = make_packet(
                    seq,
                    t0 + seq * 10.0 + trip_gap,
                    rng,
                    signals=SIGNALS,
                    ignition_on=k == 0,
                    ignition_off=k == PACKETS_PER_TRIP - 1,
                )
                self.sent[seq] = sum(len(c["t"]) for c in pkt["signals"].values())
                client.send(pkt, self.report)
                seq += 1
                time.sleep(0.05)


def setup_fleet(engine: Any) -> list[tuple[int, str]]:
    with session_scope(engine) as s:
        f = svc.create_fleet(s, "Fault fleet")
        out = []
        for i in range(N_LOGGERS):
            t = svc.create_truck(s, f.id, f"FLT-{i}")
            d = svc.create_driver(s, f.id, f"Driver {i}")
            svc.assign_driver(s, t.id, d.id, 0.0)
            dev = svc.create_device(s, t.id)
            out.append((dev.id, dev.secret))
    return out


def running_job_of(engine: Any, pids: dict[int, int]) -> int | None:
    """Index of a worker process that holds a running job right now (by the pid in ``worker_id``)."""
    with session_scope(engine) as s:
        for wid in s.scalars(select(Job.worker_id).where(Job.status == JobStatus.RUNNING)):
            pid = int(str(wid).rsplit(":", 1)[-1])
            if pid in pids:
                return pids[pid]
    return None


def audit(engine: Any, loggers: list[Logger], exec_log: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    with session_scope(engine) as s:
        stored = Counter()
        stored_samples: dict[tuple[int, int], int] = {}
        for dev_id, seq, n in s.execute(select(Packet.device_id, Packet.seq, Packet.n_samples)):
            stored[(dev_id, seq)] += 1
            stored_samples[(dev_id, seq)] = n
        acked = {(lg.device_id, q) for lg in loggers for q in lg.report.acked_seqs}
        gave_up = {(lg.device_id, q) for lg in loggers for q in lg.report.gave_up_seqs}
        sent = {(lg.device_id, q) for lg in loggers for q in lg.sent}
        out["packets_sent"] = len(sent)
        out["acknowledged"] = len(acked)
        out["gave_up_reported"] = len(gave_up)
        out["rejected"] = sum(lg.report.rejected for lg in loggers)
        out["retries"] = sum(lg.report.retries for lg in loggers)
        out["acked_lost"] = len(acked - set(stored))
        out["duplicates"] = sum(1 for c in stored.values() if c > 1)
        rejected = {(lg.device_id, r["seq"]) for lg in loggers for r in lg.report.rejections}
        # neither acknowledged nor reported (as given up or rejected) by the logger
        out["unaccounted"] = len(sent - acked - gave_up - rejected)
        out["stored_not_acked"] = len(set(stored) - acked)
        out["stored_not_acked_unreported"] = len(set(stored) - acked - gave_up)
        out["content_mismatch"] = sum(
            1 for lg in loggers for q in lg.report.acked_seqs if stored_samples.get((lg.device_id, q)) != lg.sent[q]
        )
        # trips: counts equal their blocks, every block decodes
        corrupted, n_trips = 0, 0
        for trip in s.scalars(select(Trip)):
            n_trips += 1
            rows = s.execute(
                select(SampleBlock.n, SampleBlock.packet_id, SampleBlock.data).where(SampleBlock.trip_id == trip.id)
            ).all()
            decoded = sum(len(t) for r in rows for name, (t, _v) in decode_block(r.data).items() if name != "ignition")
            readable = sum(len(x) for name, x in read_samples(s, trip.id).items() if name != "ignition")
            if (
                trip.n_samples != sum(r.n for r in rows)
                or decoded != trip.n_samples
                or readable != trip.n_samples
                or trip.n_packets != len({r.packet_id for r in rows})
            ):
                corrupted += 1
        out["trips"] = n_trips
        out["trips_corrupted"] = corrupted
        total_samples = s.scalar(select(func.coalesce(func.sum(Trip.n_samples), 0)))
        out["samples_stored"] = int(total_samples)
        out["samples_of_stored_packets"] = int(sum(stored_samples.values()))
        # jobs
        fault_jobs = s.scalars(select(Job).where(Job.kind == "fault_sleep")).all()
        out["jobs"] = len(fault_jobs)
        out["jobs_done"] = sum(1 for j in fault_jobs if j.status == JobStatus.DONE)
        out["jobs_with_one_valid_result"] = sum(
            1
            for j in fault_jobs
            if j.status == JobStatus.DONE
            and j.result
            and j.result["job_id"] == j.id
            and j.result["token"] == j.payload["token"]
            and j.worker_id.endswith(f":{j.result['pid']}")
        )
        execs = Counter(int(line.split()[0]) for line in exec_log.read_text().split("\n") if line.strip())
        out["job_executions"] = sum(execs.values())
        out["jobs_reexecuted_after_kill"] = sum(1 for c in execs.values() if c > 1)
    return out


def test_kills_and_database_restarts_lose_nothing(tmp_path: Path, private_pg: PrivateCluster) -> None:
    exec_log = tmp_path / "executions.log"
    exec_log.touch()
    with fresh_database(private_pg.admin_url) as url:
        engine = make_engine(url, pool_size=2)
        devices = setup_fleet(engine)
        env = service_env(
            url,
            tmp_path / "archive",
            HAULWISE_RATE_LIMIT_PACKETS_PER_S="1000",
            HAULWISE_RATE_LIMIT_BURST="1000",
            HAULWISE_PIPELINE_SETTLE_S="3600",
            HAULWISE_FAULT_EXEC_LOG=str(exec_log),
            FAULT_LEASE_S="3",
        )
        api = api_proc("api", env, tmp_path)
        workers = [
            worker_proc(f"worker{i}", env, tmp_path, [PYTHON, str(ROOT / "tests/faults/slow_worker.py")])
            for i in range(2)
        ]
        with session_scope(engine) as s:
            for i in range(N_JOBS_FIRST):
                jobs.enqueue(s, "fault_sleep", {"token": f"t{i}", "steps": 8, "step_s": 0.25}, max_attempts=20)
        n_jobs = N_JOBS_FIRST
        faults = Counter()
        stop = threading.Event()
        loggers = [Logger(i, d, k, [""], max_retries=2 if i == 0 else 40) for i, (d, k) in enumerate(devices)]
        threads: list[threading.Thread] = []
        try:
            api.start()
            for w in workers:
                w.start()
            for lg in loggers:
                lg.url_ref[0] = api.url
                threads.append(threading.Thread(target=lg.run, args=(stop,), daemon=True))
            for t in threads:
                t.start()
            time.sleep(2.0)
            for round_ in range(KILLS_EACH):
                api.kill()
                faults["api_sigkill"] += 1
                time.sleep(0.5)
                api.start()
                time.sleep(1.5)
                # a worker holding a running job: queue a few slow ones now, kill the worker of one
                with session_scope(engine) as s:
                    for i in range(JOBS_PER_ROUND):
                        jobs.enqueue(
                            s, "fault_sleep", {"token": f"r{round_}.{i}", "steps": 16, "step_s": 0.25}, max_attempts=20
                        )
                n_jobs += JOBS_PER_ROUND
                deadline = time.monotonic() + 20
                while time.monotonic() < deadline:
                    idx = running_job_of(engine, {w.pid: i for i, w in enumerate(workers)})
                    if idx is not None:
                        workers[idx].kill()
                        faults["worker_sigkill_mid_job"] += 1
                        workers[idx].start()
                        break
                    time.sleep(0.1)
                time.sleep(1.0)
                engine.dispose()
                faults["postgres_restart_s"] += restart_postgres(private_pg)
                faults["postgres_restarts"] += 1
                time.sleep(1.5)
            stop.set()
            for t in threads:
                t.join(timeout=180)
            assert not any(t.is_alive() for t in threads), "loggers did not finish"
            # let the workers finish the remaining jobs
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                with session_scope(engine) as s:
                    left = s.scalar(
                        select(func.count())
                        .select_from(Job)
                        .where(Job.kind == "fault_sleep", Job.status.in_([JobStatus.QUEUED, JobStatus.RUNNING]))
                    )
                if not left:
                    break
                time.sleep(0.5)
        finally:
            stop.set()
            api.stop()
            for w in workers:
                w.stop()
        figures = audit(engine, loggers, exec_log)
        engine.dispose()
    figures.update({k: round(v, 1) if isinstance(v, float) else v for k, v in faults.items()})
    print("\nFAULT AUDIT " + " ".join(f"{k}={v}" for k, v in figures.items()))
    assert faults["api_sigkill"] >= KILLS_EACH and faults["postgres_restarts"] >= KILLS_EACH
    assert faults["worker_sigkill_mid_job"] >= KILLS_EACH
    assert figures["acknowledged"] > 0 and figures["trips"] > 0
    assert figures["acked_lost"] == 0
    assert figures["duplicates"] == 0
    assert figures["unaccounted"] == 0
    assert figures["stored_not_acked_unreported"] == 0
    assert figures["rejected"] == 0
    assert figures["content_mismatch"] == 0
    assert figures["trips_corrupted"] == 0
    assert figures["samples_stored"] == figures["samples_of_stored_packets"]
    assert figures["jobs_done"] == figures["jobs"] == n_jobs
    assert figures["jobs_with_one_valid_result"] == n_jobs
    assert figures["jobs_reexecuted_after_kill"] >= 1
