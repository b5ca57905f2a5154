"""``POST /v1/ingest/packets``: the loggers' endpoint (HTTP only: key, admission, body, reply).

The order matters (issue 17): the device key is checked and the device admitted before a byte of
the body is read; the body is read against a deadline; only then is an in-flight slot taken. The
reply is serialised here once (no response-model round trip per packet).
"""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

import orjson
from fastapi import APIRouter, Query, Request, Response
from starlette.requests import ClientDisconnect

from service.errors import PayloadTooLarge
from service.ingest.schemas import DeviceSequence, IngestReply, PacketDoc
from service.ingest.service import BodyTimeout, ClientAborted, IngestGateway, IngestResult, Outcome
from service.observability import PACKETS, SAMPLES
from service.params import parse_time

router = APIRouter(prefix="/v1/ingest", tags=["ingest"])


def device_credential(request: Request) -> str | None:
    key = request.headers.get("x-device-key")
    if key:
        return key
    h = request.headers.get("authorization", "")
    return h[7:].strip() if h[:7].lower() == "bearer " else None


def declared_length(request: Request, limit: int) -> int | None:
    """The body's declared ``Content-Length`` (413 beyond ``limit``), or None when not declared."""
    declared = request.headers.get("content-length")
    if declared is None:
        return None
    if not declared.isascii() or not declared.isdigit():
        return None
    n = int(declared)
    if n > limit:
        raise PayloadTooLarge(f"body: {n} bytes exceed the limit of {limit} bytes (HAULWISE_MAX_BODY_BYTES)")
    return n


async def read_body(request: Request, limit: int, timeout_s: float) -> bytes:
    """The whole body within ``timeout_s`` (else 408) and ``limit`` bytes (else 413); a client that
    disconnects meanwhile is a :class:`ClientAborted`."""
    parts: list[bytes] = []
    size = 0
    try:
        async with asyncio.timeout(timeout_s):
            async for chunk in request.stream():
                size += len(chunk)
                if size > limit:
                    raise PayloadTooLarge(f"body: exceeds the limit of {limit} bytes (HAULWISE_MAX_BODY_BYTES)")
                parts.append(chunk)
    except TimeoutError:
        raise BodyTimeout(
            f"body: not received completely within {timeout_s:g} s (HAULWISE_BODY_TIMEOUT_S)",
            headers={"Connection": "close"},
        ) from None
    except ClientDisconnect:
        raise ClientAborted("client disconnected before the body was complete") from None
    return b"".join(parts)


def reply(result: IngestResult) -> Response:
    PACKETS.labels(result.outcome.value).inc()
    accepted = result.outcome == Outcome.ACCEPTED
    if accepted:
        SAMPLES.inc(result.n_samples)
    doc: dict[str, Any] = {
        "status": result.outcome.value,
        "seq": result.seq,
        "packet_id": result.packet_id,
        "samples": result.n_samples,
        "trip_ids": result.trip_ids,
    }
    if result.can is not None:
        doc["can"] = result.can
        doc["can_rejects"] = result.can_rejects
    return Response(orjson.dumps(doc), status_code=201 if accepted else 200, media_type="application/json")


@router.post(
    "/packets",
    response_model=IngestReply,
    status_code=201,
    summary="Ingest one logger packet (JSON or msgpack, optionally gzip)",
    responses={
        200: {"model": IngestReply, "description": "duplicate of an accepted packet"},
        400: {"description": "malformed body"},
        401: {"description": "missing/wrong key (checked before the body is read)"},
        403: {"description": "key of another truck's device"},
        408: {"description": "body not received within HAULWISE_BODY_TIMEOUT_S"},
        409: {"description": "seq reused with different content"},
        413: {"description": "body, decompressed body, values or objects beyond the limits (named)"},
        415: {"description": "unsupported content type or encoding"},
        422: {"description": "invalid packet: details name signal, index and reason"},
        429: {"description": "device rate limit (packets, bytes or samples: named); see Retry-After"},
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
async def ingest_packet(request: Request) -> Response:
    """Store a packet durably; the reply comes only after the commit. Retries are idempotent."""
    gw: IngestGateway = request.app.state.ingest
    principal = await gw.authenticate(device_credential(request))
    declared = declared_length(request, gw.settings.max_body_bytes)
    gw.admit(principal, declared)
    body = await read_body(request, gw.settings.max_body_bytes, gw.settings.body_timeout_s)
    if declared is None:
        gw.charge_bytes(principal, len(body))
    content_type, encoding = request.headers.get("content-type"), request.headers.get("content-encoding")
    async with gw.slot():
        result = await gw.store(principal, body, content_type, encoding)
    return reply(result)


@router.get(
    "/sequence",
    response_model=DeviceSequence,
    summary="The calling device's packet numbering: next free seq (and the seq of already-sent data)",
    responses={401: {"description": "missing/wrong key"}},
)
async def device_sequence(
    request: Request,
    at: Annotated[str | None, Query(description="epoch s or ISO 8601: also find the stored packet holding it")] = None,
) -> DeviceSequence:
    """A logger that lost its counter (or ``haulwise replay``) continues the device's sequence from ``next_seq``;
    ``seq_at`` says whether data from time ``at`` was stored already (resend from it: duplicates, not 409s)."""
    gw: IngestGateway = request.app.state.ingest
    principal = await gw.authenticate(device_credential(request))
    return await gw.sequence(principal, parse_time(at, "at"))
