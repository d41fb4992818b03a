"""FastAPI dependencies: the app's settings and its shared service object."""

from __future__ import annotations

from fastapi import Request

from app.core.config import Settings
from app.service.jobs import PlannerService
from app.service.store import connect


def get_service(request: Request) -> PlannerService:
    """One PlannerService (one Redis connection pool) per app, created on first use."""
    state = request.app.state
    svc = getattr(state, "service", None)
    if svc is None:
        settings: Settings = state.settings
        svc = state.service = PlannerService(connect(settings), settings)
    return svc
