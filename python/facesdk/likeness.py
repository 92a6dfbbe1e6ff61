"""How closely a built model matches a known head: its shape, its outline and its
texture, as ``facesdk demo`` reports them for the sample subject.

The known head (``truth``) is any :class:`~facesdk.FaceModel` with its 14 landmarks in
its own frame, such as the sample subject's true head; it is carried into the built
model's frame by the similarity (scale, rotation, shift) that best maps its landmarks
onto the model's, so the figures measure shape, not placement. Regions come from the
model's landmarks in the head's frame (:func:`facesdk.reconstruction.head_frame`):

- **face**: nodes in front of the ears by 3 cm, from 4.5 cm above the inner brows to
  4.5 cm below the lip centre: the surface the photos see;
- **skull**: nodes more than 1 cm above the inner brows;
- **outline**: the head above the chin (:func:`facesdk.silhouette.chin_height_of`),
  its silhouette from each camera against the truth's (intersection over union);
- **face pixels**: renders of both (skin, texture and eyes, unlit) from each camera,
  compared where the truth shows its face region (with the eyes), away from the
  silhouette's edge (PSNR in dB).

Distances are from each node of the model to the nearest point of the truth's surface
(the nearest of points sampled about 2 mm apart, then the plane of its triangle).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._mesh import similarity
from .landmarks import LANDMARKS
from .reconstruction import head_frame
from .render import Camera, render

__all__ = ["Likeness", "likeness", "views_around"]

Array = NDArray[np.float64]

#: Spacing of the points sampled on the truth's surface (metres); the distance is
#: then taken to the plane of the nearest sample's triangle.
SAMPLE_SPACING_M = 2.0e-3


@dataclass(frozen=True)
class Likeness:
    """A model against a known head.

    Attributes
    ----------
    face_mm, face_p90_mm : float
        Median and 90th percentile distance of the face's nodes to the truth's surface.
    skull_mm, skull_p90_mm : float
        The same for the skull above the brows.
    outline_iou : float
        Median over the views of the head's silhouette IoU (above the chin).
    views : int
        How many views.
    psnr_db : dict of str to float
        Face pixels' PSNR in each view, by name.
    baseline_db : dict of str to float
        The same for the baseline model (for instance one textured from the front
        photo alone), when one was given.
    """

    face_mm: float
    face_p90_mm: float
    skull_mm: float
    skull_p90_mm: float
    outline_iou: float
    views: int
    psnr_db: dict[str, float]
    baseline_db: dict[str, float]

    def lines(self) -> list[str]:
        """The figures as a few lines of text."""
        out = [
            f"face surface {self.face_mm:.2f} mm median ({self.face_p90_mm:.2f} at the 90th "
            f"percentile), skull above the brows {self.skull_mm:.2f} mm "
            f"({self.skull_p90_mm:.2f}), head outline IoU {self.outline_iou:.3f} "
            f"(median of {self.views} views)"
        ]
        if self.psnr_db:
            first, *rest = self.psnr_db
            text = f"face pixels with the eyes: {self.psnr_db[first]:.1f} dB at the {first} camera"
            if rest:
                others = float(np.median([self.psnr_db[k] for k in rest]))
                text += f", {others:.1f} dB median of the other {len(rest)} views"
                if self.baseline_db:
                    gain = float(np.median([self.psnr_db[k] - self.baseline_db[k] for k in rest]))
                    text += f" ({gain:+.1f} dB against the front photo alone)"
            out.append(text)
        return out


def _points(model: Any) -> Array:
    return np.array([model.landmarks[n] for n in LANDMARKS], np.float64)


def _surface_samples(
    vertices: Array, faces: NDArray[np.int64], spacing: float
) -> tuple[Array, NDArray[np.int64]]:
    """Points on every triangle, on a barycentric grid no coarser than ``spacing``
    (along the longest edges but a tenth), and the triangle of each."""
    edges = np.linalg.norm(vertices[faces] - vertices[np.roll(faces, 1, axis=1)], axis=2)
    steps = max(1, math.ceil(float(np.percentile(edges, 90)) / spacing))
    ij = [(i, j) for i in range(steps + 1) for j in range(steps + 1 - i)]
    bary = np.array([(1 - (i + j) / steps, i / steps, j / steps) for i, j in ij])
    out: Array = np.einsum("kc,mcd->mkd", bary, vertices[faces]).reshape(-1, 3)
    return out, np.repeat(np.arange(len(faces)), len(bary))


def _nearest_sample(points: Array, samples: Array) -> tuple[Array, NDArray[np.int64]]:
    """The distance from each of ``points`` to the nearest of ``samples``, and which it
    is: exact, through grids of cells (a point whose nearest sample in the 27 cells
    around it lies within one cell is done; the others are searched again with cells
    twice as large, up to 48 mm, and the rest one by one)."""
    best = np.full(len(points), np.inf)
    which = np.zeros(len(points), np.int64)
    todo = np.arange(len(points))
    for cell in (0.003, 0.006, 0.012, 0.024, 0.048):
        if not len(todo):
            break
        keys = np.floor(samples / cell).astype(np.int64)
        low = keys.min(axis=0) - 1
        span = keys.max(axis=0) - low + 2
        code = ((keys[:, 0] - low[0]) * span[1] + (keys[:, 1] - low[1])) * span[2] + (
            keys[:, 2] - low[2]
        )
        order = np.argsort(code, kind="stable")
        sorted_code = code[order]
        q = np.floor(points[todo] / cell).astype(np.int64) - low
        for chunk in range(0, len(todo), 1024):
            rows = np.arange(chunk, min(chunk + 1024, len(todo)))
            for dx, dy, dz in itertools.product((-1, 0, 1), repeat=3):
                c = q[rows] + (dx, dy, dz)
                inside = ((c >= 0) & (c < span)).all(axis=1)
                cc = ((c[:, 0] * span[1] + c[:, 1]) * span[2] + c[:, 2])[inside]
                start = np.searchsorted(sorted_code, cc, "left")
                stop = np.searchsorted(sorted_code, cc, "right")
                count = stop - start
                if not count.sum():
                    continue
                owner = np.repeat(rows[inside], count)
                at = order[
                    np.repeat(start - np.cumsum(count) + count, count) + np.arange(count.sum())
                ]
                d = np.linalg.norm(samples[at] - points[todo[owner]], axis=1)
                near = best[todo[rows]]
                np.minimum.at(near, owner - chunk, d)
                hit = d == near[owner - chunk]
                which[todo[owner[hit]]] = at[hit]
                best[todo[rows]] = near
        todo = todo[best[todo] > cell]
    for k in todo:
        d = np.linalg.norm(samples - points[k], axis=1)
        which[k] = int(np.argmin(d))
        best[k] = float(d[which[k]])
    return best, which


def _surface_distance(points: Array, vertices: Array, faces: NDArray[np.int64]) -> Array:
    """The distance from each of ``points`` to the surface: to the nearest point sampled
    on it (:data:`SAMPLE_SPACING_M`), or to the plane of that sample's triangle where
    the point's foot on it falls inside the triangle (the nearest point on it)."""
    samples, tri = _surface_samples(vertices, faces, SAMPLE_SPACING_M)
    best, which = _nearest_sample(points, samples)
    corners = vertices[faces[tri[which]]]  # (n, 3, 3)
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    ok = area2 > 1e-18
    n[ok] /= area2[ok, None]
    h = np.einsum("kd,kd->k", points - a, n)
    foot = points - h[:, None] * n
    # Barycentric coordinates of the foot: inside when all are from 0 to 1.
    w = [
        np.einsum("kd,kd->k", np.cross(c - b, foot - b), n),
        np.einsum("kd,kd->k", np.cross(a - c, foot - c), n),
        np.einsum("kd,kd->k", np.cross(b - a, foot - a), n),
    ]
    inside = ok & (w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0)
    out: Array = np.where(inside, np.minimum(best, np.abs(h)), best)
    return out


