"""Native core of facesdk (Rust, via PyO3). Use the public API in ``facesdk`` instead."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ExportInputError",
    "ReconInputError",
    "RigInputError",
    "__version__",
    "attach",
    "blend_two_band",
    "bundle_adjust",
    "control_normals",
    "deform",
    "global_fit",
    "orthographic_step",
    "paper_iteration",
    "perspective_eval",
    "render_mesh",
    "sample_texels",
    "write_glb",
]

__version__: str

_F64 = NDArray[np.float64]
_U32 = NDArray[np.uint32]

class RigInputError(Exception):
    """Raised by the native rig for an invalid mesh."""

class ExportInputError(Exception):
    """Raised by the native GLB writer."""

class ReconInputError(Exception):
    """Raised by the native reconstruction kernels for invalid arrays."""

def control_normals(
    vertices: NDArray[np.float32], faces: NDArray[np.uint32]
) -> NDArray[np.float32]:
    """Unit normal at every node of a control mesh (paper §2.3, step 1)."""

def attach(
    geometry: NDArray[np.float32], control: NDArray[np.float32], faces: NDArray[np.uint32]
) -> tuple[NDArray[np.uint32], NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]:
    """Attachment (triangle, weights, distance, fallback) of every geometry node (§2.3)."""

def deform(
    triangle: NDArray[np.uint32],
    weights: NDArray[np.float32],
    distance: NDArray[np.float32],
    control_nodes: int,
    control: NDArray[np.float32],
    faces: NDArray[np.uint32],
    *,
    threads: int | None = None,
) -> NDArray[np.float32]:
    """The geometry nodes for moved control nodes (§2.4)."""

def global_fit(generic: _F64, person: _F64) -> tuple[_F64, _F64, _F64, _F64, _F64]:
    """§2.2 from 5 points each: (linear, source_anchor, target_anchor, scale, rotation)."""

def orthographic_step(
    q: _F64,
    view: _U32,
    point: _U32,
    m: _F64,
    t: _F64,
    s: _F64,
    *,
    max_iterations: int,
    tolerance: float,
) -> tuple[_F64, _F64, _F64, _F64, _F64, _F64]:
    """Factor, upgrade and centre; returns (M, t, S, rotations, centroid, scale)."""

def paper_iteration(
    p: _F64,
    q0: _F64,
    view: _U32,
    point: _U32,
    focal: _F64,
    m: _F64,
    t: _F64,
    s: _F64,
    *,
    max_iterations: int,
    threshold_px: float,
    stall_tolerance: float,
) -> tuple[list[tuple[_F64, _F64, _F64, _F64, float]], int]:
    """Both depth branches' best (shape, rotations, centroid, lambda, rms_px); passes."""

def perspective_eval(
    p: _F64,
    view: _U32,
    point: _U32,
    focal: _F64,
    shape: _F64,
    rotations: _F64,
    centroid: _F64,
) -> tuple[_F64, _F64, float]:
    """Distance ratios, rescaling factors and RMS error; returns (lambda, depth, rms_px)."""

def bundle_adjust(
    uv: _F64,
    view: _U32,
    point: _U32,
    principal: _F64,
    focal_free: NDArray[np.bool_],
    rotations: _F64,
    translations: _F64,
    points: _F64,
    focal: _F64,
    *,
    cauchy_scale: float,
    max_iterations: int,
    tolerance: float,
) -> tuple[_F64, _F64, _F64, _F64, int, float, bool]:
    """Robust bundle adjustment; returns (R, t, X, focal, iterations, cost, converged)."""

def write_glb(
    meshes: list[dict[str, Any]], *, texture: bytes | None = None, generator: str = "facesdk"
) -> bytes:
    """GLB bytes of meshes given as dicts of arrays (see facesdk.export)."""

def render_mesh(
    positions: NDArray[np.float32],
    triangles: NDArray[np.uint32],
    rotation: NDArray[np.float32],
    translation: list[float],
    focal_px: float,
    width: int,
    height: int,
    *,
    normals: NDArray[np.float32] | None = None,
    uvs: NDArray[np.float32] | None = None,
    texture: NDArray[np.uint8] | None = None,
    color: list[float] = ...,
    specular: float = 0.05,
    shininess: float = 24.0,
    supersample: int = 2,
    ambient: float = 0.2,
    lights: list[tuple[list[float], float]] | None = None,
    cull_back_faces: bool = True,
) -> tuple[NDArray[np.uint8], NDArray[np.int32], NDArray[np.float32], NDArray[np.float32]]:
    """RGBA, triangle ids, barycentrics and depth of a render."""

def sample_texels(
    positions: NDArray[np.float32],
    normals: NDArray[np.float32],
    corners: NDArray[np.uint32],
    barycentric: NDArray[np.float32],
    hidden_spheres: NDArray[np.float32],
    rotation: NDArray[np.float32],
    translation: list[float],
    focal_px: float,
    width: int,
    height: int,
    depth: NDArray[np.float32],
    depth_scale: float,
    photo: NDArray[np.uint8],
    *,
    grazing_cos: float,
    full_cos: float,
    view_angle: bool,
    tolerance: float,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Linear colour and viewing-angle weight (0 where unseen) of every texel in a photo."""

def blend_two_band(
    colours: list[NDArray[np.float32]],
    weights: list[NDArray[np.float32]],
    seen: list[NDArray[np.bool_]],
    cells: NDArray[np.uint32],
    size: int,
    sigma: float,
) -> NDArray[np.float32]:
    """Two-band blend of the photos' linear colours at every texel."""
