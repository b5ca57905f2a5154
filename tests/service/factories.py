"""Packet factories for ingest tests: valid packets whose content the tests check against."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipelines.signals import SIGNALS, STREAMED_SIGNALS


def signal_values(name: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """Plausible in-range values of ``name`` (wire units)."""
    s = SIGNALS[name]
    if s.hi - s.lo <= 1:  # switches
        return rng.integers(0, 2, n).astype(float)
    lo, hi = max(s.lo, -1e6), min(s.hi, 1e6)
    return rng.uniform(lo, hi, n)


def make_packet(
    seq: int,
    t0_s: float,
    rng: np.random.Generator,
    *,
    seconds: float = 10.0,
    signals: tuple[str, ...] = STREAMED_SIGNALS,
    ignition_on: bool = False,
    ignition_off: bool = False,
) -> dict[str, Any]:
    """A valid packet of ``seconds`` of data from ``t0_s`` with every signal at its native rate."""
    sig: dict[str, dict[str, list[float]]] = {}
    for name in signals:
        rate = SIGNALS[name].rate_hz
        n = max(1, round(seconds * rate))
        t = t0_s + np.arange(n) / rate
        sig[name] = {"t": t.tolist(), "v": signal_values(name, n, rng).tolist()}
    pkt: dict[str, Any] = {"seq": seq, "signals": sig}
    ign = []
    if ignition_on:
        ign.append({"t": t0_s, "on": True})
    if ignition_off:
        ign.append({"t": t0_s + seconds, "on": False})
    if ign:
        pkt["ignition"] = ign
    return pkt


def post_trips(client: Any, device_key: str, raws: list[Any], packet_s: float = 60.0, first_seq: int = 0) -> int:
    """Send raw trips through the ingest API as one logger would (consecutive seq numbers from
    ``first_seq``); long packets keep the tests fast. Fails the test if anything is rejected or given up.
    Returns the next seq."""
    from pipelines.packets import packetize
    from service.loggerclient import LoggerClient

    lc = LoggerClient("http://testserver", device_key, client=client)
    seq = first_seq
    for raw in raws:
        pk = packetize(raw, packet_s, first_seq=seq)
        seq += len(pk)
        rep = lc.send_all(pk)
        assert rep.rejected == 0 and rep.gave_up == 0, rep.rejections[:3]
    return seq
