"""The peer of the rig benchmarks: the paper's attachment and deformation in numpy.

A straightforward vectorized implementation of the same equations (§2.3–2.4): control
normals by ``np.add.at``; attachment by solving, for every node and each of its ``k``
nearest triangles (by centroid, ``scipy.spatial.cKDTree``), the cubic in d through the
eigenvalues of its companion matrix, then the 2×2 system for the weights; deformation by
gathering corners and weights.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

Array = NDArray[np.float64]


def normals(vertices: Array, faces: NDArray[np.int64]) -> Array:
    fn = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    acc = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(acc, faces[:, k], fn)
    out: Array = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    return out


def _det(a: Array, b: Array, c: Array) -> Array:
    out: Array = np.einsum("...i,...i->...", a, np.cross(b, c))
    return out


def attach(
    geometry: Array, control: Array, faces: NDArray[np.int64], *, k: int = 8
) -> tuple[Array, Array, Array]:
    """(triangle, weights, distance) for every node; NaN rows where nothing qualified."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return _attach(geometry, control, faces, k)


def _attach(
    geometry: Array, control: Array, faces: NDArray[np.int64], k: int
) -> tuple[Array, Array, Array]:
    n = normals(control, faces)
    centroids = control[faces].mean(axis=1)
    _, cand = cKDTree(centroids).query(geometry, k=k)
    A, B, C = (control[faces[cand, i]] for i in range(3))
    nA, nB, nC = (n[faces[cand, i]] for i in range(3))
    q = geometry[:, None, :]
    u0, u1, v0, v1, w0, w1 = A - C, nA - nC, B - C, nB - nC, q - C, -nC
    c0 = _det(u0, v0, w0)
    c1 = _det(u1, v0, w0) + _det(u0, v1, w0) + _det(u0, v0, w1)
    c2 = _det(u1, v1, w0) + _det(u1, v0, w1) + _det(u0, v1, w1)
    c3 = _det(u1, v1, w1)
    # Companion matrices of c3 d³ + c2 d² + c1 d + c0 (c3 guarded away from zero).
    c3s = np.where(np.abs(c3) < 1e-12 * np.abs(c1), 1e-12 * np.abs(c1) + 1e-300, c3)
    comp = np.zeros((*c0.shape, 3, 3))
    comp[..., 0, :] = -np.stack([c2, c1, c0], axis=-1) / c3s[..., None]
    comp[..., 1, 0] = comp[..., 2, 1] = 1.0
    roots = np.linalg.eigvals(comp)
    real = np.abs(roots.imag) < 1e-9 * (1 + np.abs(roots.real))
    d = np.where(real, roots.real, np.nan)  # (L, k, 3)
    e1 = u0[..., None, :] + u1[..., None, :] * d[..., None]
    e2 = v0[..., None, :] + v1[..., None, :] * d[..., None]
    w = w0[..., None, :] + w1[..., None, :] * d[..., None]
    g11, g12, g22 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    r1, r2 = (e1 * w).sum(-1), (e2 * w).sum(-1)
    det = g11 * g22 - g12 * g12
    alpha = (g22 * r1 - g12 * r2) / det
    beta = (g11 * r2 - g12 * r1) / det
    gamma = 1 - alpha - beta
    ok = np.isfinite(d) & (alpha >= -1e-6) & (beta >= -1e-6) & (gamma >= -1e-6)
    score = np.where(ok, np.abs(d), np.inf).reshape(len(geometry), -1)
    best = np.argmin(score, axis=1)
    rows = np.arange(len(geometry))
    kk, rr = np.divmod(best, 3)
    tri = cand[rows, kk].astype(np.float64)
    weights = np.stack([alpha, beta, gamma], -1).reshape(len(geometry), -1, 3)[rows, best]
    dist = d.reshape(len(geometry), -1)[rows, best]
    none = ~np.isfinite(score[rows, best])
    tri[none] = np.nan
    del rr
    return tri, weights, dist


def deform(
    triangle: NDArray[np.int64],
    weights: NDArray[np.float32],
    distance: NDArray[np.float32],
    control: NDArray[np.float32],
    faces: NDArray[np.int64],
) -> NDArray[np.float32]:
    n = normals(control.astype(np.float64), faces).astype(np.float32)
    corners = faces[triangle]
    p = np.einsum("lk,lkj->lj", weights, control[corners])
    nn = np.einsum("lk,lkj->lj", weights, n[corners])
    out: NDArray[np.float32] = p + nn * distance[:, None]
    return out
