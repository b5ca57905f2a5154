"""``haulwise serve`` under hostile clients (issue 17 items 4–7), on SQLite and PostgreSQL.

Each test starts the real server (``python -m service.cli serve``, one process) on a free port of
127.0.0.1 against the test database, and attacks it: slow-loris headers and bodies with and without
a device key, a 50 MB header, thousands of idle connections, uploads cut off mid-body, gzip bombs
and bodies of 100 k unknown signals. Limits are set small through ``HAULWISE_*`` so the tests are
quick; the mechanisms are the production ones (``service/server.py``, ``service/ingest``).

Memory bound (documented in the README): rejecting a 30 kB gzip body that inflates to 31.6 MB of
JSON numbers — alone, or four at once — raises the server's peak RSS by at most
``BOMB_RSS_BOUND_MB``; such a body is refused after counting its first ``3 × max samples`` values.
"""

from __future__ import annotations

import contextlib
import gzip
import os
import re
import select
import socket
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import msgpack
import numpy as np

from tests.service.factories import make_packet

ROOT = Path(__file__).resolve().parents[2]
URL = "/v1/ingest/packets"
FEW = ("wheel_speed", "engine_speed")
BOMB_RSS_BOUND_MB = 32.0


@dataclass
class Served:
    base: str
    host: str
    port: int
    proc: subprocess.Popen[bytes]
    stderr: Path

    def log(self) -> str:
        return self.stderr.read_text(errors="replace")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def serve(db_url: str, tmp_path: Path, **env: str) -> Iterator[Served]:
    port = _free_port()
    err = tmp_path / f"server-{port}.log"
    full_env = {
        **os.environ,
        "HAULWISE_DATABASE_URL": db_url,
        "HAULWISE_ARCHIVE_DIR": str(tmp_path / "archive"),
        "HAULWISE_LOG_JSON": "false",
        "HAULWISE_RATE_LIMIT_PACKETS_PER_S": "1000",
        "HAULWISE_RATE_LIMIT_BURST": "10000",
        **env,
    }
    with err.open("wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--port", str(port)],
            env=full_env,
            cwd=ROOT,
            stdout=fh,
            stderr=subprocess.STDOUT,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        else:
            raise RuntimeError("server did not start:\n" + err.read_text())
        yield Served(base, "127.0.0.1", port, proc, err)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def post_packet(s: Served, fleet: Any, seq: int, t0: float, rng: np.random.Generator, timeout: float = 5.0) -> int:
    r = httpx.post(
        s.base + URL, json=make_packet(seq, t0 + 10 * seq, rng, signals=FEW), headers=fleet.dev, timeout=timeout
    )
    return r.status_code


def _read_status(sock: socket.socket, timeout: float) -> int | None:
    """The HTTP status the server sent on ``sock`` within ``timeout``, or None if it only closed."""
    sock.settimeout(timeout)
    try:
        data = sock.recv(4096)
    except (TimeoutError, ConnectionError):
        return None
    m = re.match(rb"HTTP/1\.[01] (\d{3})", data)
    return int(m.group(1)) if m else None


class Trickle:
    """Sockets that send a request one byte every ``period_s`` (a slow-loris client)."""

    def __init__(self, s: Served, n: int, head: bytes, tail: bytes, period_s: float = 2.0) -> None:
        self.socks = []
        for _ in range(n):
            c = socket.create_connection((s.host, s.port))
            c.sendall(head)
            self.socks.append(c)
        self.tail, self.period_s = tail, period_s
        self.stop = threading.Event()
        self.statuses: dict[int, int | None] = {}
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        k = 0
        while not self.stop.wait(self.period_s) and k < len(self.tail):
            for i, c in enumerate(self.socks):
                if i in self.statuses:
                    continue
                readable, _, _ = select.select([c], [], [], 0)
                if readable:
                    self.statuses[i] = _read_status(c, 1.0)
                    continue
                with contextlib.suppress(OSError):
                    c.send(self.tail[k : k + 1])
            k += 1

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)
        for c in self.socks:
            c.close()