def _camera_in(cam: Any, s: float, rot: Array, t: Array) -> Camera:
    """``cam`` (of the model's frame, where a truth point X is at ``s rot X + t``) as a
    camera of the truth's own frame: the same image."""
    rc = np.asarray(cam.rotation, np.float64)
    tc = np.asarray(cam.translation, np.float64)
    return Camera(
        rotation=rc @ rot,
        translation=(rc @ t + tc) / s,
        focal_px=float(cam.focal_px),
        width=int(cam.width),
        height=int(cam.height),
    )


def views_around(cam: Any, model: Any, yaws_deg: Sequence[float]) -> list[Camera]:
    """``cam`` turned about the head's vertical axis through its centre (the landmarks'
    mean) by each of ``yaws_deg``: views between the photos."""
    points = _points(model)
    up = head_frame(points)[1]
    centre = points.mean(axis=0)
    rc = np.asarray(cam.rotation, np.float64)
    tc = np.asarray(cam.translation, np.float64)
    out = []
    for yaw in yaws_deg:
        a = math.radians(yaw)
        k = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
        turn = np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * (k @ k)  # about `up`
        # The head turned by `turn` about its centre, seen by `cam`.
        rotation = rc @ turn
        translation = rc @ (centre - turn @ centre) + tc
        out.append(
            Camera(
                rotation=rotation,
                translation=translation,
                focal_px=float(cam.focal_px),
                width=int(cam.width),
                height=int(cam.height),
            )
        )
    return out


