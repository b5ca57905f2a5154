"""The project DBC against the issue's FMS-Standard parameter table, and the J1939 range rules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import pipelines.can
from pipelines.can.dbc import (
    FMS_DBC_PATH,
    DbcError,
    dbc_version,
    fms_layout,
    j1939_limits,
    layout_from_db,
    load_fms_dbc,
)

# issue 11's table, restated: message, PGN, signal, first byte, first bit (1-based), length [bits], scale, offset
ISSUE_TABLE = [
    ("CCVS1", 0xFEF1, "WheelBasedVehicleSpeed", 2, 1, 16, 1 / 256, 0),
    ("CCVS1", 0xFEF1, "CruiseControlActive", 4, 1, 2, 1, 0),
    ("CCVS1", 0xFEF1, "BrakeSwitch", 4, 5, 2, 1, 0),
    ("CCVS1", 0xFEF1, "ClutchSwitch", 4, 7, 2, 1, 0),
    ("CCVS1", 0xFEF1, "ParkingBrakeSwitch", 1, 3, 2, 1, 0),
    ("CCVS1", 0xFEF1, "CruiseControlSetSpeed", 6, 1, 8, 1, 0),
    ("EEC1", 0xF004, "ActualEnginePercentTorque", 3, 1, 8, 1, -125),
    ("EEC1", 0xF004, "EngineSpeed", 4, 1, 16, 0.125, 0),
    ("EEC2", 0xF003, "AcceleratorPedalPosition1", 2, 1, 8, 0.4, 0),
    ("EEC2", 0xF003, "EnginePercentLoadAtCurrentSpeed", 3, 1, 8, 1, 0),
    ("LFE1", 0xFEF2, "EngineFuelRate", 1, 1, 16, 0.05, 0),
    ("LFE1", 0xFEF2, "EngineInstantaneousFuelEconomy", 3, 1, 16, 1 / 512, 0),
    ("LFC1", 0xFEE9, "EngineTotalFuelUsed", 5, 1, 32, 0.5, 0),
    ("HRLFC", 0xFD09, "HighResEngineTotalFuelUsed", 5, 1, 32, 0.001, 0),
    ("VDHR", 0xFEC1, "HighResTotalVehicleDistance", 1, 1, 32, 5, 0),
    ("ET1", 0xFEEE, "EngineCoolantTemperature", 1, 1, 8, 1, -40),
    ("AMB", 0xFEF5, "AmbientAirTemperature", 4, 1, 16, 0.03125, -273),
    ("VW", 0xFEEA, "AxleLocation", 1, 1, 8, 1, 0),
    ("VW", 0xFEEA, "AxleWeight", 2, 1, 16, 0.5, 0),
    ("CVW", 0xFE70, "GrossCombinationVehicleWeight", 3, 1, 16, 10, 0),
    ("AIR1", 0xFEAE, "ServiceBrakeCircuit1AirPressure", 3, 1, 8, 8, 0),
    ("AIR1", 0xFEAE, "ServiceBrakeCircuit2AirPressure", 4, 1, 8, 8, 0),
    ("AT1T1I", 0xFE56, "Aftertreatment1DEFTankLevel", 1, 1, 8, 0.4, 0),
    ("ERC1", 0xF000, "ActualRetarderPercentTorque", 2, 1, 8, 1, -125),
    ("ETC2", 0xF005, "TransmissionSelectedGear", 1, 1, 8, 1, -125),
    ("ETC2", 0xF005, "TransmissionCurrentGear", 4, 1, 8, 1, -125),
    ("VDC2", 0xF009, "LateralAcceleration", 6, 1, 16, 1 / 2048, -15.687),
    ("VDC2", 0xF009, "LongitudinalAcceleration", 8, 1, 8, 0.1, -12.5),
    ("TCO1", 0xFE6C, "TachographVehicleSpeed", 7, 1, 16, 1 / 256, 0),
]


@pytest.mark.parametrize(("msg", "pgn", "sig", "byte", "bit", "length", "scale", "offset"), ISSUE_TABLE)
def test_dbc_matches_issue_table(msg, pgn, sig, byte, bit, length, scale, offset):
    layout = fms_layout()[pgn]
    assert layout.name == msg
    s = layout.signal(sig)
    assert s.start_bit == 8 * (byte - 1) + (bit - 1)
    assert s.length == length
    assert s.scale == pytest.approx(scale, rel=1e-12)
    assert s.offset == pytest.approx(offset, abs=1e-12)


def test_dbc_has_provenance_header():
    text = FMS_DBC_PATH.read_text()
    assert "FMS-Standard" in text and "project" in text.lower()
    assert dbc_version() == "haulwise-fms 1.0"


def test_dbc_ranges_are_the_j1939_valid_ranges():
    db = load_fms_dbc()
    for msg in db.messages:
        for s in msg.signals:
            lim = j1939_limits(s.length)
            assert s.maximum == pytest.approx(lim.max_valid * s.scale + s.offset, rel=1e-12), (msg.name, s.name)


@pytest.mark.parametrize(
    ("length", "max_valid", "error_lo", "na_lo"),
    [
        (2, 1, 2, 3),
        (3, 5, 6, 7),
        (4, 13, 14, 15),
        (8, 0xFA, 0xFE, 0xFF),
        (16, 0xFAFF, 0xFE00, 0xFF00),
        (32, 0xFAFFFFFF, 0xFE000000, 0xFF000000),
    ],
)
def test_j1939_limits(length, max_valid, error_lo, na_lo):
    lim = j1939_limits(length)
    assert (lim.max_valid, lim.error_lo, lim.na_lo) == (max_valid, error_lo, na_lo)


def test_j1939_limits_rejects_odd_lengths():
    with pytest.raises(DbcError, match="12 bits"):
        j1939_limits(12)


def test_layout_rejects_standard_frames(tmp_path):
    path = tmp_path / "bad.dbc"
    path.write_text('VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: A\n\nBO_ 100 STD: 8 A\n SG_ X : 0|8@1+ (1,0) [0|250] "" A\n')
    with pytest.raises(DbcError, match="not a 29-bit"):
        layout_from_db(load_fms_dbc(path))


def test_can_package_imports_no_service_layer():
    """pipelines/ is a plain library: nothing in pipelines.can imports service, SQLAlchemy or FastAPI."""
    for path in Path(pipelines.can.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            for n in names:
                assert n.split(".")[0] not in {"service", "sqlalchemy", "fastapi"}, f"{path.name} imports {n}"
