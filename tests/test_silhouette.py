"""Shape from the photos' outlines (facesdk.silhouette): a synthetic person whose skull
is higher and longer than the 14 points say, photographed; the fit must find it, keep
the 14 landmarks, and survive a wrong mask."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial import cKDTree

import facesdk
from facesdk._colour import linear_to_srgb8, srgb8_to_linear
from facesdk._io import encode_image
from facesdk.errors import MarksError
from facesdk.pipeline import LoadedFace
from facesdk.reconstruction import head_frame
from facesdk.render import Camera, SkinTexture, render
from facesdk.sample import PhotographedSubject, photographed_subject

Array = NDArray[np.float64]
#: How much higher (and longer, to the back) the person's skull is than the 14 points say.
TALLER_M = 0.012


def _taller(model: facesdk.FaceModel, points: Array) -> Array:
    """The skin with the cranium raised by up to TALLER_M above the brows (smoothly from
    2 cm above the ear tops) and pushed back by half that behind the ears."""
    v = np.asarray(model.geometry.vertices, np.float64)
    axes = head_frame(points)
    centre = points.mean(axis=0)
    local = (v - centre) @ axes.T
    ear_top = (
        np.mean(
            [
                points[facesdk.LANDMARKS.index(n)] - centre
                for n in ("right_ear_top", "left_ear_top")
            ],
            axis=0,
        )
        @ axes[1]
    )
    start = ear_top + 0.02
    t = np.clip((local[:, 1] - start) / 0.06, 0.0, 1.0)
    w = t * t * (3 - 2 * t)
    back = np.clip(-local[:, 2] / 0.08, 0.0, 1.0)
    shift = w[:, None] * (TALLER_M * axes[1] - 0.5 * TALLER_M * back[:, None] * axes[2])
    out: Array = v + shift
    return out


@dataclasses.dataclass(frozen=True)
class Taller:
    sample: PhotographedSubject
    rec: facesdk.Reconstruction
    skin: Array  # the person's true skin
    photos: dict[str, NDArray[np.uint8]]


@pytest.fixture(scope="module")
def taller() -> Taller:
    sample = photographed_subject(7, texture_size=512)
    truth = sample.model
    skin = _taller(truth, sample.subject.points)
    geometry = dataclasses.replace(truth.geometry, vertices=skin.astype(np.float32))
    look = LoadedFace(
        geometry, truth.eyes, SkinTexture(sample.texture, sample.iris), mouth=truth.mouth
    )
    photos = {}
    for cam in sample.subject.cameras:
        view = Camera(cam.rotation, cam.translation, cam.focal_px, cam.width, cam.height)
        out = render(look, view, ambient=0.8, lights=[([0.2, 0.5, 0.8], 0.3)], specular=0.0)
        alpha = out.rgba[..., 3:].astype(np.float32) / 255.0
        lin = srgb8_to_linear(out.rgba[..., :3]) * alpha + np.float32(0.3) * (1 - alpha)
        photos[cam.view] = linear_to_srgb8(lin)
    rec = facesdk.reconstruct(sample.subject.marks)
    return Taller(sample, rec, skin, photos)


def _skull_error_mm(model: facesdk.FaceModel, t: Taller) -> tuple[float, float]:
    """Median and 90th percentile distance (mm) from the model's cranium (above the
    ears) to the person's true skin."""
    v = np.asarray(model.geometry.vertices, np.float64)
    axes = head_frame(t.rec.points)
    centre = t.rec.points.mean(axis=0)
    ear = t.rec.points[facesdk.LANDMARKS.index("right_ear_top")]
    above = (v - centre) @ axes[1] > (ear - centre) @ axes[1] + 0.03
    d = cKDTree(t.skin).query(v[above])[0] * 1000
    return float(np.median(d)), float(np.percentile(d, 90))


