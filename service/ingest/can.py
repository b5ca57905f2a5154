"""Raw CAN frames in ingest (issue 11): decode with the project FMS DBC, store losslessly, re-decode.

Decoded frames become ordinary Table 2-1 signals (a ``source="can"`` sample block), so every
downstream step works unchanged; the raw frames are kept in ``can_blocks`` so a trip can be decoded
again after a DBC change (:func:`redecode_trip`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from pipelines.can import decode as can_decode
from pipelines.can.dbc import dbc_version
from pipelines.can.frames import Frames, concat_frames
from service.ingest.blocks import encode_block
from service.models import CanBlock, Driver, SampleBlock, Trip


@dataclass(frozen=True)
class DecodedFrames:
    signals: dict[str, tuple[np.ndarray, np.ndarray]]
    counts: dict[str, int]
    driver_ids: list[tuple[float, str]] = field(default_factory=list)


def decode(frames: Frames, rejects: list[dict[str, Any]] | None = None) -> DecodedFrames:
    """Decode a batch; ``counts`` adds the frames rejected at parse time (``invalid``)."""
    res = can_decode.decode_frames(frames)
    counts = {k: int(v) for k, v in res.counts.items()}
    counts["invalid"] = len(rejects or [])
    order = np.diff(frames.t_s) < 0 if len(frames) > 1 else np.zeros(0, bool)
    counts["out_of_order"] = int(order.sum())
    signals = {n: (np.asarray(t, np.float64), np.asarray(v, np.float64)) for n, (t, v) in res.signals.items()}
    return DecodedFrames(signals, counts, can_decode.driver_changes(res.driver_ids))


def encode_frames(frames: Frames) -> bytes:
    return msgpack.packb(
        {
            "t": np.ascontiguousarray(frames.t_s, "<f8").tobytes(),
            "id": np.ascontiguousarray(frames.can_id, "<u4").tobytes(),
            "dlc": np.ascontiguousarray(frames.dlc, "u1").tobytes(),
            "d": np.ascontiguousarray(frames.data, "u1").tobytes(),
        },
        use_bin_type=True,
    )


def decode_stored_frames(data: bytes) -> Frames:
    d = msgpack.unpackb(data, raw=False)
    t = np.frombuffer(d["t"], "<f8").astype(np.float64)
    return Frames(
        t,
        np.frombuffer(d["id"], "<u4").astype(np.uint32),
        np.frombuffer(d["dlc"], "u1").copy(),
        np.frombuffer(d["d"], "u1").reshape(-1, 8).copy(),
    )


def store_frames(
    session: Session, packet_id: int, trip_ids: np.ndarray, trips: list[Trip], frames: Frames, counts: dict[str, int]
) -> None:
    """One ``can_blocks`` row per trip the frames fall in (``trip_ids[i]`` indexes ``trips``)."""
    version = dbc_version()
    for k in np.unique(trip_ids):
        sel = np.flatnonzero(trip_ids == k)
        part = frames.take(sel)
        session.execute(
            CanBlock.__table__.insert().values(
                packet_id=packet_id,
                trip_id=trips[int(k)].id,
                t_first=float(part.t_s.min()),
                t_last=float(part.t_s.max()),
                n=len(part),
                dbc_version=version,
                counts=counts,
                data=encode_frames(part),
            )
        )


def apply_driver_ids(session: Session, trip: Trip, driver_ids: list[tuple[float, str]]) -> None:
    """A driver card seen on the bus (DI) names the trip's driver; unknown cards get a driver record."""
    if not driver_ids:
        return
    card = driver_ids[0][1].strip()
    if not card:
        return
    driver = session.scalar(select(Driver).where(Driver.fleet_id == trip.fleet_id, Driver.card_id == card))
    if driver is None:
        driver = Driver(fleet_id=trip.fleet_id, name=f"Driver card {card}", card_id=card)
        session.add(driver)
        session.flush()
    trip.driver_id = driver.id


