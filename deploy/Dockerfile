# The Haulwise image: API, worker, migrations and Dask scheduler/workers (one image, different commands).
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
RUN apt-get update && apt-get install -y --no-install-recommends postgresql-client && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY requirements.lock ./
RUN pip install -r requirements.lock
COPY pyproject.toml README.md ./
COPY service ./service
COPY pipelines ./pipelines
COPY migrations ./migrations
RUN pip install --no-deps . && useradd --system --uid 10001 haulwise && mkdir -p /data/archive \
    && chown haulwise /data/archive
USER haulwise
EXPOSE 8000
CMD ["haulwise", "serve", "--host", "0.0.0.0", "--port", "8000"]
