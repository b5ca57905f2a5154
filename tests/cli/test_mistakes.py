"""Issue 18: every command of the README's CLI table, driven with its typical mistakes — a typo'd flag
value, an unknown id or name, a wrong token or key, an unreachable URL, an empty file, a backwards
range, a missing or unmigrated database — prints ONE line on stderr naming the problem (and the fix)
and exits 2, without a traceback; the API answers the same mistakes with 422 (backwards range, naming
both bounds) and 404 (unknown truck or driver, naming it).

Most tests call :func:`service.cli.main` in-process (fast); a few run the console script in a
subprocess (the cwd and environment of a new user). Database tests run on SQLite and PostgreSQL
(``db_url``; PostgreSQL fails instead of skipping when ``CI`` is set, tests/conftest.py). No tuned data:
the trips are tiny synthetic ones built here.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.cli import main
from tests.conftest import FleetFixture

REPO = Path(__file__).resolve().parents[2]


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``haulwise ARGV`` in-process: (exit code, stdout, stderr)."""
    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse
        rc = int(exc.code or 0)
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_line(rc: int, err: str, *words: str, code: int = 2) -> str:
    """Assert exit ``code`` and exactly one non-empty stderr line holding every word (case-insensitive)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == code, (rc, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w.lower() in lines[0].lower(), (w, lines[0])
    return lines[0]


def free_port() -> int:
    """A loopback port nobody listens on (bound and released: connecting is refused)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def tiny_trip_csv(path: Path, t0: float, n: int = 400) -> Path:
    """A 20 s synthetic trip in the replay's long-CSV format (the truth: n wheel-speed samples)."""
    from pipelines.tripdata import from_columns, write_long_csv

    t = t0 + np.arange(n) * 0.05
    trip = from_columns({"wheel_speed": (t, np.linspace(0, 20, n)), "ignition": ([t0, t[-1]], [1.0, 0.0])})
    write_long_csv(trip, path)
    return path


# ---------------------------------------------------------------------------------------------------------
# typo'd flag values: argparse types, one line, exit 2 (no database needed)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["fit", "maps", "--truck", "1", "--mass-band", "42000,41000"], ["--mass-band", "LO must be below HI"]),
        (["fit", "maps", "--truck", "1", "--mass-band", "heavy"], ["--mass-band", "LO,HI", "heavy"]),
        (["fit", "maps", "--truck", "1", "--mass-band", "40,41"], ["--mass-band", "kg"]),
        (["fit", "maps", "--truck", "1", "--from", "yesterday"], ["--from", "ISO 8601", "yesterday"]),
        (["pipeline", "run", "--to", "2016-13-45"], ["--to", "2016-13-45"]),
        (["pipeline", "run", "--workers", "0"], ["--workers", "≥ 1"]),
        (["pipeline", "shw", "1"], ["invalid choice", "shw"]),
        (["simulate-fleet", "--start-date", "5/9/2016", "--archive", "x"], ["--start-date", "YYYY-MM-DD"]),
        (["simulate-fleet", "--trucks", "two", "--archive", "x"], ["--trucks", "two"]),
        (["simulate-fleet", "--format", "parquet", "--archive", "x"], ["--format", "parquet"]),
        (["admin", "revoke-token", "abc"], ["token_id", "abc"]),
        (["admin", "set-mass", "1", "-5"], ["mass_kg"]),
        (["admin", "create-token", "--role", "boss"], ["--role", "boss"]),
        (["admin", "assign-driver", "--truck", "1", "--driver", "1", "--from", "noon"], ["--from", "noon"]),
        (["redecode", "x1"], ["trip", "x1"]),
        (["lifecycle", "restore", "0"], ["trip", "0"]),
        (["reports", "rebuild-rollup", "--fleet", "x1"], ["--fleet", "x1"]),
        (["lifecycle", "purge", "--older-than-days", "-1"], ["--older-than-days"]),
        (["replay", "f.csv", "--url", "http://x", "--device-key", "k", "--packet-s", "0"], ["--packet-s"]),
        (["replay", "f.csv", "--url", "http://x", "--device-key", "k", "--first-seq", "-1"], ["--first-seq"]),
        (["import-can", "f.log", "--truck", "1", "--format", "candum"], ["--format", "candum"]),
        (["import-can", "f.log", "--truck", "1", "--channel", "one"], ["--channel", "one"]),
        (["geofences", "lst", "--fleet", "1"], ["invalid choice", "lst"]),
        (["db", "upgrad"], ["invalid choice", "upgrad"]),
        (["serve", "--workers", "many"], ["--workers", "many"]),
        (["worker", "--poll-s", "0"], ["--poll-s"]),
        (["drivermodel", "simulate", "--task", "drive"], ["--task", "drive"]),
        (["drivermodel", "sweep", "--weight", "q9"], ["--weight", "q9"]),
        (["drivermodel", "cycles", "--bogus"], ["unrecognized arguments", "--bogus"]),
        (["geofences", "propose", "--fleet", "1", "--eps-m", "-3"], ["--eps-m"]),
        (["geofences", "import-osm", "x.osm.pbf"], ["--fleet", "required"]),
        (["whatif", "--driver", "x", "--framework", "coop"], ["--framework", "coop"]),
        (["report", "--fleet", "1", "--format", "pdf"], ["--format", "pdf"]),
        (["report", "--fleet", "1", "--driver", "abc"], ["--driver", "abc"]),
        (["report", "--fleet", "1", "--from", "last week"], ["--from", "last week"]),
        (["nonsense"], ["invalid choice", "nonsense"]),
        (["admin"], ["required", "COMMAND"]),
    ],
)
def test_typod_flag_values_are_one_line(capsys: Any, argv: list[str], words: list[str]) -> None:
    rc, _out, err = run(capsys, *argv)
    line = one_line(rc, err, *words)
    assert "--help" in line  # the fix: where the accepted values are listed


