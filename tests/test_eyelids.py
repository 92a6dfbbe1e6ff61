"""The eyes as the person's: lids that lie over the eyeballs on every adapted head, and
lids fitted to the front photo (facesdk.eyelids), on synthetic people whose eye openings
are known."""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

import facesdk
from facesdk._mesh import fit_sphere
from facesdk.adapt import adapt
from facesdk.eyelids import MAX_CLOSURE, _context, _opening_mm, fit_eyelids, with_eyelids
from facesdk.head import generic_head
from facesdk.head.shape import LID_MARGIN, LID_THICKNESS, fissure
from facesdk.landmarks import LANDMARKS
from facesdk.reconstruct import reconstruct
from facesdk.render import Camera, render
from facesdk.sample import PhotographedSubject, photographed_subject
from facesdk.synthetic import synthetic_subject

from .test_expressions import eyeball_pixels, lids_shut, seen_turns

Array = NDArray[np.float64]
SIDES = ("right", "left")


def _lids(side: str) -> NDArray[np.bool_]:
    """The generic head's skin over and around the eye ``side`` that is neither in its
    opening nor at its margins: the lids, outside the eyeball."""
    head = generic_head()
    mm = np.asarray(head.geometry.vertices, np.float64) * 1000
    upper, lower = fissure(np.abs(mm[:, 0]))
    opening = (mm[:, 1] < upper + LID_MARGIN) & (mm[:, 1] > lower - LID_MARGIN)
    before, _ = _clearances(head, side)
    out: NDArray[np.bool_] = ~opening & (before > 0.3) & (before < 8.0)
    return out


def _clearances(model: Any, side: str) -> tuple[Array, Array]:
    """For each skin vertex, how far (mm) it lies outside the eyeball of ``side`` on the
    generic head, and on ``model``."""
    head = generic_head()
    out = []
    for m in (head, model):
        c, r = fit_sphere(np.asarray(m.eyes[f"{side}_sclera"].vertices, np.float64))
        v = np.asarray(m.geometry.vertices, np.float64)
        out.append((np.linalg.norm(v - c, axis=1) - r) * 1000)
    return out[0], out[1]


def test_the_lids_lie_over_the_eyeballs_on_every_person() -> None:
    """An eyeball keeps its size while the head around it is stretched along each axis
    (0.86 to 1.18 on these people), so the lids used to pass into the eyeballs: on 12
    of these 16 people, by up to 1.7 mm (the white of the eye showed through them).
    Now no lid lies closer to the adapted eyeball than it did to the generic one, up
    to the lid's thickness, and in a view of each eye the white of the eye shows in one
    piece in every column."""
    adapt_module = importlib.import_module("facesdk.adapt")
    worst = {}
    pieces = {}
    for seed in range(16):
        points = synthetic_subject(seed).points
        model = adapt(points)
        for side in SIDES:
            before, after = _clearances(model, side)
            short = np.minimum(before, LID_THICKNESS) - after
            worst[(seed, side)] = float(short[_lids(side)].max())
            # Gaps of up to 0.6 mm (5 pixels) are closed: a notch in the outline.
            seen = eyeball_pixels(model, side, {}).astype(np.uint8)
            seen = cv2.morphologyEx(seen, cv2.MORPH_CLOSE, np.ones((5, 1), np.uint8))
            runs = (np.diff(seen.astype(np.int8), axis=0) == 1).sum(axis=0) + seen[0]
            pieces[(seed, side)] = int(runs.max())
        if seed == 6:
            # Only the skin around the eyes moved for it.
            plain = adapt_module._drape_lids
            try:
                adapt_module._drape_lids = lambda head, skin, control, eyes: (skin, control)
                undraped = adapt(points)
            finally:
                adapt_module._drape_lids = plain
            moved = np.linalg.norm(
                np.asarray(model.geometry.vertices, np.float64)
                - np.asarray(undraped.geometry.vertices, np.float64),
                axis=1,
            )
            assert moved.max() > 0.3e-3  # this person's lids were inside the eyeballs
            far = np.ones(len(moved), bool)
            for side in SIDES:
                c, r = fit_sphere(np.asarray(model.eyes[f"{side}_sclera"].vertices, np.float64))
                far &= (
                    np.linalg.norm(np.asarray(undraped.geometry.vertices) - c, axis=1) > r + 15e-3
                )
            assert moved[far].max() < 1e-9
            for name in LANDMARKS:
                assert np.allclose(model.landmarks[name], undraped.landmarks[name], atol=1e-9)
    assert max(worst.values()) < 0.02, sorted(worst.items(), key=lambda kv: -kv[1])[:4]
    assert max(pieces.values()) == 1, {k: n for k, n in pieces.items() if n > 1}


