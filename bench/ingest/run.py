"""Ingest load test on loopback against the service on PostgreSQL (issues 2 and 17).

N emulated loggers each send 10 s packets carrying every Table 2-1 signal at its native rate
(≈ 537 samples per second of driving, so 5,370 samples a packet) as msgpack with binary float64
arrays, each logger continuing its own trip from phase to phase. The service runs as
``haulwise serve --workers W`` on a fresh PostgreSQL database. After a 3 s warm-up the benchmark
prints

* closed loop (every logger sends its next packet as soon as the previous one is acknowledged),
  ``--repeats`` runs: sustained durable samples/s and packets/s (a packet counts once its 2xx
  arrived, i.e. after the commit), p50/p99 latency, and the CPU per packet of the API processes,
  the PostgreSQL backends and the load clients;
* after every closed-loop run, the reference: a bare psycopg binary ``COPY`` of the same samples, one
  row per sample, into an unindexed table of the same database (median of 3), so each ratio
  service/COPY compares runs made under the same machine load; the median ratio;
* open loop at half the closed-loop rate: p50/p99 latency, measured from each packet's scheduled
  send time (a late send counts);
* the load average at start and end, and whether the targets (≥ 1 M samples/s, ratio ≥ 0.4,
  p99 < 250 ms at half load) are met.

The load clients speak HTTP/1.1 over raw asyncio streams (:class:`RawHttp`): on a 2-core machine
httpx's ≈ 3 ms of CPU per request was more than the server's whole work per packet. Bounded: every
phase runs for ``--seconds`` and stops by itself (≈ 2 min in all with the defaults); only 127.0.0.1
is contacted.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import multiprocessing as mp
import os
import signal
import statistics
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from pipelines.signals import SAMPLES_PER_SECOND, SIGNALS, STREAMED_SIGNALS  # noqa: E402

#: the client processes start sending this long after they are launched (spawn and imports done)
CLIENT_START_S = 4.0
PG_ADMIN = os.environ.get("HAULWISE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def make_packet(seq: int, t0: float, rng: np.random.Generator) -> dict:
    """One 10 s packet of every streamed signal at its native rate, t/v as float64 binaries."""
    return PacketSource(rng).packet(seq, t0)


class PacketSource:
    """Packets of one emulated logger: fixed random values per signal, timestamps moved per packet.

    Building a packet costs a few array additions and one msgpack call, so the clients generate
    them as they go instead of holding every body in memory.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.base: dict[str, tuple[np.ndarray, bytes]] = {}
        for name in STREAMED_SIGNALS:
            s = SIGNALS[name]
            n = round(10 * s.rate_hz)
            v = rng.uniform(max(s.lo, 0), min(s.hi, 100), n)
            if s.hi - s.lo <= 1:
                v = np.round(v / 100)
            self.base[name] = (np.arange(n) / s.rate_hz, v.astype("<f8").tobytes())

    def packet(self, seq: int, t0: float) -> dict:
        sig = {name: {"t": (t0 + dt).astype("<f8").tobytes(), "v": v} for name, (dt, v) in self.base.items()}
        return {"seq": seq, "signals": sig}

    def body(self, seq: int, t0: float) -> bytes:
        return encode(self.packet(seq, t0))


def encode(pkt: dict) -> bytes:
    import msgpack

    return msgpack.packb(pkt, use_bin_type=True)


def create_database() -> str:
    from sqlalchemy import create_engine, text

    name = f"haulwise_bench_{uuid.uuid4().hex[:8]}"
    eng = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    with eng.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    eng.dispose()
    return PG_ADMIN.rsplit("/", 1)[0] + "/" + name


def drop_database(url: str) -> None:
    from sqlalchemy import create_engine, text

    name = url.rsplit("/", 1)[1]
    eng = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    with eng.connect() as c:
        c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    eng.dispose()


def setup_fleet(url: str, n: int) -> list[str]:
    from service.admin import service as svc
    from service.db import make_engine, session_scope

    eng = make_engine(url)
    keys = []
    with session_scope(eng) as s:
        f = svc.create_fleet(s, "bench")
        for i in range(n):
            t = svc.create_truck(s, f.id, f"B-{i:04d}")
            keys.append(svc.create_device(s, t.id).secret)
    eng.dispose()
    return keys


