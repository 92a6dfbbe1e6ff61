"""Expressions (issue 11): the library, what each shape does to a face, mirrored pairs,
folds and lip crossings, creases along control edges, and the clips.

The faces are the untouched generic head (exactly mirror-symmetric: the mirror tests),
three synthetic people reconstructed from their marks, and the Lee Perry-Smith scan
(``../shared/assets``; its landmarks found by code as in :mod:`tests.scan`, skipped when
absent). Every measurement is in the face's own frame, built here from its landmarks
(x toward the person's left, y up, z out of the face), in millimetres.

Where the product falls short, the test keeps its bound and is marked ``xfail`` (strict)
with the numbers measured when it was written.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial import cKDTree  # type: ignore[import-untyped]

import facesdk
from facesdk._colour import srgb8
from facesdk.errors import ExpressionError
from facesdk.expressions import MorphSet, default_library, load_library, morph_set
from facesdk.expressions.evaluate import shuts
from facesdk.expressions.library import Lid
from facesdk.head import MOUTH_COLOURS, SKIN, generic_head
from facesdk.landmarks import LANDMARK_INDEX
from facesdk.reconstruct import reconstruct
from facesdk.render import project
from facesdk.synthetic import synthetic_subject

from . import scan as scan_module
from .helpers import ARKIT_52, EMOTIONS, VISEMES

Array = NDArray[np.float64]

ALL_TARGETS = (*ARKIT_52, *EMOTIONS, "blink", *VISEMES)
#: Left/right pairs ("jawLeft"/"jawRight", "mouthLeft"/"mouthRight" included) and the
#: shapes that are their own mirror image.
PAIRS = tuple((n, n.replace("Left", "Right")) for n in ARKIT_52 if "Left" in n)
SELF_MIRRORED = tuple(n for n in ARKIT_52 if "Left" not in n and "Right" not in n)
#: ARKit's mouthClose is defined on top of jawOpen: alone it pushes the lips into each
#: other. Wherever a target is posed alone, mouthClose is posed with jawOpen.
POSE = {"mouthClose": {"jawOpen": 1.0, "mouthClose": 1.0}}

PEOPLE = ("seed1", "seed2", "seed3")
#: The faces the fold and lip checks run on.
FACES = ("generic", *PEOPLE)
#: Camera distance of the test renders (m).
DISTANCE = 0.5


# --------------------------------------------------------------------------- models


class Models:
    """The test faces with every expression target, each built once per module."""

    def __init__(self) -> None:
        self._cache: dict[str, facesdk.FaceModel] = {}

    def __call__(self, who: str) -> facesdk.FaceModel:
        if who not in self._cache:
            self._cache[who] = _build(who).with_expressions()
        return self._cache[who]

    def clear(self) -> None:
        self._cache.clear()


def _generic_points() -> Array:
    """The generic head's own landmarks, pupils as adapt compares them: adapt leaves
    the head as it is."""
    head = generic_head()
    points: Array = np.array(head.landmark_points(), np.float64)
    for side in ("right", "left"):
        points[LANDMARK_INDEX[f"{side}_pupil"]] = head.pupils[side]
    return points


def _scan_landmarks() -> Array:
    if not scan_module.ASSET.exists():
        pytest.skip(f"the head scan is not here: {scan_module.ASSET}")
    vertices, faces, _, _ = scan_module.load_mesh(scan_module.ASSET)
    samples = np.unique(np.round(scan_module.surface_samples(vertices, faces), 7), axis=0)
    landmarks, _ = scan_module.find_landmarks(vertices, faces, samples, cKDTree(samples))
    return landmarks


def _build(who: str) -> facesdk.FaceModel:
    if who == "generic":
        return facesdk.adapt(_generic_points())
    if who == "scan":
        return facesdk.adapt(_scan_landmarks())
    seed = int(who.removeprefix("seed"))
    return facesdk.adapt(reconstruct(synthetic_subject(seed).marks))


@pytest.fixture(scope="module")
def models() -> Iterator[Models]:
    built = Models()
    yield built
    built.clear()


# --------------------------------------------------------------------------- measuring


def frame_of(model: facesdk.FaceModel) -> Array:
    """(3, 3): rows are the face's x (toward the person's left), y (up) and z (out of
    the face) in model coordinates, from its landmarks."""
    lm = model.landmarks
    x = np.asarray(lm["left_pupil"] - lm["right_pupil"], np.float64)
    x /= np.linalg.norm(x)
    up = (lm["right_eyebrow_inner"] + lm["left_eyebrow_inner"]) / 2 - lm["lip_center"]
    y = up - (up @ x) * x
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)])


def morphs_of(model: facesdk.FaceModel) -> MorphSet:
    assert model.morphs is not None
    return model.morphs


def _pose(weights: Mapping[str, float]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, w in weights.items():
        for k, x in POSE.get(name, {name: 1.0}).items():
            out[k] = out.get(k, 0.0) + w * x
    return out


def skin_delta(model: facesdk.FaceModel, weights: Mapping[str, float]) -> Array:
    """(L, 3) skin displacement (model metres) of the weighted targets."""
    ms = morphs_of(model)
    out = np.zeros((model.geometry.n_vertices, 3))
    for name, w in weights.items():
        out += w * ms.skin[ms.index(name)].astype(np.float64)
    return out


def delta_mm(model: facesdk.FaceModel, name: str) -> Array:
    """(L, 3) skin displacement of one target in the face frame, mm."""
    out: Array = 1000.0 * skin_delta(model, {name: 1.0}) @ frame_of(model).T
    return out


def part_delta_mm(model: facesdk.FaceModel, part: str, weights: Mapping[str, float]) -> Array:
    """(n, 3) displacement of an eye or mouth part in the face frame, mm."""
    ms = morphs_of(model)
    out = np.zeros((len(ms.parts[part][0][0]), 3))
    for name, w in weights.items():
        out += w * ms.parts[part][0][ms.index(name)].astype(np.float64)
    moved: Array = 1000.0 * out @ frame_of(model).T
    return moved


def in_frame_mm(model: facesdk.FaceModel, points: Array) -> Array:
    out: Array = 1000.0 * np.asarray(points, np.float64) @ frame_of(model).T
    return out


def skin(model: facesdk.FaceModel) -> Array:
    return np.asarray(model.geometry.vertices, np.float64)


def nearest(model: facesdk.FaceModel, point: Array) -> int:
    """The skin vertex nearest a point (for a lip corner, the corner vertex itself)."""
    return int(np.argmin(np.linalg.norm(skin(model) - point, axis=1)))


def at_landmark(model: facesdk.FaceModel, landmark: str, name: str) -> Array:
    """(3,) displacement (mm, face frame) of the skin vertex nearest a landmark."""
    out: Array = delta_mm(model, name)[nearest(model, model.landmarks[landmark])]
    return out


def lower_lip_centre(model: facesdk.FaceModel) -> int:
    """The lower lip's vertex of the mouth line nearest the lip centre."""
    lower = np.asarray(model.parts["mouth_lower"], np.int64)
    x = in_frame_mm(model, skin(model)[lower])[:, 0]
    centre = in_frame_mm(model, model.landmarks["lip_center"])[0]
    return int(lower[np.argmin(np.abs(x - centre))])


