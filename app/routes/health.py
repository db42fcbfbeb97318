"""Liveness and readiness."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from sqlalchemy import text

from ..deps import SettingsDep, StoreDep
from ..schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Health, responses={503: {"model": Health}})
def readyz(store: StoreDep, settings: SettingsDep):
    checks: dict[str, str] = {}
    try:
        with store.sessions() as s:
            s.execute(text("SELECT 1"))
        checks["database"] = "ok"
        live = store.live_workers(within_s=max(30.0, 3 * settings.reaper_interval_s))
        checks["worker"] = "ok" if live else "no live worker"
    except Exception as exc:
        checks["database"] = f"unreachable: {type(exc).__name__}"
        checks["worker"] = "unknown"
    try:
        from worker.celery_app import celery
        with celery.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=2)
        checks["broker"] = "ok"
    except Exception as exc:
        checks["broker"] = f"unreachable: {type(exc).__name__}"
    ok = all(v == "ok" for v in checks.values())
    body = Health(status="ok" if ok else "degraded", checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if ok else 503)