@pytest.fixture(scope="module")
def person() -> facesdk.FaceModel:
    return adapt(synthetic_subject(3).points)


def test_with_eyelids_moves_each_lid_by_its_fraction_of_the_opening(
    person: facesdk.FaceModel,
) -> None:
    closures = {"right": (0.2, 0.05), "left": (-0.1, 0.0)}
    moved = with_eyelids(person, closures)
    before, after = _context(person), _context(moved)
    for side, (up, low) in closures.items():
        ratio = _opening_mm(after, side) / _opening_mm(before, side)
        assert abs(ratio - (1.0 - up - low)) < 0.03, (side, ratio)
    # The landmarks and the eyeballs stay; the skin away from the eyes hardly moves.
    for name in LANDMARKS:
        assert np.allclose(moved.landmarks[name], person.landmarks[name], atol=1e-7), name
    for name, eye in person.eyes.items():
        assert np.array_equal(moved.eyes[name].vertices, eye.vertices)
    v0 = np.asarray(person.geometry.vertices, np.float64)
    delta = np.asarray(moved.geometry.vertices, np.float64) - v0
    far = np.ones(len(v0), bool)
    for side in SIDES:
        c, _ = fit_sphere(np.asarray(person.eyes[f"{side}_sclera"].vertices, np.float64))
        far &= np.linalg.norm(v0 - c, axis=1) > 35e-3
    assert np.linalg.norm(delta[far], axis=1).max() < 0.05e-3
    # No skin triangle folds, and the skin still follows the control mesh.
    assert seen_turns(person, delta).max() < 60.0
    assert moved.morphs is None
    deformed = facesdk.deform(moved.attachment, moved.control_vertices)
    assert np.abs(deformed - moved.geometry.vertices).max() < 1e-6


def test_the_rig_works_on_lids_moved_in_the_rest_pose(person: facesdk.FaceModel) -> None:
    moved = with_eyelids(person, {"right": (0.3, 0.08), "left": (0.25, 0.1)})
    blinking = moved.with_expressions(["eyeBlinkLeft", "eyeBlinkRight"])
    for side in SIDES:
        ok, count, gap = lids_shut(blinking, side, {f"eyeBlink{side.title()}": 1.0})
        assert ok, (side, count, gap)
    squint = moved.with_expressions(["eyeSquintLeft", "eyeWideRight", "eyeLookDownLeft"])
    assert squint.morphs is not None
    for k, name in enumerate(squint.morphs.names):
        turn = seen_turns(moved, squint.morphs.skin[k].astype(np.float64))
        assert turn.max() < 90.0, (name, turn.max())


# --------------------------------------------------------------------------- fitting


def _front(sample: PhotographedSubject) -> Camera:
    cam = next(c for c in sample.subject.cameras if c.view == "front")
    return Camera(cam.rotation, cam.translation, cam.focal_px, cam.width, cam.height)


def _photo(sample: PhotographedSubject, model: facesdk.FaceModel) -> NDArray[np.uint8]:
    """The front photo ``sample`` would have of ``model`` (its true head changed)."""
    shot = dataclasses.replace(sample, model=model).photographed(_front(sample))
    alpha = shot.rgba[..., 3:4].astype(np.float64) / 255.0
    background = np.array([140.0, 148.0, 158.0])
    return (shot.rgba[..., :3] * alpha + background * (1.0 - alpha)).round().astype(np.uint8)


def _eye_pixels(model: facesdk.FaceModel, camera: Any) -> NDArray[np.bool_]:
    out = render(model, camera)
    seen: NDArray[np.bool_] = (out.triangle < 0) & (out.rgba[..., 3] == 255)
    return seen


def _iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@dataclasses.dataclass(frozen=True)
class Built:
    sample: PhotographedSubject
    model: facesdk.FaceModel  # from the reconstruction, lids as the generic head's
    front: Any  # the reconstructed front camera


_BUILT: dict[int, Built] = {}


def _built(seed: int, **kwargs: Any) -> Built:
    key = seed if not kwargs else hash((seed, *sorted(kwargs.items())))
    if key not in _BUILT:
        sample = photographed_subject(seed, **kwargs)
        rec = reconstruct(sample.subject.marks)
        front = next(v for v in rec.views if v.view == "front")
        _BUILT[key] = Built(sample, adapt(rec), front)
    return _BUILT[key]


