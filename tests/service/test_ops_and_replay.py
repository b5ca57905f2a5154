"""Operational endpoints and ``haulwise replay`` against a live server."""

from __future__ import annotations

import numpy as np

from pipelines.tripdata import from_columns, write_long_csv
from service.cli import main
from tests.service.factories import make_packet


def test_healthz_readyz_metrics(client, fleet):
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 200 and r.json()["migrations"]["current"] == r.json()["migrations"]["head"]
    rng = np.random.default_rng(0)
    client.post("/v1/ingest/packets", json=make_packet(0, 1.7e9, rng, signals=("wheel_speed",)), headers=fleet.dev)
    client.post("/v1/ingest/packets", json={"seq": 1, "signals": {"nope": {"t": [1.7e9], "v": [1]}}}, headers=fleet.dev)
    m = client.get("/metrics").text
    assert "haulwise_ingest_samples_total" in m and 'haulwise_ingest_packets_total{outcome="accepted"}' in m
    assert 'haulwise_ingest_rejects_total{reason="invalid_packet"}' in m
    assert 'haulwise_http_request_seconds_bucket{le="0.005",route="/v1/ingest/packets"}' in m


def test_readyz_reports_migrations_behind(tmp_path):
    from fastapi.testclient import TestClient

    from service import migrate
    from service.app import create_app
    from service.settings import Settings

    url = f"sqlite:///{tmp_path / 'old.db'}"
    migrate.upgrade(url, "0001")
    app = create_app(Settings(database_url=url))
    with TestClient(app) as c:
        r = c.get("/readyz")
    assert r.status_code == 503 and r.json()["migrations"]["current"] == "0001"
    app.state.engine.dispose()


def test_replay_cli_prints_counts_and_fails_on_rejection(live_url, fleet, tmp_path, capsys):
    t0 = 1.7e9
    t = t0 + np.arange(400) * 0.05
    trip = from_columns({"wheel_speed": (t, np.linspace(0, 50, t.size)), "ignition": ([t0, t[-1]], [1.0, 0.0])})
    good = tmp_path / "trip.csv"
    write_long_csv(trip, good)
    rc = main(["replay", str(good), "--url", live_url, "--device-key", fleet.device_key, "--json"])
    import json

    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    from pipelines.packets import packetize

    n = len(packetize(trip, 10.0))
    assert rc == 0 and out["accepted"] == out["packets"] == n and out["rejected"] == 0
    rc = main(["replay", str(good), "--url", live_url, "--device-key", fleet.device_key, "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and out["duplicate"] == n and out["accepted"] == 0
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,signal,value\n1700000000.0,wheel_speed,999\n")  # above the physical range
    rc = main(["replay", str(bad), "--url", live_url, "--device-key", fleet.device_key, "--first-seq", "100"])
    captured = capsys.readouterr()
    assert rc == 1 and "rejected=1" in captured.out and "physical range" in captured.err
    assert main(["replay", str(tmp_path / "missing.csv"), "--url", live_url, "--device-key", "x"]) == 2
