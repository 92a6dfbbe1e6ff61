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

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._arrays import check_int, numbers, points, require, triangles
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
        Barycentric weights (α, β, γ) of the attachment point, summing to 1, each in
        [0, 1]; down to -0.01 for a node just beyond the edge of its side's triangles
        that no triangle holds (at the mouth's cut, a node quantized a grid step off),
        which attaches there exactly.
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
    control_welds : (n, 2) uint32
        Control nodes that are one node of the uncut surface (the two sides of the
        mouth's cut): their normals are welded, in attachment and deformation alike.
    """

    triangle: NDArray[np.int32]
    weights: NDArray[np.float32]
    distance: NDArray[np.float32]
    fallback: NDArray[np.bool_]
    control_faces: NDArray[np.uint32]
    control_nodes: int
    control_welds: NDArray[np.uint32] = field(default_factory=lambda: np.zeros((0, 2), np.uint32))

    def __post_init__(self) -> None:
        # Checked once here, not on every deformation: a frame loop deforms the same
        # attachment thousands of times. The arrays are taken as immutable after this.
        n = check_int(self.control_nodes, "attachment.control_nodes", AdaptationError, low=3)
        faces = triangles(self.control_faces, n, "attachment.control_faces", AdaptationError)
        weights = points(self.weights, "attachment.weights", AdaptationError)
        count = weights.shape[0]
        distance = points(
            np.reshape(numbers(self.distance, "attachment.distance", AdaptationError), (-1, 1)),
            "attachment.distance",
            AdaptationError,
            cols=1,
        )
        triangle = numbers(self.triangle, "attachment.triangle", AdaptationError)
        fallback = np.asarray(self.fallback)
        if not (
            triangle.shape == (count,)
            and distance.shape == (count, 1)
            and fallback.shape == (count,)
            and fallback.dtype == np.bool_
        ):
            raise AdaptationError(
                f"attachment: triangle {triangle.shape}, weights {weights.shape}, distance "
                f"{np.shape(self.distance)} and fallback {fallback.shape} (bool) must have one "
                "entry per geometry node"
            )
        if count and not (
            (triangle >= 0).all() and (triangle < len(faces)).all() and _whole(triangle).all()
        ):
            raise AdaptationError(
                f"attachment.triangle: must be control triangle indices in [0, {len(faces)})"
            )
        welds = _node_pairs(self.control_welds, n, "attachment.control_welds")
        for name, value in (
            ("control_welds", welds),
            ("triangle", require(triangle, np.int32)),
            ("weights", weights),
            ("distance", distance.ravel()),
            ("fallback", fallback),
            ("control_faces", faces),
            ("control_nodes", n),
        ):
            object.__setattr__(self, name, value)

    @property
    def fallback_count(self) -> int:
        """How many nodes got the fallback."""
        return int(self.fallback.sum())

    def __len__(self) -> int:
        return int(self.triangle.shape[0])


def _whole(values: NDArray[Any]) -> NDArray[np.bool_]:
    """Which values are whole numbers (an infinity or NaN is not, without a warning)."""
    with np.errstate(invalid="ignore"):
        whole: NDArray[np.bool_] = np.isfinite(values) & (np.mod(values, 1) == 0)
    return whole


def _node_pairs(value: object, n: int, name: str) -> NDArray[np.uint32]:
    """(k, 2) pairs of control node indices below ``n``."""
    pairs = numbers(value, name, AdaptationError)
    if pairs.size == 0:
        pairs = pairs.reshape(0, 2)
    if (
        pairs.ndim != 2
        or pairs.shape[1] != 2
        or not ((pairs >= 0) & (pairs < n) & _whole(pairs)).all()
    ):
        raise AdaptationError(f"{name}: expected (k, 2) control node indices below {n}")
    out: NDArray[np.uint32] = require(pairs, np.uint32)
    return out


def attach(
    geometry_vertices: ArrayLike,
    control_vertices: ArrayLike,
    control_faces: ArrayLike,
    *,
    node_sides: ArrayLike | None = None,
    triangle_sides: ArrayLike | None = None,
    welds: ArrayLike | None = None,
) -> Attachment:
    """Attach every node of a geometry mesh to a triangle of a control mesh (§2.3).

    Parameters
    ----------
    geometry_vertices : (L, 3) float
    control_vertices : (K, 3) float
    control_faces : (M, 3) int
        Counter-clockwise seen from outside, so normals point out.
    node_sides : (L,) int in 0..255, optional
    triangle_sides : (M,) int in 0..255, optional
        Where the control mesh is cut (the mouth: 1 the upper lip, 2 the lower), a node
        of side s ≠ 0 attaches only to triangles of side 0 or s, so each lip rides on
        its own triangles. Give both or neither.
    welds : (k, 2) int, optional
        Pairs of control nodes at the same place, one node of the uncut surface (the
        mouth's cut): both get the normal of the uncut node.

    Raises
    ------
    AdaptationError
        Wrong shapes or dtypes, non-finite values, indices out of range, or degenerate
        control triangles.
    """
    geometry = points(geometry_vertices, "geometry_vertices", AdaptationError)
    control = points(control_vertices, "control_vertices", AdaptationError)
    faces = triangles(control_faces, control.shape[0], "control_faces", AdaptationError)
    if (node_sides is None) != (triangle_sides is None):
        raise AdaptationError("node_sides and triangle_sides: give both or neither")
    sides = {}
    if node_sides is not None and triangle_sides is not None:
        for name, value, count in (
            ("node_sides", node_sides, len(geometry)),
            ("triangle_sides", triangle_sides, len(faces)),
        ):
            arr = numbers(value, name, AdaptationError)
            if arr.shape != (count,) or not ((arr >= 0) & (arr <= 255) & _whole(arr)).all():
                raise AdaptationError(f"{name}: expected {count} whole numbers in 0..255")
            sides[name] = require(arr, np.uint8)
    weld_pairs = _node_pairs(
        np.zeros((0, 2)) if welds is None else welds, control.shape[0], "welds"
    )
    att = _core.attach(geometry, control, faces, welds=weld_pairs, **sides)
    return Attachment(
        triangle=att.triangle.astype(np.int32),
        weights=att.weights,
        distance=att.distance,
        fallback=att.fallback,
        control_faces=faces,
        control_nodes=control.shape[0],
        control_welds=weld_pairs,
    )


def deform(
    attachment: Attachment,
    control_vertices: ArrayLike,
    *,
    threads: int | None = None,
    out: NDArray[np.float32] | None = None,
) -> NDArray[np.float32]:
    """The geometry nodes (L, 3) float32 for moved control nodes (§2.4).

    ``threads=1`` runs on the calling thread, ``threads=n`` on n worker threads (a pool
    made once per n and kept); by default all cores are used. ``out``, an (L, 3)
    float32 C-contiguous array, is filled and returned instead of a new array: a frame
    loop that deforms the same model many times reuses one buffer. With the control
    nodes where they were at attachment, every node (but the fallbacks) comes back
    where it was.
    """
    if not isinstance(attachment, Attachment):
        raise AdaptationError(
            f"attachment: expected an Attachment, got {type(attachment).__name__}"
        )
    control = points(control_vertices, "control_vertices", AdaptationError)
    if control.shape[0] != attachment.control_nodes:
        raise AdaptationError(
            f"control_vertices: {control.shape[0]} nodes, the attachment was made for "
            f"{attachment.control_nodes}"
        )
    if threads is not None:
        check_int(threads, "threads", AdaptationError, low=1, high=1024)
    if out is not None and not (
        isinstance(out, np.ndarray)
        and out.dtype == np.float32
        and out.shape == (len(attachment), 3)
        and out.flags.c_contiguous
        and out.flags.writeable
    ):
        raise AdaptationError(
            f"out: expected a writeable C-contiguous float32 array of shape ({len(attachment)}, 3)"
        )
    result: NDArray[np.float32] = _core.deform(
        attachment.triangle.view(np.uint32),
        attachment.weights,
        attachment.distance,
        attachment.control_nodes,
        control,
        attachment.control_faces,
        welds=attachment.control_welds,
        threads=threads,
        out=out,
    )
    return result
