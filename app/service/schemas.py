"""Request and response schemas (pydantic), shared by REST and gRPC."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    StrictBool,
    StrictFloat,
    StrictInt,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from dttgf_core import defaults

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
TERMINAL: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})

SiteId = int | str

# Bounds on every number a client sends, so that no request sizes a worker absurdly.
MAX_ALT_M = 10_000.0          # metres above (or below: negative) home
MIN_ALT_M = -1_000.0
MAX_HOLD_S = 24 * 3600.0      # loiter seconds at one site
MAX_VEHICLE_TYPES = 64
MAX_VEHICLES = 1_000          # physical vehicles, over every type
MAX_SORTIES = 10_000          # routes one vehicle may fly one after the other
MAX_DISTANCE_M = 20_000_000.0  # half the Earth's circumference
MAX_SPEED_M_S = 1_000.0
# Planar coordinates, metres from any origin: 100,000 km, far beyond any patrol area, and
# small enough that every squared distance stays exact to well under a millimetre (a
# span of 1e308 overflows to inf and the plan's length to NaN).
MAX_PLANAR_M = 1e8
MAX_SITE_ID_CHARS = 256

# The formats of dttgf_core.export.FORMATS, spelled out for the OpenAPI enum (a test
# keeps them equal).
ExportFormat = Literal["geojson", "qgc-plan", "wpl", "csv"]


def _site_id(v: object) -> SiteId | None:
    if v is None or (isinstance(v, int) and not isinstance(v, bool)):
        return v
    if isinstance(v, str) and v.strip() and len(v) <= MAX_SITE_ID_CHARS:
        return v
    if isinstance(v, str):
        raise ValueError("id must not be empty" if not v.strip() else
                         f"id has {len(v)} characters; the most is {MAX_SITE_ID_CHARS}")
    raise ValueError(f"expected an integer or a string id, got {_short(v)}")


def _short(v: object) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


# An id is an integer or a non-empty string; one error naming the field (not one per
# member of the union), and never a bool.
SiteIdField = Annotated[SiteId | None, PlainValidator(_site_id), WithJsonSchema(
    {"anyOf": [{"type": "integer"}, {"type": "string", "minLength": 1,
                                     "maxLength": MAX_SITE_ID_CHARS}, {"type": "null"}]})]

# A site is geographic (lat and lon numbers, no x/y) or planar (x and y, no lat/lon):
# said in the schema too, so that a generated request ({}, {lat: 1}) is what the
# validator accepts (schemathesis).
_SITE_KINDS: dict[str, Any] = {"anyOf": [
    {"required": ["lat", "lon"], "properties": {
        "lat": {"type": "number"}, "lon": {"type": "number"},
        "x": {"type": "null"}, "y": {"type": "null"}}},
    {"required": ["x", "y"], "properties": {
        "x": {"type": "number"}, "y": {"type": "number"},
        "lat": {"type": "null"}, "lon": {"type": "null"}}}]}


class Site(BaseModel):
    """One patrol site: ``{id?, lat, lon}`` (WGS84 degrees) or ``{id?, x, y}`` (metres).

    Numbers are JSON numbers (strict: not strings, not booleans; an integer is fine)."""

    # One example per kind: a generated example with all four coordinates is refused.
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"id": "tower-3", "lat": 59.35, "lon": 18.1, "alt_m": 60, "hold_s": 20},
        {"id": 17, "x": 1250.0, "y": -340.5}], **_SITE_KINDS})

    id: SiteIdField = None
    lat: StrictFloat | None = Field(None, ge=-90.0, le=90.0, allow_inf_nan=False)
    lon: StrictFloat | None = Field(None, ge=-180.0, le=180.0, allow_inf_nan=False)
    x: StrictFloat | None = Field(None, ge=-MAX_PLANAR_M, le=MAX_PLANAR_M, allow_inf_nan=False,
                            description="metres; |x| at most 1e8")
    y: StrictFloat | None = Field(None, ge=-MAX_PLANAR_M, le=MAX_PLANAR_M, allow_inf_nan=False,
                            description="metres; |y| at most 1e8")
    alt_m: StrictFloat | None = Field(
        None, ge=MIN_ALT_M, le=MAX_ALT_M, allow_inf_nan=False,
        description="flight altitude at this site, metres above home (exports; unset: the "
        "exporter's default altitude)")
    hold_s: StrictFloat | None = Field(
        None, ge=0.0, le=MAX_HOLD_S, allow_inf_nan=False,
        description="loiter seconds at this site (route durations and mission exports)")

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


def _site_ref(v: object) -> SiteId | None:
    if v is None or (isinstance(v, int) and not isinstance(v, bool)):
        return v
    if isinstance(v, str) and v.strip():
        return v
    raise ValueError(f"expected a site id or a 0-based index, got {v!r}")


def _sorties(v: object) -> int | str:
    if v == "auto":
        return "auto"
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_SORTIES:
        raise ValueError(f'expected "auto" or an integer in 1..{MAX_SORTIES}, got {v!r}')
    return v


# One error per field (not one per member of a union), naming the field itself.
SiteRef = Annotated[SiteId | None, PlainValidator(_site_ref), WithJsonSchema(
    {"anyOf": [{"type": "integer"}, {"type": "string", "minLength": 1}, {"type": "null"}]})]
Sorties = Annotated[Literal["auto"] | int, PlainValidator(_sorties), WithJsonSchema(
    {"anyOf": [{"const": "auto"}, {"type": "integer", "minimum": 1, "maximum": MAX_SORTIES}]})]


class VehicleSpec(BaseModel):
    """One vehicle type of a fleet (read by :func:`dttgf_core.routing.spec.fleet_from_spec`).

    Each of its ``count`` vehicles flies routes (sorties) one after the other, each from
    ``start`` to ``end`` within ``max_distance_m`` and ``max_sites``.
    """

    model_config = ConfigDict(extra="forbid")

    id: str | None = Field(None, min_length=1, max_length=64,
                           description="a name for the routes (default v1, v2, ... by vehicle)")
    count: StrictInt = Field(1, ge=1, le=MAX_VEHICLES, description="identical vehicles")
    start: SiteRef = Field(None, description="where every route of this type starts "
                                  "(default: home); a start site is a depot, not a waypoint")
    end: SiteRef = Field(
        "start", description='"start" (closed route back to its start, the default), a site '
        "(a depot where the route ends), or null (an open path that ends at its last "
        'waypoint). A site whose id is the string "start" cannot be named here')
    max_distance_m: StrictFloat | None = Field(
        None, gt=0, le=MAX_DISTANCE_M, allow_inf_nan=False,
        description="the range of one route in metres (geodesic for lat/lon sites), the "
        "flight back included when closed")
    max_sites: StrictInt | None = Field(
        None, ge=1, le=1_000_000, description="the most waypoints (mission items) one route "
        "may have, its start and end not counted")
    speed_m_s: StrictFloat | None = Field(None, gt=0, le=MAX_SPEED_M_S, allow_inf_nan=False,
                                    description="cruise speed, for route durations")
    sorties: Sorties = Field(
        "auto", description='routes one vehicle may fly one after the other: "auto" (as many '
        "as needed when the type has a max_distance_m or max_sites, else 1) or a cap")

    def spec(self) -> dict[str, Any]:
        """The JSON form :func:`~dttgf_core.routing.spec.fleet_from_spec` reads (and the
        job stores): every field, ``end`` null kept apart from ``end`` left out."""
        return self.model_dump()


def plan_examples() -> dict[str, dict[str, Any]]:
    """Valid requests, one per site kind and use, for the OpenAPI request bodies (Swagger
    UI offers them in "Try it out"; a test submits each)."""
    return {
        "geographic": {
            "summary": "lat/lon sites, one closed tour from home",
            "value": {"sites": [{"id": "base", "lat": 59.33, "lon": 18.06},
                                {"id": "a", "lat": 59.35, "lon": 18.10},
                                {"id": "b", "lat": 59.31, "lon": 18.12},
                                {"id": "c", "lat": 59.36, "lon": 18.01},
                                {"id": "d", "lat": 59.30, "lon": 18.03}],
                      "home": "base", "time_limit_s": 2}},
        "fleet": {
            "summary": "lat/lon sites, two drones with a range and a waypoint cap",
            "value": PlanRequest.model_config["json_schema_extra"]["examples"][0]},  # type: ignore[index]
        "planar": {
            "summary": "x/y sites in metres, one closed tour",
            "value": {"sites": [{"x": 0, "y": 0}, {"x": 400, "y": 30}, {"x": 380, "y": 520},
                                {"x": -60, "y": 610}, {"x": -250, "y": 240}],
                      "home": 0, "time_limit_s": 2}},
    }


class PlanRequest(BaseModel):
    """A site set to plan: one closed tour from home, or the routes of a fleet.

    Types are strict, as JSON has them: numbers are numbers (not "1.5"), booleans are
    true/false (not 1 or "true"); an integer is fine where a number is expected."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{
            "sites": [{"id": "base", "lat": 59.33, "lon": 18.06},
                      {"id": "a", "lat": 59.35, "lon": 18.10, "alt_m": 60, "hold_s": 20},
                      {"id": "b", "lat": 59.31, "lon": 18.12},
                      {"id": "c", "lat": 59.36, "lon": 18.01, "alt_m": 45}],
            "home": "base",
            "vehicles": [{"id": "drone", "count": 2, "max_distance_m": 12000,
                          "max_sites": 50, "speed_m_s": 12, "sorties": "auto"}],
            "objective": "min_max", "time_limit_s": 5}]})

    sites: list[Site] = Field(..., min_length=1)
    home: SiteRef = Field(
        None, description="index (int) or id of the launch site; the tour starts and ends "
        "there, and so do the routes of every vehicle that names no start")
    vehicles: list[VehicleSpec] | None = Field(
        None, min_length=1, max_length=MAX_VEHICLE_TYPES,
        description="the fleet (vehicle types); left out: one vehicle, one closed tour "
        "from home through every site")
    objective: Literal["min_total", "min_max"] = Field(
        defaults.OBJECTIVE, description="with vehicles: min_total minimises the sum of route "
        "lengths, min_max the longest vehicle workload (the sum of its sorties)")
    solver: str = defaults.SOLVER
    decoder: str = defaults.DECODER
    warmup: StrictBool | None = defaults.WARMUP
    time_limit_s: StrictFloat | None = Field(
        defaults.TIME_LIMIT, gt=0, allow_inf_nan=False,
        description="seconds for planning; left out: the host's default_time_limit_s "
        f"(DTTGF_DEFAULT_TIME_LIMIT_S, {defaults.SERVICE_TIME_LIMIT_S:g} unless changed), "
        "as a queued job must end")
    deterministic: StrictBool = Field(
        defaults.DETERMINISTIC, description="turn time_limit_s into a fixed work budget, so "
        "the same request gives the same tour on any machine load (the run may take more or "
        "less time)")
    seed: StrictInt = Field(defaults.SEED, ge=0, le=2**31 - 1)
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

    @field_validator("vehicles")
    @classmethod
    def _fleet_size(cls, vehicles: list[VehicleSpec] | None) -> list[VehicleSpec] | None:
        if vehicles is not None and sum(v.count for v in vehicles) > MAX_VEHICLES:
            raise ValueError(f"{sum(v.count for v in vehicles)} vehicles exceed the limit "
                             f"of {MAX_VEHICLES}")
        return vehicles

    @property
    def kind(self) -> str:
        return self.sites[0].kind

    def site_ids(self) -> list[SiteId] | None:
        """The sites' ids (None when they have none)."""
        return [s.id for s in self.sites if s.id is not None] if self.sites[0].id is not None \
            else None

    def home_index(self) -> int:
        """The 0-based index of the home site (defaults.HOME, 0, when none is given)."""
        if self.home is None:
            return defaults.HOME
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
    tour_version: int = Field(
        0, description="increments each time a new best tour is published; fetch GET "
        "/v1/jobs/{job_id}/best when it changes")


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


