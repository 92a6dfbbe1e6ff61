"""Shape from the photos' outlines: what the 14 points cannot say (how high and long the
head is, the forehead's slope, the nose bridge, the jaw line, the chin, the hair's
volume), read from where the person ends in each photo.

1. **Segmentation.** In each photo the person is cut out by OpenCV's GrabCut, seeded by a
   trimap from the model adapted to the 14 points, projected with that photo's camera:
   more than :data:`INNER_M` inside its outline, surely the person (so its colours,
   hair included, are learnt); more than :data:`BAND_M` outside (enough for hair and
   for a generic skull that is centimetres off), surely background; between, GrabCut
   decides from the colours. It runs at :data:`WORK_SIDE` pixels (the
   longer side), about 0.3 mm per pixel for a phone photo at arm's length. A user's own
   mask (``marks.json``'s ``images[].mask``) replaces it.
2. **Constraints.** Along the model's projected outline, every few pixels, the 2-D
   distance to the person's outline (signed: out or in) is a wanted displacement of the
   surface point there, perpendicular to the camera's axis, in metres at that point's
   depth. Outline points below the chin (the neck's cut, the shoulders in the photo)
   and at the picture's border are not used.
3. **Fit.** The skin, the control mesh and the mouth move by one smooth field of space,
   the biharmonic spline of :func:`facesdk.adapt`, through zero at the 14 landmarks
   (they stay where the reconstruction put them) and through the wanted displacements,
   relaxed, elsewhere; three rounds, each on the moved model's own outlines.
4. **Robustness.** A displacement over :data:`MAX_STEP_M` is a segment's error, not the
   head's shape, and is dropped; a photo whose displacements disagree with the other
   photos' (median beyond three times theirs and 5 mm) is left out and reported.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .landmarks import LANDMARK_INDEX

__all__ = [
    "BAND_M",
    "INNER_M",
    "MAX_STEP_M",
    "WORK_SIDE",
    "OutlineFit",
    "OutlineView",
    "fit_outlines",
    "segment",
    "work_photo",
]

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

#: Longer side, in pixels, at which the photos are segmented and compared.
WORK_SIDE = 800
#: The seed of the random generator GrabCut draws from (see :func:`segment`).
GRABCUT_SEED = 12345
#: Width of GrabCut's undecided band outside the model's outline, in metres ...
BAND_M = 0.03
#: ... and inside it: the person's colours (skin, hair) are learnt from what lies deeper.
INNER_M = 0.008
#: The largest displacement one outline point may ask for in one round, in metres.
MAX_STEP_M = 0.025
#: Spacing of the outline points, in pixels at :data:`WORK_SIDE`.
STEP_PX = 5
#: The displacement field: Gaussians of this width (metres) ...
SIGMA_M = 0.03
#: ... centred about this far apart over the skin ...
CENTRE_SPACING_M = 0.015
#: ... fitted with this ridge (relative to one outline point's weight of 1) ...
RIDGE = 0.3
#: ... and the 14 landmarks held this much harder than an outline point.
LANDMARK_WEIGHT = 200.0
ROUNDS = 3


@dataclass(frozen=True, eq=False)
class OutlineView:
    """One photo's outline and how the model met it.

    Attributes
    ----------
    view : str
    mask : (h, w) bool
        The person, at ``scale`` times the photo's size.
    scale : float
    source : str
        ``"grabcut"`` or ``"file"``.
    used : bool
        Whether its constraints took part (False: it disagreed with the other photos).
    before_px, after_px : float
        Median distance, in pixels at ``scale``, between the model's outline and the
        person's, before and after the fit (NaN when it has no usable outline).
    iou_before, iou_after : float
        Intersection over union of the model's and the person's masks above the chin.
    """

    view: str
    mask: Mask
    scale: float
    source: str
    used: bool = True
    before_px: float = math.nan
    after_px: float = math.nan
    iou_before: float = math.nan
    iou_after: float = math.nan
    camera: Any = None


@dataclass(frozen=True, eq=False)
class OutlineFit:
    """What :func:`fit_outlines` did: the moved parts and a report per photo."""

    parts: list[Array]
    views: list[OutlineView] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


class _Cam:
    """A camera scaled to the working size."""

    def __init__(self, cam: Any, scale: float) -> None:
        self.rotation = np.asarray(cam.rotation, np.float64)
        self.translation = np.asarray(cam.translation, np.float64)
        self.focal_px = float(cam.focal_px) * scale
        self.width = max(1, round(cam.width * scale))
        self.height = max(1, round(cam.height * scale))


def _work_scale(cam: Any) -> float:
    return min(1.0, WORK_SIDE / max(cam.width, cam.height))


def _render(vertices: Array, faces: NDArray[Any], cam: _Cam) -> Any:
    from .render import render_mesh  # noqa: PLC0415

    return render_mesh(
        vertices.astype(np.float32),
        faces,
        cam,
        supersample=1,
        lights=[],
        ambient=1.0,
        cull_back_faces=False,
    )


def work_photo(photo: NDArray[np.uint8], camera: Any) -> NDArray[np.uint8]:
    """``photo`` shrunk to the size :func:`fit_outlines` segments it at (the camera's
    image with its longer side :data:`WORK_SIDE`), as :func:`fit_outlines` shrinks it;
    given a photo at that size already, :func:`fit_outlines` uses it as it is. A caller
    that holds the shrunk photos need not keep the full ones in memory."""
    import cv2  # noqa: PLC0415

    wc = _Cam(camera, _work_scale(camera))
    return np.asarray(
        cv2.resize(photo, (wc.width, wc.height), interpolation=cv2.INTER_AREA), np.uint8
    )


def _px_per_m(cam: _Cam, vertices: Array) -> float:
    depth = float(np.median(vertices @ cam.rotation[2] + cam.translation[2]))
    return cam.focal_px / max(depth, 1e-6)


def segment(
    photo: NDArray[np.uint8], model_mask: Mask, band_px: int, inner_px: int | None = None
) -> Mask:
    """The person in ``photo`` (RGB, at the size of ``model_mask``) by GrabCut, seeded
    by the model's projected mask: eroded by ``inner_px`` (default ``band_px``), surely
    the person; dilated by
    it, beyond surely background; between, decided by GrabCut."""
    import cv2  # noqa: PLC0415

    band_px = max(2, int(band_px))
    inner_px = band_px if inner_px is None else max(1, int(inner_px))
    m = model_mask.astype(np.uint8)

    def disc(r: int) -> Any:
        return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))

    inner = cv2.erode(m, disc(inner_px))
    outer = cv2.dilate(m, disc(band_px))
    trimap = np.full(m.shape, cv2.GC_BGD, np.uint8)
    trimap[outer > 0] = cv2.GC_PR_BGD
    trimap[m > 0] = cv2.GC_PR_FGD
    trimap[inner > 0] = cv2.GC_FGD
    if not (trimap == cv2.GC_FGD).any() or not (trimap == cv2.GC_BGD).any():
        return np.array(model_mask, bool)
    # GrabCut runs on the band's bounding box and a margin of background around it: what
    # lies beyond is background already.
    rows = np.flatnonzero(outer.any(axis=1))
    cols = np.flatnonzero(outer.any(axis=0))
    margin = 2 * band_px
    y0, y1 = max(0, rows[0] - margin), min(m.shape[0], rows[-1] + margin + 1)
    x0, x1 = max(0, cols[0] - margin), min(m.shape[1], cols[-1] + margin + 1)
    crop = trimap[y0:y1, x0:x1].copy()
    if not (crop == cv2.GC_BGD).any():
        crop[0, :] = cv2.GC_BGD
    bgr = np.ascontiguousarray(photo[y0:y1, x0:x1, ::-1])
    bg_model = np.zeros((1, 65), np.float64)
    fg_model = np.zeros((1, 65), np.float64)
    # GrabCut seeds its colour models by k-means from the thread's random generator:
    # seeded here, the same photo gives the same outline whichever thread runs it.
    cv2.setRNGSeed(GRABCUT_SEED)
    cv2.grabCut(bgr, crop, (0, 0, 0, 0), bg_model, fg_model, 3, cv2.GC_INIT_WITH_MASK)
    trimap[:] = cv2.GC_BGD
    trimap[y0:y1, x0:x1] = crop
    person = ((trimap == cv2.GC_FGD) | (trimap == cv2.GC_PR_FGD)).astype(np.uint8)
    # The component that holds the sure part, its holes filled.
    count, labels, _stats, _ = cv2.connectedComponentsWithStats(person, connectivity=8)
    if count > 1:
        overlap = np.bincount(labels[inner > 0], minlength=count)
        overlap[0] = 0
        person = (labels == int(np.argmax(overlap))).astype(np.uint8)
    holes = 1 - person
    count, labels, _, _ = cv2.connectedComponentsWithStats(holes, connectivity=4)
    border = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])))
    fill = np.isin(labels, [i for i in range(1, count) if i not in border])
    out: Mask = (person > 0) | fill
    return out


def _sdf(mask: Mask) -> NDArray[np.float32]:
    """Signed distance to the mask's outline in pixels: positive outside."""
    import cv2  # noqa: PLC0415

    m = mask.astype(np.uint8)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    # The outline runs between pixels: half a pixel from the pixels on either side.
    out: NDArray[np.float32] = np.where(m > 0, 0.5 - inside, outside - 0.5).astype(np.float32)
    # An empty or full mask has no outline: its distances are OpenCV's "infinity".
    return np.clip(out, -1e4, 1e4)