def test_slow_clients_cannot_exhaust_ingest_slots(db_url, engine, fleet, tmp_path):
    rng = np.random.default_rng(1)
    t0 = time.time() - 3600
    env = {"HAULWISE_HEADER_TIMEOUT_S": "3", "HAULWISE_BODY_TIMEOUT_S": "4", "HAULWISE_MAX_INFLIGHT_REQUESTS": "8"}
    with serve(db_url, tmp_path, **env) as s:
        head = b"POST /v1/ingest/packets HTTP/1.1\r\nHost: x\r\n"
        no_key = Trickle(s, 64, head, b"Content-Type: application/json\r\n" * 50)  # headers never complete
        keyed_head = (
            head
            + f"X-Device-Key: {fleet.device_key}\r\nContent-Type: application/json\r\n"
            "Content-Length: 10000\r\n\r\n".encode()
        )
        keyed = Trickle(s, 64, keyed_head, b"{" + b" " * 9999)  # a valid key, then a body a byte every 2 s
        bodies_without_key = [socket.create_connection((s.host, s.port)) for _ in range(64)]
        for c in bodies_without_key:
            c.sendall(head + b"Content-Type: application/json\r\nContent-Length: 10000\r\n\r\n{")
        try:
            # 72 slow requests hold sockets, none holds an in-flight slot: every packet is accepted
            statuses = [post_packet(s, fleet, seq, t0, rng) for seq in range(20)]
            assert statuses == [201] * 20
            # without a key the body is never read: 401 at once
            assert [_read_status(c, 5.0) for c in bodies_without_key] == [401] * 64
            time.sleep(6.0)  # past both deadlines (a byte every 2 s keeps neither alive)
            assert [post_packet(s, fleet, 100 + seq, t0, rng) for seq in range(5)] == [201] * 5
        finally:
            no_key.close()
            keyed.close()
            for c in bodies_without_key:
                c.close()
        assert set(no_key.statuses.values()) <= {408, None} and len(no_key.statuses) == 64
        assert set(keyed.statuses.values()) == {408} and len(keyed.statuses) == 64
        assert "Traceback" not in s.log()


def test_huge_header_is_refused_before_it_is_buffered(db_url, engine, tmp_path):
    with serve(db_url, tmp_path) as s:
        c = socket.socket()
        c.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 65536)  # keep the kernel from absorbing megabytes
        c.connect((s.host, s.port))
        c.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: ")
        chunk = b"a" * 65536
        sent, status = 0, None
        with contextlib.suppress(OSError):
            while sent < 50 * 1024 * 1024:
                readable, _, _ = select.select([c], [], [], 0)
                if readable:
                    break
                c.sendall(chunk)
                sent += len(chunk)
        status = _read_status(c, 5.0)
        c.close()
        assert status == 431
        # refused long before 50 MB: what was sent beyond the 16 KiB limit sat in socket buffers
        assert sent < 8 * 1024 * 1024, f"the server took {sent} bytes of header before refusing"
        assert httpx.get(s.base + "/healthz").status_code == 200


def _server_connections(s: Served) -> int:
    import psutil

    return sum(
        1
        for c in psutil.Process(s.proc.pid).net_connections(kind="tcp")
        if c.status == psutil.CONN_ESTABLISHED and c.laddr and c.laddr.port == s.port
    )


def test_idle_connections_are_capped_and_closed(db_url, engine, fleet, tmp_path):
    rng = np.random.default_rng(2)
    t0 = time.time() - 3600
    env = {"HAULWISE_MAX_CONNECTIONS": "200", "HAULWISE_HEADER_TIMEOUT_S": "3"}
    with serve(db_url, tmp_path, **env) as s:
        idle = []
        for _ in range(16_000):  # the 16 k, eighty times the cap
            with contextlib.suppress(OSError):
                idle.append(socket.create_connection((s.host, s.port), timeout=5))
        try:
            time.sleep(0.5)
            assert _server_connections(s) <= 201
            assert post_packet(s, fleet, 0, t0, rng) == 201  # a newcomer still gets in (an idle one makes room)
            time.sleep(4.0)  # past the header deadline: the idle ones are gone
            assert _server_connections(s) <= 2
            assert post_packet(s, fleet, 1, t0, rng) == 201
        finally:
            for c in idle:
                c.close()


