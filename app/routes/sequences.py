"""Sequences: upload keyframes, watch training, cancel, delete, export the model."""

from __future__ import annotations

import hashlib
import json
from typing import Annotated, Literal

from fastapi import APIRouter, File, Form, Header, Query, Request, Response, UploadFile
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from core.io import MEDIA_TYPES, read_keyframe, write_frame
from core.keyframes import InvalidInput, MAX_KEYFRAMES

from ..db import STATUSES, BlobRow, SequenceRow
from ..deps import SettingsDep, StoreDep, etag_matches, row_or_404
from ..problems import ProblemError, problem_responses
from ..schemas import SequenceList, SequenceOut, WebhookDeliveryOut
from ..settings import Settings
from ..sequences import (Manifest, blobs_for, build_sequence, keyframe_summary, request_hash,
                         unpack_keyframe, upload_name)
from ..queue import enqueue_training
from ..webhooks import UnsafeDestination, WebhookSpec, check_destination

router = APIRouter(prefix="/sequences", tags=["sequences"])


def _etag(row: SequenceRow) -> str:
    return f'W/"{row.id}-{row.version}"'


def _parse_manifest(text: str | None) -> Manifest:
    if not text:
        return Manifest()
    try:
        return Manifest.model_validate(json.loads(text))
    except json.JSONDecodeError as exc:
        raise InvalidInput(f"manifest is not valid JSON: {exc.msg} at position {exc.pos}") from None
    except ValidationError as exc:
        parts = [f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors()]
        raise InvalidInput("manifest: " + "; ".join(parts)) from None


def _by_idempotency_key(store, key: str) -> SequenceRow | None:
    with store.sessions() as s:
        return s.scalar(select(SequenceRow).where(SequenceRow.idempotency_key == key))


def _replay(prior: SequenceRow, digest: str, response: Response, settings) -> SequenceOut:
    """The answer to a repeated request: the first one's sequence, if it was the same body."""
    if prior.request_hash != digest:
        raise ProblemError(409, "this Idempotency-Key was used for a different request")
    response.headers["Location"] = f"/sequences/{prior.id}"
    return SequenceOut.of(prior, settings.extrapolation_window)


@router.post("", status_code=202, response_model=SequenceOut,
             responses=problem_responses(401, 409, 413, 422, 429, 503))
async def create_sequence(
    request: Request, response: Response, store: StoreDep, settings: SettingsDep,
    keyframes: Annotated[list[UploadFile], File(description="keyframe files, in time order")],
    manifest: Annotated[str | None, Form(description="JSON: times, correspondences, "
                                                      "correspondence_fraction, options")] = None,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
) -> SequenceOut:
    """Accept a sequence for training: 202 with ``Location``; training runs in a worker."""
    if len(keyframes) < 2:
        raise InvalidInput(f"a sequence needs at least 2 keyframes, got {len(keyframes)}")
    if len(keyframes) > MAX_KEYFRAMES:
        raise InvalidInput(f"{len(keyframes)} keyframes exceed the limit of {MAX_KEYFRAMES}")
    raw: list[bytes] = []
    names: list[str] = []
    for i, f in enumerate(keyframes):
        data = await f.read(settings.max_keyframe_bytes + 1)
        if len(data) > settings.max_keyframe_bytes:
            raise ProblemError(413, f"keyframe {i} is larger than {settings.max_keyframe_bytes} "
                                    "bytes")
        raw.append(data)
        names.append(upload_name(f.filename, f"keyframe {i}"))
    # Hashing up to max_upload_bytes and validating the manifest are CPU work: off the loop.
    man, digest = await run_in_threadpool(lambda: (
        _parse_manifest(manifest),
        request_hash(raw + [(manifest or "").encode()] + [n.encode() for n in names])))

    if idempotency_key:
        prior = await run_in_threadpool(_by_idempotency_key, store, idempotency_key)
        if prior is not None:
            return _replay(prior, digest, response, settings)

    if man.webhook is not None:
        await run_in_threadpool(check_webhook, man.webhook, settings)

    def parse():
        kfs = [read_keyframe(data, name) for data, name in zip(raw, names)]
        return kfs, build_sequence(kfs, man)
    kfs, seq = await run_in_threadpool(parse)

    def store_and_enqueue() -> SequenceRow | None:
        """The new row, or None when a concurrent request with this key stored first."""
        blobs = blobs_for(seq)
        row = SequenceRow(times=[float(t) for t in seq.times], options=man.options.model_dump(),
                          keyframes=[keyframe_summary(k, n) for k, n in zip(kfs, names)],
                          progress={"phase": "queued", "percent": 0.0},
                          webhook=None if man.webhook is None else man.webhook.model_dump(),
                          idempotency_key=idempotency_key, request_hash=digest)
        try:
            with store.sessions.begin() as s:  # rows and blobs at once: all or nothing
                s.add(row)
                s.flush()
                for name, data in blobs.items():
                    s.add(BlobRow(sequence_id=row.id, name=name, data=data, size=len(data)))
        except IntegrityError:
            if idempotency_key is None:
                raise
            return None  # the key's unique constraint: the other request won the race
        enqueue_training(row.id)  # if the broker is away, the reaper sends it later
        return row
    # Database and broker calls block: off the event loop, so other clients are not stalled.
    row = await run_in_threadpool(store_and_enqueue)
    if row is None:
        prior = await run_in_threadpool(_by_idempotency_key, store, idempotency_key)
        if prior is None:  # stored and deleted again in between
            raise ProblemError(409, "a concurrent request with this Idempotency-Key changed "
                                    "it meanwhile; send the request again")
        return _replay(prior, digest, response, settings)
    response.headers["Location"] = f"/sequences/{row.id}"
    return SequenceOut.of(row, settings.extrapolation_window)


