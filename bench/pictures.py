"""One picture per quality scenario: frames side by side, coloured by error."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.frames import frame_at


def scenario_picture(sc, model, path: Path, n_frames: int = 5) -> Path:
    """Advected frames at evenly spaced t, front view (x right, z up).

    Frames at a captured in-between are coloured by each vertex's distance to its captured
    position, frames at a keyframe of the same vertex order by the distance to that keyframe,
    the last frame otherwise by the distance of the carried source to its true end position;
    others are grey. The colour scale is shared and labelled in centimetres.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    times = np.linspace(sc.key_times[0], sc.key_times[-1], n_frames)
    gt_times = list(sc.gt_times)
    fig, axes = plt.subplots(1, n_frames, figsize=(3 * n_frames, 4.2), squeeze=False)
    vmax = 0.10
    last = None
    for ax, t in zip(axes[0], times):
        frame = frame_at(model, float(t), "advected", source_keyframe=0)
        v = frame.vertices
        err = None
        near = [g for g in gt_times if abs(g - t) < 1e-9]
        key = np.flatnonzero(np.abs(sc.key_times - t) < 1e-9)
        if near:
            err = np.linalg.norm(v - sc.gt_verts[gt_times.index(near[0])], axis=1)
        elif len(key) and sc.same_topology:  # keyframes in one vertex order: vertex i is i
            err = np.linalg.norm(v - sc.keyframes[key[0]], axis=1)
        elif t == times[-1] and len(sc.truth) == 1:
            tr = sc.truth[0]
            err = np.full(len(v), np.nan)
            err[tr.source] = np.linalg.norm(v[tr.source] - sc.keyframes[-1][tr.target], axis=1)
        order = np.argsort(v[:, 1])[::-1]  # far points first, so near ones are drawn on top
        if err is None:
            ax.scatter(v[order, 0], v[order, 2], s=0.3, c="0.6")
        else:
            last = ax.scatter(v[order, 0], v[order, 2], s=0.3, c=100 * err[order],
                              cmap="viridis", vmin=0, vmax=100 * vmax)
        ax.set_title(f"t = {t:.2f}")
        ax.set_aspect("equal")
        ax.axis("off")
    if last is not None:
        fig.colorbar(last, ax=axes[0].tolist(), shrink=0.7, label="error (cm)")
    fig.suptitle(f"{sc.name}: source carried by V", y=0.98)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