def test_client_disconnect_mid_upload_is_a_499_without_traceback(db_url, engine, fleet, tmp_path):
    with serve(db_url, tmp_path) as s:
        for _ in range(3):
            c = socket.create_connection((s.host, s.port))
            c.sendall(
                f"POST /v1/ingest/packets HTTP/1.1\r\nHost: x\r\nX-Device-Key: {fleet.device_key}\r\n"
                "Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n".encode()
                + b'{"seq": 1, "signals": {'
            )
            time.sleep(0.2)
            c.close()
        time.sleep(0.5)
        metrics = httpx.get(s.base + "/metrics").text
        line = next(
            (ln for ln in metrics.splitlines() if 'route="/v1/ingest/packets"' in ln and 'status="499"' in ln), None
        )
        assert line is not None and float(line.rsplit(" ", 1)[1]) == 3.0
        assert 'status="500"' not in metrics
        log = s.log()
        assert "Traceback" not in log and "Exception in ASGI application" not in log


# --------------------------------------------------------------------------------------- memory


def _rss_mb(pid: int, field: str) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise LookupError(field)


def json_number_bomb() -> bytes:
    """30 kB of gzip inflating to 31.6 MB of a JSON packet whose one signal holds millions of numbers."""
    c = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    head = b'{"seq": 1, "signals": {"wheel_speed": {"t": ['
    parts = [c.compress(head)] + [c.compress(b"1.0," * 16384) for _ in range(482)]
    parts += [c.compress(b'1.0], "v": [1.0]}}}'), c.flush()]
    return b"".join(parts)


def test_memory_stays_bounded_for_gzip_bombs_and_huge_signal_maps(db_url, engine, fleet, tmp_path):
    bomb = json_number_bomb()
    assert len(bomb) < 40_000 and len(gzip.decompress(bomb)) > 31_000_000
    headers = {**fleet.dev, "Content-Type": "application/json", "Content-Encoding": "gzip"}
    many = {
        "seq": 2,
        "signals": {f"unknown_signal_{i:06d}": {"t": [1490083200.0], "v": [12.5]} for i in range(100_000)},
    }
    import orjson

    many_json = orjson.dumps(many)
    many_msgpack = msgpack.packb(many)
    assert len(many_json) > 4_000_000
    with serve(db_url, tmp_path) as s:
        rng = np.random.default_rng(3)
        for seq in range(5):  # warm up (imports, pools, caches)
            assert post_packet(s, fleet, 10 + seq, time.time() - 3600, rng) == 201
        pid = s.proc.pid
        before = _rss_mb(pid, "VmRSS")
        Path(f"/proc/{pid}/clear_refs").write_text("5")  # reset the peak (VmHWM) to the current RSS
        r = httpx.post(s.base + URL, content=bomb, headers=headers, timeout=30)
        assert r.status_code == 413 and "values" in r.json()["message"]
        one = _rss_mb(pid, "VmHWM") - before

        def fire() -> int:
            return httpx.post(s.base + URL, content=bomb, headers=headers, timeout=30).status_code

        threads_out: list[int] = []
        ts = [threading.Thread(target=lambda: threads_out.append(fire())) for _ in range(4)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        assert threads_out == [413] * 4
        four = _rss_mb(pid, "VmHWM") - before
        for body, ctype, what in (
            (many_json, "application/json", "objects"),
            (many_msgpack, "application/msgpack", "entries in one object"),
        ):
            r = httpx.post(s.base + URL, content=body, headers={**fleet.dev, "Content-Type": ctype}, timeout=30)
            assert r.status_code == 413 and what in r.json()["message"], r.text
        after_maps = _rss_mb(pid, "VmHWM") - before
    print(f"peak RSS growth: one bomb {one:.1f} MB, four at once {four:.1f} MB, 100 k signals {after_maps:.1f} MB")
    assert one <= BOMB_RSS_BOUND_MB and four <= BOMB_RSS_BOUND_MB and after_maps <= BOMB_RSS_BOUND_MB
