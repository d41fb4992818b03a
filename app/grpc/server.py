"""The gRPC server: the RoutePlanner servicer, standard health and reflection.

The servicer only maps messages to the REST schemas and calls the same
service layer (:class:`app.service.jobs.PlannerService`), so jobs are shared
with REST. Errors map to gRPC codes through :func:`app.service.errors.grpc_code_name`.
Every call passes :class:`app.grpc.guard.Guard` first (long calls capped, undecodable
requests INVALID_ARGUMENT), under the size limits of :func:`build_server`.
"""

from __future__ import annotations

import collections
import functools
import json
import logging
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent import futures
from typing import TYPE_CHECKING, Any

import grpc
from google.protobuf import any_pb2, duration_pb2
from google.rpc import code_pb2, error_details_pb2, status_pb2
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection
from pydantic import ValidationError

from app.core.config import Settings, get_settings
from app.core.logging import configure_logging
from app.grpc.compress import compress_interceptors, compress_options
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.guard import Guard
from app.grpc.observe import Observe
from app.service.access import Caller
from app.service.errors import RateLimitedError, field_path, grpc_code_name, retry_after
from app.service.jobs import PlannerService, catalog
from app.service.jsontext import json_object
from app.service.schemas import (
    TERMINAL,
    BestTour,
    InputWarning,
    JobList,
    JobSummary,
    JobView,
    PlanRequest,
    PlanResult,
    RouteResult,
)
from app.service.store import connect
from dttgf_core.errors import DTTGFError, TooLargeError

if TYPE_CHECKING:
    from dttgf_core.export import Export

log = logging.getLogger("dttgf.grpc")
SERVICE_NAME = pb.DESCRIPTOR.services_by_name["RoutePlanner"].full_name

_STATUS = {"queued": pb.JOB_STATUS_QUEUED, "running": pb.JOB_STATUS_RUNNING,
           "succeeded": pb.JOB_STATUS_SUCCEEDED, "failed": pb.JOB_STATUS_FAILED,
           "cancelled": pb.JOB_STATUS_CANCELLED}


def to_plan_request(msg: pb.PlanRequest, max_sites: int | None = None,
                    where: str = "a job") -> PlanRequest:
    """pb.PlanRequest -> the REST schema (pydantic validates both the same way).

    ``max_sites``: more sites than this are refused (TooLargeError, as the service's
    validation would) before any is converted, so an oversized message never becomes
    millions of dicts and models."""
    n = len(msg.sites)
    if max_sites is not None and n > max_sites:
        raise TooLargeError(f"sites: {n} sites exceed the limit of {max_sites} for {where}")
    sites = []
    for s in msg.sites:
        d: dict[str, Any] = {}
        for name in ("id", "lat", "lon", "x", "y", "alt_m", "hold_s"):
            if s.HasField(name):
                d[name] = getattr(s, name)
        sites.append(d)
    body: dict[str, Any] = {"sites": sites, "seed": msg.seed}
    if msg.vehicles:
        body["vehicles"] = [_vehicle(v) for v in msg.vehicles]
    if msg.objective:
        body["objective"] = msg.objective
    which = msg.WhichOneof("home")
    if which:
        body["home"] = getattr(msg, which)
    if msg.solver:
        body["solver"] = msg.solver
    if msg.decoder:
        body["decoder"] = msg.decoder
    if msg.HasField("warmup"):
        body["warmup"] = msg.warmup
    if msg.HasField("time_limit_s"):
        body["time_limit_s"] = msg.time_limit_s
    body["deterministic"] = msg.deterministic
    body["solver_params"] = json_object(msg.solver_params_json, "solver_params_json")
    body["decoder_params"] = json_object(msg.decoder_params_json, "decoder_params_json")
    return PlanRequest(**body)


def _vehicle(v: pb.Vehicle) -> dict[str, Any]:
    """pb.Vehicle -> the REST VehicleSpec's JSON (unset fields left out: their defaults)."""
    d: dict[str, Any] = {}
    for name in ("id", "count", "max_distance_m", "max_sites", "speed_m_s", "sorties"):
        if v.HasField(name):
            d[name] = getattr(v, name)
    start = v.WhichOneof("start")
    if start:
        d["start"] = getattr(v, start)
    end = v.WhichOneof("end")
    if end == "open":
        d["end"] = None if v.open else "start"
    elif end:
        d["end"] = getattr(v, end)
    return d