def turn_degrees(before: Array, after: Array, faces: NDArray[np.int64]) -> Array:
    """(T,) how far each triangle's normal turned."""

    def normals(v: Array) -> Array:
        n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
        out: Array = n / np.linalg.norm(n, axis=1, keepdims=True)
        return out

    cos = np.sum(normals(before) * normals(after), axis=1)
    out: Array = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


def lip_gaps_mm(model: facesdk.FaceModel, delta: Array) -> Array:
    """Along the mouth line (the twin vertices of the lips' cut, corner to corner): how
    far the upper lip's edge is above the lower lip's (mm; < 0: crossed)."""
    upper = np.asarray(model.parts["mouth_upper"], np.int64)
    lower = np.asarray(model.parts["mouth_lower"], np.int64)
    posed = in_frame_mm(model, skin(model) + delta)
    out: Array = posed[upper, 1] - posed[lower, 1]
    return out


def camera(
    model: facesdk.FaceModel,
    centre: Array,
    *,
    width_mm: float,
    size: tuple[int, int],
    elevation: float = 0.0,
) -> facesdk.Camera:
    """A camera DISTANCE in front of ``centre`` (looking down from ``elevation``
    degrees above) that sees ``width_mm`` across."""
    f = frame_of(model)
    e = math.radians(elevation)
    d = math.cos(e) * f[2] + math.sin(e) * f[1]
    focal = size[0] * DISTANCE / (width_mm / 1000.0)
    return facesdk.Camera.look_at(
        list(centre + DISTANCE * d), list(centre), focal_px=focal, width=size[0], height=size[1]
    )


def parts_seen(out: facesdk.Rendering) -> NDArray[np.bool_]:
    """Pixels where an eye or mouth part, not skin, is in front."""
    seen: NDArray[np.bool_] = (out.triangle < 0) & (out.rgba[..., 3] > 0)
    return seen


def eye_centre(model: facesdk.FaceModel, side: str) -> Array:
    out: Array = np.asarray(model.eyes[f"{side}_iris"].vertices, np.float64).mean(axis=0)
    return out


def eyeball_pixels(
    model: facesdk.FaceModel, side: str, weights: Mapping[str, float], elevation: float = 0.0
) -> NDArray[np.bool_]:
    """Where the eyeball shows in a 30 mm wide view of one eye (0.125 mm a pixel)."""
    cam = camera(
        model, eye_centre(model, side), width_mm=30.0, size=(240, 160), elevation=elevation
    )
    return parts_seen(facesdk.render(model, cam, weights=dict(weights)))


#: The lids are shut when they meet within this (the issue: under 0.5 mm).
LID_GAP_MM = 0.5


def lids_shut(
    model: facesdk.FaceModel, side: str, weights: Mapping[str, float], elevation: float = 0.0
) -> tuple[bool, int, float]:
    """Whether the eyeball is hidden as by shut lids: no gap taller than LID_GAP_MM in
    any column of the view, and at most 0.2 % of the open eye's pixels showing (the
    corners' slivers). Also: the eyeball pixels, and the tallest gap (mm)."""
    seen = eyeball_pixels(model, side, weights, elevation)
    opened = int(eyeball_pixels(model, side, {}, elevation).sum())
    assert opened > 8000, opened  # the open eye fills the view
    gap = float(seen.sum(axis=0).max()) * 30.0 / 240
    count = int(seen.sum())
    return gap <= LID_GAP_MM and count <= 0.002 * opened, count, gap


# --------------------------------------------------------------------------- library


def test_the_basis_is_arkits_52_in_apples_order() -> None:
    lib = default_library()
    assert len(set(ARKIT_52)) == 52
    assert list(lib.shapes) == list(ARKIT_52)
    assert lib.target_names()[:52] == list(ARKIT_52)


def test_recipes_emotions_visemes_blink_and_clips_exist() -> None:
    lib = default_library()
    names = lib.target_names()
    assert set(names) == set(ALL_TARGETS) and len(names) == len(ALL_TARGETS) == 74
    assert set(lib.recipes) == {*EMOTIONS, "blink", *VISEMES}
    assert lib.weights_of("blink") == {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0}
    assert not any(lib.weights_of("viseme_sil").values())  # the rest pose
    for name in (*EMOTIONS, *VISEMES[1:]):
        weights = lib.weights_of(name)
        assert weights and set(weights) <= set(ARKIT_52), name
        assert all(0.0 < w <= 1.0 for w in weights.values()), (name, weights)
    assert set(lib.clips) == set(EMOTIONS)


#: Malformed user files: (document or raw text, the field path the error must name,
#: words of the problem).
BAD_FILES: list[tuple[object, str, str]] = [
    ('{"version": 1, "shapes": {', "not valid JSON", "line 1"),
    ({"version": 2}, "version", "unsupported version 2"),
    ({"version": 1, "shape": {}}, "shape", "unknown key"),
    ('{"version": 1, "recipes": {"r": {"weights": {"jawOpen": NaN}}}}', "NaN", "not allowed"),
    (
        {"version": 1, "recipes": {"r": {"weights": {"jawOpne": 0.5}}}},
        "recipes.r.weights.jawOpne",
        "did you mean 'jawOpen'",
    ),
    (
        {"version": 1, "recipes": {"r": {"weights": {"jawOpen": "half"}}}},
        "recipes.r.weights.jawOpen",
        "must be a number",
    ),
    (
        {"version": 1, "recipes": {"r": {"weights": {"jawOpen": 3}}}},
        "recipes.r.weights.jawOpen",
        "must be in [-1, 1.5]",
    ),
    (
        {
            "version": 1,
            "shapes": {
                "s": {
                    "movers": [
                        {"move": [0, 1], "region": {"centre": "nose_tip", "radii": [5, 5, 5]}}
                    ]
                }
            },
        },
        "shapes.s.movers[0].move",
        "must be [x, y, z]",
    ),
    (
        {
            "version": 1,
            "shapes": {
                "s": {
                    "movers": [
                        {
                            "move": [0, 1, 0],
                            "region": {"centre": "nose_tip", "radii": [5, -5, 5]},
                        }
                    ]
                }
            },
        },
        "shapes.s.movers[0].region.radii",
        "must be positive",
    ),
    (
        {
            "version": 1,
            "shapes": {
                "s": {
                    "movers": [
                        {
                            "move": [0, 1, 0],
                            "colour": "red",
                            "region": {"centre": "nose_tip", "radii": [5, 5, 5]},
                        }
                    ]
                }
            },
        },
        "shapes.s.movers[0].colour",
        "unknown key",
    ),
    (
        {"version": 1, "shapes": {"s": {"movers": [{"lid": {"eye": "middle", "close": 1}}]}}},
        "shapes.s.movers[0].lid.eye",
        '"left" or "right"',
    ),
    (
        {"version": 1, "shapes": {"s": {"mirror": "noSuchShape"}}},
        "shapes.s.mirror",
        "no shape 'noSuchShape'",
    ),
    (
        {
            "version": 1,
            "clips": {
                "c": {"duration": 2, "tracks": {"joy": [[0, 0], [1.0, 1], [0.5, 0.5], [2, 0]]}}
            },
        },
        "clips.c.tracks.joy[2][0]",
        "times must not decrease",
    ),
    (
        {"version": 1, "clips": {"c": {"duration": 2, "tracks": {"joy": [[0, 0], [2, 1]]}}}},
        "clips.c.tracks.joy",
        "end with the weight it starts with",
    ),
    (
        {"version": 1, "clips": {"c": {"duration": 2, "tracks": {"joy": [[0, 0], [3, 0]]}}}},
        "clips.c.tracks.joy[1][0]",
        "outside 0..2 s",
    ),
    (
        {"version": 1, "clips": {"c": {"duration": 2, "tracks": {"jooy": [[0, 0], [2, 0]]}}}},
        "clips.c.tracks.jooy",
        "no such shape or recipe",
    ),
]


