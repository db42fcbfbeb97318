"""From an upload to stored rows, and from stored rows back to a core ``Sequence``.

The manifest (JSON, optional) is validated by pydantic at the edge; geometry is parsed and
validated by ``core.io``/``core.keyframes`` before anything is stored, and everything of one
upload is written in one transaction, so a refused upload leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import io
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from core.config import (CLOUD_ACCELERATION, MAX_REGULARISER_WEIGHT, PRESETS, LossWeights,
                         TrainConfig, preset)
from core.keyframes import (InvalidInput, Keyframe, PairCorrespondence, Sequence,
                            same_order_correspondence, subsample_correspondence)

from .webhooks import WebhookSpec

MAX_BUDGET_S = 3600.0


def _regulariser_weight(name: str, what: str, default: str | None = None) -> Any:
    default = default or format(getattr(LossWeights(), name), "g")
    return Field(None, ge=0, le=MAX_REGULARISER_WEIGHT, allow_inf_nan=False,
                 description=f"{what}; default {default}")


class RegulariserWeights(BaseModel):
    """Weights of the regularisers of V (the paper's four and our acceleration term);
    the defaults are in ``core.config``."""

    model_config = ConfigDict(extra="forbid")

    smoothness: float | None = _regulariser_weight("smoothness", "‖(−αΔ + I)V‖²")
    volume: float | None = _regulariser_weight("volume", "|div V|")
    distortion: float | None = _regulariser_weight("distortion", "J2 of the strain rate")
    stretching: float | None = _regulariser_weight("stretching", "tangential stretching")
    acceleration: float | None = _regulariser_weight(
        "acceleration", "‖DV/Ds‖² along the flow (ours, not the paper's): steadier paths",
        f"{CLOUD_ACCELERATION:g} where a pair with a bare point cloud has estimated matches, "
        "else 0")


class SequenceOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    preset: Literal["draft", "default", "high"] = "default"
    budget_s: float | None = Field(None, gt=0, le=MAX_BUDGET_S,
                                   description="wall-time budget; default from the preset")
    steps: int | None = Field(None, ge=10, le=1_000_000)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    unreliable_matches: Literal["train_without", "refuse"] = Field(
        "train_without", description="a pair whose estimated matches cannot be trusted: train "
                                     "it without matches (its reason is in `matches`), or "
                                     "refuse the sequence (the job fails)")
    up_axis: Literal["x", "y", "z"] | None = Field(
        None, description="the keyframes' up axis, for viewers; default: the axis along "
                          "which the first keyframe is clearly longest (a standing body's "
                          "height), else y")
    coverage_matches: bool = Field(
        True, description="on a pair with a bare point cloud or scan and estimated matches, "
                          "give the target's parts the matches leave bare the nearest source "
                          "point as V carries it during training (docs/method.md, *Coverage "
                          "matches*); false trains on the estimated matches alone")
    weights: RegulariserWeights | None = Field(
        None, description="re-weigh the velocity field's regularisers: lower rigidity follows "
                          "the matches more freely, higher keeps limbs stiffer and areas "
                          "steadier (README, Limits)")


class Manifest(BaseModel):
    """Optional JSON part of ``POST /sequences``."""

    model_config = ConfigDict(extra="forbid")

    times: list[float] | None = Field(
        None, description="one per keyframe, strictly increasing; default evenly on [0, 1]")
    correspondences: Literal["same_order", "none"] | list[list[list[int]] | Literal["same_order", "none"] | None] | None = Field(
        None, description="'same_order' or 'none' for all pairs, or one entry per consecutive "
                          "pair: an (M, 2) list of [index in k, index in k+1], 'same_order', "
                          "'none' (train without matches: implicit meshes only) or null "
                          "(estimated)")
    correspondence_fraction: float | None = Field(None, gt=0, le=1)
    options: SequenceOptions = Field(default_factory=SequenceOptions)
    webhook: WebhookSpec | None = Field(
        None, description="events POSTed, signed, to a URL while the sequence trains")

    @field_validator("times")
    @classmethod
    def _finite(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and not all(np.isfinite(v)):
            raise ValueError("times must be finite numbers")
        return v


def build_sequence(keyframes: list[Keyframe], manifest: Manifest) -> Sequence:
    """A validated core ``Sequence`` from parsed keyframes and the manifest."""
    k = len(keyframes)
    spec = manifest.correspondences
    if spec is None:
        entries: list = [None] * (k - 1)
    elif spec in ("same_order", "none"):
        entries = [spec] * (k - 1)
    else:
        if len(spec) != k - 1:
            raise InvalidInput(f"correspondences: expected {k - 1} entries (one per consecutive "
                               f"pair), got {len(spec)}")
        entries = list(spec)
    corr: list[PairCorrespondence | None] = []
    for i, e in enumerate(entries):
        if e is None:
            corr.append(None)
        elif e == "same_order":
            corr.append(same_order_correspondence(keyframes[i], keyframes[i + 1]))
        elif e == "none":
            corr.append(PairCorrespondence.none())
        elif len(e) == 0:  # ambiguous: say which of the two meanings is wanted
            raise InvalidInput(f"correspondences {i}->{i + 1}: an empty list; use null to have "
                               f"them estimated, or \"none\" to train without matches")
        else:
            try:
                pairs = np.asarray(e, dtype=np.int64)
            except (OverflowError, ValueError):  # ragged rows, or beyond 64-bit integers
                raise InvalidInput(f"correspondences {i}->{i + 1}: expected a list of "
                                   f"[index in keyframe {i}, index in keyframe {i + 1}] "
                                   f"pairs of integers") from None
            corr.append(PairCorrespondence.from_array(pairs))
    times = None if manifest.times is None else np.asarray(manifest.times, np.float64)
    seq = Sequence(keyframes, times, corr).validated()
    if manifest.correspondence_fraction is not None:
        rng = np.random.default_rng(manifest.options.seed)
        seq.correspondences = [
            None if c is None else subsample_correspondence(c, manifest.correspondence_fraction,
                                                            rng)
            for c in seq.correspondences]
    return seq


def upload_name(filename: str | None, what: str) -> str:
    """An upload's base name only (no directories, no traversal), for its format and display."""
    name = (filename or "").replace("\\", "/").rsplit("/", 1)[-1].strip()
    name = "".join(c for c in name if c.isprintable())[:200]
    if not name or name in (".", ".."):
        raise InvalidInput(f"{what} needs a file name with an extension (e.g. .ply)")
    return name


def train_config(options: dict) -> TrainConfig:
    opts = SequenceOptions(**options)
    overrides: dict = {"seed": opts.seed, "unreliable_matches": opts.unreliable_matches}
    if opts.budget_s is not None:
        overrides["budget_s"] = opts.budget_s
    if opts.steps is not None:
        overrides["steps"] = opts.steps
    if not opts.coverage_matches:
        overrides["coverage_checks"] = ()
    cfg = preset(opts.preset, **overrides)
    if opts.weights is not None:
        cfg = cfg.with_regularisers(**opts.weights.model_dump(exclude_none=True))
    return cfg


def keyframe_summary(kf: Keyframe, name: str) -> dict:
    lo, hi = kf.vertices.min(0), kf.vertices.max(0)
    return {"name": name, "kind": "mesh" if kf.is_mesh else "points",
            "vertices": int(len(kf.vertices)),
            "faces": 0 if kf.faces is None else int(len(kf.faces)),
            "bounds": [lo.round(6).tolist(), hi.round(6).tolist()]}


def pack_keyframe(kf: Keyframe) -> bytes:
    buf = io.BytesIO()
    arrays = {"vertices": kf.vertices.astype(np.float64)}
    if kf.faces is not None:
        arrays["faces"] = kf.faces.astype(np.int64)
    if kf.normals is not None:
        arrays["normals"] = kf.normals.astype(np.float64)
    np.savez(buf, **arrays)
    return buf.getvalue()


def unpack_keyframe(blob: bytes) -> Keyframe:
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return Keyframe(z["vertices"], z["faces"] if "faces" in z else None,
                        z["normals"] if "normals" in z else None)


def pack_correspondence(c: PairCorrespondence) -> bytes:
    buf = io.BytesIO()
    arrays = {"source": c.source, "target": c.target}
    if c.confidence is not None:
        arrays["confidence"] = c.confidence
    np.savez(buf, **arrays)
    return buf.getvalue()


def unpack_correspondence(blob: bytes) -> PairCorrespondence:
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return PairCorrespondence(z["source"], z["target"],
                                  z["confidence"] if "confidence" in z else None)


def blobs_for(seq: Sequence) -> dict[str, bytes]:
    out = {f"keyframe_{i}": pack_keyframe(kf) for i, kf in enumerate(seq.keyframes)}
    for i, c in enumerate(seq.correspondences):
        if c is not None:
            out[f"correspondence_{i}"] = pack_correspondence(c)
    return out


def load_sequence(store, sequence_id: str, n_keyframes: int, times: list,
                  options: dict) -> Sequence:
    """Rebuild the stored sequence (used by the worker)."""
    kfs = []
    for i in range(n_keyframes):
        blob = store.get_blob(sequence_id, f"keyframe_{i}")
        if blob is None:
            raise InvalidInput(f"stored keyframe {i} is missing")
        kfs.append(unpack_keyframe(blob))
    corr = []
    for i in range(n_keyframes - 1):
        blob = store.get_blob(sequence_id, f"correspondence_{i}")
        corr.append(None if blob is None else unpack_correspondence(blob))
    return Sequence(kfs, np.asarray(times, np.float64), corr)


def request_hash(parts: list[bytes]) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return h.hexdigest()


__all__ = ["Manifest", "SequenceOptions", "build_sequence", "train_config", "PRESETS"]