def _above(vertices: Array, faces: NDArray[np.int64], up: Array, height: float) -> Any:
    return faces[(vertices[faces] @ up > height).all(axis=1)].astype(np.uint32)


@dataclass(frozen=True)
class _Frame:
    """The head's axes (rows), the pupils' midpoint, and the heights (along the up
    axis, from that midpoint) of the inner brows and the lip centre, and the ears'
    mean depth (along the axis out of the face)."""

    axes: Array
    origin: Array
    brow: float
    lip: float
    ears: float

    @classmethod
    def of(cls, points: Array) -> _Frame:
        axes = head_frame(points)
        at = {n: points[i] for i, n in enumerate(LANDMARKS)}
        origin = 0.5 * (at["right_pupil"] + at["left_pupil"])
        brow = 0.5 * (at["right_eyebrow_inner"] + at["left_eyebrow_inner"]) - origin
        ears = np.mean([(p - origin) @ axes[2] for n, p in at.items() if "_ear_" in n])
        return cls(
            axes,
            origin,
            float(brow @ axes[1]),
            float((at["lip_center"] - origin) @ axes[1]),
            float(ears),
        )

    def face(self, p: Array) -> NDArray[np.bool_]:
        """Which of the points ``p`` lie in the face region."""
        local = (p - self.origin) @ self.axes.T
        out: NDArray[np.bool_] = (
            (local[:, 2] > self.ears + 0.03)
            & (local[:, 1] < self.brow + 0.045)
            & (local[:, 1] > self.lip - 0.045)
        )
        return out

    def skull(self, p: Array) -> NDArray[np.bool_]:
        """Which of the points ``p`` lie more than 1 cm above the inner brows."""
        out: NDArray[np.bool_] = (p - self.origin) @ self.axes[1] > self.brow + 0.01
        return out


def _psnr(a: NDArray[np.uint8], b: NDArray[np.uint8]) -> float:
    err = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 99.0 if err <= 0 else min(99.0, 10.0 * math.log10(255.0**2 / err))