def test_the_outlines_find_a_taller_skull(taller: Taller) -> None:
    points_only = facesdk.adapt(taller.rec)
    fitted = facesdk.adapt(taller.rec, photos=taller.photos)
    before = _skull_error_mm(points_only, taller)
    after = _skull_error_mm(fitted, taller)
    print(f"\nskull: {before[0]:.2f} mm median ({before[1]:.2f} p90)", end="")
    print(f" -> {after[0]:.2f} ({after[1]:.2f})")
    # Measured 5.3 (12.9) -> 2.1 (3.3) mm; the back of the head, which no photo's
    # outline shows, keeps the generic shape.
    assert before[0] > 5.0
    assert after[0] < 0.5 * before[0] and after[1] < 0.35 * before[1]
    # The 14 landmarks stay where the reconstruction put them.
    for name in facesdk.LANDMARKS:
        if "pupil" in name:
            continue
        assert np.linalg.norm(fitted.landmarks[name] - points_only.landmarks[name]) < 1e-4, name
    report = fitted.outlines
    assert [v.view for v in report.views] == ["front", "forehead", "chin", "right", "left"]
    for v in report.views:
        assert v.used and v.source == "grabcut"
        assert v.iou_after > v.iou_before and v.iou_after > 0.98, v.view
        assert v.after_px < max(0.5 * v.before_px, 0.3), v.view
    assert report.notes == []
    # The same photos give the same head, whatever state OpenCV's random generators are
    # in (GrabCut draws from them) and whichever thread segments which photo.
    cv2.setRNGSeed(987)
    again = facesdk.adapt(taller.rec, photos=taller.photos)
    np.testing.assert_array_equal(again.geometry.vertices, fitted.geometry.vertices)
    # No fold: every skin triangle keeps its orientation.
    f = np.asarray(fitted.geometry.faces, np.int64)

    def normals(v: Any) -> Array:
        a, b, c = (np.asarray(v, np.float64)[f[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)

    cos = np.sum(normals(fitted.geometry.vertices) * normals(points_only.geometry.vertices), axis=1)
    assert np.percentile(cos, 0.1) > 0.8 and cos.min() > 0.0


def test_a_wrong_mask_is_left_out_and_reported(taller: Taller) -> None:
    """The user's mask for one photo is of something else (the person shifted a head's
    width and shrunk): that photo is reported and left out, and the others still fit."""
    import cv2

    right = next(c for c in taller.sample.subject.cameras if c.view == "right")
    wrong = np.zeros((right.height, right.width), np.uint8)
    cv2.ellipse(wrong, (right.width // 5, right.height // 4), (120, 160), 0, 0, 360, 255, -1)
    fitted = facesdk.adapt(taller.rec, photos=taller.photos, masks={"right": wrong})
    report = {v.view: v for v in fitted.outlines.views}
    assert report["right"].source == "file"
    assert not report["right"].used
    assert any(n.startswith("right:") for n in fitted.outlines.notes), fitted.outlines.notes
    assert all(v.used for k, v in report.items() if k != "right")
    after = _skull_error_mm(fitted, taller)
    assert after[0] < 3.0


def test_marks_name_a_mask_per_photo(taller: Taller, tmp_path: Path) -> None:
    doc = dict(taller.sample.subject.marks)
    images = [dict(im) for im in doc["images"]]
    right = images[3]
    assert right["view"] == "right"
    (tmp_path / "right-mask.png").write_bytes(
        encode_image(np.full((right["height"] // 2, right["width"] // 2, 3), 255, np.uint8), "png")
    )
    right["mask"] = "right-mask.png"
    subject = facesdk.load_marks({**doc, "images": images}, base_dir=tmp_path)
    assert subject.views[3].mask == tmp_path / "right-mask.png"
    assert subject.to_dict()["images"][3]["mask"] == "right-mask.png"
    right["mask"] = "missing.png"
    with pytest.raises(MarksError, match=r'images\[3\] \(view "right"\): mask: .*not found'):
        facesdk.load_marks({**doc, "images": images}, base_dir=tmp_path)
    (tmp_path / "square.png").write_bytes(encode_image(np.zeros((50, 50, 3), np.uint8), "png"))
    right["mask"] = "square.png"
    with pytest.raises(MarksError, match="mask: 50x50 is not the photo's"):
        facesdk.load_marks({**doc, "images": images}, base_dir=tmp_path)
