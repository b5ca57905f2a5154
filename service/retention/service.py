"""Retention of raw samples once a trip is archived, and restore of a trip from its archive.

A closed trip whose pipeline has run has an MCAP archive (``trips.archive_uri``, written by the worker:
``service/results/service.py``) holding every raw sample bit-exact. Raw ``sample_blocks`` of such trips
older than the retention period can be deleted from the database (:func:`purge_archived_samples`);
before deleting, the archive is opened and its sample count checked against the trip, so nothing is
deleted that the archive cannot give back. :func:`restore_trip` reads the archive
(:func:`pipelines.archive.read_archive`) and writes the samples back as blocks attached to the trip's
original packets (each sample to the packet whose time range it falls in), so the trip reads back
sample-for-sample as before the purge. The ``packets`` rows are never deleted: they keep ingest idempotent
(a logger retrying an old packet still gets "duplicate").

``haulwise lifecycle purge [--older-than-days N] [--dry-run]`` and ``haulwise lifecycle restore TRIP``
(``service/cli/lifecycle.py``) call :func:`purge_archived_samples` and :func:`restore_trip`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.errors import Conflict, NotFound, Unprocessable
from service.ingest.blocks import encode_block
from service.params import parse_id
from service.retention import repository as repo

DEFAULT_RETENTION_DAYS = 90.0
DAY_S = 86400.0


@dataclass
class PurgeReport:
    """What a retention run did (or, with ``dry_run``, would do)."""

    trips_purged: list[int] = field(default_factory=list)
    blocks_deleted: int = 0
    samples_deleted: int = 0
    skipped: dict[int, str] = field(default_factory=dict)  # trip id → why its samples were kept
    dry_run: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {
            "trips_purged": len(self.trips_purged),
            "trip_ids": self.trips_purged,
            "blocks_deleted": self.blocks_deleted,
            "samples_deleted": self.samples_deleted,
            "skipped": {str(k): v for k, v in self.skipped.items()},
            "dry_run": self.dry_run,
        }


def archive_sample_count(uri: str) -> int:
    """Samples in the archive at ``uri`` (without the ``ignition`` events), reading the whole file."""
    from pipelines.archive import read_archive

    raw = read_archive(uri)
    return sum(len(s) for n, s in raw.signals.items() if n != "ignition")


def purge_archived_samples(
    session: Session, *, older_than_days: float, now_s: float | None = None, dry_run: bool = False, verify: bool = True
) -> PurgeReport:
    """Delete the raw sample blocks of closed, archived trips whose last sample is older than the period.

    ``verify`` opens each archive first and keeps the trip's samples when the archive is missing,
    unreadable or holds a different number of samples than the trip.
    """
    if not np.isfinite(older_than_days) or older_than_days < 0:
        raise Unprocessable(f"older_than_days: expected a finite number >= 0, got {older_than_days!r}")
    now_s = time.time() if now_s is None else now_s
    cutoff = now_s - older_than_days * DAY_S
    report = PurgeReport(dry_run=dry_run)
    for trip_id, uri, n_samples in repo.archived_trips_before(session, cutoff):
        if verify:
            try:
                n_archived = archive_sample_count(uri)
            except Exception as exc:  # noqa: BLE001 - any unreadable archive keeps the samples
                report.skipped[trip_id] = f"archive {uri} unreadable: {exc.__class__.__name__}: {exc}"
                continue
            if n_archived != n_samples:
                report.skipped[trip_id] = f"archive {uri} holds {n_archived} samples, the trip {n_samples}"
                continue
        n_blocks, n_in_blocks = repo.block_counts(session, trip_id)
        report.trips_purged.append(trip_id)
        report.blocks_deleted += n_blocks
        report.samples_deleted += n_in_blocks
        if not dry_run:
            repo.delete_blocks(session, trip_id)
    session.commit()
    return report


def restore_trip(session: Session, trip_id: int, *, uri: str | None = None) -> dict[str, Any]:
    """Write a trip's samples back from its archive (``uri`` overrides ``trips.archive_uri``).

    Each sample goes into the block of the latest packet (of the trip's truck, overlapping the trip)
    whose first timestamp is not after it, so restored blocks follow the original packets. Refuses
    (409) while the trip still has sample blocks, so a restore never doubles a trip.
    """
    from pipelines.archive import read_archive

    trip = repo.get_trip(session, parse_id(trip_id, "trip"))
    if trip is None:
        raise NotFound(f"trip {trip_id} not found")
    uri = uri or trip.archive_uri
    if not uri:
        raise Unprocessable(f"trip {trip_id}: archive_uri is empty; the trip was never archived")
    n_existing, _ = repo.block_counts(session, trip_id)
    if n_existing:
        raise Conflict(f"trip {trip_id} still has {n_existing} sample blocks; restore only after a purge")
    raw = read_archive(uri)
    ids, starts = repo.trip_packets(session, trip)
    if ids.size == 0:
        raise Unprocessable(f"trip {trip_id}: no packets of truck {trip.truck_id} overlap the trip's time range")
    per_packet: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for name, s in raw.signals.items():
        if not len(s):
            continue
        k = np.clip(np.searchsorted(starts, s.t_s, side="right") - 1, 0, ids.size - 1)
        bounds = np.flatnonzero(np.diff(k)) + 1
        for seg in np.split(np.arange(k.size), bounds):
            # k is non-decreasing (sorted t, sorted starts): one run per packet and signal
            per_packet.setdefault(int(ids[k[seg[0]]]), {})[name] = (s.t_s[seg], s.values[seg])
    rows: list[dict[str, Any]] = []
    for packet_id, cols in per_packet.items():
        n = sum(int(t.shape[0]) for name, (t, _v) in cols.items() if name != "ignition")
        rows.append(
            {
                "packet_id": packet_id,
                "trip_id": trip_id,
                "source": "signals",
                "t_first": float(min(t[0] for t, _ in cols.values())),
                "t_last": float(max(t[-1] for t, _ in cols.values())),
                "n": n,
                "signals": ",".join(sorted(cols)),
                "data": encode_block(cols),
            }
        )
    n_samples = sum(int(r["n"]) for r in rows)
    if trip.n_samples != n_samples:
        raise Conflict(
            f"trip {trip_id}: the archive {uri} holds {n_samples} samples but the trip recorded "
            f"{trip.n_samples}; nothing restored"
        )
    repo.insert_blocks(session, rows)
    session.commit()
    return {
        "trip_id": trip_id,
        "archive_uri": uri,
        "blocks": len(rows),
        "samples": n_samples,
        "packets": len(per_packet),
    }


def retention_days_default() -> float:
    """The configured retention, ``HAULWISE_RAW_RETENTION_DAYS`` (settings' ``raw_retention_days``, default 90)."""
    from service.settings import get_settings

    return float(get_settings().raw_retention_days)
