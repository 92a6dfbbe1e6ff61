"""The whole texture job on a real head scan with a known skin (issue 5's check).

Photos of the Lee Perry-Smith scan (``../shared/assets``; skipped when absent), painted
at test time with a known skin and marked by projecting landmarks found on it by code
(:mod:`tests.scan`), go through reconstruct → adapt → texture. The textured model,
rendered from the photos' cameras and from views between them, must match the scan's
own renders in the face region, better than the model textured from the front photo
alone, and without seams at the region borders. Nothing from the scan is stored.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial import cKDTree

import facesdk
from facesdk._colour import linear_to_srgb8
from facesdk.head import REGIONS

from . import scan as scan_module
from .scan import ASSET, ScanSubject

pytestmark = pytest.mark.slow

#: Views between the photos: (yaw, pitch) in degrees, at 0.42 m (the scan's frame).
BETWEEN = {
    "yaw-40": (-40.0, 0.0),
    "yaw-20": (-20.0, 2.0),
    "yaw+20": (20.0, 2.0),
    "yaw+40": (40.0, 0.0),
    "above-right": (-25.0, 18.0),
    "below-left": (25.0, -15.0),
}
#: Renders for the comparisons are at half the photos' size (756 x 1008).
SIZE = (scan_module.WIDTH // 2, scan_module.HEIGHT // 2)


def _psnr(a: NDArray[np.uint8], b: NDArray[np.uint8]) -> float:
    err = a.astype(np.float64) - b.astype(np.float64)
    return float(10 * np.log10(255.0**2 / np.mean(err**2)))


@dataclass(frozen=True, eq=False)
class Job:
    subject: ScanSubject
    rec: facesdk.Reconstruction
    model: facesdk.FaceModel  # textured from the five photos
    front_only: facesdk.FaceModel  # textured from the front photo alone
    paper: facesdk.FaceModel  # the paper's blend alone: no gains, one band, one ring
    points_only: facesdk.FaceModel  # shaped by the 14 points alone, not the outlines
    outlines_only: facesdk.FaceModel  # and the outlines, not where the photos agree
    # rec frame = s R (scan frame) + t
    s: float
    rot: NDArray[np.float64]
    t: NDArray[np.float64]


@pytest.fixture(scope="module")
def subject() -> ScanSubject:
    if not ASSET.exists():
        pytest.skip(f"the head scan is not here: {ASSET}")
    return scan_module.photograph(scan_module.load_scan(ASSET))


@pytest.fixture(scope="module")
def job(subject: ScanSubject) -> Job:
    rec = facesdk.reconstruct(subject.marks)
    photos = subject.photos
    model = facesdk.adapt(rec, photos=photos)  # as facesdk build shapes it
    tex = facesdk.build_texture(model, rec.views, photos, size=1024)
    front = [v for v in rec.views if v.view == "front"]
    alone = facesdk.build_texture(model, front, {"front": photos["front"]}, size=1024)
    paper = facesdk.build_texture(
        model,
        rec.views,
        photos,
        size=1024,
        gain_compensation=False,
        multiband=False,
        blend_rings=1,
        register=False,
    )
    s, rot, t = scan_module.similarity(subject.scan.landmarks, rec.points)
    return Job(
        subject,
        rec,
        model.with_texture(tex),
        model.with_texture(alone),
        model.with_texture(paper),
        facesdk.adapt(rec),
        facesdk.adapt(rec, photos=photos, stereo=False),
        s,
        rot,
        t,
    )


def _face_mask(
    model: facesdk.FaceModel, ours: facesdk.Rendering, truth: facesdk.Rendering, cam: object
) -> NDArray[np.bool_]:
    """Pixels of the face that both renders cover fully: the model's skin (not its
    eyes: the scan's are closed) from the chin to the forehead, in front of the ears."""
    lm = model.landmarks
    tri = ours.triangle
    seen = (tri >= 0) & (ours.rgba[..., 3] == 255) & (truth.rgba[..., 3] == 255)
    rows, cols = np.nonzero(seen)
    g = model.geometry
    p = scan_module.surface_points(
        np.asarray(g.vertices, np.float64),
        np.asarray(g.faces, np.int64),
        tri[rows, cols],
        ours.barycentric[rows, cols],
    )
    # The face's own frame from the model's landmarks.
    origin = (lm["right_pupil"] + lm["left_pupil"]) / 2
    x = lm["left_pupil"] - lm["right_pupil"]
    x /= np.linalg.norm(x)
    up = (lm["right_eyebrow_inner"] + lm["left_eyebrow_inner"]) / 2 - lm["lip_center"]
    y = up - (up @ x) * x
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    local = (p - origin) @ np.stack([x, y, z]).T
    ears = np.array([lm[n] for n in lm if "_ear_" in n]) - origin
    brow = ((lm["right_eyebrow_inner"] + lm["left_eyebrow_inner"]) / 2 - origin) @ y
    lip = (lm["lip_center"] - origin) @ y
    face = (
        (local[:, 2] > (ears @ z).mean() + 0.03)
        & (local[:, 1] < brow + 0.045)
        & (local[:, 1] > lip - 0.045)
    )
    # The skin where the eyes are in front of it is not compared, nor 3 px around.
    rot = np.asarray(cam.rotation)  # type: ignore[attr-defined]
    trans = np.asarray(cam.translation)  # type: ignore[attr-defined]
    skin_depth = np.full(tri.shape, np.inf)
    skin_depth[rows, cols] = (p @ rot.T + trans)[:, 2]
    eyes = cv2.dilate((ours.depth < skin_depth - 1e-4).astype(np.uint8), np.ones((7, 7), np.uint8))
    mask = np.zeros(tri.shape, bool)
    mask[rows[face], cols[face]] = True
    mask &= ~eyes.astype(bool)
    # Away from the silhouettes, where a pixel mixes skin and background.
    both = ((ours.rgba[..., 3] == 255) & (truth.rgba[..., 3] == 255)).astype(np.uint8)
    return mask & cv2.erode(both, np.ones((7, 7), np.uint8)).astype(bool)


