"""Liveness and readiness."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text

from ..deps import SettingsDep, StoreDep
from ..schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Health, responses={503: {"model": Health}})
def readyz(request: Request, store: StoreDep, settings: SettingsDep):
    checks: dict[str, str] = {}
    try:
        with store.sessions() as s:
            s.execute(text("SELECT 1"))
        checks["database"] = "ok"
        health = store.worker_health(within_s=max(30.0, 3 * settings.reaper_interval_s))
        if health.live > health.stalled:
            checks["worker"] = "ok"
        elif health.live:
            checks["worker"] = (f"stalled: a job handed to the worker was not started within "
                                f"{settings.job_start_timeout_s:g} s; the worker is stopped for its "
                                f"supervisor to restart")
        else:
            checks["worker"] = "no live worker"
        # Informative, not a failure: a reaper that met a database outage counts it here.
        checks["reaper_errors"] = str(health.reaper_errors)
        if health.last_error:
            checks["reaper_last_error"] = health.last_error
    except Exception as exc:
        checks["database"] = f"unreachable: {type(exc).__name__}"
        checks["worker"] = "unknown"
    supervisor = getattr(request.app.state, "worker_supervisor", None)
    if supervisor is not None:  # embedded mode: the serve process restarts its worker
        checks["worker_process"] = supervisor.describe()
    try:
        from worker.celery_app import celery
        with celery.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=2)
        checks["broker"] = "ok"
    except Exception as exc:
        checks["broker"] = f"unreachable: {type(exc).__name__}"
    ok = all(v == "ok" for k, v in checks.items() if not k.startswith("reaper_"))
    body = Health(status="ok" if ok else "degraded", checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if ok else 503)
