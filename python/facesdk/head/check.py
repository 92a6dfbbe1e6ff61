"""Mesh soundness counts for the generic head: open and non-manifold edges, and triangle
pairs that cross each other.

``facesdk head info`` reports these numbers, and the tests hold the generic head to
them (issue 3: "no self-intersections, manifold except where the anatomy says
otherwise"). Everything is plain numpy and deterministic.

The crossing test is exact up to floating point, in float64: two triangles count as
intersecting when an edge of one passes strictly through the inside of the other
(orientation predicates, the classic segment–triangle test), or, for coplanar
triangles, when their projections overlap with positive area. Touching without
crossing does not count. Candidate pairs come from a uniform grid over the triangles'
bounding boxes, so the cost grows with the number of triangles, not its square.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
Index = NDArray[np.int64]

__all__ = ["EdgeCounts", "edge_counts", "intersecting_pairs", "weld"]


@dataclass(frozen=True)
class EdgeCounts:
    """How the edges of a mesh are shared.

    Attributes
    ----------
    edges : int
        Distinct edges (unordered vertex pairs).
    boundary : int
        Edges used by one triangle only: the rim of a hole.
    non_manifold : int
        Edges used by more than two triangles.
    inconsistent : int
        Edges used by two triangles in the same direction: their orientations disagree.
    """

    edges: int
    boundary: int
    non_manifold: int
    inconsistent: int


def weld(vertices: ArrayLike, faces: ArrayLike, *, decimals: int = 9) -> tuple[Array, Index]:
    """Merge the vertices whose coordinates agree once rounded to ``decimals`` places.

    The generic head keeps two copies of each vertex on its UV seam, at the same
    position; welding joins them, so the topology counts see the closed surface.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    decimals : int
        Rounding of the coordinates before comparing them (9: a nanometre in metres).

    Returns
    -------
    vertices : (k, 3) float64, k <= n
    faces : (m, 3) int64, into the welded vertices
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    # + 0.0 turns -0.0 into 0.0, so the two round to the same bytes.
    key = np.round(v, decimals) + 0.0
    unique, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    del unique
    return v[first], inverse.reshape(-1)[f]


def _run_lengths(keys: Index) -> Index:
    """How many times each distinct key occurs."""
    k = np.sort(keys)
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    out: Index = np.diff(np.r_[starts, len(k)])
    return out


def edge_counts(faces: ArrayLike) -> EdgeCounts:
    """Count the boundary, non-manifold and inconsistently oriented edges of a mesh.

    Parameters
    ----------
    faces : (m, 3) int
        Triangles over welded vertices (see :func:`weld`).
    """
    f = np.asarray(faces, dtype=np.int64)
    n = int(f.max()) + 1 if len(f) else 1
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    uses = _run_lengths(np.minimum(directed[:, 0], directed[:, 1]) * n + directed.max(axis=1))
    directed_uses = _run_lengths(directed[:, 0] * n + directed[:, 1])
    return EdgeCounts(
        edges=len(uses),
        boundary=int((uses == 1).sum()),
        non_manifold=int((uses > 2).sum()),
        # A directed edge met twice is a pair of neighbours wound the opposite ways.
        inconsistent=int((directed_uses > 1).sum()),
    )


def _orient(a: Array, b: Array, c: Array, d: Array) -> Array:
    """Six times the signed volume of the tetrahedra (a, b, c, d), row by row."""
    out: Array = np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))
    return out


def _segment_crosses(p: Array, q: Array, a: Array, b: Array, c: Array) -> NDArray[np.bool_]:
    """Whether segments pq pass strictly through the inside of triangles abc."""
    sp, sq = _orient(a, b, c, p), _orient(a, b, c, q)
    o1, o2, o3 = _orient(p, q, a, b), _orient(p, q, b, c), _orient(p, q, c, a)
    through = ((o1 > 0) & (o2 > 0) & (o3 > 0)) | ((o1 < 0) & (o2 < 0) & (o3 < 0))
    out: NDArray[np.bool_] = (sp * sq < 0) & through
    return out


def _cross2(o: Array, a: Array, b: Array) -> Array:
    out: Array = (a[:, 0] - o[:, 0]) * (b[:, 1] - o[:, 1]) - (a[:, 1] - o[:, 1]) * (
        b[:, 0] - o[:, 0]
    )
    return out


def _inside2(p: Array, t: Array) -> NDArray[np.bool_]:
    """Whether 2-D points p (n, 2) are strictly inside triangles t (n, 3, 2)."""
    s = np.stack([_cross2(t[:, i], t[:, (i + 1) % 3], p) for i in range(3)], axis=1)
    out: NDArray[np.bool_] = np.all(s > 0, axis=1) | np.all(s < 0, axis=1)
    return out


