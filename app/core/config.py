"""The one Settings object, read by the API, the gRPC server and the workers.

Every field can be set from the environment with the ``DTTGF_`` prefix, e.g.
``DTTGF_REDIS_URL=redis://cache:6379/0``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

from pydantic import Field, field_validator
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
    grpc_threads: int = Field(32, ge=1)
    # 100k sites are ~4 MB as messages; leave room for results and headroom.
    grpc_max_message_bytes: int = Field(64 * 1024 * 1024, ge=4 * 1024 * 1024)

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


@lru_cache
def get_settings() -> Settings:
    return Settings()
