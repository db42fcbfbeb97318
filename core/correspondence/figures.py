"""Procedurally generated articulated figures: the training data of the learned embedding.

A figure is a skeleton of tapered capsules with elliptic cross-sections (a torso of three
pieces, a head, two arms with hands, two legs with feet), with random proportions and girths,
posed by random joint angles within human-like limits. Its surface is sampled directly: points
on each posed capsule that lie inside no other capsule, so the union is exact and every point
knows which bone it came from, where along it and at what angle around it. That label is
mapped to the same place on one fixed reference figure in its rest pose: the point's
*canonical position*, which the embedding network learns to predict. Two poses of two figures
correspond wherever their canonical positions agree.

Nothing here is fitted to any body model or dataset; every number below is a rough human
proportion (in units of standing height, z up, facing +y, the figure's left at +x).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .views import hidden_point_removal, widened

# name: (parent joint, rest position). The root joint has no parent.
JOINTS: dict[str, tuple[str | None, tuple[float, float, float]]] = {
    "pelvis": (None, (0.0, 0.0, 0.53)),
    "abdomen": ("pelvis", (0.0, 0.0, 0.63)),
    "chest": ("abdomen", (0.0, 0.0, 0.74)),
    "neck": ("chest", (0.0, 0.0, 0.84)),
    "head": ("neck", (0.0, 0.0, 0.89)),
    "crown": ("head", (0.0, 0.01, 0.96)),
}
for _side, _s in (("l", 1.0), ("r", -1.0)):
    JOINTS.update({
        f"{_side}_hip": ("pelvis", (_s * 0.09, 0.0, 0.50)),
        f"{_side}_knee": (f"{_side}_hip", (_s * 0.10, 0.0, 0.28)),
        f"{_side}_ankle": (f"{_side}_knee", (_s * 0.10, -0.01, 0.05)),
        f"{_side}_toe": (f"{_side}_ankle", (_s * 0.11, 0.11, 0.025)),
        f"{_side}_clavicle": ("chest", (_s * 0.03, 0.0, 0.81)),
        f"{_side}_shoulder": (f"{_side}_clavicle", (_s * 0.18, 0.0, 0.81)),
        f"{_side}_elbow": (f"{_side}_shoulder", (_s * 0.21, 0.0, 0.63)),
        f"{_side}_wrist": (f"{_side}_elbow", (_s * 0.22, 0.01, 0.47)),
        f"{_side}_fingers": (f"{_side}_wrist", (_s * 0.225, 0.01, 0.38)),
    })

# (from joint, to joint, radius at from, radius at to, cross-section x scale, y scale, girth group)
BONES: list[tuple[str, str, float, float, float, float, str]] = [
    ("pelvis", "abdomen", 0.090, 0.082, 1.40, 0.90, "torso"),
    ("abdomen", "chest", 0.082, 0.090, 1.35, 0.85, "torso"),
    ("chest", "neck", 0.090, 0.060, 1.55, 0.85, "torso"),
    ("neck", "head", 0.035, 0.035, 1.0, 1.0, "limb"),
    ("head", "crown", 0.055, 0.050, 0.90, 1.05, "head"),
]
for _side in ("l", "r"):
    BONES += [
        (f"{_side}_hip", f"{_side}_knee", 0.068, 0.045, 1.0, 1.0, "limb"),
        (f"{_side}_knee", f"{_side}_ankle", 0.043, 0.028, 1.0, 1.0, "limb"),
        (f"{_side}_ankle", f"{_side}_toe", 0.030, 0.022, 1.1, 0.65, "limb"),
        (f"{_side}_clavicle", f"{_side}_shoulder", 0.040, 0.042, 1.0, 0.9, "torso"),
        (f"{_side}_shoulder", f"{_side}_elbow", 0.040, 0.032, 1.0, 1.0, "limb"),
        (f"{_side}_elbow", f"{_side}_wrist", 0.031, 0.022, 1.0, 1.0, "limb"),
        (f"{_side}_wrist", f"{_side}_fingers", 0.022, 0.016, 1.4, 0.55, "limb"),
    ]

NAMES = list(JOINTS)
INDEX = {n: i for i, n in enumerate(NAMES)}
REST = np.array([JOINTS[n][1] for n in NAMES])
OBJECT_EMBEDDING = np.array([0.0, 0.0, -1.0])  # where points of an extra object are sent


@dataclass(frozen=True)
class Figure:
    """One figure's proportions: rest joint positions and per-bone radii (standing height 1)."""

    rest: np.ndarray          # (J, 3)
    radii: np.ndarray         # (B, 2)
    shape: np.ndarray         # (B, 2) cross-section x / y scales


