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
- **Registration.** Before the blend, the photos' contributions are registered to each
  other, the front photo's first, by dense optical flow on a coarse atlas
  (:mod:`facesdk.registration`), so skin a few millimetres off the person's does not
  double features along the seams; each texel then reads each photo at a shifted
  position (unshifted where that photo alone takes the skin).

Photos missing for some regions are a documented fallback: their texels take the
photos that see them best. A photo whose camera sees nothing of the head, a texture
size that is not a power of two, or a photo whose size does not match its camera
raises :class:`~facesdk.errors.TextureError`.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from . import _core, registration
from ._arrays import check_bool, check_int, points, require, triangles
from ._colour import LUMA, linear_to_srgb8, srgb8_to_linear
from ._io import encode_image
from ._memory import release_free_memory
from ._mesh import fit_sphere, join
from .errors import AdaptationError, TextureError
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
    registration : Registration or None
        How the photos' contributions were registered before the blend (None when they
        were not: one photo, or ``register=False``).
    """

    image: NDArray[np.uint8]
    seen: NDArray[np.bool_]
    source: NDArray[np.int8]
    views: tuple[str, ...]
    gains: NDArray[np.float64]
    iris_colour: NDArray[np.float64] | None
    timings: dict[str, float] = field(default_factory=dict)
    registration: registration.Registration | None = None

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
    pairs = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    # Each edge once: unique keys of (lower, higher) corner, far quicker than rows.
    a, b = np.divmod(np.unique(pairs[:, 0] * np.int64(n) + pairs[:, 1]), np.int64(n))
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


def _push_pull(image: F32, weight: F32, levels: int = 12, *, overwrite: bool = False) -> F32:
    """Fill texels of zero weight from their weighted neighbours, coarse to fine.

    With ``overwrite`` a float32 ``image`` is used as the finest level's buffer (its
    values are lost), which saves one image's memory."""
    if image.ndim == 2:
        image = image[..., None]
    if overwrite and image.dtype == np.float32 and image.flags.writeable:
        img: F32 = np.multiply(image, weight[..., None], out=image)
    else:
        img = (image * weight[..., None]).astype(np.float32)
    w: F32 = weight.astype(np.float32)
    stack: list[tuple[F32, F32]] = []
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
    img_c, w_c = stack.pop()
    filled: F32 = np.asarray(img_c / np.maximum(w_c, 1e-12)[..., None], np.float32)
    del img_c, w_c, img, w
    while stack:
        # Finest last; each level's buffers are reused for its result and dropped.
        img_l, w_l = stack.pop()
        h, wd = w_l.shape
        up = np.asarray(cv2.resize(filled, (wd, h), interpolation=cv2.INTER_LINEAR), np.float32)
        if up.ndim == 2:
            up = up[..., None]
        del filled
        # alpha * known + (1 - alpha) * up, in place (one level-sized scratch plane).
        plane = np.maximum(w_l, 1e-12)
        known = np.divide(img_l, plane[..., None], out=img_l)
        alpha = np.clip(np.multiply(w_l, 4.0, out=plane), 0.0, 1.0, out=plane)
        np.multiply(known, alpha[..., None], out=known)
        np.multiply(up, np.subtract(1, alpha, out=plane)[..., None], out=up)
        filled = np.add(known, up, out=known)
        del img_l, w_l, up, known, alpha, plane
    out: F32 = np.asarray(filled, np.float32)
    return out


# ---------------------------------------------------------------------------------------
# The texels of a UV layout

#: Texels per step of the texture step: every photo's samples of this many texels at a
#: time (their colours, weights and blend sums), so the whole layout's per-photo arrays
#: are never held at once.
CHUNK_TEXELS = 1 << 18
#: Pixels kept around the skin's projected outline when a photo is cropped to what its
#: texels read.
CROP_MARGIN_PX = 8