def _coplanar_overlap(a: Array, b: Array, normal: Array) -> NDArray[np.bool_]:
    """Whether coplanar triangles a, b (n, 3, 3) overlap with positive area."""
    drop = np.argmax(np.abs(normal), axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[drop]
    rows = np.arange(len(a))[:, None, None]
    a2 = a[rows, np.arange(3)[None, :, None], keep[:, None, :]]
    b2 = b[rows, np.arange(3)[None, :, None], keep[:, None, :]]
    hit = np.zeros(len(a), bool)
    for i in range(3):
        p, q = a2[:, i], a2[:, (i + 1) % 3]
        for j in range(3):
            r, s = b2[:, j], b2[:, (j + 1) % 3]
            d1, d2 = _cross2(p, q, r), _cross2(p, q, s)
            d3, d4 = _cross2(r, s, p), _cross2(r, s, q)
            hit |= (d1 * d2 < 0) & (d3 * d4 < 0)
    # With no edges crossing, the triangles overlap only if one holds the other (a
    # corner inside), or they coincide along their edges (a centroid inside).
    hit |= _inside2(a2[:, 0], b2) | _inside2(b2[:, 0], a2)
    hit |= _inside2(a2.mean(axis=1), b2) | _inside2(b2.mean(axis=1), a2)
    return hit


def _candidate_pairs(lo: Array, hi: Array) -> Index:
    """Pairs (i < j) of boxes that share a cell of a uniform grid, then overlap."""
    n = len(lo)
    extent = np.max(hi - lo, axis=1)
    cell = max(float(np.median(extent)) * 2.0, 1e-12)
    origin = lo.min(axis=0)
    c0 = np.floor((lo - origin) / cell).astype(np.int64)
    c1 = np.floor((hi - origin) / cell).astype(np.int64)
    span = c1 - c0 + 1
    per = np.prod(span, axis=1)
    owner = np.repeat(np.arange(n), per)
    # The k-th cell of box i, unravelled over its own span.
    k = np.arange(len(owner)) - np.repeat(np.cumsum(per) - per, per)
    sx, sy = span[owner, 0], span[owner, 1]
    cx = c0[owner, 0] + k % sx
    cy = c0[owner, 1] + (k // sx) % sy
    cz = c0[owner, 2] + k // (sx * sy)
    dims = c1.max(axis=0) + 1
    key = (cz * dims[1] + cy) * dims[0] + cx
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    # Every entry pairs with the entries after it in the same cell.
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], len(key)]
    group_end = np.repeat(ends, ends - starts)
    after = group_end - np.arange(len(key)) - 1
    first = np.repeat(np.arange(len(key)), after)
    second = first + 1 + (np.arange(len(first)) - np.repeat(np.cumsum(after) - after, after))
    i, j = owner[first], owner[second]
    i, j = np.minimum(i, j), np.maximum(i, j)
    pair = np.sort(i * n + j)
    pair = pair[np.r_[True, pair[1:] != pair[:-1]]]
    i, j = pair // n, pair % n
    overlap = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1) & (i != j)
    out: Index = np.stack([i[overlap], j[overlap]], axis=1)
    return out


def _pairs_intersect(a: Array, b: Array, shared: Index) -> NDArray[np.bool_]:
    """Which triangle pairs a, b (n, 3, 3) cross; ``shared`` (n,) counts their common
    vertices (0 or 1; pairs with a common vertex are tested beyond it)."""
    na = np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
    nb = np.cross(b[:, 1] - b[:, 0], b[:, 2] - b[:, 0])
    # Each triangle's vertices against the other's plane (signed distances).
    da = np.einsum("ikj,ij->ik", b - a[:, :1], na) / np.linalg.norm(na, axis=1)[:, None]
    db = np.einsum("ikj,ij->ik", a - b[:, :1], nb) / np.linalg.norm(nb, axis=1)[:, None]
    scale = np.maximum(np.abs(a).max(axis=(1, 2)), np.abs(b).max(axis=(1, 2)))
    tol = 1e-7 * np.maximum(scale, 1.0)[:, None]
    coplanar = (np.abs(da) <= tol).all(axis=1)
    # A triangle wholly on one side of the other's plane cannot meet it; with a common
    # vertex (first in both, on both planes), its other two vertices decide.
    da = np.where((shared == 1)[:, None] & (np.arange(3) == 0), da[:, 1:2], da)
    db = np.where((shared == 1)[:, None] & (np.arange(3) == 0), db[:, 1:2], db)
    apart = (da > tol).all(axis=1) | (da < -tol).all(axis=1) | (db > tol).all(axis=1)
    apart |= (db < -tol).all(axis=1)
    hit = np.zeros(len(a), bool)
    test = ~apart & ~coplanar
    idx = np.flatnonzero(test & (shared == 0))
    if len(idx):
        ta, tb = a[idx], b[idx]
        h = np.zeros(len(idx), bool)
        for i in range(3):
            p, q = ta[:, i], ta[:, (i + 1) % 3]
            h |= _segment_crosses(p, q, tb[:, 0], tb[:, 1], tb[:, 2])
            p, q = tb[:, i], tb[:, (i + 1) % 3]
            h |= _segment_crosses(p, q, ta[:, 0], ta[:, 1], ta[:, 2])
        hit[idx] = h
    idx = np.flatnonzero(test & (shared == 1))
    if len(idx):
        # The triangles meet at the common vertex; beyond it, a line meets a plane once,
        # so only the edge opposite the common vertex of either can cross the other.
        # The caller has rotated the common vertex to position 0 in both.
        ta, tb = a[idx], b[idx]
        h = _segment_crosses(ta[:, 1], ta[:, 2], tb[:, 0], tb[:, 1], tb[:, 2])
        h |= _segment_crosses(tb[:, 1], tb[:, 2], ta[:, 0], ta[:, 1], ta[:, 2])
        hit[idx] = h
    idx = np.flatnonzero(~apart & coplanar & (shared == 0))
    if len(idx):
        hit[idx] = _coplanar_overlap(a[idx], b[idx], na[idx])
    return hit


