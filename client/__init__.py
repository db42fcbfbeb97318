"""A Python client for the fourdeform API.

    from client import Client
    api = Client("http://127.0.0.1:8000")
    seq = api.upload(["key_00.ply", "key_01.ply"], times=[0, 0.5], correspondences="same_order")
    api.wait(seq["id"])                          # a progress bar on a terminal
    verts = api.frame(seq["id"], 0.25, kind="points")           # numpy (N, 3)
    mesh = api.frame(seq["id"], 0.25, as_mesh=True)             # trimesh.Trimesh
    moved = api.deform(seq["id"], scan_vertices, t=[0.1, 0.2])  # numpy (T, N, 3)

Keyframes are file paths, bytes with a name, numpy (N, 3) point arrays, (vertices, faces)
pairs or trimesh meshes. Every answer that is not a success raises ``ProblemError`` with the
service's RFC 9457 title and detail.
"""

from __future__ import annotations

import io
import json
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

import httpx
import numpy as np
import trimesh

__all__ = ["Client", "ProblemError"]

DONE = {"ready", "failed", "cancelled"}


class ProblemError(Exception):
    """A 4xx/5xx answer; ``status``, ``title`` and ``detail`` come from its problem+json."""

    def __init__(self, status: int, title: str, detail: str, body: dict | None = None) -> None:
        self.status, self.title, self.detail, self.body = status, title, detail, body or {}
        super().__init__(f"{status} {title}: {detail}")


class Client:
    """One service, one API key; a thin, typed layer over its HTTP API."""

    def __init__(self, url: str, api_key: str | None = None, timeout: float = 120.0) -> None:
        headers = {"X-API-Key": api_key} if api_key else {}
        self.http = httpx.Client(base_url=url.rstrip("/"), headers=headers, timeout=timeout)

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ sequences
    def upload(self, keyframes: Iterable[Any], times: Sequence[float] | None = None,
               correspondences: Any = None, correspondence_fraction: float | None = None,
               options: dict | None = None, idempotency_key: str | None = None,
               webhook: dict | None = None) -> dict:
        """POST /sequences: the keyframes in time order and a manifest; the new sequence.

        ``webhook``: {"url": ..., "events": [...], "progress_every": 10} (see the README)."""
        manifest: dict[str, Any] = {"options": options or {}}
        if webhook is not None:
            manifest["webhook"] = webhook
        if times is not None:
            manifest["times"] = [float(t) for t in times]
        if correspondences is not None:
            manifest["correspondences"] = _correspondences(correspondences)
        if correspondence_fraction is not None:
            manifest["correspondence_fraction"] = correspondence_fraction
        files = [("keyframes", (name, data, "application/octet-stream"))
                 for name, data in (_keyframe_part(k, i) for i, k in enumerate(keyframes))]
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._json("POST", "/sequences", files=files, headers=headers,
                          data={"manifest": json.dumps(manifest)})

    def get(self, sequence_id: str) -> dict:
        return self._json("GET", f"/sequences/{sequence_id}")

    def list(self, status: str | None = None, limit: int = 50, offset: int = 0) -> dict:
        params = {"limit": limit, "offset": offset, **({"status": status} if status else {})}
        return self._json("GET", "/sequences", params=params)

    def wait(self, sequence_id: str, timeout: float | None = None, poll_s: float = 1.0,
             progress: bool | None = None) -> dict:
        """Poll until ready, failed or cancelled; a progress bar on stderr when it is a
        terminal (or ``progress=True``). Returns the last status; raises ``ProblemError``
        (status 0) when the job failed or was cancelled, ``TimeoutError`` on ``timeout``."""
        show = sys.stderr.isatty() if progress is None else progress
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            body = self.get(sequence_id)
            if show:
                _bar(body)
            if body["status"] in DONE:
                if show:
                    print(file=sys.stderr)
                if body["status"] != "ready":
                    raise ProblemError(0, f"sequence {body['status']}",
                                       body.get("error") or body["status"], body)
                return body
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"sequence {sequence_id} still {body['status']} after "
                                   f"{timeout} s")
            time.sleep(poll_s)

    def webhook_deliveries(self, sequence_id: str) -> list[dict]:
        """GET /sequences/{id}/webhooks: every event of the sequence's webhook and its fate."""
        return self._json("GET", f"/sequences/{sequence_id}/webhooks")

    def cancel(self, sequence_id: str) -> dict:
        return self._json("POST", f"/sequences/{sequence_id}/cancel")

    def delete(self, sequence_id: str) -> None:
        self._send("DELETE", f"/sequences/{sequence_id}")

    # ------------------------------------------------------------------ results
    def frame(self, sequence_id: str, t: float, kind: str | None = None,
              resolution: int | None = None, source_keyframe: int | None = None,
              as_mesh: bool = False, components: str | None = None
              ) -> np.ndarray | trimesh.Trimesh:
        """The shape at t: vertices as a numpy (N, 3) array, or a trimesh mesh
        (``as_mesh``; points come back as a ``trimesh.PointCloud``). ``components``: which
        pieces of an implicit mesh to keep (``supported``, the default, ``all``, ``largest``)."""
        data = self.frame_bytes(sequence_id, t, "ply" if as_mesh else "npy", kind=kind,
                                resolution=resolution, source_keyframe=source_keyframe,
                                components=components)
        if not as_mesh:
            return np.load(io.BytesIO(data), allow_pickle=False)
        return trimesh.load(io.BytesIO(data), file_type="ply", process=False)

    def frame_bytes(self, sequence_id: str, t: float, format: str = "glb", **params: Any) -> bytes:
        """The shape at t as the service encodes it (glb, ply, obj, npy or json)."""
        q = {"t": t, "format": format, **_given(params)}
        return self._send("GET", f"/sequences/{sequence_id}/frame", params=q).content

    def deform(self, sequence_id: str, points: Any, t: float | Sequence[float],
               keyframe: int = 0) -> np.ndarray:
        """Carry your own points (or mesh) aligned with ``keyframe`` to time(s) t: (N, 3) for
        one time, (T, N, 3) for several."""
        name, data = _keyframe_part(points, 0)
        many = not isinstance(t, (int, float))
        form = {"t": json.dumps([float(x) for x in t] if many else float(t)),
                "keyframe": str(keyframe), "format": "npy"}
        r = self._send("POST", f"/sequences/{sequence_id}/deform", data=form,
                       files={"file": (name, data, "application/octet-stream")})
        out = np.load(io.BytesIO(r.content), allow_pickle=False)
        return out.reshape(len(t), -1, 3) if many else out

    def animation(self, sequence_id: str, t0: float | None = None, t1: float | None = None,
                  fps: float = 30.0, kind: str | None = None, resolution: int | None = None,
                  components: str | None = None) -> bytes:
        """The motion from t0 to t1 as one animated glTF binary."""
        params = {"fps": fps, **_given({"t0": t0, "t1": t1, "kind": kind,
                                        "resolution": resolution, "components": components})}
        return self._send("GET", f"/sequences/{sequence_id}/animation", params=params).content

    def model(self, sequence_id: str) -> bytes:
        """The trained model's bytes (``core.artifact.loads`` reads them offline)."""
        return self._send("GET", f"/sequences/{sequence_id}/model").content

    # ------------------------------------------------------------------ plumbing
    def _send(self, method: str, path: str, **kw: Any) -> httpx.Response:
        r = self.http.request(method, path, **kw)
        if r.status_code >= 400:
            raise _problem(r)
        return r

    def _json(self, method: str, path: str, **kw: Any) -> dict:
        return self._send(method, path, **kw).json()