def _compare(job: Job, model: facesdk.FaceModel, cam: object, truth: facesdk.Rendering) -> float:
    ours = facesdk.render(model, cam, size=SIZE)  # type: ignore[arg-type]
    mask = _face_mask(model, ours, truth, cam)
    assert mask.sum() > 20000
    return _psnr(ours.rgba[..., :3][mask], truth.rgba[..., :3][mask])


def _views(job: Job) -> dict[str, tuple[object, facesdk.Rendering]]:
    """Every compared view: the model's camera and the scan's own render there. The
    photos' own (reconstructed) cameras, and the views between them, placed around the
    scan and carried into the reconstruction's frame by the similarity of the landmarks."""
    sub = job.subject
    out: dict[str, tuple[object, facesdk.Rendering]] = {}
    for view in job.rec.views:
        truth = scan_module.render_scan(sub.scan, sub.cameras[view.view], size=SIZE)
        out[view.view] = (view, truth)
    for name, (yaw, pitch) in BETWEEN.items():
        cam = scan_module.camera(sub.scan, yaw, pitch, 0.42)
        truth = scan_module.render_scan(sub.scan, cam, size=SIZE)
        out[name] = (scan_module.in_frame(cam, job.s, job.rot, job.t), truth)
    return out


@pytest.fixture(scope="module")
def views(job: Job) -> dict[str, tuple[object, facesdk.Rendering]]:
    return _views(job)


