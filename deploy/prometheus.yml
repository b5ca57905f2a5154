# Scrapes every API replica (Docker DNS returns one A record per replica).
global:
  scrape_interval: 15s
scrape_configs:
  - job_name: haulwise-api
    metrics_path: /metrics
    dns_sd_configs:
      - names: ["api"]
        type: A
        port: 8000
        refresh_interval: 30s
