"""A mesh against a bare cloud is matched as two clouds, and the matches put back on vertices.

The matcher builds a mesh's basis from its faces (cotangent Laplacian) and a cloud's from its
points' neighbours, and the two disagree where limbs touch: the cloud's graph glues them, the
mesh's does not. Its learned embedding was trained on even surface samples, which a mesh's
vertices are not. So a template mesh against a capture matched 7–19% of its points right
(the dense maps of the 13k-vertex body's pairs a 0→1, a 0→4, b and e; a 0→1 is 76% right as
two clouds and 99.5% as two meshes), and every such pair was refused. Sampling the mesh's
surface evenly gives the matcher two inputs of one kind; each sample then stands for its
triangle's nearest corner.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..keyframes import Keyframe, PairCorrespondence

SAMPLES = (2_000, 10_000)  # a mesh gives as many samples as it has vertices, within these


def as_cloud(kf: Keyframe, seed: int) -> tuple[Keyframe, np.ndarray]:
    """The keyframe as a bare cloud with normals, and the vertex each of its points stands
    for (a cloud: itself)."""
    if not kf.is_mesh:
        return kf, np.arange(len(kf.vertices))
    mesh = trimesh.Trimesh(kf.vertices, kf.faces, process=False)
    n = int(np.clip(len(kf.vertices), *SAMPLES))
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = np.asarray(mesh.face_normals[face])
    if mesh.volume < 0:  # wound inward throughout
        normals = -normals
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face], points)
    vertex = np.asarray(kf.faces)[face, np.argmax(bary, axis=1)]
    return Keyframe(np.asarray(points), None, normals), vertex


def on_vertices(correspondence: PairCorrespondence, dense: np.ndarray, source_rows: np.ndarray,
                s_vertex: np.ndarray, t_vertex: np.ndarray
                ) -> tuple[PairCorrespondence, np.ndarray, np.ndarray]:
    """A map between ``as_cloud`` points as one between the keyframes' own points: the kept
    matches (where samples share a source vertex, the most confident one), and the dense map
    (its first sample per source vertex)."""
    c = correspondence
    src, tgt = s_vertex[c.source], t_vertex[c.target]
    conf = np.ones(len(src)) if c.confidence is None else np.asarray(c.confidence)
    order = np.lexsort((-conf, src))        # by source vertex, most confident first
    first = order[np.r_[True, np.diff(src[order]) != 0]] if len(order) else order
    kept = PairCorrespondence(src[first], tgt[first],
                              None if c.confidence is None else conf[first])
    rows, pick = np.unique(s_vertex[source_rows], return_index=True)
    return kept, t_vertex[dense[pick]], rows
