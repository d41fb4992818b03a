"""Request and response schemas (pydantic), shared by REST and gRPC."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from dttgf_core import defaults

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
TERMINAL: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})

SiteId = int | str


class Site(BaseModel):
    """One patrol site: ``{id?, lat, lon}`` (WGS84 degrees) or ``{id?, x, y}`` (metres)."""

    model_config = ConfigDict(extra="forbid")

    id: SiteId | None = None
    lat: float | None = Field(None, ge=-90.0, le=90.0, allow_inf_nan=False)
    lon: float | None = Field(None, ge=-180.0, le=180.0, allow_inf_nan=False)
    x: float | None = Field(None, allow_inf_nan=False)
    y: float | None = Field(None, allow_inf_nan=False)

    @field_validator("id")
    @classmethod
    def _id_not_empty(cls, v: SiteId | None) -> SiteId | None:
        if isinstance(v, str) and not v.strip():
            raise ValueError("id must not be empty")
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> Site:
        geo = self.lat is not None or self.lon is not None
        planar = self.x is not None or self.y is not None
        if geo and planar:
            raise ValueError("a site has either lat/lon or x/y, not both")
        if geo and (self.lat is None or self.lon is None):
            raise ValueError("a geographic site needs both lat and lon")
        if planar and (self.x is None or self.y is None):
            raise ValueError("a planar site needs both x and y")
        if not geo and not planar:
            raise ValueError("a site needs lat/lon or x/y")
        return self

    @property
    def kind(self) -> str:
        return "geo" if self.lat is not None else "planar"


class PlanRequest(BaseModel):
    """A site set to plan a closed tour over."""

    model_config = ConfigDict(extra="forbid")

    sites: list[Site] = Field(..., min_length=1)
    home: SiteId | None = Field(
        None, description="index (int) or id of the launch site; the tour starts and ends there")
    solver: str = defaults.SOLVER
    decoder: str = defaults.DECODER
    warmup: bool | None = None
    time_limit_s: float | None = Field(None, gt=0, allow_inf_nan=False)
    deterministic: bool = Field(
        False, description="turn time_limit_s into a fixed work budget, so the same request "
        "gives the same tour on any machine load (the run may take more or less time)")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    solver_params: dict[str, Any] | None = None
    decoder_params: dict[str, Any] | None = None

    @field_validator("sites")
    @classmethod
    def _consistent_sites(cls, sites: list[Site]) -> list[Site]:
        kinds = {s.kind for s in sites}
        if len(kinds) > 1:
            first = sites[0].kind
            bad = next(i for i, s in enumerate(sites) if s.kind != first)
            raise ValueError(f"mixed site kinds: sites[0] is {first} but sites[{bad}] is "
                             f"{sites[bad].kind}; use one kind per request")
        seen: set[SiteId] = set()
        for i, s in enumerate(sites):
            if s.id is None:
                continue
            if s.id in seen:
                raise ValueError(f"duplicate site id {s.id!r} (sites[{i}])")
            seen.add(s.id)
        if seen and any(s.id is None for s in sites):
            raise ValueError("give an id to every site or to none")
        return sites

    @property
    def kind(self) -> str:
        return self.sites[0].kind

    def home_index(self) -> int:
        """The 0-based index of the home site (0 when none is given)."""
        if self.home is None:
            return 0
        if isinstance(self.home, int) and not isinstance(self.home, bool):
            ids = [s.id for s in self.sites]
            if self.home in ids:
                return ids.index(self.home)
            if 0 <= self.home < len(self.sites):
                return self.home
            raise ValueError(f"home index {self.home} is outside 0..{len(self.sites) - 1}")
        ids = [s.id for s in self.sites]
        if self.home not in ids:
            raise ValueError(f"home {self.home!r} is not the id of any site")
        return ids.index(self.home)


class Progress(BaseModel):
    stage: str | None = None
    fraction: float = 0.0
    best_length_m: float | None = None
    elapsed_s: float = 0.0


class ErrorInfo(BaseModel):
    type: str
    message: str


class JobView(BaseModel):
    job_id: str
    status: JobStatus
    progress: Progress = Field(default_factory=Progress)
    error: ErrorInfo | None = None
    n_sites: int | None = None
    attempts: int = 0
    created_at: float | None = None
    started_at: float | None = None
    finished_at: float | None = None


class SubmitResponse(BaseModel):
    job_id: str
    status: JobStatus


class PlanResult(BaseModel):
    job_id: str
    status: JobStatus
    tour: list[SiteId] = Field(description="site ids (or indices when no ids were given), "
                               "in visiting order, starting at home")
    tour_indices: list[int]
    length_m: float
    n_sites: int
    solver: str
    decoder: str
    seed: int
    warmup: bool
    deterministic: bool = Field(
        False, description="no clock decided the tour: the same request gives it again")
    timings: dict[str, float]
    cache: dict[str, bool]


class SolverInfo(BaseModel):
    name: str
    kind: str
    params: dict[str, Any]
    stops: str | None = Field(None, description="what ends the search (decoders)")


class Catalog(BaseModel):
    solvers: list[SolverInfo]
    decoders: list[SolverInfo]


def finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x