def likeness(
    model: Any,
    truth: Any,
    cameras: Sequence[tuple[str, Any]],
    *,
    baseline: Any = None,
    truth_render: Callable[[Camera, tuple[int, int]], Any] | None = None,
    size: int = 800,
) -> Likeness:
    """Measure ``model`` against the known head ``truth`` (both FaceModels, each with
    its landmarks in its own frame).

    ``cameras`` are ``(name, camera)`` in the model's frame (a reconstruction's views,
    :func:`views_around`), the front camera first: the outline is compared in each, and
    the face pixels where ``model`` has a texture (``baseline`` too, when given).
    Renders are at most ``size`` pixels on their long side. ``truth_render(camera,
    (width, height))`` renders the truth from a camera of its own frame as the photos
    saw it (in their light, at the texture's exposure:
    :meth:`facesdk.sample.PhotographedSubject.photographed`); by default the truth's
    texture is rendered unlit, which suits a truth whose texture holds its light.
    """
    import cv2  # noqa: PLC0415

    from . import silhouette  # noqa: PLC0415

    points = _points(model)
    s, rot, t = similarity(_points(truth), points)
    tv = s * np.asarray(truth.geometry.vertices, np.float64) @ rot.T + t
    tf = np.asarray(truth.geometry.faces, np.int64)
    mv = np.asarray(model.geometry.vertices, np.float64)
    mf = np.asarray(model.geometry.faces, np.int64)
    frame = _Frame.of(points)
    d = _surface_distance(mv, tv, tf) * 1000.0
    face = frame.face(mv)
    skull = frame.skull(mv)
    chin = silhouette.chin_height_of(points, frame.axes)
    ours_head = _above(mv, mf, frame.axes[1], chin)
    truth_head = _above(tv, tf, frame.axes[1], chin)
    ious = []
    psnr: dict[str, float] = {}
    base: dict[str, float] = {}
    for name, cam in cameras:
        small = silhouette._Cam(cam, min(1.0, 400 / max(cam.width, cam.height)))
        a = silhouette._render(mv, ours_head, small).triangle >= 0
        b = silhouette._render(tv, truth_head, small).triangle >= 0
        union = int(np.count_nonzero(a | b))
        ious.append(int(np.count_nonzero(a & b)) / max(1, union))
        if model.texture is None or (truth.texture is None and truth_render is None):
            continue
        scale = min(1.0, size / max(cam.width, cam.height))
        wh = (max(1, round(cam.width * scale)), max(1, round(cam.height * scale)))
        there = _camera_in(cam, s, rot, t)
        seen = render(truth, there, size=wh) if truth_render is None else truth_render(there, wh)
        rows, cols = np.nonzero(seen.triangle >= 0)
        b12 = seen.barycentric[rows, cols].astype(np.float64)
        bary = np.concatenate([1.0 - b12.sum(axis=1, keepdims=True), b12], axis=1)
        p = np.einsum("kc,kcd->kd", bary, tv[tf[seen.triangle[rows, cols]]])
        inside = frame.face(p)
        holes = np.zeros(seen.triangle.shape, np.uint8)
        holes[rows[inside], cols[inside]] = 1
        # The eye openings are holes in the skin: closed, so the eyes count.
        region = np.asarray(cv2.morphologyEx(holes, cv2.MORPH_CLOSE, np.ones((25, 25), np.uint8)))
        mine = render(model, cam, size=wh)
        both = ((seen.rgba[..., 3] == 255) & (mine.rgba[..., 3] == 255)).astype(np.uint8)
        mask = region.astype(bool) & cv2.erode(both, np.ones((7, 7), np.uint8)).astype(bool)
        if not mask.any():
            continue
        psnr[name] = _psnr(mine.rgba[..., :3][mask], seen.rgba[..., :3][mask])
        if baseline is not None:
            other = render(baseline, cam, size=wh)
            base[name] = _psnr(other.rgba[..., :3][mask], seen.rgba[..., :3][mask])
    return Likeness(
        face_mm=float(np.median(d[face])),
        face_p90_mm=float(np.percentile(d[face], 90)),
        skull_mm=float(np.median(d[skull])),
        skull_p90_mm=float(np.percentile(d[skull], 90)),
        outline_iou=float(np.median(ious)),
        views=len(ious),
        psnr_db=psnr,
        baseline_db=base,
    )