class RawHttp:
    """A minimal keep-alive HTTP/1.1 client for the load generator: httpx costs ≈ 3 ms of CPU per
    request, more than the server's work per packet, on the same 2 cores; this costs ≈ 0.1 ms.
    It sends ``POST`` with a ``Content-Length`` body and reads the status, headers and body."""

    def __init__(self, url: str) -> None:
        rest = url.split("://", 1)[1]
        hostport, _, path = rest.partition("/")
        self.host, _, port = hostport.partition(":")
        self.port = int(port or 80)
        self.path = "/" + path
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def post(self, body: bytes, headers: dict[str, str]) -> tuple[int, dict[str, str], bytes]:
        for attempt in range(2):
            if self.writer is None:
                self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
            assert self.reader is not None
            head = f"POST {self.path} HTTP/1.1\r\nHost: {self.host}\r\nContent-Length: {len(body)}\r\n"
            head += "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n"
            try:
                self.writer.write(head.encode() + body)
                raw = await self.reader.readuntil(b"\r\n\r\n")
            except (ConnectionError, asyncio.IncompleteReadError):
                await self.close()
                if attempt:
                    raise
                continue
            lines = raw.decode("latin-1").split("\r\n")
            status = int(lines[0].split(" ", 2)[1])
            hdrs = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:] if ln)}
            content = await self.reader.readexactly(int(hdrs.get("content-length", "0")))
            if hdrs.get("connection", "").lower() == "close":
                await self.close()
            return status, hdrs, content
        raise RuntimeError("unreachable")

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            with contextlib.suppress(Exception):
                await self.writer.wait_closed()
        self.reader = self.writer = None


async def _logger(
    url: str,
    key: str,
    source: PacketSource,
    state: dict[str, tuple[int, float]],
    stop_at: float,
    lat: list[float],
    interval_s: float | None,
) -> int:
    """One logger sending consecutive 10 s packets until ``stop_at``, continuing from ``state[key]``
    (next seq, next packet start); returns the packets acknowledged."""
    headers = {"Content-Type": "application/msgpack", "X-Device-Key": key}
    seq, t_next = state[key]
    acked = 0
    client = RawHttp(url)
    try:
        # open loop: each logger starts at a random phase of its interval, as real trucks do
        next_t = time.perf_counter() + (
            np.random.default_rng(seq + hash(key) % 10_000).uniform(0, interval_s) if interval_s is not None else 0.0
        )
        body = source.body(seq, t_next)
        while time.perf_counter() < stop_at:
            t0 = time.perf_counter()
            if interval_s is not None:
                delay = next_t - t0
                if delay > 0:
                    await asyncio.sleep(delay)
                t0 = next_t  # latency from the scheduled send time: a late send counts (no coordinated omission)
                next_t += interval_s
            status, hdrs, content = await asyncio.wait_for(client.post(body, headers), 60)
            if status in (200, 201):
                lat.append(time.perf_counter() - t0)
                acked += 1
                seq, t_next = seq + 1, t_next + 10.0
                body = source.body(seq, t_next)
            elif status in (429, 503):
                await asyncio.sleep(float(hdrs.get("retry-after", "0.1")))
            else:
                raise RuntimeError(f"unexpected {status}: {content[:200]!r}")
    finally:
        await client.close()
    state[key] = (seq, t_next)
    return acked


def _client_proc(args: tuple) -> tuple[list[float], int, float, float, dict[str, tuple[int, float]]]:
    url, keys, seconds, interval_s, state, seed, start_at = args
    rng = np.random.default_rng(seed)
    sources = [PacketSource(rng) for _ in keys]
    lat: list[float] = []
    time.sleep(max(0.0, start_at - time.time()))  # every client process starts together, imports done
    cpu0 = time.process_time()

    async def main() -> tuple[int, float]:
        start = time.perf_counter()
        stop_at = start + seconds
        acked = await asyncio.gather(
            *[_logger(url, k, src, state, stop_at, lat, interval_s) for k, src in zip(keys, sources, strict=True)]
        )
        return sum(acked), time.perf_counter() - start

    n, elapsed = asyncio.run(main())
    return lat, n, elapsed, time.process_time() - cpu0, state


def cpu_seconds(server_pid: int, dbname: str) -> tuple[float, float]:
    """CPU seconds used so far by the API processes and by the PostgreSQL backends of the database."""
    import psutil

    api = pg = 0.0
    procs = [psutil.Process(server_pid), *psutil.Process(server_pid).children(recursive=True)]
    for p in procs:
        with contextlib.suppress(psutil.Error):
            t = p.cpu_times()
            api += t.user + t.system
    for p in psutil.process_iter(["cmdline"]):
        with contextlib.suppress(psutil.Error):
            cmd = " ".join(p.info["cmdline"] or [])
            if cmd.startswith("postgres:") and f" {dbname} " in cmd:
                t = p.cpu_times()
                pg += t.user + t.system
    return api, pg


