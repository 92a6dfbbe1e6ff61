"""The animated face model (``facesdk.animated``, issue 11): ``model_glb`` and
``clip_glb`` judged by the Khronos glTF-Validator for every option, read back by
pygltflib (every accessor decoded in ``tests/test_export.py``'s reader), trimesh,
:func:`facesdk.load_model` and three.js in headless Chromium (clips played, pixels
compared around the mouth and the eyes), and written by the command line
(``facesdk build``, ``facesdk clip``, ``facesdk expressions``).

Models: the sample's photographed subject (``photographed_subject(5)``), reconstructed,
adapted and textured here at 256² (every option of ``model_glb``), and the same
photos through ``facesdk build`` (the real ``face.glb``: 1024² JPEG, every target and
clip; its sizes are the issue's limits). ``pytest -s`` prints the measured numbers.

The Rust ``gltf`` crate reads every option of the GLB writer back in
``cargo test -p facesdk-gltf`` (``crates/facesdk-gltf/tests/roundtrip.rs``: targets,
sparse, quantized and meshopt views, animations, data arrays of every kind, each file
also parsed with the crate's validation); it writes its own scene, since a
``face.glb`` would need a generated file committed or Python in ``cargo test``.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

import facesdk
from facesdk import LANDMARKS, ExportError, FaceModel
from facesdk.animated import (
    CLIP_FPS,
    clip_glb,
    is_model_glb,
    load_model,
    model_glb,
    morph_texture_bytes,
    still_glb,
    write_model_glb,
)
from facesdk.errors import ExpressionError
from facesdk.expressions import default_library
from facesdk.sample import PhotographedSubject, photographed_subject

from .browser import BrowserRender, BrowserView, Pose, render_gltf, require_browser
from .helpers import ARKIT_52, EMOTIONS, VISEMES
from .test_cli import one_line_error, run
from .test_export import Reader, _plain, validate

Array = NDArray[np.float64]

MOVING = ("face", "eyes", "mouth")
MESHOPT = "EXT_meshopt_compression"
MB, KB = 1_000_000, 1_000


# ----------------------------------------------------------------- helpers


def _json(data: bytes) -> dict[str, Any]:
    """The JSON chunk of a GLB."""
    magic, _, _, length, kind = struct.unpack_from("<4sIII4s", data)
    assert magic == b"glTF" and kind == b"JSON"
    doc: dict[str, Any] = json.loads(data[20 : 20 + length])
    return doc


def _array_pointers(doc: dict[str, Any]) -> list[tuple[str, str]]:
    arrays = doc["scenes"][doc.get("scene", 0)].get("extras", {}).get("facesdk", {}).get("arrays")
    return [("UNUSED_OBJECT", f"/accessors/{i}") for i in (arrays or {}).values()]


def _infos(path: Path) -> list[tuple[str, str]]:
    """Validates ``path``: no error and no warning; returns its infos and hints as
    sorted (code, pointer)."""
    issues = validate(path)["issues"]
    bad = [m for m in issues["messages"] if m["severity"] < 2]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, bad
    return sorted((m["code"], m.get("pointer", "")) for m in issues["messages"])


def _expected_infos(data: bytes, *, extra: tuple[tuple[str, str], ...] = ()) -> list:
    """What the validator may say about a GLB facesdk wrote: each rig array is an
    accessor only the scene's extras name (UNUSED_OBJECT), and EXT_meshopt_compression
    is an extension it does not know (UNSUPPORTED_EXTENSION). Nothing else."""
    doc = _json(data)
    out = _array_pointers(doc) + list(extra)
    used = doc.get("extensionsUsed", [])
    if MESHOPT in used:
        out.append(("UNSUPPORTED_EXTENSION", f"/extensionsUsed/{used.index(MESHOPT)}"))
    return sorted(out)


def _check_valid(path: Path, *, extra: tuple[tuple[str, str], ...] = ()) -> None:
    """``path`` validator-clean with only the accepted infos; a meshopt file also after
    meshoptimizer's JS decoder and after :func:`facesdk.decompress_glb`."""
    data = path.read_bytes()
    assert _infos(path) == _expected_infos(data, extra=extra)
    if MESHOPT in _json(data).get("extensionsUsed", []):
        theirs = _plain(path)
        ours = path.with_suffix(".decoded.glb")
        ours.write_bytes(facesdk.decompress_glb(data))
        for decoded in (theirs, ours):
            assert MESHOPT not in _json(decoded.read_bytes()).get("extensionsUsed", [])
            plain = decoded.read_bytes()
            assert _array_pointers(_json(plain)) == _array_pointers(_json(data))
            assert _infos(decoded) == _expected_infos(plain, extra=extra), decoded.name


def _canonical_rows(tris: NDArray[Any]) -> NDArray[np.int64]:
    """Each triangle rotated to start at its smallest index (winding kept), order kept:
    meshopt's triangle codec may rotate corners."""
    t = np.asarray(tris, np.int64).reshape(-1, 3)
    k = np.argmin(t, axis=1)[:, None]
    out: NDArray[np.int64] = np.take_along_axis(t, (k + np.arange(3)) % 3, axis=1)
    return out


def _canonical(tris: NDArray[Any]) -> NDArray[np.int64]:
    """:func:`_canonical_rows`, sorted (the writer reorders triangles for drawing)."""
    t = _canonical_rows(tris)
    out: NDArray[np.int64] = t[np.lexsort(t.T[::-1])]
    return out


def _pairs(pairs: NDArray[Any]) -> NDArray[np.int64]:
    """Vertex pairs, each sorted, sorted."""
    p = np.sort(np.asarray(pairs, np.int64).reshape(-1, 2), axis=1)
    out: NDArray[np.int64] = p[np.lexsort(p.T[::-1])]
    return out