def _write(tmp_path: Path, doc: object) -> Path:
    path = tmp_path / "bad.json"
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


@pytest.mark.parametrize(("doc", "field", "problem"), BAD_FILES, ids=[f for _, f, _ in BAD_FILES])
def test_a_malformed_file_names_the_file_and_the_field(
    tmp_path: Path, doc: object, field: str, problem: str
) -> None:
    path = _write(tmp_path, doc)
    with pytest.raises(ExpressionError) as caught:
        load_library(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message
    assert field in message and problem in message, message
    assert "\n" not in message


SCRIPT = Path(sys.executable).with_name("facesdk")


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(SCRIPT), *map(str, args)], capture_output=True, text=True, timeout=120, check=False
    )


@pytest.mark.parametrize(
    ("doc", "field", "problem"),
    [BAD_FILES[0], BAD_FILES[4], BAD_FILES[12]],
    ids=["json", "unknown-shape", "clip-times"],
)
def test_the_command_line_says_it_in_one_line(
    tmp_path: Path, doc: object, field: str, problem: str
) -> None:
    path = _write(tmp_path, doc)
    out = _cli("expressions", "--expressions", path)
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert str(path) in lines[0] and field in lines[0] and problem in lines[0], lines[0]


def test_a_users_file_adds_a_recipe_that_evaluates(tmp_path: Path, models: Models) -> None:
    path = tmp_path / "mine.json"
    doc = {"version": 1, "recipes": {"halfSmirk": {"weights": {"mouthSmileLeft": 0.5}}}}
    path.write_text(json.dumps(doc))
    out = _cli("expressions", "--expressions", path)
    assert out.returncode == 0, out.stderr
    assert "52 basis shapes" in out.stdout and "halfSmirk" in out.stdout
    assert "23 recipes" in out.stdout  # the built-in 22 and this one
    lib = load_library(path)
    model = models("seed1")
    mine = morph_set(model, ["halfSmirk"], library=lib)
    full = morphs_of(model).skin[morphs_of(model).index("mouthSmileLeft")]
    np.testing.assert_allclose(mine.skin[0], 0.5 * full, atol=1e-7)
    assert np.abs(mine.skin[0]).max() > 1e-3  # it moves the corner (m)


# --------------------------------------------------------------------------- the models


def test_the_generic_model_is_the_generic_head_and_symmetric(models: Models) -> None:
    model = models("generic")
    head = generic_head()
    v = skin(model)
    assert np.abs(v - head.geometry.vertices).max() < 1e-9
    # Mirror-symmetric to rounding: the mirror tests' matching is exact.
    dist, _ = cKDTree(v).query(v * [-1.0, 1.0, 1.0])
    assert dist.max() < 1e-9
    assert np.abs(frame_of(model)[0] - [1.0, 0.0, 0.0]).max() < 1e-6


# --------------------------------------------------------------------------- semantics


@pytest.mark.parametrize("who", [*PEOPLE, "scan"])
def test_joy_raises_and_widens_the_mouth_corners(models: Models, who: str) -> None:
    model = models(who)
    left = at_landmark(model, "left_lip_corner", "joy")
    right = at_landmark(model, "right_lip_corner", "joy")
    # Measured: up 2.1-3.2 mm, out 2.3-3.3 mm on each side.
    assert left[1] > 1.0 and right[1] > 1.0, (left, right)
    assert left[0] > 1.0 and right[0] < -1.0, (left, right)
    assert left[0] - right[0] > 3.0  # the mouth widens (mm)


@pytest.mark.parametrize("who", [*PEOPLE, "scan"])
def test_sadness_lowers_the_corners_and_raises_the_inner_brows(models: Models, who: str) -> None:
    model = models(who)
    for side in ("left", "right"):
        corner = at_landmark(model, f"{side}_lip_corner", "sadness")
        brow = at_landmark(model, f"{side}_eyebrow_inner", "sadness")
        # Measured: corners down 1.3-1.8 mm, inner brows up 2.0-2.3 mm.
        assert corner[1] < -1.0, (side, corner)
        assert brow[1] > 1.0, (side, brow)


def brow_profile(model: facesdk.FaceModel, side: str, name: str) -> Array:
    """How far each eighth of a brow rises (median over its skin, mm), from its inner
    end to its outer end."""
    brow = np.asarray(model.parts[f"brow_{side}"], np.int64)
    x = np.abs(
        in_frame_mm(model, skin(model)[brow])[:, 0]
        - in_frame_mm(model, model.landmarks["nose_tip"])[0]
    )
    up = delta_mm(model, name)[brow, 1]
    edges = np.linspace(x.min(), x.max(), 9)
    bins = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, 7)
    return np.array([np.median(up[bins == k]) for k in range(8)])


@pytest.mark.parametrize("who", [*PEOPLE, "scan"])
def test_surprise_raises_the_brows_and_opens_the_jaw(models: Models, who: str) -> None:
    model = models(who)
    for side in ("left", "right"):
        assert at_landmark(model, f"{side}_eyebrow_inner", "surprise")[1] > 2.0, side
        rise = brow_profile(model, side, "surprise")
        # Measured: the inner eighth 2.8-3.3 mm, the outer quarter 3.2-4.1 mm.
        assert rise[0] > 2.0 and rise[5:7].max() > 2.0, (side, rise)
    # The jaw drops: the lower lip's middle by 12.5-14.7 mm as measured.
    assert delta_mm(model, "surprise")[lower_lip_centre(model), 1] < -5.0


@pytest.mark.parametrize("who", ["generic", *PEOPLE, "scan"])
def test_surprise_raises_the_whole_brow(models: Models, who: str) -> None:
    model = models(who)
    for side in ("left", "right"):
        rise = brow_profile(model, side, "surprise")
        # Measured: every eighth 1.2-6.1 mm; the scan's outer end 1.2-1.3 mm (0.6-0.7 mm
        # with browOuterUp's region reaching 21 mm past its anchor, not 39: the scan's
        # brows reach farther out than the synthetic people's).
        assert rise.min() > 1.0, (side, np.round(rise, 2))


@pytest.mark.parametrize("who", ["generic", *PEOPLE])
def test_jaw_left_carries_the_lower_lip_and_teeth_to_the_persons_left(
    models: Models, who: str
) -> None:
    model = models(who)
    d = delta_mm(model, "jawLeft")
    lower = np.asarray(model.parts["mouth_lower"], np.int64)
    upper = np.asarray(model.parts["mouth_upper"], np.int64)
    teeth = part_delta_mm(model, "mouth_teeth_lower", {"jawLeft": 1.0})
    # Measured: the lower lip's middle and the lower teeth 6.2-7.1 mm, the lower lip's
    # edge at its corners 1.9-2.3 mm (held by the cheeks: moving 7 mm there against the
    # still upper lip, it folded a triangle inside each corner), the upper lip at most
    # 0.44 mm, the upper teeth not at all.
    assert d[lower_lip_centre(model), 0] > 5.0 and teeth[:, 0].mean() > 5.0
    assert 1.0 < d[lower, 0].min() < 0.5 * d[lower, 0].max()
    assert np.abs(d[upper]).max() < 1.0
    assert np.abs(part_delta_mm(model, "mouth_teeth_upper", {"jawLeft": 1.0})).max() < 0.01