def _rotate_to_shared(fa: Index, fb: Index) -> tuple[Index, Index, Index]:
    """Count the common vertices of face pairs; where there is exactly one, rotate both
    faces (keeping their winding) so it comes first."""
    same = fa[:, :, None] == fb[:, None, :]
    shared = same.sum(axis=(1, 2))
    one = np.flatnonzero(shared == 1)
    ia = np.argmax(same[one].any(axis=2), axis=1)
    ib = np.argmax(same[one].any(axis=1), axis=1)
    roll = (np.arange(3)[None, :] + ia[:, None]) % 3
    fa = fa.copy()
    fb = fb.copy()
    fa[one] = np.take_along_axis(fa[one], roll, axis=1)
    roll = (np.arange(3)[None, :] + ib[:, None]) % 3
    fb[one] = np.take_along_axis(fb[one], roll, axis=1)
    return fa, fb, shared


def intersecting_pairs(
    vertices: ArrayLike,
    faces: ArrayLike,
    *,
    other: tuple[ArrayLike, ArrayLike] | None = None,
) -> Index:
    """The triangle pairs that cross each other.

    Without ``other``, the self-intersections of one mesh: pairs of its triangles with
    no common vertex that cross, and pairs with one common vertex that cross beyond
    it (a fold). Pairs with a common edge are neighbours and not tested. With
    ``other`` (its vertices and faces), the crossings between the two meshes.

    Parameters
    ----------
    vertices : (n, 3) float, faces : (m, 3) int
        The mesh, welded (see :func:`weld`) so that neighbours share their vertices.
    other : ((n2, 3) float, (m2, 3) int), optional

    Returns
    -------
    (p, 2) int64
        Triangle indices, ``i < j`` for one mesh; ``(index in faces, index in other
        faces)`` with ``other``. Sorted.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    # Triangle numbers in the caller's meshes, in the order they are stacked here.
    number = np.arange(len(f))
    if other is not None:
        ov = np.asarray(other[0], dtype=np.float64)
        of = np.asarray(other[1], dtype=np.int64)
        # Only triangles inside the other mesh's box can meet it.
        ta, tb = v[f], ov[of]
        ka = _in_box(ta, tb.min(axis=(0, 1)), tb.max(axis=(0, 1)))
        kb = _in_box(tb, ta.min(axis=(0, 1)), ta.max(axis=(0, 1)))
        m = int(ka.sum())
        number = np.concatenate([np.flatnonzero(ka), np.flatnonzero(kb)])
        f = np.concatenate([f[ka], of[kb] + len(v)])
        v = np.concatenate([v, ov])
    else:
        m = len(f)
    if len(f) < 2:
        return np.zeros((0, 2), np.int64)
    tri = v[f]
    pairs = _candidate_pairs(tri.min(axis=1), tri.max(axis=1))
    if other is not None:
        pairs = pairs[(pairs[:, 0] < m) & (pairs[:, 1] >= m)]
    fa, fb, shared = _rotate_to_shared(f[pairs[:, 0]], f[pairs[:, 1]])
    near = shared <= 1
    pairs, fa, fb, shared = pairs[near], fa[near], fb[near], shared[near]
    hit = _pairs_intersect(v[fa], v[fb], shared)
    out: Index = number[pairs[hit]]
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def _in_box(tri: Array, lo: Array, hi: Array) -> NDArray[np.bool_]:
    """Which triangles (n, 3, 3) have a bounding box that meets the box [lo, hi]."""
    out: NDArray[np.bool_] = np.all((tri.min(axis=1) <= hi) & (tri.max(axis=1) >= lo), axis=1)
    return out