def _sample(image: NDArray[Any], xy: Array) -> Array:
    """Bilinear samples of ``image`` at pixel-centre coordinates ``xy`` (n, 2)."""
    h, w = image.shape
    x = np.clip(xy[:, 0] - 0.5, 0, w - 1.001)
    y = np.clip(xy[:, 1] - 0.5, 0, h - 1.001)
    x0, y0 = x.astype(int), y.astype(int)
    fx, fy = x - x0, y - y0
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    out: Array = (top * (1 - fy) + bottom * fy).astype(np.float64)
    return out


@dataclass
class _Constraints:
    points: Array
    moves: Array
    px: Array  # the 2-D distances, pixels at the working scale


def _constraints(
    vertices: Array,
    faces: NDArray[Any],
    cam: _Cam,
    person: Mask,
    below: Callable[[Array], NDArray[np.bool_]],
) -> tuple[_Constraints, Mask]:
    """The outline constraints of one photo, and the model's mask there."""
    import cv2  # noqa: PLC0415

    r = _render(vertices, faces, cam)
    model = r.triangle >= 0
    contours, _ = cv2.findContours(model.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    empty = _Constraints(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    if not contours:
        return empty, model
    contour = max(contours, key=len)[::STEP_PX, 0, :]  # (k, 2) x, y integer pixels
    h, w = model.shape
    keep = (
        (contour[:, 0] > 2)
        & (contour[:, 0] < w - 3)
        & (contour[:, 1] > 2)
        & (contour[:, 1] < h - 3)
    )
    contour = contour[keep]
    if len(contour) == 0:
        return empty, model
    tri = r.triangle[contour[:, 1], contour[:, 0]]
    bary = r.barycentric[contour[:, 1], contour[:, 0]].astype(np.float64)
    weights = np.column_stack([1 - bary.sum(axis=1), bary])
    corners = vertices[np.asarray(faces, np.int64)[tri]]
    points = np.einsum("kj,kjd->kd", weights, corners)
    centres = contour.astype(np.float64) + 0.5
    sdf_model = cv2.GaussianBlur(_sdf(model), (0, 0), 2.0)
    gy, gx = np.gradient(sdf_model)
    normal = np.column_stack([_sample(gx, centres), _sample(gy, centres)])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    # > 0: the model's outline (at -sdf_model from the point) is outside the person's.
    gap = _sample(cv2.GaussianBlur(_sdf(person), (0, 0), 1.0), centres) - _sample(
        sdf_model, centres
    )
    cam_pts = points @ cam.rotation.T + cam.translation
    depth = cam_pts[:, 2]
    shift_px = -gap[:, None] * normal
    move_cam = np.column_stack([shift_px * (depth / cam.focal_px)[:, None], np.zeros(len(depth))])
    moves = move_cam @ cam.rotation
    ok = ~below(points) & (np.linalg.norm(moves, axis=1) <= MAX_STEP_M) & (depth > 0)
    return _Constraints(points[ok], moves[ok], gap[ok]), model


def _iou(a: Mask, b: Mask) -> float:
    union = int(np.count_nonzero(a | b))
    return float(np.count_nonzero(a & b)) / union if union else math.nan


def _centres(points: Array, spacing: float) -> Array:
    """About evenly spaced points of ``points`` (a greedy farthest-point sample)."""
    rng = np.random.default_rng(0)
    chosen = [int(rng.integers(len(points)))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    while dist.max() > spacing and len(chosen) < 4000:
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(points - points[i], axis=1))
    out: Array = points[chosen]
    return out


def _kernel(a: Array, b: Array, sigma: float) -> Array:
    d2 = np.sum(a * a, axis=1)[:, None] + np.sum(b * b, axis=1)[None] - 2.0 * a @ b.T
    out: Array = np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma * sigma))
    return out


