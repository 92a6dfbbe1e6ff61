"""The rig: every geometry node rides on a triangle of a control mesh (Erdem, §2.3–2.4).

:func:`attach` finds, for each node Q of the geometry mesh, a control triangle ABC and
weights (α, β, γ) with ``Q = P + d n_P``, ``P = αA + βB + γC`` and
``n_P = α n_A + β n_B + γ n_C`` (the control normals averaged at the corners, not
normalized); :func:`deform` moves the nodes when the control nodes move. Both run in the
native crate ``facesdk-rig`` (parallel, the GIL released).

Conventions: metres, the head frame of the README; arrays are float32 as glTF stores
them, faces uint32 (any integer dtype is accepted).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from .errors import AdaptationError

__all__ = ["Attachment", "attach", "deform"]


@dataclass(frozen=True, eq=False)
class Attachment:
    """How every geometry node rides on the control mesh (picklable, for storage).

    Attributes
    ----------
    triangle : (L,) int32
        Control triangle of each geometry node.
    weights : (L, 3) float32
        Barycentric weights (α, β, γ) of the attachment point, each in [0, 1], summing
        to 1.
    distance : (L,) float32
        Signed distance d along the interpolated normal n_P.
    fallback : (L,) bool
        Nodes that no control triangle's normal field reaches: they got the closest
        point of the nearest triangle and the projection on its normal, so they follow
        the control mesh but the unmoved mesh returns them only approximately.
    control_faces : (M, 3) uint32
        The control mesh's triangles, needed to recompute its normals.
    control_nodes : int
        How many control nodes there were.
    """

    triangle: NDArray[np.int32]
    weights: NDArray[np.float32]
    distance: NDArray[np.float32]
    fallback: NDArray[np.bool_]
    control_faces: NDArray[np.uint32]
    control_nodes: int

    @property
    def fallback_count(self) -> int:
        """How many nodes got the fallback."""
        return int(self.fallback.sum())

    def __len__(self) -> int:
        return int(self.triangle.shape[0])


def _points(value: ArrayLike, name: str) -> NDArray[np.float32]:
    array = np.asarray(value)
    if array.ndim != 2 or array.shape[1] != 3:
        raise AdaptationError(f"{name}: expected shape (n, 3), got {array.shape}")
    if array.dtype.kind not in "fiu" or array.dtype == np.bool_:
        raise AdaptationError(f"{name}: expected a real-number array, got dtype {array.dtype}")
    if array.shape[0] == 0:
        raise AdaptationError(f"{name}: is empty")
    out = np.ascontiguousarray(array, dtype=np.float32)
    if not np.isfinite(out).all():
        bad = int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])
        raise AdaptationError(f"{name}: row {bad} is not finite")
    return out


def _faces(value: ArrayLike, n_vertices: int, name: str) -> NDArray[np.uint32]:
    array = np.asarray(value)
    if array.ndim != 2 or array.shape[1] != 3:
        raise AdaptationError(f"{name}: expected shape (m, 3), got {array.shape}")
    if array.dtype.kind not in "iu":
        raise AdaptationError(f"{name}: expected integer indices, got dtype {array.dtype}")
    if array.size and (array.min() < 0 or array.max() >= n_vertices):
        raise AdaptationError(
            f"{name}: indices must be in [0, {n_vertices}), found {array.min()}..{array.max()}"
        )
    return np.ascontiguousarray(array, dtype=np.uint32)


def _native(call: Any, *args: Any, **kwargs: Any) -> Any:
    try:
        return call(*args, **kwargs)
    except _core.RigInputError as exc:
        raise AdaptationError(str(exc)) from None


def attach(
    geometry_vertices: ArrayLike, control_vertices: ArrayLike, control_faces: ArrayLike
) -> Attachment:
    """Attach every node of a geometry mesh to a triangle of a control mesh (§2.3).

    Parameters
    ----------
    geometry_vertices : (L, 3) float
    control_vertices : (K, 3) float
    control_faces : (M, 3) int
        Counter-clockwise seen from outside, so normals point out.

    Raises
    ------
    AdaptationError
        Wrong shapes or dtypes, non-finite values, indices out of range, or degenerate
        control triangles.
    """
    geometry = _points(geometry_vertices, "geometry_vertices")
    control = _points(control_vertices, "control_vertices")
    faces = _faces(control_faces, control.shape[0], "control_faces")
    triangle, weights, distance, fallback = _native(_core.attach, geometry, control, faces)
    return Attachment(
        triangle=triangle.astype(np.int32),
        weights=weights,
        distance=distance,
        fallback=fallback,
        control_faces=faces,
        control_nodes=control.shape[0],
    )


def deform(
    attachment: Attachment, control_vertices: ArrayLike, *, threads: int | None = None
) -> NDArray[np.float32]:
    """The geometry nodes (L, 3) float32 for moved control nodes (§2.4).

    ``threads=1`` runs on the calling thread; by default all cores are used. With the
    control nodes where they were at attachment, every node (but the fallbacks) comes
    back where it was.
    """
    control = _points(control_vertices, "control_vertices")
    if control.shape[0] != attachment.control_nodes:
        raise AdaptationError(
            f"control_vertices: {control.shape[0]} nodes, the attachment was made for "
            f"{attachment.control_nodes}"
        )
    if threads is not None and threads < 1:
        raise AdaptationError(f"threads: must be at least 1, got {threads}")
    out: NDArray[np.float32] = _native(
        _core.deform,
        np.ascontiguousarray(attachment.triangle).view(np.uint32),
        np.ascontiguousarray(attachment.weights, dtype=np.float32),
        np.ascontiguousarray(attachment.distance, dtype=np.float32),
        attachment.control_nodes,
        control,
        attachment.control_faces,
        threads=threads,
    )
    return out
