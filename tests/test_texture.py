"""facesdk.build_texture (§2.5) on synthetic people photographed with a known skin."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pygltflib
import pytest

import facesdk
from facesdk._colour import linear_to_srgb8, srgb8_to_linear
from facesdk.head import REGIONS
from facesdk.sample import PhotographedSubject, photographed_subject
from facesdk.texture import Texture, _uv_raster

from .test_export import validate


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    err = a.astype(np.float64) - b.astype(np.float64)
    return float(10 * np.log10(255.0**2 / np.mean(err**2)))


@pytest.fixture(scope="module")
def unlit() -> PhotographedSubject:
    """Photos that show the skin's own colours: the texture must come back."""
    return photographed_subject(3, lit=False, exposure_spread=0.0)


@pytest.fixture(scope="module")
def lit() -> PhotographedSubject:
    """Phone-like photos: a room light and a different exposure per photo."""
    return photographed_subject(7)


@pytest.fixture(scope="module")
def pipeline(lit: PhotographedSubject) -> tuple[facesdk.Reconstruction, facesdk.FaceModel]:
    rec = facesdk.reconstruct(lit.subject.marks)
    model = facesdk.adapt(rec)
    tex = facesdk.build_texture(model, rec.views, lit.photos, size=1024)
    return rec, model.with_texture(tex)


def test_the_known_texture_comes_back(unlit: PhotographedSubject) -> None:
    tex = facesdk.build_texture(unlit.model, unlit.subject.cameras, unlit.photos, size=1024)
    truth = cv2.resize(unlit.texture, (1024, 1024), interpolation=cv2.INTER_AREA)
    assert tex.seen.mean() > 0.5
    psnr = _psnr(tex.image[tex.seen], truth[tex.seen])
    print(f"\nknown skin from true cameras: {psnr:.1f} dB over the seen texels")
    assert psnr > 40.0
    # Each region's own texels, from its own photo.
    for k, name in enumerate(tex.views):
        mine = tex.seen & (tex.source == k)
        assert mine.sum() > 5000, name
        assert _psnr(tex.image[mine], truth[mine]) > 36.0, name
    np.testing.assert_allclose(tex.gains, 1.0, atol=0.01)
    assert tex.iris_colour is not None
    np.testing.assert_allclose(tex.iris_colour, unlit.iris, rtol=0.25, atol=0.01)


def test_gains_undo_each_photos_exposure(lit: PhotographedSubject) -> None:
    tex = facesdk.build_texture(lit.model, lit.subject.cameras, lit.photos, size=512)
    front = lit.exposure["front"]
    for k, name in enumerate(tex.views):
        relative = lit.exposure[name] / front
        # Shading differs between photos too, so only close, not exact.
        np.testing.assert_allclose(tex.gains[k] * relative, 1.0, atol=0.06, err_msg=name)
    plain = facesdk.build_texture(
        lit.model, lit.subject.cameras, lit.photos, size=512, gain_compensation=False
    )
    np.testing.assert_array_equal(plain.gains, 1.0)


def test_renders_back_like_the_photos_better_than_the_front_photo_alone(
    lit: PhotographedSubject, pipeline: tuple[facesdk.Reconstruction, facesdk.FaceModel]
) -> None:
    rec, model = pipeline
    assert model.texture is not None
    front_view = next(v for v in rec.views if v.view == "front")
    front_only = model.with_texture(
        facesdk.build_texture(model, [front_view], {"front": lit.photos["front"]}, size=1024)
    )
    for k, view in enumerate(rec.views):
        ours = facesdk.render(model, view)
        alone = facesdk.render(front_only, view)
        inside = (ours.rgba[..., 3] == 255) & (ours.triangle >= 0)
        # The photo at the front photo's exposure, as the texture is.
        linear = srgb8_to_linear(lit.photos[view.view]) * model.texture.gains[k]
        photo8 = linear_to_srgb8(np.clip(linear, 0, 1))
        mine = _psnr(ours.rgba[..., :3][inside], photo8[inside])
        theirs = _psnr(alone.rgba[..., :3][inside], photo8[inside])
        print(f"\n{view.view}: {mine:.1f} dB, front photo alone {theirs:.1f} dB")
        assert mine > 28.0, view.view
        if view.view == "front":
            assert mine > theirs - 0.5
        else:
            assert mine > theirs + 2.0, view.view


def _gradient(img: np.ndarray) -> np.ndarray:
    img = img.astype(np.float64)
    out = np.zeros(img.shape[:2])
    out[:-1, :-1] = np.linalg.norm(img[1:, :-1] - img[:-1, :-1], axis=2) + np.linalg.norm(
        img[:-1, 1:] - img[:-1, :-1], axis=2
    )
    return out


