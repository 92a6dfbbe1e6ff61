"""Native core of facesdk (Rust, via PyO3). Use the public API in ``facesdk`` instead.

Errors are the public classes of :mod:`facesdk.errors` (raised by the native module
itself); a panic is an :class:`facesdk.errors.InternalError`.
"""

from typing import Any, final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "AttachResult",
    "BundleResult",
    "DrawOrder",
    "GlbAnimation",
    "GlbArray",
    "GlbImage",
    "GlbMaterial",
    "GlbMesh",
    "GlbPrimitive",
    "GlobalFitResult",
    "MorphBuilder",
    "MorphTargets",
    "PaperBranch",
    "PaperIteration",
    "RenderResult",
    "SimplifiedMesh",
    "TexelSamples",
    "__version__",
    "attach",
    "bundle_adjust",
    "control_normals",
    "decompress_glb",
    "deform",
    "gather_rows",
    "global_fit",
    "linear_to_srgb8",
    "mix_rows",
    "moving_vertices",
    "optimize_order",
    "paper_iteration",
    "render_mesh",
    "sample_texels",
    "simplify_mesh",
    "srgb8_to_linear",
    "untangle_lids",
    "write_glb",
]

__version__: str

_F32 = NDArray[np.float32]
_F64 = NDArray[np.float64]
_U32 = NDArray[np.uint32]

@final
class PaperBranch:
    """The best iterate of one depth branch of the paper's iteration."""

    @property
    def shape(self) -> _F64:
        """(N, 3) the shape S, centred."""
    @property
    def rotations(self) -> _F64:
        """(F, 3, 3) per photo the rotation with rows I, J, K."""
    @property
    def centroid(self) -> _F64:
        """(F, 2) per photo c of equation (1)."""
    @property
    def distance_ratio(self) -> _F64:
        """(F,) per photo the distance ratio λ."""
    @property
    def rms_px(self) -> float:
        """RMS perspective reprojection error, pixels."""

@final
class PaperIteration:
    """Both depth branches' best iterates and the passes run."""

    @property
    def branches(self) -> tuple[PaperBranch, PaperBranch]:
        """Branch 0 from the factorization as found, branch 1 from its depth mirror."""
    @property
    def iterations(self) -> int:
        """Passes of the iteration, the first (orthographic) one included."""

@final
class BundleResult:
    """A bundle adjustment's solution and how it ended."""

    @property
    def rotations(self) -> _F64:
        """(F, 3, 3) per photo R of X_cam = R X + t."""
    @property
    def translations(self) -> _F64:
        """(F, 3) per photo t."""
    @property
    def points(self) -> _F64:
        """(N, 3) the 3-D points."""
    @property
    def focal(self) -> _F64:
        """(F,) per photo the focal length, pixels."""
    @property
    def iterations(self) -> int:
        """Accepted Levenberg–Marquardt steps."""
    @property
    def cost(self) -> float:
        """Final robust cost, pixels²."""
    @property
    def converged(self) -> bool:
        """Whether it stopped because the cost stopped decreasing."""

@final
class AttachResult:
    """How every geometry node rides on the control mesh (§2.3)."""

    @property
    def triangle(self) -> _U32:
        """(L,) the control triangle of each node."""
    @property
    def weights(self) -> _F32:
        """(L, 3) barycentric weights (α, β, γ) of each node's attachment point."""
    @property
    def distance(self) -> _F32:
        """(L,) signed distance d along the interpolated normal."""
    @property
    def fallback(self) -> NDArray[np.bool_]:
        """(L,) nodes that got the closest point instead of an exact attachment."""

@final
class GlobalFitResult:
    """The §2.2 map X' = linear (X − source_anchor) + target_anchor."""

    @property
    def linear(self) -> _F64:
        """(3, 3) rotation and per-axis scale together."""
    @property
    def source_anchor(self) -> _F64:
        """(3,) the generic head's eyebrow mid-point."""
    @property
    def target_anchor(self) -> _F64:
        """(3,) the person's eyebrow mid-point."""
    @property
    def scale(self) -> _F64:
        """(3,) ‖u‖/‖U‖, ‖v‖/‖V‖ and the depth ratio."""
    @property
    def rotation(self) -> _F64:
        """(3, 3) the rotation alone."""

@final
class DrawOrder:
    """A primitive's triangles and vertices in a new order."""

    @property
    def triangles(self) -> _U32:
        """(m, 3) the triangles, renumbered for the new vertex order."""
    @property
    def vertices(self) -> _U32:
        """(n,) for each new vertex, the old one it is."""
    @property
    def triangle_order(self) -> _U32:
        """(m,) for each new triangle, the old one it is."""

def optimize_order(triangles: _U32, vertex_count: int) -> DrawOrder:
    """A triangle and vertex order that draws fast and compresses small."""

