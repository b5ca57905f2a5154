"""Vectorised FMS/J1939 decoding of raw CAN frames into the canonical Table 2-1 signals.

The SRF logger of the thesis reads the FMS signals of Table 2-1 (§2.1.1) from the truck's FMS port;
a raw-frame logger forwards the bus itself, so Haulwise decodes it here with the project's
``fms.dbc`` (issue 11). Decoding matches on the PGN only (:func:`pipelines.can.frames.pgn_of`),
never on source address or priority.

Vectorised by PGN: for every parameter group of the DBC, all its frames are selected with one
comparison over the PGN column, their 8 payload bytes are read as one little-endian ``uint64`` per
frame and every signal is extracted for all frames at once with a shift and a mask. J1939
not-available, error and reserved raw values (:func:`pipelines.can.dbc.j1939_limits`) and values
whose bytes lie beyond the frame's DLC become missing samples: they are dropped and counted.

Values are in the wire units of :mod:`pipelines.signals` (km/h, rpm, %, L/h, km/L, L, m, °C, kg, kPa,
0/1), so the result feeds the same ingest path as decoded packets.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from pipelines.can.dbc import MessageLayout, SignalLayout, fms_layout
from pipelines.can.frames import Frames
from pipelines.can.transport import PGN_DI, PGN_TP_CM, PGN_TP_DT, PGN_VI, parse_identification, reassemble
from pipelines.signals import SIGNALS
from pipelines.tripdata import RawTrip, SignalSeries

FloatArray = npt.NDArray[np.float64]
Series = tuple[FloatArray, FloatArray]

#: DBC (message, signal) → canonical Table 2-1 signal name (wire units equal the DBC units)
CANONICAL: Mapping[tuple[str, str], str] = MappingProxyType(
    {
        ("CCVS1", "WheelBasedVehicleSpeed"): "wheel_speed",
        ("CCVS1", "CruiseControlActive"): "cruise_active",
        ("CCVS1", "BrakeSwitch"): "brake_switch",
        ("CCVS1", "ClutchSwitch"): "clutch_switch",
        ("CCVS1", "PtoState"): "pto_state",
        ("EEC1", "ActualEnginePercentTorque"): "engine_torque",
        ("EEC1", "EngineSpeed"): "engine_speed",
        ("EEC2", "AcceleratorPedalPosition1"): "accel_pedal",
        ("EEC2", "EnginePercentLoadAtCurrentSpeed"): "engine_load",
        ("LFE1", "EngineFuelRate"): "fuel_rate",
        ("LFE1", "EngineInstantaneousFuelEconomy"): "fuel_economy",
        ("LFC1", "EngineTotalFuelUsed"): "fuel_used_lowres",
        ("HRLFC", "HighResEngineTotalFuelUsed"): "fuel_used_hr",
        ("VDHR", "HighResTotalVehicleDistance"): "distance_hr",
        ("ET1", "EngineCoolantTemperature"): "coolant_temp",
        ("AMB", "AmbientAirTemperature"): "ambient_temp",
        ("CVW", "GrossCombinationVehicleWeight"): "gross_weight",
        ("AIR1", "ServiceBrakeCircuit1AirPressure"): "brake_air_pressure1",
        ("AIR1", "ServiceBrakeCircuit2AirPressure"): "brake_air_pressure2",
        ("AT1T1I", "Aftertreatment1DEFTankLevel"): "def_level",
        ("ERC1", "ActualRetarderPercentTorque"): "retarder_torque",
    }
)
#: the VW group carries one axle per frame; its weight maps to ``axle{n}_weight`` by axle location
VW_MESSAGE, VW_LOCATION, VW_WEIGHT = "VW", "AxleLocation", "AxleWeight"

COUNT_KEYS = (
    "frames",
    "decoded",
    "transport",
    "unknown_pgn",
    "samples",
    "not_available",
    "error",
    "reserved",
    "short_dlc",
    "multipacket_messages",
    "truncated_multipacket",
    "malformed_multipacket",
    "orphan_transport",
    "out_of_order",
    "unknown_axle_location",
)


@dataclass(frozen=True)
class DecodeResult:
    """Decoded FMS signals of one frame batch.

    Attributes
    ----------
    signals : canonical Table 2-1 name → ``(t_s, values)`` in wire units, time-sorted, missing
        samples dropped; only signals with at least one sample appear
    extra : decoded non-canonical parameters keyed ``"MESSAGE.Signal"`` (e.g.
        ``"CCVS1.CruiseControlSetSpeed"``, ``"ETC2.TransmissionCurrentGear"``, ``"VDC2.LateralAcceleration"``,
        ``"TCO1.TachographVehicleSpeed"``, ``"VW.axle4_weight"``) in the DBC unit
    driver_ids : ``(t_s, driver 1 identification)`` of every reassembled DI message, time order
    vehicle_ids : ``(t_s, VIN)`` of every reassembled VI message
    counts : per-frame and per-sample counts (keys in :data:`COUNT_KEYS`): ``frames`` in the batch,
        ``decoded`` (PGN known to the DBC or DI/VI), ``transport`` (TP.CM/TP.DT), ``unknown_pgn`` (kept
        raw, not an error), ``samples`` emitted, dropped samples by reason (``not_available``,
        ``error``, ``reserved``, ``short_dlc``), transport outcomes, ``out_of_order`` (frames earlier
        than their predecessor in batch order), ``unknown_axle_location``
    """

    signals: Mapping[str, Series]
    extra: Mapping[str, Series]
    driver_ids: list[tuple[float, str]] = field(default_factory=list)
    vehicle_ids: list[tuple[float, str]] = field(default_factory=list)
    counts: Mapping[str, int] = field(default_factory=dict)


def extract_raw(words: npt.NDArray[np.uint64], sig: SignalLayout) -> npt.NDArray[np.uint64]:
    """Raw unsigned values of ``sig`` from payloads read as little-endian ``uint64`` words."""
    return (words >> np.uint64(sig.start_bit)) & np.uint64(sig.mask)


def classify_raw(raw: npt.NDArray[np.uint64], sig: SignalLayout) -> tuple[npt.NDArray[np.bool_], dict[str, int]]:
    """Which raw values are valid, and how many are not available / error / reserved (J1939-71)."""
    lim = sig.limits
    ok = raw <= np.uint64(lim.max_valid)
    na = raw >= np.uint64(lim.na_lo)
    err = (raw >= np.uint64(lim.error_lo)) & ~na
    n_na, n_err = int(np.count_nonzero(na)), int(np.count_nonzero(err))
    return ok, {"not_available": n_na, "error": n_err, "reserved": int(raw.size - np.count_nonzero(ok)) - n_na - n_err}


def payload_words(data: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint64]:
    """The (n, 8) payload bytes as n little-endian ``uint64`` words (byte 1 = least significant)."""
    return np.ascontiguousarray(data).view("<u8").reshape(-1).astype(np.uint64, copy=False)


def decode_message_frames(
    msg: MessageLayout, t_s: FloatArray, words: npt.NDArray[np.uint64], dlc: npt.NDArray[np.uint8]
) -> tuple[dict[str, Series], dict[str, int]]:
    """Decode all frames of one parameter group at once: ``{signal: (t_s, physical)}`` and drop counts.

    ``t_s`` must already be time-sorted. Physical value = ``raw · scale + offset`` in the DBC unit;
    a signal whose bytes lie beyond a frame's DLC is missing in that frame (``short_dlc``).
    """
    out: dict[str, Series] = {}
    counts = {"not_available": 0, "error": 0, "reserved": 0, "short_dlc": 0}
    for sig in msg.signals:
        raw, t = extract_raw(words, sig), t_s
        present = dlc >= sig.n_bytes
        n_short = int(present.size - np.count_nonzero(present))
        if n_short:
            raw, t = raw[present], t[present]
            counts["short_dlc"] += n_short
        ok, c = classify_raw(raw, sig)
        for k, v in c.items():
            counts[k] += v
        out[sig.name] = (t[ok], raw[ok].astype(np.float64) * sig.scale + sig.offset)
    return out, counts


def axle_numbers(location_raw: npt.NDArray[np.integer]) -> npt.NDArray[np.int64]:
    """Axle number (1 = front) from the VW axle location byte (SPN 928), 0 where it is unknown.

    The high nibble counts axles front to back; the low nibble is the left-to-right position, which
    is ignored because FMS sends one weight per axle. A byte with a zero high nibble is read as a bare
    axle number in the low nibble (gateways that send 1, 2, 3). Not-available / error bytes give 0.
    """
    loc = np.asarray(location_raw, dtype=np.int64)
    axle = np.where(loc >> 4 == 0, loc & 0xF, loc >> 4)
    return np.where(loc >= 0xFE, 0, axle)


def _decode_vw(
    msg: MessageLayout, t_s: FloatArray, words: npt.NDArray[np.uint64], dlc: npt.NDArray[np.uint8]
) -> tuple[dict[str, Series], dict[str, int], int]:
    """VW frames → ``{"axle{n}_weight": (t_s, kg)}`` by axle location, drop counts, unknown locations."""
    loc_sig, w_sig = msg.signal(VW_LOCATION), msg.signal(VW_WEIGHT)
    present = dlc >= w_sig.n_bytes
    n_short = int(present.size - np.count_nonzero(present))
    t, w = t_s[present], words[present]
    raw_w = extract_raw(w, w_sig)
    ok, counts = classify_raw(raw_w, w_sig)
    counts["short_dlc"] = n_short
    axle = axle_numbers(extract_raw(w, loc_sig))
    kg = raw_w.astype(np.float64) * w_sig.scale + w_sig.offset
    out: dict[str, Series] = {}
    for n in np.unique(axle[ok]).tolist():  # loop over the (few) axles, not over frames
        if n:
            sel = ok & (axle == n)
            out[f"axle{n}_weight"] = (t[sel], kg[sel])
    return out, counts, int(np.count_nonzero(ok & (axle == 0)))


def decode_frames(frames: Frames, layout: Mapping[int, MessageLayout] | None = None) -> DecodeResult:
    """Decode a raw frame batch into canonical Table 2-1 signals (thesis §2.1.1) and extras.

    Parameters
    ----------
    frames : raw frames in any order (out-of-order timestamps are counted, outputs are time-sorted)
    layout : message layouts by PGN; the shipped ``fms.dbc`` (:func:`pipelines.can.dbc.fms_layout`) by
        default, or :func:`pipelines.can.dbc.layout_from_db` of another DBC (re-decode after a change)

    Returns
    -------
    DecodeResult
        Unknown PGNs are counted, never an error; nothing raises on frame content.
    """
    layout = fms_layout() if layout is None else layout
    n = len(frames)
    counts = dict.fromkeys(COUNT_KEYS, 0)
    counts["frames"] = n
    counts["out_of_order"] = int(np.count_nonzero(np.diff(frames.t_s) < 0))
    pgn = frames.pgn
    words = payload_words(frames.data)
    signals: dict[str, Series] = {}
    extra: dict[str, Series] = {}
    known = 0
    for p, msg in layout.items():
        idx = np.flatnonzero(pgn == p)
        if idx.size == 0:
            continue
        known += idx.size
        t = frames.t_s[idx]
        if idx.size > 1 and np.any(np.diff(t) < 0):
            idx = idx[np.argsort(t, kind="stable")]
            t = frames.t_s[idx]
        if msg.name == VW_MESSAGE:
            axles, c, unknown = _decode_vw(msg, t, words[idx], frames.dlc[idx])
            counts["unknown_axle_location"] += unknown
            for k, v in c.items():
                counts[k] += v
            for name, series in axles.items():
                canonical = name in SIGNALS
                (signals if canonical else extra)[name if canonical else f"{VW_MESSAGE}.{name}"] = series
            continue
        decoded, c = decode_message_frames(msg, t, words[idx], frames.dlc[idx])
        for k, v in c.items():
            counts[k] += v
        for sig_name, series in decoded.items():
            canon = CANONICAL.get((msg.name, sig_name))
            if canon is not None:
                signals[canon] = series
            else:
                extra[f"{msg.name}.{sig_name}"] = series
    # transport protocol and single-frame identification
    is_tp = (pgn == PGN_TP_CM) | (pgn == PGN_TP_DT)
    counts["transport"] = int(np.count_nonzero(is_tp))
    driver_ids: list[tuple[float, str]] = []
    vehicle_ids: list[tuple[float, str]] = []
    ident_idx = np.flatnonzero((pgn == PGN_DI) | (pgn == PGN_VI))
    known += ident_idx.size
    idents = [(float(frames.t_s[i]), int(pgn[i]), frames.data[i, : frames.dlc[i]].tobytes()) for i in ident_idx]
    if counts["transport"]:
        tr = reassemble(frames.take(np.flatnonzero(is_tp)))
        for k, v in tr.counts.items():
            counts[k] += v
        idents += [(m.t_s, m.pgn, m.payload) for m in tr.messages]
    for t_id, p_id, payload in sorted(idents, key=lambda x: x[0]):
        fields = parse_identification(payload)
        if p_id == PGN_DI and fields and fields[0]:
            driver_ids.append((t_id, fields[0]))
        elif p_id == PGN_VI and fields and fields[0]:
            vehicle_ids.append((t_id, fields[0]))
    counts["decoded"] = known
    counts["unknown_pgn"] = n - known - counts["transport"]
    signals = {k: v for k, v in signals.items() if v[0].size}
    extra = {k: v for k, v in extra.items() if v[0].size}
    counts["samples"] = sum(v[0].size for v in signals.values()) + sum(v[0].size for v in extra.values())
    return DecodeResult(signals, extra, driver_ids, vehicle_ids, counts)


def driver_changes(driver_ids: list[tuple[float, str]]) -> list[tuple[float, str]]:
    """The driver announcements where the driver 1 identification differs from the previous one."""
    out: list[tuple[float, str]] = []
    for t, d in driver_ids:
        if not out or out[-1][1] != d:
            out.append((t, d))
    return out


def to_raw_trip(result: DecodeResult, meta: Mapping[str, object] | None = None) -> RawTrip:
    """The canonical signals of ``result`` as a :class:`RawTrip` (wire units, as ingest stores them).

    ``meta["driver"]`` is set to the first driver identification when the frames carried one and the
    given ``meta`` has none.
    """
    m = dict(meta or {})
    if result.driver_ids and "driver" not in m:
        m["driver"] = result.driver_ids[0][1]
    sig = {k: SignalSeries(t.copy(), v.copy()) for k, (t, v) in result.signals.items() if k in SIGNALS}
    return RawTrip(sig, m)
