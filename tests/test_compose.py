"""The production stack (docker-compose.yml, deploy/): structure, health checks, volumes, wiring, settings.

Docker cannot run here, so this checks what can be checked without it: ``docker compose config`` when the
compose plugin is installed, and always the YAML structure — every part of the stack is present, every
long-running service has a health check, start order waits on health, replicas, volumes, that every
``HAULWISE_*`` variable is a real setting, and that the proxy, Prometheus and Grafana configs point at
the services and ports the compose file defines. ``tests/e2e`` runs the same services as processes.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml

from service.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
LONG_RUNNING = ("postgres", "api", "worker", "proxy", "dask-scheduler", "dask-worker", "prometheus", "grafana")


@pytest.fixture(scope="module")
def stack() -> dict[str, Any]:
    return yaml.safe_load(COMPOSE.read_text())


def services(stack: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return stack["services"]


def test_every_part_of_the_stack_is_present(stack):
    assert set(LONG_RUNNING) | {"migrate"} <= set(services(stack))


def test_long_running_services_have_health_checks_and_restart(stack):
    for name in LONG_RUNNING:
        svc = services(stack)[name]
        hc = svc.get("healthcheck")
        assert hc and hc.get("test") and hc.get("interval"), f"{name}: no health check"
        assert hc["test"][0] in ("CMD", "CMD-SHELL"), name
        assert svc.get("restart") == "unless-stopped", f"{name}: restart policy"
    assert services(stack)["migrate"]["restart"] == "no"


def test_start_order_waits_for_health(stack):
    s = services(stack)
    for name in ("api", "worker", "migrate"):
        assert s[name]["depends_on"]["postgres"]["condition"] == "service_healthy", name
    for name in ("api", "worker"):
        assert s[name]["depends_on"]["migrate"]["condition"] == "service_completed_successfully", name
    assert s["proxy"]["depends_on"]["api"]["condition"] == "service_healthy"
    assert s["dask-worker"]["depends_on"]["dask-scheduler"]["condition"] == "service_healthy"
    assert s["grafana"]["depends_on"]["prometheus"]["condition"] == "service_healthy"
    for name, svc in s.items():  # every dependency names a real service
        for dep in svc.get("depends_on", {}):
            assert dep in s, f"{name} depends on unknown service {dep}"


def test_replicas_and_memory_limits(stack):
    s = services(stack)
    assert s["api"]["deploy"]["replicas"] >= 2
    assert s["worker"]["deploy"]["replicas"] >= 2
    assert s["dask-worker"]["deploy"]["replicas"] >= 2
    for name in ("api", "worker", "dask-worker"):
        assert re.fullmatch(r"\d+[mg]", s[name]["deploy"]["resources"]["limits"]["memory"]), name
    # replicas are reached through the proxy only: no fixed host port that would clash between them
    assert "ports" not in s["api"] and "ports" not in s["worker"]


def test_volumes_are_declared_and_shared(stack):
    s = services(stack)
    declared = set(stack["volumes"])
    for name, svc in s.items():
        for v in svc.get("volumes", []):
            src = v.split(":", 1)[0]
            if src.startswith("."):
                assert (ROOT / src).exists() or src == "./var/backups", f"{name}: bind mount {src} missing"
            else:
                assert src in declared, f"{name}: volume {src} not declared"
    assert "pgdata:/var/lib/postgresql/data" in s["postgres"]["volumes"]
    # the API, the workers and the Dask workers see the same archive folder at the configured path
    for name in ("api", "worker", "dask-worker"):
        assert f"archive:{s[name]['environment']['HAULWISE_ARCHIVE_DIR']}" in s[name]["volumes"], name


def test_environment_names_real_settings_and_the_database(stack):
    fields = {f"HAULWISE_{k.upper()}" for k in Settings.model_fields}
    s = services(stack)
    for name in ("api", "worker", "migrate", "dask-scheduler", "dask-worker"):
        env = s[name]["environment"]
        unknown = {k for k in env if k.startswith("HAULWISE_")} - fields
        assert not unknown, f"{name}: {unknown} are not settings of service/settings.py"
        url = env["HAULWISE_DATABASE_URL"]
        assert url.startswith("postgresql+psycopg://") and "@postgres:5432/" in url, name
        Settings(
            **{
                k.removeprefix("HAULWISE_").lower(): v
                for k, v in env.items()
                if k.startswith("HAULWISE_") and "${" not in v
            }
        )  # values validate
    pg = s["postgres"]["environment"]
    url = s["api"]["environment"]["HAULWISE_DATABASE_URL"]
    assert f"//{pg['POSTGRES_USER']}:" in url and url.endswith("/" + pg["POSTGRES_DB"])
    # secrets come from the environment, never from the file
    assert pg["POSTGRES_PASSWORD"].startswith("${") and "${POSTGRES_PASSWORD" in url
    assert s["grafana"]["environment"]["GF_SECURITY_ADMIN_PASSWORD"].startswith("${")


def api_port(stack: dict[str, Any]) -> str:
    cmd = services(stack)["api"]["command"]
    return cmd[cmd.index("--port") + 1]


def test_proxy_config_matches_the_api(stack):
    conf = (ROOT / "deploy" / "nginx.conf").read_text()
    assert re.search(rf"server\s+api:{api_port(stack)}\b", conf)
    assert "proxy_pass http://haulwise_api;" in conf
    m = re.search(r"client_max_body_size\s+(\d+)m;", conf)
    assert m and int(m.group(1)) * 1024 * 1024 >= Settings().max_body_bytes
    metrics = re.search(r"location = /metrics \{(.*?)\}", conf, re.S)
    assert metrics and "deny all;" in metrics.group(1)
    assert conf.count("{") == conf.count("}")
    assert services(stack)["proxy"]["volumes"][0].startswith("./deploy/nginx.conf:/etc/nginx/nginx.conf")


def test_prometheus_and_grafana_provisioning(stack):
    prom = yaml.safe_load((ROOT / "deploy" / "prometheus.yml").read_text())
    sd = prom["scrape_configs"][0]["dns_sd_configs"][0]
    assert sd["names"] == ["api"] and str(sd["port"]) == api_port(stack)
    prov = ROOT / "deploy" / "grafana" / "provisioning"
    ds = yaml.safe_load((prov / "datasources" / "haulwise.yml").read_text())["datasources"]
    assert {d["type"] for d in ds} >= {"prometheus", "grafana-postgresql-datasource"}
    assert any(d["url"] == "http://prometheus:9090" for d in ds)
    provider = yaml.safe_load((prov / "dashboards" / "haulwise.yml").read_text())["providers"][0]
    mounts = dict(v.split(":")[:2] for v in services(stack)["grafana"]["volumes"])
    assert mounts["./dashboards"] == provider["options"]["path"]
    assert mounts["./deploy/grafana/provisioning"] == "/etc/grafana/provisioning"
    for f in (ROOT / "dashboards").glob("*.json"):  # whatever dashboards exist are valid JSON for Grafana
        import json

        doc = json.loads(f.read_text())
        assert "panels" in doc or "dashboard" in doc, f.name


def test_dockerfile_installs_the_locked_dependencies_and_runs_unprivileged():
    text = (ROOT / "deploy" / "Dockerfile").read_text()
    assert "FROM python:3.11" in text and "pip install -r requirements.lock" in text
    assert re.search(r"^USER (?!root)\w+", text, re.M)
    for path in re.findall(r"^COPY (\S+) ", text, re.M):
        assert (ROOT / path).exists(), f"Dockerfile copies missing {path}"


def test_docker_compose_config_when_available(tmp_path):
    docker = shutil.which("docker")
    if docker is None or subprocess.run([docker, "compose", "version"], capture_output=True).returncode != 0:
        pytest.skip("the docker compose plugin is not installed; the structure tests above cover the file")
    env = {"POSTGRES_PASSWORD": "x", "GRAFANA_ADMIN_PASSWORD": "y", "PATH": "/usr/bin:/bin"}
    r = subprocess.run([docker, "compose", "-f", str(COMPOSE), "config", "-q"], capture_output=True, env=env)
    assert r.returncode == 0, r.stderr.decode()
