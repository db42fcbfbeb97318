"""The FastAPI application."""

from __future__ import annotations

from pathlib import Path

from fastapi import Depends, FastAPI, Request
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from . import problems
from .cache import LRU, Expiring
from .deps import require_api_key
from .jobs import job_store
from .quota import UploadQuota
from .routes import animation, frames, health, sequences
from .settings import Settings, get_settings

STATIC = Path(__file__).resolve().parent / "static"
DESCRIPTION = """Keyframe point clouds or meshes in, a continuous 4D shape out (4Deform).

POST a sequence of keyframes; a worker trains one model for it; then ask for the mesh or the
point positions at any time t, extrapolated t included. Errors are RFC 9457 problem+json."""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(title="fourdeform", version="0.1.0", description=DESCRIPTION)
    app.state.settings = settings
    app.state.store = job_store(settings.resolved_database_url())
    app.state.models = LRU(settings.model_cache_entries)
    app.state.frames = LRU(settings.frame_cache_bytes, weigh=len)
    app.state.ready_rows = Expiring(settings.ready_row_ttl_s)
    problems.install(app)

    quota = UploadQuota(settings.client_upload_bytes_per_hour)

    @app.middleware("http")
    async def limit_body(request: Request, call_next):
        # Refuse oversized bodies before reading them, as problem+json (not plain text).
        length = request.headers.get("content-length")
        if length is None and "transfer-encoding" in request.headers and \
                request.method in ("POST", "PUT", "PATCH"):
            # A chunked body has no size to check up front: the limit and the quota would not
            # see it, so ask for the length (clients send it for any file upload).
            return problems.problem_response(
                request, 411, "send the request with a Content-Length header (chunked "
                              "bodies are not accepted)", "Length Required")
        size = int(length) if length is not None and length.isdigit() else 0
        if size > settings.max_upload_bytes:
            return problems.problem_response(
                request, 413, f"request body exceeds {settings.max_upload_bytes} bytes",
                "Content Too Large")
        if request.method in ("POST", "PUT", "PATCH") and size:
            client = request.client.host if request.client else "unknown"
            wait = quota.admit(client, size)
            if wait is not None:
                return problems.problem_response(
                    request, 429, f"upload quota of {settings.client_upload_bytes_per_hour} "
                                  f"bytes per hour used up for {client}; retry in {wait:.0f} s",
                    headers={"Retry-After": str(int(wait + 0.999))})
        return await call_next(request)

    # The dashboard's files are public; the API calls it makes carry the key when one is set.
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/", include_in_schema=False)
    def dashboard() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    secured = [Depends(require_api_key)]
    app.include_router(health.router)
    app.include_router(sequences.router, dependencies=secured)
    app.include_router(frames.router, dependencies=secured)
    app.include_router(animation.router, dependencies=secured)
    return app
