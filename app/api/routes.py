"""REST routes under /v1: they only map HTTP to the service layer."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Query, Response, status

from app.api.deps import get_service
from app.api.problems import problems
from app.service.jobs import PlannerService, catalog
from app.service.schemas import (
    Catalog,
    ExportFormat,
    JobView,
    PlanRequest,
    PlanResult,
    SubmitResponse,
    plan_examples,
)
from dttgf_core.export import MEDIA_TYPES

router = APIRouter(prefix="/v1")
Service = Annotated[PlannerService, Depends(get_service)]

# Swagger UI's "Try it out" offers these, one per site kind and use (each a valid request).
PlanBody = Annotated[PlanRequest, Body(openapi_examples=plan_examples())]


@router.post("/jobs", status_code=status.HTTP_202_ACCEPTED, response_model=SubmitResponse,
             tags=["jobs"], responses=problems(400, 413, 422, 503))
def submit_job(req: PlanBody, response: Response, svc: Service) -> SubmitResponse:
    """Validate a site set (and its fleet) and queue a planning job; 202 with the job id
    and its URL in `Location`. Everything that can be checked without planning is checked
    here (sites, home, vehicles, a site out of every start's range, too little capacity):
    an accepted job fails only if planning itself does."""
    view = svc.submit(req)
    response.headers["Location"] = f"/v1/jobs/{view.job_id}"
    return SubmitResponse(job_id=view.job_id, status=view.status)


@router.get("/jobs/{job_id}", response_model=JobView, tags=["jobs"],
            responses=problems(404, 503))
def get_job(job_id: str, svc: Service) -> JobView:
    """A job's status and progress: stage, fraction, best length so far, elapsed seconds
    (updated a few times a second while it runs), and its error once it failed."""
    return svc.view(job_id)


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
                       **problems(404, 409, 422, 503)}, tags=["jobs"])
def get_result(
    job_id: str, svc: Service,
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
        return svc.result(job_id, route=route)
    f = svc.result_file(job_id, format, route)
    return Response(content=f.data, media_type=f.media_type,
                    headers={"Content-Disposition": f'attachment; filename="{f.filename}"'})


@router.delete("/jobs/{job_id}", response_model=JobView, tags=["jobs"],
               responses=problems(404, 503))
def cancel_job(job_id: str, svc: Service) -> JobView:
    """Cancel a job (it is not deleted: it stays readable until its TTL). A queued job
    never runs; a running one stops within about a second and keeps its best plan so far
    as its result (status cancelled). Cancelling a finished job changes nothing."""
    return svc.cancel(job_id)


@router.post("/solve", response_model=PlanResult, tags=["plans"],
             responses=problems(400, 413, 422, 503))
def solve_now(req: PlanBody, svc: Service) -> PlanResult:
    """Plan a small site set synchronously (at most DTTGF_SYNC_MAX_SITES sites) and answer
    with the result: the same request and result as a job, without polling. 503 when no
    worker finishes it in its time limit plus a margin (it is then cancelled)."""
    return svc.solve_now(req)


@router.get("/solvers", response_model=Catalog, tags=["catalog"])
def list_solvers() -> Catalog:
    """Every sub-solver and decoder with its kind, parameters (name, type, default) and,
    for decoders, what ends its search."""
    return catalog()
