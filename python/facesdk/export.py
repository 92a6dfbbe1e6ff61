"""GLB export (the native crate ``facesdk-gltf``): meshes, texture, morph targets, animations.

Every file is written whole or not at all (a temporary file, then a rename), and checked
in the tests by pygltflib, trimesh and the Khronos glTF-Validator.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._io import write_bytes_atomic
from .errors import ExportError

__all__ = ["GltfMesh", "MorphAnimation", "glb_bytes", "write_glb"]


@dataclass(frozen=True)
class MorphAnimation:
    """Morph-target weights over time: ``weights[k, j]`` for key ``times[k]``, target j."""

    name: str
    times: ArrayLike
    weights: ArrayLike


@dataclass(frozen=True)
class GltfMesh:
    """One mesh of a GLB.

    Attributes
    ----------
    name : str
    positions : (n, 3) float, metres
    triangles : (m, 3) int, counter-clockwise seen from outside
    normals : (n, 3) float, unit length, optional
    uvs : (n, 2) float, optional (glTF's convention: v = 0 at the top of the image)
    color : RGBA in [0, 1], used when the mesh is not textured
    textured : whether the mesh uses the GLB's texture
    targets : morph targets, name → (n, 3) position displacements
    animations : morph-weight animations of this mesh
    extras : JSON-able dict written to the mesh's node ``extras``
    """

    name: str
    positions: ArrayLike
    triangles: ArrayLike
    normals: ArrayLike | None = None
    uvs: ArrayLike | None = None
    color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    textured: bool = False
    targets: Mapping[str, ArrayLike] = field(default_factory=dict)
    animations: Sequence[MorphAnimation] = ()
    extras: Mapping[str, Any] | None = None


def _f32(a: ArrayLike, cols: int, what: str) -> NDArray[np.float32]:
    arr = np.asarray(a)
    if arr.ndim != 2 or arr.shape[1] != cols or arr.dtype.kind not in "fiu":
        raise ExportError(f"{what}: expected a real (n, {cols}) array, got {arr.shape} {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def _mesh_dict(m: GltfMesh) -> dict[str, Any]:
    tri = np.asarray(m.triangles)
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.dtype.kind not in "iu":
        raise ExportError(f"mesh {m.name!r}: triangles must be an integer (m, 3) array")
    if tri.size and tri.min() < 0:
        raise ExportError(f"mesh {m.name!r}: triangles hold negative indices")
    out: dict[str, Any] = {
        "name": m.name,
        "positions": _f32(m.positions, 3, f"mesh {m.name!r}: positions"),
        "triangles": np.ascontiguousarray(tri, dtype=np.uint32),
        "color": [float(c) for c in m.color],
        "textured": bool(m.textured),
    }
    if m.normals is not None:
        out["normals"] = _f32(m.normals, 3, f"mesh {m.name!r}: normals")
    if m.uvs is not None:
        out["uvs"] = _f32(m.uvs, 2, f"mesh {m.name!r}: uvs")
    out["targets"] = [
        (name, _f32(d, 3, f"mesh {m.name!r}: target {name!r}")) for name, d in m.targets.items()
    ]
    out["animations"] = [
        (
            a.name,
            np.ascontiguousarray(np.asarray(a.times, dtype=np.float32).ravel()),
            np.ascontiguousarray(np.atleast_2d(np.asarray(a.weights, dtype=np.float32))),
        )
        for a in m.animations
    ]
    if m.extras is not None:
        try:
            out["extras"] = json.dumps(m.extras, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ExportError(f"mesh {m.name!r}: extras are not JSON: {exc}") from None
    return out


def glb_bytes(meshes: Sequence[GltfMesh], *, texture: bytes | None = None) -> bytes:
    """The GLB of ``meshes`` as bytes; ``texture`` is a PNG or JPEG file's bytes."""
    if not meshes:
        raise ExportError("nothing to export: no meshes")
    try:
        data: bytes = _core.write_glb(
            [_mesh_dict(m) for m in meshes],
            texture=texture,
            generator=f"facesdk {_core.__version__}",
        )
    except _core.ExportInputError as exc:
        raise ExportError(str(exc)) from None
    return data


def write_glb(
    path: str | os.PathLike[str], meshes: Sequence[GltfMesh], *, texture: bytes | None = None
) -> Path:
    """Write ``meshes`` to ``path`` as GLB, atomically; returns the path."""
    return write_bytes_atomic(path, glb_bytes(meshes, texture=texture))
