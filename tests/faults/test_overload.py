"""Ingest beyond capacity: shed load with 429/503 + Retry-After, bounded memory, /healthz answers, recovery.

Against a ``haulwise serve`` process on a fresh database of a private PostgreSQL cluster (the suite's own,
not the machine's: the overload would slow everyone's server):

1. capacity — a few loggers send back to back; the acknowledged packets per second are the capacity C;
2. overload — many loggers offer 2·C new packets per second (plus their retries), and one runaway logger
   sends as fast as it can; the service must answer only 2xx, 429 (device rate limit) or 503 (in-flight
   limit), every 429/503 with ``Retry-After``, keep ``/healthz`` answering and the API process's memory
   bounded (RSS peak ≤ warm RSS + ``RSS_BOUND_MB``);
3. drain — loggers back off as told and deliver every packet (none given up, none rejected, each stored once);
4. recovery — the capacity measured again is at least ``RECOVERY_SHARE`` of the first.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import psutil
import pytest
from sqlalchemy import func, select

from service.admin import service as svc
from service.db import make_engine, session_scope
from service.loggerclient import LoggerClient, SendReport
from service.models import Packet
from tests.e2e.pgcluster import PrivateCluster
from tests.e2e.procs import api_proc, fresh_database, service_env
from tests.service.factories import make_packet

pytestmark = [pytest.mark.faults, pytest.mark.postgres, pytest.mark.slow]

SIGNALS = ("wheel_speed", "engine_speed", "brake_switch")
N_LOGGERS = 64  # devices available; the overload uses as many as keep each paced one below the rate limit
CAPACITY_LOGGERS = 16
RATE_LIMIT = 10.0  # packets/s per device: above a paced logger's rate, below the runaway's
PACED_MAX_RATE = 7.0  # packets/s a paced logger offers at most
RUNAWAY_THREADS = 6  # the runaway logger sends on this many connections at once
MAX_INFLIGHT = 4
PHASE_S = 8.0
OVERLOAD_S = 10.0
RSS_BOUND_MB = 150.0
RECOVERY_SHARE = 0.75


class Recorder:
    """Every HTTP response the loggers got: status counts and whether 429/503 carried Retry-After."""

    def __init__(self) -> None:
        self.status: Counter[int] = Counter()
        self.missing_retry_after = 0
        self.lock = threading.Lock()

    def hook(self, response: httpx.Response) -> None:
        with self.lock:
            self.status[response.status_code] += 1
            if response.status_code in (429, 503) and "retry-after" not in response.headers:
                self.missing_retry_after += 1


class Device:
    def __init__(self, i: int, key: str, url: str, rec: Recorder) -> None:
        self.i, self.key, self.url = i, key, url
        self.seq = 0
        self.t0 = time.time() - 20 * 3600 + i * 1000.0
        self.rng = np.random.default_rng(i)
        self.report = SendReport()
        self.http = httpx.Client(timeout=10.0, event_hooks={"response": [rec.hook]})
        self.client = LoggerClient(url, key, max_retries=60, backoff_s=0.1, max_backoff_s=2.0, client=self.http)

    def send_next(self) -> None:
        pkt = make_packet(self.seq, self.t0 + 10.0 * self.seq, self.rng, signals=SIGNALS)
        self.seq += 1
        self.client.send(pkt, self.report)


def closed_loop(devices: list[Device], seconds: float) -> float:
    """Back-to-back sending for ``seconds``; acknowledged packets per second."""
    stop = time.monotonic() + seconds
    before = sum(len(d.report.acked_seqs) for d in devices)

    def run(d: Device) -> None:
        while time.monotonic() < stop:
            d.send_next()

    threads = [threading.Thread(target=run, args=(d,)) for d in devices]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return (sum(len(d.report.acked_seqs) for d in devices) - before) / (time.monotonic() - t0)


def test_overload_sheds_with_retry_after_stays_bounded_and_recovers(tmp_path: Path, private_pg: PrivateCluster) -> None:
    rec = Recorder()
    with fresh_database(private_pg.admin_url) as url:
        engine = make_engine(url, pool_size=1)
        with session_scope(engine) as s:
            f = svc.create_fleet(s, "Overload fleet")
            keys = []
            for i in range(N_LOGGERS + 1):
                t = svc.create_truck(s, f.id, f"OVL-{i}")
                keys.append(svc.create_device(s, t.id).secret)
        env = service_env(
            url,
            tmp_path / "archive",
            HAULWISE_RATE_LIMIT_PACKETS_PER_S=str(RATE_LIMIT),
            HAULWISE_RATE_LIMIT_BURST=str(int(RATE_LIMIT)),
            HAULWISE_MAX_INFLIGHT_REQUESTS=str(MAX_INFLIGHT),
            HAULWISE_PIPELINE_SETTLE_S="3600",
        )
        api = api_proc("api", env, tmp_path)
        api.start()
        proc = psutil.Process(api.pid)
        devices = [Device(i, k, api.url, rec) for i, k in enumerate(keys)]
        runaway = devices[-1]
        health: dict[str, Any] = {"ok": 0, "fail": 0, "max_s": 0.0}
        rss: list[float] = []
        stop_probe = threading.Event()

        def probe() -> None:
            with httpx.Client(timeout=2.0) as h:
                while not stop_probe.is_set():
                    t = time.monotonic()
                    try:
                        ok = h.get(api.url + "/healthz").status_code == 200
                    except httpx.HTTPError:
                        ok = False
                    health["ok" if ok else "fail"] += 1
                    health["max_s"] = max(health["max_s"], time.monotonic() - t)
                    rss.append(proc.memory_info().rss / 2**20)
                    stop_probe.wait(0.25)

        try:
            capacity = closed_loop(devices[:CAPACITY_LOGGERS], PHASE_S)
            assert capacity < CAPACITY_LOGGERS * RATE_LIMIT, "capacity measurement limited by the rate limit"
            paced = devices[: min(N_LOGGERS, max(CAPACITY_LOGGERS, int(np.ceil(2 * capacity / PACED_MAX_RATE))))]
            warm_rss = proc.memory_info().rss / 2**20
            prober = threading.Thread(target=probe)
            prober.start()
            # overload: paced loggers offer 2·C new packets/s in total, the runaway sends back to back
            per_logger_s = len(paced) / (2.0 * capacity)
            overload_end = time.monotonic() + OVERLOAD_S
            sent_before = sum(d.seq for d in devices)

            def paced_run(d: Device) -> None:
                next_t = time.monotonic() + d.i * per_logger_s / len(paced)
                while next_t < overload_end:
                    time.sleep(max(0.0, next_t - time.monotonic()))
                    d.send_next()
                    next_t += per_logger_s

            runaway_lock = threading.Lock()

            def runaway_run() -> None:
                report = SendReport()  # one per thread, merged at the end
                with LoggerClient(
                    api.url, runaway.key, max_retries=60, backoff_s=0.1, max_backoff_s=2.0, client=runaway.http
                ) as client:
                    while time.monotonic() < overload_end:
                        with runaway_lock:
                            pkt = make_packet(
                                runaway.seq, runaway.t0 + 10.0 * runaway.seq, runaway.rng, signals=SIGNALS
                            )
                            runaway.seq += 1
                        client.send(pkt, report)
                with runaway_lock:
                    runaway.report.merge(report)

            status_before = Counter(rec.status)
            threads = [threading.Thread(target=paced_run, args=(d,)) for d in paced]
            threads += [threading.Thread(target=runaway_run) for _ in range(RUNAWAY_THREADS)]
            t_over = time.monotonic()
            for t in threads:
                t.start()
            for t in threads:
                t.join(timeout=240)
            drained_s = time.monotonic() - t_over
            assert not any(t.is_alive() for t in threads), "loggers did not drain"
            offered = (sum(d.seq for d in devices) - sent_before) / OVERLOAD_S
            during = rec.status - status_before
            recovered = closed_loop(devices[:CAPACITY_LOGGERS], PHASE_S)
            stop_probe.set()
            prober.join()
        finally:
            stop_probe.set()
            api.stop()
            for d in devices:
                d.http.close()
        with session_scope(engine) as s:
            stored = s.scalar(select(func.count()).select_from(Packet))
            dupes = s.scalar(
                select(func.count()).select_from(
                    select(Packet.device_id, Packet.seq)
                    .group_by(Packet.device_id, Packet.seq)
                    .having(func.count() > 1)
                    .subquery()
                )
            )
        engine.dispose()
    sent = sum(d.seq for d in devices)
    acked = sum(len(d.report.acked_seqs) for d in devices)
    gave_up = sum(d.report.gave_up for d in devices)
    rejected = sum(d.report.rejected for d in devices)
    peak_rss = max(rss) if rss else float("nan")
    other_5xx = sum(n for code, n in rec.status.items() if code >= 500 and code != 503)
    print(
        f"\nOVERLOAD capacity={capacity:.0f} packets/s offered={offered:.0f} new packets/s "
        f"(×{offered / capacity:.2f}) by {len(paced)} paced loggers + a runaway on {RUNAWAY_THREADS} connections; "
        f"during-overload statuses={dict(sorted(during.items()))} "
        f"all statuses={dict(sorted(rec.status.items()))} missing_retry_after={rec.missing_retry_after} "
        f"other_5xx={other_5xx} drain_s={drained_s:.1f} sent={sent} acked={acked} stored={stored} "
        f"duplicates={dupes} gave_up={gave_up} rejected={rejected} healthz_ok={health['ok']} "
        f"healthz_fail={health['fail']} healthz_max_s={health['max_s']:.3f} warm_rss_mb={warm_rss:.0f} "
        f"peak_rss_mb={peak_rss:.0f} bound_mb={warm_rss + RSS_BOUND_MB:.0f} recovered={recovered:.0f} "
        f"packets/s (×{recovered / capacity:.2f})"
    )
    assert offered >= 1.8 * capacity
    assert during[503] > 0 and during[429] > 0, "the service did not shed load"
    assert rec.missing_retry_after == 0
    assert other_5xx == 0
    assert health["fail"] == 0 and health["ok"] > 0
    assert peak_rss <= warm_rss + RSS_BOUND_MB
    assert gave_up == 0 and rejected == 0
    assert acked == sent == stored and dupes == 0
    assert recovered >= RECOVERY_SHARE * capacity
