"""Response bodies of the API."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from core.frames import kind_for

from .db import SequenceRow, WebhookDeliveryRow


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
    method: Literal["spectral map", "partial anchors", "rigid"] | None = Field(
        None, description="how estimated matches were found: the spectral map, geodesically "
                          "consistent anchors (a whole against a part of it, its spectral map "
                          "refused), or rigid alignment (too few points for a basis); none "
                          "for given matches")
    note: str | None = Field(None, description="advice for the next upload: two meshes left to "
                                               "estimation that have the same triangles may be "
                                               "registrations, for which \"same_order\" is "
                                               "exact")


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
    default_kind: Literal["mesh", "advected"] = Field(
        description="the kind a frame request without `kind` gets: advected where the "
                    "keyframes are meshes and every pair has matches (known once ready), "
                    "else the implicit mesh")
    up_axis: Literal["x", "y", "z"] = Field(
        description="the keyframes' up axis for viewers: options.up_axis, else the axis "
                    "along which the first keyframe is clearly longest (1.2× the others), "
                    "else y")
    webhook: dict | None = Field(None, description="url, events and progress_every, as given")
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
            default_kind=row_default_kind(row),
            up_axis=(row.options or {}).get("up_axis") or up_axis_of(row.keyframes[0]),
            webhook=None if row.webhook is None else
            {k: v for k, v in row.webhook.items() if k != "progress_sent"},
            links={"self": base, "frame": f"{base}/frame", "model": f"{base}/model",
                   "cancel": f"{base}/cancel", "deform": f"{base}/deform",
                   "webhooks": f"{base}/webhooks"})


def row_default_kind(row: SequenceRow) -> str:
    """``core.frames.default_kind`` from the stored row, without loading the model."""
    return kind_for(any(m["origin"] == "none" for m in row.matches or []))


def up_axis_of(summary: dict, clearly: float = 1.2) -> str:
    """The axis along which a keyframe (its stored summary) is clearly longest, else y.

    A standing body is longest along its height; a shape about as wide as it is tall says
    nothing, and then glTF's convention (Y up) is kept.
    """
    lo, hi = np.asarray(summary["bounds"], dtype=float)
    extent = hi - lo
    axis = int(np.argmax(extent))
    others = np.delete(extent, axis)
    return "xyz"[axis] if extent[axis] >= clearly * others.max() else "y"


class WebhookDeliveryOut(BaseModel):
    id: str = Field(description="the event's id: the webhook-id header, the same on retries")
    event: str
    status: Literal["pending", "delivered", "failed"]
    attempts: int
    last_status: int | None = Field(description="the receiver's last HTTP status")
    last_error: str | None
    created_at: datetime
    next_attempt_at: datetime | None = Field(description="while pending")
    delivered_at: datetime | None

    @staticmethod
    def of(d: WebhookDeliveryRow) -> "WebhookDeliveryOut":
        return WebhookDeliveryOut(
            id=d.id, event=d.event, status=d.status, attempts=d.attempts,
            last_status=d.last_status, last_error=d.last_error, created_at=_utc(d.created_at),
            next_attempt_at=_utc(d.next_attempt_at) if d.status == "pending" else None,
            delivered_at=_utc(d.delivered_at))


class SequenceList(BaseModel):
    items: list[SequenceOut]
    total: int
    limit: int
    offset: int


class Health(BaseModel):
    status: str
    checks: dict[str, str] = Field(default_factory=dict)
