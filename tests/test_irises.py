"""The irises as the person's (facesdk.irises): measured in the front photo on synthetic
people whose irises are known (10.6-13.0 mm across), and given to the model's eyes."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import facesdk
from facesdk._mesh import fit_sphere
from facesdk.adapt import adapt
from facesdk.eyelids import fit_eyelids, with_eyelids
from facesdk.irises import RAYS, fit_irises, iris_radius_mm, measure_irises, with_irises
from facesdk.render import render
from facesdk.synthetic import synthetic_subject

from .test_eyelids import SIDES, Built, _built, _front, _iou, _photo

Array = NDArray[np.float64]
GENERIC_MM = 6.0


def _iris_pixels(model: facesdk.FaceModel, camera: Any) -> NDArray[np.bool_]:
    """Where an iris or pupil shows: an eye part, darker than the white."""
    out = render(model, camera)
    grey = out.rgba[..., :3].astype(np.float64).mean(axis=2)
    seen: NDArray[np.bool_] = (out.triangle < 0) & (out.rgba[..., 3] == 255) & (grey < 150)
    return seen


def _across(v: Array, centre: Array, axis: Array) -> float:
    """How far the farthest of the points v lies from the axis through centre."""
    return float(np.max(np.linalg.norm(np.cross(v - centre, axis), axis=1)))


def test_an_iris_is_resized_on_its_eyeball() -> None:
    """Each iris takes the radius asked for, its pupil in proportion; the eyeball stays
    the same sphere, and the iris's edge still meets the white's."""
    model = adapt(synthetic_subject(0).points)
    assert iris_radius_mm(model, "right") == pytest.approx(GENERIC_MM, abs=0.02)
    resized = with_irises(model, {"right": 5.3, "left": 6.6})
    assert resized.morphs is None
    for side, want in (("right", 5.3), ("left", 6.6)):
        assert iris_radius_mm(resized, side) == pytest.approx(want, abs=1e-3)
        before = fit_sphere(
            np.concatenate(
                [
                    np.asarray(model.eyes[f"{side}_{p}"].vertices, np.float64)
                    for p in ("sclera", "iris", "pupil")
                ]
            )
        )
        sclera = np.asarray(resized.eyes[f"{side}_sclera"].vertices, np.float64)
        iris = np.asarray(resized.eyes[f"{side}_iris"].vertices, np.float64)
        pupil = np.asarray(resized.eyes[f"{side}_pupil"].vertices, np.float64)
        centre, radius = fit_sphere(np.concatenate([sclera, iris, pupil]))
        assert np.linalg.norm(centre - before[0]) < 1e-6 and abs(radius - before[1]) < 1e-6
        # Every point of the iris's outer edge is a point of the white's inner edge.
        axis = pupil.mean(axis=0) - centre
        axis /= np.linalg.norm(axis)
        polar = np.degrees(np.arccos(np.clip((iris - centre) @ axis / radius, -1, 1)))
        edge = iris[polar > polar.max() - 1.0]  # the last ring (rings 7.5° apart)
        gaps = np.min(np.linalg.norm(edge[:, None] - sclera[None], axis=2), axis=1)
        assert len(edge) >= 40 and gaps.max() < 1e-6

        # The pupil keeps its share of the iris.
        old_pupil = np.asarray(model.eyes[f"{side}_pupil"].vertices, np.float64)
        share = _across(pupil, centre, axis) / _across(old_pupil, centre, axis)
        assert share == pytest.approx(want / GENERIC_MM, rel=0.01)
    # Back to the generic size: the eyes as they were.
    back = with_irises(resized, {s: iris_radius_mm(model, s) for s in SIDES})
    for name, mesh in model.eyes.items():
        assert np.abs(back.eyes[name].vertices - mesh.vertices).max() < 2e-7, name
    for bad in (0.0, -1.0, 12.0, float("nan")):
        with pytest.raises(facesdk.AdaptationError, match=r"irises: right radius"):
            with_irises(model, {"right": bad})


def _fitted(seed: int, **kwargs: Any) -> tuple[Built, facesdk.FaceModel, facesdk.FaceModel]:
    """A sample person's model built from their marks, its lids fitted, and that model
    with its irises fitted too."""
    b = _built(seed, **kwargs)
    lids = fit_eyelids(b.model, b.front, b.sample.photos["front"])
    return b, lids, fit_irises(lids, b.front, b.sample.photos["front"])


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_the_irises_measured_in_the_front_photo_are_the_persons(seed: int) -> None:
    """People with irises 10.9-12.7 mm across, built from their marks: each iris
    measured in the front photo lies within 0.1 mm (radius) of the truth, and the
    irises' pixels at the front camera overlap the person's better. Measured: IoU
    0.84 -> 0.93 (seed 3), 0.84 -> 0.96 (4), 0.93 -> 0.97 (5)."""
    b, lids, fitted = _fitted(seed)
    truth_mm = b.sample.iris_mm
    assert truth_mm is not None and abs(truth_mm - GENERIC_MM) > 0.3
    report = fitted.irises
    assert report is not None and report.view == "front" and not report.note
    for side in SIDES:
        m = report.measured[side]
        assert m.rays >= RAYS and abs(m.radius_mm - truth_mm) < 0.1, (side, m, truth_mm)
        assert abs(iris_radius_mm(fitted, side) - truth_mm) < 0.1
    truth = _iris_pixels(b.sample.model, _front(b.sample))
    before = _iou(_iris_pixels(lids, b.front), truth)
    after = _iou(_iris_pixels(fitted, b.front), truth)
    assert after > 0.92 and after > before + 0.03, (before, after)
    lines = report.lines()
    assert lines[0].startswith("right eye: ") and "mm across" in lines[0]
    assert lines[-1].startswith("both eyes: 12.0 -> ")
    # The lids and the rest of the head are the lid fit's.
    assert np.array_equal(fitted.geometry.vertices, lids.geometry.vertices)
    assert fitted.eyelids == lids.eyelids


def test_a_person_with_the_generic_irises_keeps_them() -> None:
    b, _, fitted = _fitted(7, irises=False)
    assert b.sample.iris_mm == pytest.approx(GENERIC_MM, abs=0.02)
    for side in SIDES:
        assert abs(iris_radius_mm(fitted, side) - GENERIC_MM) < 0.08


def test_one_eye_shut_measures_both_irises_by_the_other() -> None:
    """A wink: the shut eye finds no edge and does not count; the open one sizes both."""
    b = _built(4)
    wink = with_eyelids(b.sample.model, {"right": (0.9, 0.1)})
    fitted = fit_irises(b.model, b.front, _photo(b.sample, wink))
    report = fitted.irises
    assert report is not None
    assert report.measured["right"].rays == 0 and "no edge" in report.measured["right"].why
    assert report.measured["left"].rays >= RAYS
    assert b.sample.iris_mm is not None
    for side in SIDES:
        assert abs(iris_radius_mm(fitted, side) - b.sample.iris_mm) < 0.1


def test_no_iris_in_the_photo_keeps_the_irises_and_says_so() -> None:
    b = _built(4)
    blank = np.full_like(b.sample.photos["front"], 128)
    fitted = fit_irises(b.model, b.front, blank)
    assert fitted.irises is not None and "not measured" in fitted.irises.note
    assert all(m.rays == 0 for m in fitted.irises.measured.values())
    for name, mesh in b.model.eyes.items():
        assert np.array_equal(fitted.eyes[name].vertices, mesh.vertices), name
    found = measure_irises(b.model, b.front, blank)
    assert set(found) == set(SIDES)
    with pytest.raises(facesdk.AdaptationError, match=r"front photo: expected an RGB image"):
        fit_irises(b.model, b.front, blank[..., 0])
    small = b.sample.photos["front"][::2, ::3]
    with pytest.raises(facesdk.AdaptationError, match=r"front photo: .* is not the camera's"):
        fit_irises(b.model, b.front, small)


def test_an_iris_out_of_range_is_held_and_said() -> None:
    """A photo of irises larger than people's (an error of the marks' scale, say) gives
    irises of the largest size people have, and the report says so."""
    b = _built(4)
    huge = with_irises(b.sample.model, {s: 7.6 for s in SIDES})
    fitted = fit_irises(b.model, b.front, _photo(b.sample, huge))
    assert fitted.irises is not None and "held at 14.0 mm" in fitted.irises.note
    for side in SIDES:
        assert iris_radius_mm(fitted, side) == pytest.approx(7.0, abs=1e-3)
