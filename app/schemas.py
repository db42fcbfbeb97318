"""Response bodies of the API."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Literal

from pydantic import BaseModel, Field

from .db import SequenceRow


class KeyframeSummary(BaseModel):
    name: str
    kind: str
    vertices: int
    faces: int
    bounds: list[list[float]]


class PairMatchesOut(BaseModel):
    pair: int = Field(description="the pair k → k+1, by k")
    origin: Literal["given", "estimated", "none"] = Field(
        description="given (including same_order), estimated, or none")
    count: int = Field(description="matches the pair was trained with")
    mean_confidence: float | None = Field(description="mean confidence of those matches")
    reason: str | None = Field(None, description="why a pair left to estimation was trained "
                                                 "without matches")


def _utc(moment: datetime | None) -> datetime | None:
    """The database keeps naive UTC; the API says so (RFC 3339 wants the offset)."""
    return None if moment is None else moment.replace(tzinfo=timezone.utc)


class SequenceOut(BaseModel):
    id: str
    status: str = Field(description="queued, training, ready, failed or cancelled")
    created_at: datetime
    updated_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    times: list[float]
    extrapolation: list[float] = Field(description="[earliest, latest] t a frame may ask for")
    keyframes: list[KeyframeSummary]
    options: dict
    progress: dict = Field(description="phase, step, percent, elapsed_s, eta_s, losses, curve")
    attempts: int
    error: str | None
    cancel_requested: bool
    train_seconds: float | None = Field(
        description="wall time of the attempt that finished, matching and set-up included")
    matches: list[PairMatchesOut] | None = Field(
        description="per pair, what training used (set once ready); a pair with origin none "
                    "serves implicit meshes only")
    links: dict[str, str]

    @staticmethod
    def of(row: SequenceRow, window: float) -> "SequenceOut":
        span = row.times[-1] - row.times[0]
        base = f"/sequences/{row.id}"
        return SequenceOut(
            id=row.id, status=row.status, created_at=_utc(row.created_at),
            updated_at=_utc(row.updated_at), started_at=_utc(row.started_at),
            finished_at=_utc(row.finished_at), times=row.times,
            extrapolation=[row.times[0] - window * span, row.times[-1] + window * span],
            keyframes=[KeyframeSummary(**k) for k in row.keyframes], options=row.options or {},
            progress=row.progress or {}, attempts=row.attempts, error=row.error,
            cancel_requested=row.cancel_requested, train_seconds=row.train_seconds,
            matches=row.matches,
            links={"self": base, "frame": f"{base}/frame", "model": f"{base}/model",
                   "cancel": f"{base}/cancel", "deform": f"{base}/deform"})


class SequenceList(BaseModel):
    items: list[SequenceOut]
    total: int
    limit: int
    offset: int


class Health(BaseModel):
    status: str
    checks: dict[str, str] = Field(default_factory=dict)