class RouteResult(BaseModel):
    """One route (sortie) of one vehicle."""

    vehicle: str = Field(description="the vehicle's label: its type's id (with -k when the "
                         "type has several vehicles), else v1, v2, ... over the fleet")
    vehicle_type: int = Field(description="0-based index of its type in the request's vehicles")
    sortie: int = Field(description="0-based order of this route among its vehicle's routes")
    sites: list[SiteId] = Field(description="site ids (or indices) in flying order: the start, "
                                "the waypoints, then the end when it is another site; a "
                                "closed route does not repeat its start")
    site_indices: list[int]
    coordinates: list[list[float]] = Field(
        description="one [lat, lon] (or [x, y] for planar sites) per entry of sites, in the "
        "same (flying) order")
    length_m: float = Field(description="geodesic metres for lat/lon sites (planar metres for "
                            "x/y), the flight back included when closed")
    duration_s: float | None = Field(None, description="length / speed_m_s plus the "
                                     "waypoints' hold_s; null without a speed")
    closed: bool = Field(description="the route flies back to its start")
    open_path: bool = Field(False, description="the route ends at its last waypoint (its "
                            "vehicle's end is null); neither closed nor open_path: it ends "
                            "at the end depot, the last entry of sites")


class Totals(BaseModel):
    length_m: float = Field(description="the sum of the routes' lengths")
    max_route_m: float = Field(description="the longest route")
    max_vehicle_m: float = Field(description="the longest vehicle workload (its sorties' sum)")
    n_routes: int
    n_vehicles_used: int