def test_the_landmarks_are_found_on_the_scan(subject: ScanSubject) -> None:
    scan = subject.scan
    lm = {n: scan.landmark(n) * 1000 for n in facesdk.LANDMARKS}  # mm
    # The asset's README: the IPD is about 1.21 units (62.9 mm at 0.052 m per unit).
    assert abs(scan.ipd_mm - 62.9) < 3.0
    assert scan.fit_rms_m < 0.005  # the generic head lies within millimetres of the scan
    # Each landmark on the scan's surface.
    samples = scan_module.surface_samples(scan.vertices, scan.faces, n=8)
    dist, _ = cKDTree(samples).query(scan.landmarks)
    assert dist.max() < 0.0008, dict(zip(facesdk.LANDMARKS, np.round(dist * 1000, 2), strict=True))
    # Symmetric pairs about the face's midline, at one height.
    mid = (lm["right_pupil"][0] + lm["left_pupil"][0]) / 2
    for key in ("pupil", "eyebrow_inner", "nose_corner", "ear_top", "ear_bottom", "lip_corner"):
        r, le = lm[f"right_{key}"], lm[f"left_{key}"]
        assert abs((r[0] + le[0]) / 2 - mid) < 4.0, key
        assert abs(r[1] - le[1]) < 4.0, key
    for key in ("nose_tip", "lip_center"):
        assert abs(lm[key][0] - mid) < 2.5, key
    # Anthropometric order and sizes (Farkas): mouth 40-60 mm, ear 55-72 mm long,
    # the nose tip the most forward point, the ears behind the eyes.
    assert 40 < lm["left_lip_corner"][0] - lm["right_lip_corner"][0] < 60
    for side in ("right", "left"):
        assert 55 < lm[f"{side}_ear_top"][1] - lm[f"{side}_ear_bottom"][1] < 72
        assert lm[f"{side}_ear_top"][2] < lm[f"{side}_pupil"][2] - 60
    assert lm["nose_tip"][2] == max(p[2] for p in lm.values())
    assert lm["left_eyebrow_inner"][1] > lm["left_pupil"][1] > lm["nose_tip"][1]
    assert lm["nose_tip"][1] > lm["left_nose_corner"][1] > lm["lip_center"][1]
    # Every landmark marked in two photos at least; the far ear hidden in each profile.
    seen = subject.visible
    assert seen.sum(axis=0).min() >= 2
    views = [img["view"] for img in subject.marks["images"]]
    for view, far in (("right", "left_ear_top"), ("left", "right_ear_top")):
        assert not seen[views.index(view), facesdk.LANDMARKS.index(far)]


def test_the_painted_skin_renders_where_it_was_painted(subject: ScanSubject) -> None:
    """The scan's UVs are read in the glTF convention (v down): a render shows, at each
    pixel, the skin painted at that pixel's surface point."""
    scan, cam = subject.scan, subject.cameras["front"]
    truth = subject.truth["front"]
    # Unlit, so the render shows the texture's own colours.
    flat = facesdk.render_mesh(
        scan.vertices,
        scan.faces,
        cam,
        uvs=scan.uvs,
        texture=scan.texture,
        specular=0.0,
        ambient=1.0,
        lights=[],
    )
    inside = (flat.triangle >= 0) & (flat.rgba[..., 3] == 255)
    rows, cols = np.nonzero(inside)
    pick = np.random.default_rng(0).choice(len(rows), 20000, replace=False)
    rows, cols = rows[pick], cols[pick]
    points = scan_module.surface_points(
        scan.vertices, scan.faces, flat.triangle[rows, cols], flat.barycentric[rows, cols]
    )
    painted = linear_to_srgb8(scan.skin(points))
    assert _psnr(flat.rgba[rows, cols, :3], painted) > 35.0
    flipped = facesdk.render_mesh(
        scan.vertices,
        scan.faces,
        cam,
        uvs=scan.uvs * [1, -1] + [0, 1],
        texture=scan.texture,
        specular=0.0,
        ambient=1.0,
        lights=[],
    )
    assert _psnr(flipped.rgba[rows, cols, :3], painted) < 25.0
    # The photo's light is soft: the lit render stays within 25 % of the skin's colour.
    ratio = truth.rgba[rows, cols, :3].mean() / flat.rgba[rows, cols, :3].mean()
    assert 0.8 < ratio < 1.1


def test_the_reconstruction_matches_the_scan(job: Job) -> None:
    """The reconstruction's points are the scan's landmarks up to a similarity, at the
    scale the marks file's IPD gives."""
    sub = job.subject
    mapped = job.s * sub.scan.landmarks @ job.rot.T + job.t
    err_mm = np.linalg.norm(mapped - job.rec.points, axis=1) / job.s * 1000
    assert err_mm.max() < 2.0, dict(zip(facesdk.LANDMARKS, np.round(err_mm, 2), strict=True))
    assert abs(job.s - 1.0) < 0.01
    for view in job.rec.views:
        assert view.rms_px < 2.5, view.view


