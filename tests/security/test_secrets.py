"""Credentials: hashed at rest, revocable, compared in constant time, never logged."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pytest
from sqlalchemy import text

from service import auth, deps
from service.db import session_scope
from tests.service.factories import make_packet


def all_text_in_db(engine: Any) -> str:
    """Every value of every credential-bearing table, as one string (a leak would show up verbatim)."""
    chunks = []
    with engine.connect() as c:
        for table in ("api_tokens", "devices"):
            for row in c.execute(text(f"SELECT * FROM {table}")):
                chunks.extend(str(v) for v in row)
    return "\n".join(chunks)


def secret_part(credential: str) -> str:
    return credential.split("_", 2)[2]


def test_secrets_are_stored_only_as_sha256_digests(engine, fleet, global_admin):
    stored = all_text_in_db(engine)
    for cred in (fleet.device_key, fleet.manager, fleet.analyst, fleet.admin, global_admin):
        assert secret_part(cred) not in stored and cred not in stored
        assert auth.hash_secret(secret_part(cred)) in stored  # what is stored is the digest
    for cred in (fleet.manager, fleet.admin):
        assert len(secret_part(cred)) >= 43  # 256 bits of token_urlsafe


def test_user_token_revocation_is_immediate(client, fleet, global_admin):
    from service.admin import service as svc

    h = fleet.h(fleet.manager)
    assert client.get("/v1/trips", headers=h).status_code == 200
    with session_scope(client.app.state.engine) as s:
        from service.models import ApiToken

        tok_id = s.query(ApiToken.id).filter(ApiToken.token_prefix == fleet.manager.split("_")[1]).scalar()
    # a fleet admin of another fleet cannot revoke it (404), the fleet's admin can
    other = None
    with session_scope(client.app.state.engine) as s:
        f2 = svc.create_fleet(s, "Other fleet")
        other = svc.create_token(s, f2.id, "admin").secret
    assert client.post(f"/v1/admin/tokens/{tok_id}/revoke", headers=fleet.h(other)).status_code == 404
    assert client.get("/v1/trips", headers=h).status_code == 200
    r = client.post(f"/v1/admin/tokens/{tok_id}/revoke", headers=fleet.h(fleet.admin))
    assert r.status_code == 200 and r.json()["revoked"] is True
    r = client.get("/v1/trips", headers=h)
    assert r.status_code == 401 and r.json()["error"] == "unauthorized"


def test_device_key_revocation_takes_effect_after_the_cache(client, fleet, monkeypatch):
    monkeypatch.setattr(deps, "DEVICE_CACHE_S", 0.2)
    deps._device_cache.clear()
    t0 = time.time() - 3600
    rng = np.random.default_rng(0)
    assert (
        client.post(
            "/v1/ingest/packets", json=make_packet(0, t0, rng, signals=("wheel_speed",)), headers=fleet.dev
        ).status_code
        == 201
    )
    r = client.post(f"/v1/admin/devices/{fleet.device_id}/revoke", headers=fleet.h(fleet.admin))
    assert r.status_code == 200
    time.sleep(0.3)
    r = client.post(
        "/v1/ingest/packets", json=make_packet(1, t0 + 10, rng, signals=("wheel_speed",)), headers=fleet.dev
    )
    assert r.status_code == 401
    deps._device_cache.clear()


def test_wrong_secret_with_a_valid_prefix_is_rejected(client, fleet):
    prefix = fleet.manager.split("_")[1]
    forged = f"hwt_{prefix}_{'A' * 43}"
    assert client.get("/v1/trips", headers=fleet.h(forged)).status_code == 401
    dev_prefix = fleet.device_key.split("_")[1]
    r = client.post("/v1/ingest/packets", json={"seq": 0}, headers={"X-Device-Key": f"hwd_{dev_prefix}_{'B' * 43}"})
    assert r.status_code == 401


def test_verification_uses_constant_time_comparison(monkeypatch):
    """``auth.verify`` compares digests with ``hmac.compare_digest`` (no early-exit ``==``)."""
    import hmac

    calls: list[tuple[str, str]] = []
    real = hmac.compare_digest

    def spy(a: Any, b: Any) -> bool:
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(auth.hmac, "compare_digest", spy)
    new = auth.mint(auth.TOKEN_KIND)
    s = secret_part(new.plaintext)
    assert auth.verify(s, new.digest) is True
    assert auth.verify(s + "x", new.digest) is False
    assert calls == [(auth.hash_secret(s), new.digest), (auth.hash_secret(s + "x"), new.digest)]


def test_no_secret_in_logs(client, fleet, global_admin, caplog: pytest.LogCaptureFixture, capfd):
    """A run with creations, failures and revocations logs no credential (captured at DEBUG)."""
    caplog.set_level(logging.DEBUG)
    from service.observability import JsonFormatter

    secrets = [fleet.device_key, fleet.manager, fleet.analyst, fleet.admin, global_admin]
    root = {"Authorization": f"Bearer {global_admin}"}
    r = client.post("/v1/admin/tokens", json={"fleet": str(fleet.fleet_id), "role": "analyst"}, headers=root)
    secrets.append(r.json()["secret"])
    r = client.post("/v1/admin/devices", json={"truck": str(fleet.truck_id)}, headers=root)
    secrets.append(r.json()["secret"])
    t0 = time.time() - 3600
    rng = np.random.default_rng(1)
    client.post("/v1/ingest/packets", json=make_packet(0, t0, rng, signals=("wheel_speed",)), headers=fleet.dev)
    client.post("/v1/ingest/packets", json={"seq": "bad"}, headers=fleet.dev)
    client.post("/v1/ingest/packets", json={"seq": 0}, headers={"X-Device-Key": fleet.device_key + "x"})
    client.get("/v1/trips", headers=fleet.h(fleet.manager + "x"))
    client.get("/v1/trips", headers={"Authorization": fleet.device_key})
    client.post("/v1/admin/tokens/999999/revoke", headers=root)
    fmt = JsonFormatter()
    logged = "\n".join([r.getMessage() for r in caplog.records] + [fmt.format(r) for r in caplog.records])
    out, err = capfd.readouterr()
    logged += out + err
    assert caplog.records, "nothing was captured: the log check would be vacuous"
    for cred in secrets:
        assert secret_part(cred) not in logged, "a credential's secret reached the log"
    assert auth.redact(fleet.device_key).endswith("_…") and secret_part(fleet.device_key) not in auth.redact(
        fleet.device_key
    )
