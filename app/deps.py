"""Typed dependencies so that routes stay a few lines each."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Header, Request

from .jobs import JobStore
from .problems import ProblemError
from .settings import Settings


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def get_store(request: Request) -> JobStore:
    return request.app.state.store


def require_api_key(request: Request,
                    x_api_key: Annotated[str | None, Header()] = None) -> None:
    expected = request.app.state.settings.api_key
    if expected and not (x_api_key and hmac.compare_digest(x_api_key, expected)):
        raise ProblemError(401, "missing or wrong X-API-Key header",
                           headers={"WWW-Authenticate": "ApiKey"})


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
StoreDep = Annotated[JobStore, Depends(get_store)]