@pytest.mark.parametrize("who", ["generic", *PEOPLE, "scan"])
def test_jaw_open_drops_the_lower_lip_and_teeth_not_the_upper_teeth(
    models: Models, who: str
) -> None:
    model = models(who)
    drop = -delta_mm(model, "jawOpen")[lower_lip_centre(model), 1]
    # ARKit's jawOpen = 1 is the mouth wide open: the lower lip 15-50 mm down (an adult's
    # widest opening is 40-60 mm between the incisors, and the upper lip stays). Measured
    # 27.8-33.3 mm on the synthetic people, 39.3 mm on the scan.
    assert 15.0 < drop < 50.0, drop
    upper = part_delta_mm(model, "mouth_teeth_upper", {"jawOpen": 1.0})
    lower = part_delta_mm(model, "mouth_teeth_lower", {"jawOpen": 1.0})
    assert np.abs(upper).max() < 0.01  # the upper teeth stay with the skull (mm)
    assert lower[:, 1].mean() < -15.0 and lower[:, 1].max() < -5.0  # all of them move down
    # The lower teeth stay behind the lower lip: they drop about as far.
    assert abs(lower[:, 1].mean() - (-drop)) < 0.3 * drop


@pytest.mark.parametrize("who", [*PEOPLE, "scan"])
def test_jaw_open_shows_the_mouths_inside_between_the_lips(models: Models, who: str) -> None:
    model = models(who)
    size = (200, 200)
    centre = model.landmarks["lip_center"] - 0.012 * frame_of(model)[1]
    cam = camera(model, centre, width_mm=80.0, size=size)
    # The pixels between the open lips, in the middle half of the mouth.
    delta = skin_delta(model, {"jawOpen": 1.0})
    posed = skin(model) + delta
    upper = np.asarray(model.parts["mouth_upper"], np.int64)
    lower = np.asarray(model.parts["mouth_lower"], np.int64)
    uv_up, _ = project(posed[upper], cam)
    uv_lo, _ = project(posed[lower], cam)
    x = in_frame_mm(model, skin(model)[upper])[:, 0]
    middle = np.abs(x - np.median(x)) < 0.5 * (x.max() - x.min()) / 2
    spans = zip(uv_up[middle, 0], uv_up[middle, 1], uv_lo[middle, 1], strict=True)
    box = np.array([(r, u) for u, top, bottom in spans for r in np.arange(top + 2.0, bottom - 2.0)])
    assert len(box) > 200, len(box)
    rows, cols = np.rint(box).astype(np.int64).T
    colours = {
        "skin": SKIN,
        "teeth": MOUTH_COLOURS["teeth"],
        "cavity": MOUTH_COLOURS["cavity"],
        "tongue": MOUTH_COLOURS["tongue"],
    }
    reference = np.array([srgb8(c[:3]) for c in colours.values()], np.float64)

    def inside_fraction(out: facesdk.Rendering) -> tuple[float, int]:
        rgb = out.rgba[..., :3].astype(np.float64)
        kind = np.argmin(np.linalg.norm(rgb[..., None, :] - reference, axis=-1), axis=-1)
        inner = parts_seen(out) & (kind > 0)
        teeth = int((parts_seen(out) & (kind == 1)).sum())
        return float(inner[rows, cols].mean()), teeth

    neutral, _ = inside_fraction(facesdk.render(model, cam))
    opened, teeth = inside_fraction(facesdk.render(model, cam, weights={"jawOpen": 1.0}))
    assert neutral < 0.02, neutral  # closed: lips and chin there
    assert opened > 0.9, opened  # open: cavity, tongue and teeth
    assert teeth > 50, teeth  # the lower teeth show (pixels)


@pytest.mark.parametrize("who", [*PEOPLE, "scan"])
def test_blink_closes_both_lids_seen_from_the_front(models: Models, who: str) -> None:
    model = models(who)
    for side in ("left", "right"):
        # Measured: on the synthetic people no eyeball pixel shows (from above and below:
        # at most 1 pixel, 0.125 mm); on the scan a sliver at each inner corner, 2
        # pixels and 0.125 mm tall on the left, 12 pixels and 0.5 mm on the right (10
        # and 13 pixels, 0.375 mm, before the lids were untangled at the corners).
        shut, count, gap = lids_shut(model, side, {"blink": 1.0})
        assert shut, (side, count, gap)


def test_blink_closes_both_lids_seen_from_above_and_below(models: Models) -> None:
    for who in PEOPLE:
        model = models(who)
        for side in ("left", "right"):
            for elevation in (25.0, -25.0):
                shut, count, gap = lids_shut(model, side, {"blink": 1.0}, elevation)
                assert shut, (who, side, elevation, count, gap)
                # The lids meet where the skin leaves the eyeball, at its own azimuth:
                # at most a pixel's sliver shows at a corner (with the margins at their
                # vertices, 16 pixels and a 0.375 mm gap from below on one face).
                assert count <= 4 and gap <= 0.25, (who, side, elevation, count, gap)


@pytest.mark.parametrize("who", PEOPLE)
def test_eye_blink_left_closes_the_persons_left_eye_only(models: Models, who: str) -> None:
    model = models(who)
    x_axis = frame_of(model)[0]
    assert eye_centre(model, "left") @ x_axis > eye_centre(model, "right") @ x_axis
    for name, shut, still in (
        ("eyeBlinkLeft", "left", "right"),
        ("eyeBlinkRight", "right", "left"),
    ):
        closed, count, gap = lids_shut(model, shut, {name: 1.0})
        assert closed, (name, count, gap)
        after = eyeball_pixels(model, still, {name: 1.0})
        assert (after == eyeball_pixels(model, still, {})).all(), name
        lid = np.asarray(model.parts[f"upper_eyelid_{still}"], np.int64)
        assert np.abs(delta_mm(model, name)[lid]).max() < 0.01, name


#: Gaze shapes: (shape, eye that turns, face axis, sign of the iris' move along it).
GAZE = [
    ("eyeLookInLeft", "left", 0, -1),  # toward the nose
    ("eyeLookOutLeft", "left", 0, +1),
    ("eyeLookUpLeft", "left", 1, +1),
    ("eyeLookDownLeft", "left", 1, -1),
    ("eyeLookInRight", "right", 0, +1),
    ("eyeLookOutRight", "right", 0, -1),
    ("eyeLookUpRight", "right", 1, +1),
    ("eyeLookDownRight", "right", 1, -1),
]


@pytest.mark.parametrize(("name", "side", "axis", "sign"), GAZE)
def test_gaze_turns_the_iris_the_named_way(
    models: Models, name: str, side: str, axis: int, sign: int
) -> None:
    for who in PEOPLE:
        model = models(who)
        moved = part_delta_mm(model, f"{side}_iris", {name: 1.0}).mean(axis=0)
        other = "right" if side == "left" else "left"
        # Measured: 3.9-4.8 mm (20-25 degrees on a 12 mm eyeball).
        assert sign * moved[axis] > 3.0, (who, moved)
        assert abs(moved[1 - axis]) < 0.3 * abs(moved[axis]), (who, moved)
        assert np.abs(part_delta_mm(model, f"{other}_iris", {name: 1.0})).max() < 1e-6


