"""``haulwise replay FILE``: post a long-CSV or MCAP trip to a running service as a logger would.

Like a logger it keeps counting: without ``--first-seq`` it asks the service (``GET /v1/ingest/sequence``)
where the device's numbering stands and continues it — or, when the service already holds this file's
first packet (the same file sent before), resends from that packet's seq so every packet is an
idempotent duplicate instead of a 409. It says which on stderr. Before sending, it checks the service
is reachable and the device key valid (a few quick, visible tries); it stops at the first 401/403 and
at the first packet it gives up on, naming the reason. Progress (tqdm, on a terminal): packets,
samples, retries, ETA; a summary line at the end.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from service.cli.common import CliError, non_negative_int, positive_float
from service.cli.output import emit

#: quick tries of the service before sending anything (1 s, 2 s apart), each with this timeout [s]
PROBE_TRIES = 3
PROBE_TIMEOUT_S = 5.0

KEY_FIX = "check --device-key (printed once by `haulwise admin create-device`; revoked keys stop working)"


def _say(msg: str) -> None:
    print(f"replay: {msg}", file=sys.stderr, flush=True)


def probe_sequence(url: str, key: str, at_s: float, tries: int = PROBE_TRIES) -> dict[str, Any] | None:
    """The device's sequence state from the service (None for a service without the endpoint); a
    :class:`CliError` for a wrong key or a service that cannot be reached after ``tries`` quick tries."""
    import httpx

    endpoint = url.rstrip("/") + "/v1/ingest/sequence"
    reason = "?"
    for attempt in range(1, tries + 1):
        try:
            r = httpx.get(endpoint, params={"at": repr(at_s)}, headers={"X-Device-Key": key}, timeout=PROBE_TIMEOUT_S)
        except (httpx.InvalidURL, httpx.UnsupportedProtocol) as exc:
            raise CliError(f"--url {url!r} is not a service URL ({exc}); expected e.g. http://127.0.0.1:8000") from None
        except httpx.TransportError as exc:
            reason = f"{type(exc).__name__}: {str(exc).strip() or 'no reply'}"
        else:
            if r.status_code in (401, 403):
                raise CliError(f"{url} refused the device key (HTTP {r.status_code}: {_message(r)}): {KEY_FIX}")
            if r.status_code == 404:
                return None  # a service from before GET /v1/ingest/sequence
            if r.status_code == 200:
                doc: dict[str, Any] = r.json()
                return doc
            reason = f"HTTP {r.status_code} {_message(r)}"
        if attempt < tries:
            _say(f"cannot reach {url} ({reason}); try {attempt + 1}/{tries} in {attempt} s")
            time.sleep(attempt)
    raise CliError(f"cannot reach {url} after {tries} tries ({reason}): is `haulwise serve` running, --url right?")


def _message(r: Any) -> str:
    try:
        return str(r.json().get("message", ""))[:200]
    except ValueError:
        return str(r.text[:200])


def _read(path: Path) -> Any:
    if path.suffix.lower() == ".mcap":
        from pipelines.archive import read_archive

        return read_archive(path)
    from pipelines.tripdata import read_long_csv

    return read_long_csv(path)


def cmd_replay(args: argparse.Namespace) -> int:
    import math

    from pipelines.packets import packetize
    from service.loggerclient import LoggerClient, SendReport

    path = Path(args.file)
    if not path.is_file():
        raise CliError(f"{path}: no such file (give a long CSV time_s,signal,value or an .mcap trip archive)")
    trip = _read(path)
    n_samples = sum(len(s) for s in trip.signals.values())
    if n_samples == 0 or not math.isfinite(trip.t_start_s):
        raise CliError(f"{path} holds no samples (only a header?): nothing to replay")

    state = probe_sequence(args.url, args.device_key, float(trip.t_start_s))
    if args.first_seq is not None:
        first_seq = args.first_seq
        _say(f"numbering packets from seq {first_seq} (--first-seq)")
    elif state is None:
        first_seq = 0
        _say("the service does not tell the device's sequence (no /v1/ingest/sequence): from seq 0; use --first-seq")
    elif state.get("seq_at") is not None:
        first_seq = int(state["seq_at"])
        _say(
            f"the device already sent data from this file's start: resending from seq {first_seq} "
            "(stored packets come back as duplicates, nothing is stored twice)"
        )
    else:
        first_seq = int(state["next_seq"])
        _say(
            f"continuing the device's sequence at seq {first_seq} (the service's next free seq; "
            f"{state['packets']} packets stored before; --first-seq N overrides)"
        )
    packets = packetize(trip, args.packet_s, first_seq=first_seq)

    from tqdm import tqdm

    bar = tqdm(
        total=len(packets),
        unit="packet",
        desc="replay",
        file=sys.stderr,
        disable=True if args.json else None,  # None: only on a terminal
        dynamic_ncols=True,
    )
    rep = SendReport()

    def on_retry(seq: int, reason: str, wait_s: float) -> None:
        msg = f"seq {seq}: {reason}; retry in {wait_s:.1f} s"
        if bar.disable:
            _say(msg)
        else:
            bar.set_postfix_str(f"samples={rep.samples} retries={rep.retries} ({msg})")

    t0 = last_line = time.monotonic()
    stop: str | None = None
    with LoggerClient(
        args.url,
        args.device_key,
        max_retries=args.max_retries,
        encoding=args.encoding,
        compress=args.gzip,
        on_retry=on_retry,
    ) as client:
        for pkt in packets:
            rejected, gave_up = rep.rejected, rep.gave_up
            client.send(pkt, rep)
            bar.update(1)
            bar.set_postfix_str(f"samples={rep.samples} retries={rep.retries}", refresh=False)
            if bar.disable and not args.json and time.monotonic() - last_line > 10:  # no terminal: a line each 10 s
                last_line = time.monotonic()
                done = rep.accepted + rep.duplicate + rep.rejected + rep.gave_up
                eta = (last_line - t0) / done * (len(packets) - done)
                _say(f"{done}/{len(packets)} packets, {rep.samples} samples, {rep.retries} retries, ETA {eta:.0f} s")
            if rep.rejected > rejected and rep.rejections[-1].get("status") in (401, 403):
                bar.close()
                r = rep.rejections[-1]
                raise CliError(f"{args.url} refused the device key (HTTP {r['status']}: {r.get('message')}): {KEY_FIX}")
            if rep.gave_up > gave_up:
                stop = (
                    f"gave up on seq {pkt['seq']} after {args.max_retries} retries ({rep.last_error}); "
                    "stopped — rerun the same command to resume (sent packets come back as duplicates)"
                )
                break
    bar.close()
    sent = rep.accepted + rep.duplicate + rep.rejected + rep.gave_up
    out = {
        "packets": len(packets),
        "sent": sent,
        "first_seq": first_seq,
        "accepted": rep.accepted,
        "duplicate": rep.duplicate,
        "rejected": rep.rejected,
        "gave_up": rep.gave_up,
        "retries": rep.retries,
        "samples": rep.samples,
        "seconds": round(time.monotonic() - t0, 1),
    }
    emit(out, args.json, " ".join(f"{k}={v}" for k, v in out.items()))
    for r in rep.rejections[:10]:
        print(f"rejected seq {r.get('seq')}: HTTP {r.get('status')} {r.get('message')}", file=sys.stderr)
    if stop:
        _say(stop)
    return 1 if rep.rejected or rep.gave_up else 0


def register(sub: Any) -> None:
    s = sub.add_parser(
        "replay",
        help="post a trip file to a running service as a logger would",
        description="Post a trip file in 10 s packets like a logger. Without --first-seq the device's "
        "sequence is continued from the service (or a file sent before is resent idempotently).",
    )
    s.add_argument("file", help="long CSV (time_s,signal,value) or .mcap trip archive")
    s.add_argument("--url", required=True, help="service base URL, e.g. http://127.0.0.1:8000")
    s.add_argument("--device-key", required=True)
    s.add_argument("--packet-s", type=positive_float, default=10.0, help="seconds of data per packet")
    s.add_argument(
        "--first-seq",
        type=non_negative_int,
        help="seq of the first packet (default: continue the device's sequence, asked from the service)",
    )
    s.add_argument("--max-retries", type=non_negative_int, default=8, help="per packet, with backoff (default 8)")
    s.add_argument("--encoding", choices=["msgpack", "json"], default="msgpack")
    s.add_argument("--gzip", action="store_true")
    s.add_argument("--json", action="store_true", help="one JSON summary line (no progress bar)")
    s.set_defaults(func=cmd_replay)
