"""REST routes under /v1: they only map HTTP to the service layer."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Response, status

from app.api.deps import get_service
from app.service.jobs import PlannerService, catalog
from app.service.schemas import Catalog, JobView, PlanRequest, PlanResult, SubmitResponse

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


@router.get("/jobs/{job_id}/result", response_model=PlanResult,
            responses={404: PROBLEM, 409: PROBLEM, 503: PROBLEM})
def get_result(job_id: str, svc: Service) -> PlanResult:
    """The tour, starting at home; 409 until the job has finished with a tour."""
    return svc.result(job_id)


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