@router.get("", response_model=SequenceList,
            responses={304: {"description": "Not modified"}, **problem_responses(401, 422)})
def list_sequences(
    store: StoreDep, settings: SettingsDep,
    status: Annotated[str | None, Query(pattern="^(" + "|".join(STATUSES) + ")$")] = None,
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
    if_none_match: Annotated[str | None, Header()] = None,
):
    with store.sessions() as s:
        q = select(SequenceRow)
        count = select(func.count()).select_from(SequenceRow)
        if status:
            q = q.where(SequenceRow.status == status)
            count = count.where(SequenceRow.status == status)
        rows = s.scalars(q.order_by(SequenceRow.created_at.desc()).limit(limit)
                         .offset(offset)).all()
        total = s.scalar(count)
    body = SequenceList(items=[SequenceOut.of(r, settings.extrapolation_window) for r in rows],
                        total=total, limit=limit, offset=offset).model_dump_json()
    etag = 'W/"' + hashlib.sha256(body.encode()).hexdigest()[:32] + '"'
    if etag_matches(if_none_match, etag):  # an idle list costs a 304 per poll
        return Response(status_code=304, headers={"ETag": etag})
    return Response(body, media_type="application/json",
                    headers={"ETag": etag, "Cache-Control": "no-cache"})


@router.get("/{sequence_id}/keyframes/{index}", responses={
    200: {"description": "the stored keyframe", "content": {"model/gltf-binary": {},
                                                            "application/x-ply": {}}},
    **problem_responses(401, 404)}, response_class=Response)
def get_keyframe(sequence_id: str, index: int, store: StoreDep,
                 format: Literal["glb", "ply"] = "glb") -> Response:
    """A keyframe as uploaded (after validation), for previews before training is done."""
    row_or_404(store, sequence_id)
    blob = store.get_blob(sequence_id, f"keyframe_{index}")
    if blob is None:
        raise ProblemError(404, f"sequence {sequence_id} has no keyframe {index}")
    kf = unpack_keyframe(blob)
    return Response(write_frame(kf.vertices, kf.faces, format), media_type=MEDIA_TYPES[format],
                    headers={"Cache-Control": "private, max-age=86400"})


@router.get("/{sequence_id}", response_model=SequenceOut,
            responses={304: {"description": "Not modified"}, **problem_responses(401, 404)})
def get_sequence(sequence_id: str, store: StoreDep, settings: SettingsDep,
                 if_none_match: Annotated[str | None, Header()] = None):
    row = row_or_404(store, sequence_id)
    etag = _etag(row)
    if etag_matches(if_none_match, etag):
        return Response(status_code=304, headers={"ETag": etag})
    body = SequenceOut.of(row, settings.extrapolation_window)
    return Response(body.model_dump_json(), media_type="application/json",
                    headers={"ETag": etag, "Cache-Control": "no-cache"})


@router.post("/{sequence_id}/cancel", response_model=SequenceOut,
             responses=problem_responses(401, 404))
def cancel_sequence(sequence_id: str, store: StoreDep, settings: SettingsDep) -> SequenceOut:
    if store.request_cancel(sequence_id) is None:
        raise ProblemError(404, f"no sequence {sequence_id}")
    return SequenceOut.of(row_or_404(store, sequence_id), settings.extrapolation_window)


@router.delete("/{sequence_id}", status_code=204, responses=problem_responses(401, 404))
def delete_sequence(sequence_id: str, request: Request, store: StoreDep) -> Response:
    store.request_cancel(sequence_id)  # a worker still training it stops at its heartbeat
    if not store.delete(sequence_id):
        raise ProblemError(404, f"no sequence {sequence_id}")
    request.app.state.ready_rows.drop(sequence_id)
    request.app.state.models.drop(lambda k: k[0] == sequence_id)
    request.app.state.frames.drop(lambda k: k[0] == sequence_id)
    return Response(status_code=204)


def check_webhook(spec: WebhookSpec, settings: Settings) -> None:
    """422 unless this server can sign webhooks and may call the URL's host."""
    if not settings.webhook_secret:
        raise ProblemError(422, "this server sends no webhooks: it has no secret to sign them "
                                "with (FOURDEFORM_WEBHOOK_SECRET)")
    try:
        check_destination(spec.url, settings.allowed_webhook_hosts)
    except UnsafeDestination as exc:
        raise ProblemError(422, f"webhook.url: {exc}") from None


@router.get("/{sequence_id}/webhooks", response_model=list[WebhookDeliveryOut],
            responses=problem_responses(401, 404))
def list_webhook_deliveries(sequence_id: str, store: StoreDep) -> list[WebhookDeliveryOut]:
    """Every event for this sequence's webhook, oldest first: delivered, pending or failed."""
    row_or_404(store, sequence_id)
    return [WebhookDeliveryOut.of(d) for d in store.deliveries(sequence_id)]


@router.get("/{sequence_id}/model", responses={
    200: {"content": {"application/octet-stream": {}}, "description": "the model artifact"},
    **problem_responses(401, 404, 409)})
def export_model(sequence_id: str, store: StoreDep) -> Response:
    row = row_or_404(store, sequence_id)
    blob = store.get_blob(sequence_id, "model") if row.status == "ready" else None
    if blob is None:
        raise ProblemError(409, f"sequence {sequence_id} is {row.status}, not ready")
    return Response(blob, media_type="application/octet-stream", headers={
        "Content-Disposition": f'attachment; filename="{sequence_id}.fdm"'})
