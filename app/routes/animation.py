"""The motion over a span of time as one glTF binary (``core.animation``)."""

from __future__ import annotations

import hashlib
from typing import Annotated, Literal

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from core.advect import check_work
from core.animation import animate, frame_times
from core.frames import default_kind

from ..deps import SettingsDep, StoreDep, etag_matches
from ..problems import ProblemError, problem_responses
from .frames import check_resolution, check_source_keyframe, check_t, ready_model

router = APIRouter(prefix="/sequences", tags=["frames"])


@router.get("/{sequence_id}/animation", response_class=Response, responses={
    200: {"description": "a glTF binary with one animation", "content": {"model/gltf-binary": {}}},
    304: {"description": "Not modified"},
    **problem_responses(401, 404, 409, 422)})
async def get_animation(
    sequence_id: str, request: Request, store: StoreDep, settings: SettingsDep,
    t0: Annotated[float | None, Query(description="first frame time; default the first key")] = None,
    t1: Annotated[float | None, Query(description="last frame time; default the last key")] = None,
    fps: Annotated[float, Query(gt=0, le=240)] = 30.0,
    kind: Annotated[Literal["mesh", "points", "advected"] | None, Query(
        description="as for frames; carried kinds become morph targets of one mesh, "
                    "implicit meshes one node per frame")] = None,
    source_keyframe: Annotated[int | None, Query(
        ge=0, le=10_000, description="the keyframe carried (default: nearest to t0)")] = None,
    resolution: Annotated[int, Query(ge=16, le=512)] = 96,
    components: Annotated[Literal["supported", "all", "largest"], Query(
        description="implicit meshes: which pieces to keep, as for frames")] = "supported",
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """Frames from t0 to t1 at ``fps`` in one animated GLB (glTF 2.0 morph targets or nodes)."""
    row, model_key, model = await run_in_threadpool(ready_model, request, store, sequence_id)
    t0 = row.times[0] if t0 is None else t0
    t1 = row.times[-1] if t1 is None else t1
    for t in (t0, t1):
        check_t(row, t, settings.extrapolation_window)
    check_resolution(settings, resolution)
    check_source_keyframe(row, source_keyframe)
    kind = default_kind(model) if kind is None else kind
    limit = settings.max_animation_meshes if kind == "mesh" else settings.max_animation_frames
    try:
        times = frame_times(t0, t1, fps, limit)
    except ValueError as exc:  # a bad span or rate, or TooManyFrames
        raise ProblemError(422, str(exc)) from None
    if kind != "mesh":  # the carried frames together, before any of them is done
        k = model.timeline.nearest_keyframe(t0) if source_keyframe is None else source_keyframe
        check_work(model.timeline, float(model.timeline.times[k]), times,
                   len(model.keyframes[k].vertices), settings.max_point_steps)

    key = (sequence_id, "animation", model_key[1:], t0, t1, fps, kind, source_keyframe,
           resolution, components)
    etag = 'W/"' + hashlib.sha256(repr(key).encode()).hexdigest()[:32] + '"'
    headers = {"ETag": etag, "X-Kind": kind, "X-Frames": str(len(times)),
               "Content-Disposition": f'attachment; filename="{sequence_id}-animation.glb"',
               "Cache-Control": "private, max-age=3600"}
    if etag_matches(if_none_match, etag):
        return Response(status_code=304, headers=headers)

    def render() -> bytes:
        return animate(model, times, kind, source_keyframe, resolution,
                       settings.max_point_steps, components).glb
    body, cached = await run_in_threadpool(request.app.state.frames.get_or_make, key, render)
    headers["X-Cache"] = "hit" if cached else "miss"
    return Response(body, media_type="model/gltf-binary", headers=headers)