def test_renders_back_at_the_photos_cameras(
    job: Job, views: dict[str, tuple[object, facesdk.Rendering]]
) -> None:
    for name in scan_module.SHOTS:
        cam, truth = views[name]
        mine = _compare(job, job.model, cam, truth)
        alone = _compare(job, job.front_only, cam, truth)
        paper = _compare(job, job.paper, cam, truth)
        print(f"\n{name}: {mine:.2f} dB, front photo alone {alone:.2f}, paper's blend {paper:.2f}")
        assert mine > 24.0, name
        assert mine > paper + 0.2, name  # the extensions help in every view
        if name in ("right", "left"):
            assert mine > alone + 5.0, name
        elif name in ("forehead", "chin"):
            # The forehead and chin photos' own regions are a small part of the face
            # mask there; the brows, the face's strongest detail, come from the front
            # photo, and the adapted brow ridge sits a few mm off the scan's.
            assert mine > alone + 0.3, name
        else:
            # At its own camera the front photo alone renders back almost exactly.
            assert mine > alone - 3.0, name


def test_renders_between_the_photos_better_than_the_front_photo_alone(
    job: Job, views: dict[str, tuple[object, facesdk.Rendering]]
) -> None:
    gains = []
    for name in BETWEEN:
        cam, truth = views[name]
        mine = _compare(job, job.model, cam, truth)
        alone = _compare(job, job.front_only, cam, truth)
        paper = _compare(job, job.paper, cam, truth)
        print(f"\n{name}: {mine:.2f} dB, front photo alone {alone:.2f}, paper's blend {paper:.2f}")
        assert mine > 27.0, name
        assert mine > paper + 0.5, name
        assert mine > alone + (2.0 if "20" not in name else 0.3), name
        gains.append(mine - alone)
    assert np.mean(gains) > 3.0


def _gradient(img: NDArray[np.generic]) -> NDArray[np.float64]:
    img = np.asarray(img, np.float64)
    out = np.zeros(img.shape[:2])
    out[:-1, :-1] = np.linalg.norm(img[1:, :-1] - img[:-1, :-1], axis=2) + np.linalg.norm(
        img[:-1, 1:] - img[:-1, :-1], axis=2
    )
    return out


def _seam(r: facesdk.Rendering, truth: facesdk.Rendering, band: NDArray[np.bool_]) -> float:
    """How fast the error against the scan changes in ``band``, at low frequency."""
    diff = r.rgba[..., :3].astype(np.float32) - truth.rgba[..., :3].astype(np.float32)
    return float(_gradient(cv2.GaussianBlur(diff, (0, 0), 3))[band].mean())