def route_msg(r: RouteResult) -> pb.Route:
    msg = pb.Route(vehicle=r.vehicle, vehicle_type=r.vehicle_type, sortie=r.sortie,
                   site_ids=[str(s) for s in r.sites], site_indices=r.site_indices,
                   length_m=r.length_m, closed=r.closed, open_path=r.open_path,
                   coordinates=[c for pair in r.coordinates for c in pair])
    if r.duration_s is not None:
        msg.duration_s = r.duration_s
    return msg


def job_msg(v: JobView) -> pb.Job:
    p = v.progress
    prog = pb.Progress(stage=p.stage or "", fraction=p.fraction, elapsed_s=p.elapsed_s,
                       tour_version=p.tour_version)
    if p.best_length_m is not None:
        prog.best_length_m = p.best_length_m
    return pb.Job(job_id=v.job_id, status=_STATUS[v.status], progress=prog,
                  error_type=v.error.type if v.error else "",
                  error_message=v.error.message if v.error else "",
                  n_sites=v.n_sites or 0, attempts=v.attempts)


def best_msg(b: BestTour) -> pb.BestTour:
    msg = pb.BestTour(job_id=b.job_id, status=_STATUS[b.status], version=b.version,
                      stage=b.stage or "", tour_indices=b.tour_indices)
    if b.length_m is not None:
        msg.length_m = b.length_m
    return msg


def summary_msg(s: JobSummary) -> pb.JobSummary:
    msg = pb.JobSummary(job_id=s.job_id, status=_STATUS[s.status], n_sites=s.n_sites,
                        kind=s.kind, solver=s.solver, decoder=s.decoder,
                        objective=s.objective, created_at=s.created_at)
    for name in ("n_vehicles", "finished_at", "length_m"):
        val = getattr(s, name)
        if val is not None:
            setattr(msg, name, val)
    return msg


def jobs_msg(page: JobList) -> pb.ListJobsResponse:
    return pb.ListJobsResponse(jobs=[summary_msg(s) for s in page.jobs],
                               next_cursor=page.next_cursor or "")


def result_msg(r: PlanResult, file: Export | None = None) -> pb.PlanResult:
    msg = pb.PlanResult(
        job_id=r.job_id, status=_STATUS[r.status], tour_ids=[str(t) for t in r.tour],
        tour_indices=r.tour_indices, length_m=r.length_m, n_sites=r.n_sites, solver=r.solver,
        decoder=r.decoder, seed=r.seed, warmup=r.warmup, deterministic=r.deterministic,
        timings=r.timings,
        triangulation_cache_hit=r.cache.get("triangulation", False),
        heatmap_cache_hit=r.cache.get("heatmap", False),
        routes=[route_msg(x) for x in r.routes], objective=r.objective,
        warnings=[warning_msg(w) for w in r.warnings])
    if r.totals is not None:
        t = r.totals
        msg.totals.CopyFrom(pb.Totals(length_m=t.length_m, max_route_m=t.max_route_m,
                                      max_vehicle_m=t.max_vehicle_m, n_routes=t.n_routes,
                                      n_vehicles_used=t.n_vehicles_used))
    if file is not None:
        msg.file.CopyFrom(pb.File(data=file.data, media_type=file.media_type,
                                  filename=file.filename))
    return msg


Metadata = Sequence[tuple[str, str | bytes]]


class _Status(collections.namedtuple("_Status", ("code", "details", "trailing_metadata")),
              grpc.Status):
    pass


def _abort(context: grpc.ServicerContext, exc: DTTGFError, meta: Metadata = ()) -> None:
    """Abort with the error's code (errors.py), and ``meta`` (the key's rate fields). An
    error that says when to retry (a 503's or 429's Retry-After) carries it twice: as
    the trailing metadata ``retry-after`` (whole seconds) and as a ``google.rpc.RetryInfo``
    in the status details (``grpc-status-details-bin``), which gRPC clients and their
    retry policies read."""
    code = getattr(grpc.StatusCode, grpc_code_name(exc))
    if isinstance(exc, RateLimitedError):
        meta = [*meta, *rate_metadata(exc.rate_headers)]
    wait = retry_after(exc)
    if wait is None:
        if meta:
            context.set_trailing_metadata(tuple(meta))
        context.abort(code, str(exc))
    detail = any_pb2.Any()
    detail.Pack(error_details_pb2.RetryInfo(retry_delay=duration_pb2.Duration(seconds=wait)))
    status = status_pb2.Status(code=getattr(code_pb2, code.name), message=str(exc),
                               details=[detail])
    context.abort_with_status(_Status(code, str(exc), (
        *meta, ("retry-after", str(wait)),
        ("grpc-status-details-bin", status.SerializeToString()))))