@dataclass(frozen=True, eq=False)
class _Layout:
    """The texels of a UV layout: where they are on the surface and their regions.

    Stored compactly (it is kept for the process): a texel's triangle rather than its
    three corners, and the region weights as one region per texel outside the blend
    bands and five weights per texel inside them only.
    """

    size: int
    #: Texel index (row * size + column) of each texel on the skin, ascending.
    index: NDArray[np.int32]
    #: Each texel's triangle and the barycentric weights of its second and third corners.
    triangle: NDArray[np.int32]
    bary: F32
    faces: NDArray[np.uint32]
    #: The region whose photo takes a texel whole, −1 for the texels of the blend bands ...
    region: NDArray[np.int8]
    #: ... which are these (positions in ``index``, ascending), with their (5, n) weights.
    band: NDArray[np.int32]
    band_weights: F32

    @property
    def rows(self) -> NDArray[np.int64]:
        """Each texel's row."""
        out: NDArray[np.int64] = self.index.astype(np.int64) // self.size
        return out

    @property
    def cols(self) -> NDArray[np.int64]:
        """Each texel's column."""
        out: NDArray[np.int64] = self.index.astype(np.int64) % self.size
        return out

    @property
    def corner(self) -> NDArray[np.uint32]:
        """(N, 3): the corners of each texel's triangle."""
        out: NDArray[np.uint32] = self.faces[self.triangle]
        return out

    @property
    def region_weights(self) -> F32:
        """(5, N): each region's photo's weight at each texel."""
        return self.region_weights_at(0, len(self.index))

    def region_weights_at(self, lo: int, hi: int) -> F32:
        """(5, hi − lo): :attr:`region_weights` of texels ``lo`` to ``hi``."""
        k = self.band_weights.shape[0]
        out = np.zeros((k, hi - lo), np.float32)
        region = self.region[lo:hi]
        pure = np.flatnonzero(region >= 0)
        out[region[pure].astype(np.int64), pure] = 1.0
        b0, b1 = np.searchsorted(self.band, [lo, hi])
        out[:, self.band[b0:b1] - lo] = self.band_weights[:, b0:b1]
        return out


_LAYOUTS: dict[tuple[bytes, int, int], _Layout] = {}


def _layout(
    uvs: F32, faces: NDArray[np.uint32], regions: NDArray[np.uint8], size: int, rings: int
) -> _Layout:
    """The texel layout of a UV layout, kept for the process (every model adapted from
    one generic head shares it)."""
    uvs = np.asarray(uvs, np.float32)
    faces = np.array(faces, np.uint32)
    regions = np.asarray(regions, np.uint8)
    key = (
        hashlib.sha256(uvs.tobytes() + faces.tobytes() + regions.tobytes()).digest(),
        size,
        rings,
    )
    cached = _LAYOUTS.get(key)
    if cached is not None:
        return cached
    tri_map, bary_map = _uv_raster(uvs, faces, size)
    flat = tri_map.reshape(-1)
    index = np.flatnonzero(flat >= 0)
    tri = np.ascontiguousarray(flat[index], dtype=np.int32)
    bary = np.ascontiguousarray(bary_map.reshape(-1, 2)[index], dtype=np.float32)
    del tri_map, bary_map, flat
    faces64 = faces.astype(np.int64)
    per_vertex = _region_weights(faces64, regions.astype(np.int64), len(uvs), rings)
    # Texels of triangles whose corners all belong to one region alone take it whole;
    # the rest (the blend bands) interpolate.
    pure = (per_vertex.max(axis=1) >= 1.0)[faces64].all(axis=1)
    one = pure[tri]
    region = np.where(one, regions[tri].astype(np.int8), np.int8(-1)).astype(np.int8)
    band = np.flatnonzero(~one)
    band_weights = np.empty((per_vertex.shape[1], len(band)), np.float32)
    for start in range(0, len(band), CHUNK_TEXELS):
        part = band[start : start + CHUNK_TEXELS]
        c = faces64[tri[part]]
        bb = bary[part]
        w0 = (1.0 - bb[:, 0] - bb[:, 1])[:, None]
        band_weights[:, start : start + len(part)] = (
            w0 * per_vertex[c[:, 0]]
            + bb[:, :1] * per_vertex[c[:, 1]]
            + bb[:, 1:] * per_vertex[c[:, 2]]
        ).T
    layout = _Layout(
        size,
        index.astype(np.int32),
        tri,
        bary,
        faces,
        region,
        band.astype(np.int32),
        band_weights,
    )
    if len(_LAYOUTS) >= 4:
        _LAYOUTS.pop(next(iter(_LAYOUTS)))
    _LAYOUTS[key] = layout
    return layout


