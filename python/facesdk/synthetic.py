"""Synthetic subjects with known geometry, for tests, benchmarks and the demo.

A subject is the 14 feature points of a plausible head plus five phone-like perspective
cameras (front, forehead, chin, right and left profile), with the marks each photo
would show: projected, hidden where the head hides them, and perturbed by Gaussian
noise. Because the true points and cameras are known, every stage can be checked
against them.

Heads vary around the mean of :mod:`facesdk.anthropometry` by a few percent in size
and in each proportion, plus millimetre jitters per landmark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .anthropometry import MEAN_HEAD_MM
from .landmarks import LANDMARKS

__all__ = ["SyntheticCamera", "SyntheticSubject", "synthetic_subject"]

Array = NDArray[np.float64]

# Outward directions of the face around each landmark: a landmark is visible when the
# angle between this direction and the camera's direction seen from the head centre is
# below the limit (degrees). The far eye hides behind the nose past about 60 degrees of
# yaw; the nose tip and the ears stick out, so they stay visible a little past 90.
_NORMALS: dict[str, tuple[tuple[float, float, float], float]] = {
    "pupil": ((0.35, 0.0, 1.0), 80.0),
    "eyebrow_inner": ((0.25, 0.3, 1.0), 80.0),
    "nose_corner": ((0.7, -0.2, 0.7), 85.0),
    "nose_tip": ((0.0, -0.1, 1.0), 95.0),
    "ear_top": ((1.0, 0.2, -0.15), 100.0),
    "ear_bottom": ((1.0, -0.2, -0.15), 100.0),
    "lip_corner": ((0.55, 0.0, 0.85), 82.0),
    "lip_center": ((0.0, 0.0, 1.0), 95.0),
}


def _normal(name: str) -> tuple[Array, float]:
    side = 1.0
    key = name
    if name.startswith("right_"):
        side, key = -1.0, name[len("right_") :]
    elif name.startswith("left_"):
        key = name[len("left_") :]
    (nx, ny, nz), limit = _NORMALS[key]
    n = np.array([side * nx, ny, nz])
    return n / np.linalg.norm(n), limit


@dataclass(frozen=True)
class SyntheticCamera:
    """A perspective camera: ``X_cam = rotation @ X + translation``."""

    view: str
    width: int
    height: int
    focal_px: float
    rotation: Array
    translation: Array

    @property
    def center(self) -> Array:
        """Camera position in the head frame."""
        c: Array = -self.rotation.T @ self.translation
        return c

    def project(self, points: Array) -> Array:
        """(n, 3) head-frame points to (n, 2) pixels."""
        cam = points @ self.rotation.T + self.translation
        uv: Array = self.focal_px * cam[:, :2] / cam[:, 2:3]
        return uv + np.array([self.width, self.height]) / 2.0


@dataclass(frozen=True)
class SyntheticSubject:
    """True points and cameras, and the marks document they produce."""

    points: Array
    cameras: tuple[SyntheticCamera, ...]
    marks: dict[str, Any]
    ipd_mm: float
    noise_px: float

    def visible(self) -> NDArray[np.bool_]:
        """(F, 14) which landmarks are marked in each photo."""
        return np.array([[n in img["marks"] for n in LANDMARKS] for img in self.marks["images"]])


def _look_at(center: Array, target: Array, roll_deg: float) -> Array:
    """Rotation of a camera at ``center`` looking at ``target``, image y toward -Y."""
    z = target - center
    z = z / np.linalg.norm(z)
    down = np.array([0.0, -1.0, 0.0])
    x = np.cross(down, z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    a = math.radians(roll_deg)
    roll = np.array(
        [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]
    )
    out: Array = roll @ R
    return out


def _view_directions(rng: np.random.Generator) -> dict[str, tuple[float, float]]:
    """(yaw, pitch) in degrees of each camera seen from the head; yaw > 0 toward +X."""
    side = rng.uniform(60.0, 90.0)
    return {
        "front": (rng.uniform(-6, 6), rng.uniform(-6, 6)),
        "forehead": (rng.uniform(-8, 8), rng.uniform(25, 40)),
        "chin": (rng.uniform(-8, 8), rng.uniform(-40, -25)),
        # The right view shows the right side of the face, which faces -X.
        "right": (-side, rng.uniform(-8, 8)),
        "left": (rng.uniform(60.0, 90.0), rng.uniform(-8, 8)),
    }


def synthetic_subject(
    seed: int,
    *,
    noise_px: float = 1.0,
    distance_m: tuple[float, float] = (0.35, 1.2),
    image_size: tuple[int, int] = (3024, 4032),
    focal_35mm: tuple[float, float] = (24.0, 30.0),
    with_focal: bool = True,
    max_tries: int = 50,
) -> SyntheticSubject:
    """A random plausible head photographed by five phone-like cameras.

    Parameters
    ----------
    seed
        Makes the subject reproducible.
    noise_px
        Standard deviation of the Gaussian noise added to each mark coordinate.
    distance_m
        Range of camera distances from the head centre.
    image_size
        (width, height) of every photo (portrait 12 MP by default).
    focal_35mm
        Range of the 35 mm-equivalent focal length of the phone (one for all photos).
    with_focal
        Whether the marks document states each photo's ``focal_px``.
    """
    rng = np.random.default_rng(seed)
    for _ in range(max_tries):
        subject = _try_subject(rng, noise_px, distance_m, image_size, focal_35mm, with_focal)
        if subject is not None:
            return subject
    raise RuntimeError("could not place the cameras so that every landmark is seen twice")


def _try_subject(
    rng: np.random.Generator,
    noise_px: float,
    distance_m: tuple[float, float],
    image_size: tuple[int, int],
    focal_35mm: tuple[float, float],
    with_focal: bool,
) -> SyntheticSubject | None:
    base = np.array([MEAN_HEAD_MM[n] for n in LANDMARKS]) / 1000.0
    # Per-person proportions: overall size, width, height and depth, then small
    # symmetric and asymmetric jitters per landmark.
    size = rng.normal(1.0, 0.04)
    axes = size * rng.normal(1.0, 0.05, size=3)
    pts = base * axes
    sym = rng.normal(0.0, 0.002, size=(len(LANDMARKS), 3))
    for i, name in enumerate(LANDMARKS):
        if name.startswith("left_"):
            j = LANDMARKS.index("right_" + name[len("left_") :])
            sym[i] = sym[j] * np.array([-1.0, 1.0, 1.0])
    pts = pts + sym + rng.normal(0.0, 0.001, size=pts.shape)
    ipd_mm = float(np.linalg.norm(pts[1] - pts[0]) * 1000.0)
    pts = pts - pts.mean(axis=0)
    head_center = np.array([0.0, -0.02, -0.04]) + rng.normal(0.0, 0.005, 3)
    width, height = image_size
    # One phone takes all five photos: one focal length.
    f35 = rng.uniform(*focal_35mm)
    focal = f35 * math.hypot(width, height) / math.hypot(36.0, 24.0)
    cameras = []
    images = []
    for view, (yaw, pitch) in _view_directions(rng).items():
        d = rng.uniform(*distance_m)
        yaw_r, pitch_r = math.radians(yaw), math.radians(pitch)
        direction = np.array(
            [
                math.sin(yaw_r) * math.cos(pitch_r),
                math.sin(pitch_r),
                math.cos(yaw_r) * math.cos(pitch_r),
            ]
        )
        center = head_center + d * direction
        target = head_center + rng.normal(0.0, 0.01, 3)
        R = _look_at(center, target, rng.normal(0.0, 3.0))
        t = -R @ center
        cam = SyntheticCamera(view, width, height, focal, R, t)
        uv = cam.project(pts) + rng.normal(0.0, noise_px, size=(len(LANDMARKS), 2))
        marks = {}
        for i, name in enumerate(LANDMARKS):
            n, limit = _normal(name)
            to_cam = center - head_center
            cos = float(n @ to_cam / np.linalg.norm(to_cam))
            if cos < math.cos(math.radians(limit)):
                continue
            x, y = float(uv[i, 0]), float(uv[i, 1])
            if not (0.0 <= x <= width and 0.0 <= y <= height):
                return None
            marks[name] = [round(x, 3), round(y, 3)]
        if len(marks) < 4:
            return None
        img: dict[str, Any] = {"view": view, "width": width, "height": height}
        if with_focal:
            img["focal_px"] = round(focal, 3)
        img["marks"] = marks
        images.append(img)
        cameras.append(cam)
    doc = {"version": 1, "subject": "synthetic", "ipd_mm": round(ipd_mm, 4), "images": images}
    seen = np.sum([[n in img["marks"] for n in LANDMARKS] for img in images], axis=0)
    if np.any(seen < 2):
        return None
    return SyntheticSubject(pts, tuple(cameras), doc, ipd_mm, noise_px)
