"""Typed dependencies so that routes stay a few lines each."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Header, Request

from .db import SequenceRow
from .jobs import JobStore
from .problems import ProblemError
from .settings import Settings


# The dependencies every request runs are async although they never await: FastAPI runs a
# plain ``def`` dependency in its thread pool, and three thread hops were most of the cost of
# a cached frame (bench.load).
async def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


async def get_store(request: Request) -> JobStore:
    return request.app.state.store


async def require_api_key(request: Request,
                    x_api_key: Annotated[str | None, Header()] = None) -> None:
    expected = request.app.state.settings.api_key
    if expected and not (x_api_key and hmac.compare_digest(x_api_key, expected)):
        raise ProblemError(401, "missing or wrong X-API-Key header",
                           headers={"WWW-Authenticate": "ApiKey"})


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
StoreDep = Annotated[JobStore, Depends(get_store)]


def row_or_404(store: JobStore, sequence_id: str) -> SequenceRow:
    with store.sessions() as s:
        row = s.get(SequenceRow, sequence_id)
    if row is None:
        raise ProblemError(404, f"no sequence {sequence_id}")
    return row


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """Whether an If-None-Match header names ``etag`` (a comma-separated list)."""
    return bool(if_none_match) and etag in [t.strip() for t in if_none_match.split(",")]