def _model_layout(model: Any, size: int, rings: int) -> _Layout:
    """The texel layout of ``model``'s skin at ``size`` texels."""
    g = model.geometry
    return _layout(
        np.asarray(g.uvs, np.float32),
        np.asarray(g.faces, np.uint32),
        np.asarray(model.regions, np.uint8),
        size,
        rings,
    )


# ---------------------------------------------------------------------------------------
# The low band of the two-band blend


def _blur(grid: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Separable Gaussian blur of a square grid, edges repeated: a pass along the rows,
    then one along the columns."""
    radius = math.ceil(3.0 * sigma)
    kernel = []
    for i in range(-radius, radius + 1):
        t = i / sigma
        kernel.append(math.exp(-0.5 * (t * t)))
    total = 0.0
    for k in kernel:
        total += k
    kernel = [k / total for k in kernel]
    n = grid.shape[0]
    last = n - 1
    positions = np.arange(n)
    out = grid
    for axis in (1, 0):
        acc = np.zeros_like(out)
        for j, k in enumerate(kernel):
            taps = np.clip(positions + (j - radius), 0, last)
            acc += k * np.take(out, taps, axis=axis)
        out = acc
    return out


def _cells(index: NDArray[np.int32], size: int, factor: int, small: int) -> NDArray[np.int64]:
    """The coarse grid's cell of each texel (``factor`` × ``factor`` texels a cell)."""
    rows, cols = np.divmod(index.astype(np.int64), size)
    out: NDArray[np.int64] = (rows // factor) * small + cols // factor
    return out


@dataclass(eq=False)
class _LowBand:
    """The coarse grid of the two-band blend: per photo, the sums of its colours where
    it sees a texel, how many it sees and its blend weights, per cell."""

    factor: int
    small: int
    coverage: NDArray[np.float64]
    sums: list[NDArray[np.float64]]
    seen: list[NDArray[np.float64]]
    weight: list[NDArray[np.float64]]

    @classmethod
    def empty(cls, factor: int, small: int, n_views: int) -> _LowBand:
        count = small * small

        def zeros() -> list[NDArray[np.float64]]:
            return [np.zeros(count) for _ in range(n_views)]

        return cls(
            factor,
            small,
            np.zeros(count),
            [np.zeros((3, count)) for _ in range(n_views)],
            zeros(),
            zeros(),
        )

    def add(
        self,
        cells: NDArray[np.int64],
        colours: Sequence[F32],
        weights: Sequence[F32],
        angle_w: Sequence[F32],
    ) -> None:
        """Add one chunk of texels (each cell's texels all in one chunk, in order: the
        sums are then those of one pass over every texel)."""
        count = self.small * self.small
        self.coverage += np.bincount(cells, minlength=count)
        for k, (colour, weight, angle) in enumerate(zip(colours, weights, angle_w, strict=True)):
            self.weight[k] += np.bincount(cells, weights=weight, minlength=count)
            seen = angle > 0
            where = cells[seen]
            self.seen[k] += np.bincount(where, minlength=count)
            seen_colour = colour[seen]
            for ch in range(3):
                self.sums[k][ch] += np.bincount(where, weights=seen_colour[:, ch], minlength=count)

    def blend(self, sigma: float) -> tuple[list[F32], F32]:
        """Each photo's low band (its colour where it sees, blurred) and the low bands
        blended with the low-passed weights, per cell."""
        small = self.small
        coverage = _blur(self.coverage.reshape(small, small), sigma).ravel()
        lows: list[F32] = []
        acc = np.zeros((small * small, 3))
        norm = np.zeros(small * small)
        for k in range(len(self.sums)):
            sums = [_blur(self.sums[k][ch].reshape(small, small), sigma).ravel() for ch in range(3)]
            seen = np.maximum(_blur(self.seen[k].reshape(small, small), sigma).ravel(), 1e-9)
            weight = _blur(self.weight[k].reshape(small, small), sigma).ravel()
            low = np.stack([s / seen for s in sums], axis=1).astype(np.float32)
            w = weight / np.maximum(coverage, 1e-9)
            norm += w
            acc += w[:, None] * low.astype(np.float64)
            lows.append(low)
        blended: F32 = (acc / np.maximum(norm, 1e-9)[:, None]).astype(np.float32)
        return lows, blended


# ---------------------------------------------------------------------------------------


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
    photo: NDArray[np.uint8],
    view: CameraLike,
    pupils: Sequence[NDArray[Any]],
    radii_m: Sequence[float] | None = None,
) -> NDArray[np.float64] | None:
    """Median linear colour of the iris ring around each pupil in ``photo`` (the
    irises' radii ``radii_m``, default :data:`IRIS_RADIUS_M`)."""
    h, w = photo.shape[:2]
    scale = w / view.width
    samples = []
    uv, depth = project(np.asarray(pupils, np.float64), view)
    radii = [IRIS_RADIUS_M] * len(uv) if radii_m is None else list(radii_m)
    for centre_px, z, radius_m in zip(uv, depth, radii, strict=True):
        if z <= 0:
            continue
        centre = centre_px * scale
        radius = view.focal_px * scale * radius_m / z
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


def _iris_radii_m(model: Any) -> list[float] | None:
    """The radii (metres) of the model's irises, right and left; None when its eyes are
    not eyeballs with irises."""
    from .irises import iris_radius_mm  # noqa: PLC0415

    try:
        return [iris_radius_mm(model, side) * 1e-3 for side in ("right", "left")]
    except AdaptationError:
        return None


def check_texture_size(size: object) -> None:
    """Raise :class:`TextureError` unless ``size`` is a power of two from 64 to 8192."""
    if not isinstance(size, int) or size < 64 or size > 8192 or size & (size - 1):
        raise TextureError(f"size: must be a power of two from 64 to 8192, got {size!r}")


@dataclass(eq=False)
class _View:
    """One photo as the texture step reads it: its camera, its pixels (the whole photo
    or the crop of it that its texels can read) and its depth map."""

    name: str
    camera: CameraLike
    photo: NDArray[np.uint8]
    origin: tuple[int, int]
    full_size: tuple[int, int]
    depth: F32
    depth_scale: float


def _named_views(
    views: Sequence[CameraLike], photos: Mapping[str, NDArray[np.uint8]]
) -> list[tuple[str, CameraLike]]:
    """The views that have a photo, their cameras checked; the photos themselves are
    looked up later, one at a time (see :func:`_checked_photo`)."""
    if not isinstance(photos, Mapping):
        raise TextureError(f"photos: expected a mapping of view name to image, got {photos!r}")
    if isinstance(views, (str, bytes)) or not isinstance(views, Sequence):
        raise TextureError(f"views: expected a sequence of cameras, got {views!r:.60}")
    out: list[tuple[str, CameraLike]] = []
    for k, view in enumerate(views):
        name = str(getattr(view, "view", ""))
        if name not in photos:
            continue
        check_camera(view, TextureError, what=f"views[{k}] ({name})")
        out.append((name, view))
    unknown = sorted(set(photos) - {str(getattr(v, "view", "")) for v in views})
    if unknown:
        raise TextureError(f"photos {unknown}: no camera of that name in the reconstruction")
    if not out:
        raise TextureError("no photo matches a camera of the reconstruction")
    return out


def _checked_photo(name: str, view: CameraLike, image: Any) -> NDArray[np.uint8]:
    """A photo checked: an RGB uint8 image at a uniform scale of its camera's size."""
    photo = np.asarray(image)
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
    out: NDArray[np.uint8] = require(photo, np.uint8)
    return out


def _crop(
    photo: NDArray[np.uint8], view: CameraLike, vertices: NDArray[Any]
) -> tuple[NDArray[np.uint8], tuple[int, int]]:
    """The part of ``photo`` its texels can read: the skin's projected bounding box and
    a margin (bilinear reads and rounding), and its top-left pixel; the whole photo
    when the skin reaches behind the camera or the box is most of the photo."""
    h, w = photo.shape[:2]
    uv, z = project(vertices, view)
    if not len(z) or not (np.all(np.isfinite(uv)) and float(z.min()) > 1e-3):
        return photo, (0, 0)
    sx, sy = w / view.width, h / view.height
    x0 = min(max(0, math.floor(float(uv[:, 0].min()) * sx) - CROP_MARGIN_PX), w - 1)
    y0 = min(max(0, math.floor(float(uv[:, 1].min()) * sy) - CROP_MARGIN_PX), h - 1)
    x1 = max(min(w, math.ceil(float(uv[:, 0].max()) * sx) + CROP_MARGIN_PX), x0 + 1)
    y1 = max(min(h, math.ceil(float(uv[:, 1].max()) * sy) + CROP_MARGIN_PX), y0 + 1)
    if (x1 - x0) * (y1 - y0) > 0.8 * w * h:
        return photo, (0, 0)
    return np.ascontiguousarray(photo[y0:y1, x0:x1]), (x0, y0)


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


def _photo_weights(names: Sequence[str], region_weights: F32, angle_w: Sequence[F32]) -> list[F32]:
    """Each photo's weight at every texel, summing to 1 where any photo sees it: the
    region's photo (region-pair blend on the boundary bands) times the viewing angle;
    texels their regions' photos cannot see take the photos that see them best."""
    n = region_weights.shape[1]
    seen_any = np.any([w > 0 for w in angle_w], axis=0)
    weights = []
    for k, name in enumerate(names):
        region = region_weights[REGIONS.index(name)] if name in REGIONS else np.zeros(n, np.float32)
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


class _Sampler:
    """The native per-texel kernel for one model: visibility, viewing-angle weight and
    linear colour of given texels in one photo."""

    def __init__(self, model: Any, view_angle: bool) -> None:
        g = model.geometry
        self.vertices = require(g.vertices, np.float32)
        self.normals = require(g.normals, np.float32)
        self.hidden = _hidden_spheres(model)
        self.view_angle = view_angle
        self.occluders = _occluders(model)

    def depth_map(self, view: CameraLike) -> tuple[F32, float]:
        """What this camera saw of the skin and the eyes, on a coarser depth map eroded
        so texels just behind a silhouette count as hidden."""
        scale = min(1.0, DEPTH_MAP_PX / max(view.width, view.height))
        dw, dh = max(1, round(view.width * scale)), max(1, round(view.height * scale))
        rotation = np.asarray(view.rotation, np.float64)
        translation = np.asarray(view.translation, np.float64)
        small = Camera(rotation, translation, view.focal_px * scale, dw, dh)
        occluder_v, occluder_f = self.occluders
        depth = render_mesh(occluder_v, occluder_f, small, supersample=1, specular=0.0).depth
        return require(cv2.erode(depth, np.ones((3, 3), np.uint8)), np.float32), float(scale)

    def __call__(
        self, v: _View, corners: NDArray[np.uint32], bary: F32, shifts: F32 | None = None
    ) -> Any:
        cam = v.camera
        return _core.sample_texels(
            self.vertices,
            self.normals,
            corners,
            bary,
            self.hidden,
            require(np.asarray(cam.rotation, np.float64), np.float32),
            [float(c) for c in np.asarray(cam.translation, np.float64)],
            float(cam.focal_px),
            int(cam.width),
            int(cam.height),
            v.depth,
            v.depth_scale,
            v.photo,
            grazing_cos=GRAZING_COS,
            full_cos=FULL_COS,
            view_angle=self.view_angle,
            tolerance=DEPTH_TOLERANCE_M,
            photo_origin=v.origin,
            photo_size=v.full_size,
            shifts=shifts,
        )


def _register(
    model: Any,
    cams: Sequence[_View],
    sampler: _Sampler,
    size: int,
    rings: int,
    reference: int,
) -> tuple[list[F32 | None], registration.Registration]:
    """Register the photos' contributions to the reference photo's
    (:mod:`facesdk.registration`) on an atlas of at most :data:`registration.SIDE`
    texels: per photo, where its texels should read it (or None), and the report."""
    g = model.geometry
    lay = _model_layout(model, min(size, registration.SIDE), rings)
    side = lay.size
    corners = lay.corner
    bary = lay.bary
    v = np.asarray(g.vertices, np.float32)
    b0 = (1.0 - bary[:, 0] - bary[:, 1])[:, None]
    points = b0 * v[corners[:, 0]] + bary[:, :1] * v[corners[:, 1]] + bary[:, 1:] * v[corners[:, 2]]
    del v
    luminance: list[F32] = []
    angle_w: list[F32] = []
    for cam in cams:
        samples = sampler(cam, corners, bary)
        luminance.append(samples.colour @ LUMA.astype(np.float32))
        angle_w.append(samples.weight)
        del samples
    weights = _photo_weights([c.name for c in cams], lay.region_weights, angle_w)
    views = []
    for cam, lum, angle, weight in zip(cams, luminance, angle_w, weights, strict=True):
        uv, z = project(points, cam.camera)
        uv[z <= 1e-4] = np.nan
        views.append(registration.AtlasView(cam.name, lum, angle, weight, uv.astype(np.float32)))
    del luminance, angle_w, weights
    return registration.register(side, lay.index, points, views, reference)


def _chunks(layout: _Layout, rows_multiple: int) -> list[tuple[int, int]]:
    """Texel ranges of whole bands of ``rows_multiple`` texture rows, about
    :data:`CHUNK_TEXELS` texels each."""
    size = layout.size
    rows = max(rows_multiple, -(-CHUNK_TEXELS // size))
    rows = -(-rows // rows_multiple) * rows_multiple
    edges = np.searchsorted(layout.index, np.arange(0, size + rows, rows) * size)
    edges[-1] = len(layout.index)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]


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
    register: bool = True,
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
    gain_compensation, multiband, view_angle, register
        The extensions beyond the paper, each on by default (``register``: the photos'
        contributions registered to each other, the front photo's first, before they
        are blended, see :mod:`facesdk.registration`).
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
    timings = dict.fromkeys(("surface", "register", "sample", "weights", "blend", "fill"), 0.0)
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
        ("register", register),
    ):
        check_bool(value, flag, TextureError)
    named = _named_views(views, photos)
    g = _checked_model(model)
    sampler = _Sampler(model, view_angle)
    names = [name for name, _ in named]
    n_views = len(named)
    # Each photo is looked up once (a mapping may decode it from its file then), read
    # for the irises if it is the front one, and kept as the crop its texels can read.
    pupils = [model.landmarks[f"{s}_pupil"] for s in ("right", "left")]
    skin = np.asarray(g.vertices, np.float64)
    iris = None
    cams: list[_View] = []
    for name, view in named:
        photo = _checked_photo(name, view, photos[name])
        if name == "front":
            iris = _iris_colour(photo, view, pupils, _iris_radii_m(model))
        h, w = photo.shape[:2]
        part, origin = _crop(photo, view, skin)
        del photo
        depth, depth_scale = sampler.depth_map(view)
        cams.append(_View(name, view, part, origin, (w, h), depth, depth_scale))
    layout = _model_layout(model, size, blend_rings)
    n = len(layout.index)
    release_free_memory()  # what making the layout freed, in pieces
    timings["surface"] = time.perf_counter() - t0

    # Exposure: gains from every step-th texel, sampled on their own (each texel's
    # sample depends on that texel alone).
    reference = names.index("front") if "front" in names else 0
    gains = np.ones((n_views, 3))
    if gain_compensation and n_views > 1:
        t1 = time.perf_counter()
        step = max(1, n // 200_000)
        corners = layout.faces[layout.triangle[::step]]
        bary = np.ascontiguousarray(layout.bary[::step])
        subsamples = [sampler(v, corners, bary) for v in cams]
        timings["sample"] += time.perf_counter() - t1
        t2 = time.perf_counter()
        gains = _gains(
            np.stack([s.colour for s in subsamples], axis=1),
            np.stack([s.weight * (s.weight > 0.5) for s in subsamples], axis=1),
            reference,
        )
        del subsamples, corners, bary
        timings["weights"] += time.perf_counter() - t2
    gains32 = [gains[k].astype(np.float32) for k in range(n_views)]

    # Registration: where each photo's texels read it, so the photos agree before they
    # are blended.
    shifts: list[F32 | None] = [None] * n_views
    report = None
    if register and n_views > 1:
        t1 = time.perf_counter()
        shifts, report = _register(model, cams, sampler, size, blend_rings, reference)
        release_free_memory()
        timings["register"] = time.perf_counter() - t1

    # Chunks of texels: each photo's samples, the weights, the source, and the blend's
    # coarse sums (chunks of whole cells) or, without the two bands, the colour itself.
    two_band = multiband and n_views > 1
    factor = max(2, low_band_texels // 4)
    small = size // factor
    if two_band and small < 1:
        raise TextureError(
            f"low_band_texels: {low_band_texels} is too coarse for a {size}x{size} texture"
        )
    low = _LowBand.empty(factor, small, n_views) if two_band else None
    linear = np.zeros((size, size, 3), np.float32)
    linear_flat = linear.reshape(-1, 3)
    seen = np.zeros((size, size), bool)
    source = np.full((size, size), -1, np.int8)
    sees_any = [False] * n_views
    # Per chunk and photo: the texels it weighs (positions in the chunk), their colour
    # and weight, for the detail band once the low band is known.
    detail: list[list[tuple[NDArray[np.int32], F32, F32]]] = []
    chunks = _chunks(layout, factor if two_band else 1)
    for lo, hi in chunks:
        t1 = time.perf_counter()
        corners = layout.faces[layout.triangle[lo:hi]]
        bary = layout.bary[lo:hi]
        colours: list[F32] = []
        angle_w: list[F32] = []
        index = layout.index[lo:hi]
        shift_side = next((s.shape[0] for s in shifts if s is not None), 0)
        reads = registration.Reads.of(index, size, shift_side) if shift_side else None
        for k, v in enumerate(cams):
            shift = shifts[k]
            offsets = (
                None if shift is None or reads is None else registration.shifts_at(shift, reads)
            )
            samples = sampler(v, corners, bary, offsets)
            colours.append(samples.colour)
            angle_w.append(samples.weight)
            sees_any[k] = sees_any[k] or bool((samples.weight > 0).any())
        del samples, corners, reads, offsets
        t2 = time.perf_counter()
        timings["sample"] += t2 - t1
        weights = _photo_weights(names, layout.region_weights_at(lo, hi), angle_w)
        for k in range(n_views):
            colours[k] *= gains32[k]
        seen_any = np.any([w > 0 for w in angle_w], axis=0)
        texels = index[seen_any]
        seen.reshape(-1)[texels] = True
        best = np.argmax(np.stack(weights), axis=0).astype(np.int8)
        source.reshape(-1)[texels] = best[seen_any]
        del texels, best, seen_any
        t3 = time.perf_counter()
        timings["weights"] += t3 - t2
        if low is not None:
            low.add(_cells(index, size, factor, small), colours, weights, angle_w)
            parts = []
            for colour, weight in zip(colours, weights, strict=True):
                at = np.flatnonzero(weight != 0).astype(np.int32)
                parts.append((at, colour[at], weight[at]))
            detail.append(parts)
        else:
            sharp = np.zeros((hi - lo, 3), np.float32)
            for k in range(n_views):
                sharp += weights[k][:, None] * colours[k]
            linear_flat[index] = sharp
            del sharp
        del colours, angle_w, weights, index
        timings["blend"] += time.perf_counter() - t3
    for k, v in enumerate(cams):
        if not sees_any[k]:
            raise TextureError(f"photo {v.name!r}: its camera sees nothing of the head")
    del cams
    release_free_memory()  # the photos

    if low is not None:
        # Two-band blending: detail with the sharp weights, and the low frequencies
        # (variations wider than about low_band_texels) with the weights low-passed
        # alike, so seams in exposure and shading spread over a wide band while detail
        # stays sharp: Σ_k w_k (c_k − low_k) + Σ_k w̃_k low_k / Σ_k w̃_k.
        t3 = time.perf_counter()
        lows, blended = low.blend(2.0)
        del low
        for k, ((lo, hi), parts) in enumerate(zip(chunks, detail, strict=True)):
            index = layout.index[lo:hi]
            cells = _cells(index, size, factor, small)
            sharp = blended[cells]
            for (at, colour, weight), low_k in zip(parts, lows, strict=True):
                sharp[at] += weight[:, None] * (colour - low_k[cells[at]])
            linear_flat[index] = sharp
            parts.clear()
            if k % 4 == 3:
                release_free_memory()  # the image fills as the samples go
        del detail, lows, blended
        timings["blend"] += time.perf_counter() - t3
    release_free_memory()  # the samples' memory, before the fill's full-size planes

    t4 = time.perf_counter()
    np.clip(linear, 0.0, 1.0, out=linear)
    linear = _push_pull(linear, seen.astype(np.float32), overwrite=True)
    image = linear_to_srgb8(linear)
    del linear, linear_flat
    timings["fill"] = time.perf_counter() - t4
    timings["total"] = time.perf_counter() - t0
    return Texture(image, seen, source, tuple(names), gains, iris, timings, report)