@pytest.mark.parametrize("who", [*PEOPLE, "generic"])
def test_mouth_smile_left_moves_the_persons_left_corner(models: Models, who: str) -> None:
    model = models(who)
    for name, side, sign in (("mouthSmileLeft", "left", 1), ("mouthSmileRight", "right", -1)):
        moved = at_landmark(model, f"{side}_lip_corner", name)
        still = at_landmark(model, f"{'right' if side == 'left' else 'left'}_lip_corner", name)
        # Measured: up 3.2-4.5 mm, out 2.7-3.7 mm.
        assert moved[1] > 2.0 and sign * moved[0] > 1.5, (name, moved)
        assert np.abs(still).max() < 0.05, (name, still)


@pytest.mark.parametrize("who", [*PEOPLE, "scan"])
def test_brow_inner_up_raises_the_inner_brows(models: Models, who: str) -> None:
    model = models(who)
    for side in ("left", "right"):
        inner = at_landmark(model, f"{side}_eyebrow_inner", "browInnerUp")
        assert inner[1] > 2.5, (side, inner)  # measured 3.8-4.4 mm
    brow = np.asarray(model.parts["brow_left"], np.int64)
    x = in_frame_mm(model, skin(model)[brow])[:, 0]
    outer = brow[np.argmax(x)]
    assert delta_mm(model, "browInnerUp")[outer, 1] < 0.5 * inner[1]  # the outer end less


@pytest.mark.parametrize("who", ["generic", *PEOPLE, "scan"])
def test_tongue_out_reaches_beyond_the_lips(models: Models, who: str) -> None:
    model = models(who)
    tongue = in_frame_mm(model, np.asarray(model.mouth["mouth_tongue"].vertices, np.float64))
    tongue += part_delta_mm(model, "mouth_tongue", {"tongueOut": 1.0})
    lips = np.concatenate([model.parts["upper_lip"], model.parts["lower_lip"]])
    posed = in_frame_mm(model, skin(model) + skin_delta(model, {"tongueOut": 1.0}))
    # Its tip is in front of every lip vertex (measured 9-13 mm in front).
    assert tongue[:, 2].max() > posed[lips, 2].max() + 3.0


@pytest.mark.parametrize("who", ["generic", *PEOPLE])
def test_cheek_puff_pushes_the_cheeks_out(models: Models, who: str) -> None:
    model = models(who)
    d = delta_mm(model, "cheekPuff")
    normals = np.asarray(model.geometry.normals, np.float64) @ frame_of(model).T
    along = np.sum(d * normals, axis=1)
    for side, sign in (("left", 1), ("right", -1)):
        cheek = np.asarray(model.parts[f"cheek_{side}"], np.int64)
        # Outward along the skin's normal everywhere, most at the cheek (measured
        # 3.7-5.8 mm: 7 mm along the control mesh's normal at an IPD of 63 mm), to the
        # side as well as forward.
        assert along[cheek].min() > -0.05 and along[cheek].max() > 3.0, side
        assert along[cheek].mean() > 0.5 and sign * d[cheek, 0].mean() > 0.2, side


# --------------------------------------------------------------------------- mirrors


def _mirror_map(points: Array, labels: Array, tolerance: float) -> NDArray[np.int64]:
    """For each point, the point at its mirror image (x -> -x) with the same label."""
    key = np.column_stack([points, labels])
    mirrored = key.copy()
    mirrored[:, 0] *= -1.0
    dist, index = cKDTree(key).query(mirrored)
    assert dist.max() < tolerance, dist.max()
    out: NDArray[np.int64] = index.astype(np.int64)
    return out


@dataclass(frozen=True)
class Mirror:
    skin: NDArray[np.int64]
    control: NDArray[np.int64]
    parts: dict[str, tuple[str, NDArray[np.int64], NDArray[np.int64]]]


@pytest.fixture(scope="module")
def mirror(models: Models) -> Mirror:
    """Vertex maps of the generic head onto its mirror image; the two copies of each
    vertex on the mouth's cut (and of each control node) each onto its own side."""
    model = models("generic")
    side = np.zeros(model.geometry.n_vertices)
    side[model.parts["mouth_upper"]] = 1.0
    side[model.parts["mouth_lower"]] = 2.0
    welds = np.asarray(model.attachment.control_welds, np.int64).reshape(-1, 2)
    control_side = np.zeros(len(model.control_vertices))
    control_side[welds[:, 0]] = 1.0
    control_side[welds[:, 1]] = 2.0
    parts = {}
    meshes = {**model.eyes, **model.mouth}
    for name, mesh in meshes.items():
        other = name.replace("left", "@").replace("right", "left").replace("@", "right")
        mine = np.asarray(mesh.vertices, np.float64)
        theirs = np.asarray(meshes[other].vertices, np.float64)
        dist, index = cKDTree(theirs).query(mine * [-1.0, 1.0, 1.0])
        # Two of the tongue's 180 vertices have no mirror twin (0.9 and 1.1 mm off):
        # those are left out.
        twin = dist < 1e-9
        assert twin.mean() > 0.98, (name, twin.mean())
        parts[name] = (other, np.flatnonzero(twin), index[twin].astype(np.int64))
    return Mirror(
        _mirror_map(skin(model), side, 1e-9),
        _mirror_map(np.asarray(model.control_vertices, np.float64), control_side, 1e-9),
        parts,
    )


_FLIP_X = np.diag([-1.0, 1.0, 1.0])
#: The shapes whose lids are untangled at the corners (the ones that shut an eye). The
#: untangling stops after a fixed number of iterations, before it has converged (run to
#: convergence, the two eyes agree to 0.002 degrees, but that takes ten times as long),
#: and where it stops depends on the float32 rounding of the symmetric head's two sides:
#: its two eyes' corners then differ by up to 0.16 mm.
UNTANGLED = ("eyeBlinkLeft", "eyeBlinkRight")
MIRROR_UNTANGLED_MM = 0.3
MIRROR_CASES = [*PAIRS, *((n, n) for n in SELF_MIRRORED)]


@pytest.mark.parametrize(("left", "right"), MIRROR_CASES)
def test_mirrored_pairs_mirror_on_the_control_mesh_and_the_parts(
    models: Models, mirror: Mirror, left: str, right: str
) -> None:
    """The definitions mirror: on the symmetric head, the right shape moves each control
    node (and eye, teeth and tongue vertex) as the left one moves its mirror image."""
    model = models("generic")
    ms = morphs_of(model)
    a = 1000.0 * ms.control[ms.index(left)].astype(np.float64)
    b = 1000.0 * ms.control[ms.index(right)].astype(np.float64)
    # Measured: 1e-6 mm (float32 rounding; jawOpen moves the chin 44 mm); the blinks,
    # whose corners are untangled, 0.16 mm (see MIRROR_UNTANGLED_MM).
    bound = MIRROR_UNTANGLED_MM if left in UNTANGLED else 1e-3
    assert np.linalg.norm(b - a[mirror.control] @ _FLIP_X, axis=1).max() < bound
    for name, (other, mine, theirs) in mirror.parts.items():
        pa = 1000.0 * ms.parts[other][0][ms.index(left)].astype(np.float64)
        pb = 1000.0 * ms.parts[name][0][ms.index(right)].astype(np.float64)
        assert np.linalg.norm(pb[mine] - pa[theirs] @ _FLIP_X, axis=1).max() < 1e-3, name


