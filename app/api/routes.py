"""REST routes under /v1: they only map HTTP to the service layer."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Response, status

from app.api.deps import get_service
from app.service.jobs import PlannerService, catalog
from app.service.schemas import (
    Catalog,
    ExportFormat,
    JobView,
    PlanRequest,
    PlanResult,
    SubmitResponse,
)
from dttgf_core.export import MEDIA_TYPES

router = APIRouter(prefix="/v1")
Service = Annotated[PlannerService, Depends(get_service)]

PROBLEM: dict[str, Any] = {"content": {"application/problem+json": {}}}
ERRORS: dict[int | str, dict[str, Any]] = {400: PROBLEM, 413: PROBLEM, 422: PROBLEM,
                                           503: PROBLEM}


@router.post("/jobs", status_code=status.HTTP_202_ACCEPTED, response_model=SubmitResponse,
             responses=ERRORS)
def submit_job(req: PlanRequest, response: Response, svc: Service) -> SubmitResponse:
    """Validate a site set and queue a planning job."""
    view = svc.submit(req)
    response.headers["Location"] = f"/v1/jobs/{view.job_id}"
    return SubmitResponse(job_id=view.job_id, status=view.status)


@router.get("/jobs/{job_id}", response_model=JobView, responses={404: PROBLEM, 503: PROBLEM})
def get_job(job_id: str, svc: Service) -> JobView:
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
                       404: PROBLEM, 409: PROBLEM, 422: PROBLEM, 503: PROBLEM})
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


@router.delete("/jobs/{job_id}", response_model=JobView, responses={404: PROBLEM, 503: PROBLEM})
def cancel_job(job_id: str, svc: Service) -> JobView:
    """Cancel: a queued job never runs; a running one stops within ~1 s with its best tour."""
    return svc.cancel(job_id)


@router.post("/solve", response_model=PlanResult, responses=ERRORS)
def solve_now(req: PlanRequest, svc: Service) -> PlanResult:
    """Plan a small site set synchronously (n <= DTTGF_SYNC_MAX_SITES)."""
    return svc.solve_now(req)


@router.get("/solvers", response_model=Catalog)
def list_solvers() -> Catalog:
    return catalog()
