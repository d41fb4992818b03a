"""The one Settings object, read by the API, the gRPC server and the workers.

Every field can be set from the environment with the ``DTTGF_`` prefix, e.g.
``DTTGF_REDIS_URL=redis://cache:6379/0``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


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
    max_body_bytes: int = Field(32 * 1024 * 1024, ge=1024)
    sync_max_sites: int = Field(2_000, ge=1)
    default_time_limit_s: float = Field(10.0, gt=0)
    max_time_limit_s: float = Field(3600.0, gt=0)

    # Jobs.
    job_timeout_margin_s: float = Field(60.0, ge=0)
    result_ttl_s: int = Field(7 * 24 * 3600, ge=1)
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
