"""The generic head's meshes: geometry, control mesh, eyes, UVs, landmarks, regions, parts.

The geometry mesh samples the star-shaped surface of :mod:`.shape` on a grid of
directions (azimuth φ around the vertical axis, φ = 0 facing +Z; polar angle θ from the
crown down to the neck cut), denser toward the face and densest (evenly spaced rows)
from the nose tip to below the lips, where the nostrils and the lip line are; closed by
a fan at the crown and a flat disc at the neck. The UV layout is the grid itself: u runs
with φ (the seam at the back of the head, φ = ±π), v with θ (crown at the top of the
image), both warped the same way as the sampling, so the face gets most texels. The
control mesh samples the same surface on a coarse grid with the same warps, refined
(each selected triangle split in four, its neighbours in two) where the skin stands far
off it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from ..landmarks import LANDMARKS
from ..rig import attach
from .shape import CENTRE, EYE_RADIUS, MOUTH_Y, NECK_CUT_Y, HeadShape, _direction, eye_centre

Array = NDArray[np.float64]
MM = 1e-3

#: Polar angle of the last ring before the neck cut (the cut itself closes the mesh).
THETA_MAX = np.radians(168.0)
IRIS_ANGLE = np.radians(30.0)
#: Polar angles (radians) where the rows are finer: from the nose tip to below the lips,
#: and across the eye openings (their lid margins), and each band's row spacing as a
#: fraction of the ``fine_step`` asked for.
FINE_BANDS = (
    (np.radians(112.0), np.radians(133.0), 1.0),
    (np.radians(86.0), np.radians(101.0), 0.6),
)
PUPIL_ANGLE = np.radians(11.0)


def _warp(s: Array, *, density: float) -> Array:
    """Map s in [-1, 1] to [-1, 1], `density` times denser than average at s = 0."""
    a = 1.0 / density
    out: Array = a * s + (1.0 - a) * s**3
    return out


def _refine_rows(theta: Array, step: float) -> Array:
    """Resample rows so their spacing is at most ``step`` (times each band's factor) in
    :data:`FINE_BANDS`, growing smoothly (by a fifth of the distance) back to the
    original spacing outside them.

    The nose's underside (its nostrils), the lip line and the lid margins lie in the
    bands, where the face-centred warp alone is too coarse.
    """
    t = np.linspace(theta[0], theta[-1], 20_001)
    spacing = np.interp(t, 0.5 * (theta[1:] + theta[:-1]), np.diff(theta))
    for lo, hi, factor in FINE_BANDS:
        outside = np.maximum(lo - t, 0.0) + np.maximum(t - hi, 0.0)
        spacing = np.minimum(spacing, factor * step + 0.2 * outside)
    # Rows at equal steps of the integral of 1 / spacing: spacing where asked.
    cdf = np.concatenate([[0.0], np.cumsum(np.diff(t) / (0.5 * (spacing[1:] + spacing[:-1])))])
    n = round(float(cdf[-1]))
    out: Array = np.interp(np.linspace(0.0, cdf[-1], n + 1), cdf, t)
    return out


def _grid(
    n_phi: int,
    n_theta: int,
    *,
    phi_extra: Array | None = None,
    theta_extra: Array | None = None,
    fine_step: float = 0.0,
) -> tuple[Array, Array, Array, Array]:
    """Directions of a (rows, cols) grid, its (φ, θ) and its UVs.

    ``phi_extra`` and ``theta_extra`` add columns and rows (radians) where a coarse
    grid must follow small features (the control mesh's ears). ``fine_step``
    (radians) is the row spacing in :data:`FINE_BANDS`.
    """
    su = np.linspace(-1.0, 1.0, n_phi + 1)
    phi = np.pi * _warp(su, density=3.0)
    # θ: the face band (brows to chin, θ ≈ 60°..130°) gets the most rows.
    sv = np.linspace(-1.0, 1.0, n_theta)
    top = np.radians(3.0)
    mid, half = 0.5 * (top + THETA_MAX), 0.5 * (THETA_MAX - top)
    theta = mid + half * _warp(sv, density=2.2)
    if phi_extra is not None:
        phi = np.unique(np.concatenate([phi, phi_extra]))
        su = np.linspace(-1.0, 1.0, len(phi))
    if theta_extra is not None:
        theta = np.unique(np.concatenate([theta, theta_extra]))
        sv = np.linspace(-1.0, 1.0, len(theta))
    if fine_step:
        theta = _refine_rows(theta, fine_step)
        sv = np.linspace(-1.0, 1.0, len(theta))
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(th) * np.sin(ph), np.cos(th), np.sin(th) * np.cos(ph)], axis=-1)
    uu, vv = np.meshgrid((su + 1) / 2, (sv + 1) / 2, indexing="xy")
    uv = np.stack([uu, vv * 0.94 + 0.03], axis=-1)
    return d, th, ph, uv


@dataclass(frozen=True)
class Landmark:
    """A point on the geometry mesh: a triangle and barycentric weights."""

    name: str
    triangle: int
    weights: tuple[float, float, float]
    position: tuple[float, float, float]


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh with UVs (metres)."""

    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]
    normals: NDArray[np.float32]
    uvs: NDArray[np.float32]

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])