def rate_metadata(fields: dict[str, str]) -> list[tuple[str, str]]:
    """The RateLimit fields as gRPC metadata (lowercase keys)."""
    return [(k.lower(), v) for k, v in fields.items()]


def authorization(context: grpc.ServicerContext) -> str | None:
    """The ``authorization`` metadata of a call (``Bearer <key>``), as REST's header."""
    for key, value in context.invocation_metadata() or ():
        if key == "authorization":
            return value if isinstance(value, str) else value.decode()
    return None


def warning_msg(w: InputWarning) -> pb.InputWarning:
    msg = pb.InputWarning(code=w.code, site="" if w.site is None else str(w.site),
                          detail=w.detail)
    if w.row is not None:
        msg.row = w.row
    return msg


def _mapped(fn: Callable) -> Callable:
    """Authorize the call (the API key in the ``authorization`` metadata, counted against
    its rate; UNAUTHENTICATED or RESOURCE_EXHAUSTED otherwise), run ``fn(self, request,
    context, caller)`` and translate service errors to gRPC status codes (the one
    mapping in errors.py). A keyed caller's RateLimit fields end every call as trailing
    metadata (``ratelimit-limit``, ...)."""

    @functools.wraps(fn)
    def wrapper(self: Any, request: Any, context: grpc.ServicerContext) -> Any:
        meta: list[tuple[str, str]] = []
        try:
            caller, rate = self.svc.authorize(authorization(context))
            if rate is not None:
                meta = rate_metadata(rate.headers())
            out = fn(self, request, context, caller)
        except ValidationError as exc:
            err = exc.errors()[0]
            field = field_path(err.get("loc", ()))
            if meta:
                context.set_trailing_metadata(tuple(meta))
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, f"{field}: {err.get('msg')}")
        except DTTGFError as exc:
            _abort(context, exc, meta)
        if meta:
            context.set_trailing_metadata(tuple(meta))
        return out

    return wrapper


def _owner(caller: Caller | None) -> str | None:
    return caller.name if caller is not None else None


class RoutePlannerServicer(pb_grpc.RoutePlannerServicer):
    def __init__(self, svc: PlannerService, watch_interval_s: float = 0.1) -> None:
        self.svc = svc
        self.watch_interval_s = watch_interval_s

    @_mapped
    def SubmitJob(self, request: pb.PlanRequest, context: grpc.ServicerContext,
                  caller: Caller | None) -> pb.Job:
        done = self.svc.submit_job(to_plan_request(request, self.svc.settings.max_sites),
                                   caller=caller, idempotency_key=request.request_id or None)
        return job_msg(done.view)

    @_mapped
    def GetJob(self, request: pb.JobRef, context: grpc.ServicerContext,
               caller: Caller | None) -> pb.Job:
        return job_msg(self.svc.view(request.job_id, owner=_owner(caller)))

    @_mapped
    def CancelJob(self, request: pb.JobRef, context: grpc.ServicerContext,
                  caller: Caller | None) -> pb.Job:
        return job_msg(self.svc.cancel(request.job_id, owner=_owner(caller)))

    @_mapped
    def GetResult(self, request: pb.ResultRequest, context: grpc.ServicerContext,
                  caller: Caller | None) -> pb.PlanResult:
        route = request.route if request.HasField("route") else None
        who = _owner(caller)
        if not request.format:
            return result_msg(self.svc.result(request.job_id, route=route, owner=who))
        file = self.svc.result_file(request.job_id, request.format, route, owner=who)
        return result_msg(self.svc.result(request.job_id, owner=who), file)

    @_mapped
    def Plan(self, request: pb.PlanRequest, context: grpc.ServicerContext,
             caller: Caller | None) -> pb.PlanResult:
        return result_msg(self.svc.solve_now(to_plan_request(
            request, self.svc.settings.sync_max_sites, "synchronous solve"), caller=caller))

    @_mapped
    def ListSolvers(self, request: pb.ListSolversRequest, context: grpc.ServicerContext,
                    caller: Caller | None) -> pb.ListSolversResponse:
        cat = catalog()

        def info(items: list) -> list[pb.PluginInfo]:
            return [pb.PluginInfo(name=i.name, kind=i.kind, params_json=json.dumps(i.params),
                                  stops=i.stops or "") for i in items]

        return pb.ListSolversResponse(solvers=info(cat.solvers), decoders=info(cat.decoders))

    @_mapped
    def GetBestTour(self, request: pb.JobRef, context: grpc.ServicerContext,
                    caller: Caller | None) -> pb.BestTour:
        return best_msg(self.svc.best(request.job_id, owner=_owner(caller)))

    @_mapped
    def ListJobs(self, request: pb.ListJobsRequest, context: grpc.ServicerContext,
                 caller: Caller | None) -> pb.ListJobsResponse:
        return jobs_msg(self.svc.list_jobs(request.limit or 20, request.cursor or None,
                                           owner=_owner(caller)))

    def WatchJob(self, request: pb.JobRef, context: grpc.ServicerContext) -> Iterator[pb.JobUpdate]:
        # A generator cannot use the decorator's abort-on-return path for the
        # first error, so map it here. The watch counts once against the key's rate, and
        # its RateLimit fields (of that count) end the stream as trailing metadata, as
        # they end every unary call (set now: gRPC sends them when the stream ends).
        try:
            caller, rate = self.svc.authorize(authorization(context))
        except DTTGFError as exc:
            _abort(context, exc)
        meta = rate_metadata(rate.headers()) if rate is not None else []
        if meta:
            context.set_trailing_metadata(tuple(meta))
        who = _owner(caller)
        gone = threading.Event()
        context.add_callback(gone.set)
        last = None
        while not gone.is_set():
            try:
                view = self.svc.view(request.job_id, owner=who)
            except DTTGFError as exc:
                _abort(context, exc, meta)
            key = (view.status, view.progress.stage, view.progress.fraction,
                   view.progress.best_length_m, view.progress.tour_version)
            if key != last:
                last = key
                yield pb.JobUpdate(job=job_msg(view))
            if view.status in TERMINAL:
                return
            gone.wait(self.watch_interval_s)
        log.info("watch of %s ended: the client went away", request.job_id)