def test_no_seam_at_region_borders(
    lit: PhotographedSubject, pipeline: tuple[facesdk.Reconstruction, facesdk.FaceModel]
) -> None:
    """Across region borders the colour changes no faster than the true skin's does there,
    and the extensions (wider bands, gains, two-band blending) make the seams fainter
    than the paper's blend alone."""
    rec, model = pipeline
    tex = model.texture
    assert tex is not None
    truth = cv2.resize(lit.texture, (tex.size, tex.size), interpolation=cv2.INTER_AREA)
    region = _region_map(model, tex)
    border = np.zeros(region.shape, bool)
    border[:-1] |= (region[:-1] != region[1:]) & (region[:-1] >= 0) & (region[1:] >= 0)
    border[:, :-1] |= (
        (region[:, :-1] != region[:, 1:]) & (region[:, :-1] >= 0) & (region[:, 1:] >= 0)
    )
    band = cv2.dilate(border.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & tex.seen
    assert band.sum() > 5000
    assert _gradient(tex.image)[band].mean() <= 1.1 * _gradient(truth)[band].mean()

    def seam(t: Texture) -> float:
        # How fast the error against the true skin changes across the borders, at low
        # frequency (shading and exposure steps).
        diff = cv2.GaussianBlur(t.image.astype(np.float32) - truth.astype(np.float32), (0, 0), 4)
        return float(_gradient(diff)[band].mean())

    paper = facesdk.build_texture(
        model,
        rec.views,
        lit.photos,
        size=tex.size,
        gain_compensation=False,
        multiband=False,
        blend_rings=1,
        register=False,
    )
    assert seam(tex) < 0.85 * seam(paper)


def _region_map(model: facesdk.FaceModel, tex: Texture) -> np.ndarray:
    """The region of the triangle under each texel (−1 off the skin)."""
    tri, _ = _uv_raster(model.geometry.uvs, model.geometry.faces, tex.size)
    out = np.full(tri.shape, -1, np.int64)
    out[tri >= 0] = model.regions[tri[tri >= 0]]
    return out


def test_missing_photos_fall_back_to_the_others(unlit: PhotographedSubject) -> None:
    photos = {k: v for k, v in unlit.photos.items() if k != "chin"}
    tex = facesdk.build_texture(unlit.model, unlit.subject.cameras, photos, size=512)
    assert tex.views == tuple(v.view for v in unlit.subject.cameras if v.view != "chin")
    full = facesdk.build_texture(unlit.model, unlit.subject.cameras, unlit.photos, size=512)
    chin = _region_map(unlit.model, full) == REGIONS.index("chin")
    # The chin's texels that other photos see still get colour, and the right one.
    both = chin & tex.seen
    assert both.sum() > 0.5 * (chin & full.seen).sum()
    truth = cv2.resize(unlit.texture, (512, 512), interpolation=cv2.INTER_AREA)
    assert _psnr(tex.image[both], truth[both]) > 33.0


def test_bad_input_is_a_clear_error(unlit: PhotographedSubject) -> None:
    cams, photos = unlit.subject.cameras, unlit.photos
    with pytest.raises(facesdk.TextureError, match="power of two"):
        facesdk.build_texture(unlit.model, cams, photos, size=1000)
    with pytest.raises(facesdk.TextureError, match="no camera of that name"):
        facesdk.build_texture(unlit.model, cams, {**photos, "nape": photos["front"]}, size=256)
    with pytest.raises(facesdk.TextureError, match="do not match"):
        squashed = {**photos, "front": photos["front"][:, : photos["front"].shape[1] // 2]}
        facesdk.build_texture(unlit.model, cams, squashed, size=256)
    with pytest.raises(facesdk.TextureError, match="uint8 RGB"):
        facesdk.build_texture(unlit.model, cams, {"front": photos["front"][..., 0]}, size=256)
    with pytest.raises(facesdk.TextureError, match="no photo matches"):
        facesdk.build_texture(unlit.model, cams, {}, size=256)
    # A camera turned round where it stands, away from the head.
    front = next(c for c in cams if c.view == "front")
    turn = np.diag([-1.0, 1.0, -1.0])
    away = facesdk.Camera(
        turn @ front.rotation,
        turn @ front.translation,
        front.focal_px,
        front.width,
        front.height,
    )
    object.__setattr__(away, "view", "front")  # a Camera has no view name of its own
    with pytest.raises(facesdk.TextureError, match="sees nothing of the head"):
        facesdk.build_texture(unlit.model, [away], {"front": photos["front"]}, size=256)


def test_photos_at_another_scale_of_their_cameras(unlit: PhotographedSubject) -> None:
    big = {k: cv2.resize(v, (v.shape[1] * 2, v.shape[0] * 2)) for k, v in unlit.photos.items()}
    a = facesdk.build_texture(unlit.model, unlit.subject.cameras, unlit.photos, size=256)
    b = facesdk.build_texture(unlit.model, unlit.subject.cameras, big, size=256)
    assert _psnr(a.image[a.seen], b.image[a.seen]) > 35.0


def test_the_textured_model_exports_and_passes_the_validator(
    tmp_path: Path, pipeline: tuple[facesdk.Reconstruction, facesdk.FaceModel]
) -> None:
    _, model = pipeline
    path = model.write_glb(tmp_path / "face.glb")
    report = validate(path)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    gltf = pygltflib.GLTF2().load(str(path))
    assert len(gltf.images) == 1 and gltf.images[0].mimeType == "image/png"
    skin = next(m for m in gltf.meshes if m.name == "head")
    material = gltf.materials[skin.primitives[0].material]
    assert material.pbrMetallicRoughness.baseColorTexture is not None
