"""RFC 9457 problem details for every error the API returns."""

from __future__ import annotations

from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from core.advect import TooMuchWork, UnmatchedPairs
from core.keyframes import InvalidInput

MEDIA_TYPE = "application/problem+json"


class Problem(BaseModel):
    type: str = "about:blank"
    title: str
    status: int
    detail: str | None = None
    instance: str | None = None


class ProblemError(Exception):
    def __init__(self, status: int, detail: str, title: str | None = None,
                 headers: dict | None = None) -> None:
        super().__init__(detail)
        self.status, self.detail, self.headers = status, detail, headers
        self.title = title or HTTPStatus(status).phrase


def problem_response(request: Request, status: int, detail: str | None,
                     title: str | None = None, headers: dict | None = None) -> JSONResponse:
    body = Problem(title=title or HTTPStatus(status).phrase, status=status, detail=detail,
                   instance=request.url.path)
    return JSONResponse(body.model_dump(exclude_none=True), status_code=status,
                        media_type=MEDIA_TYPE, headers=headers)


def problem_responses(*codes: int) -> dict:
    """OpenAPI ``responses`` entries declaring problem+json bodies."""
    return {c: {"model": Problem, "description": HTTPStatus(c).phrase,
                "content": {MEDIA_TYPE: {}}} for c in codes}


def document(app: FastAPI) -> None:
    """Make the OpenAPI document say what the handlers below really send.

    FastAPI documents its validation errors as application/json ``HTTPValidationError``,
    and a response ``model`` under application/json; ours are all problem+json. Multipart
    routes can also answer 400 (a body that is not valid multipart at all, refused by the
    parser before validation).
    """
    def openapi() -> dict:
        if app.openapi_schema:
            return app.openapi_schema
        from fastapi.openapi.utils import get_openapi
        schema = get_openapi(title=app.title, version=app.version, description=app.description,
                             routes=app.routes)
        problem = {"$ref": "#/components/schemas/Problem"}
        schema.setdefault("components", {}).setdefault("schemas", {})["Problem"] = \
            Problem.model_json_schema()
        for path in schema.get("paths", {}).values():
            for op in path.values():
                responses = op.get("responses", {})
                if "422" in responses:
                    responses["422"] = {"description": "Invalid request",
                                        "content": {MEDIA_TYPE: {"schema": problem}}}
                for code, resp in responses.items():
                    if code >= "400" and MEDIA_TYPE in resp.get("content", {}):
                        resp["content"] = {MEDIA_TYPE: {"schema": problem}}
                body = op.get("requestBody", {}).get("content", {})
                if "multipart/form-data" in body and "400" not in responses:
                    responses["400"] = {"description": "Malformed multipart body",
                                        "content": {MEDIA_TYPE: {"schema": problem}}}
        for name in ("HTTPValidationError", "ValidationError"):
            schema["components"]["schemas"].pop(name, None)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi


def install(app: FastAPI) -> None:
    document(app)

    @app.exception_handler(ProblemError)
    async def _problem(request: Request, exc: ProblemError):
        return problem_response(request, exc.status, exc.detail, exc.title, exc.headers)

    @app.exception_handler(InvalidInput)
    async def _invalid(request: Request, exc: InvalidInput):
        return problem_response(request, 422, str(exc), "Invalid input")

    @app.exception_handler(TooMuchWork)
    async def _too_much(request: Request, exc: TooMuchWork):
        return problem_response(request, 422, str(exc), "Too much work for one request")

    @app.exception_handler(UnmatchedPairs)
    async def _unmatched(request: Request, exc: UnmatchedPairs):
        # The model exists but its state cannot answer this kind of request.
        return problem_response(request, 409, str(exc), "Trained without correspondences")

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        parts = []
        for err in exc.errors():
            loc = ".".join(str(x) for x in err.get("loc", ()) if x not in ("body", "query"))
            parts.append(f"{loc}: {err.get('msg')}" if loc else str(err.get("msg")))
        return problem_response(request, 422, "; ".join(parts), "Invalid request")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        return problem_response(request, exc.status_code, str(exc.detail),
                                headers=getattr(exc, "headers", None))

    @app.exception_handler(OperationalError)
    async def _db_down(request: Request, exc: OperationalError):
        return problem_response(request, 503, "the database is unreachable; try again shortly",
                                headers={"Retry-After": "5"})

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        return problem_response(request, 500, "unexpected server error")
