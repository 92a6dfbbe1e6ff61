"""Overlay pictures: each photo with its marks, their reprojections and the residuals.

One PNG per view: the photo (or a blank canvas of its size when there is no photo),
every mark as a green ring, its reprojection from the reconstruction as a blue cross, the
residual drawn ten times longer than it is (so a one-pixel error shows) and written in
pixels; suspect marks are red.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ._io import encode_image, write_bytes_atomic
from .errors import PhotoError
from .landmarks import LANDMARK_INDEX
from .marks import Subject
from .photos import load_photo
from .reconstruct import Reconstruction

__all__ = ["draw_overlay", "write_overlays"]

# RGB, like the photos load_photo gives.
_GREEN = (60, 200, 60)
_BLUE = (20, 120, 230)
_RED = (230, 40, 40)
_TEXT = (30, 30, 30)
#: Residual vectors are drawn this many times longer than they are.
RESIDUAL_GAIN = 10.0


def draw_overlay(
    subject: Subject,
    reconstruction: Reconstruction,
    index: int,
    *,
    max_size: int = 2048,
) -> NDArray[np.uint8]:
    """The overlay of photo ``index`` as a (h, w, 3) uint8 RGB image.

    The picture is scaled down so its longer side is at most ``max_size`` pixels.
    """
    view = subject.views[index]
    pose = reconstruction.views[index]
    canvas: NDArray[np.uint8]
    if view.file is not None and view.file.is_file():
        try:
            canvas = load_photo(view.file)
        except PhotoError:
            canvas = np.full((view.height, view.width, 3), 245, np.uint8)
    else:
        canvas = np.full((view.height, view.width, 3), 245, np.uint8)
    scale = min(1.0, max_size / max(view.width, view.height))
    if scale < 1.0:
        size = (max(1, round(view.width * scale)), max(1, round(view.height * scale)))
        canvas = np.asarray(cv2.resize(canvas, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    canvas = np.ascontiguousarray(canvas)
    suspects = {s["landmark"] for s in reconstruction.suspect_marks if s["view"] == view.view}
    projected = pose.project(reconstruction.points) * scale
    unit = max(1, round(max(canvas.shape[:2]) / 500))
    font = 0.28 * unit
    for name, (x, y) in view.marks.items():
        mark = (round(x * scale), round(y * scale))
        u, v = projected[LANDMARK_INDEX[name]]
        proj = (round(float(u)), round(float(v)))
        tip = (
            round(x * scale + RESIDUAL_GAIN * (float(u) - x * scale)),
            round(y * scale + RESIDUAL_GAIN * (float(v) - y * scale)),
        )
        colour = _RED if name in suspects else _GREEN
        cv2.line(canvas, mark, tip, colour, max(1, unit // 2), cv2.LINE_AA)
        cv2.circle(canvas, mark, 4 * unit, colour, unit, cv2.LINE_AA)
        cv2.drawMarker(
            canvas,
            proj,
            _RED if name in suspects else _BLUE,
            cv2.MARKER_CROSS,
            8 * unit,
            unit,
            cv2.LINE_AA,
        )
        residual = pose.residuals_px.get(name, float("nan"))
        label = f"{name} {residual:.1f}px"
        cv2.putText(
            canvas,
            label,
            (mark[0] + 6 * unit, mark[1] - 4 * unit),
            cv2.FONT_HERSHEY_SIMPLEX,
            font,
            colour if name in suspects else _TEXT,
            max(1, unit // 2),
            cv2.LINE_AA,
        )
    header = (
        f"{view.view}: rms {pose.rms_px:.2f} px, focal {pose.focal_px:.0f} px"
        + (" (estimated)" if pose.focal_estimated else "")
        + f"; residuals drawn x{RESIDUAL_GAIN:g}"
    )
    cv2.putText(
        canvas,
        header,
        (8 * unit, 16 * unit),
        cv2.FONT_HERSHEY_SIMPLEX,
        1.5 * font,
        _TEXT,
        unit,
        cv2.LINE_AA,
    )
    return canvas


def write_overlays(
    subject: Subject,
    reconstruction: Reconstruction,
    out_dir: str | os.PathLike[str],
    *,
    max_size: int = 2048,
) -> list[Path]:
    """Write ``NN_view.png`` for every photo into ``out_dir``; returns the paths."""
    folder = Path(out_dir)
    paths = []
    for i, view in enumerate(subject.views):
        image = draw_overlay(subject, reconstruction, i, max_size=max_size)
        data = encode_image(image, "png")
        paths.append(write_bytes_atomic(folder / f"{i:02d}_{view.view}.png", data))
    return paths


def draw_outline(photo: NDArray[np.uint8], view: Any, model: Any) -> NDArray[np.uint8]:
    """The photo at the outline fit's size, dimmed outside the person's mask, with the
    person's outline (green) and the fitted model's (blue)."""
    from .silhouette import _Cam, _render  # noqa: PLC0415

    mask = view.mask
    h, w = mask.shape
    small = cv2.resize(photo, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    out = np.where(mask[..., None], small, small * 0.35).astype(np.uint8)
    person, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, person, -1, (60, 220, 90), 1, cv2.LINE_AA)
    if view.camera is not None:
        cam = _Cam(view.camera, view.scale)
        covered = (
            _render(
                np.asarray(model.geometry.vertices, np.float64), model.geometry.faces, cam
            ).triangle
            >= 0
        )
        fitted, _ = cv2.findContours(
            covered.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
        )
        cv2.drawContours(out, fitted, -1, (70, 150, 255), 1, cv2.LINE_AA)
    return out


def write_outline_overlays(
    model: Any, photos: Mapping[str, NDArray[np.uint8]], out_dir: str | os.PathLike[str]
) -> list[Path]:
    """Write ``NN_view_outline.png`` for every photo whose outline the model was fitted
    to (see :func:`draw_outline`); returns the paths (none without an outline fit)."""
    fit = getattr(model, "outlines", None)
    if fit is None:
        return []
    folder = Path(out_dir)
    paths = []
    for i, view in enumerate(fit.views):
        if view.view not in photos:
            continue
        image = draw_outline(photos[view.view], view, model)
        name = f"{i:02d}_{view.view}_outline.png"
        paths.append(write_bytes_atomic(folder / name, encode_image(image, "png")))
    return paths