class HealthReporter(threading.Thread):
    """Keeps grpc.health.v1 in step with Redis and worker readiness."""

    def __init__(self, svc: PlannerService, servicer: health.HealthServicer,
                 interval: float = 1.0) -> None:
        super().__init__(daemon=True, name="grpc-health")
        self.svc = svc
        self.servicer = servicer
        self.interval = interval
        self.stop_event = threading.Event()

    def check(self) -> None:
        try:
            self.svc.ready()
            status = health_pb2.HealthCheckResponse.SERVING
        except Exception:
            status = health_pb2.HealthCheckResponse.NOT_SERVING
        for name in ("", SERVICE_NAME):
            self.servicer.set(name, status)

    def run(self) -> None:
        while not self.stop_event.is_set():
            self.check()
            self.stop_event.wait(self.interval)


def build_server(settings: Settings | None = None, port: int | None = None,
                 host: str | None = None) -> tuple[grpc.Server, int, HealthReporter]:
    """A started server bound to ``host`` (None: ``settings.grpc_host``) and ``port``
    (None: ``settings.grpc_port``; 0: any free port). Returns (server, port, health)."""
    settings = settings or get_settings()
    host = settings.grpc_host if host is None else host
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"  # an IPv6 address in host:port form
    svc = PlannerService(connect(settings), settings)
    # Bounded: a message over the receive limit is refused before it is parsed; long
    # calls take at most grpc_stream_limit() of the threads (app/grpc/guard.py); calls
    # past the concurrent limit, queued for a thread, are refused at once.
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=settings.grpc_threads,
                                   thread_name_prefix="grpc"),
        # Observe first: the calls Guard refuses are counted and logged too.
        interceptors=[Observe(settings.access_log),
                      Guard(settings.grpc_stream_limit(), settings.grpc_max_streams_per_peer),
                      *compress_interceptors(settings.gzip_min_bytes)],
        options=[("grpc.max_receive_message_length", settings.grpc_receive_limit()),
                 ("grpc.max_send_message_length", settings.grpc_max_send_message_bytes),
                 *compress_options(settings.gzip_min_bytes)],
        maximum_concurrent_rpcs=settings.grpc_concurrent_rpc_limit())
    pb_grpc.add_RoutePlannerServicer_to_server(RoutePlannerServicer(svc), server)
    hs = health.HealthServicer()
    health_pb2_grpc.add_HealthServicer_to_server(hs, server)
    reflection.enable_server_reflection(
        (SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME), server)
    bound = server.add_insecure_port(f"{host}:{settings.grpc_port if port is None else port}")
    reporter = HealthReporter(svc, hs)
    reporter.check()
    reporter.start()
    server.start()
    return server, bound, reporter


def main() -> int:
    settings = get_settings()
    configure_logging(settings.log_format, settings.log_level)
    server, port, _ = build_server(settings)
    log.info("gRPC RoutePlanner on port %d", port)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        server.stop(grace=2)
    return 0