def gather_rows(targets: _F32, keep: _U32) -> _F32:
    """(T, len(keep), 3) the vertices ``keep`` of every target (T, n, 3), in parallel."""

def moving_vertices(targets: _F32) -> NDArray[np.bool_]:
    """(n,) whether any of the targets (T, n, 3) moves each vertex (-0.0 is still)."""

@final
class SimplifiedMesh:
    """Triangles of a still part of a mesh, simplified."""

    @property
    def triangles(self) -> _U32:
        """(m, 3) the kept triangles, over the original vertices."""
    @property
    def error(self) -> float:
        """The result's error, in position units."""

def simplify_mesh(
    positions: _F32,
    normals: _F32,
    uvs: _F32,
    triangles: _U32,
    locked: NDArray[np.bool_],
    max_error: float,
    normal_tolerance: float,
    uv_tolerance: float,
) -> SimplifiedMesh:
    """Fewer triangles where a mesh does not move; its border and locked vertices stay."""

@final
class MorphTargets:
    """Morph targets of a skin."""

    @property
    def positions(self) -> _F32:
        """(T, L, 3) position deltas."""
    @property
    def normals(self) -> _F32:
        """(T, L, 3) normal deltas."""

@final
class RenderResult:
    """A render and its visibility buffers."""

    @property
    def rgba(self) -> NDArray[np.uint8]:
        """(h, w, 4) sRGB colour; alpha is the covered fraction of the pixel."""
    @property
    def triangle(self) -> NDArray[np.int32]:
        """(h, w) triangle at the pixel centre, −1 for background."""
    @property
    def barycentric(self) -> _F32:
        """(h, w, 2) weights of the triangle's second and third corners."""
    @property
    def depth(self) -> _F32:
        """(h, w) camera-frame depth, +inf for background."""

@final
class TexelSamples:
    """What one photo says about every texel."""

    @property
    def colour(self) -> _F32:
        """(n, 3) linear RGB per texel, zero where unseen."""
    @property
    def weight(self) -> _F32:
        """(n,) viewing-angle weight per texel, zero where unseen."""

@final
class GlbPrimitive:
    """One primitive of a GLB: float32 and uint32 C-contiguous arrays."""

    def __new__(
        cls,
        positions: _F32,
        triangles: _U32,
        *,
        normals: _F32 | None = None,
        uvs: _F32 | None = None,
        material: int | None = None,
        targets: list[tuple[_F32, _F32 | None]] = ...,
    ) -> GlbPrimitive: ...

@final
class GlbMesh:
    """One mesh (and node) of a GLB."""

    def __new__(
        cls,
        name: str,
        primitives: list[GlbPrimitive],
        *,
        target_names: list[str] = ...,
        extras: str | None = None,
    ) -> GlbMesh: ...
    @property
    def name(self) -> str:
        """The mesh's name (and its node's)."""

@final
class GlbMaterial:
    """A material of a GLB: linear RGBA, texture image index, roughness."""

    def __new__(
        cls, name: str, color: list[float], *, texture: int | None = None, roughness: float = 0.8
    ) -> GlbMaterial: ...

@final
class GlbImage:
    """An image of a GLB: PNG, JPEG or WebP bytes (WebP with an optional fallback)."""

    def __new__(
        cls, data: bytes, *, fallback: bytes | None = None, name: str = ...
    ) -> GlbImage: ...

@final
class GlbAnimation:
    """A morph-weight animation: times (k,), weights (k, targets)."""

    def __new__(
        cls, name: str, times: _F32, weights: _F32, *, step: bool = False
    ) -> GlbAnimation: ...

@final
class GlbArray:
    """A data array: float32 or uint32 (n,) or (n, 3), or uint8 (n,)."""

    def __new__(cls, name: str, data: NDArray[Any]) -> GlbArray: ...

def control_normals(vertices: _F32, faces: _U32) -> _F32:
    """Unit normal at every node of a control mesh (paper §2.3, step 1)."""

def attach(
    geometry: _F32,
    control: _F32,
    faces: _U32,
    *,
    node_sides: NDArray[np.uint8] | None = None,
    triangle_sides: NDArray[np.uint8] | None = None,
    welds: _U32 | None = None,
) -> AttachResult:
    """Attach every geometry node to a control triangle (§2.3), within its side."""

def deform(
    triangle: _U32,
    weights: _F32,
    distance: _F32,
    control_nodes: int,
    control: _F32,
    faces: _U32,
    *,
    welds: _U32 | None = None,
    threads: int | None = None,
    out: _F32 | None = None,
) -> _F32:
    """The geometry nodes for moved control nodes (§2.4), into ``out`` when given."""

