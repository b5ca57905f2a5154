# Haulwise production stack. `docker compose up -d --build` (see docs/operations.md).
# Set POSTGRES_PASSWORD and GRAFANA_ADMIN_PASSWORD in the environment or an .env file next to this file.
# Scale a part with e.g. `docker compose up -d --scale api=4 --scale worker=3 --scale dask-worker=4`.
name: haulwise

x-haulwise-env: &haulwise-env
  HAULWISE_DATABASE_URL: postgresql+psycopg://haulwise:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@postgres:5432/haulwise
  HAULWISE_ARCHIVE_DIR: /data/archive
  HAULWISE_LOG_JSON: "true"
  HAULWISE_LOG_LEVEL: INFO
  HAULWISE_DB_POOL_SIZE: "8"
  HAULWISE_MAX_INFLIGHT_REQUESTS: "64"
  HAULWISE_RATE_LIMIT_PACKETS_PER_S: "20"
  HAULWISE_RATE_LIMIT_BURST: "200"
  HAULWISE_TRIP_IDLE_GAP_S: "1800"
  HAULWISE_PIPELINE_SETTLE_S: "30"

x-haulwise-image: &haulwise-image
  image: haulwise:latest
  build:
    context: .
    dockerfile: deploy/Dockerfile
  restart: unless-stopped

services:
  postgres:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_DB: haulwise
      POSTGRES_USER: haulwise
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    command: ["postgres", "-c", "max_connections=300", "-c", "shared_buffers=512MB", "-c", "synchronous_commit=on"]
    volumes:
      - pgdata:/var/lib/postgresql/data
      - ./var/backups:/backups
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U haulwise -d haulwise"]
      interval: 5s
      timeout: 3s
      retries: 20
      start_period: 10s

  # one-shot: apply the Alembic migrations before any API or worker starts
  migrate:
    <<: *haulwise-image
    restart: "no"
    command: ["haulwise", "db", "upgrade"]
    environment: *haulwise-env
    depends_on:
      postgres:
        condition: service_healthy

  api:
    <<: *haulwise-image
    command: ["haulwise", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *haulwise-env
    volumes:
      - archive:/data/archive
    expose:
      - "8000"
    deploy:
      replicas: 3
      resources:
        limits:
          memory: 1g
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3).status != 200)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    depends_on:
      postgres:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully

  worker:
    <<: *haulwise-image
    command: ["haulwise", "worker", "--concurrency", "2"]
    environment: *haulwise-env
    volumes:
      - archive:/data/archive
    stop_grace_period: 60s
    deploy:
      replicas: 2
      resources:
        limits:
          memory: 4g
    healthcheck:
      test: ["CMD", "haulwise", "db", "current"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 30s
    depends_on:
      postgres:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully

  proxy:
    image: nginx:1.27-alpine
    restart: unless-stopped
    ports:
      - "${HAULWISE_HTTP_PORT:-8080}:80"
    volumes:
      - ./deploy/nginx.conf:/etc/nginx/nginx.conf:ro
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1/healthz"]
      interval: 10s
      timeout: 3s
      retries: 5
    depends_on:
      api:
        condition: service_healthy

  # batch pipelines: `haulwise pipeline run --scheduler tcp://dask-scheduler:8786 …` (run inside the network)
  dask-scheduler:
    <<: *haulwise-image
    command: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
    environment: *haulwise-env
    expose:
      - "8786"
      - "8787"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8787/health', timeout=3).status != 200)"]
      interval: 10s
      timeout: 5s
      retries: 5

  dask-worker:
    <<: *haulwise-image
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "1", "--nthreads", "1",
              "--memory-limit", "3GiB", "--dashboard-address", ":8789"]
    environment: *haulwise-env
    volumes:
      - archive:/data/archive
    deploy:
      replicas: 2
      resources:
        limits:
          memory: 4g
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8789/health', timeout=3).status != 200)"]
      interval: 10s
      timeout: 5s
      retries: 5
    depends_on:
      dask-scheduler:
        condition: service_healthy

  prometheus:
    image: prom/prometheus:v2.55.1
    restart: unless-stopped
    command: ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/prometheus",
              "--storage.tsdb.retention.time=30d"]
    volumes:
      - ./deploy/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - prometheus-data:/prometheus
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9090/-/ready"]
      interval: 10s
      timeout: 3s
      retries: 5
    depends_on:
      api:
        condition: service_healthy

  grafana:
    image: grafana/grafana:11.3.0
    restart: unless-stopped
    environment:
      GF_SECURITY_ADMIN_PASSWORD: ${GRAFANA_ADMIN_PASSWORD:?set GRAFANA_ADMIN_PASSWORD}
      GF_USERS_ALLOW_SIGN_UP: "false"
      HAULWISE_PG_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    ports:
      - "${HAULWISE_GRAFANA_PORT:-3000}:3000"
    volumes:
      - ./deploy/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./dashboards:/var/lib/grafana/dashboards:ro
      - grafana-data:/var/lib/grafana
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:3000/api/health"]
      interval: 10s
      timeout: 3s
      retries: 5
    depends_on:
      prometheus:
        condition: service_healthy
      postgres:
        condition: service_healthy

volumes:
  pgdata:
  archive:
  prometheus-data:
  grafana-data:
