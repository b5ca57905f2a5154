"""Retention of archived raw samples and restore of a trip from its MCAP archive (service/retention)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, select

from pipelines.archive import write_archive
from service.cli import main as cli_main
from service.db import session_scope
from service.errors import Conflict, Unprocessable
from service.models import Packet, SampleBlock, Trip, TripStatus
from service.retention.service import DAY_S, purge_archived_samples, restore_trip
from service.trips.repository import load_raw_trip
from tests.service.factories import make_packet

URL = "/v1/ingest/packets"
FEW = ("wheel_speed", "engine_speed", "accel_pedal", "brake_switch")


def ingest_trip(client: Any, fleet: Any, seq0: int, t0: float, n: int, rng: np.random.Generator) -> int:
    """Post ``n`` packets (ignition on at the first, off at the last) — out of order — and return the trip id."""
    pkts = [
        make_packet(seq0 + i, t0 + 10.0 * i, rng, signals=FEW, ignition_on=i == 0, ignition_off=i == n - 1)
        for i in range(n)
    ]
    trip_ids = set()
    for pkt in pkts[1:] + pkts[:1]:
        r = client.post(URL, json=pkt, headers=fleet.dev)
        assert r.status_code == 201, r.text
        trip_ids.update(r.json()["trip_ids"])
    assert len(trip_ids) == 1
    return trip_ids.pop()


def archive(engine: Any, trip_id: int, path: Path) -> None:
    """What the worker does after the pipeline: write the MCAP archive and record its URI."""
    with session_scope(engine) as s:
        trip = s.get(Trip, trip_id)
        write_archive(load_raw_trip(s, trip), path)
        trip.archive_uri = str(path)


def samples(client: Any, fleet: Any, trip_id: int) -> dict[str, Any]:
    r = client.get(f"/v1/trips/{trip_id}/samples", headers=fleet.h(fleet.manager))
    assert r.status_code == 200, r.text
    return r.json()["signals"]


def n_blocks(engine: Any, trip_id: int) -> int:
    with session_scope(engine) as s:
        return int(s.scalar(select(func.count()).select_from(SampleBlock).where(SampleBlock.trip_id == trip_id)))


@pytest.fixture
def trips(client: Any, fleet: Any, engine: Any, tmp_path: Path) -> dict[str, int]:
    """Three closed trips two hours old: archived, archived with a broken archive, never archived."""
    rng = np.random.default_rng(11)
    t0 = float(int(time.time()) - 7200)
    ids = {
        "archived": ingest_trip(client, fleet, 0, t0, 5, rng),
        "broken": ingest_trip(client, fleet, 10, t0 + 600, 3, rng),
        "unarchived": ingest_trip(client, fleet, 20, t0 + 1200, 3, rng),
    }
    archive(engine, ids["archived"], tmp_path / "a.mcap")
    archive(engine, ids["broken"], tmp_path / "b.mcap")
    (tmp_path / "b.mcap").write_bytes(b"not an archive")
    with session_scope(engine) as s:
        assert all(s.get(Trip, i).status == TripStatus.CLOSED for i in ids.values())
    return ids


def test_purge_deletes_only_old_verified_archived_trips_and_restore_is_exact(client, fleet, engine, trips):
    before = samples(client, fleet, trips["archived"])
    assert sum(len(c["t"]) for c in before.values()) > 0
    with session_scope(engine) as s:
        n_packets = s.scalar(select(func.count()).select_from(Packet))
        block_packets = set(s.scalars(select(SampleBlock.packet_id).where(SampleBlock.trip_id == trips["archived"])))
    # nothing is old enough yet
    with session_scope(engine) as s:
        assert purge_archived_samples(s, older_than_days=1).trips_purged == []
    # a dry run a month later reports without deleting
    later = time.time() + 30 * DAY_S
    with session_scope(engine) as s:
        dry = purge_archived_samples(s, older_than_days=7, now_s=later, dry_run=True)
    assert dry.trips_purged == [trips["archived"]] and n_blocks(engine, trips["archived"]) == len(block_packets)
    with session_scope(engine) as s:
        rep = purge_archived_samples(s, older_than_days=7, now_s=later)
    assert rep.trips_purged == [trips["archived"]]
    assert trips["broken"] in rep.skipped and "unreadable" in rep.skipped[trips["broken"]]
    assert rep.blocks_deleted == len(block_packets)
    assert rep.samples_deleted == sum(len(c["t"]) for n, c in before.items() if n != "ignition")
    assert n_blocks(engine, trips["archived"]) == 0
    assert n_blocks(engine, trips["broken"]) > 0 and n_blocks(engine, trips["unarchived"]) > 0
    assert samples(client, fleet, trips["archived"]) == {}
    with session_scope(engine) as s:  # packets stay: an old retried packet is still a duplicate
        assert s.scalar(select(func.count()).select_from(Packet)) == n_packets

    with session_scope(engine) as s:
        out = restore_trip(s, trips["archived"])
    assert out["samples"] == rep.samples_deleted
    assert samples(client, fleet, trips["archived"]) == before  # bit-exact: JSON floats round-trip exactly
    with session_scope(engine) as s:
        restored_packets = set(s.scalars(select(SampleBlock.packet_id).where(SampleBlock.trip_id == trips["archived"])))
    assert restored_packets == block_packets  # blocks follow the original packets again


def test_restore_refuses_to_double_a_trip_or_restore_without_archive(client, fleet, engine, trips):
    with session_scope(engine) as s, pytest.raises(Conflict, match="still has"):
        restore_trip(s, trips["archived"])
    with session_scope(engine) as s, pytest.raises(Unprocessable, match="archive_uri"):
        restore_trip(s, trips["unarchived"])
    with session_scope(engine) as s, pytest.raises(Unprocessable, match="older_than_days"):
        purge_archived_samples(s, older_than_days=-1)


def test_cli_purge_and_restore(client, fleet, engine, trips, env_settings, capsys):
    assert cli_main(["lifecycle", "purge", "--older-than-days", "0", "--dry-run", "--json"]) == 0
    assert '"trips_purged": 1' in capsys.readouterr().out
    assert n_blocks(engine, trips["archived"]) > 0
    before = samples(client, fleet, trips["archived"])
    assert cli_main(["lifecycle", "purge", "--older-than-days", "0"]) == 0
    assert n_blocks(engine, trips["archived"]) == 0
    assert cli_main(["lifecycle", "restore", str(trips["archived"])]) == 0
    assert "restored" in capsys.readouterr().out
    assert samples(client, fleet, trips["archived"]) == before
