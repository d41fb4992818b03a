from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class JobStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    JOB_STATUS_UNSPECIFIED: _ClassVar[JobStatus]
    JOB_STATUS_QUEUED: _ClassVar[JobStatus]
    JOB_STATUS_RUNNING: _ClassVar[JobStatus]
    JOB_STATUS_SUCCEEDED: _ClassVar[JobStatus]
    JOB_STATUS_FAILED: _ClassVar[JobStatus]
    JOB_STATUS_CANCELLED: _ClassVar[JobStatus]
JOB_STATUS_UNSPECIFIED: JobStatus
JOB_STATUS_QUEUED: JobStatus
JOB_STATUS_RUNNING: JobStatus
JOB_STATUS_SUCCEEDED: JobStatus
JOB_STATUS_FAILED: JobStatus
JOB_STATUS_CANCELLED: JobStatus

class Site(_message.Message):
    __slots__ = ("id", "lat", "lon", "x", "y", "alt_m", "hold_s")
    ID_FIELD_NUMBER: _ClassVar[int]
    LAT_FIELD_NUMBER: _ClassVar[int]
    LON_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    ALT_M_FIELD_NUMBER: _ClassVar[int]
    HOLD_S_FIELD_NUMBER: _ClassVar[int]
    id: str
    lat: float
    lon: float
    x: float
    y: float
    alt_m: float
    hold_s: float
    def __init__(self, id: _Optional[str] = ..., lat: _Optional[float] = ..., lon: _Optional[float] = ..., x: _Optional[float] = ..., y: _Optional[float] = ..., alt_m: _Optional[float] = ..., hold_s: _Optional[float] = ...) -> None: ...

class Vehicle(_message.Message):
    __slots__ = ("id", "count", "start_id", "start_index", "end_id", "end_index", "open", "max_distance_m", "max_sites", "speed_m_s", "sorties")
    ID_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    START_ID_FIELD_NUMBER: _ClassVar[int]
    START_INDEX_FIELD_NUMBER: _ClassVar[int]
    END_ID_FIELD_NUMBER: _ClassVar[int]
    END_INDEX_FIELD_NUMBER: _ClassVar[int]
    OPEN_FIELD_NUMBER: _ClassVar[int]
    MAX_DISTANCE_M_FIELD_NUMBER: _ClassVar[int]
    MAX_SITES_FIELD_NUMBER: _ClassVar[int]
    SPEED_M_S_FIELD_NUMBER: _ClassVar[int]
    SORTIES_FIELD_NUMBER: _ClassVar[int]
    id: str
    count: int
    start_id: str
    start_index: int
    end_id: str
    end_index: int
    open: bool
    max_distance_m: float
    max_sites: int
    speed_m_s: float
    sorties: int
    def __init__(self, id: _Optional[str] = ..., count: _Optional[int] = ..., start_id: _Optional[str] = ..., start_index: _Optional[int] = ..., end_id: _Optional[str] = ..., end_index: _Optional[int] = ..., open: _Optional[bool] = ..., max_distance_m: _Optional[float] = ..., max_sites: _Optional[int] = ..., speed_m_s: _Optional[float] = ..., sorties: _Optional[int] = ...) -> None: ...

class PlanRequest(_message.Message):
    __slots__ = ("sites", "home_id", "home_index", "solver", "decoder", "warmup", "time_limit_s", "seed", "solver_params_json", "decoder_params_json", "deterministic", "vehicles", "objective", "request_id")
    SITES_FIELD_NUMBER: _ClassVar[int]
    HOME_ID_FIELD_NUMBER: _ClassVar[int]
    HOME_INDEX_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    DECODER_FIELD_NUMBER: _ClassVar[int]
    WARMUP_FIELD_NUMBER: _ClassVar[int]
    TIME_LIMIT_S_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    SOLVER_PARAMS_JSON_FIELD_NUMBER: _ClassVar[int]
    DECODER_PARAMS_JSON_FIELD_NUMBER: _ClassVar[int]
    DETERMINISTIC_FIELD_NUMBER: _ClassVar[int]
    VEHICLES_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVE_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    sites: _containers.RepeatedCompositeFieldContainer[Site]
    home_id: str
    home_index: int
    solver: str
    decoder: str
    warmup: bool
    time_limit_s: float
    seed: int
    solver_params_json: str
    decoder_params_json: str
    deterministic: bool
    vehicles: _containers.RepeatedCompositeFieldContainer[Vehicle]
    objective: str
    request_id: str
    def __init__(self, sites: _Optional[_Iterable[_Union[Site, _Mapping]]] = ..., home_id: _Optional[str] = ..., home_index: _Optional[int] = ..., solver: _Optional[str] = ..., decoder: _Optional[str] = ..., warmup: _Optional[bool] = ..., time_limit_s: _Optional[float] = ..., seed: _Optional[int] = ..., solver_params_json: _Optional[str] = ..., decoder_params_json: _Optional[str] = ..., deterministic: _Optional[bool] = ..., vehicles: _Optional[_Iterable[_Union[Vehicle, _Mapping]]] = ..., objective: _Optional[str] = ..., request_id: _Optional[str] = ...) -> None: ...