def _given(params: dict[str, Any]) -> dict[str, Any]:
    """The parameters a caller set (None: leave it to the service's default)."""
    return {k: v for k, v in params.items() if v is not None}


def _problem(r: httpx.Response) -> ProblemError:
    try:
        body = r.json()
    except ValueError:
        body = {}
    if not isinstance(body, dict):
        body = {}
    return ProblemError(r.status_code, body.get("title", r.reason_phrase),
                        str(body.get("detail", r.text[:500])), body)


def _correspondences(value: Any) -> Any:
    """'same_order', 'none', or per pair: an (M, 2) index array, 'same_order', 'none', None."""
    if isinstance(value, str):
        return value
    return [c if c is None or isinstance(c, str) else np.asarray(c, np.int64).tolist()
            for c in value]


def _keyframe_part(k: Any, i: int) -> tuple[str, bytes]:
    if isinstance(k, (str, Path)):
        path = Path(k)
        return path.name, path.read_bytes()
    if isinstance(k, tuple) and len(k) == 2 and isinstance(k[0], str):
        return k[0], bytes(k[1])
    if isinstance(k, trimesh.Trimesh):
        return f"keyframe_{i:03d}.ply", k.export(file_type="ply")
    if isinstance(k, tuple) and len(k) == 2:
        mesh = trimesh.Trimesh(np.asarray(k[0]), np.asarray(k[1]), process=False)
        return f"keyframe_{i:03d}.ply", mesh.export(file_type="ply")
    arr = np.asarray(k, np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"keyframe {i}: expected a path, a mesh or an (N, 3) array, "
                         f"got shape {arr.shape}")
    buf = io.BytesIO()
    np.save(buf, arr)
    return f"keyframe_{i:03d}.npy", buf.getvalue()


def _bar(body: dict, width: int = 30) -> None:
    p = body.get("progress") or {}
    pct = float(p.get("percent") or (100.0 if body["status"] == "ready" else 0.0))
    filled = int(width * pct / 100)
    eta = p.get("eta_s")
    tail = f" ETA {eta:.0f} s" if isinstance(eta, (int, float)) else ""
    print(f"\r[{'#' * filled}{'.' * (width - filled)}] {pct:5.1f}% {body['status']:<9} "
          f"{p.get('phase', '')}{tail}   ", end="", file=sys.stderr, flush=True)