@pytest.mark.parametrize(("left", "right"), MIRROR_CASES)
def test_mirrored_pairs_mirror_on_the_skin(
    models: Models, mirror: Mirror, left: str, right: str
) -> None:
    """On the symmetric head, the right shape's skin motion is the left one's mirrored,
    to 0.1 % RMS over the moving skin and 5 µm at every vertex: the skin's grid and
    the control mesh's triangles are mirror twins (a control mesh whose strips turn
    every diagonal the same way left mouthPress 2.8 % apart, the jaw's shapes 0.35 mm
    at the mouth's corners), so the attachment, the deformation and the smoothing treat
    the two sides alike."""
    model = models("generic")
    # The generic head's own axes are its face frame.
    a = 1000.0 * skin_delta(model, {left: 1.0})[mirror.skin] @ _FLIP_X
    b = 1000.0 * skin_delta(model, {right: 1.0})
    moving = (np.linalg.norm(a, axis=1) > 0.05) | (np.linalg.norm(b, axis=1) > 0.05)
    if not moving.any():  # eyeLookIn/Out turn only the eyeballs (checked above)
        assert left.startswith(("eyeLookIn", "eyeLookOut"))
        return
    err = np.linalg.norm(b - a, axis=1)
    rel = math.sqrt(np.mean(err[moving] ** 2) / np.mean(np.sum(b[moving] ** 2, axis=1)))
    # Measured: at most 0.0002 % (mouthPress), 0.01 µm (float32 rounding); the blinks
    # 0.13 % and 0.16 mm at an eye's corner.
    if left in UNTANGLED:
        assert rel < 3e-3 and err.max() < MIRROR_UNTANGLED_MM, (rel, err.max())
    else:
        assert rel < 1e-3 and err.max() < 5e-3, (rel, err.max())


# --------------------------------------------------------------------------- folds and lips

#: Targets whose skin folds over at weight 1 on at least one face: (worst turn of a
#: triangle's normal over the four faces, how many triangles turn > 90 degrees, where).
FLIPS_MEASURED: dict[str, str] = {}
# A shut eye's corners (the canthi), where the opening the lids close narrows to nothing
# within a few degrees of azimuth, folded 23-46 triangles an eye over (168-178 degrees)
# before the lids' turn there was untangled (``Untangling`` in
# facesdk/expressions/evaluate.py); the skin behind the eyeballs, which nothing sees,
# is not counted. Measured since: at most 76-86 degrees (blink).
#: A triangle folds over when its normal turns past 90 degrees; no shape turns skin that
#: far by design (the jaw turns 28 degrees, a closing lid about its opening's 60). The
#: shapes that fold nothing turn at most 82 degrees (mouthSmileRight).
FOLD_DEGREES = 90.0


def hidden_in_the_eyes(model: facesdk.FaceModel, *poses: Array) -> NDArray[np.bool_]:
    """(T,) triangles inside an eyeball in every pose: the skin behind the eyeballs that
    joins the lids, which nothing can see (the eyeball is a closed sphere in front)."""
    from facesdk._mesh import fit_sphere

    faces = np.asarray(model.geometry.faces, np.int64)
    out = np.zeros(len(faces), bool)
    for side in ("left", "right"):
        centre, radius = fit_sphere(np.asarray(model.eyes[f"{side}_sclera"].vertices, np.float64))
        inside = np.ones(len(faces), bool)
        for v in poses:
            inside &= (np.linalg.norm(v[faces] - centre, axis=2) < radius).all(axis=1)
        out |= inside
    return out


def seen_turns(model: facesdk.FaceModel, delta: Array) -> Array:
    """(T,) how far each skin triangle's normal turns (degrees) under ``delta``; 0 for
    the skin hidden in the eyes in both poses."""
    faces = np.asarray(model.geometry.faces, np.int64)
    v = skin(model)
    turn = turn_degrees(v, v + delta, faces)
    turn[hidden_in_the_eyes(model, v, v + delta)] = 0.0
    return turn


def _measured_case(name: str, measured: Mapping[str, str], what: str) -> Any:
    """``name`` as a test case, a strict expected failure (``what``: the reason, with
    ``{name}`` and ``{measured}``) where ``measured`` has it."""
    found = measured.get(name)
    if found is None:
        return pytest.param(name)
    reason = what.format(name=name, measured=found)
    return pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=reason))


def _flip_case(name: str) -> Any:
    return _measured_case(name, FLIPS_MEASURED, "{name} at weight 1 folds skin over: {measured}")


@pytest.mark.parametrize("name", [_flip_case(n) for n in ALL_TARGETS])
def test_no_skin_triangle_folds_over_at_weight_one(models: Models, name: str) -> None:
    worst = {}
    for who in FACES:
        model = models(who)
        turn = seen_turns(model, skin_delta(model, _pose({name: 1.0})))
        worst[who] = (round(float(turn.max()), 1), int((turn > FOLD_DEGREES).sum()))
    assert all(n == 0 for _, n in worst.values()), worst


@pytest.mark.parametrize("who", FACES)
def test_the_untangling_changes_a_shut_eye_only_toward_its_corners(
    models: Models, who: str
) -> None:
    """A shut eye's lids keep their own turn in the middle of the eye; the untangling
    changes it only toward the corners, by at most a few millimetres, and the skin
    stands off the eyeball by at most its bound there."""
    from facesdk.expressions.evaluate import UNTANGLING, _Context

    model = models(who)
    ctx = _Context(model, default_library())
    for name, eye in (("eyeBlinkLeft", "left"), ("eyeBlinkRight", "right")):
        ((geo, own),) = ctx._shut_turns(default_library().shapes[name]).values()
        turned, lifted = ctx._untangled(eye, geo, own)
        k = len(ctx.control)
        change = ctx._lid_turn(geo, turned, k, lifted) - ctx._lid_turn(geo, own, k)
        mm = np.linalg.norm(change[geo.near], axis=1) / ctx.frame.unit
        seen = geo.rho >= ctx.lid_profile(eye).radius_mm - UNTANGLING.hidden_mm
        moved = seen & (mm > 0.1)
        # Measured: 66-137 such nodes an eye, none nearer the eye's middle than 0.6 of
        # the way to a corner; at most 1.7-4.8 mm; lifts up to the bound.
        assert moved.sum() > 20, (name, moved.sum())
        assert np.abs(geo.across[moved]).min() > 0.5, (name, np.abs(geo.across[moved]).min())
        assert mm[seen].max() < 6.0, (name, mm[seen].max())
        assert lifted.min() >= 0.0 and lifted.max() <= UNTANGLING.max_lift_mm + 1e-9


@pytest.mark.parametrize("name", ["eyeSquintLeft", "eyeSquintRight"])
def test_a_rising_lower_lid_folds_nothing_on_the_generic_head(models: Models, name: str) -> None:
    """The lower lid's rim at the corners follows it in proportion to its nearness, so
    a squint presses no skin over itself there: none folds on the symmetric generic
    head (with the rim turning fully near the margin, 14 triangles did)."""
    model = models("generic")
    turn = seen_turns(model, skin_delta(model, {name: 1.0}))
    # Measured: at most 43 degrees (82 with the skin between the margins carried by the
    # nearer lid, as a shutting eye carries it).
    assert turn.max() < 60.0, turn.max()