@dataclass(frozen=True)
class GenericHead:
    """The project's generic head, every part of it in metres.

    Attributes
    ----------
    geometry : SurfaceMesh
        The skin, closed, with UVs.
    control_vertices : (K, 3) float32, control_faces : (M, 3) uint32
        The coarse control mesh of §2.3.
    eyes : dict[str, SurfaceMesh]
        ``{side}_sclera``, ``{side}_iris``, ``{side}_pupil`` for side in right, left.
    landmarks : dict[str, Landmark]
    regions : (T,) uint8
        Texture region of each geometry triangle: index into :data:`REGIONS`.
    boundary : (T,) bool
        Triangles next to a triangle of another region.
    parts : dict[str, (n,) uint32]
        Named vertex groups of the geometry mesh.
    seam : (n, 2) uint32
        Pairs of geometry vertices at the same position on the UV seam.
    pupils : dict[str, (3,) tuple]
        The pupil of each eye (``right``, ``left``): the front of its eyeball. The
        ``*_pupil`` landmarks are the skin points just behind them.
    slit : (n, 2) uint32
        The mouth: pairs (upper lip's vertex, lower lip's copy) along the line where the
        lips meet. The pairs coincide on the generic head (the mouth is closed); moving
        the lower copies (part ``mouth_lower``) apart opens it.
    mouth : dict[str, SurfaceMesh]
        The mouth interior behind the lips, ``mouth_teeth`` and ``mouth_cavity``: hidden
        while the mouth is closed, seen through it when it opens.
    """

    geometry: SurfaceMesh
    control_vertices: NDArray[np.float32]
    control_faces: NDArray[np.uint32]
    eyes: dict[str, SurfaceMesh]
    landmarks: dict[str, Landmark]
    regions: NDArray[np.uint8]
    boundary: NDArray[np.bool_]
    parts: dict[str, NDArray[np.uint32]] = field(default_factory=dict)
    seam: NDArray[np.uint32] = field(default_factory=lambda: np.zeros((0, 2), np.uint32))
    pupils: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    slit: NDArray[np.uint32] = field(default_factory=lambda: np.zeros((0, 2), np.uint32))
    mouth: dict[str, SurfaceMesh] = field(default_factory=dict)

    def landmark_points(self) -> Array:
        """(14, 3) float64 landmark positions, in :data:`facesdk.LANDMARKS` order."""
        return np.array([self.landmarks[n].position for n in LANDMARKS], dtype=np.float64)


#: The five texture regions of §2.5, one per photo.
REGIONS = ("front", "forehead", "chin", "right", "left")
#: Height of the brows' upper edge above the pupils (mm): about 11 mm above the inner
#: brow ends, which sit 22 mm above the pupils.
BROW_TOP_MM = 33.0


