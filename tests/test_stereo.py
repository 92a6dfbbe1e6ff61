"""The face's surface from where the photos agree (facesdk.stereo), on synthetic people
whose faces are known: one with fuller cheeks than the generic head's, which neither
the 14 points nor the outlines show."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import facesdk
from facesdk.landmarks import LANDMARKS
from facesdk.likeness import _surface_distance
from facesdk.reconstruct import reconstruct
from facesdk.sample import CHEEK_WIDTH_M, PhotographedSubject, cheek_centres, photographed_subject
from facesdk.stereo import work_photo

Array = NDArray[np.float64]


def _photos(sample: PhotographedSubject, rec: Any) -> dict[str, NDArray[np.uint8]]:
    cams = {v.view: v for v in rec.views}
    return {name: work_photo(p, cams[name]) for name, p in sample.photos.items()}


def _distances(model: facesdk.FaceModel, truth: facesdk.FaceModel) -> Array:
    """Each skin vertex's distance (mm) from the true head's skin, the truth put on the
    model by their landmarks (a similarity)."""
    from facesdk._mesh import similarity

    ours = np.array([model.landmarks[n] for n in LANDMARKS])
    theirs = np.array([truth.landmarks[n] for n in LANDMARKS])
    s, rot, t = similarity(theirs, ours)
    tv = s * np.asarray(truth.geometry.vertices, np.float64) @ rot.T + t
    mv = np.asarray(model.geometry.vertices, np.float64)
    out: Array = _surface_distance(mv, tv, np.asarray(truth.geometry.faces, np.int64)) * 1000
    return out


@pytest.fixture(scope="module")
def cheeky() -> tuple[PhotographedSubject, Any, dict[str, NDArray[np.uint8]]]:
    sample = photographed_subject(3, cheeks_mm=4.0)
    rec = reconstruct(sample.subject.marks)
    return sample, rec, _photos(sample, rec)


def test_fuller_cheeks_are_found_where_the_photos_agree(cheeky: Any) -> None:
    """Cheeks 4 mm fuller than the generic head's: shaped by the 14 points and the
    outlines, the model's cheeks lie 3 mm inside the person's (median within 14 mm of
    the cheeks' middles); fitted to where the photos agree, within 0.5 mm. Measured:
    2.9 mm -> 0.2 mm."""
    sample, rec, photos = cheeky
    plain = facesdk.adapt(rec, photos=photos, stereo=False)
    fitted = facesdk.adapt(rec, photos=photos)
    assert plain.surface is None
    report = fitted.surface
    assert report is not None and len(report.rounds) == 2 and not report.notes
    first = report.rounds[0]
    assert first.measured > 0.4 * first.points and first.used > 0.8 * first.measured
    assert report.after_mm < 0.5 * first.median_mm and report.after_mm < 0.15, report
    centres = cheek_centres(sample.model)
    # The true cheeks' middles, put on the model by the landmarks.
    truth_d = _distances(plain, sample.model)
    near = np.zeros(len(truth_d), bool)
    from facesdk._mesh import similarity

    ours = np.array([plain.landmarks[n] for n in LANDMARKS])
    theirs = np.array([sample.model.landmarks[n] for n in LANDMARKS])
    s, rot, t = similarity(theirs, ours)
    for c in s * centres @ rot.T + t:
        v = np.asarray(plain.geometry.vertices, np.float64)
        near |= np.linalg.norm(v - c, axis=1) < CHEEK_WIDTH_M
    before = float(np.median(truth_d[near]))
    after = float(np.median(_distances(fitted, sample.model)[near]))
    print(f"\ncheeks: {before:.2f} mm -> {after:.2f} mm (median); {report.lines()[0]}")
    assert before > 2.5 and after < 0.5, (before, after)
    # The rest of the face gets no worse.
    assert np.median(_distances(fitted, sample.model)[~near]) < np.median(truth_d[~near]) + 0.05


def test_a_face_the_points_already_shape_stays() -> None:
    """A person whose face is the generic head's, adapted: the fit keeps it (within
    0.1 mm of the points' and outlines' face, median)."""
    sample = photographed_subject(7)
    rec = reconstruct(sample.subject.marks)
    photos = _photos(sample, rec)
    plain = facesdk.adapt(rec, photos=photos, stereo=False)
    fitted = facesdk.adapt(rec, photos=photos)
    d_plain = _distances(plain, sample.model)
    d_fit = _distances(fitted, sample.model)
    face = d_plain < 5.0
    assert float(np.median(d_fit[face])) < float(np.median(d_plain[face])) + 0.1


def test_photos_that_agree_on_nothing_move_nothing(cheeky: Any) -> None:
    """Noise for photos: no point is measured, and the face stays as it was; a single
    photo cannot be compared and says so."""
    _, rec, photos = cheeky
    rng = np.random.default_rng(0)
    noise = {k: rng.integers(0, 256, p.shape, dtype=np.uint8) for k, p in photos.items()}
    plain = facesdk.adapt(rec, photos=noise, outlines=False, stereo=False)
    fitted = facesdk.adapt(rec, photos=noise, outlines=False)
    assert fitted.surface is not None and "too few" in fitted.surface.lines()[0]
    moved = np.linalg.norm(fitted.geometry.vertices - plain.geometry.vertices, axis=1)
    assert float(moved.max()) < 2e-4, moved.max()
    one = facesdk.adapt(rec, photos={"front": photos["front"]}, outlines=False)
    assert one.surface is not None and "fewer than two photos" in one.surface.lines()[0]
    assert np.array_equal(one.geometry.vertices, plain.geometry.vertices)
