"""The fleet's own time zone (issue 15 item 4) on SQLite and PostgreSQL: set through the admin API and CLI,
validated, used by the trip page's local times and the reports' period labels; without one the setting
``trip_timezone`` applies."""

from __future__ import annotations

from service.settings import get_settings
from tests.conftest import make_fleet
from tests.service.factories import post_trips
from tests.service.test_trip_track import planted_harsh_trip

T0 = 1_473_055_700.0  # 2016-09-05 06:08 UTC: summer time in Europe and America


def test_admin_sets_validates_and_clears_the_fleet_time_zone(client, fleet, engine):
    h = fleet.h(fleet.admin)
    r = client.patch(f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "Europe/Berlin"}, headers=h)
    assert r.status_code == 200, r.text
    assert r.json()["time_zone"] == "Europe/Berlin"
    assert client.get(f"/v1/admin/fleets/{fleet.fleet_id}", headers=h).json()["time_zone"] == "Europe/Berlin"
    bad = client.patch(f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "Mars/Olympus"}, headers=h)
    assert bad.status_code == 422 and "Mars/Olympus" in bad.text
    other = make_fleet(engine, "Other Haulage", "OT-01")
    assert (
        client.patch(f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "UTC"}, headers=other.h(other.admin))
    ).status_code == 404
    assert (
        client.patch(
            f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "UTC"}, headers=fleet.h(fleet.manager)
        ).status_code
        == 403
    )
    r = client.patch(f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": None}, headers=h)
    assert r.status_code == 200 and r.json()["time_zone"] is None


def test_trip_page_and_report_labels_use_the_fleets_time_zone_else_the_setting(client, fleet, app):
    app.state.settings = app.state.settings.model_copy(update={"trip_timezone": "Europe/London"})
    raw, _, _ = planted_harsh_trip(T0)
    post_trips(client, fleet.device_key, [raw])
    h = fleet.h(fleet.manager)
    tid = client.get("/v1/trips", headers=h).json()[0]["id"]
    doc = client.get(f"/v1/trips/{tid}/track", headers=h).json()
    assert doc["time_zone"] == "Europe/London" and doc["start_local"].endswith("+01:00")  # the setting
    period = {"from": T0 - 3600, "to": T0 + 86400}
    rep = client.get(f"/v1/fleets/{fleet.fleet_id}/report", params=period, headers=h).json()["period"]
    assert rep["time_zone"] == get_settings().trip_timezone  # the reports read the process settings
    r = client.patch(
        f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "America/New_York"}, headers=fleet.h(fleet.admin)
    )
    assert r.status_code == 200
    doc = client.get(f"/v1/trips/{tid}/track", headers=h).json()
    assert doc["time_zone"] == "America/New_York" and doc["start_local"].endswith("-04:00")
    for url in (f"/v1/fleets/{fleet.fleet_id}/report", f"/v1/fleets/{fleet.fleet_id}/ranking"):
        rep = client.get(url, params=period, headers=h).json()["period"]
        assert rep["time_zone"] == "America/New_York" and rep["from_local"] == "2016-09-05T01:08:20-04:00"
        assert rep["from"] == "2016-09-05T05:08:20+00:00"  # the bounds themselves stay UTC


