"""Prometheus metrics of the service (docs/decisions.md §23): one set of series for the
API processes, the gRPC server and the workers.

Counters and histograms live in each process (prometheus-client). With
``PROMETHEUS_MULTIPROC_DIR`` set (``dttgf serve`` sets it for every child and empties it
on start), each process writes its values to files there and ``GET /metrics`` of any API
process sums them all (``MultiProcessCollector``): N API processes, the gRPC server and
the workers of one host are one set of series. Without it, each process exposes its own.

What is the same for every process is read from Redis at scrape time by
:class:`RedisCollector` (jobs by status, queue depths, live workers, finished jobs): a
handful of O(1) commands, never a scan, so a scrape stays cheap at any job count.

The environment variable must be set before this module is first imported: the client
picks its value store when it is imported.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

import redis
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Histogram,
    generate_latest,
)
from prometheus_client.core import GaugeMetricFamily, Metric
from prometheus_client.multiprocess import MultiProcessCollector
from prometheus_client.registry import Collector

from app.core.config import Settings

log = logging.getLogger("dttgf.metrics")

MULTIPROC_ENV = "PROMETHEUS_MULTIPROC_DIR"

# Submits take a few ms; a loaded host or a slow Redis, up to seconds.
_FAST = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
# Stages take from milliseconds (a cache hit) to the time limit (decode: up to an hour).
_STAGES = (0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 30.0, 60.0, 300.0, 900.0, 3600.0)

HTTP_REQUESTS = Counter(
    "dttgf_http_requests", "HTTP requests answered, by method, route template and status",
    ["method", "route", "status"])
HTTP_SECONDS = Histogram(
    "dttgf_http_request_duration_seconds", "HTTP request durations, by route template",
    ["method", "route"], buckets=_FAST)
GRPC_REQUESTS = Counter(
    "dttgf_grpc_requests", "gRPC calls ended, by method and status code", ["method", "code"])
GRPC_SECONDS = Histogram(
    "dttgf_grpc_request_duration_seconds", "gRPC call durations, by method", ["method"],
    buckets=_FAST)
SUBMIT_SECONDS = Histogram(
    "dttgf_submit_duration_seconds", "Service-layer submit time (validate, admit, queue), "
    "by outcome, REST and gRPC alike", ["outcome"], buckets=_FAST)
LIMITS_HIT = Counter(
    "dttgf_limits_hit", "Requests refused by a limit, by limit", ["limit"])
STAGE_SECONDS = Histogram(
    "dttgf_stage_duration_seconds", "Pipeline stage durations in the workers, by stage",
    ["stage"], buckets=_STAGES)
CACHE_LOOKUPS = Counter(
    "dttgf_cache_lookups", "Stage cache lookups in the workers, by cache and result",
    ["cache", "result"])
LEASES_REAPED = Counter(
    "dttgf_leases_reaped", "Jobs whose worker died (a running job's lease lapsed, or a job "
    "taken off its queue was never started), by what the reaper did: retried, failed, "
    "redelivered", ["action"])
JOBS_ENDED = Counter(
    "dttgf_jobs_ended", "Jobs that reached a terminal status in this host's workers",
    ["status"])


def limit_hit(limit: str) -> None:
    """Count one refusal by ``limit`` (``queued_jobs``, ``queued_work``, ``sync_solves``,
    ``grpc_streams``, ``grpc_streams_per_peer``; per-key limits add their own names)."""
    LIMITS_HIT.labels(limit=limit).inc()


@contextmanager
def timed_submit() -> Iterator[None]:
    """Observe a submit's duration, labelled ``ok`` or the exception's class name."""
    t = time.perf_counter()
    outcome = "ok"
    try:
        yield
    except BaseException as exc:
        outcome = type(exc).__name__
        raise
    finally:
        SUBMIT_SECONDS.labels(outcome=outcome).observe(time.perf_counter() - t)


class RedisCollector(Collector):
    """Gauges read from Redis at scrape time: queued and running jobs, queue depths, live
    workers. Each is one O(1) or O(log n) command in one pipeline; a Redis error makes
    ``dttgf_redis_up`` 0 and leaves the others out instead of failing the scrape."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings

    def collect(self) -> Iterable[Metric]:
        from app.service.store import RUNNING, WORKERS, queued_keys

        s = self.settings
        up = GaugeMetricFamily("dttgf_redis_up", "Whether Redis answered this scrape")
        try:
            now = float(self.r.time()[0])
            p = self.r.pipeline(transaction=False)
            p.hlen(queued_keys()[1])
            p.scard(RUNNING)
            p.llen(f"rq:queue:{s.queue_name}")
            p.llen(f"rq:queue:{s.sync_queue_name}")
            p.zcount(WORKERS, now, "+inf")
            queued, running, depth, sync_depth, workers = p.execute()
        except redis.RedisError as exc:
            log.warning("metrics: Redis unreachable: %s", exc)
            up.add_metric([], 0)
            yield up
            return
        up.add_metric([], 1)
        yield up
        jobs = GaugeMetricFamily("dttgf_jobs", "Jobs now queued (admitted, not started) or "
                                 "running", labels=["status"])
        jobs.add_metric(["queued"], int(queued))
        jobs.add_metric(["running"], int(running))
        yield jobs
        q = GaugeMetricFamily("dttgf_queue_depth", "Jobs waiting in each RQ queue",
                              labels=["queue"])
        q.add_metric([s.queue_name], int(depth))
        q.add_metric([s.sync_queue_name], int(sync_depth))
        yield q
        w = GaugeMetricFamily("dttgf_workers", "Workers whose heartbeat has not expired")
        w.add_metric([], int(workers))
        yield w


def registry(r: redis.Redis, settings: Settings) -> CollectorRegistry:
    """The registry ``/metrics`` answers from: every process's values (multiprocess
    mode), or this process's, plus the Redis gauges."""
    reg = CollectorRegistry(auto_describe=True)
    if os.environ.get(MULTIPROC_ENV):
        MultiProcessCollector(reg)
    else:
        for c in (HTTP_REQUESTS, HTTP_SECONDS, GRPC_REQUESTS, GRPC_SECONDS, SUBMIT_SECONDS,
                  LIMITS_HIT, STAGE_SECONDS, CACHE_LOOKUPS, LEASES_REAPED, JOBS_ENDED):
            reg.register(_Forward(c))
    reg.register(RedisCollector(r, settings))
    return reg


class _Forward(Collector):
    """One metric of this process, registered in a second registry."""

    def __init__(self, metric: Collector) -> None:
        self.metric = metric

    def collect(self) -> Iterable[Metric]:
        return self.metric.collect()


def exposition(reg: CollectorRegistry) -> tuple[bytes, str]:
    """The text exposition of ``reg`` and its content type."""
    return generate_latest(reg), CONTENT_TYPE_LATEST

