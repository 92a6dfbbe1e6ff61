"""The built-in sample subject: the README's main command runs on it.

A synthetic person (the anthropometric mean head with per-person variation) is
photographed by five phone-like cameras; its marks are projected from the known
landmarks with a little noise. The demo writes the marks, reconstructs them and writes
the overlays, then compares the result with the known truth.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._io import write_json_atomic
from .adapt import adapt
from .export import write_glb
from .marks import load_marks
from .overlay import write_overlays
from .reconstruct import Reconstruction, reconstruct
from .synthetic import SyntheticSubject, synthetic_subject

__all__ = ["DemoResult", "run_demo"]


@dataclass(frozen=True)
class DemoResult:
    """What the demo wrote and how close it came to the truth."""

    out_dir: Path
    marks_path: Path
    reconstruction_path: Path
    overlays: list[Path]
    reconstruction: Reconstruction
    subject: SyntheticSubject
    error_mm: float
    face_path: Path


def _aligned_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    """RMS distance after the best rigid alignment (both are in metres, to scale)."""
    a = estimate - estimate.mean(axis=0)
    b = truth - truth.mean(axis=0)
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
    rot = u @ d @ vt
    return float(np.sqrt(np.mean(np.sum((a @ rot.T - b) ** 2, axis=1))))


def run_demo(
    out_dir: str | os.PathLike[str], *, seed: int = 7, noise_px: float = 1.0
) -> DemoResult:
    """Make the sample subject, reconstruct it and write everything into ``out_dir``.

    Writes ``marks.json``, ``reconstruction.json``, ``truth.json`` (the known points and
    cameras), ``overlays/NN_view.png`` and ``face.glb`` (the generic head adapted to the
    reconstruction; untextured until the texture step lands).
    """
    folder = Path(out_dir)
    sample = synthetic_subject(seed, noise_px=noise_px)
    marks_path = write_json_atomic(folder / "marks.json", sample.marks)
    subject = load_marks(marks_path)
    result = reconstruct(subject)
    rec_path = result.save(folder / "reconstruction.json")
    write_json_atomic(
        folder / "truth.json",
        {
            "points_m": sample.points.round(7).tolist(),
            "cameras": [
                {
                    "view": c.view,
                    "rotation": c.rotation.round(9).tolist(),
                    "translation": c.translation.round(7).tolist(),
                    "focal_px": round(c.focal_px, 3),
                }
                for c in sample.cameras
            ],
        },
    )
    overlays = write_overlays(subject, result, folder / "overlays", max_size=1600)
    model = adapt(result)
    face_path = write_glb(folder / "face.glb", model.gltf_meshes())
    error = _aligned_error(result.points, sample.points) * 1000.0
    return DemoResult(folder, marks_path, rec_path, overlays, result, sample, error, face_path)