def test_no_seam_at_region_borders(
    job: Job, views: dict[str, tuple[object, facesdk.Rendering]]
) -> None:
    """In renders from the front and between the photos, across the region borders
    (pixels within 4 px of a change of the skin's region) the colour changes no faster
    than the scan's own does there, and the error against the scan changes more slowly
    there (at low frequency: exposure and shading steps) than with the paper's blend
    alone."""
    ratios = []
    for name in ("front", *BETWEEN):
        cam, truth = views[name]
        ours = facesdk.render(job.model, cam, size=SIZE)  # type: ignore[arg-type]
        paper = facesdk.render(job.paper, cam, size=SIZE)  # type: ignore[arg-type]
        mask = _face_mask(job.model, ours, truth, cam)
        tri = ours.triangle
        region = np.full(tri.shape, -1)
        region[tri >= 0] = job.model.regions[tri[tri >= 0]]
        border = np.zeros(tri.shape, bool)
        border[:-1] |= (region[:-1] != region[1:]) & (region[:-1] >= 0) & (region[1:] >= 0)
        border[:, :-1] |= (
            (region[:, :-1] != region[:, 1:]) & (region[:, :-1] >= 0) & (region[:, 1:] >= 0)
        )
        band = cv2.dilate(border.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        band &= mask
        assert band.sum() > 5000, name
        # Regions meeting in the band: the front with the forehead, chin and sides.
        assert len(set(region[band].tolist())) >= 3, name
        g = _gradient(ours.rgba[..., :3])[band].mean()
        g_truth = _gradient(truth.rgba[..., :3])[band].mean()
        assert g < 0.9 * g_truth, name

        ratios.append(_seam(ours, truth, band) / _seam(paper, truth, band))
        print(
            f"\n{name}: border gradient {g / g_truth:.2f} of the scan's, "
            f"seam {ratios[-1]:.2f} of the paper's"
        )
        assert ratios[-1] < 0.95, name
    assert np.mean(ratios) < 0.9
    assert set(REGIONS) >= {"front", "forehead", "chin"}


def test_the_outlines_shape_the_head(
    job: Job, views: dict[str, tuple[object, facesdk.Rendering]]
) -> None:
    """The model against the scan (facesdk.likeness): the face surface, the skull above
    the brows, and the outline of the head above the neck, shaped by the 14 points
    alone and with the photos (their outlines, then where they agree: what facesdk
    build does)."""
    from facesdk.likeness import likeness

    sub = job.subject
    scan = SimpleNamespace(
        geometry=SimpleNamespace(vertices=sub.scan.vertices, faces=sub.scan.faces),
        landmarks=dict(zip(facesdk.LANDMARKS, sub.scan.landmarks, strict=True)),
        texture=None,
    )
    names = ("front", "forehead", "chin", "right", "left", "yaw-40", "yaw-20", "yaw+20", "yaw+40")
    cams = [(name, views[name][0]) for name in names]

    def measure(model: facesdk.FaceModel) -> tuple[float, float, float, float, float]:
        m = likeness(model, scan, cams)
        return (m.face_mm, m.face_p90_mm, m.skull_mm, m.skull_p90_mm, m.outline_iou)

    before = measure(job.points_only)
    outlined = measure(job.outlines_only)
    after = measure(job.model)
    for label, m in (
        ("14 points alone", before),
        ("with the outlines", outlined),
        ("and where the photos agree", after),
    ):
        print(
            f"\n{label}: face surface {m[0]:.2f} mm median ({m[1]:.2f} at the 90th "
            f"percentile), skull above the brows {m[2]:.2f} mm ({m[3]:.2f}), head outline "
            f"IoU {m[4]:.3f} (median of 9 views)"
        )
    for v in job.model.outlines.views:
        print(f"  {v.view}: {v.source}, IoU with its mask {v.iou_before:.3f} -> {v.iou_after:.3f}")
    assert job.model.outlines.notes == []
    # The goal is 1.5 mm: the outlines make it 1.7, where the photos agree 0.4.
    assert outlined[0] < before[0] - 0.5 and outlined[0] < 2.0
    assert after[0] < 1.0 and after[1] < 0.6 * outlined[1]
    assert after[2] < 4.0 and after[3] < 0.6 * before[3]
    assert after[4] > 0.95 > before[4]


def test_the_scans_shut_eyes_are_seen_shut(job: Job) -> None:
    """The scan's eyes are closed: the lid fit finds no opening in its front photo,
    says the eyes look shut, and keeps the lids as they are; the iris fit finds no
    iris and keeps the irises."""
    front = next(v for v in job.rec.views if v.view == "front")
    plain = job.points_only
    fitted = facesdk.fit_eyelids(plain, front, job.subject.photos["front"])
    assert fitted.eyelids is not None
    lines = fitted.eyelids.lines()
    print("\n" + "\n".join(lines))
    assert all(e.columns == 0 and "looks shut" in e.note for e in fitted.eyelids.eyes), lines
    assert np.array_equal(fitted.geometry.vertices, plain.geometry.vertices)
    # Nor are their irises seen: they keep theirs.
    irises = facesdk.fit_irises(plain, front, job.subject.photos["front"])
    assert irises.irises is not None
    print("\n".join(irises.irises.lines()))
    assert all(m.rays == 0 for m in irises.irises.measured.values())
    for name, mesh in plain.eyes.items():
        assert np.array_equal(irises.eyes[name].vertices, mesh.vertices), name
