"""The built-in sample subject: the README's main command runs on it.

A synthetic person (the anthropometric mean head with per-person variation, painted
with a procedural skin) is photographed by five phone-like cameras; the photos are
written as JPEG files and their marks projected from the known landmarks with a little
noise. The demo then runs the whole job on that folder, exactly as on a user's own
photos (:func:`facesdk.pipeline.build`): reconstruction, adaptation, texture, GLB and
previews, and compares the result with the known truth.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._io import check_writable, write_json_atomic
from .errors import FaceSdkError
from .likeness import Likeness, likeness, views_around
from .marks import load_marks
from .overlay import write_overlays
from .pipeline import BuildResult, build
from .reconstruct import Reconstruction
from .sample import PhotographedSubject, photographed_subject
from .texture import build_texture, check_texture_size

__all__ = ["DemoResult", "run_demo"]


@dataclass(frozen=True, repr=False)
class DemoResult:
    """What the demo wrote and how close it came to the truth."""

    out_dir: Path
    marks_path: Path
    photos: list[Path]
    overlays: list[Path]
    build: BuildResult
    sample: PhotographedSubject
    error_mm: float
    likeness: Likeness | None = None

    @property
    def reconstruction(self) -> Reconstruction:
        """The reconstruction of the sample's marks."""
        return self.build.reconstruction

    def __repr__(self) -> str:
        # The default repr prints the sample's photos and the model, pixel by pixel.
        return (
            f"DemoResult(out_dir={str(self.out_dir)!r}, {len(self.photos)} photos, "
            f"{len(self.overlays)} overlays, error_mm={self.error_mm:.2f},\n"
            f"  build={self.build!r})"
        )


def _aligned_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    """RMS distance after the best rigid alignment (both are in metres, to scale)."""
    a = estimate - estimate.mean(axis=0)
    b = truth - truth.mean(axis=0)
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
    rot = u @ d @ vt
    return float(np.sqrt(np.mean(np.sum((a @ rot.T - b) ** 2, axis=1))))


def run_demo(
    out_dir: str | os.PathLike[str],
    *,
    seed: int = 7,
    noise_px: float = 1.0,
    texture_size: int = 2048,
) -> DemoResult:
    """Photograph the sample subject, build its face model and write everything into
    ``out_dir``.

    Writes ``photos/VIEW.jpg``, ``marks.json`` (naming the photos), ``truth.json`` (the
    known points and cameras), ``overlays/NN_view.png``, and what
    :func:`facesdk.pipeline.build` writes: ``reconstruction.json``, ``texture.png``,
    ``face.glb`` and ``previews/NN_view.png``.
    """
    folder = Path(out_dir)
    # Checked before the photos are written: a bad argument leaves no half-made folder.
    check_texture_size(texture_size)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise FaceSdkError(f"seed: expected a whole number from 0 up, got {seed!r}")
    check_writable(folder, folder=True)
    sample = photographed_subject(seed, noise_px=noise_px)
    marks_path = sample.write_photos(folder)
    photos = [folder / "photos" / f"{img['view']}.jpg" for img in sample.subject.marks["images"]]
    write_json_atomic(
        folder / "truth.json",
        {
            "points_m": sample.subject.points.round(7).tolist(),
            "cameras": [
                {
                    "view": c.view,
                    "rotation": c.rotation.round(9).tolist(),
                    "translation": c.translation.round(7).tolist(),
                    "focal_px": round(c.focal_px, 3),
                }
                for c in sample.subject.cameras
            ],
        },
    )
    subject = load_marks(marks_path)
    result = build(subject, folder, texture_size=texture_size)
    overlays = write_overlays(subject, result.reconstruction, folder / "overlays", max_size=1600)
    error = _aligned_error(result.reconstruction.points, sample.subject.points) * 1000.0
    return DemoResult(
        folder, marks_path, photos, overlays, result, sample, error, _likeness(result, sample)
    )


def _likeness(result: BuildResult, sample: PhotographedSubject) -> Likeness:
    """The built model against the sample's known head, from the five photos' cameras
    and four views between them, beside the model textured from the front photo alone."""
    rec = result.reconstruction
    model = result.model
    front = [v for v in rec.views if v.view == "front"]
    size = model.texture.image.shape[0] if model.texture is not None else 1024
    alone = build_texture(model, front, {"front": sample.photos["front"]}, size=size)
    yaws = (-40.0, -20.0, 20.0, 40.0)
    cameras: list[tuple[str, object]] = [(v.view, v) for v in rec.views]
    between = views_around(front[0], model, yaws)
    cameras += [(f"yaw {y:+.0f}", c) for y, c in zip(yaws, between, strict=True)]
    return likeness(
        model,
        sample.model,
        cameras,
        baseline=model.with_texture(alone),
        truth_render=lambda cam, wh: sample.photographed(cam, size=wh),
    )