@dataclass(frozen=True)
class Sample:
    """Points on a posed figure, their outward normals and canonical positions."""

    points: np.ndarray        # (n, 3)
    normals: np.ndarray       # (n, 3)
    canonical: np.ndarray     # (n, 3) place on the reference figure (OBJECT_EMBEDDING: object)
    is_object: np.ndarray     # (n,) bool


def reference_figure() -> Figure:
    return Figure(REST.copy(), np.array([[b[2], b[3]] for b in BONES]),
                  np.array([[b[4], b[5]] for b in BONES]))


def random_figure(rng: np.random.Generator) -> Figure:
    """Random proportions: segment lengths ±15%, limb and torso girths from thin to heavy."""
    ref = reference_figure()
    rest = ref.rest.copy()
    offsets = {n: REST[INDEX[n]] - (REST[INDEX[p]] if p else 0.0) for n, (p, _) in JOINTS.items()}
    group_scale = {"leg": rng.uniform(0.88, 1.12), "arm": rng.uniform(0.88, 1.12),
                   "torso": rng.uniform(0.88, 1.12), "width": rng.uniform(0.85, 1.2)}
    for n, (p, _) in JOINTS.items():
        if p is None:
            continue
        off = offsets[n].copy()
        kind = ("leg" if any(k in n for k in ("hip", "knee", "ankle", "toe")) else
                "arm" if any(k in n for k in ("shoulder", "elbow", "wrist", "fingers")) else
                "torso")
        off *= group_scale[kind] * rng.uniform(0.93, 1.07)
        if "clavicle" in n or "shoulder" in n or n.endswith("hip"):
            off[0] *= group_scale["width"]
        rest[INDEX[n]] = rest[INDEX[p]] + off
    girth = {"torso": rng.uniform(0.8, 1.45), "limb": rng.uniform(0.75, 1.4),
             "head": rng.uniform(0.9, 1.15)}
    radii = ref.radii * np.array([girth[b[6]] * rng.uniform(0.92, 1.08) for b in BONES])[:, None]
    shape = ref.shape * rng.uniform(0.9, 1.1, size=ref.shape.shape)
    rest[:, 2] -= rest[:, 2].min() - 0.02
    return Figure(rest, radii, shape)


