"""Raw FMS/J1939 CAN frames (issue 11): the project FMS DBC, a vectorised decoder, log import.

The thesis's SRF logger reads the Table 2-1 FMS signals from the truck's FMS port (§2.1.1). Loggers
that forward raw CAN frames are decoded here into the same canonical signals.

Modules: ``frames`` (the :class:`Frames` batch, J1939 identifier fields, the packet wire form),
``dbc`` (``fms.dbc`` and its frozen bit layout), ``decode`` (vectorised by PGN), ``transport`` (BAM
reassembly of DI / VI), ``encode`` (the emulator's FMS port), ``logs`` (candump / ASC / BLF / CSV /
MF4 readers).
"""

from pipelines.can.decode import DecodeResult, decode_frames, driver_changes, to_raw_trip
from pipelines.can.encode import encode_trip
from pipelines.can.frames import CanFrameError, Frames, WireFormatError, frames_from_wire, frames_to_wire, pgn_of
from pipelines.can.logs import CanLogError, LogReport, read_can_log, read_can_log_report

__all__ = [
    "CanFrameError",
    "CanLogError",
    "DecodeResult",
    "Frames",
    "LogReport",
    "WireFormatError",
    "decode_frames",
    "driver_changes",
    "encode_trip",
    "frames_from_wire",
    "frames_to_wire",
    "pgn_of",
    "read_can_log",
    "read_can_log_report",
    "to_raw_trip",
]