def measured(fn: Any, server_pid: int, dbname: str) -> dict:
    """Run a phase and add the API's and PostgreSQL's CPU per packet to its figures."""
    api0, pg0 = cpu_seconds(server_pid, dbname)
    out = fn()
    api1, pg1 = cpu_seconds(server_pid, dbname)
    n = max(out["packets"], 1)
    return {**out, "api_cpu_ms_per_packet": 1000 * (api1 - api0) / n, "pg_cpu_ms_per_packet": 1000 * (pg1 - pg0) / n}


def start_state(keys: list[str]) -> dict[str, tuple[int, float]]:
    """Every logger's first seq and packet start: 200 days ago, the loggers 1e5 s apart."""
    t_base = time.time() - 200 * 86400
    return {k: (0, t_base + i * 1e5) for i, k in enumerate(keys)}


def run_phase(
    url: str,
    keys: list[str],
    seconds: float,
    interval_s: float | None,
    state: dict[str, tuple[int, float]],
    procs: int,
) -> dict:
    """One load phase; ``state`` is advanced so the next phase continues every logger's trip."""
    chunks = [keys[i::procs] for i in range(procs)]
    start_at = time.time() + CLIENT_START_S
    with mp.get_context("spawn").Pool(procs) as pool:
        res = pool.map(
            _client_proc,
            [(url, c, seconds, interval_s, {k: state[k] for k in c}, 100 + i, start_at) for i, c in enumerate(chunks)],
        )
    for r in res:
        state.update(r[4])
    lat = sorted(x for r in res for x in r[0])
    n = sum(r[1] for r in res)
    elapsed = max(r[2] for r in res)
    per_packet = round(SAMPLES_PER_SECOND * 10)
    return {
        "packets": n,
        "elapsed_s": elapsed,
        "packets_per_s": n / elapsed,
        "samples_per_s": n * per_packet / elapsed,
        "p50_ms": 1000 * lat[len(lat) // 2] if lat else float("nan"),
        "p99_ms": 1000 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else float("nan"),
        "client_cpu_ms_per_packet": 1000 * sum(r[3] for r in res) / max(n, 1),
    }


def copy_reference(url: str, n_packets: int) -> float:
    """Rows/s of a bare psycopg binary ``COPY`` of the same samples: one row (trip, signal id, t, v) per
    sample into an unindexed table, the tuples built with numpy so Python is not the bottleneck."""
    import psycopg

    rng = np.random.default_rng(7)
    names = {n: k for k, n in enumerate(STREAMED_SIGNALS)}
    sig, ts, vs = [], [], []
    for k in range(n_packets):
        for name, c in make_packet(k, 1.6e9 + 10 * k, rng)["signals"].items():
            t = np.frombuffer(c["t"], "<f8")
            sig.append(np.full(t.size, names[name], np.int16))
            ts.append(t)
            vs.append(np.frombuffer(c["v"], "<f8"))
    n = sum(x.size for x in ts)
    row = np.dtype(
        [
            ("nf", ">i2"),
            ("l1", ">i4"),
            ("trip", ">i8"),
            ("l2", ">i4"),
            ("sig", ">i2"),
            ("l3", ">i4"),
            ("t", ">f8"),
            ("l4", ">i4"),
            ("v", ">f8"),
        ]
    )
    rows = np.zeros(n, row)
    rows["nf"], rows["l1"], rows["trip"], rows["l2"], rows["l3"], rows["l4"] = 4, 8, 1, 2, 8, 8
    rows["sig"], rows["t"], rows["v"] = np.concatenate(sig), np.concatenate(ts), np.concatenate(vs)
    payload = b"PGCOPY\n\xff\r\n\x00" + b"\x00" * 8 + rows.tobytes() + b"\xff\xff"
    dsn = url.replace("postgresql+psycopg://", "postgresql://")
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute(
            "CREATE TABLE IF NOT EXISTS copy_ref (trip_id bigint, signal smallint, t double precision,"
            " v double precision)"
        )
        rates = []
        for _ in range(3):
            conn.execute("TRUNCATE copy_ref")
            t0 = time.perf_counter()
            with (
                conn.cursor() as cur,
                cur.copy("COPY copy_ref (trip_id, signal, t, v) FROM STDIN (FORMAT BINARY)") as cp,
            ):
                for off in range(0, len(payload), 1 << 20):
                    cp.write(payload[off : off + (1 << 20)])
            rates.append(n / (time.perf_counter() - t0))
        # its ≈ 0.2 GB of WAL would otherwise make the next phase pay for the checkpoint it triggers
        conn.execute("DROP TABLE copy_ref")
        conn.execute("CHECKPOINT")
        return statistics.median(rates)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--loggers", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--server-workers", type=int, default=2)
    ap.add_argument("--client-procs", type=int, default=2)
    ap.add_argument("--port", type=int, default=18765)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()

    load_start = os.getloadavg()
    url = create_database()
    env = {
        **os.environ,
        "HAULWISE_DATABASE_URL": url,
        "HAULWISE_RATE_LIMIT_PACKETS_PER_S": "1000",
        "HAULWISE_RATE_LIMIT_BURST": "100000",
        "HAULWISE_RATE_LIMIT_SAMPLES_PER_S": "1e9",
        "HAULWISE_RATE_LIMIT_BYTES_PER_S": "1e10",
        "HAULWISE_MAX_INFLIGHT_REQUESTS": "512",
        "HAULWISE_LOG_LEVEL": "WARNING",
    }
    server = None
    try:
        from service import migrate

        migrate.upgrade(url)
        keys = setup_fleet(url, a.loggers)
        server = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--port", str(a.port), "--workers", str(a.server_workers)],
            env=env,
            cwd=ROOT,
            start_new_session=True,
        )
        import httpx

        base = f"http://127.0.0.1:{a.port}"
        for _ in range(100):
            try:
                if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.2)
        ingest = base + "/v1/ingest/packets"
        state = start_state(keys)
        run_phase(ingest, keys, 3.0, None, state, a.client_procs)  # warm-up: trips open, caches and pools
        # every closed-loop run is followed by the COPY reference, so each ratio compares like with like
        closed, copies = [], []
        dbname = url.rsplit("/", 1)[1]
        for _ in range(a.repeats):
            closed.append(
                measured(lambda: run_phase(ingest, keys, a.seconds, None, state, a.client_procs), server.pid, dbname)
            )
            copies.append(copy_reference(url, 200))
        best = statistics.median([c["samples_per_s"] for c in closed])
        pkt_rate = statistics.median([c["packets_per_s"] for c in closed])
        copy_rate = statistics.median(copies)
        ratio = statistics.median([c["samples_per_s"] / r for c, r in zip(closed, copies, strict=True)])
        half_interval = a.loggers / (pkt_rate / 2)
        half = run_phase(ingest, keys, a.seconds, half_interval, state, a.client_procs)
        load_end = os.getloadavg()
        print(
            f"loggers={a.loggers} server_workers={a.server_workers} client_procs={a.client_procs} "
            f"samples/packet={round(SAMPLES_PER_SECOND * 10)} phase={a.seconds:g}s repeats={a.repeats}"
        )
        for i, (c, r) in enumerate(zip(closed, copies, strict=True)):
            print(
                f"  closed-loop run {i + 1}: {c['samples_per_s']:,.0f} samples/s, {c['packets_per_s']:.1f} "
                f"packets/s, p50 {c['p50_ms']:.1f} ms, p99 {c['p99_ms']:.1f} ms; COPY after it {r:,.0f} rows/s "
                f"(ratio {c['samples_per_s'] / r:.2f}); CPU per packet: API {c['api_cpu_ms_per_packet']:.2f} ms, "
                f"PostgreSQL {c['pg_cpu_ms_per_packet']:.2f} ms, load clients {c['client_cpu_ms_per_packet']:.2f} ms"
            )
        print(
            f"sustained durable ingest (median): {best:,.0f} samples/s, {pkt_rate:.1f} packets/s "
            f"(≈ {best / SAMPLES_PER_SECOND:,.0f} trucks driving)"
        )
        print(f"reference bare psycopg binary COPY, one row per sample, no indexes (median): {copy_rate:,.0f} rows/s")
        print(f"ratio service / COPY (median of the per-run ratios): {ratio:.2f}")
        print(
            f"open loop at half load ({half['packets_per_s']:.1f} packets/s): p50 {half['p50_ms']:.1f} ms, "
            f"p99 {half['p99_ms']:.1f} ms"
        )
        print(
            "load average (1, 5, 15 min) at start: {:.2f} {:.2f} {:.2f}; at end: {:.2f} {:.2f} {:.2f}".format(
                *load_start, *load_end
            )
        )
        checks = [
            ("samples/s >= 1,000,000", best >= 1e6),
            ("ratio >= 0.40", ratio >= 0.4),
            ("p99 at half load < 250 ms", half["p99_ms"] < 250),
        ]
        print("targets: " + "; ".join(f"{name}: {'met' if ok else 'NOT met'}" for name, ok in checks))
    finally:
        if server is not None:
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(timeout=20)
        drop_database(url)
    return 0


if __name__ == "__main__":
    sys.exit(main())