def rotation(axis: int, angle: float) -> np.ndarray:
    """The rotation by ``angle`` (radians) about coordinate axis 0, 1 or 2."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def random_pose(rng: np.random.Generator, spread: float = 1.0) -> dict[str, np.ndarray]:
    """Local joint rotations (in the rest frame's axes) within rough human limits.

    ``spread`` scales every range (0: the rest pose)."""
    d = np.deg2rad
    u = lambda lo, hi: spread * rng.uniform(d(lo), d(hi))  # noqa: E731
    pose: dict[str, np.ndarray] = {
        "pelvis": rotation(2, u(-20, 20)) @ rotation(0, u(-10, 25)),
        "abdomen": rotation(2, u(-20, 20)) @ rotation(1, u(-12, 12)) @ rotation(0, u(-10, 30)),
        "chest": rotation(2, u(-15, 15)) @ rotation(1, u(-8, 8)) @ rotation(0, u(-5, 15)),
        "neck": rotation(2, u(-40, 40)) @ rotation(1, u(-15, 15)) @ rotation(0, u(-15, 30)),
    }
    for side, s in (("l", 1.0), ("r", -1.0)):
        pose[f"{side}_hip"] = (rotation(2, s * u(-30, 30)) @ rotation(1, -s * u(-10, 45))
                               @ rotation(0, u(-25, 110)))
        pose[f"{side}_knee"] = rotation(0, -u(0, 130))
        pose[f"{side}_ankle"] = rotation(0, u(-25, 30))
        pose[f"{side}_clavicle"] = rotation(1, -s * u(-10, 20))
        pose[f"{side}_shoulder"] = (rotation(2, s * u(-50, 50)) @ rotation(1, -s * u(0, 150))
                                    @ rotation(0, u(-45, 130)))
        pose[f"{side}_elbow"] = rotation(2, s * u(-40, 40)) @ rotation(0, u(0, 140))
        pose[f"{side}_wrist"] = rotation(0, u(-40, 40)) @ rotation(1, u(-30, 30))
    return pose


def posed_frames(figure: Figure, pose: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Posed joint positions (J, 3) and global joint rotations (J, 3, 3), by forward kinematics."""
    pos = np.zeros_like(figure.rest)
    rot = np.zeros((len(NAMES), 3, 3))
    for n, (p, _) in JOINTS.items():
        i = INDEX[n]
        local = pose.get(n, np.eye(3))
        if p is None:
            rot[i], pos[i] = local, figure.rest[i]
            continue
        j = INDEX[p]
        rot[i] = rot[j] @ local
        pos[i] = pos[j] + rot[j] @ (figure.rest[i] - figure.rest[j])
    return pos, rot


def _bone_frame(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit axis a→b and two rest-frame cross-section axes (e1 ≈ the figure's x where possible)."""
    axis = (b - a) / np.linalg.norm(b - a)
    ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - axis * (ref @ axis)
    e1 /= np.linalg.norm(e1)
    return axis, e1, np.cross(axis, e1)


def _capsule_points(n: int, rng: np.random.Generator, length: float, r0: float, r1: float,
                    sx: float, sy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n points on one capsule in its local frame (x, y across, z along), and local labels.

    Labels are (u along the bone in [-r0/len, 1 + r1/len] with caps beyond 0 and 1, the angle
    around it, and the cap elevation), enough to put the point on any other figure's bone."""
    lateral = 2 * np.pi * length * 0.5 * (r0 + r1)
    caps = 2 * np.pi * (r0 ** 2 + r1 ** 2)
    n_lat = rng.binomial(n, lateral / (lateral + caps))
    u = rng.uniform(0, 1, n_lat)
    th = rng.uniform(0, 2 * np.pi, n_lat)
    r = r0 + (r1 - r0) * u
    lat = np.stack([sx * r * np.cos(th), sy * r * np.sin(th), u * length], 1)
    lat_n = np.stack([np.cos(th) / sx, np.sin(th) / sy, np.full(n_lat, (r0 - r1) / length)], 1)
    n_cap = n - n_lat
    d = rng.normal(size=(n_cap, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    top = d[:, 2] > 0
    rc = np.where(top, r1, r0)
    cap = np.stack([sx * rc * d[:, 0], sy * rc * d[:, 1], rc * d[:, 2] + top * length], 1)
    cap_n = np.stack([d[:, 0] / sx, d[:, 1] / sy, d[:, 2]], 1)
    labels = np.concatenate([
        np.stack([u, th, np.zeros(n_lat)], 1),
        np.stack([np.where(top, 1.0, 0.0), np.arctan2(d[:, 1], d[:, 0]), d[:, 2]], 1)])
    pts = np.concatenate([lat, cap])
    nrm = np.concatenate([lat_n, cap_n])
    return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), labels


def _inside(points: np.ndarray, a: np.ndarray, frame: tuple, length: float, r0: float,
            r1: float, sx: float, sy: float) -> np.ndarray:
    """Scaled distance to a capsule's axis over its radius there (< 1 means inside)."""
    axis, e1, e2 = frame
    q = points - a
    z = q @ axis
    u = np.clip(z / length, 0.0, 1.0)
    r = r0 + (r1 - r0) * u
    dz = z - u * length
    return np.sqrt((q @ e1 / sx) ** 2 + (q @ e2 / sy) ** 2 + dz ** 2) / r


def _local_to(frame: tuple, labels: np.ndarray, a: np.ndarray, length: float, r0: float,
              r1: float, sx: float, sy: float) -> np.ndarray:
    """Place local labels (u, angle, cap elevation) on a capsule with this frame and size."""
    axis, e1, e2 = frame
    u, th, el = labels.T
    cap = el != 0
    r = np.where(cap, np.where(u > 0.5, r1, r0), r0 + (r1 - r0) * u)
    across = np.where(cap, np.sqrt(np.clip(1 - el ** 2, 0, 1)), 1.0) * r
    along = u * length + np.where(cap, el * r, 0.0)
    return (a + along[:, None] * axis + (across * np.cos(th) * sx)[:, None] * e1
            + (across * np.sin(th) * sy)[:, None] * e2)


def sample_surface(figure: Figure, pose: dict[str, np.ndarray], n: int,
                   rng: np.random.Generator) -> Sample:
    """n points on the posed figure's surface, with normals and canonical positions."""
    extra = 1.6  # capsules overlap: some of what is drawn is hidden inside another
    while True:
        sample = _draw(figure, pose, int(n * extra), rng)
        if len(sample.points) >= n:
            return keep_points(sample, np.arange(n))
        extra *= 1.5


def _posed_bones(figure: Figure, pose: dict[str, np.ndarray]) -> tuple[np.ndarray, list]:
    """Posed joint positions and, per bone, (joint a, joint b, frame, length, r0, r1, sx, sy)."""
    pos, rot = posed_frames(figure, pose)
    per_bone = []
    for b, (ja, jb, *_rest) in enumerate(BONES):
        ia, ib = INDEX[ja], INDEX[jb]
        rest_frame = _bone_frame(figure.rest[ia], figure.rest[ib])
        frame = tuple(rot[ia] @ e for e in rest_frame)
        length = float(np.linalg.norm(figure.rest[ib] - figure.rest[ia]))
        (r0, r1), (sx, sy) = figure.radii[b], figure.shape[b]
        per_bone.append((ia, ib, frame, length, r0, r1, sx, sy))
    return pos, per_bone


def inside_ratio(figure: Figure, pose: dict[str, np.ndarray], points: np.ndarray) -> np.ndarray:
    """min over bones of ``_inside``: below 1 inside the posed figure, 1 on its surface."""
    pos, per_bone = _posed_bones(figure, pose)
    out = np.full(len(points), np.inf)
    for ia, _, frame, length, r0, r1, sx, sy in per_bone:
        out = np.minimum(out, _inside(points, pos[ia], frame, length, r0, r1, sx, sy))
    return out


def surface_mesh(figure: Figure, pose: dict[str, np.ndarray], spacing: float = 0.008
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A triangle mesh of the posed figure (vertices, faces): marching cubes of the union of
    its capsules on a grid of ``spacing`` (standing heights), outward faces. For tests and
    calibration scripts that need meshes, which the sampled ``Sample`` is not."""
    from skimage import measure  # here, so that the embedding's training needs no skimage

    pos, _ = _posed_bones(figure, pose)
    reach = 2.0 * float(np.max(figure.radii * figure.shape.max(1, keepdims=True)))
    lo = pos.min(0) - reach
    dims = np.ceil((pos.max(0) + reach - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(dims[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    field = inside_ratio(figure, pose, grid).reshape(tuple(dims))
    verts, faces, _, _ = measure.marching_cubes(field, 1.0, spacing=(spacing,) * 3,
                                                gradient_direction="descent")
    return verts + lo, faces.astype(np.int64)


def _draw(figure: Figure, pose: dict[str, np.ndarray], n_drawn: int,
          rng: np.random.Generator) -> Sample:
    pos, per_bone = _posed_bones(figure, pose)
    ref = reference_figure()
    areas = np.array([np.pi * L * (r0 + r1) * 0.5 * (sx + sy) + 2 * np.pi * (r0 ** 2 + r1 ** 2)
                      for (_, _, _, L, r0, r1, sx, sy) in per_bone])
    counts = rng.multinomial(n_drawn, areas / areas.sum())
    pts, nrms, canon = [], [], []
    for b, (ia, ib, frame, length, r0, r1, sx, sy) in enumerate(per_bone):
        local, local_n, labels = _capsule_points(counts[b], rng, length, r0, r1, sx, sy)
        axis, e1, e2 = frame
        basis = np.stack([e1, e2, axis], 1)
        world = pos[ia] + local @ basis.T
        keep = np.ones(len(world), bool)
        for c, (ca, _, cframe, cl, cr0, cr1, csx, csy) in enumerate(per_bone):
            if c != b:
                keep &= _inside(world, pos[ca], cframe, cl, cr0, cr1, csx, csy) > 1.0
        ref_a, ref_b = ref.rest[ia], ref.rest[ib]
        (rr0, rr1), (rsx, rsy) = ref.radii[b], ref.shape[b]
        cpos = _local_to(_bone_frame(ref_a, ref_b), labels[keep], ref_a,
                         float(np.linalg.norm(ref_b - ref_a)), rr0, rr1, rsx, rsy)
        pts.append(world[keep])
        nrms.append(local_n[keep] @ basis.T)
        canon.append(cpos)
    pts, nrms, canon = (np.concatenate(x) for x in (pts, nrms, canon))
    pick = rng.permutation(len(pts))
    return Sample(pts[pick], nrms[pick], canon[pick], np.zeros(len(pick), bool))


def add_object(sample: Sample, rng: np.random.Generator, n: int) -> Sample:
    """A box held near the figure or lying beside it (a topology change: human + object)."""
    size = rng.uniform(0.08, 0.35, 3)
    lo, hi = sample.points.min(0), sample.points.max(0)
    centre = rng.uniform(lo, hi)
    face = rng.integers(0, 3, n)
    sign = rng.choice([-1.0, 1.0], n)
    p = rng.uniform(-0.5, 0.5, (n, 3)) * size
    p[np.arange(n), face] = sign * 0.5 * size[face]
    normal = np.zeros((n, 3))
    normal[np.arange(n), face] = sign
    r = rotation(2, rng.uniform(0, 2 * np.pi))
    box = p @ r.T + centre
    # The figure's points inside the box are dropped; the box's points inside the figure are
    # kept (a simplification: hidden parts of the box are not removed).
    local = (sample.points - centre) @ r
    outside = np.any(np.abs(local) > 0.5 * size, axis=1)
    return Sample(np.concatenate([sample.points[outside], box]),
                  np.concatenate([sample.normals[outside], normal @ r.T]),
                  np.concatenate([sample.canonical[outside], np.tile(OBJECT_EMBEDDING, (n, 1))]),
                  np.concatenate([sample.is_object[outside], np.ones(n, bool)]))


def keep_points(sample: Sample, keep: np.ndarray) -> Sample:
    return Sample(sample.points[keep], sample.normals[keep], sample.canonical[keep],
                  sample.is_object[keep])


def plane_cut(sample: Sample, rng: np.random.Generator) -> Sample:
    """A partial shape: everything on one side of a random plane, 55–90% of the points kept."""
    return keep_points(sample, plane_side(sample.points, rng))


def plane_side(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Which points lie on one side of a random plane placed to keep 55–90% of them."""
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    h = points @ d
    return h <= np.quantile(h, rng.uniform(0.55, 0.9))


def depth_view(sample: Sample, rng: np.random.Generator) -> Sample:
    """What one depth camera sees: points facing it and not hidden (hidden point removal)."""
    centre = sample.points.mean(0)
    extent = np.linalg.norm(sample.points.max(0) - sample.points.min(0))
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(-0.2, 0.5)
    view = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
    cam = centre + view * extent * rng.uniform(1.2, 2.5)
    facing = sample.normals @ view > 0.05  # normals pointing back at the camera
    visible = hidden_point_removal(sample.points, cam)
    return keep_points(sample, widened(sample.points, visible, facing))