def _smooth_field(
    centres: Array, points: Array, values: Array, weights: Array, sigma: float, ridge: float
) -> Array:
    """Weights (m, 3) of the Gaussian field ``F(x) = Σ_j w_j exp(-|x - c_j|² / 2σ²)``
    that best meets ``values`` at ``points`` (weighted least squares, ridge on w). A
    Gaussian field dies away from its data, so the head moves only where an outline
    asks it to."""
    K = _kernel(points, centres, sigma)
    A = K.T @ (K * weights[:, None]) + ridge * np.eye(len(centres))
    out: Array = np.linalg.solve(A, K.T @ (values * weights[:, None]))
    return out


#: The field is evaluated within this many widths of its centres' box; beyond, its
#: Gaussians are below exp(-12.5), a few millionths of a weight.
FIELD_REACH = 5.0


def _apply(points: Array, centres: Array, w: Array, sigma: float) -> Array:
    """The field of weights ``w`` (:func:`_smooth_field`) at ``points``, in float32
    (its values are displacements of metres; float32 keeps them to nanometres) and only
    near its centres."""
    out = np.zeros_like(points)
    reach = FIELD_REACH * sigma
    lo, hi = centres.min(axis=0) - reach, centres.max(axis=0) + reach
    near = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))
    c32, w32 = centres.astype(np.float32), w.astype(np.float32)
    inv = np.float32(-0.5 / (sigma * sigma))
    for start in range(0, len(near), 8192):  # bounded memory: 8192 × centres
        rows = near[start : start + 8192]
        a = points[rows].astype(np.float32)
        d2 = np.sum(a * a, axis=1)[:, None] + np.sum(c32 * c32, axis=1)[None] - 2.0 * a @ c32.T
        out[rows] = np.exp(np.maximum(d2, 0.0) * inv) @ w32
    return out


