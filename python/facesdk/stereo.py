"""The face's surface from the photos themselves: where two photos see the same skin,
it lies where they agree.

The 14 points say where the eyes, the nose, the mouth and the ears are, and the
outlines how high and long the head is; neither says how full the cheeks are, how deep
the eyes sit or how the temples turn, and a generic face left there lies millimetres
off the person's. Every photo that sees a patch of skin sees it at one depth only,
where its colours agree with the other photos' (skin has freckles, pores and shading to
agree on):

1. **Points.** Skin points of the face about :data:`SPACING_M` apart (not the lids,
   the eye openings or the lips' meeting line, whose skin moves or hides), each with its
   normal, and the photos that see it: facing it (within ``acos(MIN_COS)``) and not
   hidden by other skin (the model rendered with each photo's camera).
2. **Search.** A small square of the point's tangent plane (:data:`PATCH_M` across,
   :data:`PATCH_N` × :data:`PATCH_N` samples) is moved along the normal, from
   :data:`SEARCH_M` inside to as far outside; at each offset it is projected into each
   photo that sees the point and the photos' brightness compared, pair by pair, by
   normalized cross-correlation (so exposure and white balance do not matter). The
   offset where they agree best, to a fraction of a step, is the point's measure when
   they agree well (:data:`MIN_SCORE`) and clearly better there than
   :data:`MARGIN_M` away (:data:`MIN_MARGIN`).
3. **Fit.** The skin and what moves with it move by one smooth field (Gaussian, of
   width :data:`SIGMA_M`) through the measured offsets, weighted by how well the photos
   agree, and through zero at the 14 landmarks (held where the reconstruction put
   them); points the field cannot follow (farther than :data:`OUTLIER_M` or three
   robust spreads from it) are left out and the field fitted again. Moves are capped at
   :data:`MAX_MOVE_M`. Two rounds, the second on the moved face.

The report says how many points were measured and how far the photos put the surface
from the model's, before and after.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import AdaptationError

__all__ = ["WORK_SIDE", "SurfaceFit", "SurfaceRound", "fit_surface", "work_photo"]

Array = NDArray[np.float64]

#: Longer side, in pixels, at which the photos are compared (a phone photo of a face at
#: arm's length: about 0.15 mm a pixel).
WORK_SIDE = 1600
#: The measured points' spacing on the face (metres).
SPACING_M = 0.003
#: The compared patch: its side (metres) and samples along it.
PATCH_M, PATCH_N = 0.005, 7
#: The search along each point's normal: this far either way (metres), in steps of this.
SEARCH_M, STEP_M = 0.006, 0.0005
#: A photo sees a point when its normal faces the camera at least this much (cosine).
MIN_COS = 0.3
#: A point is measured when the photos agree this well at its best offset (mean
#: correlation), and by this much better than anywhere ``MARGIN_M`` from it.
MIN_SCORE, MIN_MARGIN, MARGIN_M = 0.6, 0.05, 0.0015
#: The field: Gaussian of this width, its centres this far apart, this ridge.
SIGMA_M, CENTRE_SPACING_M, RIDGE = 0.010, 0.010, 1.0
#: The landmarks' weight against a measured point's.
LANDMARK_WEIGHT = 200.0
#: A measure farther than this (or three robust spreads) from the field is left out.
OUTLIER_M = 0.0015
#: No skin moves farther than this.
MAX_MOVE_M = 0.008
ROUNDS = 2
#: Points measured together (bounds the memory the patches take).
CHUNK = 256


@dataclass(frozen=True)
class SurfaceRound:
    """One round: the points the photos measured and used, and the median distance
    (mm) at which they put the surface from the model's."""

    points: int
    measured: int
    used: int
    median_mm: float


@dataclass(frozen=True)
class SurfaceFit:
    """How the face's surface was fitted to the photos (:func:`fit_surface`)."""

    parts: list[Array] = field(repr=False)
    rounds: tuple[SurfaceRound, ...]
    after_mm: float
    seconds: float
    notes: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        if not self.rounds:
            return [*self.notes] or ["no skin seen by two photos"]
        first = self.rounds[0]
        after = "" if math.isnan(self.after_mm) else f"{self.after_mm:.2f} mm after "
        if not first.used:
            return [
                f"{first.measured} of {first.points} face points measured by the photos: "
                "too few, the face stays as it was",
                *self.notes,
            ]
        text = (
            f"{first.measured} of {first.points} face points measured by the photos, "
            f"{first.median_mm:.2f} mm from the model (median) before, "
            f"{after or 'not measured after '}({self.seconds:.1f} s)"
        )
        return [text, *self.notes]