def _surface(
    shape: HeadShape,
    n_phi: int,
    n_theta: int,
    *,
    phi_extra: Array | None = None,
    theta_extra: Array | None = None,
    fine_step: float = 0.0,
) -> tuple[Array, NDArray[np.int64], Array, NDArray[np.int64]]:
    """Vertices (mm), faces, UVs and the seam of a sampled surface with its two caps."""
    d, _, _, uv = _grid(
        n_phi, n_theta, phi_extra=phi_extra, theta_extra=theta_extra, fine_step=fine_step
    )
    rows, cols = d.shape[:2]
    p = shape.points(d.reshape(-1, 3)).reshape(rows, cols, 3)
    verts = [p.reshape(-1, 3)]
    uvs = [uv.reshape(-1, 2)]
    idx = np.arange(rows * cols).reshape(rows, cols)
    faces = []
    a, b = idx[:-1, :-1], idx[:-1, 1:]
    c, e = idx[1:, :-1], idx[1:, 1:]
    # Counter-clockwise seen from outside: θ grows downward, φ grows toward +X.
    faces.append(np.stack([a, c, b], -1).reshape(-1, 3))
    faces.append(np.stack([b, c, e], -1).reshape(-1, 3))
    # Crown: a fan to one vertex on the axis.
    crown = shape.points(np.array([[0.0, 1.0, 0.0]]))
    top = rows * cols
    verts.append(crown)
    uvs.append(np.array([[0.5, 0.0]]))
    faces.append(np.stack([np.full(cols - 1, top), idx[0, :-1], idx[0, 1:]], -1)[:, [0, 1, 2]])
    # Neck: the lowest rows already lie on the cut plane (the radius is clipped to it);
    # a fan to a centre point closes the disc.
    last = p[-1]
    centre = np.array([[CENTRE[0], NECK_CUT_Y, float(np.mean(last[:-1, 2]))]])
    bottom = top + 1
    verts.append(centre)
    uvs.append(np.array([[0.5, 1.0]]))
    faces.append(np.stack([idx[-1, 1:], idx[-1, :-1], np.full(cols - 1, bottom)], -1))
    seam = np.stack([idx[:, 0], idx[:, -1]], -1)
    return (
        np.concatenate(verts),
        np.concatenate(faces).astype(np.int64),
        np.concatenate(uvs),
        seam.astype(np.int64),
    )


def vertex_normals(
    v: NDArray[np.floating], f: NDArray[np.integer], seam: NDArray[np.integer]
) -> Array:
    """Unit vertex normals (area-weighted face normals), equal on both sides of the seam."""
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    acc = np.zeros_like(v)
    for k in range(3):
        np.add.at(acc, f[:, k], fn)
    # Seam copies share one normal so the shading has no crease there.
    both = acc[seam[:, 0]] + acc[seam[:, 1]]
    acc[seam[:, 0]] = both
    acc[seam[:, 1]] = both
    out: Array = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    return out


def _closest_on_mesh(
    v: Array, f: NDArray[np.int64], q: Array
) -> tuple[int, tuple[float, float, float], Array]:
    """Closest point of the mesh to q: triangle, barycentric weights, point."""
    cen = v[f].mean(axis=1)
    near = np.argsort(np.linalg.norm(cen - q, axis=1))[:64]
    best: tuple[float, int, tuple[float, float, float], Array] = (np.inf, -1, (1.0, 0.0, 0.0), q)
    for t in near:
        a, b, c = v[f[t]]
        # Project onto the plane, then clamp to the triangle via a few edge projections.
        ab, ac = b - a, c - a
        m = np.array([[ab @ ab, ab @ ac], [ab @ ac, ac @ ac]])
        rhs = np.array([ab @ (q - a), ac @ (q - a)])
        s, u = np.linalg.solve(m, rhs)
        w = np.array([1 - s - u, s, u])
        if (w < 0).any():
            w = np.clip(w, 0, None)
            w /= w.sum()
        pt = w[0] * a + w[1] * b + w[2] * c
        dist = float(np.linalg.norm(pt - q))
        if dist < best[0]:
            best = (dist, int(t), (float(w[0]), float(w[1]), float(w[2])), pt)
    return best[1], best[2], best[3]


def _skin_behind(shape: HeadShape, p: Array) -> Array:
    """The surface point with the x and y of p, on the front of the head."""
    q = p.copy()
    for _ in range(8):
        d = (q - CENTRE) / np.linalg.norm(q - CENTRE)
        s = shape.points(d[None])[0]
        q = np.array([p[0], p[1], s[2]])
    out: Array = q
    return out


