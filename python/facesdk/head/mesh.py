"""The generic head's meshes: geometry, control mesh, eyes, UVs, landmarks, regions, parts.

The geometry mesh samples the star-shaped surface of :mod:`.shape` on a grid of
directions (azimuth φ around the vertical axis, φ = 0 facing +Z; polar angle θ from the
crown down to the neck cut), denser toward the face and densest (evenly spaced rows)
from the nose tip to below the lips, where the nostrils and the lip line are; closed by
a fan at the crown and a flat disc at the neck. The UV layout is the grid itself: u runs
with φ (the seam at the back of the head, φ = ±π), v with θ (crown at the top of the
image), both warped the same way as the sampling, so the face gets most texels. The
control mesh is a subset of the same grid: about 2.6 mm apart where the face moves,
sparser toward the back, cut along the mouth like the skin.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from ..landmarks import LANDMARKS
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
        The mouth interior behind the lips: ``mouth_teeth_upper`` (with the skull),
        ``mouth_teeth_lower`` (with the jaw), ``mouth_cavity`` and ``mouth_tongue``;
        hidden while the mouth is closed, seen through it when it opens.
    control_cut : (n, 2) uint32
        The control mesh's mouth: pairs (upper node, lower copy) at the same position.
    control_sides : (M,) uint8, node_sides : (L,) uint8
        Side of the mouth's cut of each control triangle and geometry node (1 upper
        lip, 2 lower lip, 0 neither): :func:`facesdk.attach` keeps each lip on its own
        side's triangles, so the lips part when the lower triangles move.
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
    control_cut: NDArray[np.uint32] = field(default_factory=lambda: np.zeros((0, 2), np.uint32))
    control_sides: NDArray[np.uint8] = field(default_factory=lambda: np.zeros(0, np.uint8))
    node_sides: NDArray[np.uint8] = field(default_factory=lambda: np.zeros(0, np.uint8))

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
    d, _, phi, uv = _grid(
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
    # Counter-clockwise seen from outside: θ grows downward, φ grows toward +X. Each
    # quad is split along the diagonal that its mirror image across the midline (φ = 0)
    # is split along mirrored, so the skin's triangulation is mirror-symmetric and so
    # is everything computed over its edges (the expressions' smoothing).
    mirrored = (phi[:-1, :-1] >= 0.0)[..., None]
    first = np.where(mirrored, np.stack([a, c, e], -1), np.stack([a, c, b], -1))
    second = np.where(mirrored, np.stack([a, e, b], -1), np.stack([b, c, e], -1))
    faces.append(first.reshape(-1, 3))
    faces.append(second.reshape(-1, 3))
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
    # Each vertex's sum over its triangles, one component at a time (bincount is much
    # faster than an unbuffered add).
    corners = f.ravel()
    spread = np.repeat(fn, 3, axis=0)
    acc = np.stack(
        [np.bincount(corners, weights=spread[:, c], minlength=len(v)) for c in range(3)],
        axis=1,
    )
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


#: Control-mesh spacing (mm): around the eyes (the lids close over the eyeballs), around
#: the mouth, elsewhere where the face moves, and at the back of the head.
CONTROL_EYE_MM, CONTROL_MOUTH_MM, CONTROL_FACE_MM, CONTROL_BACK_MM = 0.5, 1.8, 2.6, 14.0
CONTROL_EAR_MM = 2.0
#: The part of the head where the face moves: azimuth (degrees) and height (mm).
CONTROL_FACE_PHI = 50.0
CONTROL_FACE_Y = (-108.0, 45.0)


def _control_spacing(p: Array) -> Array:
    """Control-node spacing (mm) wanted at skin points p (n, 3) of the generic head."""
    x, y = p[:, 0], p[:, 1]
    phi = np.degrees(np.abs(np.arctan2(x, p[:, 2] - CENTRE[2])))
    ramp = np.clip((phi - CONTROL_FACE_PHI) / (180.0 - CONTROL_FACE_PHI), 0.0, 1.0)
    lo, hi = CONTROL_FACE_Y
    outside = np.maximum(lo - y, 0.0) + np.maximum(y - hi, 0.0)
    out = CONTROL_FACE_MM + (CONTROL_BACK_MM - CONTROL_FACE_MM) * np.maximum(
        ramp, np.clip(outside / 40.0, 0.0, 1.0)
    )
    # Finer around the eyes and the mouth, blending out over half the region again,
    # and on the ears, whose folds stand far off a coarse control surface.
    eye = np.hypot((np.abs(x) - 31.5) / 20.0, y / 14.0)
    mouth = np.hypot(x / 32.0, (y - MOUTH_Y) / 14.0)
    ear = np.hypot((np.abs(x) - 68.0) / 14.0, (y + 22.0) / 38.0)
    front = p[:, 2] > -40.0
    for dist, fine, where in (
        (eye, CONTROL_EYE_MM, front),
        (mouth, CONTROL_MOUTH_MM, front),
        (ear, CONTROL_EAR_MM, np.abs(p[:, 2] + 85.0) < 30.0),
    ):
        blend = np.clip((dist - 1.0) / 0.5, 0.0, 1.0)
        out = np.where(where, np.minimum(out, fine + (out - fine) * blend), out)
    result: Array = out
    return result


def _pick(lengths: Array, spacing: Array, must: tuple[int, ...]) -> list[int]:
    """Indices along a polyline (cumulative ``lengths``) about ``spacing`` apart (its
    value at each index), always including index 0, the last and every one in
    ``must`` (a near one moves onto it, or it is added)."""
    chosen = [0]
    for i in range(1, len(lengths)):
        if lengths[i] - lengths[chosen[-1]] >= spacing[i]:
            chosen.append(i)
    last = len(lengths) - 1
    if chosen[-1] != last:
        if lengths[last] - lengths[chosen[-1]] < 0.5 * spacing[last]:
            chosen[-1] = last
        else:
            chosen.append(last)
    for m in must:
        near = int(np.argmin([abs(lengths[c] - lengths[m]) for c in chosen]))
        if chosen[near] != m:
            if near != 0 and abs(lengths[chosen[near]] - lengths[m]) < 0.5 * spacing[m]:
                chosen[near] = m
            else:
                chosen.append(m)
    return sorted(set(chosen))


def _strip(
    upper: NDArray[np.int64],
    up_cols: list[int],
    lower: NDArray[np.int64],
    low_cols: list[int],
    n_cols: int,
) -> list[list[int]]:
    """Triangles (counter-clockwise from outside) between two closed rows of nodes whose
    grid columns differ and mirror each other (column c and ``n_cols − 1 − c``, which
    is column 0 at the back). On the right half, from the back (column 0) to the
    front (``n_cols // 2``), both rows are walked by column, each step closed with the
    nearer next node; the left half is its mirror image, so that a symmetric face's
    control mesh is too (a strip walked all the way round turns every diagonal the
    same way, and mirrored shapes would deform differently)."""
    mid = n_cols // 2
    up = [(int(n), c) for n, c in zip(upper, up_cols, strict=True) if c <= mid]
    low = [(int(n), c) for n, c in zip(lower, low_cols, strict=True) if c <= mid]
    tris = []
    i = j = 0
    while i < len(up) - 1 or j < len(low) - 1:
        next_up = up[i + 1][1] if i + 1 < len(up) else n_cols
        next_low = low[j + 1][1] if j + 1 < len(low) else n_cols
        if next_up <= next_low:
            tris.append([up[i][0], low[j][0], up[i + 1][0]])
            i += 1
        else:
            tris.append([up[i][0], low[j][0], low[j + 1][0]])
            j += 1
    mirror: dict[int, int] = {}
    for nodes, cols in ((upper, up_cols), (lower, low_cols)):
        at = {c: int(n) for n, c in zip(nodes, cols, strict=True)}
        for n, c in zip(nodes, cols, strict=True):
            mirror[int(n)] = at[(n_cols - 1 - c) % (n_cols - 1)]
    # A mirrored triangle turns the other way round: two corners swap.
    return tris + [[mirror[a], mirror[c], mirror[b]] for a, b, c in tris]


@dataclass(frozen=True)
class ControlMesh:
    """The control mesh (mm) sampled from the skin's grid, cut along the mouth.

    ``cut`` holds (upper, lower) control nodes along the mouth line: the lower lip's
    triangles use the copies. ``triangle_sides`` and ``node_sides`` say which side of
    the cut each control triangle and geometry node is on (1 upper lip, 2 lower lip, 0
    neither), so each lip attaches to its own side's triangles.
    """

    vertices: Array
    faces: NDArray[np.int64]
    cut: NDArray[np.int64]
    triangle_sides: NDArray[np.uint8]
    node_sides: NDArray[np.uint8]


def _control_mesh(
    v: Array, shape: tuple[int, int], slit: NDArray[np.int64], row: int, cols: tuple[int, int]
) -> ControlMesh:
    """A control mesh on a subset of the skin's own grid (the crown, nodes on chosen
    rows, the neck centre): nodes about :func:`_control_spacing` apart along each row,
    so finest around the eyes and the mouth, sparser toward the back, each pair of
    rows joined by a strip of triangles. The mouth row and the slit's end columns are
    part of it, and it is cut along the slit as the skin is. Every control node is a
    skin vertex, so the control surface follows the skin's relief closely.
    """
    rows, n_cols = shape
    grid = v[: rows * n_cols].reshape(rows, n_cols, 3)
    mid = n_cols // 2
    c0, c1 = cols
    # Rows: down the front, as fine as the finest part of each row needs.
    front = grid[:, mid]
    seg = np.linalg.norm(np.diff(front, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    finest = np.array([_control_spacing(grid[r, : n_cols - 1]).min() for r in range(rows)])
    picked_rows = _pick(along, finest, (row,))
    # Columns of each row: along the row from the front (symmetric), at that row's own
    # spacing; column n_cols − 1 duplicates column 0 (the seam).
    row_cols: list[list[int]] = []
    for r in picked_rows:
        half = grid[r, mid::-1]
        seg = np.linalg.norm(np.diff(half, axis=0), axis=1)
        lengths = np.concatenate([[0.0], np.cumsum(seg)])
        must = (mid - c0,) if r == row else ()
        right = [mid - k for k in _pick(lengths, _control_spacing(half), must)]
        cs = sorted(set(right) | {n_cols - 1 - c for c in right} - {n_cols - 1})
        if len(cs) < 6:
            # A ring near the crown or the neck is tiny: six nodes still make it a ring.
            cs = sorted({round(k * (n_cols - 1) / 6) for k in range(6)} | {mid})
        row_cols.append(cs)
    ids: list[int] = []
    node_of: list[NDArray[np.int64]] = []
    for r, cs in zip(picked_rows, row_cols, strict=True):
        node_of.append(np.arange(len(ids), len(ids) + len(cs)))
        ids.extend(r * n_cols + c for c in cs)
    crown, neck = len(ids), len(ids) + 1
    ids.extend([rows * n_cols, rows * n_cols + 1])
    faces: list[list[int]] = []
    first, last = node_of[0], node_of[-1]
    for k in range(len(first)):
        faces.append([crown, int(first[k]), int(first[(k + 1) % len(first)])])
    for k in range(len(picked_rows) - 1):
        faces += _strip(node_of[k], row_cols[k], node_of[k + 1], row_cols[k + 1], n_cols)
    for k in range(len(last)):
        faces.append([int(last[(k + 1) % len(last)]), int(last[k]), neck])
    f = np.array(faces, np.int64)
    # The cut: the mouth row's nodes strictly between the slit's ends get copies, which
    # the triangles of the strip below use.
    rm = picked_rows.index(row)
    inner = np.array([n for n, c in zip(node_of[rm], row_cols[rm], strict=True) if c0 < c < c1])
    lower = len(ids) + np.arange(len(inner))
    remap = np.arange(len(ids) + len(inner))
    remap[inner] = lower
    # Every triangle of the strip below has a node of the next row down.
    below = np.isin(f, node_of[rm + 1]).any(axis=1) & np.isin(f, inner).any(axis=1)
    f[below] = remap[f[below]]
    ids.extend(int(ids[n]) for n in inner)
    above = np.isin(f, node_of[rm - 1]).any(axis=1) & np.isin(f, inner).any(axis=1)
    sides = np.zeros(len(f), np.uint8)
    sides[above] = 1
    sides[np.isin(f, lower).any(axis=1)] = 2
    # Geometry nodes of the rows between the neighbouring control rows, inside the
    # slit's columns, belong to the lip on their side of it.
    node_sides = np.zeros(len(v), np.uint8)
    r_up, r_down = picked_rows[rm - 1], picked_rows[rm + 1]
    cols_in = np.arange(c0 + 1, c1)
    up_rows = np.arange(r_up + 1, row + 1)
    down_rows = np.arange(row + 1, r_down)
    node_sides[(up_rows[:, None] * n_cols + cols_in[None]).ravel()] = 1
    node_sides[(down_rows[:, None] * n_cols + cols_in[None]).ravel()] = 2
    node_sides[slit[:, 0]] = 1
    node_sides[slit[:, 1]] = 2
    return ControlMesh(
        vertices=v[np.array(ids)],
        faces=f,
        cut=np.stack([inner, lower], -1),
        triangle_sides=sides,
        node_sides=node_sides,
    )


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


def _eye_grids(grid: Array) -> dict[str, NDArray[np.uint32]]:
    """The skin grid around each eye, for finding its lid margins on any face: the
    vertices of the grid columns and rows within two eyeball radii of the eye's centre,
    ``eye_grid_{side}`` (columns × rows, flattened, each column from top to bottom) and
    ``eye_grid_{side}_rows`` (the number of rows)."""
    cols = grid.shape[1]
    out = {}
    for side in ("right", "left"):
        c = eye_centre(side)
        row = int(np.argmin(np.abs(grid[:, cols // 2, 1] - c[1])))
        near_cols = np.flatnonzero(
            (np.abs(grid[row, :, 0] - c[0]) < 2.0 * EYE_RADIUS) & (grid[row, :, 2] > c[2])
        )
        near_rows = np.flatnonzero(
            np.abs(grid[:, int(near_cols.mean()), 1] - c[1]) < 1.6 * EYE_RADIUS
        )
        idx = near_rows[None, :] * cols + near_cols[:, None]
        out[f"eye_grid_{side}"] = idx.ravel().astype(np.uint32)
        out[f"eye_grid_{side}_rows"] = np.array([len(near_rows)], np.uint32)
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


#: The tongue: a lens between these depths behind the lips' surface (mm), across the
#: mouth between these heights below the mouth line (mm) and this half-width (mm).
TONGUE_DEPTH, TONGUE_REACH, TONGUE_HALF_WIDTH = (5.5, 10.0), (9.0, 17.0), 15.0


def _offset_patch(patch: Array, depth: Array | float) -> Array:
    """Points of a patch of the skin's grid moved inward by ``depth`` (mm) along their
    rays from the shape's centre: star-shaped like the skin, so surfaces at different
    depths never cross it or each other."""
    ray = patch - CENTRE
    length = np.linalg.norm(ray, axis=-1, keepdims=True)
    out: Array = CENTRE + ray * (1.0 - np.asarray(depth)[..., None] / length)
    return out


def _patch_mesh(pts: Array, *, flip: bool = False) -> SurfaceMesh:
    n_r, n_c = pts.shape[:2]
    idx = np.arange(n_r * n_c).reshape(n_r, n_c)
    a, b, c, e = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    faces = np.concatenate(
        [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, e], -1).reshape(-1, 3)]
    )
    if flip:
        faces = faces[:, ::-1]
    flat = pts.reshape(-1, 3)
    normals = vertex_normals(flat, faces, np.zeros((0, 2), np.int64))
    return SurfaceMesh(
        (flat * MM).astype(np.float32),
        faces.astype(np.uint32),
        normals.astype(np.float32),
        np.zeros((len(flat), 2), np.float32),
    )


def _mouth_interior(grid: Array, row: int, cols: tuple[int, int]) -> dict[str, SurfaceMesh]:
    """Teeth, the back of the mouth and the tongue: patches of the skin's own grid
    around the slit, moved inward along the rays from the shape's centre (so they stay
    inside the skin, star-shaped like it). The teeth sit just behind the lips, in two
    rows split at the mouth line (the lower ones go with the jaw); the cavity deeper;
    the tongue is a closed lens between them, below the mouth line."""
    out = {}
    c0, c1 = cols
    centre_col = (c0 + c1) // 2
    dy = grid[:, centre_col, 1] - grid[row, centre_col, 1]
    in_front = grid[:, centre_col, 2] > 0

    def rows_within(up: float, down: float) -> tuple[int, int]:
        rs = np.flatnonzero((dy <= up) & (dy >= -down) & in_front)
        return int(rs.min()), int(rs.max())

    r0, r1 = rows_within(*TEETH_REACH)
    teeth = _offset_patch(grid[r0 : r1 + 1, c0 : c1 + 1], TEETH_DEPTH)
    split = row - r0
    out["mouth_teeth_upper"] = _patch_mesh(teeth[: split + 1])
    out["mouth_teeth_lower"] = _patch_mesh(teeth[split + 1 :])
    r0, r1 = rows_within(*CAVITY_REACH)
    out["mouth_cavity"] = _patch_mesh(
        _offset_patch(grid[r0 : r1 + 1, c0 - 10 : c1 + 11], CAVITY_DEPTH)
    )
    # The tongue: top and bottom sheets of a lens over an elliptic footprint, meeting
    # at its rim.
    rs = np.flatnonzero((dy <= -TONGUE_REACH[0]) & (dy >= -TONGUE_REACH[1]) & in_front)
    t0, t1 = int(rs.min()), int(rs.max())
    x = grid[row, :, 0]
    cs = np.flatnonzero((np.abs(x) <= TONGUE_HALF_WIDTH) & (grid[row, :, 2] > 0))
    base = grid[t0 : t1 + 1, int(cs.min()) : int(cs.max()) + 1]
    n_r, n_c = base.shape[:2]
    u = np.linspace(-1.0, 1.0, n_c)[None, :]
    w = np.linspace(-1.0, 1.0, n_r)[:, None]
    bulge = np.sqrt(np.clip(1.0 - u**2, 0.0, 1.0) * np.clip(1.0 - w**2, 0.0, 1.0))
    mid, half = 0.5 * sum(TONGUE_DEPTH), 0.5 * (TONGUE_DEPTH[1] - TONGUE_DEPTH[0])
    top = _offset_patch(base, mid - half * bulge)
    bottom = _offset_patch(base, mid + half * bulge)
    sheet_top = _patch_mesh(top)
    sheet_bottom = _patch_mesh(bottom, flip=True)
    # Weld the rims: the border of both sheets is the same ring of points.
    n = n_r * n_c
    rim = np.zeros((n_r, n_c), bool)
    rim[[0, -1], :] = rim[:, [0, -1]] = True
    remap = np.arange(2 * n)
    remap[n:][rim.ravel()] = np.flatnonzero(rim.ravel())
    keep = np.concatenate([np.arange(n), n + np.flatnonzero(~rim.ravel())])
    new_index = np.full(2 * n, -1)
    new_index[keep] = np.arange(len(keep))
    faces = new_index[
        remap[np.concatenate([sheet_top.faces, sheet_bottom.faces.astype(np.int64) + n])]
    ]
    # A triangle with all three corners on the rim is in both sheets: drop both copies.
    on_rim = np.isin(faces, new_index[np.flatnonzero(rim.ravel())]).all(axis=1)
    faces = faces[~on_rim]
    verts = np.concatenate([top.reshape(-1, 3), bottom.reshape(-1, 3)])[keep]
    used = np.unique(faces)
    compact = np.full(len(verts), -1)
    compact[used] = np.arange(len(used))
    verts, faces = verts[used], compact[faces]
    normals = vertex_normals(verts, faces, np.zeros((0, 2), np.int64))
    out["mouth_tongue"] = SurfaceMesh(
        (verts * MM).astype(np.float32),
        faces.astype(np.uint32),
        normals.astype(np.float32),
        np.zeros((len(verts), 2), np.float32),
    )
    return out


#: Grid of each level of detail: columns, rows and the fine bands' row step (degrees).
DETAILS = {"phone": (120, 76, 0.85), "default": (180, 110, 0.6), "high": (400, 180, 0.42)}


def build_head(*, detail: str = "default") -> GenericHead:
    """Generate the generic head. ``detail``: ``"phone"`` (about 12k vertices, for
    real-time viewers on phones), ``"default"`` (about 30k vertices) or
    ``"high"`` (about 98k)."""
    n_phi, n_theta, fine = DETAILS[detail]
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
    control = _control_mesh(v, (rows, cols), slit, mouth_row, mouth_cols)
    return GenericHead(
        geometry=SurfaceMesh(
            (v * MM).astype(np.float32),
            f.astype(np.uint32),
            normals.astype(np.float32),
            uv.astype(np.float32),
        ),
        control_vertices=(control.vertices * MM).astype(np.float32),
        control_faces=control.faces.astype(np.uint32),
        control_cut=control.cut.astype(np.uint32),
        control_sides=control.triangle_sides,
        node_sides=control.node_sides,
        eyes=eyes,
        landmarks=landmarks,
        regions=regions,
        boundary=boundary,
        parts={
            **_parts(shape, v),
            **_eye_grids(grid),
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