class PlanResult(BaseModel):
    job_id: str
    status: JobStatus
    tour: list[SiteId] = Field(description="site ids (or indices when no ids were given), "
                               "in visiting order, starting at home. With vehicles: the "
                               "giant tour over every site that the routes were cut from")
    tour_indices: list[int]
    length_m: float = Field(description="the closed length of tour (geodesic for lat/lon "
                            "sites); with vehicles the plan's total is totals.length_m")
    n_sites: int
    solver: str
    decoder: str
    seed: int
    warmup: bool
    deterministic: bool = Field(
        False, description="no clock decided the tour: the same request gives it again")
    timings: dict[str, float]
    cache: dict[str, bool]
    objective: str = "min_total"
    routes: list[RouteResult] = Field(
        default_factory=list, description="the plan, ordered by vehicle then sortie: "
        "without vehicles one closed route from home (the tour)")
    totals: Totals | None = None
    warnings: list[InputWarning] = Field(
        default_factory=list, description="sites that look wrong though they are valid "
        "(lat and lon swapped, far from all the others), each named with the numbers "
        "(dttgf_core.checks); the plan visits them all the same")


class BestTour(BaseModel):
    """The best tour of a job so far (GET /v1/jobs/{job_id}/best)."""

    job_id: str
    status: JobStatus
    version: int = Field(description="the published tour's version (progress.tour_version "
                         "when it was published); a finished job's tour is its result, with "
                         "the last published version, or 1 if none was published")
    stage: str | None = Field(None, description="the stage that found it (warmup, decode); "
                              "done: the job's result")
    length_m: float | None = Field(
        None, description="its closed length in the planner's units: metres, on the "
        "projection of lat/lon sites while the job runs (the result's geodesic "
        "length_m once it has finished)")
    tour_indices: list[int] = Field(description="0-based rows of the request's sites, in "
                                    "visiting order, starting at home")