def _eye(centre: Array, side: str) -> dict[str, SurfaceMesh]:
    """Sclera, iris and pupil of one eyeball (mm in, metres out), looking along +Z."""
    n_t, n_p = 24, 48
    theta = np.linspace(0.0, np.pi, n_t + 1)  # 0 at the front pole
    phi = np.linspace(0.0, 2 * np.pi, n_p + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    v = centre + EYE_RADIUS * d
    idx = np.arange((n_t + 1) * (n_p + 1)).reshape(n_t + 1, n_p + 1)
    a, b, c, e = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    # Counter-clockwise seen from outside.
    faces = np.concatenate(
        [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, e], -1).reshape(-1, 3)]
    )
    flat = v.reshape(-1, 3)
    normals = d.reshape(-1, 3)
    uv = np.stack([ph / (2 * np.pi), th / np.pi], -1).reshape(-1, 2)
    # Drop the degenerate triangles at the two poles.
    area = np.linalg.norm(
        np.cross(flat[faces[:, 1]] - flat[faces[:, 0]], flat[faces[:, 2]] - flat[faces[:, 0]]),
        axis=1,
    )
    faces = faces[area > 1e-9]
    polar = np.arccos(np.clip(normals[faces].mean(axis=1) @ np.array([0.0, 0.0, 1.0]), -1, 1))
    out = {}
    for part, lo, hi in (
        ("pupil", 0.0, PUPIL_ANGLE),
        ("iris", PUPIL_ANGLE, IRIS_ANGLE),
        ("sclera", IRIS_ANGLE, np.pi + 1),
    ):
        sel = faces[(polar >= lo) & (polar < hi)]
        used, remap = np.unique(sel, return_inverse=True)
        out[f"{side}_{part}"] = SurfaceMesh(
            (flat[used] * MM).astype(np.float32),
            remap.reshape(-1, 3).astype(np.uint32),
            normals[used].astype(np.float32),
            uv[used].astype(np.float32),
        )
    return out


def _refine(
    shape: HeadShape, cv: Array, cf: NDArray[np.int64], selected: NDArray[np.bool_]
) -> tuple[Array, NDArray[np.int64]]:
    """Split the selected control triangles 1→4, new nodes on the surface; neighbours
    with one split edge are halved (1→2) so the mesh stays conforming."""
    edge_mid: dict[tuple[int, int], int] = {}
    verts = list(cv)

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in edge_mid:
            m = 0.5 * (verts[a] + verts[b])
            d = (m - CENTRE) / np.linalg.norm(m - CENTRE)
            verts.append(shape.points(d[None])[0])
            edge_mid[key] = len(verts) - 1
        return edge_mid[key]

    split = selected.copy()
    # Closure: a triangle with two or three split edges is split whole.
    while True:
        edges = {
            tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) for t in cf[split] for i in range(3)
        }
        count = np.array(
            [
                sum(tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) in edges for i in range(3))
                for t in cf
            ]
        )
        grow = ~split & (count >= 2)
        if not grow.any():
            break
        split |= grow
    out = []
    for t, whole in zip(cf, split, strict=True):
        a, b, c = (int(x) for x in t)
        if whole:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            out += [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
            continue
        cut = [i for i in range(3) if tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) in edges]
        if not cut:
            out.append([a, b, c])
            continue
        i = cut[0]
        p, q, r = int(t[i]), int(t[(i + 1) % 3]), int(t[(i + 2) % 3])
        m = mid(p, q)
        out += [[p, m, r], [m, q, r]]
    return np.array(verts), np.array(out, dtype=np.int64)