def _boundary_edges(meshes: list[trimesh.Trimesh]) -> tuple[int, int]:
    """Edges with one triangle, and with more than two, of the meshes joined and welded
    by position (UV seams and normals ignored: ``merge_tex``, ``merge_norm``)."""
    joined = trimesh.util.concatenate(meshes)
    joined.merge_vertices(merge_tex=True, merge_norm=True)
    _, counts = np.unique(np.sort(joined.edges, axis=1), axis=0, return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


@dataclass
class Glb:
    """A written GLB, the same decoded (``decompress_glb``) and read by pygltflib."""

    path: Path
    data: bytes
    reader: Reader

    @classmethod
    def write(cls, path: Path, data: bytes) -> Glb:
        path.write_bytes(data)
        plain = path.with_suffix(".plain-py.glb")
        plain.write_bytes(facesdk.decompress_glb(data))
        return cls(path, data, Reader(plain))

    @property
    def gltf(self) -> Any:
        return self.reader.gltf

    @property
    def extras(self) -> dict[str, Any]:
        out: dict[str, Any] = self.gltf.scenes[self.gltf.scene or 0].extras["facesdk"]
        return out

    def array(self, name: str) -> NDArray[np.int64]:
        return np.rint(self.reader.accessor(self.extras["arrays"][name])).astype(np.int64).ravel()

    def mesh(self, name: str) -> Any:
        return self.gltf.meshes[self.reader.node(name).mesh]

    def step(self) -> float:
        return float(self.reader.transform("face")[1][0])

    def positions(self, name: str, k: int = 0) -> Array:
        t, s = self.reader.transform(name)
        out: Array = self.reader.accessor(self.mesh(name).primitives[k].attributes.POSITION) * s + t
        return out

    def triangles(self, name: str, k: int = 0) -> NDArray[np.int64]:
        idx = self.reader.accessor(self.mesh(name).primitives[k].indices)
        return np.rint(idx).astype(np.int64).reshape(-1, 3)

    def delta(self, name: str, target: int, k: int = 0, attribute: str = "POSITION") -> Array:
        acc = self.mesh(name).primitives[k].targets[target][attribute]
        scale = self.reader.transform(name)[1] if attribute == "POSITION" else 1.0
        out: Array = self.reader.accessor(acc) * scale
        return out

    def image(self) -> NDArray[np.uint8]:
        g = self.gltf
        skin = g.materials[self.mesh("face").primitives[0].material]
        tex = g.textures[skin.pbrMetallicRoughness.baseColorTexture.index]
        source = tex.source
        if source is None:
            source = tex.extensions["EXT_texture_webp"]["source"]
        view = g.bufferViews[g.images[source].bufferView]
        start = view.byteOffset or 0
        raw = self.reader.blob[start : start + view.byteLength]
        picture = cv2.imdecode(np.asarray(raw), cv2.IMREAD_COLOR)
        assert picture is not None
        return np.asarray(picture)


def _skin_parts(glb: Glb) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    return glb.array("skin_face_vertices"), glb.array("skin_head_vertices")


def _trimesh_skin(path: Path) -> dict[str, trimesh.Trimesh]:
    """The file's geometries as trimesh places them (node transforms applied), by name;
    a meshopt file decoded first, as trimesh does not read the extension."""
    data = path.read_bytes()
    plain = path.with_suffix(".trimesh.glb")
    plain.write_bytes(facesdk.decompress_glb(data))
    scene = trimesh.load(plain, force="scene", process=False)
    return {g.metadata["name"]: g for g in scene.dump(concatenate=False)}


# ----------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def sample() -> PhotographedSubject:
    return photographed_subject(5)


@pytest.fixture(scope="module")
def model(sample: PhotographedSubject) -> FaceModel:
    """The sample's photographed subject, reconstructed, adapted, textured (256²) and
    with every expression of the built-in library."""
    rec = facesdk.reconstruct(sample.subject.marks)
    m = facesdk.adapt(rec)
    texture = facesdk.build_texture(m, rec.views, sample.photos, size=256)
    return m.with_texture(texture).with_expressions()


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("animated")


@pytest.fixture(scope="module")
def face(model: FaceModel, folder: Path) -> Glb:
    """``model_glb`` with its defaults (quantized, meshopt, sparse, 1024² JPEG asked
    for: the model's 256² texture)."""
    return Glb.write(folder / "face.glb", model_glb(model))


@pytest.fixture(scope="module")
def loaded(face: Glb) -> FaceModel:
    """:func:`load_model` of ``face``."""
    return load_model(face.path)


@pytest.fixture(scope="module")
def plain_face(model: FaceModel, folder: Path) -> Glb:
    """``model_glb`` without quantization or compression: float positions and deltas."""
    return Glb.write(folder / "face-float.glb", model_glb(model, quantize=False, meshopt=False))


@dataclass
class Built:
    """`facesdk build` on the sample's photos: the default and the phone detail."""

    marks: Path
    default: Path
    phone: Path
    default_stdout: str


@pytest.fixture(scope="module")
def built(sample: PhotographedSubject, folder: Path) -> Built:
    photos = folder / "photos"
    photos.mkdir()
    doc = copy.deepcopy(sample.subject.marks)
    for img in doc["images"]:
        name = f"{img['view']}.jpg"
        bgr = cv2.cvtColor(sample.photos[img["view"]], cv2.COLOR_RGB2BGR)
        assert cv2.imwrite(str(photos / name), bgr, [cv2.IMWRITE_JPEG_QUALITY, 92])
        img["file"] = name
    marks = photos / "marks.json"
    marks.write_text(json.dumps(doc))
    outs = {}
    for detail in ("default", "phone"):
        out = run(
            "build", marks, "-o", folder / detail, "--texture-size", "1024", "--detail", detail
        )
        assert out.returncode == 0, out.stderr
        outs[detail] = out.stdout
    return Built(
        marks, folder / "default" / "face.glb", folder / "phone" / "face.glb", outs["default"]
    )


@pytest.fixture(scope="module")
def built_model(built: Built) -> FaceModel:
    return load_model(built.default)


@pytest.fixture(scope="module")
def clips(built_model: FaceModel, folder: Path) -> dict[str, Glb]:
    """``clip_glb`` of every built-in clip, from the face.glb that build wrote."""
    return {c: Glb.write(folder / f"clip-{c}.glb", clip_glb(built_model, c)) for c in EMOTIONS}


# ----------------------------------------------------------------- 1. the validator


OPTIONS: dict[str, dict[str, Any]] = {
    **{
        f"q{int(q)}-m{int(m)}-s{int(s)}": {"quantize": q, "meshopt": m, "sparse": s}
        for q, m, s in itertools.product([True, False], repeat=3)
    },
    "png": {"texture_format": "png"},
    "webp": {"texture_format": "webp"},
    "no-rig": {"rig": False},
    "no-rig-still-simplified": {"rig": False, "still_error": 2e-4},
    "some-targets-and-a-clip": {"targets": ["jawOpen", "eyeBlinkLeft"], "clips": ["joy"]},
    "precision-16-8-16": {"precision": (16, 8, 16)},
    "precision-11-6-10": {"precision": (11, 6, 10)},
}


@pytest.mark.parametrize("name", list(OPTIONS))
def test_every_option_is_validator_clean(model: FaceModel, folder: Path, name: str) -> None:
    options = OPTIONS[name]
    data = model_glb(model, **options)
    path = folder / f"option-{name}.glb"
    path.write_bytes(data)
    _check_valid(path)
    doc = _json(data)
    required = set(doc.get("extensionsRequired", []))
    assert ("KHR_mesh_quantization" in required) == options.get("quantize", True)
    assert (MESHOPT in required) == options.get("meshopt", True)
    webp = options.get("texture_format") == "webp"
    # WebP with a JPEG fallback: used, not required.
    assert ("EXT_texture_webp" in doc.get("extensionsUsed", [])) == webp
    assert "EXT_texture_webp" not in required
    rig = options.get("rig", True)
    assert len(_array_pointers(doc)) == (34 if rig else 0)
    mimes = sorted(i["mimeType"] for i in doc["images"])
    fmt = options.get("texture_format", "jpeg")
    assert mimes == {"jpeg": ["image/jpeg"], "png": ["image/png"]}.get(
        fmt, ["image/jpeg", "image/webp"]
    )
    print(f"model_glb {name}: {len(data) / MB:.2f} MB")


def test_a_model_without_targets_keeps_its_rig(model: FaceModel, folder: Path) -> None:
    """No targets asked for: the still skin with the rig data, to re-animate later."""
    data = model_glb(model, targets=[], clips=[])
    path = folder / "no-targets.glb"
    path.write_bytes(data)
    _check_valid(path)
    loaded = load_model(data)
    assert loaded.morphs is None
    assert np.abs(loaded.geometry.vertices - model.geometry.vertices).max() < 1e-5


@pytest.mark.parametrize("clip", EMOTIONS)
def test_every_clip_is_validator_clean(clips: dict[str, Glb], clip: str) -> None:
    _check_valid(clips[clip].path)
    assert not _array_pointers(_json(clips[clip].data))


# ----------------------------------------------------------------- 2. structure


def test_every_moving_mesh_names_the_same_targets(face: Glb) -> None:
    names = face.extras["targets"]
    assert names[:52] == list(ARKIT_52)
    assert sorted(names[52:]) == sorted([*EMOTIONS, "blink", *VISEMES])
    assert len(names) == 74 == len(set(names))
    assert [m.name for m in face.gltf.meshes] == ["face", "head", "eyes", "mouth"]
    assert [n.name for n in face.gltf.nodes] == ["face", "head", "eyes", "mouth"]
    for name in MOVING:
        mesh = face.mesh(name)
        assert mesh.extras == {"targetNames": names}, name
        assert mesh.weights == [0.0] * 74, name
        for p in mesh.primitives:
            assert len(p.targets) == 74
            assert all(set(t) == {"POSITION", "NORMAL"} for t in p.targets)
    assert [len(face.mesh(n).primitives) for n in MOVING] == [1, 6, 4]
    head = face.mesh("head")
    assert not head.weights and not (head.extras or {}).get("targetNames")
    assert all(not p.targets for p in head.primitives)
    # The sparse accessors are what most targets are: each moves part of the face.
    targets = face.mesh("face").primitives[0].targets
    sparse = sum(face.gltf.accessors[t["POSITION"]].sparse is not None for t in targets)
    print(f"face.glb: {sparse} of 74 face position targets sparse")
    assert sparse >= 50


def test_every_position_accessor_has_its_bounds(face: Glb) -> None:
    """min/max on every POSITION accessor, targets included (for a sparse target, of the
    values after substitution), equal to the decoded data's."""
    g, r = face.gltf, face.reader
    checked = 0
    for mesh in g.meshes:
        for p in mesh.primitives:
            for index in [p.attributes.POSITION] + [t["POSITION"] for t in p.targets or []]:
                acc = g.accessors[index]
                rows = r.accessor(index)
                assert acc.min is not None and acc.max is not None, (mesh.name, index)
                np.testing.assert_array_equal(np.float32(acc.min), np.float32(rows.min(axis=0)))
                np.testing.assert_array_equal(np.float32(acc.max), np.float32(rows.max(axis=0)))
                checked += 1
    assert checked == 1 + 11 * 75  # the head, and every moving primitive with 74 targets


def test_one_animation_per_clip_drives_every_moving_node(face: Glb) -> None:
    lib = default_library()
    g, r = face.gltf, face.reader
    names = face.extras["targets"]
    assert [a.name for a in g.animations] == list(lib.clips) == list(EMOTIONS)
    moving = sorted(g.nodes.index(face.reader.node(n)) for n in MOVING)
    for anim in g.animations:
        clip = lib.clips[anim.name]
        assert 1.5 <= clip.duration <= 2.5
        assert face.extras["clips"][anim.name] == pytest.approx(clip.duration)
        assert len(anim.samplers) == 1 and anim.samplers[0].interpolation == "LINEAR"
        assert sorted(c.target.node for c in anim.channels) == moving
        assert {(c.target.path, c.sampler) for c in anim.channels} == {("weights", 0)}
        times_acc = g.accessors[anim.samplers[0].input]
        times = r.accessor(anim.samplers[0].input).ravel()
        frames = round(clip.duration * CLIP_FPS) + 1
        assert len(times) == frames
        assert times[0] == 0.0 and times[-1] == pytest.approx(clip.duration, abs=1e-6)
        np.testing.assert_allclose(np.diff(times), 1 / CLIP_FPS, atol=1e-5)
        assert times_acc.min == [0.0] and times_acc.max == [pytest.approx(clip.duration)]
        weights = r.accessor(anim.samplers[0].output).reshape(frames, len(names))
        want = np.zeros_like(weights)
        exact = np.linspace(0.0, clip.duration, frames)  # the times before float32
        for track, values in clip.weights_at(exact).items():
            want[:, names.index(track)] = values
        np.testing.assert_allclose(weights, want, atol=1e-6)
        # neutral -> onset -> hold -> release -> neutral, with a blink, looping cleanly
        main = weights[:, names.index(anim.name)]
        assert main[0] == main[-1] == 0.0 and main.max() > 0.9
        # The blink closes what the emotion leaves open (0.71-1 of blink's weight).
        peak = max(k.weight for k in clip.tracks["blink"])
        assert peak >= 0.7 and weights[:, names.index("blink")].max() > 0.95 * peak
        np.testing.assert_array_equal(weights[0], weights[-1])


def test_the_landmarks_are_in_the_head_nodes_extras(face: Glb, model: FaceModel) -> None:
    head = face.reader.node("head").extras["facesdk"]
    assert sorted(head["landmarks"]) == sorted(LANDMARKS)
    assert head["regions"] == ["front", "forehead", "chin", "right", "left"]
    assert face.extras["landmarks"] == head["landmarks"]
    got = np.array([head["landmarks"][n] for n in LANDMARKS])
    np.testing.assert_allclose(got, model.landmark_points(), rtol=0, atol=5.1e-8)
    # In metres: the pupils are the subject's IPD apart.
    ipd = np.linalg.norm(got[1] - got[0])
    assert 0.05 < ipd < 0.08, ipd
    # Every skin landmark lies on the skin as the file holds it (its triangle and
    # barycentric weights, from the rig arrays), within the position grid.
    nodes = face.array("landmark_nodes").reshape(14, 3)
    weights = face.reader.accessor(face.extras["arrays"]["landmark_weights"]).reshape(14, 3)
    fv, hv = _skin_parts(face)
    skin = np.zeros((len(model.geometry.vertices), 3))
    skin[fv] = face.positions("face")
    skin[hv] = face.positions("head")
    on_skin = np.einsum("lk,lkj->lj", weights, skin[nodes])
    skin_marks = [i for i, n in enumerate(LANDMARKS) if not n.endswith("pupil")]
    err = np.abs(on_skin[skin_marks] - got[skin_marks]).max()
    print(
        f"landmarks on the decoded skin: {err * 1e6:.2f} µm off (grid {face.step() * 1e6:.1f} µm)"
    )
    assert err <= face.step()


def test_the_face_holds_the_moving_skin_and_the_head_the_still(face: Glb, model: FaceModel) -> None:
    fv, hv = _skin_parts(face)
    g = model.geometry
    assert np.array_equal(np.union1d(fv, hv), np.arange(len(g.vertices)))
    morphs = model.morphs
    assert morphs is not None
    moves = (np.abs(morphs.skin).max(axis=(0, 2)) > 0) | (
        np.abs(morphs.skin_normals).max(axis=(0, 2)) > 0
    )
    face_tris, head_tris = fv[face.triangles("face")], hv[face.triangles("head")]
    # Every skin triangle once: in the face when an expression moves a corner of it.
    np.testing.assert_array_equal(
        _canonical(np.concatenate([face_tris, head_tris])), _canonical(g.faces)
    )
    assert moves[face_tris].any(axis=1).all()
    assert not moves[head_tris].any()
    assert not moves[hv].any()
    # Where the two meshes meet, the face's deltas are exactly zero in the file: no crack.
    border = np.isin(fv, hv)
    assert border.sum() > 100
    for k in range(74):
        assert not face.delta("face", k)[border].any()
        assert not face.delta("face", k, attribute="NORMAL")[border].any()
    share = len(fv) / len(g.vertices)
    print(
        f"face mesh: {len(fv)} of {len(g.vertices)} skin vertices ({share:.0%}), "
        f"{len(face_tris)} triangles; head: {len(hv)} vertices, {len(head_tris)} triangles"
    )
    assert 0.2 < share < 0.5


def test_the_texture_is_the_size_asked_for_and_never_larger(model: FaceModel, folder: Path) -> None:
    assert model.texture is not None and model.texture.image.shape[0] == 256
    for size, want in ((1024, 256), (256, 256), (64, 64)):
        data = model_glb(model, texture_size=size, targets=["jawOpen"], clips=[])
        glb = Glb.write(folder / f"texture-{size}.glb", data)
        assert glb.image().shape == (want, want, 3), size


def test_precision_sets_the_grids(model: FaceModel, folder: Path) -> None:
    """Bits of positions and UVs: the node's grid step halves with each position bit,
    and positions, position deltas and UVs come back within half a step."""
    g = model.geometry
    assert model.morphs is not None
    jaw = model.morphs.skin[model.morphs.names.index("jawOpen")]
    steps = {}
    for bits in ((16, 8, 16), (14, 8, 12), (11, 6, 10)):
        data = model_glb(model, precision=bits, targets=["jawOpen"], clips=[])
        glb = Glb.write(folder / f"precision-{bits[0]}.glb", data)
        step = steps[bits[0]] = glb.step()
        fv, _ = _skin_parts(glb)
        prim = glb.mesh("face").primitives[0]
        pos_err = np.abs(glb.positions("face") - g.vertices[fv]).max()
        delta_err = np.abs(glb.delta("face", 0) - jaw[fv]).max()
        uv_err = np.abs(glb.reader.accessor(prim.attributes.TEXCOORD_0) - g.uvs[fv]).max()
        print(
            f"precision {bits}: step {step * 1e6:.2f} µm, positions within "
            f"{pos_err * 1e6:.2f}, deltas {delta_err * 1e6:.2f} µm, UVs {uv_err * 2 ** bits[2]:.2f}"
            f" of 1/2^{bits[2]}"
        )
        assert pos_err <= step / 2 * 1.001 + 1e-9 and delta_err <= step / 2 * 1.001 + 1e-9
        assert uv_err <= 0.5 / (2 ** bits[2] - 1) + 0.5 / 65535
    assert steps[16] * 4 == pytest.approx(steps[14], rel=1e-3)
    assert steps[14] * 8 == pytest.approx(steps[11], rel=2e-3)


def test_a_clip_holds_only_its_targets_and_no_rig(
    clips: dict[str, Glb], built_model: FaceModel
) -> None:
    lib = default_library()
    for name, glb in clips.items():
        tracks = list(lib.clips[name].tracks)
        assert glb.extras["targets"] == tracks == [name, "blink"]
        assert "arrays" not in glb.extras
        for mesh in MOVING:
            assert glb.mesh(mesh).extras == {"targetNames": tracks}
        assert [a.name for a in glb.gltf.animations] == [name]
        assert glb.image().shape == (512, 512, 3)
        assert not is_model_glb(glb.path)
        # The face is the skin these two targets move: a smaller face than the model's.
        assert len(glb.positions("face")) < 0.5 * len(built_model.geometry.vertices)
        # Quantized (13/7/11 bits) and compressed.
        assert {"KHR_mesh_quantization", MESHOPT} <= set(_json(glb.data)["extensionsRequired"])
    # Not a model to load back.
    with pytest.raises(ExportError, match="no facesdk model data"):
        load_model(clips["joy"].data)


def test_a_clips_skin_is_crack_free_like_the_models(
    clips: dict[str, Glb], built: Built, built_model: FaceModel
) -> None:
    """The still skin of a clip is simplified, its border with the face kept: welded by
    position (UV seams and the lips' cut, closed at rest, included) face and head are
    one closed surface, as the whole model's skin is."""
    skin = trimesh.Trimesh(built_model.geometry.vertices, built_model.geometry.faces, process=False)
    assert _boundary_edges([skin]) == (0, 0)
    full = _trimesh_skin(built.default)
    assert _boundary_edges([full["face"], full["head"]]) == (0, 0)
    full_triangles = len(full["face"].faces) + len(full["head"].faces)
    for name, glb in clips.items():
        parts = _trimesh_skin(glb.path)
        assert _boundary_edges([parts["face"], parts["head"]]) == (0, 0), name
        triangles = len(parts["face"].faces) + len(parts["head"].faces)
        assert triangles < 0.5 * full_triangles, name
    print(f"clip skins: crack-free; joy {triangles} triangles vs the model's {full_triangles}")


# ----------------------------------------------------------------- 3. round trips


def test_pygltflib_reads_back_the_geometry(face: Glb, plain_face: Glb, model: FaceModel) -> None:
    """Positions (with the node's grid), normals, UVs and triangles of the skin, per
    skin vertex through the rig arrays, and the eye and mouth parts."""
    g = model.geometry
    assert plain_face.step() == 1.0  # floats: no grid
    for glb, name in ((face, "quantized+meshopt"), (plain_face, "float")):
        step = glb.step() if glb is face else 0.0
        tol = step / 2 * 1.001 + 1e-7
        n_tol = 0.5 / 127 + 1e-6 if glb is face else 1e-6
        uv_tol = 0.5 / 4095 + 0.5 / 65535 if glb is face else 0.0
        errors = []
        for mesh, vs in zip(("face", "head"), _skin_parts(glb), strict=True):
            prim = glb.mesh(mesh).primitives[0]
            pos = glb.positions(mesh)
            err = np.abs(pos - g.vertices[vs]).max()
            errors.append(err)
            assert err <= tol, (name, mesh, err)
            normals = glb.reader.accessor(prim.attributes.NORMAL)
            np.testing.assert_allclose(normals, g.normals[vs], rtol=0, atol=n_tol)
            uvs = glb.reader.accessor(prim.attributes.TEXCOORD_0)
            np.testing.assert_allclose(uvs, g.uvs[vs], rtol=0, atol=uv_tol)
        print(
            f"{name}: skin positions within {max(errors) * 1e6:.2f} µm "
            f"(grid step {step * 1e6:.2f} µm)"
        )
        # Eyes and mouth: vertices reordered for drawing; every one back within the grid.
        for mesh, parts in (("eyes", model.eyes), ("mouth", model.mouth)):
            for k, prim in enumerate(glb.mesh(mesh).primitives):
                part = glb.gltf.materials[prim.material].name
                want = np.asarray(parts[part].vertices, np.float64)
                got = glb.positions(mesh, k)
                assert len(got) == len(want), part
                d, _ = cKDTree(want).query(got)
                assert d.max() <= tol * np.sqrt(3), (part, d.max())
                assert len(glb.triangles(mesh, k)) == len(parts[part].faces)


def test_the_morph_targets_read_back_within_the_grid(face: Glb, model: FaceModel) -> None:
    morphs = model.morphs
    assert morphs is not None
    names = face.extras["targets"]
    assert tuple(names) == morphs.names
    fv, _ = _skin_parts(face)
    tol = face.step() / 2 * 1.001 + 1e-9
    worst = 0.0
    for k in range(len(names)):
        err = np.abs(face.delta("face", k) - morphs.skin[k][fv]).max()
        worst = max(worst, err)
        assert err <= tol, (names[k], err)
    # Normal deltas, 8-bit; one past [-1, 1] (a lid's margin turning over) is turned
    # toward the same direction by the writer, so it is not compared here.
    n_worst, n_wide = 0.0, 0
    for k in range(len(names)):
        want = morphs.skin_normals[k][fv]
        got = face.delta("face", k, attribute="NORMAL")
        fits = (np.abs(want) <= 1.0).all(axis=1)
        n_worst = max(n_worst, float(np.abs(got[fits] - want[fits]).max()))
        n_wide += int((~fits).sum())
    assert n_worst <= 0.5 / 127 * 1.001 + 1e-6
    jaw = names.index("jawOpen")
    print(f"normal deltas within {n_worst * 127:.2f}/127 ({n_wide} rescaled past [-1, 1])")
    print(
        f"face deltas within {worst * 1e6:.2f} µm of model.morphs "
        f"(grid {face.step() * 1e6:.1f} µm); jawOpen moves the skin up to "
        f"{np.abs(morphs.skin[jaw]).max() * 1e3:.1f} mm"
    )
    # The parts' deltas, vertex for vertex (matched by position).
    for mesh, parts in (("eyes", model.eyes), ("mouth", model.mouth)):
        for k, prim in enumerate(face.mesh(mesh).primitives):
            part = face.gltf.materials[prim.material].name
            # (the eyeballs' poles repeat a vertex: those move alike)
            _, order = cKDTree(np.asarray(parts[part].vertices)).query(face.positions(mesh, k))
            assert len(np.unique(order)) == len(order) or mesh == "eyes", part
            want = morphs.parts[part][0][:, order]
            for t in (jaw, names.index("eyeLookUpLeft"), names.index("joy")):
                err = np.abs(face.delta(mesh, t, k) - want[t]).max()
                assert err <= tol, (part, names[t], err)


def test_trimesh_reads_back_the_skin(face: Glb, model: FaceModel) -> None:
    meshes = _trimesh_skin(face.path)
    fv, hv = _skin_parts(face)
    tol = face.step() / 2 * 1.001 + 1e-7
    for name, vs in (("face", fv), ("head", hv)):
        got = np.asarray(meshes[name].vertices)
        assert got.shape == (len(vs), 3)
        assert np.abs(got - model.geometry.vertices[vs]).max() <= tol, name
    assert sum(len(m.vertices) for n, m in meshes.items() if n.startswith("eyes")) == sum(
        len(e.vertices) for e in model.eyes.values()
    )


def test_load_model_gives_the_model_back(face: Glb, model: FaceModel, loaded: FaceModel) -> None:
    assert isinstance(loaded, FaceModel)
    assert is_model_glb(face.path)
    again = load_model(face.data)  # bytes work too
    np.testing.assert_array_equal(again.geometry.vertices, loaded.geometry.vertices)
    g, h = model.geometry, loaded.geometry
    tol = face.step() / 2 * 1.001 + 1e-7
    geometry_err = np.abs(h.vertices - g.vertices).max()
    assert geometry_err <= tol
    # 8-bit normals, normalized again when read
    assert np.linalg.norm(h.normals - g.normals, axis=1).max() < np.sqrt(3) * 0.5 / 127
    np.testing.assert_allclose(h.uvs, g.uvs, atol=0.5 / 4095 + 0.5 / 65535)
    # The same triangles (in the file's order), each with its region and boundary mark.
    np.testing.assert_array_equal(_canonical(h.faces), _canonical(g.faces))
    key = {tuple(t): i for i, t in enumerate(_canonical_rows(g.faces))}
    where = np.array([key[tuple(t)] for t in _canonical_rows(h.faces)])
    np.testing.assert_array_equal(loaded.regions, model.regions[where])
    np.testing.assert_array_equal(loaded.boundary, model.boundary[where])
    assert set(loaded.parts) == set(model.parts)
    for name, idx in model.parts.items():
        np.testing.assert_array_equal(loaded.parts[name], idx, err_msg=name)
    np.testing.assert_array_equal(loaded.control_vertices, model.control_vertices)
    np.testing.assert_array_equal(loaded.control_faces, model.control_faces)
    np.testing.assert_array_equal(loaded.landmark_nodes, model.landmark_nodes)
    np.testing.assert_allclose(loaded.landmark_weights, model.landmark_weights, atol=1e-7)
    np.testing.assert_allclose(loaded.landmark_points(), model.landmark_points(), atol=5.1e-8)
    np.testing.assert_array_equal(_pairs(loaded.seam), _pairs(model.seam))
    assert set(loaded.eyes) == set(model.eyes) and set(loaded.mouth) == set(model.mouth)
    # The texture (JPEG, quality 88) and the iris colour.
    assert loaded.texture is not None and model.texture is not None
    err = loaded.texture.image.astype(float) - np.asarray(model.texture.image, float)
    psnr = 10 * np.log10(255.0**2 / np.mean(err**2))
    assert psnr > 30, psnr
    assert loaded.texture.iris_colour is not None and model.texture.iris_colour is not None
    np.testing.assert_allclose(loaded.texture.iris_colour, model.texture.iris_colour, atol=1e-6)
    # The morphs, within the grid.
    assert loaded.morphs is not None and model.morphs is not None
    assert loaded.morphs.names == model.morphs.names
    morph_err = np.abs(loaded.morphs.skin - model.morphs.skin).max()
    assert morph_err <= tol
    # The attachment, recomputed from the rig data, keeps the lips to their sides: a
    # node that falls back is a lip node at the mouth's cut or one that lies on the
    # control mesh, within a grid step of it in the built model (the quantized skin
    # can leave it just outside every triangle's normal field), and the control mesh
    # as loaded gives the skin back.
    a, b = model.attachment, loaded.attachment
    assert loaded.attach_sides is not None and model.attach_sides is not None
    np.testing.assert_array_equal(loaded.attach_sides[0], model.attach_sides[0])
    on_mesh = np.abs(np.asarray(a.distance, np.float64)) <= face.step()
    assert ((loaded.attach_sides[0] > 0) | on_mesh)[b.fallback].all()
    same = float((a.triangle == b.triangle).mean())
    # (a node that falls back is off its triangle's normal field: it comes back within
    # tens of µm, in the built model too)
    back = np.linalg.norm(facesdk.deform(b, loaded.control_vertices) - h.vertices, axis=1)
    built = np.linalg.norm(facesdk.deform(a, model.control_vertices) - g.vertices, axis=1)
    deform_err = float(back[~b.fallback].max())
    assert deform_err < 1e-6
    assert back.max() <= built.max() + face.step()
    print(
        f"load_model: geometry within {geometry_err * 1e6:.2f} µm, morphs within "
        f"{morph_err * 1e6:.2f} µm; attachment: {b.fallback_count} fallbacks "
        f"(built: {a.fallback_count}), {same:.2%} of nodes on the same control triangle, "
        f"deformed back within {deform_err * 1e9:.0f} nm (fallbacks {back.max() * 1e6:.1f} µm, "
        f"built {built.max() * 1e6:.1f}); texture {psnr:.1f} dB"
    )


def test_the_recomputed_attachment_falls_back_no_more_than_the_built(
    model: FaceModel, loaded: FaceModel
) -> None:
    """On the quantized skin, lip nodes at the mouth's cut lie a grid step beyond the
    edge of their side's triangles: they attach there exactly (within 3 % of the
    weights) rather than fall back (39 did, where the built model had 20)."""
    a, b = model.attachment, loaded.attachment
    print(f"fallbacks: built {a.fallback_count}, loaded {b.fallback_count}")
    assert not (b.fallback & ~a.fallback).any()
    # Measured: none in either.
    assert b.fallback_count <= a.fallback_count <= 5, (a.fallback_count, b.fallback_count)


def test_a_loaded_model_reanimates_like_the_built_one(
    face: Glb, model: FaceModel, loaded: FaceModel
) -> None:
    """Without its photos: expressions evaluated on the rig of a loaded face.glb (the
    default, quantized file) come out as on the built model, the lids' included (their
    field must not hinge on where quantization puts a lid vertex by a few µm)."""
    names = ["jawOpen", "joy", "mouthSmileRight", "eyeBlinkLeft", "eyeLookUpLeft"]
    fresh = loaded.with_expressions(names).morphs
    assert fresh is not None and model.morphs is not None
    idx = [model.morphs.names.index(n) for n in names]
    size = {n: float(np.abs(model.morphs.skin[i]).max()) for n, i in zip(names, idx, strict=True)}
    err = {
        n: float(np.abs(fresh.skin[k] - model.morphs.skin[i]).max())
        for k, (n, i) in enumerate(zip(names, idx, strict=True))
    }
    print(
        "re-evaluated on the loaded rig: "
        + ", ".join(f"{n} {err[n] * 1e6:.1f} µm of {size[n] * 1e3:.1f} mm" for n in names)
    )
    for n in names:
        # A shut eye's lids are untangled at its corners by an optimization that stops
        # after a fixed number of iterations, before it has converged, so where it
        # stops moves with the few µm the quantization moves the rig by: measured
        # 283 µm of 13.6 mm (2.1 %) at a corner node for eyeBlinkLeft, the others
        # within 0.03 %.
        share = 0.05 if n.startswith("eyeBlink") else 0.01
        assert err[n] < share * size[n] + 2 * face.step(), n


def test_a_loaded_model_reexports(
    face: Glb, model: FaceModel, loaded: FaceModel, folder: Path
) -> None:
    path = folder / "reexported.glb"
    write_model_glb(loaded, path)
    _check_valid(path)
    back = load_model(path)
    assert np.abs(back.geometry.vertices - model.geometry.vertices).max() <= face.step()


def test_write_glb_and_with_expressions(model: FaceModel, folder: Path) -> None:
    """FaceModel.write_glb writes model_glb (its options passed on); without morphs,
    the still model."""
    path = model.write_glb(folder / "written.glb", texture_format="png", meshopt=False)
    assert Path(path).read_bytes() == model_glb(model, texture_format="png", meshopt=False)
    two = model.with_expressions(["jawOpen", "blink"])
    assert two.morphs is not None and model.morphs is not None
    assert two.morphs.names == ("jawOpen", "blink")
    k = model.morphs.names.index("jawOpen")
    np.testing.assert_allclose(two.morphs.skin[0], model.morphs.skin[k], atol=1e-7)
    still = dataclasses.replace(model, morphs=None)
    data = Path(still.write_glb(folder / "still.glb")).read_bytes()
    assert data == still_glb(still)
    doc = _json(data)
    assert "animations" not in doc and not any(
        "targets" in p for m in doc["meshes"] for p in m["primitives"]
    )


def test_bad_options_are_errors_naming_them(model: FaceModel) -> None:
    cases: list[tuple[dict[str, Any], type[Exception], str]] = [
        ({"texture_format": "gif"}, ExportError, "texture_format: expected one of jpeg"),
        ({"texture_size": 1000}, ExportError, "texture_size: must be a power of two"),
        ({"still_error": 1e-4}, ExportError, "still_error: needs rig=False"),
        ({"clips": ["happiness"]}, ExpressionError, "clip 'happiness'"),
        ({"targets": ["jawOpn"]}, ExpressionError, "jawOpn"),
    ]
    for options, kind, message in cases:
        with pytest.raises(kind, match=re.escape(message)):
            model_glb(model, **options)
    with pytest.raises(ExpressionError, match=r"there are joy, sadness, anger"):
        clip_glb(model, "happiness")


# ----------------------------------------------------------------- 4. sizes


def test_face_glb_and_clip_sizes_meet_the_issues_limits(
    built: Built, clips: dict[str, Glb]
) -> None:
    data = built.default.read_bytes()
    doc = _json(data)
    assert len(doc["meshes"][0]["extras"]["targetNames"]) == 74
    assert len(doc["animations"]) == 6
    assert [i["mimeType"] for i in doc["images"]] == ["image/jpeg"]
    assert Glb.write(built.default.with_suffix(".copy.glb"), data).image().shape == (1024, 1024, 3)
    cost = morph_texture_bytes(data)
    print(
        f"face.glb (74 targets, 6 clips, 1024² JPEG): {len(data) / MB:.2f} MB, "
        f"morph textures {cost.total / MB:.1f} MB "
        + str({k: round(v / MB, 1) for k, v in cost.per_mesh.items()})
    )
    assert len(data) <= 3 * MB
    assert set(cost.per_mesh) == set(MOVING)
    # The cost as three.js counts it: vertices x targets x 16 bytes, twice with normals.
    want = {
        m["name"]: sum(
            16 * doc["accessors"][p["attributes"]["POSITION"]]["count"] * len(p["targets"]) * 2
            for p in m["primitives"]
        )
        for m in doc["meshes"]
        if m["name"] in MOVING
    }
    assert cost.per_mesh == want
    # build's summary says the same.
    (line,) = [x for x in built.default_stdout.splitlines() if "viewer keeps" in x]
    assert str(built.default) in line
    _says_size_and_cost(line, data)
    for name, glb in clips.items():
        c = morph_texture_bytes(glb.data)
        print(f"clip {name}: {len(glb.data) / KB:.0f} KB, morph textures {c.total / MB:.2f} MB")
        assert len(glb.data) <= 300 * KB, name
        assert c.total < cost.total / 20, name


def _says_size_and_cost(line: str, data: bytes) -> None:
    """A summary line gives the GLB's size and its morph-target memory, per mesh."""
    cost = morph_texture_bytes(data)
    size = f"{len(data) / MB:.2f} MB" if len(data) >= MB else f"{len(data) / KB:.0f} KB"
    parts = ", ".join(f"{k} {v / MB:.1f} MB" for k, v in cost.per_mesh.items())
    assert f" {size}" in line, (size, line)
    assert f"keeps {cost.total / MB:.1f} MB of morph-target textures ({parts})" in line, line


# ----------------------------------------------------------------- 5. three.js


def _problems(r: BrowserRender) -> list[str]:
    """The console's errors and warnings and the page's errors, less Chromium's notes on
    its own GL driver's speed (readPixels stalls: the tool reads every frame back)."""
    return [m for m in r.console if "GL Driver Message (OpenGL, Performance" not in m]


def _boxes(view: BrowserView, landmarks: dict[str, list[float]]) -> dict[str, tuple[slice, ...]]:
    """Pixel boxes of a front view around the mouth and each eye (the person's own
    sides), sized by the projected inter-pupillary distance."""
    p = {n: view.project(landmarks[n])[0] for n in ("right_pupil", "left_pupil", "lip_center")}
    ipd = float(np.linalg.norm(p["left_pupil"] - p["right_pupil"]))

    def box(centre: Array, half_w: float, half_h: float) -> tuple[slice, ...]:
        x, y = centre
        return (
            slice(round(y - half_h * ipd), round(y + half_h * ipd)),
            slice(round(x - half_w * ipd), round(x + half_w * ipd)),
        )

    return {
        "mouth": box(p["lip_center"], 0.6, 0.45),
        "right_eye": box(p["right_pupil"], 0.35, 0.25),
        "left_eye": box(p["left_pupil"], 0.35, 0.25),
    }


def _changed(a: BrowserView, b: BrowserView, box: tuple[slice, ...], levels: int = 24) -> float:
    """Share of a box's pixels whose colour (on white) differs by more than ``levels``
    (three.js draws the same frame twice alike: no noise to allow for)."""
    da = a.on_white()[box].astype(int) - b.on_white()[box].astype(int)
    return float((np.abs(da).max(axis=-1) > levels).mean())


def _peaks(clip: str) -> tuple[float, float]:
    """Key times (on the file's 30 fps grid) where the clip's emotion and its blink are
    strongest."""
    c = default_library().clips[clip]
    times = np.linspace(0.0, c.duration, round(c.duration * CLIP_FPS) + 1)
    w = c.weights_at(times)
    return float(times[np.argmax(w[clip])]), float(times[np.argmax(w["blink"])])


def _poses(clip_names: list[str]) -> Iterator[Pose]:
    yield Pose("neutral")
    yield Pose("jawOpen", {"jawOpen": 1.0})
    yield Pose("eyeBlinkLeft", {"eyeBlinkLeft": 1.0})
    yield Pose("eyeBlinkRight", {"eyeBlinkRight": 1.0})
    for c in clip_names:
        peak, blink = _peaks(c)
        duration = default_library().clips[c].duration
        yield Pose(f"{c}-start", clip=c, time=0.0)
        yield Pose(f"{c}-peak", clip=c, time=peak)
        yield Pose(f"{c}-blink", clip=c, time=blink)
        yield Pose(f"{c}-end", clip=c, time=duration - 1e-4)


@pytest.fixture(scope="module")
def three_face(built: Built, folder: Path) -> BrowserRender:
    require_browser()
    return render_gltf(built.default, folder / "three-face", size=384, poses=list(_poses(EMOTIONS)))


def test_three_js_loads_face_glb_and_plays_every_clip(
    three_face: BrowserRender, built: Built
) -> None:
    r = three_face
    assert _problems(r) == []
    assert r.animations == pytest.approx(
        {c: default_library().clips[c].duration for c in EMOTIONS}, abs=1e-6
    )
    assert list(r.morph_targets[:52]) == list(ARKIT_52) and len(r.morph_targets) == 74
    # face, head, the six eye parts, the four mouth parts
    assert len(r.meshes) == 12 and r.meshes[:2] == ["face", "head"]
    landmarks = _json(built.default.read_bytes())["scenes"][0]["extras"]["facesdk"]["landmarks"]
    neutral = r.poses["neutral"]["front"]
    boxes = _boxes(neutral, landmarks)
    assert neutral.influences == {}

    def change(pose: str) -> dict[str, float]:
        return {k: _changed(r.poses[pose]["front"], neutral, b) for k, b in boxes.items()}

    jaw, left, right = change("jawOpen"), change("eyeBlinkLeft"), change("eyeBlinkRight")
    print(f"three.js, share of pixels changed: jawOpen {jaw}; eyeBlinkLeft {left}")
    assert jaw["mouth"] > 0.25 and max(jaw["left_eye"], jaw["right_eye"]) < 0.02
    assert left["left_eye"] > 0.25 and left["right_eye"] < 0.02 and left["mouth"] < 0.02
    assert right["right_eye"] > 0.25 and right["left_eye"] < 0.02 and right["mouth"] < 0.02
    for c in EMOTIONS:
        peak_t, blink_t = _peaks(c)
        clip = default_library().clips[c]
        # The mixer drives the weights as the clip says, on every moving mesh.
        peak = r.poses[f"{c}-peak"]["front"]
        want = clip.weights_at([peak_t])
        assert set(peak.influences) == set(r.meshes) - {"head"}
        for weights in peak.influences.values():
            assert weights.get(c, 0.0) == pytest.approx(want[c][0], abs=1e-3)
            assert weights.get("blink", 0.0) == pytest.approx(want["blink"][0], abs=1e-3)
            assert set(weights) <= {c, "blink"}
        at_peak = change(f"{c}-peak")
        at_blink = change(f"{c}-blink")
        start = r.poses[f"{c}-start"]["front"].image.astype(int) - neutral.image.astype(int)
        end = r.poses[f"{c}-end"]["front"].image.astype(int) - neutral.image.astype(int)
        print(f"  {c}: at {peak_t:.2f} s {at_peak}; blink at {blink_t:.2f} s {at_blink}")
        # Every emotion changes the face around the eyes or the mouth; those that move
        # the lips by millimetres (smile, stretch, open jaw) the mouth too. (Sadness,
        # anger and disgust move the mouth corners by a pixel or two at this size.)
        assert max(at_peak.values()) > 0.04, c
        if c in ("joy", "fear", "surprise"):
            peak_view = r.poses[f"{c}-peak"]["front"]
            assert _changed(peak_view, neutral, boxes["mouth"], levels=8) > 0.08, c
        assert min(at_blink["left_eye"], at_blink["right_eye"]) > 0.12, c
        # Neutral at both ends: a clean loop.
        assert np.abs(start).max() <= 2 and np.abs(end).max() <= 8, c


def test_a_neutral_frame_is_the_still_model(
    three_face: BrowserRender, built_model: FaceModel, folder: Path
) -> None:
    """All weights zero, the animated face.glb draws as the model without expressions
    (still_glb: one skin mesh, the same texture as PNG) from the same camera."""
    neutral = three_face.poses["neutral"]["front"]
    still = folder / "still.glb"
    still.write_bytes(still_glb(dataclasses.replace(built_model, morphs=None)))
    r = render_gltf(
        still,
        folder / "three-still",
        size=384,
        extra_args=(
            "--eye=" + ",".join(map(repr, neutral.eye.tolist())),
            "--target=" + ",".join(map(repr, neutral.target.tolist())),
        ),
    )
    assert _problems(r) == []
    theirs = r["front"]
    np.testing.assert_allclose(theirs.view_matrix, neutral.view_matrix, atol=1e-9)
    covered = neutral.coverage | theirs.coverage
    err = neutral.on_white()[covered].astype(float) - theirs.on_white()[covered].astype(float)
    mse = float(np.mean(err**2))
    psnr = 10 * np.log10(255.0**2 / mse) if mse else np.inf
    differ = float((np.abs(err).max(axis=-1) > 24).mean())
    print(
        f"neutral frame vs still model: {psnr:.1f} dB, largest difference {np.abs(err).max():.0f}"
        f" levels, {differ:.3%} of pixels off by > 24"
    )
    assert psnr > 40 and differ < 0.002


def test_three_js_plays_a_clip_glb(built: Built, folder: Path) -> None:
    require_browser()
    joy = folder / "three-joy.glb"
    out = run("clip", built.default, "--expression", "joy", "-o", joy)
    assert out.returncode == 0, out.stderr
    peak, blink = _peaks("joy")
    poses = [
        Pose("neutral"),
        Pose("start", clip="joy", time=0.0),
        Pose("peak", clip="joy", time=peak),
        Pose("blink", clip="joy", time=blink),
    ]
    r = render_gltf(joy, folder / "three-joy", size=384, poses=poses)
    assert _problems(r) == []
    assert r.animations == {"joy": pytest.approx(2.0)}
    assert r.morph_targets == ["joy", "blink"]
    landmarks = _json(built.default.read_bytes())["scenes"][0]["extras"]["facesdk"]["landmarks"]
    neutral = r.poses["neutral"]["front"]
    boxes = _boxes(neutral, landmarks)
    at_peak = {k: _changed(r.poses["peak"]["front"], neutral, b) for k, b in boxes.items()}
    at_blink = {k: _changed(r.poses["blink"]["front"], neutral, b) for k, b in boxes.items()}
    print(f"joy.glb in three.js: peak {at_peak}, blink {at_blink}")
    assert at_peak["mouth"] > 0.05
    # Shut, each eye changes about a quarter of its box (its opening and the lid's fold);
    # the smile alone, under a tenth.
    assert min(at_blink["left_eye"], at_blink["right_eye"]) > 0.2
    assert np.abs(r.poses["start"]["front"].image.astype(int) - neutral.image).max() <= 2


# ----------------------------------------------------------------- 6. the command line


def test_build_writes_an_animated_face_glb(built: Built) -> None:
    _check_valid(built.default)
    assert is_model_glb(built.default)
    doc = _json(built.default.read_bytes())
    assert doc["scenes"][0]["extras"]["facesdk"]["targets"][:52] == list(ARKIT_52)
    assert [a["name"] for a in doc["animations"]] == list(EMOTIONS)
    assert "face.glb: the textured face model" in built.default_stdout


def test_build_for_phones_is_lighter(built: Built) -> None:
    _check_valid(built.phone)
    info = {
        d: _json(p.read_bytes())["scenes"][0]["extras"]["facesdk"]
        for d, p in (("default", built.default), ("phone", built.phone))
    }
    size = {d: p.stat().st_size for d, p in (("default", built.default), ("phone", built.phone))}
    cost = {
        d: morph_texture_bytes(p.read_bytes()).total
        for d, p in (("default", built.default), ("phone", built.phone))
    }
    print(
        f"--detail phone: {info['phone']['skin_vertices']} skin vertices "
        f"({info['default']['skin_vertices']} default), {size['phone'] / MB:.2f} MB "
        f"({size['default'] / MB:.2f}), morph textures {cost['phone'] / MB:.1f} MB "
        f"({cost['default'] / MB:.1f})"
    )
    assert info["phone"]["skin_vertices"] < 0.6 * info["default"]["skin_vertices"]
    assert size["phone"] < size["default"]
    assert cost["phone"] < cost["default"]
    assert info["phone"]["targets"] == info["default"]["targets"]


@pytest.fixture(scope="module")
def user_file(folder: Path) -> Path:
    """A user's shape (the nose tip up 3 mm), a recipe using it and a clip of it."""
    path = folder / "user.json"
    doc = {
        "version": 1,
        "shapes": {
            "noseTipUp": {
                "description": "The nose tip rises 3 mm.",
                "movers": [
                    {
                        "move": [0, 3, 0],
                        "region": {"centre": "nose_tip", "radii": [30, 30, 30], "core": 0.5},
                    }
                ],
            }
        },
        "recipes": {"sniff": {"weights": {"noseTipUp": 1.0, "noseSneerLeft": 0.3}}},
        "clips": {"sniffing": {"duration": 1.0, "tracks": {"sniff": [[0, 0], [0.4, 1], [1.0, 0]]}}},
    }
    path.write_text(json.dumps(doc))
    return path


def test_build_with_user_expressions_and_without(
    folder: Path, marks_doc: dict[str, Any], user_file: Path
) -> None:
    marks = folder / "plain-marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("build", marks, "-o", folder / "user", "--expressions", user_file)
    assert out.returncode == 0, out.stderr
    path = folder / "user" / "face.glb"
    data = path.read_bytes()
    doc = _json(data)
    names = doc["meshes"][0]["extras"]["targetNames"]
    assert names[52] == "noseTipUp" and names[-1] == "sniff" and len(names) == 76
    assert [a["name"] for a in doc["animations"]] == [*EMOTIONS, "sniffing"]
    # Untextured (the marks name no photos), the skin keeps its UVs (docs/FORMATS.md),
    # which no texture reads: the validator's one other info.
    uvs = tuple(
        ("UNUSED_OBJECT", f"/meshes/{i}/primitives/0/attributes/TEXCOORD_0") for i in (0, 1)
    )
    assert [m["name"] for m in doc["meshes"][:2]] == ["face", "head"] and "images" not in doc
    _check_valid(path, extra=uvs)
    # The user's shape moves the nose tip up by 3 mm at 63 mm IPD, scaled to this face.
    glb = Glb.write(path.with_suffix(".read.glb"), data)
    marks_ = {n: np.asarray(v) for n, v in glb.extras["landmarks"].items()}
    ipd = float(np.linalg.norm(marks_["left_pupil"] - marks_["right_pupil"]))
    tip = int(np.argmin(np.linalg.norm(glb.positions("face") - marks_["nose_tip"], axis=1)))
    d = glb.delta("face", names.index("noseTipUp"))[tip]
    print(f"user shape noseTipUp at the nose tip: {np.round(d * 1e3, 3)} mm (IPD {ipd * 1e3:.1f})")
    np.testing.assert_allclose(d, [0, 3e-3 * ipd / 0.063, 0], atol=0.3e-3)
    # Its clip as a clip GLB, with the user's file.
    sniff = folder / "sniffing.glb"
    out = run("clip", path, "--expression", "sniffing", "--expressions", user_file, "-o", sniff)
    assert out.returncode == 0, out.stderr
    assert _json(sniff.read_bytes())["meshes"][0]["extras"]["targetNames"] == ["sniff"]
    _check_valid(sniff, extra=uvs)
    # --no-expressions: a still face.glb.
    out = run("build", marks, "-o", folder / "still", "--no-expressions")
    assert out.returncode == 0, out.stderr
    still = folder / "still" / "face.glb"
    doc = _json(still.read_bytes())
    assert "animations" not in doc
    assert not any("targets" in p for m in doc["meshes"] for p in m["primitives"])
    assert not any((m.get("extras") or {}).get("targetNames") for m in doc["meshes"])
    assert f"{still}: " in out.stdout and "no morph targets" in out.stdout
    assert not is_model_glb(still)
    assert validate(still)["issues"]["numErrors"] == 0


def test_clip_writes_a_small_clean_glb(built: Built, folder: Path) -> None:
    output = folder / "cli" / "new" / "joy.glb"  # missing folders are made, as build does
    out = run("clip", built.default, "--expression", "joy", "-o", output)
    assert out.returncode == 0, out.stderr
    data = output.read_bytes()
    line = out.stdout.strip()
    assert "\n" not in line and out.stderr == ""
    assert line.startswith(f"{output}: ")
    _says_size_and_cost(line, data)
    assert len(data) <= 300 * KB
    _check_valid(output)
    assert _json(data)["meshes"][0]["extras"]["targetNames"] == ["joy", "blink"]


def test_clip_refuses_with_one_line(built: Built, folder: Path) -> None:
    target = folder / "refused.glb"
    line = one_line_error(
        run("clip", built.default, "--expression", "happiness", "-o", target), "'happiness'"
    )
    assert "joy, sadness, anger, fear, disgust, surprise" in line
    generic = folder / "generic.glb"
    assert run("head", "export", generic).returncode == 0
    one_line_error(
        run("clip", generic, "--expression", "joy", "-o", target), generic, "no facesdk model"
    )
    one_line_error(
        run("clip", folder / "absent.glb", "--expression", "joy", "-o", target),
        folder / "absent.glb",
        "no such file",
    )
    one_line_error(
        run("clip", built.marks, "--expression", "joy", "-o", target),
        built.marks,
        "not a readable GLB",
    )
    a_file = folder / "a_file"
    a_file.write_text("not a folder")
    one_line_error(
        run("clip", built.default, "--expression", "joy", "-o", a_file / "joy.glb"),
        f"{a_file}: is a file, not a folder",
    )
    one_line_error(
        run("clip", built.default, "--expression", "joy", "-o", folder),
        f"{folder}: is a folder",
    )
    assert not target.exists() and not (a_file / "joy.glb").exists()
    assert not list(folder.glob(".*facesdk*")) and not list(folder.glob("*.tmp"))


def test_expressions_lists_shapes_recipes_and_clips(folder: Path, user_file: Path) -> None:
    out = run("expressions")
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "52 basis shapes (ARKit blend shapes" in text
    assert "22 recipes" in text and "6 clips:" in text
    listed = re.findall(r"^  (\w+)  ", text, flags=re.MULTILINE)
    assert listed == [*ARKIT_52, *default_library().recipes, *EMOTIONS]
    assert sorted(default_library().recipes) == sorted([*EMOTIONS, "blink", *VISEMES])
    assert re.search(r"^  joy  2 s, tracks joy, blink: ", text, flags=re.MULTILINE)
    out = run("expressions", "--expressions", user_file)
    assert out.returncode == 0, out.stderr
    assert "53 basis shapes" in out.stdout and "23 recipes" in out.stdout
    assert "7 clips:" in out.stdout and "  sniffing  1 s, tracks sniff" in out.stdout
