"""Readers of CAN bus log files into :class:`~pipelines.can.frames.Frames` (analyst log import, issue 11).

Formats
-------
``candump``  Linux can-utils ``candump -L`` log text, ``(1635188455.020850) can0 18FEF100#FF00327D...``
             (``python-can`` ``CanutilsLogReader``), or the screen format of ``candump -t a|z|d``,
             ``(000.005)  can0  18FEF100   [8]  FF 00 32 7D 00 FF FF FF``: absolute epoch times as they
             are; times below 10^9 s are relative (``-t z``: from the first frame; ``-t d``: deltas,
             recognised by going backwards) and start at ``start_s`` (the caller says which)
``asc``      Vector ASCII log (``python-can`` ``ASCReader``, absolute time from the header date)
``blf``      Vector binary log (``python-can`` ``BLFReader``)
``csv``      Haulwise CSV, header ``t_s,can_id,data`` plus optional ``channel``: ``t_s`` epoch seconds,
             ``can_id`` the 29-bit identifier in hexadecimal (``18FEF100`` or ``0x18FEF100``), ``data``
             the payload as hex (``FF00327D00FFFFFF``, DLC = length / 2, 0–8 bytes)
``mf4``      ASAM MDF 4 bus logging (``asammdf``): every ``CAN_DataFrame`` channel group is read (loggers
             split frames over several data groups); time = header start time + ``Timestamp``

Only classic J1939 frames are kept: 29-bit extended identifiers with at most 8 data bytes. 11-bit
frames (other buses, e.g. a GNSS/IMU module), error and remote frames, CAN FD frames longer than
8 bytes and frames of other channels (when ``channel`` is given) are skipped and counted in the
:class:`LogReport`. Frames keep file order, except MF4 groups, which are merged in time order.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pipelines.can.frames import (
    MAX_DLC,
    MAX_EXTENDED_ID,
    CanFrameError,
    Frames,
    concat_frames,
    empty_frames,
    frames_from_wire,
    make_frames,
)

LogFormat = Literal["candump", "asc", "blf", "csv", "mf4"]


class LogFormatName(StrEnum):
    """Supported CAN log formats (values are the ``fmt`` literals)."""

    CANDUMP = "candump"
    ASC = "asc"
    BLF = "blf"
    CSV = "csv"
    MF4 = "mf4"


#: file extension → format
EXTENSIONS: dict[str, LogFormatName] = {
    ".log": LogFormatName.CANDUMP,
    ".candump": LogFormatName.CANDUMP,
    ".asc": LogFormatName.ASC,
    ".blf": LogFormatName.BLF,
    ".csv": LogFormatName.CSV,
    ".mf4": LogFormatName.MF4,
    ".mdf": LogFormatName.MF4,
}


class CanLogError(CanFrameError):
    """A CAN log file that cannot be read (unknown format, missing columns, unreadable content)."""


@dataclass(frozen=True)
class LogReport:
    """What a log read kept and skipped: ``counts`` keys ``read``, ``kept``, ``standard_id``,
    ``error_frame``, ``remote_frame``, ``too_long`` (FD > 8 bytes), ``other_channel``, ``rejected``
    (malformed CSV rows); ``rejects`` lists the CSV row problems as ``{index, field, reason}``."""

    fmt: LogFormatName
    counts: dict[str, int]
    rejects: list[dict[str, Any]] = field(default_factory=list)
    start_s: float | None = None  # the start given to a candump screen log's relative times


def log_format(path: str | Path, fmt: LogFormat | None = None) -> LogFormatName:
    """The log format: ``fmt`` when given, else from the file extension.

    Raises
    ------
    CanLogError
        for an unknown ``fmt`` or extension.
    """
    if fmt is not None:
        try:
            return LogFormatName(fmt)
        except ValueError:
            raise CanLogError(f"fmt={fmt!r}: expected one of {[f.value for f in LogFormatName]}") from None
    ext = Path(path).suffix.lower()
    if ext not in EXTENSIONS:
        raise CanLogError(
            f"cannot tell the CAN log format of {str(path)!r} from extension {ext!r}; pass fmt= one "
            f"of {[f.value for f in LogFormatName]} (extensions {sorted(EXTENSIONS)})"
        )
    return EXTENSIONS[ext]


def _new_counts() -> dict[str, int]:
    return dict.fromkeys(
        ("read", "kept", "standard_id", "error_frame", "remote_frame", "too_long", "other_channel", "rejected"), 0
    )


def _from_messages(messages: Iterable[Any], channel: int | str | None) -> tuple[Frames, dict[str, int]]:
    """Keep the classic extended data frames of a ``python-can`` message iterator (file I/O loop)."""
    counts = _new_counts()
    t: list[float] = []
    ids: list[int] = []
    payloads: list[bytes] = []
    for m in messages:
        counts["read"] += 1
        if m.is_error_frame:
            counts["error_frame"] += 1
        elif m.is_remote_frame:
            counts["remote_frame"] += 1
        elif not m.is_extended_id:
            counts["standard_id"] += 1
        elif len(m.data) > MAX_DLC:
            counts["too_long"] += 1
        elif channel is not None and str(m.channel) != str(channel):
            counts["other_channel"] += 1
        else:
            t.append(float(m.timestamp))
            ids.append(int(m.arbitration_id) & MAX_EXTENDED_ID)
            payloads.append(bytes(m.data))
    counts["kept"] = len(t)
    if not t:
        return empty_frames(), counts
    dlc = np.fromiter(map(len, payloads), np.int64, count=len(payloads))
    data = np.zeros((len(t), MAX_DLC), np.uint8)
    flat = np.frombuffer(b"".join(payloads), np.uint8)
    rows = np.repeat(np.arange(len(t)), dlc)
    cols = np.arange(flat.size) - np.repeat(np.cumsum(dlc) - dlc, dlc)
    data[rows, cols] = flat
    return make_frames(t, ids, data, dlc), counts


def _read_python_can(path: Path, fmt: LogFormatName, channel: int | str | None) -> tuple[Frames, dict[str, int]]:
    import can

    if fmt is LogFormatName.CANDUMP:
        reader: Any = can.CanutilsLogReader(str(path))
    elif fmt is LogFormatName.ASC:
        reader = can.ASCReader(str(path), relative_timestamp=False)
    else:
        reader = can.BLFReader(str(path))
    try:
        return _from_messages(reader, channel)
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise CanLogError(f"{fmt.value} log {str(path)!r} is malformed: {exc}") from exc
    finally:
        reader.stop()


def _read_csv(path: Path, channel: int | str | None) -> tuple[Frames, dict[str, int], list[dict[str, Any]]]:
    import pandas as pd

    try:
        df = pd.read_csv(path, dtype={"can_id": "string", "data": "string", "channel": "string"}, keep_default_na=False)
    except (ValueError, pd.errors.ParserError) as exc:
        raise CanLogError(f"CSV CAN log {str(path)!r} is malformed: {exc}") from exc
    missing = {"t_s", "can_id", "data"} - set(df.columns)
    if missing:
        raise CanLogError(
            f"CSV CAN log {str(path)!r} lacks column(s) {sorted(missing)}; header must be t_s,can_id,data[,channel]"
        )
    counts = _new_counts()
    counts["read"] = len(df)
    if channel is not None and "channel" in df.columns:
        keep = df["channel"].astype(str) == str(channel)
        counts["other_channel"] = int((~keep).sum())
        df = df[keep]
    t = pd.to_numeric(df["t_s"], errors="coerce").to_numpy(np.float64)
    wire = {
        "t": t.tolist(),
        "id": [_hex_id(x) for x in df["can_id"].astype(str).tolist()],
        "data": [x.strip() for x in df["data"].astype(str).tolist()],
    }
    frames, rejects = frames_from_wire(wire)
    row_index = df.index.to_numpy()
    for r in rejects:
        r["index"] = int(row_index[r["index"]])
    counts["rejected"] = len(rejects)
    counts["kept"] = len(frames)
    return frames, counts, rejects


def _hex_id(text: str) -> int | str:
    """A hexadecimal identifier (``18FEF100`` or ``0x18FEF100``) as int; the text itself when malformed,
    so that the wire parser rejects the row naming the value."""
    try:
        return int(text.strip(), 16)
    except ValueError:
        return text


def _read_mf4(path: Path, channel: int | str | None) -> tuple[Frames, dict[str, int]]:
    from asammdf import MDF

    counts = _new_counts()
    try:
        mdf = MDF(str(path))
    except Exception as exc:  # asammdf raises many types for a bad file
        raise CanLogError(f"MF4 log {str(path)!r} cannot be opened: {exc}") from exc
    try:
        t0 = mdf.header.start_time.timestamp()
        batches: list[Frames] = []
        groups: list[Any] = list(mdf.groups)
        for gi, group in enumerate(groups):
            names = {c.name for c in group.channels}
            if "CAN_DataFrame.ID" in names and group.channel_group.cycles_nr > 0:
                batches.append(_mf4_group_frames(mdf, gi, names, t0, channel, counts))
    finally:
        mdf.close()
    frames = concat_frames(batches).sorted_by_time() if batches else empty_frames()
    counts["kept"] = len(frames)
    return frames, counts


def _mf4_group_frames(
    mdf: Any, gi: int, names: set[str], t0: float, channel: int | str | None, counts: dict[str, int]
) -> Frames:
    """The classic extended frames of one ``CAN_DataFrame`` data group (counts skipped ones)."""

    def col(name: str) -> np.ndarray:
        return np.asarray(mdf.get(name, group=gi, raw=True).samples)

    ident = col("CAN_DataFrame.ID").astype(np.int64)
    t = np.asarray(mdf.get("CAN_DataFrame.ID", group=gi, raw=True).timestamps, np.float64) + t0
    ide = col("CAN_DataFrame.IDE").astype(bool) if "CAN_DataFrame.IDE" in names else ident > 0x7FF
    length = col("CAN_DataFrame.DataLength" if "CAN_DataFrame.DataLength" in names else "CAN_DataFrame.DLC").astype(
        np.int64
    )
    raw = col("CAN_DataFrame.DataBytes")
    data = raw.reshape(raw.shape[0], -1).astype(np.uint8)
    bus = col("CAN_DataFrame.BusChannel") if "CAN_DataFrame.BusChannel" in names else np.ones(t.size, np.int64)
    counts["read"] += t.size
    counts["standard_id"] += int(np.count_nonzero(~ide))
    too_long = ide & (length > MAX_DLC)
    counts["too_long"] += int(np.count_nonzero(too_long))
    ok = ide & ~too_long
    if channel is not None:
        other = ok & (bus.astype(str) != str(channel))
        counts["other_channel"] += int(np.count_nonzero(other))
        ok &= ~other
    width = min(data.shape[1], MAX_DLC)
    return make_frames(t[ok], ident[ok] & MAX_EXTENDED_ID, data[ok, :width], length[ok])


_LOG_LINE = re.compile(r"^\(\s*[\d.]+\)\s+\S+\s+[0-9A-Fa-f]+#")
_SCREEN_LINE = re.compile(
    r"^\s*(?:\(\s*(?P<t>[\d.]+)\)\s+)?(?P<ch>\S+)\s+(?P<id>[0-9A-Fa-f]{1,8})\s+\[(?P<dlc>\d+)\]\s*(?P<rest>.*)$"
)
#: times below this are relative (candump -t z or -t d), not epoch seconds [s]
RELATIVE_TIME_BELOW_S = 1e9
CANDUMP_FORMATS = (
    "candump -L log lines '(1635188455.020850) can0 18FEF100#FF00327D00FFFFFF' or "
    "screen lines with times '(000.005)  can0  18FEF100   [8]  FF 00 32 7D 00 FF FF FF' (candump -t a|z|d)"
)


def candump_kind(path: Path) -> str:
    """``"log"`` (candump -L), ``"screen"`` (candump -t …) or a :class:`CanLogError` naming both formats."""
    with path.open("r", errors="replace") as fh:
        for line in fh:
            if not line.strip():
                continue
            if _LOG_LINE.match(line):
                return "log"
            m = _SCREEN_LINE.match(line)
            if m:
                if m.group("t") is None:
                    raise CanLogError(
                        f"candump log {str(path)!r} has no timestamps ({line.strip()[:60]!r}): record with "
                        "candump -L or -t a (or -t z/-t d and give the start time)"
                    )
                return "screen"
            raise CanLogError(
                f"{str(path)!r} is not a candump log: its first line is {line.strip()[:80]!r}; expected "
                + CANDUMP_FORMATS
            )
    return "log"  # an empty file: no frames


def _read_candump_screen(
    path: Path, channel: int | str | None, start_s: float | None
) -> tuple[Frames, dict[str, int], float | None]:
    """Frames of a ``candump -t a|z|d`` screen log; the start time used for relative times (or None)."""
    counts = _new_counts()
    t: list[float] = []
    ids: list[int] = []
    data: list[bytes] = []
    chans: list[str] = []
    raw_t: list[float] = []
    for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        if not line.strip():
            continue
        m = _SCREEN_LINE.match(line)
        if m is None or m.group("t") is None:
            raise CanLogError(f"candump log {str(path)!r} line {n} is malformed: {line.strip()[:80]!r}")
        counts["read"] += 1
        rest = m.group("rest")
        hexbytes = rest.split("'")[0].split()
        if "remote" in rest.lower():
            counts["remote_frame"] += 1
            continue
        if "error" in rest.lower():
            counts["error_frame"] += 1
            continue
        try:
            payload = bytes(int(b, 16) for b in hexbytes)
        except ValueError:
            raise CanLogError(
                f"candump log {str(path)!r} line {n}: data {rest.strip()[:40]!r} is not hex bytes"
            ) from None
        if len(m.group("id")) <= 3:
            counts["standard_id"] += 1
            continue
        if len(payload) > MAX_DLC or int(m.group("dlc")) > MAX_DLC:
            counts["too_long"] += 1
            continue
        raw_t.append(float(m.group("t")))
        chans.append(m.group("ch"))
        ids.append(int(m.group("id"), 16) & MAX_EXTENDED_ID)
        data.append(payload)
    used_start = None
    if raw_t and max(raw_t) < RELATIVE_TIME_BELOW_S:
        if start_s is None:
            raise CanLogError(f"candump log {str(path)!r} has relative times (candump -t z/-t d): give the start time")
        used_start = float(start_s)
        arr = np.asarray(raw_t)
        rel = np.cumsum(arr) if np.any(np.diff(arr) < 0) else arr - arr[0]  # -t d deltas go backwards
        t = (used_start + rel).tolist()
    else:
        t = raw_t
    keep = [i for i, ch in enumerate(chans) if channel is None or ch == str(channel)]
    counts["other_channel"] = len(chans) - len(keep)
    counts["kept"] = len(keep)
    if not keep:
        return empty_frames(), counts, used_start
    dlc = np.asarray([len(data[i]) for i in keep], np.int64)
    block = np.zeros((len(keep), MAX_DLC), np.uint8)
    for r, i in enumerate(keep):
        block[r, : len(data[i])] = np.frombuffer(data[i], np.uint8)
    return make_frames([t[i] for i in keep], [ids[i] for i in keep], block, dlc), counts, used_start


def read_can_log_report(
    path: str | Path, fmt: LogFormat | None = None, channel: int | str | None = None, start_s: float | None = None
) -> tuple[Frames, LogReport]:
    """Read a CAN log into frames plus a report of what was skipped (see the module docstring).

    Parameters
    ----------
    path : the log file
    fmt : ``"candump" | "asc" | "blf" | "csv" | "mf4"``; from the extension when ``None``
    channel : keep only this bus (MF4 ``BusChannel`` number, python-can channel, CSV ``channel``)
    start_s : epoch time of the first frame of a candump screen log with relative times (-t z/-t d)

    Raises
    ------
    CanLogError
        for an unknown format, a missing file or unreadable content.
    """
    p = Path(path)
    kind = log_format(p, fmt)
    if not p.is_file():
        raise CanLogError(f"CAN log {str(p)!r} does not exist or is not a file")
    rejects: list[dict[str, Any]] = []
    if kind is LogFormatName.CANDUMP and candump_kind(p) == "screen":
        frames, counts, used = _read_candump_screen(p, channel, start_s)
        return frames, LogReport(kind, counts, rejects, start_s=used)
    if kind in (LogFormatName.CANDUMP, LogFormatName.ASC, LogFormatName.BLF):
        frames, counts = _read_python_can(p, kind, channel)
    elif kind is LogFormatName.CSV:
        frames, counts, rejects = _read_csv(p, channel)
    else:
        frames, counts = _read_mf4(p, channel)
    return frames, LogReport(kind, counts, rejects)


def read_can_log(path: str | Path, fmt: LogFormat | None = None, channel: int | str | None = None) -> Frames:
    """Read a CAN log (candump, ASC, BLF, CSV or MF4) into a :class:`Frames` batch of J1939 frames.

    See :func:`read_can_log_report` for the parameters and for the counts of skipped frames.
    """
    return read_can_log_report(path, fmt, channel)[0]


def write_can_csv(frames: Frames, path: str | Path) -> None:
    """Write frames in the Haulwise CSV CAN log format (``t_s,can_id,data``), lossless."""
    import pandas as pd

    allhex = frames.data.tobytes().hex().upper()
    data = [allhex[16 * i : 16 * i + 2 * n] for i, n in enumerate(frames.dlc.tolist())]
    pd.DataFrame({"t_s": frames.t_s, "can_id": [f"{x:08X}" for x in frames.can_id.tolist()], "data": data}).to_csv(
        path, index=False
    )