def test_only_the_shapes_that_shut_an_eye_carry_its_opening_as_a_shut_eye_does() -> None:
    lib = default_library()
    shut = {
        (name, eye)
        for name, shape in lib.shapes.items()
        for eye in ("left", "right")
        if shuts(shape, eye)
    }
    assert shut == {("eyeBlinkLeft", "left"), ("eyeBlinkRight", "right")}, shut


#: Targets whose upper lip passes through the lower one at weight 1 (the lowest the
#: upper lip's edge gets below the lower lip's, over the four faces).
CROSSINGS_MEASURED: dict[str, str] = {}
#: The lips may press into each other by this much (mm): soft lips flatten where they
#: meet. Measured on the targets that do not cross: at most 0.24 mm.
LIP_PRESS_MM = 0.5


def _crossing_case(name: str) -> Any:
    measured = CROSSINGS_MEASURED.get(name)
    if measured is None:
        return pytest.param(name)
    reason = f"{name} at weight 1: the upper lip's edge goes below the lower lip's by {measured}"
    return pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=reason))


@pytest.mark.parametrize("name", [_crossing_case(n) for n in ALL_TARGETS])
def test_the_lips_do_not_cross_at_weight_one(models: Models, name: str) -> None:
    lowest = {}
    for who in FACES:
        model = models(who)
        lowest[who] = round(
            float(lip_gaps_mm(model, skin_delta(model, _pose({name: 1.0}))).min()), 2
        )
    assert min(lowest.values()) > -LIP_PRESS_MM, lowest


def test_mouth_close_with_jaw_open_brings_the_lips_together(models: Models) -> None:
    for who in FACES:
        model = models(who)
        delta = skin_delta(model, {"jawOpen": 1.0, "mouthClose": 1.0})
        posed = in_frame_mm(model, skin(model) + delta)
        upper = np.asarray(model.parts["mouth_upper"], np.int64)
        lower = np.asarray(model.parts["mouth_lower"], np.int64)
        apart = np.linalg.norm(posed[upper] - posed[lower], axis=1)
        # Over the middle half of the mouth the lips meet; toward the corners the jaw's
        # turn of the control normals (the rig's offset along them, which blending does
        # not undo exactly) leaves them a few millimetres apart. Measured: at most
        # 0.8 mm in the middle, 5.7 mm at a corner; jawOpen alone opens them 25-40 mm.
        x = in_frame_mm(model, skin(model))[upper, 0]
        middle = np.abs(x) < 0.5 * np.abs(x).max()
        assert apart[middle].max() < 1.5, (who, apart[middle].max())
        assert apart.max() < 7.0, (who, apart.max())
        # And they do not pass through each other (lower lip's edge above the upper's).
        assert (posed[upper, 1] - posed[lower, 1]).min() > -LIP_PRESS_MM, who


# --------------------------------------------------------------------------- creases


def _edges(faces: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each interior edge's two triangles (n, 2) and its four vertices (n, 4): the
    edge's ends and the two opposite corners."""
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    tri = np.tile(np.arange(len(faces)), 3)
    opposite = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    key = np.sort(pairs, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, tri, opposite = key[order], tri[order], opposite[order]
    first = np.flatnonzero(np.all(key[1:] == key[:-1], axis=1))
    triangles = np.stack([tri[first], tri[first + 1]], axis=1)
    corners = np.column_stack([key[first], opposite[first], opposite[first + 1]])
    return triangles, corners


@dataclass(frozen=True)
class CreaseRig:
    model: facesdk.FaceModel
    smooth: MorphSet
    unsmoothed: MorphSet
    triangles: NDArray[np.int64]
    ends: NDArray[np.int64]
    straddles: NDArray[np.bool_]
    dihedral: Array


CREASE_TARGETS = ("mouthSmileLeft", "joy", "jawOpen", "browInnerUp", "eyeBlinkLeft", "cheekPuff")


def _dihedral(v: Array, faces: NDArray[np.int64], triangles: NDArray[np.int64]) -> Array:
    n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cos = np.sum(n[triangles[:, 0]] * n[triangles[:, 1]], axis=1)
    out: Array = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


@pytest.fixture(scope="module")
def crease() -> CreaseRig:
    """A synthetic person at the high level of detail, where a control triangle carries
    several skin triangles and 13 % of the skin's edges lie inside one. (At the default
    level the control mesh is about as fine as the skin where the face moves, two skin
    vertices to a control triangle: 96 % of the edges straddle, and too few are left
    inside for a percentile.)"""
    model = facesdk.adapt(reconstruct(synthetic_subject(1).marks), detail="high")
    faces = np.asarray(model.geometry.faces, np.int64)
    triangles, corners = _edges(faces)
    attached = np.asarray(model.attachment.triangle, np.int64)[corners]
    return CreaseRig(
        model,
        morph_set(model, CREASE_TARGETS),
        morph_set(model, CREASE_TARGETS, smoothing=(0, 0.5)),
        triangles,
        corners[:, :2],
        ~np.all(attached == attached[:, :1], axis=1),
        _dihedral(skin(model), faces, triangles),
    )


def crease_p99(rig: CreaseRig, ms: MorphSet, name: str) -> tuple[float, float]:
    """99th percentiles of the change of dihedral angle (degrees) at the skin edges that
    move (both ends by > 0.2 mm), over the edges whose two triangles' vertices ride on
    more than one control triangle, and over those on a single one."""
    d = ms.skin[ms.index(name)].astype(np.float64)
    faces = np.asarray(rig.model.geometry.faces, np.int64)
    change = np.abs(_dihedral(skin(rig.model) + d, faces, rig.triangles) - rig.dihedral)
    moving = np.all(np.linalg.norm(d[rig.ends], axis=2) > 2e-4, axis=1)
    straddling, interior = change[moving & rig.straddles], change[moving & ~rig.straddles]
    # (eyeBlinkLeft moves the fewest edges inside a control triangle: 76)
    assert len(interior) >= 50 and len(straddling) > 500, (len(interior), len(straddling))
    return float(np.percentile(straddling, 99)), float(np.percentile(interior, 99))


def creased(straddling: float, interior: float) -> bool:
    """The slope of the skin changes along control edges much more than inside control
    triangles: > 3 times, with 2 degrees to spare."""
    return straddling > 3.0 * interior + 2.0


CREASES_MEASURED = {
    "eyeBlinkLeft": (
        "p99 138 deg across control edges vs 0.8 deg inside: the lid is not smoothed "
        "(it turns over the eyeball piecewise linearly, and the skin between its margins "
        "folds away behind the eyeball)"
    ),
}


def _crease_case(name: str) -> Any:
    measured = CREASES_MEASURED.get(name)
    if measured is None:
        return pytest.param(name)
    return pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=f"{name}: {measured}"))


@pytest.mark.parametrize("name", [_crease_case(n) for n in CREASE_TARGETS])
def test_no_crease_along_control_edges(crease: CreaseRig, name: str) -> None:
    straddling, interior = crease_p99(crease, crease.smooth, name)
    # Measured: mouthSmileLeft 16.7 / 14.6, joy 19.1 / 9.1, jawOpen 36.2 / 13.8 (its
    # region fades over 55 mm down the neck: over 22 mm, 67.2 / 14.9 creased it under
    # the chin), browInnerUp 7.2 / 5.7, cheekPuff 5.4 / 4.6.
    assert not creased(straddling, interior), (straddling, interior)


