"""Mesh helpers shared by the stages: joining meshes, fitting a sphere (an eyeball)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["fit_sphere", "join", "similarity"]


def join(
    parts: Sequence[tuple[ArrayLike, ArrayLike]], *, dtype: Any = np.float32
) -> tuple[NDArray[Any], NDArray[np.int64], NDArray[np.int64]]:
    """Meshes ``(vertices, faces)`` as one: the vertices one after another, each part's
    faces shifted by the vertices before it.

    Returns ``(vertices, faces, offsets)``: ``offsets[k]`` is where part k's vertices
    start, ``offsets[-1]`` the total count.
    """
    verts = [np.asarray(v, dtype) for v, _ in parts]
    offsets = np.cumsum([0] + [len(v) for v in verts]).astype(np.int64)
    faces = [
        np.asarray(f, np.int64).reshape(-1, 3) + o
        for (_, f), o in zip(parts, offsets[:-1], strict=True)
    ]
    vertices = np.concatenate(verts) if verts else np.zeros((0, 3), dtype)
    joined = np.concatenate(faces) if faces else np.zeros((0, 3), np.int64)
    return vertices, joined, offsets


def fit_sphere(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Least-squares sphere (centre, radius) through points (n, 3):
    |p|² = 2 c·p + (r² − |c|²)."""
    p = np.asarray(points, np.float64)
    a = np.column_stack([2 * p, np.ones(len(p))])
    sol = np.linalg.lstsq(a, np.sum(p**2, axis=1), rcond=None)[0]
    centre: NDArray[np.float64] = sol[:3]
    return centre, float(np.sqrt(max(sol[3] + centre @ centre, 0.0)))


def similarity(
    src: NDArray[np.float64], dst: NDArray[np.float64]
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """``s, R, t`` with ``s R src + t`` closest to ``dst`` in least squares (Umeyama's
    similarity: a scale, a rotation, a shift) for corresponding points (n, 3)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    u, sv, vt = np.linalg.svd(b.T @ a)
    d = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
    rot = u @ d @ vt
    s = float(np.trace(np.diag(sv) @ d) / max(float(np.sum(a**2)), 1e-12))
    return s, rot, md - s * rot @ ms
