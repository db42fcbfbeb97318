"""A trained model as one versioned blob of bytes: weights, latents, normalisation, config,
timeline and the keyframes (the advected kind needs their meshes).

Layout: an 8-byte magic, a 4-byte little-endian format version, a 32-byte SHA-256 of the
payload, then the payload (a ``torch.save`` archive of tensors and plain Python values, read
back with ``weights_only=True`` so loading never runs pickled code).
"""

from __future__ import annotations

import hashlib
import io
import json
import struct

import numpy as np
import torch

from .config import TrainConfig
from .keyframes import Keyframe, Normalisation
from .landing import PairLanding
from .model import FourDeformNet, ShapeModel, Timeline
from .runtime import configure_torch

MAGIC = b"4DEFORM\x00"
FORMAT_VERSION = 1
_HEADER = struct.Struct("<8sI32s")


class ArtifactError(ValueError):
    """The bytes are not a model this version can load."""


def dumps(model: ShapeModel) -> bytes:
    payload = {
        "config": json.dumps(model.config.to_dict()),
        "state": model.net.state_dict(),
        "times": torch.from_numpy(model.timeline.times.copy()),
        "centre": torch.from_numpy(np.asarray(model.normalisation.centre, np.float64).copy()),
        "scale": float(model.normalisation.scale),
        "unmatched_pairs": sorted(model.unmatched_pairs),
        "landing": {str(p): pl.to_payload() for p, pl in model.landing.items()},
        "keyframes": [
            {"vertices": torch.from_numpy(np.ascontiguousarray(kf.vertices, np.float32)),
             "faces": None if kf.faces is None else torch.from_numpy(
                 np.ascontiguousarray(kf.faces, np.int64))}
            for kf in model.keyframes
        ],
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    body = buf.getvalue()
    return _HEADER.pack(MAGIC, FORMAT_VERSION, hashlib.sha256(body).digest()) + body


def loads(blob: bytes) -> ShapeModel:
    if len(blob) < _HEADER.size:
        raise ArtifactError("not a fourdeform model: too short")
    magic, version, digest = _HEADER.unpack_from(blob)
    if magic != MAGIC:
        raise ArtifactError("not a fourdeform model: bad magic bytes")
    if version != FORMAT_VERSION:
        raise ArtifactError(f"model format {version} is not supported (this build reads "
                            f"format {FORMAT_VERSION})")
    configure_torch()
    body = blob[_HEADER.size:]
    if hashlib.sha256(body).digest() != digest:
        raise ArtifactError("model is corrupt: checksum mismatch")
    try:
        payload = torch.load(io.BytesIO(body), weights_only=True)
        # Options added since the model was stored take their defaults; options since
        # removed are dropped. Only weights that no longer fit the network refuse it.
        cfg = TrainConfig.from_dict(json.loads(payload["config"]), strict=False)
        keyframes = [Keyframe(k["vertices"].numpy().astype(np.float64),
                              None if k["faces"] is None else k["faces"].numpy())
                     for k in payload["keyframes"]]
        net = FourDeformNet(len(keyframes), cfg)
        net.load_state_dict(payload["state"])
        timeline = Timeline(payload["times"].numpy())
        norm = Normalisation(payload["centre"].numpy(), float(payload["scale"]))
        # Absent from models stored before it was recorded; those are served as before.
        unmatched = [int(p) for p in payload.get("unmatched_pairs", [])]
        # Models stored before landing existed are served by the flow alone.
        landing = {int(p): PairLanding.from_payload(v)
                   for p, v in payload.get("landing", {}).items()}
    except ArtifactError:
        raise
    except Exception as exc:  # any structural mismatch means an incompatible artifact
        raise ArtifactError(f"model is incompatible with this build: {exc}") from exc
    model = ShapeModel(net, timeline, norm, keyframes, cfg, unmatched_pairs=unmatched)
    model.landing = landing
    return model