class Progress(_message.Message):
    __slots__ = ("stage", "fraction", "best_length_m", "elapsed_s", "tour_version")
    STAGE_FIELD_NUMBER: _ClassVar[int]
    FRACTION_FIELD_NUMBER: _ClassVar[int]
    BEST_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    ELAPSED_S_FIELD_NUMBER: _ClassVar[int]
    TOUR_VERSION_FIELD_NUMBER: _ClassVar[int]
    stage: str
    fraction: float
    best_length_m: float
    elapsed_s: float
    tour_version: int
    def __init__(self, stage: _Optional[str] = ..., fraction: _Optional[float] = ..., best_length_m: _Optional[float] = ..., elapsed_s: _Optional[float] = ..., tour_version: _Optional[int] = ...) -> None: ...

class Job(_message.Message):
    __slots__ = ("job_id", "status", "progress", "error_type", "error_message", "n_sites", "attempts")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    ERROR_TYPE_FIELD_NUMBER: _ClassVar[int]
    ERROR_MESSAGE_FIELD_NUMBER: _ClassVar[int]
    N_SITES_FIELD_NUMBER: _ClassVar[int]
    ATTEMPTS_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    status: JobStatus
    progress: Progress
    error_type: str
    error_message: str
    n_sites: int
    attempts: int
    def __init__(self, job_id: _Optional[str] = ..., status: _Optional[_Union[JobStatus, str]] = ..., progress: _Optional[_Union[Progress, _Mapping]] = ..., error_type: _Optional[str] = ..., error_message: _Optional[str] = ..., n_sites: _Optional[int] = ..., attempts: _Optional[int] = ...) -> None: ...

class JobRef(_message.Message):
    __slots__ = ("job_id",)
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    def __init__(self, job_id: _Optional[str] = ...) -> None: ...

class ResultRequest(_message.Message):
    __slots__ = ("job_id", "format", "route")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    ROUTE_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    format: str
    route: int
    def __init__(self, job_id: _Optional[str] = ..., format: _Optional[str] = ..., route: _Optional[int] = ...) -> None: ...

class Route(_message.Message):
    __slots__ = ("vehicle", "vehicle_type", "sortie", "site_ids", "site_indices", "length_m", "duration_s", "closed", "coordinates", "open_path")
    VEHICLE_FIELD_NUMBER: _ClassVar[int]
    VEHICLE_TYPE_FIELD_NUMBER: _ClassVar[int]
    SORTIE_FIELD_NUMBER: _ClassVar[int]
    SITE_IDS_FIELD_NUMBER: _ClassVar[int]
    SITE_INDICES_FIELD_NUMBER: _ClassVar[int]
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    CLOSED_FIELD_NUMBER: _ClassVar[int]
    COORDINATES_FIELD_NUMBER: _ClassVar[int]
    OPEN_PATH_FIELD_NUMBER: _ClassVar[int]
    vehicle: str
    vehicle_type: int
    sortie: int
    site_ids: _containers.RepeatedScalarFieldContainer[str]
    site_indices: _containers.RepeatedScalarFieldContainer[int]
    length_m: float
    duration_s: float
    closed: bool
    coordinates: _containers.RepeatedScalarFieldContainer[float]
    open_path: bool
    def __init__(self, vehicle: _Optional[str] = ..., vehicle_type: _Optional[int] = ..., sortie: _Optional[int] = ..., site_ids: _Optional[_Iterable[str]] = ..., site_indices: _Optional[_Iterable[int]] = ..., length_m: _Optional[float] = ..., duration_s: _Optional[float] = ..., closed: _Optional[bool] = ..., coordinates: _Optional[_Iterable[float]] = ..., open_path: _Optional[bool] = ...) -> None: ...