def test_mass_band_typo_suggests_the_swap(capsys: Any) -> None:
    rc, _out, err = run(capsys, "fit", "maps", "--truck", "1", "--mass-band", "42000,41000")
    assert "41000,42000" in one_line(rc, err)


def test_debug_flag_shows_the_traceback(capsys: Any, tmp_path: Path, monkeypatch: Any) -> None:
    from service.settings import get_settings

    monkeypatch.setenv("HAULWISE_DATABASE_URL", f"sqlite:///{tmp_path / 'missing.db'}")
    get_settings.cache_clear()
    try:
        rc, _o, err = run(capsys, "pipeline", "show", "1")
        one_line(rc, err, "no database at", "missing.db", "haulwise db upgrade")
        from service.db import DatabaseNotReady

        with pytest.raises(DatabaseNotReady):
            main(["pipeline", "show", "1", "--debug"])
    finally:
        get_settings.cache_clear()
    assert not (tmp_path / "missing.db").exists()  # never created by a read


# ---------------------------------------------------------------------------------------------------------
# files: missing, empty, header-only, wrong format


def test_missing_and_empty_files(capsys: Any, tmp_path: Path) -> None:
    rc, _o, err = run(capsys, "replay", str(tmp_path / "nope.csv"), "--url", "http://127.0.0.1:9", "--device-key", "k")
    one_line(rc, err, "nope.csv", "no such file")
    header = tmp_path / "header.csv"
    header.write_text("time_s,signal,value\n")
    rc, _o, err = run(capsys, "replay", str(header), "--url", "http://127.0.0.1:9", "--device-key", "k")
    one_line(rc, err, "header.csv", "no samples", "nothing to replay")
    rc, _o, err = run(capsys, "drivermodel", "fit", "--session", str(tmp_path / "nope.csv"))
    assert rc == 2 and "nope.csv" in err and "Traceback" not in err
    rc, _o, err = run(capsys, "pipeline", "run", "--archive", str(tmp_path / "nope"))
    one_line(rc, err, "--archive", "not a folder")


# ---------------------------------------------------------------------------------------------------------
# unreachable URLs: said quickly, with the reason


