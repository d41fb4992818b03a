# Prometheus scrape config for dttgf (docs/decisions.md §23).
#   prometheus --config.file=docker/prometheus.yml
# In Compose, mount it at /etc/prometheus/prometheus.yml and give the scraper the
# network the api service is on. /metrics of any API process answers for every API
# process, the gRPC server and the workers that share its PROMETHEUS_MULTIPROC_DIR (one
# host: `dttgf serve` sets it up; Compose: one shared volume, see the decisions), plus the
# job counts it reads from Redis at scrape time.
global:
  scrape_interval: 15s
  evaluation_interval: 15s

scrape_configs:
  - job_name: dttgf
    metrics_path: /metrics
    static_configs:
      - targets: ["api:8000"]
        labels:
          service: dttgf