def test_cli_sets_the_fleet_time_zone(engine, env_settings, capsys):
    import json

    from service.cli import main

    f = make_fleet(engine)
    assert main(["admin", "set-time-zone", str(f.fleet_id), "Europe/Paris", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["time_zone"] == "Europe/Paris"
    assert main(["admin", "show-fleet", str(f.fleet_id), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["time_zone"] == "Europe/Paris"
    assert main(["admin", "set-time-zone", str(f.fleet_id), "Nowhere/Land"]) == 2
    assert "not an IANA time zone" in capsys.readouterr().err
    assert main(["admin", "set-time-zone", str(f.fleet_id), "-", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["time_zone"] is None


def test_a_period_without_an_offset_is_the_fleets_local_time(client, fleet, app):
    """A manager's dates (the dashboard sends ``from=2016-09-05``) are the fleet's local midnights in the
    reports, the ranking and the charts; an offset or epoch seconds are taken as given."""
    import datetime as dt
    from zoneinfo import ZoneInfo

    raw, _, _ = planted_harsh_trip(T0)
    post_trips(client, fleet.device_key, [raw])
    h = fleet.h(fleet.manager)
    client.patch(f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "Asia/Tokyo"}, headers=fleet.h(fleet.admin))
    tokyo = ZoneInfo("Asia/Tokyo")
    want_from = dt.datetime(2016, 9, 5, tzinfo=tokyo).timestamp()
    want_to = dt.datetime(2016, 9, 6, 12, 30, tzinfo=tokyo).timestamp()
    local = {"from": "2016-09-05", "to": "2016-09-06T12:30"}
    for url in (f"/v1/fleets/{fleet.fleet_id}/report", f"/v1/drivers/{fleet.driver_id}/report"):
        p = client.get(url, params=local, headers=h).json()["period"]
        assert (p["from_s"], p["to_s"]) == (want_from, want_to) and p["from_local"].startswith(
            "2016-09-05T00:00:00+09:00"
        )
    p = client.get(f"/v1/fleets/{fleet.fleet_id}/ranking", params=local, headers=h).json()["period"]
    assert (p["from_s"], p["to_s"]) == (want_from, want_to)
    given = {"from": "2016-09-05T00:00:00+00:00", "to": str(int(T0 + 86400))}
    p = client.get(f"/v1/fleets/{fleet.fleet_id}/report", params=given, headers=h).json()["period"]
    assert (p["from_s"], p["to_s"]) == (dt.datetime(2016, 9, 5, tzinfo=dt.UTC).timestamp(), float(int(T0 + 86400)))
    chart = client.get(f"/v1/drivers/{fleet.driver_id}/charts/speed_pdf.svg", params=local, headers=h)
    assert chart.status_code == 200
    bad = client.get(f"/v1/fleets/{fleet.fleet_id}/report", params={"from": "2016-13-01"}, headers=h)
    assert bad.status_code == 422 and "'from'" in bad.text


def test_cli_report_reads_a_period_without_an_offset_in_the_fleets_time_zone(engine, env_settings, capsys):
    import datetime as dt
    import json
    from zoneinfo import ZoneInfo

    from service.cli import main

    f = make_fleet(engine)
    assert main(["admin", "set-time-zone", str(f.fleet_id), "America/Chicago", "--json"]) == 0
    capsys.readouterr()
    args = [
        "report",
        "--fleet",
        str(f.fleet_id),
        "--from",
        "2016-09-05",
        "--to",
        "2016-09-06T06:00",
        "--format",
        "json",
    ]
    assert main(args) == 0
    period = json.loads(capsys.readouterr().out)["period"]
    chicago = ZoneInfo("America/Chicago")
    assert period["from_s"] == dt.datetime(2016, 9, 5, tzinfo=chicago).timestamp()
    assert period["to_s"] == dt.datetime(2016, 9, 6, 6, tzinfo=chicago).timestamp()
    assert main([*args[:3], "--from", "2016-09-05T00:00Z", "--to", "1473120000", "--format", "json"]) == 0
    period = json.loads(capsys.readouterr().out)["period"]
    assert (period["from_s"], period["to_s"]) == (dt.datetime(2016, 9, 5, tzinfo=dt.UTC).timestamp(), 1473120000.0)


def test_trip_list_reads_dates_without_an_offset_in_the_fleets_time_zone(client, fleet):
    """The trip list takes a manager's dates as the reports do: the planted trip runs from 06:08 UTC on
    2016-09-05, which is 23:08 on 2016-09-04 in Los Angeles, and ends before the fleet's midnight (07:00 UTC),
    so it is in the fleet's 4 September, not its 5th (read as UTC it would be the other way round); an
    explicit offset is taken as given."""
    raw, _, _ = planted_harsh_trip(T0)
    post_trips(client, fleet.device_key, [raw])
    h = fleet.h(fleet.manager)
    client.patch(
        f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "America/Los_Angeles"}, headers=fleet.h(fleet.admin)
    )

    def listed(**period: str) -> int:
        r = client.get("/v1/trips", params=period, headers=h)
        assert r.status_code == 200, r.text
        return len(r.json())

    assert listed() == 1
    assert listed(**{"from": "2016-09-04", "to": "2016-09-05"}) == 1
    assert listed(**{"from": "2016-09-05", "to": "2016-09-06"}) == 0
    assert listed(**{"from": "2016-09-05T00:00:00+00:00", "to": "2016-09-06T00:00:00+00:00"}) == 1
    csv = client.get("/v1/trips", params={"from": "2016-09-04", "to": "2016-09-05", "format": "csv"}, headers=h)
    assert csv.status_code == 200 and len(csv.text.strip().splitlines()) == 2  # header + the trip


def test_trip_codes_are_made_in_the_fleets_time_zone(client, fleet, app):
    """A trip's code is the fleet's local date where the fleet has a zone, else the setting's: a trip at 06:08
    UTC on 2016-09-05 is 5 September in London (the setting); once the fleet is in Los Angeles, the next
    day's trip (06:08 UTC on 6 September = 23:08 on 5 September there) is the second trip of 5 September."""
    app.state.settings = app.state.settings.model_copy(update={"trip_timezone": "Europe/London"})
    h = fleet.h(fleet.manager)
    raw, _, _ = planted_harsh_trip(T0)
    seq = post_trips(client, fleet.device_key, [raw])
    (first,) = client.get("/v1/trips", headers=h).json()
    assert first["code"] == "2016.09.05-1"
    client.patch(
        f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "America/Los_Angeles"}, headers=fleet.h(fleet.admin)
    )
    raw2, _, _ = planted_harsh_trip(T0 + 86400)  # the next day's trip, 06:08 UTC = 23:08 the day before in LA
    post_trips(client, fleet.device_key, [raw2], first_seq=seq)
    trips = sorted(client.get("/v1/trips", headers=h).json(), key=lambda t: t["start_s"])
    assert [t["code"] for t in trips] == ["2016.09.05-1", "2016.09.05-2"]  # one local day: numbered in start order


def test_a_trips_sample_window_reads_local_times_in_the_fleets_zone(client, fleet):
    """``/v1/trips/{id}/samples?from=…&to=…`` without an offset is the fleet's local time like every other
    time in the API: 23:10–23:12 on 4 September in Los Angeles is 06:10–06:12 UTC on the 5th."""
    import datetime as dt
    from zoneinfo import ZoneInfo

    raw, _, _ = planted_harsh_trip(T0)
    post_trips(client, fleet.device_key, [raw])
    h = fleet.h(fleet.manager)
    client.patch(
        f"/v1/admin/fleets/{fleet.fleet_id}", json={"time_zone": "America/Los_Angeles"}, headers=fleet.h(fleet.admin)
    )
    tid = client.get("/v1/trips", headers=h).json()[0]["id"]
    la = ZoneInfo("America/Los_Angeles")
    lo, hi = (dt.datetime(2016, 9, 4, 23, m, tzinfo=la).timestamp() for m in (10, 12))
    r = client.get(
        f"/v1/trips/{tid}/samples",
        params={"signals": "wheel_speed", "from": "2016-09-04T23:10", "to": "2016-09-04T23:12"},
        headers=h,
    )
    assert r.status_code == 200, r.text
    t = r.json()["signals"]["wheel_speed"]["t"]
    assert len(t) > 0 and min(t) >= lo and max(t) <= hi
    assert max(t) - min(t) > 100  # the two minutes, not an empty or shifted window
