"""facesdk.registration: the photos' contributions to the texture registered to the front
photo's before they are blended, on synthetic people whose skin shows fine detail."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

import facesdk
from facesdk import registration
from facesdk.errors import TextureError
from facesdk.eyelids import _control_on_skin, _reattached
from facesdk.head import REGIONS
from facesdk.sample import PhotographedSubject, photographed_subject
from facesdk.texture import Texture, _layout, _region_weights

SIZE = 1024


@pytest.fixture(scope="module")
def person() -> PhotographedSubject:
    """Photos of the skin's own colours, mottled finely enough for a doubled feature to
    show."""
    return photographed_subject(3, lit=False, exposure_spread=0.0, skin_detail=0.15)


def _sunk(model: facesdk.FaceModel, mm: float) -> facesdk.FaceModel:
    """``model`` with its skin moved ``mm`` along its normals everywhere: geometry off
    the person's by that much, as a model's is where nothing measured it."""
    v = np.asarray(model.geometry.vertices, np.float64)
    n = np.asarray(model.geometry.normals, np.float64)
    moved = (v + mm * 1e-3 * n).astype(np.float32)
    geometry = replace(model.geometry, vertices=moved)
    out: facesdk.FaceModel = _reattached(
        replace(
            model, geometry=geometry, control_vertices=moved[_control_on_skin(model)], morphs=None
        )
    )
    return out


def _detail(image: np.ndarray) -> np.ndarray:
    grey = image.astype(np.float32).mean(axis=2)
    out: np.ndarray = grey - cv2.GaussianBlur(grey, (0, 0), 3)
    return out


def _blended(model: facesdk.FaceModel, tex: Texture) -> np.ndarray:
    """Texels of the region-pair blend bands where no region's photo has three
    quarters of the weight (well inside the seen skin)."""
    g = model.geometry
    layout = _layout(g.uvs, g.faces, model.regions, tex.size, 4)
    mixed = np.zeros(tex.size * tex.size, bool)
    mixed[layout.index[layout.band[layout.band_weights.max(axis=0) < 0.75]]] = True
    inner = cv2.erode(tex.seen.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    out: np.ndarray = mixed.reshape(tex.size, tex.size) & inner
    return out


def _kept_detail(tex: Texture, truth: np.ndarray, where: np.ndarray) -> float:
    """The texture's fine detail where ``where``, as a share of the true skin's there:
    two photos that disagree blend to less."""
    return float(np.mean(_detail(tex.image)[where] ** 2) / np.mean(_detail(truth)[where] ** 2))


def _textures(person: PhotographedSubject, model: facesdk.FaceModel) -> tuple[Texture, Texture]:
    cams, photos = person.subject.cameras, person.photos
    plain = facesdk.build_texture(model, cams, photos, size=SIZE, register=False)
    ours = facesdk.build_texture(model, cams, photos, size=SIZE)
    return plain, ours


def test_skin_a_few_mm_off_blends_without_doubling(person: PhotographedSubject) -> None:
    truth = cv2.resize(person.texture, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    exact_plain, _ = _textures(person, person.model)
    off = _sunk(person.model, -2.0)
    plain, ours = _textures(person, off)
    where = _blended(off, ours)
    assert where.sum() > 20000
    exact = _kept_detail(exact_plain, truth, where)
    before, after = _kept_detail(plain, truth, where), _kept_detail(ours, truth, where)
    print(
        f"\nfine detail kept where the photos blend: {before:.3f} of the skin's unregistered, "
        f"{after:.3f} registered ({exact:.3f} on the true skin)"
    )
    assert after > before + 0.05
    assert after > 0.95 * exact
    assert ours.registration is not None
    print("\n".join(ours.registration.lines()))
    assert ours.registration.reference == "front"
    sides = {v.view: v for v in ours.registration.views}
    for side in ("right", "left"):
        v = sides[side]
        assert v.used, side
        assert v.after < 0.8 * v.before, side
        # A 2 mm error seen at the sides' slant puts the photos' copies of a spot
        # about a millimetre apart.
        assert 0.3 < v.median_mm < 2.5, side
    # Where the front photo alone takes the skin, it stays as it was: the model's
    # front view shows it there.
    front = next(c for c in person.subject.cameras if c.view == "front")
    shots = [facesdk.render(off.with_texture(t), front) for t in (plain, ours)]
    g = off.geometry
    alone = _region_weights(
        g.faces.astype(np.int64), off.regions.astype(np.int64), g.n_vertices, 4
    )[:, REGIONS.index("front")]
    pure = (alone[g.faces] >= 1.0).all(axis=1)
    tri = shots[0].triangle
    inside = (shots[0].rgba[..., 3] == 255) & (tri >= 0) & pure[np.maximum(tri, 0)]
    assert inside.sum() > 100000
    photo = person.photos["front"][inside].astype(np.float64)
    errors = [np.sqrt(np.mean((s.rgba[..., :3][inside] - photo) ** 2)) for s in shots]
    assert errors[1] < errors[0] * 1.01


def test_the_true_skin_is_left_as_it_is(person: PhotographedSubject) -> None:
    truth = cv2.resize(person.texture, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    plain, ours = _textures(person, person.model)
    assert ours.registration is not None
    for v in ours.registration.views:
        assert v.median_mm < 0.1, v
    seen = ours.seen

    def psnr(t: Texture) -> float:
        err = t.image[seen].astype(np.float64) - truth[seen]
        return float(10 * np.log10(255.0**2 / np.mean(err**2)))

    assert psnr(ours) > psnr(plain) - 0.1


def test_photos_that_show_nothing_alike_move_nothing(person: PhotographedSubject) -> None:
    rng = np.random.default_rng(5)
    photos = {
        k: rng.integers(0, 256, v.shape, dtype=np.uint8) if k != "front" else v
        for k, v in person.photos.items()
    }
    tex = facesdk.build_texture(person.model, person.subject.cameras, photos, size=512)
    assert tex.registration is not None
    for v in tex.registration.views:
        assert not v.used or v.p95_mm < 0.5, v


def test_one_photo_or_none_asked_for_is_not_registered(person: PhotographedSubject) -> None:
    front = [c for c in person.subject.cameras if c.view == "front"]
    alone = facesdk.build_texture(person.model, front, {"front": person.photos["front"]}, size=256)
    assert alone.registration is None
    off = facesdk.build_texture(
        person.model, person.subject.cameras, person.photos, size=256, register=False
    )
    assert off.registration is None
    with pytest.raises(TextureError, match="register"):
        facesdk.build_texture(
            person.model, person.subject.cameras, person.photos, size=256, register="yes"
        )


def test_shifts_are_read_bilinearly_at_the_texels() -> None:
    # A map of 4x4 cells, each cell's shift its column and row.
    ys, xs = np.mgrid[0:4, 0:4].astype(np.float32)
    shift = np.ascontiguousarray(np.stack([xs, ys], axis=2))
    size = 8
    index = np.arange(size * size)
    got = registration.shifts_at(shift, registration.Reads.of(index, size, 4))
    got = got.reshape(size, size, 2)
    # Texel (r, c) of the 8-texel texture lies at ((c + 0.5) / 2 − 0.5) of the map.
    want = np.clip((np.arange(size) + 0.5) / 2 - 0.5, 0, 3)
    np.testing.assert_allclose(got[0, :, 0], want, atol=1e-6)
    np.testing.assert_allclose(got[:, 0, 1], want, atol=1e-6)
