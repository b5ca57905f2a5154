"""CLI handlers of ``drivermodel`` and ``whatif`` (service/cli/drivermodel.py, through :func:`register`)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from pipelines.drivermodel.sessions import session_from_result, write_session_csv
from pipelines.drivermodel.tasks import DriverWeights, simulate_drive_cycle
from service.cli.drivermodel import register


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="haulwise")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_simulate_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["drivermodel", "simulate", "--q1s", "300", "--dt-s", "0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    m = out["metrics"]
    assert {"rms_speed_error_mps", "rms_pedal_force_n", "rms_distance_error_m", "peak_pedal_rad"} <= set(m)
    assert m["rms_speed_error_mps"] < 0.5


def test_car_following_and_cycles(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["drivermodel", "simulate", "--task", "car-following", "--q1d", "300", "--dt-s", "0.1"]) == 0
    assert "RMS distance error" in capsys.readouterr().out
    assert _run(["drivermodel", "cycles", "--json"]) == 0
    assert any(c["name"] == "hhddt65" for c in json.loads(capsys.readouterr().out)["cycles"])


def test_sweep(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["drivermodel", "sweep", "--values", "0,10,300", "--dt-s", "0.1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["values"] == [0.0, 10.0, 300.0] and res["rms_pedal_force_n"][0] == 0.0


def test_fit_from_a_session_file(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    from pipelines.drivermodel.cycles import reference_cycle

    c = reference_cycle(0.1)
    s = session_from_result(simulate_drive_cycle(c.speed_mps, 0.1, DriverWeights(q1s=200.0)), name="d1")
    f = tmp_path / "d1.csv"
    write_session_csv(s, f)
    chart = tmp_path / "fit.png"
    assert _run(["drivermodel", "fit", "--session", str(f), "--json", "--chart", str(chart)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["weights"]["q1s"] == pytest.approx(200.0, rel=0.1) and out["converged"]
    assert chart.read_bytes()[:4] == b"\x89PNG"


def test_bad_inputs_exit_2(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_mps\n0,0\n")
    assert _run(["drivermodel", "fit", "--session", str(bad)]) == 2
    assert "missing column" in capsys.readouterr().err
    assert _run(["whatif", "--driver", "nobody"]) == 2
    assert "fit the driver first" in capsys.readouterr().err


def test_whatif_with_named_driver_and_weights_file(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    assert _run(["whatif", "--driver", "aggressive", "--framework", "one-sided", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "one-sided" in out["whatif"]["differences"]
    w = tmp_path / "weights.json"
    w.write_text(json.dumps({"weights": {"q1s": 250.0}}))
    trip = tmp_path / "trip.csv"
    t = np.arange(0, 121.0)
    np.savetxt(trip, np.column_stack([t, np.clip(t / 8, 0, 12)]), delimiter=",", header="time_s,speed_mps", comments="")
    assert _run(["whatif", "--driver", str(w), "--scenario", "trips", "--trip-file", str(trip)]) == 0
    assert "fuel saving" in capsys.readouterr().out


def test_whatif_with_an_eco_pedal_setting(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        _run(
            [
                "whatif",
                "--driver",
                "aggressive",
                "--framework",
                "decentralised",
                "--pedal-target",
                "eco",
                "--eco-speed-mps",
                "15",
                "--haptic",
                "--brake",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["spec"]["pedal"] == {"target": "eco", "haptic": True, "max_speed_mps": 15.0}
    assert out["spec"]["brake"] is True
    assert _run(["whatif", "--driver", "aggressive", "--pedal-target", "eco", "--eco-speed-mps", "99"]) == 2
    assert "pedal.max_speed_mps" in capsys.readouterr().err


def test_simulate_defaults_to_the_thesis_drivers_mean_weights(capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 18: no weight given → q1s = 380 (drive cycle) / q1d = 750 (car following), said in the output."""
    assert _run(["drivermodel", "simulate", "--dt-s", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "thesis drivers' mean, q1s = 380" in out
    assert _run(["drivermodel", "simulate", "--dt-s", "0.1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["weights"]["q1s"] == 380.0 and d["metrics"]["rms_speed_error_mps"] < 0.5
    assert _run(["drivermodel", "simulate", "--dt-s", "0.1", "--task", "car-following", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["weights"]["q1d"] == 750.0 and d["metrics"]["rms_pedal_force_n"] > 0
    assert _run(["drivermodel", "simulate", "--dt-s", "0.1", "--q1s", "0", "--json"]) == 0  # explicit 0 stays 0
    assert json.loads(capsys.readouterr().out)["metrics"]["rms_pedal_force_n"] == 0.0
