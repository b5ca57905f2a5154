"""Simulator-session CSV format: round trip, bad input, metrics (§3.4, eq 3.45)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.drivermodel.errors import SessionFormatError
from pipelines.drivermodel.sessions import (
    Session,
    cost_diagram_png,
    estimate_headway,
    parse_session_csv,
    read_session_csv,
    session_metrics,
    session_to_csv,
    write_session_csv,
)
from pipelines.drivermodel.tasks import Headway, TaskKind


def _session(n: int = 1500, dt: float = 0.02, lead: bool = False, seed: int = 0) -> Session:
    rng = np.random.default_rng(seed)
    t = dt * np.arange(n)
    v = 8 + 4 * np.sin(t / 7) + 0.1 * rng.standard_normal(n)
    pos = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    phi = np.clip(0.05 + 0.02 * np.sin(t / 3), 0, 0.36)
    f = 10 + rng.uniform(0, 5, n)
    return Session(
        t, phi, f, np.zeros(n), v, pos, None if lead else v + 0.3, pos + 2.0 * v + 5.0 if lead else None, "s"
    )


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), lead=st.booleans(), dt=st.sampled_from([0.02, 0.05, 0.1]))
def test_csv_round_trip(seed: int, lead: bool, dt: float) -> None:
    s = _session(n=int(25 / dt) + 1, dt=dt, lead=lead, seed=seed)
    back = parse_session_csv(session_to_csv(s), name="s")
    assert back.task is s.task
    for a, b in [
        (s.t_s, back.t_s),
        (s.pedal_rad, back.pedal_rad),
        (s.speed_mps, back.speed_mps),
        (s.position_m, back.position_m),
        (s.pedal_force_n, back.pedal_force_n),
    ]:
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


def test_file_round_trip_and_position_integrated_when_absent(tmp_path) -> None:  # type: ignore[no-untyped-def]
    s = _session()
    p = tmp_path / "driver1-run1.csv"
    write_session_csv(s, p)
    back = read_session_csv(p)
    assert back.name == "driver1-run1"
    text = session_to_csv(s).splitlines()
    header = text[0].split(",")
    i = header.index("position_m")
    stripped = "\n".join(",".join(c for j, c in enumerate(r.split(",")) if j != i) for r in text)
    no_pos = parse_session_csv(stripped)
    np.testing.assert_allclose(no_pos.position_m, s.position_m, rtol=1e-8, atol=1e-6)


def _csv_with(s: Session, **cols: np.ndarray) -> str:
    text = session_to_csv(s).splitlines()
    header = text[0].split(",")
    data = np.loadtxt(text[1:], delimiter=",")
    for k, v in cols.items():
        data[:, header.index(k)] = v
    return ",".join(header) + "\n" + "\n".join(",".join(repr(float(x)) for x in r) for r in data)


def test_bad_input_gives_clear_errors() -> None:
    s = _session()
    with pytest.raises(SessionFormatError, match=r"missing column.*pedal_force_n"):
        parse_session_csv("time_s,pedal_position_rad,feedback_force_n,speed_mps\n0,0,0,0\n")
    t = s.t_s.copy()
    t[500] = t[499]
    with pytest.raises(SessionFormatError, match="strictly increasing; row 500"):
        parse_session_csv(_csv_with(s, time_s=t))
    with pytest.raises(SessionFormatError, match="looks like percent"):
        parse_session_csv(_csv_with(s, pedal_position_rad=s.pedal_rad * 100 / 0.36))
    with pytest.raises(SessionFormatError, match="looks like km/h"):
        parse_session_csv(_csv_with(s, speed_mps=s.speed_mps * 3.6 + 30))
    with pytest.raises(SessionFormatError, match="too short"):
        parse_session_csv(session_to_csv(_session(n=300)))
    with pytest.raises(SessionFormatError, match="non-numeric"):
        parse_session_csv(session_to_csv(s).replace("\n0,", "\nabc,", 1))
    with pytest.raises(SessionFormatError, match="does not exist"):
        read_session_csv("/nonexistent/session.csv")


def test_metrics_and_headway_on_a_known_constant_headway() -> None:
    s = _session(n=15000, lead=True)
    hw = estimate_headway(s)
    assert hw.t_thw_s == pytest.approx(2.0, abs=1e-6) and hw.l_thw_m == pytest.approx(5.0, abs=1e-5)
    m = session_metrics(s)
    sel = (s.t_s >= 60) & (s.t_s <= 240)
    assert m.mean_thw_s == pytest.approx(float(np.mean(2.0 + 5.0 / s.speed_mps[sel])), rel=1e-9)
    assert m.rms_distance_error_m == pytest.approx(0.0, abs=1e-5)
    assert m.rms_pedal_force_n == pytest.approx(float(np.sqrt(np.mean(s.pedal_force_n**2))))
    dc = session_metrics(_session())
    assert dc.rms_speed_error_mps == pytest.approx(0.3)


def test_cost_diagram_is_png() -> None:
    m = session_metrics(_session())
    png = cost_diagram_png({"driver 1": m, "driver 2": m}, TaskKind.DRIVE_CYCLE)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_headway_needs_a_lead_vehicle() -> None:
    with pytest.raises(SessionFormatError, match="lead_position_m"):
        estimate_headway(_session())
    assert Headway().t_thw_s == 2.0


def test_driver_metrics_average_the_runs() -> None:
    from pipelines.drivermodel.sessions import driver_metrics

    a, b = _session(seed=1), _session(seed=2)
    m = driver_metrics([a, b])
    assert m.rms_pedal_force_n == pytest.approx(
        0.5 * (session_metrics(a).rms_pedal_force_n + session_metrics(b).rms_pedal_force_n)
    )
    assert m.rms_distance_error_m is None