@pytest.mark.parametrize("seed", [3, 6, 8, 11])
def test_the_lids_fitted_to_the_front_photo_are_the_persons(seed: int) -> None:
    """People whose eyes stand 3-29 % less open than the generic head's, each lid
    tilted by up to 0.1 of the opening (the sample's variation), built from their
    marks: fitted to the front photo, the model's eyes show where the person's do.
    Measured: the eyes' pixels in the front photo overlap the model's 0.71-0.82 (IoU)
    before and 0.93-0.96 after (0.91-0.95 fitting each lid without its tilt)."""
    b = _built(seed)
    fitted = fit_eyelids(b.model, b.front, b.sample.photos["front"])
    report = fitted.eyelids
    assert report is not None and report.view == "front"
    truth = _eye_pixels(b.sample.model, _front(b.sample))
    before = _iou(_eye_pixels(b.model, b.front), truth)
    after = _iou(_eye_pixels(fitted, b.front), truth)
    assert after > 0.91 and after > before + 0.08, (before, after)
    assert b.sample.eyelids is not None
    for eye in report.eyes:
        up, low, up_tilt, low_tilt = b.sample.eyelids[eye.side]
        assert eye.columns >= 20 and not eye.note, eye
        assert abs(eye.upper - up) < 0.07 and abs(eye.lower - low) < 0.05, (eye, up, low)
        assert abs(eye.upper_tilt - up_tilt) < 0.045, (eye, up_tilt)
        assert abs(eye.lower_tilt - low_tilt) < 0.045, (eye, low_tilt)
        assert eye.opening_mm[1] < eye.opening_mm[0]
    assert "upper lid" in report.lines()[0]


def test_a_person_with_the_generic_eyes_keeps_them() -> None:
    b = _built(7, eyelids=False)
    fitted = fit_eyelids(b.model, b.front, b.sample.photos["front"])
    assert fitted.eyelids is not None
    for eye in fitted.eyelids.eyes:
        assert abs(eye.upper) < 0.04 and abs(eye.lower) < 0.04, eye
        assert abs(eye.upper_tilt) < 0.04 and abs(eye.lower_tilt) < 0.04, eye


def _fitted_to_lids(upper: float, lower: float) -> tuple[Built, facesdk.FaceModel]:
    """Seed 3's model fitted to a front photo of its true head with both eyes' lids
    closer by ``upper`` and ``lower``."""
    b = _built(3)
    truth = with_eyelids(b.sample.model, {side: (upper, lower) for side in SIDES})
    fitted = fit_eyelids(b.model, b.front, _photo(b.sample, truth))
    assert fitted.eyelids is not None
    return b, fitted


def test_eyes_shut_in_the_photo_keep_the_generic_lids_and_say_so() -> None:
    b, fitted = _fitted_to_lids(0.9, 0.1)
    assert fitted.eyelids is not None
    for eye in fitted.eyelids.eyes:
        assert eye.columns == 0 and "shut" in eye.note, eye
        assert (eye.upper, eye.lower) == (0.0, 0.0)
    assert np.array_equal(fitted.geometry.vertices, b.model.geometry.vertices)
    assert "looks shut" in fitted.eyelids.lines()[0]


def test_eyes_nearly_shut_in_the_photo_keep_some_opening() -> None:
    _, fitted = _fitted_to_lids(0.55, 0.25)
    assert fitted.eyelids is not None
    for eye in fitted.eyelids.eyes:
        assert abs(eye.upper + eye.lower - MAX_CLOSURE) < 1e-6, eye
        assert "nearly shut" in eye.note, eye
    ctx = _context(fitted)
    for side in SIDES:
        assert _opening_mm(ctx, side) > 3.0  # an opening for the rig's lids to close


def test_a_photo_without_the_eyes_leaves_the_lids() -> None:
    b = _built(3)
    blank = np.full_like(b.sample.photos["front"], 128)
    fitted = fit_eyelids(b.model, b.front, blank)
    assert fitted.eyelids is not None
    assert all(e.columns == 0 for e in fitted.eyelids.eyes)
    assert np.array_equal(fitted.geometry.vertices, b.model.geometry.vertices)
    with pytest.raises(facesdk.AdaptationError, match=r"front photo: expected an RGB image"):
        fit_eyelids(b.model, b.front, blank[..., 0])