class JobSummary(BaseModel):
    """One job of GET /v1/jobs."""

    job_id: str
    status: JobStatus
    n_sites: int
    kind: Literal["geo", "planar"]
    solver: str
    decoder: str
    objective: str
    n_vehicles: int | None = Field(None, description="the sum of the vehicle types' "
                                   "counts; null for a request without vehicles")
    created_at: float
    finished_at: float | None = None
    length_m: float | None = Field(None, description="the result's totals.length_m (else "
                                   "its length_m), once it has one")


class JobList(BaseModel):
    jobs: list[JobSummary] = Field(description="newest first (by created_at)")
    next_cursor: str | None = Field(None, description="pass as cursor for the next page; "
                                    "null on the last page")


class SiteRejection(BaseModel):
    field: str = Field(description="where, as the strict readers name it: upload:LINE "
                       "(CSV, 1-based line) or upload:features[K] (GeoJSON)")
    row: int | None = Field(None, description="the 0-based data row (CSV: records after "
                            "the header, blank lines not counted; GeoJSON: the feature)")
    detail: str


# At most this many rejections are listed in ParsedSites (n_rejected counts them all).
MAX_REJECTIONS_LISTED = 100


class ParsedSites(BaseModel):
    """A site file read by the service's readers (POST /v1/sites/parse)."""

    kind: Literal["geo", "planar"]
    n: int = Field(description="the valid sites")
    sites: list[Site] = Field(description="the valid sites, in file order, as a "
                              "PlanRequest's sites")
    rejected: list[SiteRejection] = Field(
        description=f"the rows skipped and why (the first {MAX_REJECTIONS_LISTED})")
    n_rejected: int


class SolverInfo(BaseModel):
    name: str
    kind: str
    params: dict[str, Any] = Field(description="every parameter a client may set, with "
                                   "its default")
    maxima: dict[str, int | float] = Field(default_factory=dict, description="the largest value "
                                     "this service takes for a parameter, where it has one")
    stops: str | None = Field(None, description="what ends the search (decoders)")


class Catalog(BaseModel):
    solvers: list[SolverInfo]
    decoders: list[SolverInfo]


def finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x


class JobSites(BaseModel):
    """A job's sites as stored: what a client that did not submit it needs to draw it."""

    job_id: str
    kind: Literal["geo", "planar"]
    n_sites: int
    ids: list[SiteId] | None = Field(description="the sites' ids in request order; null "
                                     "when the request gave none (rows are the ids)")
    coordinates: list[list[float]] = Field(description="one [lat, lon] (or [x, y] for planar "
                                           "sites) per site, in request order: the rows "
                                           "that tour_indices and site_indices refer to")


class InputWarning(BaseModel):
    """A site that looks wrong though it is valid (PlanResult.warnings)."""

    code: Literal["lat_lon_swapped", "far_outlier", "more_warnings"] = Field(
        description="lat_lon_swapped: far from the other sites, and near them with lat and "
        "lon swapped; far_outlier: far from the other sites (more than 10 times their "
        "median distance from their median centre, and over 10 km); more_warnings: how "
        "many more sites were flagged than are listed")
    site: SiteId | None = Field(description="the site's id, else its 0-based row; null "
                                "for more_warnings")
    row: int | None = Field(description="the site's 0-based row in the request's sites")
    detail: str = Field(description="what is wrong, with the distances")


PlanResult.model_rebuild()
