"""``haulwise simulate-fleet --post``: an emulated fleet registered through the admin API and sending
its trips through the ingest API exactly as real loggers would (10 s packets, a flaky link that
reorders and duplicates packets, retries with the same ``seq``).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, cast

import httpx
import numpy as np

from pipelines.emulator.fleet import FleetConfig, build_trucks, simulate_fleet
from pipelines.emulator.logger import transmit
from pipelines.packets import packetize
from service.errors import Forbidden, Unauthorized
from service.loggerclient import LoggerClient, SendReport, encode_packet


@dataclass
class Registered:
    fleet_id: int
    trucks: dict[str, dict[str, Any]]  # registration → {"id", "device_key", "driver_id"}


@dataclass
class PostSummary:
    fleet_id: int
    trucks: int = 0
    trips: int = 0
    packets: int = 0
    report: SendReport = field(default_factory=SendReport)
    trip_ids: set[int] = field(default_factory=set)
    truth_fuel_l: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        r = self.report
        return {
            "fleet_id": self.fleet_id,
            "trucks": self.trucks,
            "trips_simulated": self.trips,
            "trips_created": len(self.trip_ids),
            "packets_sent": self.packets,
            "accepted": r.accepted,
            "duplicate": r.duplicate,
            "rejected": r.rejected,
            "gave_up": r.gave_up,
            "retries": r.retries,
            "samples": r.samples,
            "true_fuel_used_l": round(self.truth_fuel_l, 3),
        }


def register_fleet(http: httpx.Client, config: FleetConfig, fleet_name: str) -> Registered:
    """Create the fleet, its trucks (with their TruckSpec), drivers, assignments and devices."""

    def post(path: str, body: dict[str, Any]) -> dict[str, Any]:
        r = http.post(path, json=body)
        if r.status_code == 401:
            raise Unauthorized(
                f"{http.base_url} refused the admin token (HTTP 401): give a global admin token as --admin-token "
                "(make one with `haulwise admin create-token --role admin`; `make run` keeps it in var/admin-token)"
            )
        if r.status_code == 403:
            raise Forbidden(
                f"{http.base_url} answered HTTP 403 for {path}: --admin-token must be a global admin token "
                "(created without --fleet)"
            )
        if r.status_code >= 300:
            raise RuntimeError(f"POST {path} failed: HTTP {r.status_code} {r.text[:300]}")
        doc: dict[str, Any] = r.json()
        return doc

    fleet = post("/v1/admin/fleets", {"name": fleet_name})
    trucks: dict[str, dict[str, Any]] = {}
    for t in build_trucks(config):
        spec = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(t.spec).items()}
        truck = post("/v1/admin/trucks", {"fleet": str(fleet["id"]), "registration": t.registration, "spec": spec})
        driver = post("/v1/admin/drivers", {"fleet": str(fleet["id"]), "name": t.driver})
        post("/v1/admin/assignments", {"truck": str(truck["id"]), "driver": str(driver["id"]), "from_s": 0.0})
        dev = post("/v1/admin/devices", {"truck": str(truck["id"])})
        trucks[t.registration] = {
            "id": truck["id"],
            "device_key": dev["secret"],
            "driver_id": driver["id"],
            "style": t.style.name,
        }
    return Registered(fleet["id"], trucks)


def post_fleet(
    base_url: str,
    admin_token: str,
    config: FleetConfig,
    *,
    fleet_name: str | None = None,
    threads: int = 4,
    packet_s: float = 10.0,
    flaky_link: bool = True,
    progress: Callable[[PostSummary, int], None] | None = None,
) -> PostSummary:
    """Simulate ``config`` and deliver it to the service at ``base_url``; returns what happened.

    ``progress(summary, trips_delivered)`` is called after each trip's packets are delivered (and once
    with 0 after registration), from the sending threads (serialised)."""
    name = fleet_name or f"Emulated fleet (seed {config.seed})"
    headers = {"Authorization": f"Bearer {admin_token}"}
    with httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=60) as http:
        reg = register_fleet(http, config, name)
        summary = PostSummary(reg.fleet_id, trucks=len(reg.trucks))
        seqs: Counter[str] = Counter()
        lock = threading.Lock()
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, 99]))
        clients = {r: LoggerClient(base_url, t["device_key"]) for r, t in reg.trucks.items()}
        delivered = [0]
        if progress is not None:
            progress(summary, 0)

        def deliver(reg_no: str, packets: list[dict[str, Any]], mass_kg: float | None) -> None:
            rep = SendReport()
            trip_ids: Counter[int] = Counter()
            client = clients[reg_no]
            for pkt in packets:
                body = encode_packet(pkt, client.encoding, client.compress)
                before = rep.accepted + rep.duplicate
                client.send(pkt, rep, body)
                if rep.accepted + rep.duplicate > before and rep.last_trip_ids:
                    trip_ids.update(rep.last_trip_ids)
            if mass_kg is not None and trip_ids:
                trip_id = trip_ids.most_common(1)[0][0]
                for attempt in range(10):  # 503 (busy) and 429 are retried like every logger request
                    r = http.put(f"/v1/admin/trips/{trip_id}/weighbridge", json={"mass_kg": mass_kg})
                    if r.status_code not in (429, 503):
                        break
                    time.sleep(float(r.headers.get("retry-after", "1")) * (1 + attempt / 4))
                r.raise_for_status()
            with lock:
                summary.report.merge(rep)
                summary.trip_ids.update(trip_ids)
                delivered[0] += 1
                if progress is not None:
                    progress(summary, delivered[0])

        futures: deque[Future[None]] = deque()
        with ThreadPoolExecutor(max_workers=threads) as pool:
            for trip in simulate_fleet(config):
                while len(futures) >= 2 * threads:  # back-pressure: hold at most two trips' packets per sender
                    futures.popleft().result()
                packets = packetize(trip.raw, packet_s, first_seq=seqs[trip.truck])
                seqs[trip.truck] += len(packets)
                sent = transmit(packets, rng) if flaky_link else packets
                summary.trips += 1
                summary.packets += len(sent)
                summary.truth_fuel_l += float(trip.truth.summary["fuel_used_l"])
                # the weighbridge ticket (0.1 kg) as the archive records it
                mass = cast(float | None, trip.raw.meta.get("weighbridge_mass_kg"))
                futures.append(pool.submit(deliver, trip.truck, sent, mass))
            for f in futures:
                f.result()
        for c in clients.values():
            c.close()
    return summary