class Totals(_message.Message):
    __slots__ = ("length_m", "max_route_m", "max_vehicle_m", "n_routes", "n_vehicles_used")
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    MAX_ROUTE_M_FIELD_NUMBER: _ClassVar[int]
    MAX_VEHICLE_M_FIELD_NUMBER: _ClassVar[int]
    N_ROUTES_FIELD_NUMBER: _ClassVar[int]
    N_VEHICLES_USED_FIELD_NUMBER: _ClassVar[int]
    length_m: float
    max_route_m: float
    max_vehicle_m: float
    n_routes: int
    n_vehicles_used: int
    def __init__(self, length_m: _Optional[float] = ..., max_route_m: _Optional[float] = ..., max_vehicle_m: _Optional[float] = ..., n_routes: _Optional[int] = ..., n_vehicles_used: _Optional[int] = ...) -> None: ...

class File(_message.Message):
    __slots__ = ("data", "media_type", "filename")
    DATA_FIELD_NUMBER: _ClassVar[int]
    MEDIA_TYPE_FIELD_NUMBER: _ClassVar[int]
    FILENAME_FIELD_NUMBER: _ClassVar[int]
    data: bytes
    media_type: str
    filename: str
    def __init__(self, data: _Optional[bytes] = ..., media_type: _Optional[str] = ..., filename: _Optional[str] = ...) -> None: ...

class JobUpdate(_message.Message):
    __slots__ = ("job",)
    JOB_FIELD_NUMBER: _ClassVar[int]
    job: Job
    def __init__(self, job: _Optional[_Union[Job, _Mapping]] = ...) -> None: ...

class PlanResult(_message.Message):
    __slots__ = ("job_id", "status", "tour_ids", "tour_indices", "length_m", "n_sites", "solver", "decoder", "seed", "warmup", "timings", "triangulation_cache_hit", "heatmap_cache_hit", "deterministic", "routes", "totals", "objective", "file", "warnings")
    class TimingsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    TOUR_IDS_FIELD_NUMBER: _ClassVar[int]
    TOUR_INDICES_FIELD_NUMBER: _ClassVar[int]
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    N_SITES_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    DECODER_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    WARMUP_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    TRIANGULATION_CACHE_HIT_FIELD_NUMBER: _ClassVar[int]
    HEATMAP_CACHE_HIT_FIELD_NUMBER: _ClassVar[int]
    DETERMINISTIC_FIELD_NUMBER: _ClassVar[int]
    ROUTES_FIELD_NUMBER: _ClassVar[int]
    TOTALS_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVE_FIELD_NUMBER: _ClassVar[int]
    FILE_FIELD_NUMBER: _ClassVar[int]
    WARNINGS_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    status: JobStatus
    tour_ids: _containers.RepeatedScalarFieldContainer[str]
    tour_indices: _containers.RepeatedScalarFieldContainer[int]
    length_m: float
    n_sites: int
    solver: str
    decoder: str
    seed: int
    warmup: bool
    timings: _containers.ScalarMap[str, float]
    triangulation_cache_hit: bool
    heatmap_cache_hit: bool
    deterministic: bool
    routes: _containers.RepeatedCompositeFieldContainer[Route]
    totals: Totals
    objective: str
    file: File
    warnings: _containers.RepeatedCompositeFieldContainer[InputWarning]
    def __init__(self, job_id: _Optional[str] = ..., status: _Optional[_Union[JobStatus, str]] = ..., tour_ids: _Optional[_Iterable[str]] = ..., tour_indices: _Optional[_Iterable[int]] = ..., length_m: _Optional[float] = ..., n_sites: _Optional[int] = ..., solver: _Optional[str] = ..., decoder: _Optional[str] = ..., seed: _Optional[int] = ..., warmup: _Optional[bool] = ..., timings: _Optional[_Mapping[str, float]] = ..., triangulation_cache_hit: _Optional[bool] = ..., heatmap_cache_hit: _Optional[bool] = ..., deterministic: _Optional[bool] = ..., routes: _Optional[_Iterable[_Union[Route, _Mapping]]] = ..., totals: _Optional[_Union[Totals, _Mapping]] = ..., objective: _Optional[str] = ..., file: _Optional[_Union[File, _Mapping]] = ..., warnings: _Optional[_Iterable[_Union[InputWarning, _Mapping]]] = ...) -> None: ...