def work_photo(photo: NDArray[np.uint8], camera: Any) -> NDArray[np.uint8]:
    """``photo`` shrunk so that its longer side is at most :data:`WORK_SIDE` (the size
    :func:`fit_surface` compares photos at; it takes any uniform scale of the camera's
    image)."""
    import cv2  # noqa: PLC0415

    scale = min(1.0, WORK_SIDE / max(camera.width, camera.height))
    if scale >= 1.0 and photo.shape[1] == camera.width:
        return photo
    size = (max(1, round(camera.width * scale)), max(1, round(camera.height * scale)))
    return np.asarray(cv2.resize(photo, size, interpolation=cv2.INTER_AREA), np.uint8)


def _gray(photo: NDArray[np.uint8]) -> NDArray[np.float32]:
    """A photo's brightness (0-255), a little blurred so that a patch's samples, a pixel
    or two apart, do not alias."""
    import cv2  # noqa: PLC0415

    g = cv2.cvtColor(np.ascontiguousarray(photo[..., :3]), cv2.COLOR_RGB2GRAY)
    return np.asarray(cv2.GaussianBlur(g.astype(np.float32), (0, 0), 0.8), np.float32)


def _sample(image: NDArray[np.float32], xy: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
    """Bilinear samples of ``image`` at pixel positions xy (n, 2); NaN off it."""
    import cv2  # noqa: PLC0415

    n = len(xy)
    width = 4096
    rows = max(1, -(-n // width))
    pad = rows * width - n
    mx = np.concatenate([xy[:, 0], np.full(pad, -1e4)]).astype(np.float32).reshape(rows, width)
    my = np.concatenate([xy[:, 1], np.full(pad, -1e4)]).astype(np.float32).reshape(rows, width)
    out = cv2.remap(
        image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=math.nan
    )
    result: NDArray[np.float32] = np.asarray(out, np.float32).reshape(-1)[:n]
    return result


def _seen(
    vertices: Array,
    faces: NDArray[Any],
    points: Array,
    normals: Array,
    cam: Any,
) -> NDArray[np.bool_]:
    """Which ``points`` (on the skin ``vertices``/``faces``) the camera sees: facing it
    and the skin in front of them at their pixel."""
    from .render import project  # noqa: PLC0415
    from .silhouette import _render  # noqa: PLC0415

    r = _render(vertices, faces, cam)
    uv, z = project(points, cam)
    h, w = r.triangle.shape
    ij = np.floor(uv).astype(np.int64)
    inside = (z > 0) & (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < w) & (ij[:, 1] < h)
    out = np.zeros(len(points), bool)
    k = np.flatnonzero(inside)
    tri = r.triangle[ij[k, 1], ij[k, 0]]
    hit = tri >= 0
    k, tri = k[hit], tri[hit]
    bary = r.barycentric[ij[k, 1], ij[k, 0]].astype(np.float64)
    weights = np.column_stack([1 - bary.sum(axis=1), bary])
    front = np.einsum("kj,kjd->kd", weights, vertices[np.asarray(faces, np.int64)[tri]])
    out[k] = np.linalg.norm(front - points[k], axis=1) < 0.002
    centre = -np.asarray(cam.rotation, np.float64).T @ np.asarray(cam.translation, np.float64)
    to_cam = centre - points
    to_cam /= np.maximum(np.linalg.norm(to_cam, axis=1, keepdims=True), 1e-12)
    facing: NDArray[np.bool_] = np.einsum("kd,kd->k", to_cam, normals) > MIN_COS
    return out & facing


def _patch_pixels(
    points: Array, normals: Array, patch: Array, offsets: Array, cam: Any
) -> NDArray[np.float32]:
    """(m * O * K, 2): where each point's patch (m, K, 3) lies in ``cam``'s image at
    each offset along its normal. The camera frame is linear in the three parts, so each
    is turned once and the (m, O, K) positions are sums of them."""
    rot = np.asarray(cam.rotation, np.float64).T
    a = (points @ rot + np.asarray(cam.translation, np.float64)).astype(np.float32)
    b = (normals @ rot).astype(np.float32)
    c = (patch @ rot).astype(np.float32)
    q = (
        a[:, None, None, :]
        + offsets.astype(np.float32)[None, :, None, None] * b[:, None, None, :]
        + c[:, None, :, :]
    ).reshape(-1, 3)
    uv = q[:, :2] * (np.float32(cam.focal_px) / q[:, 2:3])
    uv += np.array([cam.width / 2.0, cam.height / 2.0], np.float32)
    out: NDArray[np.float32] = uv
    return out


def _measure(
    points: Array,
    normals: Array,
    seen: Sequence[NDArray[np.bool_]],
    cams: Sequence[Any],
    grays: Sequence[NDArray[np.float32]],
    search_m: float,
) -> tuple[Array, Array]:
    """Each point's offset along its normal (metres) where the photos that see it agree
    best, and how well they agree there (NaN where fewer than two photos see it, or
    they do not agree clearly)."""
    n = len(points)
    offsets = np.arange(-search_m, search_m + 0.5 * STEP_M, STEP_M)
    # The patch: a square of the tangent plane.
    helper = np.where(np.abs(normals[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    t1 = np.cross(helper, normals)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    g = np.linspace(-0.5 * PATCH_M, 0.5 * PATCH_M, PATCH_N)
    gu, gv = (a.reshape(-1) for a in np.meshgrid(g, g))
    patch = gu[None, :, None] * t1[:, None, :] + gv[None, :, None] * t2[:, None, :]  # (n, K, 3)
    total = np.zeros((n, len(offsets)))
    pairs = np.zeros(n)
    # A chunk of points at a time: its patches at every offset in every photo (a few
    # megabytes), then the photos' agreement pair by pair.
    for lo in range(0, n, CHUNK):
        rows = np.arange(lo, min(lo + CHUNK, n))
        samples: list[NDArray[np.float32] | None] = []
        for cam, gray, mask in zip(cams, grays, seen, strict=True):
            k = mask[rows]
            if not k.any():
                samples.append(None)
                continue
            uv = _patch_pixels(points[rows[k]], normals[rows[k]], patch[rows[k]], offsets, cam)
            vals = _sample(gray, uv).reshape(int(k.sum()), len(offsets), len(gu))
            # Zero mean and unit length per patch: the correlation is then a dot product.
            vals -= vals.mean(axis=2, keepdims=True)
            vals /= np.sqrt(np.sum(vals * vals, axis=2, keepdims=True) + 1e-3)
            full = np.full((len(rows), len(offsets), len(gu)), np.nan, np.float32)
            full[k] = vals
            samples.append(full)
        for a in range(len(cams)):
            for b in range(a + 1, len(cams)):
                sa, sb = samples[a], samples[b]
                if sa is None or sb is None:
                    continue
                both = seen[a][rows] & seen[b][rows]
                if not both.any():
                    continue
                ncc = np.sum(sa[both] * sb[both], axis=2)
                ok = np.isfinite(ncc).all(axis=1)
                at = rows[both][ok]
                total[at] += ncc[ok]
                pairs[at] += 1
    score = total / np.maximum(pairs, 1)[:, None]
    best = np.argmax(score, axis=1)
    peak = score[np.arange(n), best]
    far = np.abs(offsets[None, :] - offsets[best][:, None]) > MARGIN_M
    second = np.where(far, score, -np.inf).max(axis=1)
    inner = (best > 0) & (best < len(offsets) - 1)
    good = (pairs > 0) & inner & (peak >= MIN_SCORE) & (peak - second >= MIN_MARGIN)
    # The peak to a fraction of a step: the parabola through it and its neighbours.
    i = np.clip(best, 1, len(offsets) - 2)
    s0, s1, s2 = (score[np.arange(n), i + d] for d in (-1, 0, 1))
    den = s0 - 2 * s1 + s2
    shift = np.where(den < 0, 0.5 * (s0 - s2) / np.where(den < 0, den, -1.0), 0.0)
    offset = offsets[best] + np.clip(shift, -0.5, 0.5) * STEP_M
    return np.where(good, offset, np.nan), np.where(good, peak, np.nan)


def fit_surface(
    parts: Sequence[Array],
    faces: NDArray[Any],
    normals: Callable[[Array], Array],
    candidates: NDArray[np.int64],
    landmarks: Array,
    cameras: Sequence[Any],
    photos: Mapping[str, NDArray[np.uint8]],
    *,
    reach: Callable[[Array], Array] | None = None,
) -> SurfaceFit:
    """Move ``parts`` (the skin first, then what moves with it) so the skin's face meets
    the photos (see the module's notes).

    Parameters
    ----------
    parts
        Vertex arrays (n_i, 3); ``parts[0]`` is the skin, whose ``faces`` are rendered.
    normals
        The skin's vertex normals, from its vertices.
    candidates
        The skin vertices that may be measured (the face, without the lids, the eye
        openings and the lips' meeting line).
    landmarks : (14, 3)
        Held where they are.
    cameras, photos
        Each photo's camera (a ``view`` name, as ``Reconstruction.views``) and its RGB
        photo by view name, at any uniform scale of the camera's size.
    reach
        How much of the field (0-1) each point (n, 3) takes: where the skin must not
        move (around the eyes, whose lids are fitted later), 0.
    """
    from .render import photo_camera  # noqa: PLC0415
    from .silhouette import _apply, _centres, _smooth_field  # noqa: PLC0415

    t0 = time.perf_counter()
    moved = [np.array(p, np.float64) for p in parts]
    cams, grays = [], []
    for cam in cameras:
        name = getattr(cam, "view", "")
        if name == "extra" or name not in photos:
            continue
        scaled, photo = photo_camera(cam, photos[name], AdaptationError, name)
        cams.append(scaled)
        grays.append(_gray(photo))
    if len(cams) < 2:
        return SurfaceFit(moved, (), math.nan, 0.0, ("fewer than two photos: not fitted",))
    # About evenly spaced points of the face.
    skin = moved[0]
    chosen = _spaced(skin[candidates], SPACING_M)
    index = np.asarray(candidates, np.int64)[chosen]
    if len(index) < 20:
        return SurfaceFit(moved, (), math.nan, 0.0, ("no face skin to measure: not fitted",))
    rounds: list[SurfaceRound] = []
    after = math.nan
    centres = _centres(skin[index], CENTRE_SPACING_M)
    for k in range(ROUNDS + 1):
        skin = moved[0]
        pts = skin[index]
        nrm = normals(skin)[index]
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        seen = [_seen(skin, faces, pts, nrm, cam) for cam in cams]
        offset, peak = _measure(pts, nrm, seen, cams, grays, SEARCH_M if k == 0 else SEARCH_M / 2)
        ok = np.isfinite(offset)
        median_mm = float(np.median(np.abs(offset[ok]))) * 1000 if ok.any() else math.nan
        if k == ROUNDS:
            after = median_mm
            break
        if ok.sum() < 20:
            rounds.append(SurfaceRound(len(index), int(ok.sum()), 0, median_mm))
            after = median_mm if k else after
            break
        p, v = pts[ok], offset[ok, None] * nrm[ok]
        w = np.clip((peak[ok] - MIN_SCORE) / (1.0 - MIN_SCORE), 0.1, 1.0)
        keep = np.ones(len(p), bool)
        for _ in range(2):
            all_p = np.vstack([landmarks, p[keep]])
            all_v = np.vstack([np.zeros_like(landmarks), v[keep]])
            all_w = np.concatenate([np.full(len(landmarks), LANDMARK_WEIGHT), w[keep]])
            coef = _smooth_field(centres, all_p, all_v, all_w, SIGMA_M, RIDGE)
            res = np.linalg.norm(_apply(p, centres, coef, SIGMA_M) - v, axis=1)
            spread = 1.4826 * float(np.median(res[keep]))
            keep = res <= max(OUTLIER_M, 3.0 * spread)
        rounds.append(SurfaceRound(len(index), int(ok.sum()), int(keep.sum()), median_mm))
        for part in moved:
            d = _apply(part, centres, coef, SIGMA_M)
            if reach is not None:
                d *= reach(part)[:, None]
            length = np.linalg.norm(d, axis=1, keepdims=True)
            d *= np.minimum(1.0, MAX_MOVE_M / np.maximum(length, 1e-12))
            np.add(part, d, out=part)
    return SurfaceFit(moved, tuple(rounds), after, time.perf_counter() - t0)


def _spaced(points: Array, spacing: float) -> NDArray[np.int64]:
    """Indices of about evenly spaced points of ``points``: one per cell of a grid of
    that spacing (the one nearest the cell's centre)."""
    cell = np.floor(points / spacing).astype(np.int64)
    centre = (cell + 0.5) * spacing
    dist = np.linalg.norm(points - centre, axis=1)
    order = np.lexsort((dist, cell[:, 2], cell[:, 1], cell[:, 0]))
    c = cell[order]
    first = np.ones(len(order), bool)
    first[1:] = np.any(c[1:] != c[:-1], axis=1)
    out: NDArray[np.int64] = np.sort(order[first])
    return out
