"""facesdk.likeness: a model against a known head, on heads whose difference is known."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from facesdk.head import SurfaceMesh
from facesdk.likeness import likeness, views_around
from facesdk.render import Camera, SkinTexture, project
from facesdk.sample import PhotographedSubject, photographed_subject


@pytest.fixture(scope="module")
def sample() -> PhotographedSubject:
    return photographed_subject(7, image_size=(756, 1008))


def _cameras(sample: PhotographedSubject) -> list[tuple[str, Any]]:
    return [(c.view, c) for c in sample.subject.cameras]


def _inflated(model: Any, mm: float) -> Any:
    """``model`` with its skin moved ``mm`` along its normals (landmarks kept)."""
    g = model.geometry
    n = np.asarray(g.normals, np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    v = (np.asarray(g.vertices, np.float64) + mm / 1000 * n).astype(np.float32)
    return dataclasses.replace(model, geometry=SurfaceMesh(v, g.faces, g.normals, g.uvs))


def test_a_head_against_itself(sample: PhotographedSubject) -> None:
    truth = sample.model
    textured = dataclasses.replace(truth, texture=SkinTexture(sample.texture, sample.iris))

    def photographed(cam: Camera, wh: tuple[int, int]) -> Any:
        return sample.photographed(cam, size=wh)

    same = likeness(textured, truth, _cameras(sample)[:2], truth_render=photographed, size=400)
    assert same.face_mm < 0.01 and same.skull_mm < 0.01 and same.outline_iou > 0.999
    # Unlit against the photos' light: the model's own texture is the skin, not the photo.
    assert 15 < same.psnr_db["front"] < 40
    plain = likeness(textured, dataclasses.replace(textured), _cameras(sample)[:1], size=400)
    assert plain.psnr_db["front"] == 99.0  # the same render, pixel for pixel
    assert "face surface 0.00 mm" in plain.lines()[0]


@pytest.mark.parametrize("mm", [1.0, 3.0])
def test_a_skin_moved_along_its_normals(sample: PhotographedSubject, mm: float) -> None:
    truth = sample.model
    fat = likeness(_inflated(truth, mm), truth, _cameras(sample))
    assert abs(fat.face_mm - mm) < 0.1 * mm + 0.05, fat
    assert abs(fat.skull_mm - mm) < 0.1 * mm + 0.05, fat
    assert 0.9 < fat.outline_iou < 1.0 - mm / 1000, fat
    assert fat.views == 5 and fat.psnr_db == {}  # no texture: no pixels compared


def test_views_around_turn_about_the_head(sample: PhotographedSubject) -> None:
    front = sample.subject.cameras[0]
    assert front.view == "front"
    points = np.array(list(sample.model.landmarks.values()))
    centre = points.mean(axis=0)
    cams = views_around(front, sample.model, [0.0, 30.0, -30.0])
    at = [project(centre[None], c)[0] for c in cams]
    assert np.allclose(at[0], at[1], atol=1e-6) and np.allclose(at[0], at[2], atol=1e-6)
    assert np.allclose(cams[0].rotation, front.rotation)
    # Turned 30° either way, the right and left ears swap how near they are.
    ear_r, ear_l = sample.model.landmarks["right_ear_top"], sample.model.landmarks["left_ear_top"]
    depth = [
        (c.rotation @ ear_r + c.translation)[2] - (c.rotation @ ear_l + c.translation)[2]
        for c in cams[1:]
    ]
    assert depth[0] * depth[1] < 0 and min(abs(d) for d in depth) > 0.03


def test_the_nearest_sample_is_exact() -> None:
    """The grid search against a brute-force search, for points near a surface and far
    from it (beyond every grid's reach)."""
    from facesdk.likeness import _nearest_sample

    rng = np.random.default_rng(3)
    samples = rng.normal(0, 0.02, (20000, 3))
    samples[:, 2] *= 0.1  # a thin slab, as a surface's samples are
    points = np.concatenate(
        [samples[:300] + rng.normal(0, 0.004, (300, 3)), rng.normal(0, 0.1, (40, 3))]
    )
    best, which = _nearest_sample(points, samples)
    d = np.linalg.norm(points[:, None] - samples[None], axis=2)
    assert np.allclose(best, d.min(axis=1), rtol=0, atol=1e-12)
    assert np.allclose(d[np.arange(len(points)), which], best, rtol=0, atol=1e-12)
