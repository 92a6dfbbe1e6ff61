"""The texture image from the five photos (Erdem, §2.5).

:func:`build_texture` fills one image in the head's UV layout. Every texel is a point of
the adapted skin; it takes its colour from the photos that see it (a depth test
against the skin as each photo's reconstructed camera saw it):

- **Regions (the paper).** The skin's triangles form five disjoint regions (front,
  forehead, chin, right, left); inside a region a texel's colour comes from that
  region's photo alone. Triangles next to a neighbouring region blend the two regions'
  photos, with a weight that runs smoothly from one region's photo to the other's
  across a band (``blend_rings`` triangles wide on each side; the paper's boundary
  triangles alone are ``blend_rings=1``), so the colour changes smoothly along the
  border. The blend is done on the surface, each texel's 3-D point projected into both
  photos.
- **Viewing angle.** A photo's weight fades as it sees the surface at a grazing angle,
  and a texel its region's photo cannot see (hidden, or at a grazing angle) takes the
  photos that see it best.
- **Exposure and white balance.** A gain per photo and colour channel, from the
  texels two photos both see well, brings all photos to the front photo's exposure
  (least squares with a prior towards unit gains, in linear light).
- **Multi-band blending.** Across the blend bands, low frequencies mix over a wide band
  and fine detail over a narrow one (two bands of Burt & Adelson's 1983 scheme:
  detail with the sharp weights, the low band with the weights blurred alike).
- **Inpainting.** Texels no photo sees (behind the ears, under the chin, the back of
  the head) and the gutters between UV charts are filled from their neighbours
  (push–pull over an image pyramid), so texture filtering never reaches background.
- **Eyes.** The iris colour is sampled from the front photo around each pupil.

Photos missing for some regions are a documented fallback: their texels take the
photos that see them best. A photo whose camera sees nothing of the head, a texture
size that is not a power of two, or a photo whose size does not match its camera
raises :class:`~facesdk.errors.TextureError`.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from . import _core
from ._arrays import check_bool, check_int, points, require, triangles
from ._colour import linear_to_srgb8, srgb8_to_linear
from ._io import encode_image
from ._mesh import fit_sphere, join
from .errors import TextureError
from .head import REGIONS
from .render import Camera, CameraLike, check_camera, project, render_mesh

__all__ = ["Texture", "build_texture", "check_texture_size"]

F32 = NDArray[np.float32]

#: Photos whose viewing angle is closer than this to the surface's tangent get no weight.
GRAZING_COS = 0.15
#: Above this cosine a photo gets its full weight.
FULL_COS = 0.5
#: Depth tolerance of the visibility test, in metres, plus two depth-map pixels'
#: footprint at the surface's slope.
DEPTH_TOLERANCE_M = 1.0e-3
#: Side of the depth maps of the visibility test (pixels, long side).
DEPTH_MAP_PX = 1024
#: Iris radius on the eyeball (metres; the human iris is about 11.8 mm across).
IRIS_RADIUS_M = 5.9e-3


@dataclass(frozen=True, eq=False)
class Texture:
    """The texture image and how it was made.

    Attributes
    ----------
    image : (S, S, 3) uint8
        sRGB, in the skin's UV layout (glTF convention: row 0 is v = 0).
    seen : (S, S) bool
        Texels of the skin that at least one photo sees (the rest is inpainted).
    source : (S, S) int8
        Per texel, the index in :attr:`views` of the photo with the largest weight
        (−1 where no photo sees it or outside the skin).
    views : tuple of str
        The photos used, in order.
    gains : (n_views, 3) float
        Exposure and white-balance gain of each photo (linear light; front = 1).
    iris_colour : (3,) float or None
        Linear RGB of the irises in the front photo, if it shows them.
    timings : dict of str to float
        Seconds per step.
    """

    image: NDArray[np.uint8]
    seen: NDArray[np.bool_]
    source: NDArray[np.int8]
    views: tuple[str, ...]
    gains: NDArray[np.float64]
    iris_colour: NDArray[np.float64] | None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def size(self) -> int:
        """Side of the image in texels."""
        return int(self.image.shape[0])

    def png_bytes(self) -> bytes:
        """The image as PNG."""
        return encode_image(self.image, "png")

    def jpeg_bytes(self, quality: int = 92) -> bytes:
        """The image as JPEG (smaller files for messaging)."""
        return encode_image(self.image, "jpeg", quality=quality)


# ---------------------------------------------------------------------------------------
# Surface points of the texels


def _uv_raster(
    uvs: NDArray[np.float32], faces: NDArray[np.uint32], size: int
) -> tuple[NDArray[np.int32], F32]:
    """Triangle and barycentric weights at every texel centre of the UV layout.

    Drawn by the renderer with a camera looking at the UV plane: vertex (u, v) at
    (u − ½, v − ½, 1), focal length ``size``, so texel (row, col) centres map to
    ``u = (col + ½) / size`` and ``v = (row + ½) / size``.
    """
    flat = np.column_stack([uvs[:, 0] - 0.5, uvs[:, 1] - 0.5, np.ones(len(uvs))])
    cam = Camera(np.eye(3), np.zeros(3), float(size), size, size)
    out = render_mesh(flat, faces, cam, supersample=1, cull_back_faces=False, specular=0.0)
    return out.triangle, out.barycentric


def _region_weights(
    faces: NDArray[np.int64], regions: NDArray[np.uint8], n: int, rings: int
) -> F32:
    """Per vertex, the weight of each region's photo (n, 5), summing to 1.

    Each vertex starts with the share of its triangles in each region; ``rings``
    rounds of averaging with its neighbours spread the weights over a band about
    ``rings`` triangles wide on each side of a border, where they run smoothly from one
    region's photo to the other's. Farther from a border the weight of the region's
    own photo stays exactly 1.
    """
    k = len(REGIONS)
    value = np.zeros((n, k))
    count = np.zeros(n)
    for c in range(3):
        np.add.at(value, (faces[:, c], regions), 1.0)
        np.add.at(count, faces[:, c], 1.0)
    value /= np.maximum(count, 1.0)[:, None]
    edges = np.unique(
        np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1),
        axis=0,
    )
    a, b = edges[:, 0], edges[:, 1]
    degree = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    for _ in range(rings):
        acc = value.copy()
        np.add.at(acc, a, value[b])
        np.add.at(acc, b, value[a])
        value = acc / (1.0 + degree)[:, None]
    out: F32 = value.astype(np.float32)
    return out


# ---------------------------------------------------------------------------------------
# Pyramids


def _push_pull(image: F32, weight: F32, levels: int = 12) -> F32:
    """Fill texels of zero weight from their weighted neighbours, coarse to fine."""
    if image.ndim == 2:
        image = image[..., None]
    stack: list[tuple[F32, F32]] = []
    img: F32 = (image * weight[..., None]).astype(np.float32)
    w: F32 = weight.astype(np.float32)
    for _ in range(levels):
        stack.append((img, w))
        if min(w.shape) <= 1:
            break
        h, wd = w.shape
        half = ((wd + 1) // 2, (h + 1) // 2)
        img = np.asarray(cv2.resize(img, half, interpolation=cv2.INTER_AREA), np.float32)
        if img.ndim == 2:
            img = img[..., None]
        w = np.asarray(cv2.resize(w, half, interpolation=cv2.INTER_AREA), np.float32)
    img_c, w_c = stack[-1]
    filled = img_c / np.maximum(w_c, 1e-12)[..., None]
    for img_l, w_l in reversed(stack[:-1]):
        h, wd = w_l.shape
        up = cv2.resize(filled, (wd, h), interpolation=cv2.INTER_LINEAR)
        if up.ndim == 2:
            up = up[..., None]
        known = img_l / np.maximum(w_l, 1e-12)[..., None]
        alpha = np.clip(w_l * 4.0, 0.0, 1.0)[..., None]
        filled = alpha * known + (1 - alpha) * up
    out: F32 = filled.astype(np.float32)
    return out


# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Layout:
    """The texels of a UV layout: where they are on the surface and their regions."""

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    corner: NDArray[np.uint32]
    bary: F32
    #: (5, N): each region's photo's weight at each texel.
    region_weights: F32


_LAYOUTS: dict[tuple[bytes, int, int], _Layout] = {}


def _layout(
    uvs: F32, faces: NDArray[np.uint32], regions: NDArray[np.uint8], size: int, rings: int
) -> _Layout:
    """The texel layout of a UV layout, kept for the process (every model adapted from
    one generic head shares it)."""
    key = (
        hashlib.sha256(uvs.tobytes() + faces.tobytes() + regions.tobytes()).digest(),
        size,
        rings,
    )
    cached = _LAYOUTS.get(key)
    if cached is not None:
        return cached
    tri_map, bary_map = _uv_raster(uvs, faces, size)
    rows, cols = np.nonzero(tri_map >= 0)
    tri = tri_map[rows, cols]
    corner = np.ascontiguousarray(faces[tri], dtype=np.uint32)
    bary = np.ascontiguousarray(bary_map[rows, cols], dtype=np.float32)
    per_vertex = _region_weights(faces.astype(np.int64), regions.astype(np.int64), len(uvs), rings)
    # One row per region, contiguous: texels of triangles whose corners all belong to
    # one region alone take it whole; the rest (the blend bands) interpolate.
    k = per_vertex.shape[1]
    region_weights = np.zeros((k, len(rows)), np.float32)
    pure = (per_vertex.max(axis=1) >= 1.0)[faces.astype(np.int64)].all(axis=1)
    one = pure[tri]
    region_weights[regions.astype(np.int64)[tri[one]], np.flatnonzero(one)] = 1.0
    band = np.flatnonzero(~one)
    c = corner[band].astype(np.int64)
    bb = bary[band]
    w0 = (1.0 - bb[:, 0] - bb[:, 1])[:, None]
    region_weights[:, band] = (
        w0 * per_vertex[c[:, 0]] + bb[:, :1] * per_vertex[c[:, 1]] + bb[:, 1:] * per_vertex[c[:, 2]]
    ).T
    layout = _Layout(rows, cols, corner, bary, region_weights)
    if len(_LAYOUTS) >= 4:
        _LAYOUTS.pop(next(iter(_LAYOUTS)))
    _LAYOUTS[key] = layout
    return layout


def _two_band(
    colours: Sequence[F32],
    weights: Sequence[F32],
    seen: Sequence[F32],
    rows: NDArray[np.int64],
    cols: NDArray[np.int64],
    size: int,
    low_band_texels: int,
) -> F32:
    """Two-band blending (native): detail with the sharp weights, and the low
    frequencies (variations wider than about ``low_band_texels``) with the weights
    low-passed alike, so seams in exposure and shading spread over a wide band while
    detail stays sharp.

    The low band of each photo and the low-passed weights live on a grid a quarter of
    ``low_band_texels`` coarser (box sums over the layout's texels, blurred), so the
    result is ``Σ_k w_k (c_k − low_k) + Σ_k w̃_k low_k / Σ_k w̃_k``.
    """
    factor = max(2, low_band_texels // 4)
    small = size // factor
    cells = ((rows // factor) * small + cols // factor).astype(np.uint32)
    out: F32 = _core.blend_two_band(
        [require(c, np.float32) for c in colours],
        [require(w, np.float32) for w in weights],
        [require(s > 0, np.bool_) for s in seen],
        cells,
        small,
        2.0,
    )
    return out


def _occluders(model: Any) -> tuple[F32, NDArray[np.uint32]]:
    """Skin and eyeballs as one mesh, for the depth test."""
    parts = [model.geometry, *getattr(model, "eyes", {}).values()]
    v, f, _ = join([(p.vertices, p.faces) for p in parts])
    return v, f.astype(np.uint32)


def _gains(
    colours: F32, weights: F32, reference: int, sigma_n: float = 0.02, sigma_g: float = 0.1
) -> NDArray[np.float64]:
    """Per-photo, per-channel gains from the texels pairs of photos both see well.

    Minimises Σ_ij N_ij ((g_i Ī_ij − g_j Ī_ji)² / σ_n² + ((1 − g_i)² + (1 − g_j)²) /
    σ_g²), where Ī_ij is photo i's mean linear colour over its overlap with photo j and
    N_ij the overlap's share of texels (Brown & Lowe 2007), then divides by the
    reference photo's gain so it keeps its exposure."""
    n = colours.shape[1]
    gains = np.ones((n, 3))
    seen = weights > 0
    total = max(int(seen.any(axis=1).sum()), 1)
    for ch in range(3):
        a = np.zeros((n, n))
        rhs = np.zeros(n)
        for i in range(n):
            for j in range(i + 1, n):
                both = seen[:, i] & seen[:, j]
                if both.sum() < 50:
                    continue
                w = np.minimum(weights[both, i], weights[both, j]).astype(np.float64)
                mi = float(np.average(colours[both, i, ch], weights=w))
                mj = float(np.average(colours[both, j, ch], weights=w))
                share = both.sum() / total
                a[i, i] += share * (mi * mi / sigma_n**2 + 1 / sigma_g**2)
                a[j, j] += share * (mj * mj / sigma_n**2 + 1 / sigma_g**2)
                a[i, j] -= share * mi * mj / sigma_n**2
                a[j, i] -= share * mi * mj / sigma_n**2
                rhs[i] += share / sigma_g**2
                rhs[j] += share / sigma_g**2
        a += np.eye(n) * 1e-9
        rhs += 1e-9
        g = np.linalg.solve(a, rhs)
        gains[:, ch] = g / g[reference] if g[reference] > 0 else g
    return np.clip(gains, 0.25, 4.0)


def _iris_colour(
    photo: NDArray[np.uint8], view: CameraLike, pupils: Sequence[NDArray[Any]]
) -> NDArray[np.float64] | None:
    """Median linear colour of the iris ring around each pupil in ``photo``."""
    h, w = photo.shape[:2]
    scale = w / view.width
    samples = []
    uv, depth = project(np.asarray(pupils, np.float64), view)
    for centre_px, z in zip(uv, depth, strict=True):
        if z <= 0:
            continue
        centre = centre_px * scale
        radius = view.focal_px * scale * IRIS_RADIUS_M / z
        if radius < 2:
            continue
        yy, xx = np.mgrid[
            int(centre[1] - radius) : int(centre[1] + radius) + 1,
            int(centre[0] - radius) : int(centre[0] + radius) + 1,
        ]
        r = np.hypot(xx - centre[0], yy - centre[1]) / radius
        ring = (r > 0.45) & (r < 0.85) & (xx >= 0) & (yy >= 0) & (xx < w) & (yy < h)
        if ring.sum() < 4:
            continue
        samples.append(photo[yy[ring], xx[ring]])
    if not samples:
        return None
    pixels = srgb8_to_linear(np.concatenate(samples))
    # Leave out glints: the brightest tenth.
    grey = pixels.mean(axis=1)
    keep = grey <= np.quantile(grey, 0.9)
    colour: NDArray[np.float64] = np.median(pixels[keep], axis=0).astype(np.float64)
    return colour


def check_texture_size(size: object) -> None:
    """Raise :class:`TextureError` unless ``size`` is a power of two from 64 to 8192."""
    if not isinstance(size, int) or size < 64 or size > 8192 or size & (size - 1):
        raise TextureError(f"size: must be a power of two from 64 to 8192, got {size!r}")


def _photos_for(
    views: Sequence[CameraLike], photos: Mapping[str, NDArray[np.uint8]]
) -> list[tuple[str, CameraLike, NDArray[np.uint8]]]:
    """Each photo with its camera, checked: an RGB uint8 image at a uniform scale of the
    camera's size."""
    if not isinstance(photos, Mapping):
        raise TextureError(f"photos: expected a mapping of view name to image, got {photos!r}")
    if isinstance(views, (str, bytes)) or not isinstance(views, Sequence):
        raise TextureError(f"views: expected a sequence of cameras, got {views!r:.60}")
    cams: list[tuple[str, CameraLike, NDArray[np.uint8]]] = []
    for k, view in enumerate(views):
        name = str(getattr(view, "view", ""))
        if name not in photos:
            continue
        check_camera(view, TextureError, what=f"views[{k}] ({name})")
        photo = np.asarray(photos[name])
        if photo.ndim != 3 or photo.shape[2] != 3 or photo.dtype != np.uint8 or not photo.size:
            raise TextureError(
                f"photo {name!r}: expected an (h, w, 3) uint8 RGB image, "
                f"got {photo.dtype} {photo.shape}"
            )
        h, w = photo.shape[:2]
        if abs(w / view.width - h / view.height) > 0.01 * w / view.width:
            raise TextureError(
                f"photo {name!r}: {w}x{h} pixels do not match its camera's "
                f"{view.width}x{view.height} (not a uniform scale)"
            )
        cams.append((name, view, require(photo, np.uint8)))
    unknown = sorted(set(photos) - {str(getattr(v, "view", "")) for v in views})
    if unknown:
        raise TextureError(f"photos {unknown}: no camera of that name in the reconstruction")
    if not cams:
        raise TextureError("no photo matches a camera of the reconstruction")
    return cams


def _checked_model(model: Any) -> Any:
    """The model's skin, checked: what the texture step reads of a FaceModel."""
    g = getattr(model, "geometry", None)
    if g is None or not all(hasattr(g, k) for k in ("vertices", "faces", "normals", "uvs")):
        raise TextureError(f"model: expected a FaceModel, got {type(model).__name__}")
    n = len(points(g.vertices, "model.geometry.vertices", TextureError))
    faces = triangles(g.faces, n, "model.geometry.faces", TextureError)
    for name, cols in (("normals", 3), ("uvs", 2)):
        if len(points(getattr(g, name), f"model.geometry.{name}", TextureError, cols=cols)) != n:
            raise TextureError(f"model.geometry.{name}: one row per vertex expected")
    regions = np.asarray(getattr(model, "regions", None))
    if regions.shape != (len(faces),) or regions.dtype.kind not in "iu":
        raise TextureError("model.regions: one region index per skin triangle expected")
    if not isinstance(getattr(model, "eyes", {}), Mapping):
        raise TextureError("model.eyes: must map part names to meshes")
    landmarks = getattr(model, "landmarks", None)
    if not isinstance(landmarks, Mapping) or not all(
        f"{side}_pupil" in landmarks for side in ("right", "left")
    ):
        raise TextureError("model.landmarks: the pupils are missing")
    return g


def _hidden_spheres(model: Any) -> F32:
    """The eyeballs as spheres (centre, radius): skin inside them (the eye openings) is
    never what a photo shows there."""
    spheres = []
    for name, eye in getattr(model, "eyes", {}).items():
        if name.endswith("sclera"):
            centre, radius = fit_sphere(np.asarray(eye.vertices, np.float64))
            spheres.append([*centre, radius + 5e-4])
    out: F32 = np.asarray(spheres, np.float32).reshape(-1, 4)
    return out


def _sample_photos(
    model: Any,
    cams: Sequence[tuple[str, CameraLike, NDArray[np.uint8]]],
    layout: _Layout,
    *,
    view_angle: bool,
) -> tuple[list[F32], list[F32]]:
    """Per photo, the linear colour and viewing-angle weight of every texel (native,
    parallel); zero weight where the photo does not see the texel. The skin and the
    eyeballs hide the skin."""
    g = model.geometry
    vertices = require(g.vertices, np.float32)
    normals = require(g.normals, np.float32)
    hidden = _hidden_spheres(model)
    occluder_v, occluder_f = _occluders(model)
    colours: list[F32] = []
    angle_w: list[F32] = []
    for name, view, photo in cams:
        # Depth test against what this camera saw, on a coarser depth map eroded so
        # texels just behind a silhouette count as hidden.
        scale = min(1.0, DEPTH_MAP_PX / max(view.width, view.height))
        dw, dh = max(1, round(view.width * scale)), max(1, round(view.height * scale))
        rotation = np.asarray(view.rotation, np.float64)
        translation = np.asarray(view.translation, np.float64)
        small = Camera(rotation, translation, view.focal_px * scale, dw, dh)
        depth = render_mesh(occluder_v, occluder_f, small, supersample=1, specular=0.0).depth
        depth = require(cv2.erode(depth, np.ones((3, 3), np.uint8)), np.float32)
        samples = _core.sample_texels(
            vertices,
            normals,
            layout.corner,
            layout.bary,
            hidden,
            require(rotation, np.float32),
            [float(c) for c in translation],
            float(view.focal_px),
            int(view.width),
            int(view.height),
            depth,
            float(scale),
            photo,
            grazing_cos=GRAZING_COS,
            full_cos=FULL_COS,
            view_angle=view_angle,
            tolerance=DEPTH_TOLERANCE_M,
        )
        if not (samples.weight > 0).any():
            raise TextureError(f"photo {name!r}: its camera sees nothing of the head")
        colours.append(samples.colour)
        angle_w.append(samples.weight)
    return colours, angle_w


def _photo_weights(names: Sequence[str], layout: _Layout, angle_w: Sequence[F32]) -> list[F32]:
    """Each photo's weight at every texel, summing to 1 where any photo sees it: the
    region's photo (region-pair blend on the boundary bands) times the viewing angle;
    texels their regions' photos cannot see take the photos that see them best."""
    n = len(layout.rows)
    seen_any = np.any([w > 0 for w in angle_w], axis=0)
    weights = []
    for k, name in enumerate(names):
        region = (
            layout.region_weights[REGIONS.index(name)]
            if name in REGIONS
            else np.zeros(n, np.float32)
        )
        weights.append(region * angle_w[k])
    total = np.sum(weights, axis=0)
    lacking = np.flatnonzero((total < 0.05) & seen_any)
    mix = np.clip(total[lacking] / 0.05, 0.0, 1.0)
    for k in range(len(names)):
        weights[k][lacking] = mix * weights[k][lacking] + (1 - mix) * angle_w[k][lacking] ** 4
    total = np.maximum(np.sum(weights, axis=0), 1e-12)
    for k in range(len(names)):
        weights[k] /= total
    return weights


def build_texture(
    model: Any,
    views: Sequence[CameraLike],
    photos: Mapping[str, NDArray[np.uint8]],
    *,
    size: int = 2048,
    gain_compensation: bool = True,
    multiband: bool = True,
    view_angle: bool = True,
    low_band_texels: int = 32,
    blend_rings: int = 4,
) -> Texture:
    """The texture of ``model`` from ``photos`` (§2.5 and the extensions above).

    Parameters
    ----------
    model
        A :class:`~facesdk.FaceModel` in the frame of ``views``.
    views
        The photos' cameras, such as ``Reconstruction.views``; each has a ``view`` name
        (front, forehead, chin, right, left or any other) matched with ``photos``.
    photos
        RGB images (h, w, 3) uint8 by view name (as :func:`facesdk.load_photo` returns
        them), at the cameras' size or any uniform scale of it. Views without a photo
        are skipped.
    size
        Side of the texture, a power of two from 64 to 8192.
    gain_compensation, multiband, view_angle
        The extensions beyond the paper, each on by default.
    low_band_texels
        Of the two-band blend: variations wider than about this many texels are the
        low band, which blends across seams over a wide region; a power of two from 8
        to 1024.
    blend_rings
        Half-width of the region-pair blend bands, in triangles (the paper blends on the
        boundary triangles alone, ``blend_rings=1``).

    Raises
    ------
    TextureError
        A bad size or option, a bad camera, a photo that does not match its camera, no
        photo at all, or a photo whose camera sees nothing of the head.
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    check_texture_size(size)
    check_int(low_band_texels, "low_band_texels", TextureError, low=8, high=1024)
    if low_band_texels & (low_band_texels - 1):
        raise TextureError(f"low_band_texels: must be a power of two, got {low_band_texels}")
    check_int(blend_rings, "blend_rings", TextureError, low=0, high=64)
    for flag, value in (
        ("gain_compensation", gain_compensation),
        ("multiband", multiband),
        ("view_angle", view_angle),
    ):
        check_bool(value, flag, TextureError)
    cams = _photos_for(views, photos)
    g = _checked_model(model)
    layout = _layout(
        np.asarray(g.uvs, np.float32),
        np.asarray(g.faces, np.uint32),
        np.asarray(model.regions, np.uint8),
        size,
        blend_rings,
    )
    rows, cols = layout.rows, layout.cols
    timings["surface"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    colours, angle_w = _sample_photos(model, cams, layout, view_angle=view_angle)
    seen_any = np.any([w > 0 for w in angle_w], axis=0)
    timings["sample"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    names = [c[0] for c in cams]
    weights = _photo_weights(names, layout, angle_w)
    n_views, n = len(cams), len(rows)
    reference = names.index("front") if "front" in names else 0
    if gain_compensation and n_views > 1:
        step = max(1, n // 200_000)
        gains = _gains(
            np.stack([c[::step] for c in colours], axis=1),
            np.stack([w[::step] * (w[::step] > 0.5) for w in angle_w], axis=1),
            reference,
        )
    else:
        gains = np.ones((n_views, 3))
    for k in range(n_views):
        colours[k] *= gains[k].astype(np.float32)
    timings["weights"] = time.perf_counter() - t2

    t3 = time.perf_counter()
    seen = np.zeros((size, size), bool)
    seen[rows[seen_any], cols[seen_any]] = True
    if multiband and n_views > 1:
        sharp = _two_band(colours, weights, angle_w, rows, cols, size, low_band_texels)
    else:
        sharp = np.zeros((n, 3), np.float32)
        for k in range(n_views):
            sharp += weights[k][:, None] * colours[k]
    linear = np.zeros((size, size, 3), np.float32)
    linear[rows, cols] = sharp
    timings["blend"] = time.perf_counter() - t3

    t4 = time.perf_counter()
    linear = _push_pull(np.clip(linear, 0.0, 1.0), seen.astype(np.float32))
    image = linear_to_srgb8(linear)
    source = np.full((size, size), -1, np.int8)
    best = np.argmax(np.stack(weights), axis=0).astype(np.int8)
    source[rows[seen_any], cols[seen_any]] = best[seen_any]
    timings["fill"] = time.perf_counter() - t4

    iris = None
    if "front" in names:
        _, front_view, front_photo = cams[names.index("front")]
        pupils = [model.landmarks[f"{s}_pupil"] for s in ("right", "left")]
        iris = _iris_colour(front_photo, front_view, pupils)
    timings["total"] = time.perf_counter() - t0
    return Texture(image, seen, source, tuple(names), gains, iris, timings)