def _side_by_side(job: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """``job`` of each item, in order, run side by side (OpenCV and the renderer
    release the GIL) on up to four threads, the calling thread one of them: what a
    helper thread frees stays with that thread's heap for good (glibc returns a
    thread's free memory to the system only beyond a threshold of tens of
    megabytes), while the calling thread's goes back to the main heap, which can give
    it back (:func:`facesdk._memory.release_free_memory`)."""
    results: list[Any] = [None] * len(items)
    order = iter(range(len(items)))
    lock = threading.Lock()

    def drain() -> None:
        while True:
            with lock:
                k = next(order, None)
            if k is None:
                return
            results[k] = job(items[k])

    helpers = min(4, os.cpu_count() or 1, len(items)) - 1
    if helpers < 1:
        drain()
        return results
    with ThreadPoolExecutor(max_workers=helpers) as pool:
        running = [pool.submit(drain) for _ in range(helpers)]
        try:
            drain()
        finally:
            for task in running:
                task.exception()  # wait for each; an exception is raised below
        for task in running:
            task.result()
    return results


def fit_outlines(
    parts: Sequence[Array],
    faces: NDArray[Any],
    landmarks: Array,
    cameras: Sequence[Any],
    photos: Mapping[str, NDArray[np.uint8]],
    *,
    masks: Mapping[str, Mask] | None = None,
    head_axes: Array,
    chin_height: float,
) -> OutlineFit:
    """Move ``parts`` (the skin first, then what moves with it) so the skin's outline in
    each photo meets the person's (see the module's notes).

    Parameters
    ----------
    parts
        Vertex arrays (n_i, 3); ``parts[0]`` is the skin, whose ``faces`` are rendered.
    landmarks : (14, 3)
        Held where they are.
    cameras
        Each photo's camera (a ``view`` name, ``rotation``, ``translation``,
        ``focal_px``, ``width``, ``height``), such as ``Reconstruction.views``.
    photos
        RGB photos by view name, at any uniform scale of their camera's size.
    masks
        The user's own masks by view name (bool or 0/255, at any uniform scale),
        used instead of GrabCut.
    head_axes : (3, 3)
        Rows: the head's x (right to left), y (up), z (out of the face).
    chin_height : float
        Height (along ``head_axes[1]``) below which outlines are not used.
    """
    import cv2  # noqa: PLC0415

    moved = [np.array(p, np.float64) for p in parts]
    up = np.asarray(head_axes, np.float64)[1]

    def below(points: Array) -> NDArray[np.bool_]:
        out: NDArray[np.bool_] = points @ up < chin_height
        return out

    def one(cam: Any) -> dict[str, Any] | None:
        name = getattr(cam, "view", "")
        if name == "extra" or (name not in photos and not (masks and name in masks)):
            return None
        scale = _work_scale(cam)
        wc = _Cam(cam, scale)
        own = masks.get(name) if masks else None
        if own is not None:
            m = np.asarray(own)
            person = cv2.resize(
                (m > (0 if m.dtype == bool else 127)).astype(np.uint8),
                (wc.width, wc.height),
                interpolation=cv2.INTER_NEAREST,
            ).astype(bool)
            source = "file"
        else:
            photo = work_photo(photos[name], cam)
            model_mask = _render(moved[0], faces, wc).triangle >= 0
            px_per_m = _px_per_m(wc, moved[0])
            person = segment(photo, model_mask, round(BAND_M * px_per_m), round(INNER_M * px_per_m))
            source = "grabcut"
            if np.count_nonzero(person & model_mask) < 0.5 * np.count_nonzero(model_mask):
                source = "grabcut (failed: it kept less than half the head)"
        return {
            "view": name,
            "cam": wc,
            "camera": cam,
            "mask": person,
            "scale": scale,
            "source": source,
        }

    views = [v for v in _side_by_side(one, list(cameras)) if v is not None]

    centres = _centres(moved[0], CENTRE_SPACING_M)
    notes: list[str] = []
    first: dict[str, tuple[float, float]] = {}
    used = {v["view"]: "failed" not in v["source"] for v in views}
    notes += [
        f"{v['view']}: the segmentation failed; left out" for v in views if not used[v["view"]]
    ]
    for _round in range(ROUNDS):
        found = []
        for v in views:
            c, model = _constraints(moved[0], faces, v["cam"], v["mask"], below)
            keep_rows = ~below_rows(v["cam"], moved[0], up, chin_height, model.shape)
            iou = _iou(model & keep_rows, v["mask"] & keep_rows)
            med = float(np.median(np.abs(c.px))) if len(c.px) else math.nan
            first.setdefault(v["view"], (med, iou))
            v["last"] = (med, iou)
            found.append(c)
        if _round == 0:
            meds = np.array([v["last"][0] / _px_per_m(v["cam"], moved[0]) for v in views])
            for i, v in enumerate(views):
                if not used[v["view"]]:
                    continue
                others = np.delete(meds, i)
                others = others[np.isfinite(others)]
                if len(others) and meds[i] > 3 * np.median(others) + 0.005:
                    used[v["view"]] = False
                    notes.append(
                        f"{v['view']}: its outline disagrees with the other photos' "
                        f"(median {meds[i] * 1000:.0f} mm off); left out"
                    )
        sel = [c for c, v in zip(found, views, strict=True) if used[v["view"]] and len(c.points)]
        if not sel:
            break
        pts = np.vstack([landmarks, *(c.points for c in sel)])
        vals = np.vstack([np.zeros_like(landmarks), *(c.moves for c in sel)])
        wts = np.concatenate([np.full(len(landmarks), LANDMARK_WEIGHT), np.ones(len(pts) - 14)])
        w = _smooth_field(centres, pts, vals, wts, SIGMA_M, RIDGE)
        for part in moved:
            np.add(part, _apply(part, centres, w, SIGMA_M), out=part)
    out_views = []
    for v in views:
        c, model = _constraints(moved[0], faces, v["cam"], v["mask"], below)
        keep_rows = ~below_rows(v["cam"], moved[0], up, chin_height, model.shape)
        out_views.append(
            OutlineView(
                v["view"],
                v["mask"],
                v["scale"],
                v["source"],
                used[v["view"]],
                first[v["view"]][0],
                float(np.median(np.abs(c.px))) if len(c.px) else math.nan,
                first[v["view"]][1],
                _iou(model & keep_rows, v["mask"] & keep_rows),
                v["camera"],
            )
        )
    return OutlineFit(moved, out_views, notes)


def below_rows(
    cam: _Cam, vertices: Array, up: Array, chin_height: float, shape: tuple[int, ...]
) -> Mask:
    """Pixels below the chin's projected height (the image rows under the chin at the
    head's centre), which the outline comparison leaves out."""
    centre = vertices.mean(axis=0)
    chin = centre + up * (chin_height - centre @ up)
    p = cam.rotation @ chin + cam.translation
    v = cam.focal_px * p[1] / p[2] + cam.height / 2.0
    rows = np.arange(shape[0])[:, None] + 0.5
    out: Mask = np.broadcast_to(rows > v, shape).copy()
    return out


def chin_height_of(landmarks: Array, head_axes: Array) -> float:
    """The height below which outlines are not used: the lip centre's, less 0.7 times
    the lips-to-brows distance (about the chin's lowest point; the neck below it ends
    where the model's is cut, and the photo's goes on to the shoulders)."""
    up = head_axes[1]
    lip = landmarks[LANDMARK_INDEX["lip_center"]] @ up
    brow = (
        0.5
        * (
            landmarks[LANDMARK_INDEX["right_eyebrow_inner"]]
            + landmarks[LANDMARK_INDEX["left_eyebrow_inner"]]
        )
        @ up
    )
    return float(lip - 0.7 * (brow - lip))
