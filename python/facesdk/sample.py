"""The sample subject's photos: a synthetic person with a procedural skin, photographed.

:func:`photographed_subject` takes a :func:`~facesdk.synthetic.synthetic_subject` (the
known landmarks, cameras and marks), adapts the generic head to its true landmarks,
paints it with a procedural skin (tone and its slow variation, cheeks, lips, brows,
freckles, short hair, fine grain; iris colour) and renders it from the five cameras, as
a phone would take the photos: a room light fixed to the head, a plain background, and
a slightly different exposure and white balance per photo. The result is what the demo
and the texture tests start from, with the true texture to compare against.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ._colour import linear_to_srgb8, srgb8_to_linear
from ._io import encode_image, write_bytes_atomic, write_json_atomic
from .adapt import adapt
from .eyelids import with_eyelids
from .head import generic_head
from .irises import iris_radius_mm, with_irises
from .landmarks import LANDMARKS
from .model import FaceModel
from .pipeline import LoadedFace
from .render import Camera, SkinTexture, render
from .synthetic import SyntheticSubject, synthetic_subject
from .texture import _layout, _push_pull

__all__ = ["PhotographedSubject", "photographed_subject", "procedural_skin"]

F32 = NDArray[np.float32]

#: Linear-RGB skin tones from light to dark (sRGB about #f1c7a9, #e0ac8a, #c68863,
#: #a0663f, #6f4429).
_TONES = np.array(
    [
        [0.88, 0.57, 0.40],
        [0.75, 0.41, 0.25],
        [0.56, 0.25, 0.12],
        [0.35, 0.13, 0.05],
        [0.16, 0.06, 0.02],
    ]
)
_IRIS = np.array([[0.12, 0.06, 0.02], [0.05, 0.12, 0.22], [0.08, 0.13, 0.05], [0.20, 0.11, 0.04]])


@dataclass(frozen=True, eq=False)
class PhotographedSubject:
    """A synthetic person, their photos and the truth behind them.

    Attributes
    ----------
    subject : SyntheticSubject
        True landmarks, cameras and the marks document.
    model : FaceModel
        The true head (the generic head adapted to the true landmarks), textured.
    texture : (S, S, 3) uint8
        The true skin texture (sRGB), in the head's UV layout.
    iris : (3,) float
        The true iris colour (linear RGB).
    photos : dict of str to (h, w, 3) uint8
        RGB photos by view name.
    exposure : dict of str to (3,) float
        Each photo's exposure and white-balance gain (linear light).
    lit : bool
        Whether the photos were taken in the room light (else in the skin's own
        colours).
    eyelids : dict of str to (float, float)
        How far each eye's (``right``, ``left``) upper and lower lids stand closer to
        the other than the generic head's, as fractions of its opening, and each lid's
        tilt (see :func:`facesdk.eyelids.with_eyelids`).
    iris_mm : float or None
        The true radius (mm) of both irises, as seen from in front (see
        :func:`facesdk.irises.with_irises`).
    """

    subject: SyntheticSubject
    model: FaceModel
    texture: NDArray[np.uint8]
    iris: NDArray[np.float64]
    photos: dict[str, NDArray[np.uint8]]
    exposure: dict[str, NDArray[np.float64]]
    lit: bool = True
    eyelids: dict[str, tuple[float, ...]] | None = None
    iris_mm: float | None = None

    def photographed(
        self, camera: Camera, *, size: tuple[int, int] | None = None, exposure: str = "front"
    ) -> Any:
        """The true head as a photo taken from ``camera`` (of the subject's frame) would
        show it, in the photos' light at the exposure of the photo ``exposure``, on a
        transparent background: what a model textured from the photos should render."""
        out = _shot(_look(self.model, self.texture, self.iris), camera, lit=self.lit, size=size)
        gain = np.asarray(self.exposure[exposure], np.float32)
        lin = np.clip(srgb8_to_linear(out.rgba[..., :3]) * gain, 0, 1)
        out.rgba[..., :3] = linear_to_srgb8(lin)
        return out

    def write_photos(
        self,
        folder: str | os.PathLike[str],
        *,
        views: Iterable[str] | None = None,
        quality: int = 93,
    ) -> Path:
        """Write the photos as ``folder/photos/VIEW.jpg`` and a ``folder/marks.json``
        that names them, as a person would hand them to ``facesdk build``; return the
        marks file's path.

        ``views`` keeps only those photos (the marks of the others stay, without a
        file); ``quality`` is the JPEG quality.
        """
        root = Path(folder)
        keep = set(self.photos if views is None else views)
        doc = dict(self.subject.marks)
        doc["images"] = [dict(img) for img in doc["images"]]
        for img in doc["images"]:
            if img["view"] in keep:
                data = encode_image(self.photos[img["view"]], "jpeg", quality=quality)
                write_bytes_atomic(root / "photos" / f"{img['view']}.jpg", data)
                img["file"] = f"photos/{img['view']}.jpg"
        return write_json_atomic(root / "marks.json", doc)


def _gauss(d2: F32, sigma: float) -> F32:
    out: F32 = np.exp(-0.5 * d2 / sigma**2).astype(np.float32)
    return out


def procedural_skin(rng: np.random.Generator, *, size: int = 1024) -> tuple[F32, F32]:
    """A procedural skin texture (linear RGB, (size, size, 3)) in the generic head's UV
    layout, and its iris colour; painted on the generic head's surface points (mm)."""
    head = generic_head()
    g = head.geometry
    layout = _layout(g.uvs, g.faces, head.regions, size, 4)
    rows, cols = layout.rows, layout.cols
    corner = layout.corner.astype(np.int64)
    b = layout.bary
    v = g.vertices.astype(np.float32) * 1000.0
    p = (
        (1 - b[:, :1] - b[:, 1:]) * v[corner[:, 0]]
        + b[:, :1] * v[corner[:, 1]]
        + b[:, 1:] * v[corner[:, 2]]
    )
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    marks = {n: np.asarray(lm.position) * 1000.0 for n, lm in head.landmarks.items()}

    tone = _TONES[rng.integers(len(_TONES))] * rng.uniform(0.9, 1.1, 3)
    colour = np.tile(tone.astype(np.float32), (len(p), 1))
    # Slow variation of tone over the head (a few random waves, ±6 %).
    wave = np.zeros(len(p), np.float32)
    for _ in range(6):
        k = rng.normal(0, 1, 3)
        k *= rng.uniform(0.02, 0.06) / np.linalg.norm(k)
        wave += np.sin(p @ k.astype(np.float32) + rng.uniform(0, 2 * np.pi)).astype(np.float32)
    colour *= (1 + 0.025 * wave)[:, None]
    # Cheeks: a red flush.
    for side in ("right", "left"):
        c = marks[f"{side}_pupil"] + np.array([0.0, -32.0, -8.0])
        flush = _gauss(np.sum((p - c) ** 2, axis=1), 14.0) * rng.uniform(0.15, 0.3)
        colour *= 1 - flush[:, None] * np.array([0.0, 0.35, 0.3], np.float32)
    # Lips: redder and darker, in an ellipse around the mouth line.
    lip = marks["lip_center"]
    half_width = abs(marks["left_lip_corner"][0] - marks["right_lip_corner"][0]) / 2
    r2 = (x / half_width) ** 2 + ((y - lip[1]) / 7.5) ** 2
    lips = (_smoothstep_desc(r2, 0.75, 1.1) * (z > lip[2] - 20)).astype(np.float32)
    lip_colour = np.array([0.45, 0.10, 0.10], np.float32) * rng.uniform(0.7, 1.1)
    colour = colour * (1 - lips[:, None]) + lip_colour * lips[:, None]
    # Brows: hair strokes along an arc above each eye.
    hair = np.array([0.035, 0.022, 0.012], np.float32) * rng.uniform(0.5, 3.0)
    for side, sign in (("right", -1.0), ("left", 1.0)):
        inner = marks[f"{side}_eyebrow_inner"]
        t = (x - inner[0]) * sign  # from the inner end outwards
        arc = inner[1] + 3.0 + 5.0 * np.sin(np.clip(t / 48.0, 0, 1) * np.pi) - 0.08 * t
        band = (
            _gauss((y - arc) ** 2, 3.0)
            * (t > -2)
            * (t < 50)
            * (z > inner[2] - 40)
            * _smoothstep_desc(t, 38.0, 50.0)
        )
        strokes = 0.6 + 0.4 * np.sin(t * 2.1 + y * 1.3 + rng.uniform(0, 6)) ** 2
        dens = np.clip(band * strokes * 1.3, 0, 1).astype(np.float32)
        colour = colour * (1 - dens[:, None]) + hair * dens[:, None]
    # Freckles on the nose and cheeks (each evaluated near its centre only).
    nose = marks["nose_tip"]
    by_x = np.argsort(x)
    xs = x[by_x]
    shade = np.ones(len(p), np.float32)
    for _ in range(int(rng.integers(60, 220))):
        c = nose + np.array([rng.normal(0, 28), rng.normal(10, 14), 0.0])
        c[2] = nose[2] - 8 - 0.012 * (c[0] ** 2)
        radius = rng.uniform(0.5, 1.2)
        lo, hi = np.searchsorted(xs, [c[0] - 4 * radius, c[0] + 4 * radius])
        near = by_x[lo:hi]
        spot = _gauss(np.sum((p[near] - c) ** 2, axis=1), radius) * rng.uniform(0.2, 0.45)
        shade[near] *= 1 - spot
    colour *= 1 - (1 - shade)[:, None] * np.array([0.8, 1.0, 1.1], np.float32) * 0.45
    # Short hair on the scalp above a hairline.
    hairline = 60.0 + 10.0 * np.cos(np.arctan2(x, z - marks["nose_tip"][2] + 90) * 2)
    scalp = _smoothstep_asc(y - hairline, -4.0, 6.0).astype(np.float32)
    grain = 0.8 + 0.2 * np.sin(x * 1.1 + y * 0.7) * np.sin(y * 1.3 - z * 0.9)
    colour = (
        colour * (1 - scalp[:, None]) + (hair * grain[:, None]).astype(np.float32) * scalp[:, None]
    )
    # Fine grain everywhere (pores): ±4 % at about 3 mm.
    fine = (
        np.sin(x * 2.1 + np.sin(y * 1.7)) * np.sin(y * 2.3 + np.sin(z * 1.9)) * np.sin(z * 1.7 + x)
    )
    colour *= (1 + 0.04 * fine)[:, None].astype(np.float32)

    image = np.zeros((size, size, 3), np.float32)
    image[rows, cols] = np.clip(colour, 0.0, 1.0)
    covered = np.zeros((size, size), np.float32)
    covered[rows, cols] = 1.0
    image = _push_pull(image, covered)
    iris = (_IRIS[rng.integers(len(_IRIS))] * rng.uniform(0.8, 1.2, 3)).astype(np.float32)
    return image, iris


def _smoothstep_desc(x: NDArray[np.floating], lo: float, hi: float) -> NDArray[np.float32]:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    out: NDArray[np.float32] = (1 - t * t * (3 - 2 * t)).astype(np.float32)
    return out


def _smoothstep_asc(x: NDArray[np.floating], lo: float, hi: float) -> NDArray[np.float32]:
    return 1 - _smoothstep_desc(x, lo, hi)


def photographed_subject(
    seed: int,
    *,
    image_size: tuple[int, int] = (1512, 2016),
    texture_size: int = 1024,
    noise_px: float = 1.0,
    exposure_spread: float = 0.1,
    distance_m: tuple[float, float] = (0.3, 0.55),
    lit: bool = True,
    eyelids: bool = True,
    irises: bool = True,
    cheeks_mm: float = 0.0,
    skin_detail: float = 0.0,
) -> PhotographedSubject:
    """A synthetic person and their five photos (RGB), reproducible from ``seed``.

    ``image_size`` is (width, height) of the photos; the marks are projected at that
    size, from cameras ``distance_m`` from the head (arm's length). With ``lit=False``
    the photos show the skin's own colours (no shading), as tests of the texture step
    against the known texture need. ``exposure_spread`` is the standard deviation of
    each photo's exposure gain (and a third of it for each channel's white balance).
    With ``eyelids`` the person's eyes are less open than the generic head's, as most
    people's are (openings of about 8-12 mm at the pupil, against its 13), each a
    little differently; without, they are the generic head's. With ``irises`` the
    person's irises are their own size (10.6-13.0 mm across, as adults' are), the
    same in both eyes; without, the generic head's 12 mm. ``cheeks_mm`` makes the
    person's cheeks that much fuller than the generic head's (see :func:`fuller_cheeks`):
    a shape the 14 points and the outlines do not show. ``skin_detail`` mottles the
    skin with a random pattern about half a millimetre fine (as pores and fine freckles
    do), by that fraction of its brightness (its standard deviation): detail every photo
    shows, as the texture step's registration of one photo to another needs.
    """
    subject = synthetic_subject(
        seed, noise_px=noise_px, image_size=image_size, distance_m=distance_m
    )
    rng = np.random.default_rng([seed, 7])
    truth = adapt(subject.points)
    lids: dict[str, tuple[float, ...]] = {"right": (0.0, 0.0), "left": (0.0, 0.0)}
    if eyelids:
        # A stream of its own, so the skin and the photos are the same with or without.
        eye_rng = np.random.default_rng([seed, 11])
        upper, lower = eye_rng.uniform(0.05, 0.3), eye_rng.uniform(0.0, 0.12)
        # The openings' tilts too: a lid closer toward the outer corner and farther
        # toward the inner (or the other way), as people's are, from yet another.
        tilt_rng = np.random.default_rng([seed, 13])
        up_tilt, low_tilt = tilt_rng.uniform(-0.08, 0.08), tilt_rng.uniform(-0.05, 0.05)
        lids = {
            side: (
                float(upper + eye_rng.uniform(-0.03, 0.03)),
                float(max(lower + eye_rng.uniform(-0.03, 0.03), 0.0)),
                float(up_tilt + tilt_rng.uniform(-0.02, 0.02)),
                float(low_tilt + tilt_rng.uniform(-0.02, 0.02)),
            )
            for side in ("right", "left")
        }
        truth = with_eyelids(truth, lids)
    if cheeks_mm:
        truth = fuller_cheeks(truth, cheeks_mm)
    if irises:
        # A stream of its own too.
        radius = float(np.random.default_rng([seed, 12]).uniform(5.3, 6.5))
        truth = with_irises(truth, {"right": radius, "left": radius})
    iris_mm = iris_radius_mm(truth, "right")
    skin, iris = procedural_skin(rng, size=texture_size)
    if skin_detail:
        # A stream of its own, so the rest is the same with or without.
        white = np.random.default_rng([seed, 14]).standard_normal(skin.shape[:2])
        mottle = np.asarray(
            cv2.GaussianBlur(white.astype(np.float32), (0, 0), 2.0 * texture_size / 1024),
            np.float32,
        )
        mottle /= max(float(mottle.std()), 1e-12)
        skin = np.clip(skin * (1.0 + skin_detail * mottle)[..., None], 0.0, 1.0).astype(np.float32)
    texture = linear_to_srgb8(skin)
    # The true head as the photos show it: skin with the true texture, eyes with the
    # true iris colour, the (closed) mouth.
    look = _look(truth, texture, iris)
    photos: dict[str, NDArray[np.uint8]] = {}
    exposure: dict[str, NDArray[np.float64]] = {}
    background = np.array([0.55, 0.58, 0.62]) * rng.uniform(0.6, 1.1)
    for cam in subject.cameras:
        view = Camera(cam.rotation, cam.translation, cam.focal_px, cam.width, cam.height)
        out = _shot(look, view, lit=lit)
        alpha = out.rgba[..., 3].astype(np.float32) / 255.0
        gain = rng.normal(1.0, exposure_spread) * rng.normal(1.0, exposure_spread / 3, 3)
        gain = np.clip(gain, 0.6, 1.5)
        exposure[cam.view] = gain
        lin = np.clip(srgb8_to_linear(out.rgba[..., :3]) * gain.astype(np.float32), 0, 1)
        bg = np.asarray(background, np.float32)
        lin = lin * alpha[..., None] + bg * (1 - alpha[..., None])
        photos[cam.view] = linear_to_srgb8(lin)
    model = truth
    return PhotographedSubject(
        subject, model, texture, iris.astype(np.float64), photos, exposure, lit, lids, iris_mm
    )


#: Where :func:`fuller_cheeks` puts each cheek's bump (metres from the point between
#: the pupils, across and down the face), and its width.
CHEEK_AT_M, CHEEK_WIDTH_M = (0.042, -0.032), 0.014


def cheek_centres(model: FaceModel) -> NDArray[np.float64]:
    """The skin points (2, 3) at the middle of the right and the left cheek of
    ``model``: where :func:`fuller_cheeks` raises them."""
    from .likeness import _Frame  # noqa: PLC0415

    frame = _Frame.of(np.array([model.landmarks[n] for n in LANDMARKS], np.float64))
    axes, origin = frame.axes, frame.origin
    v = np.asarray(model.geometry.vertices, np.float64)
    n = np.asarray(model.geometry.normals, np.float64)
    local = (v - origin) @ axes.T
    facing = n @ axes[2] > 0.3
    out = []
    for sign in (-1.0, 1.0):
        x, y = sign * CHEEK_AT_M[0], CHEEK_AT_M[1]
        d = np.hypot(local[:, 0] - x, local[:, 1] - y) + np.where(facing, 0.0, np.inf)
        out.append(v[int(np.argmin(d))])
    return np.array(out)


def fuller_cheeks(model: FaceModel, mm: float) -> FaceModel:
    """``model`` with each cheek raised by ``mm`` along the skin's normals at its middle
    (:func:`cheek_centres`), fading as a Gaussian :data:`CHEEK_WIDTH_M` wide; the
    landmarks stay where they are and the attachment is made anew."""
    from .eyelids import _control_on_skin, _reattached  # noqa: PLC0415

    v = np.asarray(model.geometry.vertices, np.float64)
    n = np.asarray(model.geometry.normals, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    bump = np.zeros(len(v))
    for c in cheek_centres(model):
        d2 = np.sum((v - c) ** 2, axis=1)
        bump += mm * 1e-3 * np.exp(-d2 / (2.0 * CHEEK_WIDTH_M**2))
    moved = (v + bump[:, None] * n).astype(np.float32)
    control = moved[_control_on_skin(model)]
    geometry = replace(model.geometry, vertices=moved)
    out: FaceModel = _reattached(
        replace(model, geometry=geometry, control_vertices=control, morphs=None)
    )
    return out


#: The room light fixed to the head the photos are taken in: above and in front, a
#: little to the left (the direction the light travels, in the head's frame).
_KEY = -np.array([0.25, 0.6, 1.0]) / np.linalg.norm([0.25, 0.6, 1.0])


def _look(truth: FaceModel, texture: NDArray[np.uint8], iris: NDArray[np.floating]) -> LoadedFace:
    """The true head as the photos show it: skin with the true texture, eyes with the
    true iris colour, the (closed) mouth."""
    return LoadedFace(
        truth.geometry,
        truth.eyes,
        SkinTexture(texture, np.asarray(iris, np.float64)),
        mouth=truth.mouth,
    )


def _shot(look: LoadedFace, view: Camera, *, lit: bool, size: tuple[int, int] | None = None) -> Any:
    """``look`` rendered from ``view`` in the photos' light (before exposure)."""
    light = ([float(c) for c in view.rotation @ _KEY], 0.35 if lit else 0.0)
    return render(look, view, size=size, ambient=0.75 if lit else 1.0, lights=[light], specular=0.0)