def _regions(v: Array, f: NDArray[np.int64]) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    cen = v[f].mean(axis=1)
    d = cen - CENTRE
    azimuth = np.degrees(np.arctan2(d[:, 0], d[:, 2]))
    y = cen[:, 1]
    region = np.where(azimuth < 0, 3, 4).astype(np.uint8)  # right, left
    frontal = np.abs(azimuth) < 42.0
    # The front photo keeps the brows, the face's strongest detail: the front/forehead
    # border runs across the forehead 12 mm above them, where the skin is plain and
    # both photos see it well.
    region[frontal & (y >= BROW_TOP_MM + 12.0)] = 1  # forehead (and the front of the scalp)
    region[(np.abs(azimuth) < 55.0) & (y >= 60.0)] = 1
    region[frontal & (y < BROW_TOP_MM + 12.0) & (y >= -84.0)] = 0  # front
    region[(np.abs(azimuth) < 60.0) & (y < -84.0) & (y > -150.0)] = 2  # chin
    # Boundary: a triangle sharing an edge with a triangle of another region.
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    owner = np.tile(np.arange(len(f)), 3)
    key = np.sort(edges, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, owner = key[order], owner[order]
    same = np.all(key[1:] == key[:-1], axis=1)
    t1, t2 = owner[:-1][same], owner[1:][same]
    differ = region[t1] != region[t2]
    boundary = np.zeros(len(f), bool)
    boundary[t1[differ]] = True
    boundary[t2[differ]] = True
    return region, boundary


def _lid_movers(shape: HeadShape, v: Array) -> Array:
    """How far (mm) each vertex moves when both eyes shut: nonzero in the openings."""
    out = np.zeros(len(v))
    eyes = (np.abs(np.abs(v[:, 0]) - 31.0) < 20.0) & (np.abs(v[:, 1]) < 16.0) & (v[:, 2] > -40.0)
    d = _direction(v[eyes])
    out[eyes] = np.linalg.norm(shape.points(d, closure=(1.0, 1.0)) - shape.points(d), axis=1)
    return out


def _parts(shape: HeadShape, v: Array) -> dict[str, NDArray[np.uint32]]:
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    front = z > -40.0
    # The upper lids hold every vertex that closing the eyes moves.
    closing = _lid_movers(shape, v) > 0.0
    groups: dict[str, NDArray[np.bool_]] = {}
    for side, sx in (("right", -1.0), ("left", 1.0)):
        lx = sx * x
        groups[f"brow_{side}"] = front & (lx > 8) & (lx < 48) & (y > 14) & (y < 34)
        groups[f"upper_eyelid_{side}"] = front & (
            (closing & (lx > 0)) | ((np.hypot((lx - 31.5) / 16, (y - 4) / 8) < 1) & (y >= 0))
        )
        groups[f"lower_eyelid_{side}"] = (
            front & ~closing & (np.hypot((lx - 31.5) / 16, (y + 4) / 7) < 1) & (y < 0)
        )
        groups[f"mouth_corner_{side}"] = front & (np.hypot((lx - 25) / 7, (y + 71) / 7) < 1)
        groups[f"cheek_{side}"] = front & (np.hypot((lx - 42) / 16, (y + 35) / 18) < 1)
        groups[f"nose_wing_{side}"] = front & (np.hypot((lx - 16) / 6, (y + 43) / 6) < 1)
    groups["upper_lip"] = front & (np.abs(x) < 24) & (y <= -56) & (y > -71)
    groups["lower_lip"] = front & (np.abs(x) < 22) & (y <= -71) & (y > -86)
    groups["jaw"] = (y < -70) & (y > -130) & (z > -90)
    return {k: np.flatnonzero(m).astype(np.uint32) for k, m in groups.items()}


#: Half-width of the mouth opening (mm): the slit stops short of the lip corners (25 mm).
MOUTH_HALF_WIDTH = 21.0
#: Depth of the teeth and of the back of the mouth behind the lips' surface (mm), and
#: how far above and below the mouth line each reaches (mm).
TEETH_DEPTH, TEETH_REACH = 3.5, (8.0, 12.0)
CAVITY_DEPTH, CAVITY_REACH = 12.0, (18.0, 24.0)


def _mouth_slit(
    v: Array, f: NDArray[np.int64], uv: Array, rows: int, cols: int, phi: Array
) -> tuple[Array, NDArray[np.int64], Array, NDArray[np.int64], int, tuple[int, int]]:
    """Cut the skin along the grid row nearest the mouth line, between the corners: the
    row's inner vertices get copies that the triangles below (the lower lip) use.

    Returns the vertices, faces and UVs with the copies appended, the (upper, lower)
    pairs, the row and the slit's column range."""
    grid = v[: rows * cols].reshape(rows, cols, 3)
    mid = int(np.argmin(np.abs(phi)))
    front_rows = np.flatnonzero(grid[:, mid, 2] > 0)
    row = int(front_rows[np.argmin(np.abs(grid[front_rows, mid, 1] - MOUTH_Y))])
    inside = np.flatnonzero((np.abs(grid[row, :, 0]) < MOUTH_HALF_WIDTH) & (grid[row, :, 2] > 0))
    c0, c1 = int(inside.min()), int(inside.max())
    upper = row * cols + np.arange(c0 + 1, c1)  # the ends stay shared: closed corners
    lower = len(v) + np.arange(len(upper))
    remap = np.arange(len(v) + len(upper))
    remap[upper] = lower
    below = np.isin(f, row * cols + cols + np.arange(c0, c1 + 1)).any(axis=1)
    f = f.copy()
    f[below] = remap[f[below]]
    v = np.concatenate([v, v[upper]])
    uv = np.concatenate([uv, uv[upper]])
    return v, f, uv, np.stack([upper, lower], -1), row, (c0, c1)


def _mouth_interior(grid: Array, row: int, cols: tuple[int, int]) -> dict[str, SurfaceMesh]:
    """Teeth and the back of the mouth: patches of the skin's own grid around the
    slit, moved inward along the rays from the shape's centre (so they stay inside the
    skin, star-shaped like it), the teeth just behind the lips, the cavity deeper."""
    out = {}
    c0, c1 = cols
    for name, depth, reach, widen in (
        ("mouth_teeth", TEETH_DEPTH, TEETH_REACH, 0),
        ("mouth_cavity", CAVITY_DEPTH, CAVITY_REACH, 10),
    ):
        dy = grid[:, (c0 + c1) // 2, 1] - grid[row, (c0 + c1) // 2, 1]
        up, down = reach
        rs = np.flatnonzero((dy <= up) & (dy >= -down) & (grid[:, (c0 + c1) // 2, 2] > 0))
        r0, r1 = int(rs.min()), int(rs.max())
        patch = grid[r0 : r1 + 1, c0 - widen : c1 + 1 + widen]
        ray = patch - CENTRE
        length = np.linalg.norm(ray, axis=-1, keepdims=True)
        pts = CENTRE + ray * (1.0 - depth / length)
        n_r, n_c = pts.shape[:2]
        idx = np.arange(n_r * n_c).reshape(n_r, n_c)
        a, b, c, e = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        faces = np.concatenate(
            [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, e], -1).reshape(-1, 3)]
        )
        flat = pts.reshape(-1, 3)
        normals = vertex_normals(flat, faces, np.zeros((0, 2), np.int64))
        out[name] = SurfaceMesh(
            (flat * MM).astype(np.float32),
            faces.astype(np.uint32),
            normals.astype(np.float32),
            np.zeros((len(flat), 2), np.float32),
        )
    return out


def build_head(*, detail: str = "default") -> GenericHead:
    """Generate the generic head. ``detail``: ``"default"`` (about 30k vertices) or
    ``"high"`` (about 98k)."""
    n_phi, n_theta, fine = {"default": (180, 110, 0.6), "high": (400, 180, 0.42)}[detail]
    shape = HeadShape()
    v, f, uv, seam = _surface(shape, n_phi, n_theta, fine_step=np.radians(fine))
    directions, _, phi, _ = _grid(n_phi, n_theta, fine_step=np.radians(fine))
    rows, cols = directions.shape[:2]
    grid = v[: rows * cols].reshape(rows, cols, 3).copy()
    v, f, uv, slit, mouth_row, mouth_cols = _mouth_slit(v, f, uv, rows, cols, phi[0])
    normals = vertex_normals(v, f, np.concatenate([seam, slit]))
    landmarks = {}
    for name in LANDMARKS:
        target = np.array(shape.landmark_targets[shape.landmark_names.index(name)])
        if name.endswith("_pupil"):
            # The skin straight behind the pupil (the pupil itself is on the eyeball).
            target = _skin_behind(shape, target)
        t, w, pt = _closest_on_mesh(v, f, target)
        landmarks[name] = Landmark(name, t, w, tuple(float(c) * MM for c in pt))  # type: ignore[arg-type]
    eyes: dict[str, SurfaceMesh] = {}
    pupils: dict[str, tuple[float, float, float]] = {}
    for side, sx in (("right", -1.0), ("left", 1.0)):
        pupil = np.array(shape.landmark_targets[shape.landmark_names.index(f"{side}_pupil")])
        centre = eye_centre(side)
        del sx
        eyes.update(_eye(centre, side))
        pupils[side] = (float(pupil[0]) * MM, float(pupil[1]) * MM, float(pupil[2]) * MM)
    regions, boundary = _regions(v, f)
    cv, cf, _, cseam = _surface(shape, 20, 12)
    # The control mesh needs no UVs: weld its seam, so its node normals see both sides.
    remap = np.arange(len(cv))
    remap[cseam[:, 1]] = cseam[:, 0]
    keep = np.setdiff1d(np.arange(len(cv)), cseam[:, 1])
    new_index = np.full(len(cv), -1)
    new_index[keep] = np.arange(len(keep))
    cf = new_index[remap[cf]]
    cv = cv[keep]
    # Denser where the skin stands far off the coarse control surface (the ears, the
    # nose, the lips): split the control triangles that carry nodes more than 8 mm off.
    att = attach(v * MM, (CENTRE + (cv - CENTRE) * 1.002) * MM, cf)
    selected = np.zeros(len(cf), bool)
    selected[np.unique(att.triangle[np.abs(att.distance) > 8.0 * MM])] = True
    cv, cf = _refine(shape, cv, cf, selected)
    # The control mesh sits a hair outside the skin so every node reaches it from below.
    control = CENTRE + (cv - CENTRE) * 1.002
    return GenericHead(
        geometry=SurfaceMesh(
            (v * MM).astype(np.float32),
            f.astype(np.uint32),
            normals.astype(np.float32),
            uv.astype(np.float32),
        ),
        control_vertices=(control * MM).astype(np.float32),
        control_faces=cf.astype(np.uint32),
        eyes=eyes,
        landmarks=landmarks,
        regions=regions,
        boundary=boundary,
        parts={
            **_parts(shape, v),
            "mouth_upper": slit[:, 0].astype(np.uint32),
            "mouth_lower": slit[:, 1].astype(np.uint32),
        },
        seam=seam.astype(np.uint32),
        pupils=pupils,
        slit=slit.astype(np.uint32),
        mouth=_mouth_interior(grid, mouth_row, mouth_cols),
    )


def eyelid_closure(
    head: GenericHead, amount: float, *, sides: tuple[str, ...] = ("right", "left")
) -> NDArray[np.float32]:
    """The skin's vertices with the eyelids of ``sides`` closed by ``amount``.

    Parameters
    ----------
    head : GenericHead
    amount : float
        0 open (the vertices unchanged), 1 shut: the upper lid comes down to the lower
        lid's margin and covers the whole eyeball.
    sides : tuple of str
        Which eyes close: ``"right"``, ``"left"`` or both.

    Returns
    -------
    (L, 3) float32
        Geometry vertices (metres); only the ``upper_eyelid_*`` parts move, along their
        rays from the shape's centre, so the skin stays free of self-intersections.
    """
    if not 0.0 <= amount <= 1.0:
        raise ValueError(f"amount must be in [0, 1], got {amount!r}")
    unknown = set(sides) - {"right", "left"}
    if unknown:
        raise ValueError(f"sides must be 'right' and/or 'left', got {sorted(unknown)}")
    closure = (
        float(amount) if "right" in sides else 0.0,
        float(amount) if "left" in sides else 0.0,
    )
    out: NDArray[np.float32] = head.geometry.vertices.copy()
    idx = np.concatenate([head.parts[f"upper_eyelid_{s}"] for s in sides]).astype(np.int64)
    if amount == 0.0 or idx.size == 0:
        return out
    shape = _shape()
    v = out[idx].astype(np.float64) / MM
    d = _direction(v)
    moved = shape.points(d, closure=closure) - shape.points(d)
    out[idx] += (moved * MM).astype(np.float32)
    return out


@lru_cache(maxsize=1)
def _shape() -> HeadShape:
    return HeadShape()