@pytest.mark.parametrize("name", ["mouthSmileLeft", "browInnerUp", "cheekPuff", "jawOpen", "joy"])
def test_the_crease_check_catches_unsmoothed_targets(crease: CreaseRig, name: str) -> None:
    """The check above fails on the paper's piecewise linear deformation alone
    (smoothing off): measured (straddling / interior p99, degrees) mouthSmileLeft
    59.0 / 2.5, browInnerUp 32.6 / 1.4, cheekPuff 16.0 / 0.6, jawOpen 82.3 / 11.7, joy
    36.5 / 1.8."""
    straddling, interior = crease_p99(crease, crease.unsmoothed, name)
    assert creased(straddling, interior), (straddling, interior)
    smooth, _ = crease_p99(crease, crease.smooth, name)
    assert straddling > smooth  # and smoothing lowers them (by 1.9-6.3 times)


# --------------------------------------------------------------------------- clips


@pytest.mark.parametrize("name", EMOTIONS)
def test_each_emotion_has_a_looping_clip_with_a_blink(name: str) -> None:
    clip = default_library().clips[name]
    assert 1.5 <= clip.duration <= 2.5 and clip.loop
    assert set(clip.tracks) == {name, "blink"}
    for keys in clip.tracks.values():
        # Neutral at both ends, and the ends are keys: the loop joins cleanly.
        assert keys[0].time == 0.0 and keys[-1].time == pytest.approx(clip.duration)
        assert keys[0].weight == keys[-1].weight == 0.0
    step = 0.001
    times = np.arange(0.0, clip.duration + step / 2, step)
    w = {k: np.array(v) for k, v in clip.weights_at(times).items()}
    assert all(((v >= 0.0) & (v <= 1.0)).all() for v in w.values())
    fps = {
        k: np.array(v) for k, v in clip.weights_at(np.arange(0.0, clip.duration, 1 / 30)).items()
    }
    assert all(((v >= 0.0) & (v <= 1.0)).all() for v in fps.values())
    # The emotion peaks and holds: at least 0.8 for 0.4 s or more.
    assert w[name].max() >= 0.8 and (w[name] >= 0.8).sum() * step >= 0.4
    # One natural blink: more than half way to its peak for 50-400 ms, once. Its peak
    # closes what the emotion leaves open (see the next test), 0.7 or more.
    blink = w["blink"]
    shut = blink >= 0.5 * blink.max()
    assert blink.max() >= 0.7
    assert 0.05 <= shut.sum() * step < 0.4, shut.sum() * step
    assert np.count_nonzero(np.diff(shut.astype(np.int8)) == 1) == 1


def _lid_closure(weights: Mapping[str, float], eye: str) -> float:
    """How much of an eye's opening the lids close together under ``weights`` (1: the
    margins meet, as blink at weight 1 makes them), from the library's definitions."""
    lib = default_library()
    total = 0.0
    for target, w in weights.items():
        for shape, x in lib.weights_of(target).items():
            for mover in lib.shapes[shape].movers:
                if isinstance(mover, Lid) and mover.eye == eye:
                    total += w * x * mover.close
    return total


@pytest.mark.parametrize("name", EMOTIONS)
def test_each_clips_blink_shuts_the_lids_and_presses_them_no_further(
    models: Models, name: str
) -> None:
    """At its blink's height a clip's lids are shut, as blink's are, and they close no
    more of the opening than blink alone does: an emotion that narrows the eyes (joy's,
    sadness's, anger's and disgust's squints) blinks less, or its lids would press
    through each other and fold the skin at the corners (with every blink at weight 1,
    the joy clip's shut frame folded 114 skin triangles on seed 1, plain blink 58)."""
    clip = default_library().clips[name]
    times = np.arange(0.0, clip.duration + 1e-9, 1 / 30)
    tracks = clip.weights_at(times)
    frames = [{t: w[k] for t, w in tracks.items()} for k in range(len(times))]
    for side in ("left", "right"):
        # Measured: 0.99-1.0 at the height of joy's, sadness's, anger's and disgust's
        # blinks; fear and surprise hold the lids wider than neutral, and their blinks
        # at weight 1 close 0.85-0.86 of the neutral opening, which shuts them.
        most = max(_lid_closure(w, side) for w in frames)
        assert most <= 1.0 + 1e-6, (side, most)
    weights = frames[int(np.argmax(tracks["blink"]))]
    for who in PEOPLE:
        model = models(who)
        for side in ("left", "right"):
            shut, count, gap = lids_shut(model, side, weights)
            assert shut, (who, side, weights, count, gap)


def _clip_frames(model: facesdk.FaceModel, name: str) -> Iterator[Array]:
    """The skin's displacement at each frame of a clip at 30 frames a second."""
    clip = default_library().clips[name]
    times = np.arange(0.0, clip.duration + 1e-9, 1 / 30)
    weights = clip.weights_at(times)
    for k in range(len(times)):
        yield skin_delta(model, {t: w[k] for t, w in weights.items()})


#: The clips whose frames at 30 frames a second fold skin on seed 1: the frame, the
#: worst turn of a skin triangle's normal and how many turn > 90 degrees. Only a frame of
#: the blink folds (the next test), where the blink, part way shut, meets the emotion's
#: own lid shapes (its squint): the blink's lids are untangled alone. Before that, every
#: clip folded 4-7 frames, up to 80 triangles (fear, surprise and sadness among them).
CLIP_FOLDS_MEASURED = {
    "joy": "frame 31: 108 deg, 4 triangles; 1 frame folds",
    "anger": "frame 27: 101 deg, 6 triangles; 1 frame folds",
    "disgust": "frame 30: 109 deg, 4 triangles; 1 frame folds",
}


def _clip_fold_case(name: str) -> Any:
    return _measured_case(name, CLIP_FOLDS_MEASURED, "the {name} clip folds skin over: {measured}")


@pytest.mark.parametrize("name", [_clip_fold_case(n) for n in EMOTIONS])
def test_clip_frames_fold_no_skin(models: Models, name: str) -> None:
    model = models("seed1")
    for k, d in enumerate(_clip_frames(model, name)):
        turn = seen_turns(model, d)
        assert turn.max() <= FOLD_DEGREES, (f"frame {k}", turn.max(), (turn > FOLD_DEGREES).sum())


@pytest.mark.parametrize("name", EMOTIONS)
def test_clip_frames_fold_no_skin_but_in_the_blink(models: Models, name: str) -> None:
    """Every frame of a clip away from its blink folds no skin triangle: the emotion's
    onset, hold and release (measured on seed 1: at most 24-57 degrees; before the
    shapes that narrow or widen an eye spread their change evenly, 31-38 of the 61-73
    frames of the joy, sadness, anger, fear and disgust clips folded, the blink's
    among them)."""
    model = models("seed1")
    clip = default_library().clips[name]
    blink = clip.weights_at(np.arange(0.0, clip.duration + 1e-9, 1 / 30))["blink"]
    for k, d in enumerate(_clip_frames(model, name)):
        if blink[k] > 0.0:
            continue
        turn = seen_turns(model, d)
        assert turn.max() <= FOLD_DEGREES, (f"frame {k}", turn.max(), (turn > FOLD_DEGREES).sum())


@pytest.mark.parametrize("name", EMOTIONS)
def test_clip_frames_keep_the_lips_apart(models: Models, name: str) -> None:
    model = models("seed1")
    lowest = min(float(lip_gaps_mm(model, d).min()) for d in _clip_frames(model, name))
    assert lowest > -LIP_PRESS_MM, lowest
