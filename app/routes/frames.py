"""Frames at any t, and deforming the caller's own points or mesh."""

from __future__ import annotations

import hashlib
import json
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, File, Form, Header, Query, Request, Response, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from core import artifact
from core.advect import check_carried, check_work
from core.frames import deform, frame_at
from core.io import MEDIA_TYPES, read_keyframe, stream_frames, write_frame

from ..db import SequenceRow
from ..deps import SettingsDep, StoreDep, etag_matches, row_or_404
from ..problems import ProblemError, problem_responses
from ..schemas import row_default_kind
from ..sequences import upload_name

router = APIRouter(prefix="/sequences", tags=["frames"])

FRAME_RESPONSES = {
    200: {"description": "the frame", "content": {m: {} for m in MEDIA_TYPES.values()}},
    304: {"description": "Not modified"},
    **problem_responses(401, 404, 409, 422),
}


def ready_row(request: Request, store, sequence_id: str) -> tuple[SequenceRow, tuple]:
    """The sequence, which must be ready, and its model's identity (id, attempt, finish).

    A ready row is kept for ``ready_row_ttl_s``: a ready sequence's model never changes
    (only deletion ends it, and this process forgets it then), so a cached frame is served
    without touching the database; another API process's delete is seen within the TTL.
    """
    rows = request.app.state.ready_rows
    row = rows.get(sequence_id)
    if row is None:
        row = row_or_404(store, sequence_id)
        if row.status != "ready":
            raise ProblemError(409, f"sequence {sequence_id} is {row.status}; frames are "
                                    "available once it is ready")
        rows.put(sequence_id, row)
    return row, model_key(row)


def model_key(row: SequenceRow) -> tuple:
    """The identity of a ready sequence's model: a retrained one never shares it."""
    return row.id, row.attempts, str(row.finished_at)


def check_resolution(settings, resolution: int) -> None:
    if resolution > settings.max_resolution:
        raise ProblemError(422, f"resolution {resolution} exceeds the limit of "
                                f"{settings.max_resolution}")


def check_source_keyframe(row: SequenceRow, source_keyframe: int | None) -> None:
    if source_keyframe is not None and source_keyframe >= len(row.times):
        raise ProblemError(422, f"source_keyframe must be in 0..{len(row.times) - 1}")


def load_model(request: Request, store, key: tuple):
    """The trained model (from the LRU of loaded models, or read from its stored bytes);
    ``key`` is its ``model_key``."""
    sequence_id = key[0]

    def load():
        blob = store.get_blob(sequence_id, "model")
        if blob is None:
            raise ProblemError(409, f"sequence {sequence_id} has no stored model")
        try:
            return artifact.loads(blob)
        except artifact.ArtifactError as exc:
            raise ProblemError(409, f"the stored model of sequence {sequence_id} cannot be "
                                    f"read by this version of the service ({exc}); upload the "
                                    f"keyframes again to train a new one",
                               "Model from an incompatible version") from None
    return request.app.state.models.get_or_make(key, load)[0]


def ready_model(request: Request, store, sequence_id: str):
    row, key = ready_row(request, store, sequence_id)
    return row, key, load_model(request, store, key)


def check_t(row: SequenceRow, t: float, window: float) -> bool:
    if not np.isfinite(t):
        raise ProblemError(422, "t must be a finite number")
    start, end = row.times[0], row.times[-1]
    span = end - start
    lo, hi = start - window * span, end + window * span
    if not lo <= t <= hi:
        raise ProblemError(422, f"t={t} is outside the allowed window [{lo:g}, {hi:g}] "
                                f"(keyframes span [{start:g}, {end:g}])")
    return not start <= t <= end


