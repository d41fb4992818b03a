"""REST routes under /v1: they only map HTTP to the service layer."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Query, Request, Response, status
from starlette.concurrency import run_in_threadpool

from app.api.deps import (
    INLINE_BODY_BYTES,
    authorize,
    get_service,
    owner,
    plan_bytes,
    read_plan_inline,
    run_plan,
    sync_plan_body,
)
from app.api.problems import problems
from app.service.access import Caller
from app.service.jobs import PlannerService, catalog
from app.service.schemas import (
    BestTour,
    Catalog,
    ExportFormat,
    JobList,
    JobSites,
    JobView,
    ParsedSites,
    PlanRequest,
    PlanResult,
    SubmitResponse,
    plan_examples,
)
from app.service.sites import MEDIA_TYPES as SITE_MEDIA_TYPES
from app.service.sites import SiteFormat
from dttgf_core.export import MEDIA_TYPES

# Every /v1 route needs an API key once one exists, checked before the body is read
# (router dependencies run first); routes that act for the caller name it too (FastAPI
# runs the dependency once a request).
router = APIRouter(prefix="/v1", dependencies=[Depends(authorize)])
Service = Annotated[PlannerService, Depends(get_service)]
Who = Annotated[Caller | None, Depends(authorize)]

# The plan body is read by a dependency (counted while streamed, validated off the event
# loop: app/api/deps.py), so the document gets its schema here; Swagger UI's "Try it out"
# offers the examples, one per site kind and use (each a valid request).
# A submit reads its body as bytes: parsing, validating and queueing run together in one
# thread (app/api/deps.py: run_plan).
RawPlanBody = Annotated[bytes, Depends(plan_bytes)]
SyncPlanBody = Annotated[PlanRequest, Depends(sync_plan_body)]
_PLAN_BODY: dict[str, Any] = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"$ref": "#/components/schemas/PlanRequest"},
                         "examples": plan_examples()}}}}


@router.post("/jobs", status_code=status.HTTP_202_ACCEPTED, response_model=SubmitResponse,
             tags=["jobs"], responses=problems(400, 401, 409, 413, 422, 429, 503),
             openapi_extra=_PLAN_BODY)
async def submit_job(
    # The caller before the body: a request without a key gets its 401 unread.
    request: Request, caller: Who, body: RawPlanBody, svc: Service,
    idempotency_key: Annotated[str | None, Header(
        alias="Idempotency-Key", description="makes the submit safe to retry: a retry "
        "with the same key (per API key, for DTTGF_IDEMPOTENCY_TTL_S) and the same request "
        "answers with the first job (header Idempotent-Replayed: true) instead of a new "
        "one; the same key with another request is a 422, a retry while the first is "
        "still being submitted a 409 (IETF draft-ietf-httpapi-idempotency-key-header)")
    ] = None,
) -> Response:
    """Validate a site set (and its fleet) and queue a planning job; 202 with the job id
    and its URL in `Location`. Everything that can be checked without planning is checked
    here (sites, home, vehicles, a site out of every start's range, too little capacity):
    an accepted job fails only if planning itself does. 503 with Retry-After when the
    queue holds DTTGF_MAX_QUEUED_JOBS jobs or DTTGF_MAX_QUEUED_WORK site-seconds of work
    (sites × time_limit_s) already; 429 with Retry-After when the API key holds its
    max_jobs queued or running jobs or its max_work of queued work."""
    if len(body) <= INLINE_BODY_BYTES:
        # On the event loop, with its asyncio Redis client: no thread is woken for a small
        # job (docs/decisions.md §26); larger bodies are parsed in the body readers' threads.
        done = await svc.submit_job_async(read_plan_inline(request, body), caller=caller,
                                          idempotency_key=idempotency_key)
    else:
        done = await run_plan(request, body, lambda req: svc.submit_job(
            req, caller=caller, idempotency_key=idempotency_key))
    view = done.view
    headers = {"Location": f"/v1/jobs/{view.job_id}"}
    if done.replayed:
        headers["Idempotent-Replayed"] = "true"
    # The response itself, not a model for FastAPI to validate and serialise again.
    return Response(SubmitResponse(job_id=view.job_id, status=view.status).model_dump_json(),
                    status_code=status.HTTP_202_ACCEPTED, headers=headers,
                    media_type="application/json")


@router.get("/jobs", response_model=JobList, tags=["jobs"],
            responses=problems(401, 422, 429, 503))
def list_jobs(
    svc: Service, caller: Who,
    limit: Annotated[int, Query(ge=1, le=100, description="jobs per page")] = 20,
    cursor: Annotated[str | None, Query(
        description="the next_cursor of the previous page (opaque); left out: the "
        "newest jobs")] = None,
) -> JobList:
    """Recent jobs, newest first by created_at, a page at a time. Pages follow each
    other through next_cursor (null on the last page) and stay stable while new jobs
    arrive: those come before the first page, never inside the pages already walked.
    Jobs whose state has expired (result_ttl) are not listed. A malformed cursor is a 422
    naming cursor. With API keys, a key lists its own jobs only."""
    return svc.list_jobs(limit, cursor, owner=owner(caller))


@router.get("/jobs/{job_id}", response_model=JobView, tags=["jobs"],
            responses=problems(401, 404, 429, 503))
def get_job(job_id: str, svc: Service, caller: Who) -> JobView:
    """A job's status and progress: stage, fraction, best length so far, elapsed seconds
    (updated a few times a second while it runs), and its error once it failed;
    progress.tour_version says when GET /v1/jobs/{job_id}/best has a new tour."""
    return svc.view(job_id, owner=owner(caller))


@router.get("/jobs/{job_id}/best", response_model=BestTour,
            tags=["jobs"], responses=problems(401, 404, 409, 429, 503))
def get_best_tour(job_id: str, svc: Service, caller: Who) -> BestTour:
    """The best tour so far, as rows of the request's sites from home: while the job
    runs, the one its worker published last (at most one a second; its version is
    progress.tour_version, and length_m is in the planner's metres, projected for lat/lon
    sites); once it has finished with a result, the result's tour and length_m. 409 while
    no tour has been published yet, 404 for an unknown job."""
    return svc.best(job_id, owner=owner(caller))


@router.get("/jobs/{job_id}/sites", response_model=JobSites, tags=["jobs"],
            responses=problems(401, 404, 429, 503))
def get_job_sites(job_id: str, svc: Service, caller: Who) -> JobSites:
    """The job's sites as it stores them (ids and [lat, lon] or [x, y] in request order),
    so a client that did not submit the job (the console opening a job from the list) can
    draw its best tour while it runs. 404 for an unknown job, or one whose sites are gone."""
    return svc.job_sites(job_id, owner=owner(caller))


# The files of ?format= (beside the JSON result), for the OpenAPI document.
_FILES: dict[str, Any] = {
    "application/json": {"schema": {"$ref": "#/components/schemas/PlanResult"}},
    **{mt: {"schema": {"type": "string", "format": "binary" if mt == "application/zip"
                       else "text"}}
       for mt in sorted({*MEDIA_TYPES.values(), "application/zip"} - {"application/json"})},
}


@router.get("/jobs/{job_id}/result", response_model=PlanResult,
            responses={200: {"description": "the result (JSON), or with format= the file "
                             "(Content-Disposition names it)", "content": _FILES},
                       **problems(401, 404, 409, 422, 429, 503)}, tags=["jobs"])
def get_result(
    job_id: str, svc: Service, caller: Who,
    format: Annotated[ExportFormat | None, Query(
        description="a file instead of the JSON result: geojson (application/geo+json; "
        "routes as LineStrings, sites as Points), qgc-plan (QGroundControl .plan, "
        "application/json), wpl (MAVLink waypoint list QGC WPL 110, text/plain) or csv "
        "(text/csv, one row per site in flying order). A mission format (qgc-plan, wpl) "
        "with several routes and no route= is a zip (application/zip) with one mission "
        "file per route. geojson, qgc-plan and wpl need lat/lon sites")] = None,
    route: Annotated[int | None, Query(
        ge=0, description="only this route: its 0-based index in the result's routes "
        "(needs format)")] = None,
) -> Any:
    """The routes (and the tour, starting at home); 409 until the job has finished with
    a plan. A cancelled job's result is its best plan so far."""
    if format is None:
        return svc.result(job_id, route=route, owner=owner(caller))
    f = svc.result_file(job_id, format, route, owner=owner(caller))
    return Response(content=f.data, media_type=f.media_type,
                    headers={"Content-Disposition": f'attachment; filename="{f.filename}"'})


@router.delete("/jobs/{job_id}", response_model=JobView, tags=["jobs"],
               responses=problems(401, 404, 429, 503))
def cancel_job(job_id: str, svc: Service, caller: Who) -> JobView:
    """Cancel a job (it is not deleted: it stays readable until its TTL). A queued job
    never runs; a running one stops within about a second and keeps its best plan so far
    as its result (status cancelled). Cancelling a finished job changes nothing."""
    return svc.cancel(job_id, owner=owner(caller))


@router.post("/solve", response_model=PlanResult, tags=["plans"],
             responses=problems(400, 401, 413, 422, 429, 503), openapi_extra=_PLAN_BODY)
def solve_now(caller: Who, req: SyncPlanBody, svc: Service) -> PlanResult:
    """Plan a small site set synchronously (at most DTTGF_SYNC_MAX_SITES sites) and answer
    with the result: the same request and result as a job, without polling. 503 when no
    worker finishes it in its time limit plus a margin (it is then cancelled), and at
    once, with Retry-After, while DTTGF_SYNC_MAX_CONCURRENT solves wait already."""
    return svc.solve_now(req, caller=caller)


_SITE_BODY: dict[str, Any] = {"requestBody": {
    "required": True, "description": "the site file itself (CSV or GeoJSON text, UTF-8)",
    "content": {mt: {"schema": {"type": "string"}} for mt in SITE_MEDIA_TYPES}}}


@router.post("/sites/parse", response_model=ParsedSites, openapi_extra=_SITE_BODY,
             tags=["sites"], responses=problems(400, 401, 413, 415, 422, 429))
async def parse_sites(
    request: Request, svc: Service,
    format: Annotated[SiteFormat, Query(
        description="csv, geojson, or auto: GeoJSON when the first non-space character "
        "is {, else CSV")] = "auto",
) -> ParsedSites:
    """Read a site file with the planner's own readers: a CSV (lat,lon or x,y columns;
    optional id, alt_m, hold_s) or a GeoJSON FeatureCollection of Points, sent as the body
    (text/csv, text/plain, application/json or application/geo+json; not a form upload).
    Bad rows are skipped and listed in rejected (the first 100; n_rejected counts all) with
    the reason a job would give, including the checks of a PlanRequest's sites; the valid
    sites come back ready to send as a PlanRequest's sites. A file that cannot be read, or
    holds no valid site, is a 422 naming the place; more sites than a job may have is a
    413."""
    body = await request.body()
    return await run_in_threadpool(svc.parse_sites, body, format,
                                   request.headers.get("content-type"))


@router.get("/solvers", response_model=Catalog, tags=["catalog"],
            responses=problems(401, 429))
def list_solvers() -> Catalog:
    """Every sub-solver and decoder with its kind, parameters (name, type, default) and,
    for decoders, what ends its search."""
    return catalog()
