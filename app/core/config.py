"""The one Settings object, read by the API, the gRPC server and the workers.

Every field can be set from the environment with the ``DTTGF_`` prefix, e.g.
``DTTGF_REDIS_URL=redis://cache:6379/0``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from dttgf_core import defaults

# A site's share of the derived body limit: a 64-character id and every optional field
# (alt_m, hold_s) at full float precision, pretty-printed, fit in it.
BODY_BYTES_PER_SITE = 320


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DTTGF_", env_file=".env", extra="ignore")

    # Redis: None means "start an embedded server" (``dttgf serve`` only).
    redis_url: str | None = None
    redis_socket_timeout_s: float = 5.0
    queue_name: str = "dttgf"
    sync_queue_name: str = "dttgf-sync"

    # Service endpoints.
    api_host: str = "127.0.0.1"
    api_port: int = 8000
    # The gRPC server binds this address only (the image sets 0.0.0.0 inside its
    # container; `dttgf serve --host` sets it to the API's host).
    grpc_host: str = "127.0.0.1"
    grpc_port: int = 50051
    grpc_threads: int = Field(32, ge=2)
    # Calls that hold a server thread for long (WatchJob and the other server streams, the
    # synchronous Plan) get at most this many threads (None: grpc_threads // 2), and one
    # client address at most grpc_max_streams_per_peer of them: unary calls and health
    # checks always keep the rest. Over a cap: RESOURCE_EXHAUSTED at once (app/grpc/guard.py).
    grpc_max_streams: int | None = Field(None, ge=1)
    grpc_max_streams_per_peer: int = Field(4, ge=1)
    # Calls in flight, running or waiting for a thread, past which new calls are refused
    # with RESOURCE_EXHAUSTED (None: 4 x grpc_threads).
    grpc_max_concurrent_rpcs: int | None = Field(None, ge=1)
    # The largest request message gRPC reads (None: GRPC_BYTES_PER_SITE a site of
    # max_sites plus GRPC_REQUEST_HEADROOM; a larger message is refused before it is parsed).
    grpc_max_message_bytes: int | None = Field(None, ge=64 * 1024)
    # The largest response (results and exported files of 100k sites).
    grpc_max_send_message_bytes: int = Field(64 * 1024 * 1024, ge=4 * 1024 * 1024)

    # Request limits.
    max_sites: int = Field(100_000, ge=1)
    # Bodies above this many bytes are refused (413) before they are read whole. None:
    # derived from max_sites (body_limit(): BODY_BYTES_PER_SITE a site plus 1 MiB for the
    # rest of a request, 33 MB at the default max_sites), so raising max_sites raises it.
    # The sites themselves are counted while the JSON is streamed (docs/decisions.md §19).
    max_body_bytes: int | None = Field(None, ge=1024)
    sync_max_sites: int = Field(2_000, ge=1)
    default_time_limit_s: float = Field(defaults.SERVICE_TIME_LIMIT_S, gt=0)
    max_time_limit_s: float = Field(3600.0, gt=0)

    # Backpressure (docs/decisions.md §19). Queued jobs are capped by count and by work
    # (the sum over queued jobs of n_sites × time_limit_s, "site-seconds"); a submit past
    # either is a 503 with Retry-After. 1000 jobs is a day of 90-second jobs for one
    # worker; the work cap (None: two of the largest jobs a client may send, max_sites ×
    # max_time_limit_s × 2 = 7.2e8 site-seconds) stops a few huge jobs queueing hours.
    max_queued_jobs: int = Field(1_000, ge=1)
    max_queued_work: float | None = Field(None, gt=0)
    # Synchronous solves one API (or gRPC) process waits on at once; the next is a 503 at
    # once. 8 leaves most of the 40 threads of the API's pool (32 of gRPC's) free.
    sync_max_concurrent: int = Field(8, ge=1)
    # Retry-After when Redis or the workers are out (no better estimate), and the cap on
    # the estimates of a full queue or full sync slots.
    retry_after_s: float = Field(5.0, gt=0)
    retry_after_max_s: float = Field(600.0, gt=0)
    # /readyz answers 503 when its Redis checks take longer than this.
    ready_timeout_s: float = Field(1.0, gt=0)

    # API keys (docs/decisions.md §22): the limits of a key added without its own. The
    # rate is in the `limits` notation ("100/second", "6000 per minute"), every request
    # of the key counted; jobs are its queued or running ones; work is the sum of
    # n_sites x time_limit_s over its queued jobs (None: max_sites x max_time_limit_s,
    # one of the largest jobs); sites per job (None: max_sites).
    key_rate: str = "100/second"
    key_max_jobs: int = Field(100, ge=1)
    key_max_sites: int | None = Field(None, ge=1)
    key_max_work: float | None = Field(None, gt=0)
    # How long a POST /v1/jobs Idempotency-Key (gRPC request_id) is remembered: a retry
    # within it returns the first job (the IETF draft suggests 24 h).
    idempotency_ttl_s: int = Field(24 * 3600, ge=1)

    # Jobs.
    job_timeout_margin_s: float = Field(60.0, ge=0)
    result_ttl_s: int = Field(7 * 24 * 3600, ge=1)
    # Finished jobs kept at most (count, and bytes their keys take in Redis): past either
    # the oldest finished jobs are evicted before their result TTL, so that results,
    # which the queue caps do not bound, never fill Redis (docs/decisions.md §24). 256 MiB
    # is a quarter of the embedded Redis's maxmemory (redis_maxmemory_bytes).
    max_finished_jobs: int = Field(10_000, ge=1)
    max_finished_bytes: int = Field(256 * 1024 * 1024, ge=1)
    pending_ttl_s: int = Field(2 * 24 * 3600, ge=60)
    progress_interval_s: float = Field(0.25, gt=0)
    # A running job publishes its best tour so far (GET /v1/jobs/{id}/best) at most
    # this often: a tour is O(n) bytes, a progress update a few dozen.
    best_tour_interval_s: float = Field(1.0, gt=0)
    cancel_poll_s: float = Field(0.1, gt=0)
    # A running job whose worker stops renewing its lease for this long is
    # presumed dead: it is retried once, then failed.
    lease_ttl_s: float = Field(6.0, gt=0)
    max_attempts: int = Field(2, ge=1)
    sync_wait_margin_s: float = Field(30.0, ge=0)

    # Caches (triangulations and heatmaps, content-hash keys).
    cache_ttl_s: int = Field(7 * 24 * 3600, ge=1)
    # Cache writes stop while Redis uses more memory than this (bytes; 0: no cap).
    cache_max_memory_bytes: int = Field(512 * 1024 * 1024, ge=0)

    # Worker threads: None divides the machine's cores by the workers on it.
    workers_per_host: int = Field(1, ge=1)
    numba_threads: int | None = Field(None, ge=1)
    torch_threads: int = Field(1, ge=1)
    # Where learned sub-solvers run (the CUDA image sets "cuda").
    torch_device: Literal["cpu", "cuda", "auto"] = "auto"
    # Checkpoints of the learned sub-solvers (None: the weights bundled in the
    # package). Only the host chooses files: clients cannot pass a path.
    pomo_checkpoint: str | None = None
    gcn_checkpoint: str | None = None

    # The embedded Redis of `dttgf serve` (no DTTGF_REDIS_URL): its maxmemory in bytes,
    # policy noeviction as in docker-compose.yml (a write past it is refused, never a job
    # evicted; a submit then answers 503). 1 GiB holds the 512 MiB of caches
    # (cache_max_memory_bytes) and hundreds of large jobs; 0: no limit.
    redis_maxmemory_bytes: int = Field(1024 * 1024 * 1024, ge=0)

    def body_limit(self) -> int:
        """The body size limit in bytes: ``max_body_bytes``, or derived from ``max_sites``."""
        if self.max_body_bytes is not None:
            return self.max_body_bytes
        return self.max_sites * BODY_BYTES_PER_SITE + 1024 * 1024

    def key_sites_limit(self) -> int:
        """Sites per job of a key without its own limit."""
        return self.key_max_sites if self.key_max_sites is not None else self.max_sites

    def key_work_limit(self) -> float:
        """Queued work of a key without its own limit (one of the largest jobs)."""
        if self.key_max_work is not None:
            return self.key_max_work
        return float(self.max_sites) * self.max_time_limit_s

    def queued_work_limit(self) -> float:
        """``max_queued_work``, or two of the largest jobs a client may send."""
        if self.max_queued_work is not None:
            return self.max_queued_work
        return 2.0 * self.max_sites * self.max_time_limit_s

    # Observability (docs/decisions.md §23). Logs: one JSON object a line on stderr, or
    # text; an access line per HTTP request and gRPC call. Responses of at least
    # gzip_min_bytes are gzipped for clients that accept it (0: never).
    log_format: Literal["json", "text"] = "json"
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    access_log: bool = True
    gzip_min_bytes: int = Field(1024, ge=0)

    # The web console (served by the API at /). No base map by default, so the console
    # works offline; a {z}/{x}/{y} tile URL template (e.g.
    # https://tile.openstreetmap.org/{z}/{x}/{y}.png) adds one under geographic sites,
    # for hosts whose browsers reach that server. The attribution is shown on the map.
    tile_url: str | None = None
    tile_attribution: str | None = None

    @field_validator("tile_url")
    @classmethod
    def _tile_template(cls, v: str | None) -> str | None:
        if not v:
            return None
        missing = [p for p in ("{z}", "{x}", "{y}") if p not in v]
        if missing:
            raise ValueError(f"a tile URL template needs {', '.join(missing)}: {v!r}")
        if not v.startswith(("http://", "https://", "/")):
            raise ValueError(f"a tile URL starts with http://, https:// or /: {v!r}")
        return v


    @field_validator("key_rate")
    @classmethod
    def _rate(cls, v: str) -> str:
        from limits import parse

        try:
            parse(v)
        except ValueError:
            raise ValueError(f"not a rate limit such as '100/second' or '600 per "
                             f"minute': {v!r}") from None
        return v

    @model_validator(mode="after")
    def _streams_leave_threads(self) -> Settings:
        if self.grpc_stream_limit() >= self.grpc_threads:
            raise ValueError(f"grpc_max_streams ({self.grpc_max_streams}) must be below "
                             f"grpc_threads ({self.grpc_threads}): unary calls and health "
                             "checks need threads that no stream can take")
        return self

    def grpc_stream_limit(self) -> int:
        """The most long gRPC calls (streams, synchronous plans) at a time."""
        if self.grpc_max_streams is not None:
            return self.grpc_max_streams
        return max(1, self.grpc_threads // 2)

    def grpc_concurrent_rpc_limit(self) -> int:
        return self.grpc_max_concurrent_rpcs or 4 * self.grpc_threads

    def grpc_receive_limit(self) -> int:
        """The largest request message, in bytes: the override, else what ``max_sites``
        sites need with every field set and ids of about 80 characters."""
        if self.grpc_max_message_bytes is not None:
            return self.grpc_max_message_bytes
        return self.max_sites * GRPC_BYTES_PER_SITE + GRPC_REQUEST_HEADROOM


# A site on the wire with every field (lat, lon, alt_m, hold_s: 9 bytes each) and an id
# of up to ~85 bytes (a UUID is 36) fits in 128 bytes; the rest of a request (vehicles,
# the two parameter JSON texts of at most 64 KiB each) in the headroom.
GRPC_BYTES_PER_SITE = 128
GRPC_REQUEST_HEADROOM = 1024 * 1024


@lru_cache
def get_settings() -> Settings:
    return Settings()