def redecode_trip(session: Session, trip_id: int) -> dict[str, Any]:
    """Rebuild the trip's CAN-decoded signals from its stored raw frames with the current DBC.

    Decoding the whole trip at once also reassembles multi-packet messages that were split across
    ingest packets.
    """
    rows = session.execute(
        select(CanBlock.id, CanBlock.packet_id, CanBlock.data)
        .where(CanBlock.trip_id == trip_id)
        .order_by(CanBlock.t_first, CanBlock.id)
    ).all()
    if not rows:
        return {"trip_id": trip_id, "frames": 0, "samples": 0, "dbc_version": dbc_version()}
    frames = concat_frames([decode_stored_frames(r.data) for r in rows]).sorted_by_time()
    dec = decode(frames)
    session.execute(delete(SampleBlock).where(SampleBlock.trip_id == trip_id, SampleBlock.source == "can"))
    n = sum(int(t.shape[0]) for t, _ in dec.signals.values())
    if n:
        session.execute(
            SampleBlock.__table__.insert().values(
                packet_id=rows[0].packet_id,
                trip_id=trip_id,
                t_first=float(min(t[0] for t, _ in dec.signals.values() if len(t))),
                t_last=float(max(t[-1] for t, _ in dec.signals.values() if len(t))),
                n=n,
                signals=",".join(sorted(dec.signals)),
                source="can",
                data=encode_block(dec.signals),
            )
        )
    version = dbc_version()
    for r in rows:
        session.execute(CanBlock.__table__.update().where(CanBlock.id == r.id).values(dbc_version=version))
    trip = session.get(Trip, trip_id)
    if trip is not None:
        apply_driver_ids(session, trip, dec.driver_ids)
        session.flush()
        trip.n_samples = int(
            session.scalar(select(func.coalesce(func.sum(SampleBlock.n), 0)).where(SampleBlock.trip_id == trip_id)) or 0
        )
    return {"trip_id": trip_id, "frames": len(frames), "samples": n, "dbc_version": version, "counts": dec.counts}


IMPORT_DEVICE_PREFIX = "import-"


def import_device(session: Session, truck_id: int) -> Any:
    """The truck's import pseudo-device (no usable key) that owns packets made from CAN log files."""
    from service.models import Device

    prefix = f"{IMPORT_DEVICE_PREFIX}{truck_id}"
    dev = session.scalar(select(Device).where(Device.key_prefix == prefix))
    if dev is None:
        dev = Device(truck_id=truck_id, key_prefix=prefix, key_hash="!")  # "!" never matches a sha256 digest
        session.add(dev)
        session.flush()
    return dev


def import_frames(
    session: Session, truck_id: int, frames: Frames, *, packet_s: float = 10.0, idle_gap_s: float, tz: str
) -> dict[str, Any]:
    """Store a CAN log as the truck's trips: 10 s packets through the ingest path, then each trip
    re-decoded whole (multi-packet messages reassembled) and closed with its pipeline queued."""
    from service.ingest.service import enqueue_pipeline, store_packet
    from service.ingest.wire import ParsedPacket
    from service.models import Packet, TripStatus

    dev = import_device(session, truck_id)
    seq0 = int(session.scalar(select(func.coalesce(func.max(Packet.seq), -1)).where(Packet.device_id == dev.id)))
    frames = frames.sorted_by_time()
    if not len(frames):
        raise ValueError("the CAN log holds no 29-bit frames to import")
    edges = np.arange(frames.t_s[0], frames.t_s[-1] + packet_s, packet_s)
    idx = np.searchsorted(frames.t_s, edges)
    trip_ids: set[int] = set()
    n_packets = 0
    for k in range(len(edges) - 1):
        part = frames.take(np.arange(idx[k], idx[k + 1]))
        if not len(part):
            continue
        n_packets += 1
        pkt = ParsedPacket(seq=seq0 + n_packets, signals={}, can_frames=part)
        res = store_packet(session, dev.id, truck_id, pkt, idle_gap_s=idle_gap_s, tz=tz, can=decode(part))
        trip_ids.update(res.trip_ids)
    out = []
    for trip_id in sorted(trip_ids):
        out.append(redecode_trip(session, trip_id))
        trip = session.get(Trip, trip_id)
        if trip is not None and trip.status != TripStatus.CLOSED:
            trip.status = TripStatus.CLOSED
            trip.end_s = trip.last_sample_s
        if trip is not None:
            enqueue_pipeline(session, trip_id, trip.fleet_id)
    return {"truck_id": truck_id, "frames": len(frames), "packets": n_packets, "trips": out}
