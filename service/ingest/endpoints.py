"""``POST /v1/ingest/packets``: the loggers' endpoint (thin: read, authenticate, limit, store, reply)."""

from __future__ import annotations

import time
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field
from sqlalchemy import select

from service.deps import SettingsDep, current_device
from service.errors import Forbidden, Overloaded, PayloadTooLarge, TooManyRequests
from service.ingest import wire
from service.ingest.service import IngestResult, Outcome, store_packet
from service.models import Truck
from service.observability import PACKETS, REJECTS, SAMPLES

router = APIRouter(prefix="/v1/ingest", tags=["ingest"])


class SignalColumns(BaseModel):
    t: list[float] = Field(description="sample timestamps, epoch seconds, non-decreasing")
    v: list[float] = Field(description="values in the signal's wire unit (pipelines.signals)")


class IgnitionEvent(BaseModel):
    t: float = Field(description="epoch seconds")
    on: bool


class CanFrames(BaseModel):
    t: list[float] = Field(description="frame timestamps, epoch seconds")
    id: list[int] = Field(description="29-bit extended CAN identifiers")
    data: list[str] = Field(description="payload as hex, at most 8 bytes (DLC = len/2)")


class PacketDoc(BaseModel):
    """The logger packet (JSON or msgpack; msgpack may carry t/v as float64 little-endian bin)."""

    seq: int = Field(ge=0, description="device sequence number; a retry reuses it with identical content")
    sent_at: float | None = Field(default=None, description="when the logger sent it (epoch s)")
    truck: str | None = Field(default=None, description="registration the logger is installed in (optional)")
    ignition: list[IgnitionEvent] = Field(default_factory=list)
    signals: dict[str, SignalColumns] = Field(
        default_factory=dict, description="canonical Table 2-1 signal name → columns"
    )
    can_frames: CanFrames | None = None

    model_config = {
        "json_schema_extra": {
            "examples": [
                {
                    "seq": 0,
                    "sent_at": 1490083210.0,
                    "ignition": [{"t": 1490083200.0, "on": True}],
                    "signals": {
                        "wheel_speed": {"t": [1490083200.0, 1490083200.05], "v": [0.0, 0.4]},
                        "engine_speed": {"t": [1490083200.0, 1490083200.02], "v": [612.5, 615.0]},
                    },
                }
            ]
        }
    }


class IngestReply(BaseModel):
    status: Literal["accepted", "duplicate"]
    seq: int
    packet_id: int
    samples: int = Field(description="samples stored by this packet (or by the original, for a duplicate)")
    trip_ids: list[int]
    can: dict[str, int] | None = Field(
        default=None,
        description="per-frame counts when CAN frames were sent: "
        "frames, decoded, unknown_pgn (kept raw), invalid (dropped: DLC > 8, "
        "malformed id or data), truncated_multipacket, out_of_order, …",
    )
    can_rejects: list[dict[str, Any]] | None = Field(
        default=None, description="the dropped frames: index, field, reason (first 20)"
    )


async def _read_limited(request: Request, limit: int) -> bytes:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise PayloadTooLarge(f"body: {declared} bytes exceed the limit of {limit} bytes")
    buf = bytearray()
    async for chunk in request.stream():
        buf += chunk
        if len(buf) > limit:
            raise PayloadTooLarge(f"body: exceeds the limit of {limit} bytes")
    return bytes(buf)


def _ingest_sync(
    request: Request, body: bytes, content_type: str | None, content_encoding: str | None, device_key: str | None
) -> IngestResult:
    app = request.app
    settings = app.state.settings
    with app.state.write_sessions() as session:
        principal = current_device(request, session)
        wait = app.state.rate_limiter.take(principal.device_id)
        if wait > 0:
            raise TooManyRequests(
                f"device {principal.device_id} exceeds {settings.rate_limit_packets_per_s:g} packets/s",
                headers={"Retry-After": str(max(1, int(wait + 0.999)))},
            )
        obj = wire.decode_body(
            body, content_type, content_encoding, max_decompressed_bytes=settings.max_decompressed_bytes
        )
        pkt = wire.parse_packet(
            obj,
            now_s=time.time(),
            future_tolerance_s=settings.future_tolerance_s,
            earliest_s=settings.earliest_timestamp_s,
            max_samples=settings.max_samples_per_packet,
        )
        if pkt.truck is not None:
            reg = session.scalar(select(Truck.registration).where(Truck.id == principal.truck_id))
            if reg != pkt.truck:
                raise Forbidden(f"truck: this device key belongs to truck {reg!r}, not {pkt.truck!r}")
        can, can_counts = None, None
        if pkt.can_frames is not None:
            from service.ingest.can import decode

            can = decode(pkt.can_frames, pkt.can_rejects)
            can_counts = can.counts
        try:
            result = store_packet(
                session,
                principal.device_id,
                principal.truck_id,
                pkt,
                idle_gap_s=settings.trip_idle_gap_s,
                tz=settings.trip_timezone,
                can=can,
            )
            session.commit()
        except BaseException:
            session.rollback()
            raise
        if can_counts is not None:
            result = IngestResult(
                result.outcome,
                result.packet_id,
                result.seq,
                result.n_samples,
                result.trip_ids,
                can_counts,
                pkt.can_rejects[:20],
            )
        return result


@router.post(
    "/packets",
    response_model=IngestReply,
    status_code=201,
    summary="Ingest one logger packet (JSON or msgpack, optionally gzip)",
    responses={
        200: {"model": IngestReply, "description": "duplicate of an accepted packet"},
        400: {"description": "malformed body"},
        401: {"description": "missing/wrong key"},
        403: {"description": "key of another truck's device"},
        409: {"description": "seq reused with different content"},
        413: {"description": "body or decompressed body too large"},
        415: {"description": "unsupported content type or encoding"},
        422: {"description": "invalid packet: details name signal, index and reason"},
        429: {"description": "device rate limit; see Retry-After"},
        503: {"description": "overloaded or database unavailable; see Retry-After"},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {
                    "schema": PacketDoc.model_json_schema(ref_template="#/components/schemas/{model}")
                },
                "application/msgpack": {"schema": {"type": "string", "format": "binary"}},
            },
        }
    },
)
async def ingest_packet(
    request: Request,
    response: Response,
    settings: SettingsDep,
    content_type: Annotated[str | None, Header()] = None,
    content_encoding: Annotated[str | None, Header()] = None,
    x_device_key: Annotated[str | None, Header()] = None,
) -> IngestReply:
    """Store a packet durably; the reply comes only after the commit. Retries are idempotent."""
    limiter = request.app.state.inflight
    if not limiter.try_enter():
        REJECTS.labels("overloaded").inc()
        raise Overloaded("ingest is at capacity; retry later", headers={"Retry-After": "1"})
    try:
        body = await _read_limited(request, settings.max_body_bytes)
        result = await run_in_threadpool(_ingest_sync, request, body, content_type, content_encoding, x_device_key)
    finally:
        limiter.leave()
    PACKETS.labels(result.outcome.value).inc()
    if result.outcome == Outcome.ACCEPTED:
        SAMPLES.inc(result.n_samples)
    else:
        response.status_code = 200
    return IngestReply(
        status=result.outcome.value,
        seq=result.seq,
        packet_id=result.packet_id,
        samples=result.n_samples,
        trip_ids=result.trip_ids,
        can=result.can,
        can_rejects=result.can_rejects,
    )