class InputWarning(_message.Message):
    __slots__ = ("code", "site", "row", "detail")
    CODE_FIELD_NUMBER: _ClassVar[int]
    SITE_FIELD_NUMBER: _ClassVar[int]
    ROW_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    code: str
    site: str
    row: int
    detail: str
    def __init__(self, code: _Optional[str] = ..., site: _Optional[str] = ..., row: _Optional[int] = ..., detail: _Optional[str] = ...) -> None: ...

class BestTour(_message.Message):
    __slots__ = ("job_id", "status", "version", "stage", "length_m", "tour_indices")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    STAGE_FIELD_NUMBER: _ClassVar[int]
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    TOUR_INDICES_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    status: JobStatus
    version: int
    stage: str
    length_m: float
    tour_indices: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, job_id: _Optional[str] = ..., status: _Optional[_Union[JobStatus, str]] = ..., version: _Optional[int] = ..., stage: _Optional[str] = ..., length_m: _Optional[float] = ..., tour_indices: _Optional[_Iterable[int]] = ...) -> None: ...

class ListJobsRequest(_message.Message):
    __slots__ = ("limit", "cursor")
    LIMIT_FIELD_NUMBER: _ClassVar[int]
    CURSOR_FIELD_NUMBER: _ClassVar[int]
    limit: int
    cursor: str
    def __init__(self, limit: _Optional[int] = ..., cursor: _Optional[str] = ...) -> None: ...

class JobSummary(_message.Message):
    __slots__ = ("job_id", "status", "n_sites", "kind", "solver", "decoder", "objective", "n_vehicles", "created_at", "finished_at", "length_m")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    N_SITES_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    DECODER_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVE_FIELD_NUMBER: _ClassVar[int]
    N_VEHICLES_FIELD_NUMBER: _ClassVar[int]
    CREATED_AT_FIELD_NUMBER: _ClassVar[int]
    FINISHED_AT_FIELD_NUMBER: _ClassVar[int]
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    status: JobStatus
    n_sites: int
    kind: str
    solver: str
    decoder: str
    objective: str
    n_vehicles: int
    created_at: float
    finished_at: float
    length_m: float
    def __init__(self, job_id: _Optional[str] = ..., status: _Optional[_Union[JobStatus, str]] = ..., n_sites: _Optional[int] = ..., kind: _Optional[str] = ..., solver: _Optional[str] = ..., decoder: _Optional[str] = ..., objective: _Optional[str] = ..., n_vehicles: _Optional[int] = ..., created_at: _Optional[float] = ..., finished_at: _Optional[float] = ..., length_m: _Optional[float] = ...) -> None: ...

class ListJobsResponse(_message.Message):
    __slots__ = ("jobs", "next_cursor")
    JOBS_FIELD_NUMBER: _ClassVar[int]
    NEXT_CURSOR_FIELD_NUMBER: _ClassVar[int]
    jobs: _containers.RepeatedCompositeFieldContainer[JobSummary]
    next_cursor: str
    def __init__(self, jobs: _Optional[_Iterable[_Union[JobSummary, _Mapping]]] = ..., next_cursor: _Optional[str] = ...) -> None: ...

class ListSolversRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class PluginInfo(_message.Message):
    __slots__ = ("name", "kind", "params_json", "stops")
    NAME_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    PARAMS_JSON_FIELD_NUMBER: _ClassVar[int]
    STOPS_FIELD_NUMBER: _ClassVar[int]
    name: str
    kind: str
    params_json: str
    stops: str
    def __init__(self, name: _Optional[str] = ..., kind: _Optional[str] = ..., params_json: _Optional[str] = ..., stops: _Optional[str] = ...) -> None: ...

class ListSolversResponse(_message.Message):
    __slots__ = ("solvers", "decoders")
    SOLVERS_FIELD_NUMBER: _ClassVar[int]
    DECODERS_FIELD_NUMBER: _ClassVar[int]
    solvers: _containers.RepeatedCompositeFieldContainer[PluginInfo]
    decoders: _containers.RepeatedCompositeFieldContainer[PluginInfo]
    def __init__(self, solvers: _Optional[_Iterable[_Union[PluginInfo, _Mapping]]] = ..., decoders: _Optional[_Iterable[_Union[PluginInfo, _Mapping]]] = ...) -> None: ...