@router.get("/{sequence_id}/frame", responses=FRAME_RESPONSES, response_class=Response)
async def get_frame(
    sequence_id: str, request: Request, store: StoreDep, settings: SettingsDep,
    t: Annotated[float, Query(description="time, in the keyframes' units")],
    kind: Annotated[Literal["mesh", "points", "advected"] | None, Query(
        description="default: advected where every pair was trained with matches (a "
                    "point-cloud keyframe's surface is φ's zero level set at its time), else "
                    "the implicit mesh (the kind served is in X-Kind)")] = None,
    format: Literal["glb", "ply", "obj", "npy", "json"] = "glb",
    resolution: Annotated[int, Query(ge=16, le=512)] = 128,
    components: Annotated[Literal["supported", "all", "largest"], Query(
        description="implicit meshes: which pieces of φ's zero set to keep; by default those "
                    "the keyframes carried to t lie on (a piece in empty space is dropped), "
                    "`all`, or the `largest` only")] = "supported",
    largest_only: Annotated[bool, Query(deprecated=True,
                                        description="the same as components=largest")] = False,
    source_keyframe: Annotated[int | None, Query(ge=0, le=10_000)] = None,
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """The shape at time t. Extrapolated frames carry ``X-Extrapolated: true``."""
    check_resolution(settings, resolution)
    row = request.app.state.ready_rows.get(sequence_id)
    if row is not None:  # the cached path stays on the event loop: no thread, no database
        key_of_model = model_key(row)
    else:
        row, key_of_model = await run_in_threadpool(ready_row, request, store, sequence_id)
    extrapolated = check_t(row, t, settings.extrapolation_window)
    kind = row_default_kind(row) if kind is None else kind
    check_source_keyframe(row, source_keyframe)
    if largest_only:
        components = "largest"
    key = (sequence_id, key_of_model[1:], float(t), kind, format, resolution, components,
           source_keyframe)
    etag = 'W/"' + hashlib.sha256(repr(key).encode()).hexdigest()[:32] + '"'
    headers = {"ETag": etag, "X-Extrapolated": "true" if extrapolated else "false",
               "X-Kind": kind,
               "Cache-Control": "private, max-age=3600"}
    if etag_matches(if_none_match, etag):
        return Response(status_code=304, headers=headers)

    body = request.app.state.frames.peek(key)
    headers["X-Cache"] = "miss" if body is None else "hit"
    if body is None:
        def render() -> bytes:
            model = load_model(request, store, key_of_model)
            frame = frame_at(model, float(t), kind, resolution=resolution,
                             components=components, source_keyframe=source_keyframe,
                             max_point_steps=settings.max_point_steps)
            return write_frame(frame.vertices, frame.faces, format,
                               {"t": t, "kind": kind, "extrapolated": extrapolated})
        body, cached = await run_in_threadpool(request.app.state.frames.get_or_make, key,
                                               render)
        headers["X-Cache"] = "hit" if cached else "miss"
    return Response(body, media_type=MEDIA_TYPES[format], headers=headers)


@router.post("/{sequence_id}/deform", responses={
    200: {"description": "the deformed geometry", "content": {m: {} for m in MEDIA_TYPES.values()}},
    **problem_responses(401, 404, 409, 413, 422, 429)}, response_class=Response)
async def deform_upload(
    sequence_id: str, request: Request, store: StoreDep, settings: SettingsDep,
    file: Annotated[UploadFile, File(description="points or mesh aligned with keyframe k")],
    t: Annotated[str, Form(description="a time, or a JSON list of times")],
    keyframe: Annotated[int, Form(ge=0, le=10_000)] = 0,
    format: Annotated[Literal["glb", "ply", "obj", "npy", "json"], Form()] = "ply",
) -> Response:
    """Carry an untrained scan or mesh from keyframe k to time(s) t; faces are kept.
    Several times come back as one ``npy`` array of shape (T·N, 3) (T blocks of N rows) or
    one ``json`` document."""
    row, _, model = await run_in_threadpool(ready_model, request, store, sequence_id)
    try:
        times = json.loads(t)
    except json.JSONDecodeError:
        raise ProblemError(422, "t must be a number or a JSON list of numbers") from None
    times = times if isinstance(times, list) else [times]
    if not times or len(times) > 64 or not all(isinstance(x, (int, float)) and
                                                not isinstance(x, bool) for x in times):
        raise ProblemError(422, "t must be a number or a list of 1 to 64 numbers")
    try:
        times = [float(x) for x in times]
    except OverflowError:  # an integer too large for a float
        raise ProblemError(422, "t must be a finite number") from None
    for x in times:
        check_t(row, x, settings.extrapolation_window)
    if keyframe >= len(row.times):
        raise ProblemError(422, f"keyframe must be in 0..{len(row.times) - 1}")
    if len(times) > 1 and format not in ("npy", "json"):
        raise ProblemError(422, "several times need format npy or json")
    data = await file.read(settings.max_keyframe_bytes + 1)
    if len(data) > settings.max_keyframe_bytes:
        raise ProblemError(413, f"upload is larger than {settings.max_keyframe_bytes} bytes")
    kf = await run_in_threadpool(read_keyframe, data, upload_name(file.filename, "the upload"))
    if len(kf.vertices) > settings.max_deform_points:
        raise ProblemError(422, f"{len(kf.vertices)} points exceed the deform limit of "
                                f"{settings.max_deform_points}")

    start = float(model.timeline.times[keyframe])
    check_work(model.timeline, start, times, len(kf.vertices), settings.max_point_steps)

    headers = {"X-Times": json.dumps(times)}
    if len(times) == 1:
        body = await run_in_threadpool(lambda: write_frame(
            deform(model, kf.vertices, keyframe, times[0]), kf.faces, format, {"t": times[0]}))
        return Response(body, media_type=MEDIA_TYPES[format], headers=headers)
    # Several times are streamed frame by frame (one frame held at a time, whatever the
    # scan's size), so whatever could refuse them is checked before the first byte.
    for x in times:
        check_carried(model, start, x)
    frames = (deform(model, kf.vertices, keyframe, x) for x in times)
    return StreamingResponse(stream_frames(frames, len(times), len(kf.vertices), kf.faces,
                                           format, times),
                             media_type=MEDIA_TYPES[format], headers=headers)