def test_unreachable_url(capsys: Any, tmp_path: Path) -> None:
    import time

    url = f"http://127.0.0.1:{free_port()}"
    trip = tiny_trip_csv(tmp_path / "t.csv", 1.7e9)
    t0 = time.monotonic()
    rc, out, err = run(capsys, "replay", str(trip), "--url", url, "--device-key", "hwd_x_y")
    took = time.monotonic() - t0
    lines = err.strip().splitlines()
    assert rc == 2 and "Traceback" not in err and not out
    assert f"cannot reach {url}" in lines[-1] and "after 3 tries" in lines[-1] and "ConnectError" in lines[-1]
    assert len(lines) == 3 and all("try" in ln for ln in lines[:-1])  # the retries are visible
    assert took < 15, took  # not 47 s of silence
    rc, _o, err = run(capsys, "simulate-fleet", "--post", url, "--admin-token", "hwt_x")
    one_line(rc, err, "cannot reach", url)
    rc, _o, err = run(capsys, "replay", str(trip), "--url", "localhost:8000", "--device-key", "k")
    one_line(rc, err, "--url", "http://127.0.0.1:8000")


# ---------------------------------------------------------------------------------------------------------
# the database: missing, not migrated, unreachable; found where `make run` puts it


def test_default_database_is_the_repositorys_whatever_the_cwd(tmp_path: Path, monkeypatch: Any) -> None:
    from service.settings import Settings

    monkeypatch.delenv("HAULWISE_DATABASE_URL", raising=False)
    monkeypatch.delenv("HAULWISE_ARCHIVE_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    s = Settings(_env_file=None)
    assert s.database_url == f"sqlite:///{REPO / 'var' / 'haulwise.db'}"
    assert s.archive_dir == str(REPO / "var" / "archive")


def test_unmigrated_and_unreachable_databases(capsys: Any, tmp_path: Path, monkeypatch: Any) -> None:
    from service.settings import get_settings

    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    for url, words in [
        (f"sqlite:///{empty}", ["empty.db", "not migrated", "haulwise db upgrade"]),
        ("postgresql+psycopg://postgres@127.0.0.1:1/none", ["cannot open the database", "127.0.0.1:1/none"]),
    ]:
        monkeypatch.setenv("HAULWISE_DATABASE_URL", url)
        get_settings.cache_clear()
        for argv in (["pipeline", "show", "1"], ["fit", "maps", "--truck", "1"], ["admin", "show-fleet", "x"]):
            rc, _o, err = run(capsys, *argv)
            one_line(rc, err, *words, "HAULWISE_DATABASE_URL")
    get_settings.cache_clear()


def test_unmigrated_postgres_database(capsys: Any, postgres_url: str, monkeypatch: Any) -> None:
    """A server database that exists but was never migrated (PostgreSQL's side of 'run db upgrade')."""
    import uuid

    from sqlalchemy import create_engine, text

    from service.settings import get_settings
    from tests.conftest import PG_ADMIN_URL

    name = f"haulwise_unmigrated_{uuid.uuid4().hex[:8]}"
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        monkeypatch.setenv("HAULWISE_DATABASE_URL", PG_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}")
        get_settings.cache_clear()
        rc, _o, err = run(capsys, "pipeline", "show", "1")
        one_line(rc, err, name, "not migrated", "haulwise db upgrade")
    finally:
        get_settings.cache_clear()
        from service.db import _cached_engine

        _cached_engine.cache_clear()
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def test_outside_the_repository_root_a_new_user_gets_one_line(tmp_path: Path) -> None:
    """The console script from another folder: one line, no ./var/haulwise.db created there."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAULWISE_")}
    env["HAULWISE_DATABASE_URL"] = f"sqlite:///{tmp_path / 'db' / 'nothing-here.db'}"
    exe = Path(sys.executable).with_name("haulwise")
    for argv in (["pipeline", "show", "1"], ["fit", "maps", "--truck", "1"]):
        r = subprocess.run([str(exe), *argv], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
        one_line(r.returncode, r.stderr, "no database at", "nothing-here.db", "haulwise db upgrade")
    assert not (tmp_path / "var").exists() and not (tmp_path / "db").exists()
    argv = [str(exe), "--debug", "pipeline", "show", "1"]
    r = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "Traceback" in r.stderr


# ---------------------------------------------------------------------------------------------------------
# unknown ids and names, backwards ranges: the CLI (both databases)


@pytest.fixture
def cli_db(env_settings: Any, fleet: FleetFixture) -> FleetFixture:
    """The CLI pointed at the test database (SQLite or PostgreSQL) holding one fleet."""
    return fleet


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["pipeline", "show", "999999"], ["999999", "not found"]),
        (["pipeline", "run", "--truck", "NOPE"], ["truck", "NOPE", "not found"]),
        (["pipeline", "run", "--driver", "Nobody"], ["driver", "Nobody", "not found"]),
        (["pipeline", "run", "--fleet", "Nope fleet"], ["fleet", "Nope fleet", "not found"]),
        (["fit", "maps", "--truck", "NOPE"], ["truck", "NOPE", "not found"]),
        (["admin", "show-fleet", "NOPE"], ["fleet", "NOPE", "not found"]),
        (["admin", "create-truck", "--fleet", "NOPE", "--registration", "X"], ["fleet", "NOPE", "not found"]),
        (["admin", "create-device", "--truck", "NOPE"], ["truck", "NOPE", "not found"]),
        (["admin", "assign-driver", "--truck", "HW-01", "--driver", "Nobody"], ["driver", "Nobody", "not found"]),
        (["admin", "revoke-token", "999999"], ["999999"]),
        (["admin", "revoke-device", "999999"], ["999999", "not found"]),
        (["admin", "create-driver", "--fleet", "NOPE", "--name", "D"], ["fleet", "NOPE", "not found"]),
        (["admin", "create-fleet", "Acme Haulage"], ["Acme Haulage"]),
        (["db", "upgrade", "nope"], ["nope", "haulwise db current"]),
        (["geofences", "propose", "--fleet", "NOPE"], ["fleet", "NOPE", "not found"]),
        (["geofences", "import-osm", "missing.osm.pbf", "--fleet", "NOPE"], ["NOPE", "not found"]),
        (["admin", "set-mass", "999999", "30000"], ["999999", "not found"]),
        (["admin", "set-time-zone", "NOPE", "Europe/London"], ["fleet", "NOPE", "not found"]),
        (["admin", "set-time-zone", "Acme Haulage", "Mars/Olympus"], ["time_zone", "Mars/Olympus", "IANA"]),
        (["admin", "set-time-zone", "Acme Haulage", "../../etc/passwd"], ["time_zone", "IANA"]),
        (["redecode", "999999"], ["999999", "not found"]),
        (["lifecycle", "restore", "999999"], ["999999", "not found"]),
        (["reports", "rebuild-rollup", "--fleet", "999999"], ["fleet", "999999", "not found"]),
        (["geofences", "list", "--fleet", "NOPE"], ["fleet", "NOPE", "not found"]),
        (["drivermodel", "fit", "--driver", "Nobody"], ["Nobody", "not found"]),
        (["whatif", "--driver", "Nobody"], ["Nobody"]),
        (["report", "--fleet", "NOPE"], ["fleet", "NOPE", "not found"]),
        (["report", "--fleet", "Acme Haulage", "--driver", "999999"], ["999999", "not found"]),
        (["report", "--fleet", "Acme Haulage", "--truck", "999999"], ["999999", "not found"]),
    ],
)
def test_unknown_ids_and_names(capsys: Any, cli_db: FleetFixture, argv: list[str], words: list[str]) -> None:
    rc, _o, err = run(capsys, *argv)
    one_line(rc, err, *words)


@pytest.mark.parametrize(
    "command", [["pipeline", "run"], ["fit", "maps", "--truck", "HW-01"], ["report", "--fleet", "Acme Haulage"]]
)
def test_backwards_range_names_both_bounds(capsys: Any, cli_db: FleetFixture, command: list[str]) -> None:
    rc, _o, err = run(capsys, *command, "--from", "2016-09-06", "--to", "2016-09-05")
    one_line(rc, err, "backwards", "--from", "--to", "2016-09-06", "2016-09-05", "swap")


def test_import_can_unknown_truck_and_missing_file(capsys: Any, cli_db: FleetFixture, tmp_path: Path) -> None:
    log = tmp_path / "bus.log"
    log.write_text("(1473062400.000000) can0 0CF00400#FF7D7D0000FFFFFF\n")
    rc, _o, err = run(capsys, "import-can", str(log), "--truck", "NOPE")
    one_line(rc, err, "truck", "NOPE", "not found")
    rc, _o, err = run(capsys, "import-can", str(tmp_path / "none.log"), "--truck", "HW-01")
    one_line(rc, err, "none.log")


# ---------------------------------------------------------------------------------------------------------
# the API: the same rule (both databases)


def test_api_backwards_ranges_are_422_naming_both_bounds(client: Any, fleet: FleetFixture) -> None:
    h = fleet.h(fleet.manager)
    bad = {"from": "2016-09-06T00:00:00Z", "to": "2016-09-05T00:00:00Z"}
    for url in (
        "/v1/trips",
        f"/v1/drivers/{fleet.driver_id}/report",
        f"/v1/trucks/{fleet.truck_id}/report",
        f"/v1/fleets/{fleet.fleet_id}/report",
    ):
        r = client.get(url, params=bad, headers=h)
        assert r.status_code == 422, (url, r.text)
        msg = r.json()["message"]
        assert "backwards" in msg and "2016-09-06" in msg and "2016-09-05" in msg, (url, msg)
    r = client.post(f"/v1/trucks/{fleet.truck_id}/maps/refit", params=bad, headers=fleet.h(fleet.analyst))
    assert r.status_code == 422 and "backwards" in r.json()["message"], r.text
    ok = client.get("/v1/trips", params={"from": bad["to"], "to": bad["from"]}, headers=h)
    assert ok.status_code == 200 and ok.json() == []


def test_api_unknown_truck_or_driver_is_404_naming_it(client: Any, fleet: FleetFixture) -> None:
    h = fleet.h(fleet.manager)
    for param, value in (("truck", "NOPE"), ("driver", "Nobody"), ("truck", "999999")):
        r = client.get("/v1/trips", params={param: value}, headers=h)
        assert r.status_code == 404, r.text
        assert param in r.json()["message"] and value in r.json()["message"]
    r = client.get("/v1/trips", params={"truck": fleet.registration}, headers=h)
    assert r.status_code == 200 and r.json() == []  # a known truck without trips: an empty list


# ---------------------------------------------------------------------------------------------------------
# against a live service: wrong token, wrong key, the device's sequence continued


def test_simulate_fleet_wrong_admin_token(capsys: Any, live_url: str, fleet: FleetFixture) -> None:
    rc, _o, err = run(capsys, "simulate-fleet", "--post", live_url, "--admin-token", "hwt_wrong")
    one_line(rc, err, "refused the admin token", "401", "--admin-token")
    rc, _o, err = run(capsys, "simulate-fleet", "--post", live_url, "--admin-token", fleet.manager)
    one_line(rc, err, "403", "global admin token")


def test_replay_wrong_key_stops_before_sending(capsys: Any, live_url: str, fleet: FleetFixture, tmp_path: Path) -> None:
    trip = tiny_trip_csv(tmp_path / "t.csv", 1.7e9)
    rc, out, err = run(capsys, "replay", str(trip), "--url", live_url, "--device-key", "hwd_abc_wrong")
    one_line(rc, err, "refused the device key", "401", "--device-key")
    assert not out  # nothing was sent: no summary


def test_replay_continues_the_devices_sequence(
    capsys: Any, live_url: str, fleet: FleetFixture, tmp_path: Path, client: Any
) -> None:
    from pipelines.packets import packetize
    from pipelines.tripdata import read_long_csv

    first = tiny_trip_csv(tmp_path / "a.csv", 1.7e9)
    second = tiny_trip_csv(tmp_path / "b.csv", 1.7e9 + 3600)
    n = len(packetize(read_long_csv(first), 10.0))
    base = ["--url", live_url, "--device-key", fleet.device_key, "--json"]
    rc, out, err = run(capsys, "replay", str(first), *base)
    doc = json.loads(out)
    assert rc == 0 and doc["first_seq"] == 0 and doc["accepted"] == n, (out, err)
    assert "continuing the device's sequence at seq 0" in err
    rc, out, err = run(capsys, "replay", str(second), *base)  # a second file: counted on, no 409
    doc = json.loads(out)
    assert rc == 0 and doc["first_seq"] == n and doc["accepted"] == n and doc["rejected"] == 0, (out, err)
    assert f"seq {n}" in err
    rc, out, err = run(capsys, "replay", str(first), *base)  # the first file again: idempotent
    doc = json.loads(out)
    assert rc == 0 and doc["first_seq"] == 0 and doc["duplicate"] == n and doc["accepted"] == 0, (out, err)
    assert "resending from seq 0" in err
    r = client.get("/v1/ingest/sequence", headers=fleet.dev)
    assert r.status_code == 200 and r.json()["next_seq"] == 2 * n and r.json()["packets"] == 2 * n
    assert client.get("/v1/ingest/sequence", headers=fleet.h(fleet.manager)).status_code == 401


# ---------------------------------------------------------------------------------------------------------
# issue 18 item 4: ambiguous trip codes, redecode without frames, geofences accept (both databases)


def _one_trip(client: Any, fx: FleetFixture, t0: float) -> dict[str, Any]:
    """One packet with ignition on for ``fx``'s truck → its trip (as the API lists it)."""
    from tests.service.factories import make_packet

    pkt = make_packet(0, t0, np.random.default_rng(0), signals=("wheel_speed",), ignition_on=True)
    r = client.post("/v1/ingest/packets", json=pkt, headers=fx.dev)
    assert r.status_code == 201, r.text
    trips: list[dict[str, Any]] = client.get("/v1/trips", headers=fx.h(fx.manager)).json()
    assert len(trips) == 1
    return trips[0]


def test_pipeline_show_ambiguous_code_lists_matches(
    capsys: Any, client: Any, cli_db: FleetFixture, engine: Any
) -> None:
    import time

    from tests.conftest import make_fleet

    other = make_fleet(engine, "Other haulage", "HW-02")
    t0 = float(int(time.time()) - 7200)
    a, b = _one_trip(client, cli_db, t0), _one_trip(client, other, t0)
    assert a["code"] == b["code"]  # the same day's first trip of two trucks
    rc, _o, err = run(capsys, "pipeline", "show", a["code"])
    one_line(rc, err, "ambiguous", a["code"], "--truck", "HW-01", "HW-02", f"trip {a['id']}", f"trip {b['id']}")
    rc, out, err = run(capsys, "pipeline", "show", a["code"], "--truck", "HW-02", "--json")
    assert rc == 0 and json.loads(out)["trip_id"] == b["id"], err
    rc, _o, err = run(capsys, "pipeline", "show", str(a["id"]), "--truck", "HW-02")
    one_line(rc, err, "not found", "HW-02")


def test_redecode_without_frames_says_nothing_to_do(capsys: Any, client: Any, cli_db: FleetFixture) -> None:
    import time

    trip = _one_trip(client, cli_db, float(int(time.time()) - 7200))
    rc, out, err = run(capsys, "redecode", str(trip["id"]))
    assert rc == 0 and "nothing to redecode" in out and "queued" not in out.replace("nothing queued", ""), (out, err)


def test_geofences_accept(capsys: Any, client: Any, cli_db: FleetFixture, engine: Any) -> None:
    from service.db import session_scope
    from service.models import GeofenceRow
    from tests.security.test_access import geofence_doc

    r = client.post("/v1/geofences", json=geofence_doc("A"), headers=cli_db.h(cli_db.analyst))
    assert r.status_code == 201, r.text
    gid = r.json()["id"]
    rc, _o, err = run(capsys, "geofences", "accept", str(gid), "--fleet", str(cli_db.fleet_id))
    one_line(rc, err, f"geofence {gid}", "not a proposal")
    with session_scope(engine) as s:
        row = s.get(GeofenceRow, gid)
        assert row is not None
        row.status = "proposed"
        s.commit()
    rc, out, err = run(capsys, "geofences", "accept", str(gid), "--fleet", str(cli_db.fleet_id), "--json")
    assert rc == 0 and json.loads(out)["status"] == "active", err
    rc, _o, err = run(capsys, "geofences", "accept", "999999", "--fleet", str(cli_db.fleet_id))
    one_line(rc, err, "999999", "not found")


# ---------------------------------------------------------------------------------------------------------
# `make run` (scripts/run_demo.sh) with the port taken: named, and nothing left running


def test_make_run_with_a_busy_port_says_so_and_leaves_nothing_running(tmp_path: Path) -> None:
    """The demo script in a scratch copy of the layout it expects (scripts/ + the repository's .venv)."""
    (tmp_path / "scripts").mkdir()
    (tmp_path / "scripts" / "run_demo.sh").write_text((REPO / "scripts" / "run_demo.sh").read_text())
    (tmp_path / ".venv").symlink_to(REPO / ".venv")
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAULWISE_")}
    env["HAULWISE_DATABASE_URL"] = f"sqlite:///{tmp_path / 'var' / 'haulwise.db'}"
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(64)  # room for the script's probes (nobody accepts them)
        port = busy.getsockname()[1]
        r = subprocess.run(
            ["bash", "scripts/run_demo.sh", "127.0.0.1", str(port)],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert r.returncode == 1, (r.stdout, r.stderr)
    line = one_line(r.returncode, r.stderr, f"port {port}", "already in use", "PORT=", code=1)
    assert "make run" in line
    assert not (tmp_path / "var" / "serve.pid").exists() and not (tmp_path / "var" / "worker.pid").exists()


def test_serve_on_a_busy_port_names_it(capsys: Any) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(8)
        port = busy.getsockname()[1]
        rc, _o, err = run(capsys, "serve", "--port", str(port))
    one_line(rc, err, f"127.0.0.1:{port}", "in use", "--port")


class _FlakyService:
    """A stand-in service: the sequence endpoint answers, every packet gets HTTP 503 (an outage mid-replay)."""

    def __enter__(self) -> str:
        import threading
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        class H(BaseHTTPRequestHandler):
            def log_message(self, *a: Any) -> None:
                pass

            def do_GET(self) -> None:
                body = json.dumps({"device_id": 1, "packets": 0, "next_seq": 0, "seq_at": None}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_POST(self) -> None:
                self.rfile.read(int(self.headers.get("Content-Length", "0")))
                self.send_response(503)
                self.send_header("Content-Length", "0")
                self.end_headers()

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), H)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()


def test_replay_stops_at_the_first_packet_it_gives_up_on(capsys: Any, tmp_path: Path) -> None:
    trip = tiny_trip_csv(tmp_path / "t.csv", 1.7e9)
    with _FlakyService() as url:
        rc, out, err = run(capsys, "replay", str(trip), "--url", url, "--device-key", "k", "--max-retries", "2")
    assert rc == 1 and "Traceback" not in err
    assert "packets=2 sent=1" in out and "gave_up=1" in out and "retries=2" in out, out
    assert "seq 0: HTTP 503; retry in" in err  # each retry is visible
    assert "gave up on seq 0 after 2 retries (HTTP 503)" in err and "rerun the same command" in err


def test_every_readme_command_is_driven_here() -> None:
    """Each command (and subcommand) of the README's CLI table appears in a mistake test of this module."""
    from tests.service.test_cli import _readme_rows, _subcommands

    text = Path(__file__).read_text()
    missing = []
    for groups in _readme_rows():
        for g in groups:
            words = g.split()
            cmd = groups[0].split()[0]
            subs = _subcommands(words[1:]) if words[0] == cmd else _subcommands(words)
            for sub in subs or [None]:
                argv = f'"{cmd}", "{sub}"' if sub else f'"{cmd}"'
                if argv not in text and not (sub is None and f'["{cmd}"' in text):
                    missing.append(argv)
    assert not missing, f"README commands without a mistake test here: {sorted(set(missing))}"