@final
class MorphBuilder:
    """The skin's morph targets (§2.4), each made on the native threads as soon as it
    is added, while the caller goes on; ``finish`` waits for them."""

    def __new__(
        cls,
        triangle: _U32,
        weights: _F32,
        distance: _F32,
        control: _F32,
        control_faces: _U32,
        welds: _U32,
        skin_faces: _U32,
        normal_welds: _U32,
        smooth_welds: _U32,
        *,
        iterations: int,
        strength: float,
        contacts: _U32 | None = None,
        up: tuple[float, float, float] | list[float] = ...,
    ) -> MorphBuilder: ...
    def add(
        self,
        displacement: _F32,
        skip: NDArray[np.bool_] | None = None,
        contact: bool = False,
    ) -> int:
        """Starts the target of a control displacement (K, 3), smoothing leaving out the
        skin flagged in ``skip`` (n,) and keeping the lips in contact (``contacts``
        along ``up``) when ``contact``; its index in this batch."""
    def seal(self, mix: _F32) -> None:
        """Seals the batch: its weighted sums by ``mix`` (W, T), made on the native
        threads as soon as its last target is."""
    def finish(self, mix: _F32 | None = None) -> MorphTargets:
        """The batch's weighted sums (W, n, 3) when sealed (by ``seal`` or here by
        ``mix``), else its targets (T, n, 3); the builder then starts a new batch."""

def mix_rows(bases: list[_F32], mix: _F32) -> list[_F32]:
    """For each basis (T, n_i, 3), its weighted sums (W, n_i, 3) by ``mix`` (W, T), in
    parallel."""

def untangle_lids(
    rel: _F64,
    cross: _F64,
    along: _F64,
    on_ball: NDArray[np.bool_],
    faces: _U32,
    turns: _F64,
    weights: _F64,
    *,
    min_area: float,
    min_cos: float,
    stiffness: float,
    lift_cost: float,
    max_lift: float,
    iterations: int,
) -> tuple[_F64, _F64, int, int]:
    """A shut eye's control-node turns kept from folding its corners: the turns
    (degrees), the lifts (mm), and how many triangles still turn past the bound and
    how many over."""

def global_fit(generic: _F64, person: _F64) -> GlobalFitResult:
    """§2.2 from the five feature points (r1, r2, f1, f2, b) of each head."""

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
) -> PaperIteration:
    """The paper's iteration (§2.1, steps 1–4), both depth branches."""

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
) -> BundleResult:
    """Cauchy-robust perspective bundle adjustment over poses, points and a shared focal."""

def write_glb(
    meshes: list[GlbMesh],
    *,
    materials: list[GlbMaterial] = ...,
    images: list[GlbImage] = ...,
    animations: list[GlbAnimation] = ...,
    arrays: list[GlbArray] = ...,
    extras: str | None = None,
    generator: str = "facesdk",
    quantize: bool = False,
    meshopt: bool = False,
    sparse: bool = True,
    position_bits: int = 16,
    normal_bits: int = 8,
    uv_bits: int = 16,
) -> bytes:
    """GLB bytes of a scene."""

def decompress_glb(data: bytes) -> bytes:
    """The GLB with its EXT_meshopt_compression views decoded."""

def render_mesh(
    positions: _F32,
    triangles: _U32,
    rotation: _F32,
    translation: list[float],
    focal_px: float,
    width: int,
    height: int,
    *,
    normals: _F32 | None = None,
    uvs: _F32 | None = None,
    texture: NDArray[np.uint8] | None = None,
    colour: list[float] = ...,
    specular: float = 0.05,
    shininess: float = 24.0,
    supersample: int = 2,
    ambient: float = 0.2,
    lights: list[tuple[list[float], float]] | None = None,
    cull_back_faces: bool = True,
) -> RenderResult:
    """RGBA, triangle ids, barycentrics and depth of a render."""

def srgb8_to_linear(values: NDArray[np.uint8]) -> _F32:
    """sRGB bytes (any shape) as linear light, float32 of the same shape."""

def linear_to_srgb8(values: _F32) -> NDArray[np.uint8]:
    """Linear light (any shape, clamped to [0, 1]) as sRGB bytes of the same shape."""

def sample_texels(
    positions: _F32,
    normals: _F32,
    corners: _U32,
    barycentric: _F32,
    hidden_spheres: _F32,
    rotation: _F32,
    translation: list[float],
    focal_px: float,
    width: int,
    height: int,
    depth: _F32,
    depth_scale: float,
    photo: NDArray[np.uint8],
    *,
    grazing_cos: float,
    full_cos: float,
    view_angle: bool,
    tolerance: float,
    photo_origin: tuple[int, int] = ...,
    photo_size: tuple[int, int] | None = None,
    shifts: _F32 | None = None,
) -> TexelSamples:
    """Linear colour and viewing-angle weight of every texel in a photo; ``photo`` may
    be a crop (its top-left pixel at ``photo_origin``) of a ``photo_size`` (width,
    height) photo that holds every pixel the texels read. ``shifts`` (n, 2) moves where
    each texel's colour is read, in the camera's pixels (its visibility and weight stay
    those of its own point)."""
