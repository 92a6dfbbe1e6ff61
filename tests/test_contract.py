"""The error contract, pinned: whatever a caller passes to a public function, only a
:class:`facesdk.FaceSdkError` (or a normal result) comes out: never a ``ValueError``,
``TypeError``, ``ZeroDivisionError``, ``OverflowError``, ``IndexError``, a native
``PanicException`` or a crash across the Rust boundary.

Each public function is called with valid arguments of which Hypothesis replaces one or
more by malformed values: wrong types, wrong shapes and dtypes, NaN and infinity,
empty arrays, out-of-range indices, huge and negative numbers.
"""

from __future__ import annotations

import atexit
import dataclasses
import functools
import math
import shutil
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import facesdk
from facesdk import FaceSdkError
from facesdk.synthetic import synthetic_subject

from .helpers import hypothesis_examples

# ------------------------------------------------------------------ malformed values

_DTYPES = [np.float32, np.float64, np.int64, np.int32, np.uint8, np.uint32, np.bool_, np.complex64]


def _arrays() -> st.SearchStrategy[np.ndarray]:
    return st.sampled_from(_DTYPES).flatmap(
        lambda dt: hnp.arrays(
            dt,
            hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=6),
            elements=hnp.from_dtype(np.dtype(dt), allow_nan=True, allow_infinity=True)
            if np.dtype(dt).kind in "fc"
            else None,
        )
    )


def _rows(cols: int) -> st.SearchStrategy[np.ndarray]:
    """(n, cols) arrays of awkward numbers: NaN, inf, huge, negative, or none at all."""
    awkward = [0.0, 1.0, -1.0, 1e39, -1e300, math.nan, math.inf, 7.5]
    return st.sampled_from([np.float64, np.int64]).flatmap(
        lambda dt: hnp.arrays(
            dt,
            st.tuples(st.integers(0, 8), st.just(cols)),
            elements=st.sampled_from(awkward)
            if np.dtype(dt).kind == "f"
            else st.integers(-(2**40), 2**40),
        )
    )


def _indices(n_max: int) -> st.SearchStrategy[np.ndarray]:
    """(m, 3) index arrays, in range, out of range and negative."""
    return st.sampled_from([np.int64, np.uint32, np.int32]).flatmap(
        lambda dt: hnp.arrays(
            dt,
            st.tuples(st.integers(0, 6), st.just(3)),
            elements=st.integers(0 if np.dtype(dt).kind == "u" else -3, n_max + 3),
        )
    )


MALFORMED: st.SearchStrategy[Any] = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e999, -1e999, float("nan"), 2**64, "", "x", b"\x00", (), [], {}]),
    st.text(max_size=6),
    st.binary(max_size=12),
    st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=2)), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=3),
    _arrays(),
    _rows(2),
    _rows(3),
    _indices(10),
    st.just(object()),
    st.just(np.array([1, "a"], dtype=object)),
)


def _outcome(call: Callable[[], Any]) -> None:
    """Runs ``call``; anything but success or a FaceSdkError fails the test."""
    try:
        call()
    except FaceSdkError as exc:
        assert str(exc).strip(), f"{type(exc).__name__} without a message"
    except BaseException as exc:
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        pytest.fail(f"{type(exc).__name__} escaped: {exc!r}")


def _mutated(base: Mapping[str, Any], data: st.DataObject) -> dict[str, Any]:
    """``base`` with one or more arguments replaced by malformed values."""
    names = data.draw(st.lists(st.sampled_from(sorted(base)), min_size=1, max_size=3, unique=True))
    args = dict(base)
    for name in names:
        args[name] = data.draw(MALFORMED, label=name)
    return args


def _check(
    fn: Callable[..., Any], positional: list[str], base: Mapping[str, Any], data: Any
) -> None:
    args = _mutated(base, data)
    pos = [args.pop(name) for name in positional]
    _outcome(lambda: fn(*pos, **args))


SLOW = settings(
    **hypothesis_examples(25),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FAST = settings(
    **hypothesis_examples(120),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# ------------------------------------------------------------------ valid inputs


@functools.cache
def _sphere() -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=1, radius=0.1)
    return np.asarray(s.vertices, np.float32), np.asarray(s.faces, np.uint32)


@functools.cache
def _rig() -> tuple[np.ndarray, np.ndarray, np.ndarray, facesdk.Attachment]:
    control, faces = _sphere()
    geometry = (1.05 * control).astype(np.float32)
    return geometry, control, faces, facesdk.attach(geometry, control, faces)


@functools.cache
def _subject() -> Any:
    return synthetic_subject(3, image_size=(600, 800))


@functools.cache
def _reconstruction() -> facesdk.Reconstruction:
    return facesdk.reconstruct(_subject().marks)


@functools.cache
def _model() -> facesdk.FaceModel:
    return facesdk.adapt(_reconstruction())


def _camera() -> facesdk.Camera:
    return facesdk.Camera.look_at([0, 0, 0.6], [0, 0, 0], focal_px=200.0, width=48, height=64)


# ------------------------------------------------------------------ the public functions


@FAST
@given(st.data())
def test_attach(data: st.DataObject) -> None:
    geometry, control, faces, _ = _rig()
    base = {"geometry_vertices": geometry, "control_vertices": control, "control_faces": faces}
    _check(facesdk.attach, list(base), base, data)


@FAST
@given(st.data())
def test_deform(data: st.DataObject) -> None:
    _, control, _, att = _rig()
    base = {
        "attachment": att,
        "control_vertices": control,
        "threads": None,
        "out": np.zeros((len(att), 3), np.float32),
    }
    _check(facesdk.deform, ["attachment", "control_vertices"], base, data)


@FAST
@given(st.data())
def test_an_attachment_with_malformed_fields(data: st.DataObject) -> None:
    _, control, _, att = _rig()
    fields = {f.name: getattr(att, f.name) for f in dataclasses.fields(att)}
    args = _mutated(fields, data)
    _outcome(lambda: facesdk.deform(facesdk.Attachment(**args), control))


@FAST
@given(st.data())
def test_global_adaptation(data: st.DataObject) -> None:
    points = _reconstruction().points
    base = {"generic": points * 1.1, "person": points}
    _check(facesdk.global_adaptation, ["generic", "person"], base, data)


@SLOW
@given(st.data())
def test_local_adaptation(data: st.DataObject) -> None:
    geometry, control, faces, att = _rig()
    base = {
        "attachment": att,
        "control_vertices": control,
        "landmark_nodes": faces[:4].astype(np.int64),
        "landmark_weights": np.full((4, 3), 1 / 3),
        "targets": geometry[faces[:4]].mean(axis=1) * 1.02,
        "smoothness": 1e-3,
        "tolerance_m": 1e-5,
        "max_iterations": 3,
    }
    positional = ["attachment", "control_vertices", "landmark_nodes", "landmark_weights"]
    _check(facesdk.local_adaptation, [*positional, "targets"], base, data)


@SLOW
@given(st.data())
def test_adapt(data: st.DataObject) -> None:
    base = {"reconstruction": _reconstruction(), "detail": "default"}
    _check(facesdk.adapt, ["reconstruction"], base, data)


@FAST
@given(st.data())
def test_reconstruct(data: st.DataObject) -> None:
    base = {"marks": _subject().marks, "refine": True, "ipd_mm": 63.0, "options": None}
    _check(facesdk.reconstruct, ["marks"], base, data)


@FAST
@given(st.data())
def test_reconstruct_with_malformed_marks(data: st.DataObject) -> None:
    doc = _subject().marks
    image = data.draw(st.integers(0, len(doc["images"]) - 1))
    images = [dict(im) for im in doc["images"]]
    entry = dict(images[image])
    key = data.draw(st.sampled_from(["view", "width", "height", "focal_px", "marks", "file"]))
    entry[key] = data.draw(MALFORMED)
    if data.draw(st.booleans()) and isinstance(doc["images"][image].get("marks"), dict):
        marks = dict(doc["images"][image]["marks"])
        name = data.draw(st.sampled_from(sorted(marks)))
        marks[name] = data.draw(MALFORMED)
        entry["marks"] = marks
    images[image] = entry
    broken = {**doc, "images": images}
    top = data.draw(st.sampled_from(["version", "ipd_mm", "subject", None]))
    if top is not None:
        broken[top] = data.draw(MALFORMED)
    _outcome(lambda: facesdk.reconstruct(broken))


@FAST
@given(st.data())
def test_render_mesh(data: st.DataObject) -> None:
    vertices, faces = _sphere()
    base = {
        "positions": vertices,
        "triangles": faces,
        "camera": _camera(),
        "size": (24, 32),
        "normals": vertices * 10,
        "uvs": vertices[:, :2] + 0.5,
        "texture": np.zeros((4, 4, 3), np.uint8),
        "color": (0.5, 0.5, 0.5),
        "specular": 0.1,
        "supersample": 2,
        "ambient": 0.2,
        "lights": [((0.0, 0.0, 1.0), 0.8)],
        "cull_back_faces": True,
    }
    _check(facesdk.render_mesh, ["positions", "triangles", "camera"], base, data)


@FAST
@given(st.data())
def test_render_mesh_with_a_malformed_camera(data: st.DataObject) -> None:
    vertices, faces = _sphere()
    cam = _camera()
    fields = {f.name: getattr(cam, f.name) for f in dataclasses.fields(cam)}
    broken = facesdk.Camera(**_mutated(fields, data))
    _outcome(lambda: facesdk.render_mesh(vertices, faces, broken))


@SLOW
@given(st.data())
def test_render(data: st.DataObject) -> None:
    base = {
        "model": _model(),
        "camera": _camera(),
        "size": (24, 32),
        "weights": None,
        "lit": False,
        "supersample": 1,
        "ambient": None,
        "lights": None,
        "specular": None,
    }
    _check(facesdk.render, ["model", "camera"], base, data)


@FAST
@given(st.data())
def test_look_at(data: st.DataObject) -> None:
    base = {
        "eye": [0.0, 0.0, 0.6],
        "target": [0.0, 0.0, 0.0],
        "focal_px": 200.0,
        "width": 48,
        "height": 64,
    }
    _check(facesdk.Camera.look_at, ["eye", "target"], base, data)


@SLOW
@given(st.data())
def test_build_texture(data: st.DataObject) -> None:
    rec = _reconstruction()
    views = [dataclasses.replace(v, width=v.width // 8, height=v.height // 8) for v in rec.views]
    views = [dataclasses.replace(v, focal_px=v.focal_px / 8) for v in views]
    photos = {v.view: np.full((v.height, v.width, 3), 128, np.uint8) for v in views[:2]}
    base = {
        "model": _model(),
        "views": views,
        "photos": photos,
        "size": 64,
        "gain_compensation": True,
        "multiband": True,
        "view_angle": True,
        "low_band_texels": 32,
        "blend_rings": 1,
    }
    _check(facesdk.build_texture, ["model", "views", "photos"], base, data)


_PNG = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010802000000907753de0000000c4944415408d763"
    "f8ffff3f0005fe02fedccc59e70000000049454e44ae426082"
)


@FAST
@given(st.data())
def test_glb_bytes(data: st.DataObject) -> None:
    vertices, faces = _sphere()
    n = len(vertices)
    image = {"data": _PNG, "fallback": None, "name": "texture"}
    material = {
        "name": "skin",
        "color": (0.5, 0.5, 0.5, 1.0),
        "texture": facesdk.GltfImage(**_mutated(image, data)) if data.draw(st.booleans()) else None,
        "roughness": 0.8,
    }
    target = {"positions": np.zeros((n, 3)), "normals": vertices * 0.1}
    primitive = {
        "positions": vertices,
        "triangles": faces,
        "normals": vertices * 10,
        "uvs": vertices[:, :2] + 0.5,
        "material": facesdk.GltfMaterial(**_mutated(material, data)),
        "targets": [facesdk.GltfTarget(**_mutated(target, data))],
    }
    mesh = {
        "name": "m",
        "primitives": [facesdk.GltfPrimitive(**_mutated(primitive, data))],
        "target_names": ["t"],
        "extras": {"k": 1},
    }
    broken = facesdk.GltfMesh(**_mutated(mesh, data))
    options = {"quantize": True, "meshopt": True, "sparse": True}
    scene = {
        "animations": [facesdk.GltfAnimation("a", [0.0, 1.0], [[0.0], [1.0]])],
        "arrays": {"control": vertices, "faces": faces, "flags": np.zeros(n, np.uint8)},
        "extras": {"facesdk": {"version": 1}},
        "options": facesdk.GlbOptions(**_mutated(options, data))
        if data.draw(st.booleans())
        else data.draw(MALFORMED),
    }
    kwargs = _mutated(scene, data)
    _outcome(lambda: facesdk.glb_bytes([broken], **kwargs))


@FAST
@given(MALFORMED)
def test_glb_bytes_with_malformed_meshes(meshes: Any) -> None:
    _outcome(lambda: facesdk.glb_bytes(meshes))


@FAST
@given(st.data())
def test_glb_bytes_with_malformed_arrays(data: st.DataObject) -> None:
    vertices, faces = _sphere()
    mesh = facesdk.GltfMesh("m", [facesdk.GltfPrimitive(vertices, faces)])
    arrays = data.draw(st.dictionaries(st.text(max_size=3), MALFORMED, max_size=3))
    _outcome(lambda: facesdk.glb_bytes([mesh], arrays=arrays))


@FAST
@given(MALFORMED)
def test_decompress_glb(data: Any) -> None:
    _outcome(lambda: facesdk.decompress_glb(data))


@FAST
@given(st.data())
def test_a_morph_animation_with_malformed_keys(data: st.DataObject) -> None:
    vertices, faces = _sphere()
    anim = _mutated(
        {"name": "a", "times": [0.0, 1.0], "weights": [[0.0], [1.0]], "interpolation": "STEP"},
        data,
    )
    mesh = facesdk.GltfMesh(
        "m",
        [
            facesdk.GltfPrimitive(
                vertices, faces, targets=[facesdk.GltfTarget(np.zeros_like(vertices))]
            )
        ],
        target_names=["t"],
    )
    _outcome(lambda: facesdk.glb_bytes([mesh], animations=[facesdk.GltfAnimation(**anim)]))


@functools.cache
def _photo_folder() -> str:
    """A folder holding one small photo (removed when the tests end)."""
    from facesdk._io import encode_image

    folder = tempfile.mkdtemp(prefix="facesdk-contract-")
    atexit.register(shutil.rmtree, folder, True)
    Path(folder, "front.jpg").write_bytes(encode_image(np.full((32, 24, 3), 128, np.uint8), "jpeg"))
    return folder


@FAST
@given(st.data())
def test_the_marking_tools_help_with_malformed_marks(data: st.DataObject) -> None:
    from facesdk.web.assist import advise

    doc = _subject().marks
    images = [dict(im) for im in doc["images"]]
    image = data.draw(st.integers(0, len(images) - 1))
    key = data.draw(st.sampled_from(["view", "width", "height", "marks", "hidden", "file"]))
    images[image][key] = data.draw(MALFORMED)
    if data.draw(st.booleans()):  # work in progress: some photos without marks
        for im in images[: data.draw(st.integers(0, len(images)))]:
            im["marks"] = {}
    _outcome(lambda: advise({**doc, "images": images}, "."))


@FAST
@given(st.data())
def test_the_web_server(data: st.DataObject) -> None:
    from facesdk.web import Server

    key = data.draw(st.sampled_from(["photos", "model", "out_dir", "port"]))
    args: dict[str, Any] = {"photos": _photo_folder(), key: data.draw(MALFORMED)}

    def start() -> None:
        Server(**args).stop()

    _outcome(start)


@FAST
@given(MALFORMED)
def test_load_marks(source: Any) -> None:
    _outcome(lambda: facesdk.load_marks(source))


@FAST
@given(MALFORMED)
def test_readers_of_paths(value: Any) -> None:
    for reader in (
        facesdk.load_photo,
        facesdk.read_photo_info,
        facesdk.load_reconstruction,
        facesdk.import_csv,
        facesdk.import_labelme,
    ):
        _outcome(functools.partial(reader, value))


@pytest.mark.parametrize(
    "content",
    [b"", b"\x00" * 64, b"\xff\xd8\xff\xe0" + b"\x00" * 32, b"\x89PNG\r\n\x1a\n", b"{}", b"[1,2]"],
)
def test_readers_of_damaged_files(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "damaged.jpg"
    path.write_bytes(content)
    for reader in (
        facesdk.load_photo,
        facesdk.read_photo_info,
        facesdk.load_reconstruction,
        facesdk.load_marks,
        facesdk.import_csv,
    ):
        _outcome(functools.partial(reader, path))
    _outcome(lambda: facesdk.import_labelme([path]))


_BATCH_JOB: dict[str, Any] = {
    "id": "j",
    "build": {"marks": "/nowhere/marks.json", "detail": "phone"},
    "pack": {"clips": ["joy"], "platforms": ["gif"]},
}


@FAST
@given(st.data())
def test_batch_jobs_never_raise(data: st.DataObject) -> None:
    """A malformed job is a failed result with a message, never an exception."""
    from facesdk import batch

    job: Any = {k: dict(v) if isinstance(v, dict) else v for k, v in _BATCH_JOB.items()}
    section = data.draw(st.sampled_from(["top", "build", "pack", "whole"]))
    if section == "whole":
        job = data.draw(MALFORMED)
    elif section == "top":
        job[data.draw(st.sampled_from(["id", "version", "build", "pack", "model"]))] = data.draw(
            MALFORMED
        )
    else:
        keys = ["marks", "texture_size", "detail", "outlines", "ipd_mm"]
        if section == "pack":
            keys = ["clips", "clip", "all", "platforms", "pack_name", "model"]
        job[section][data.draw(st.sampled_from(keys))] = data.draw(MALFORMED)
    out = tempfile.mkdtemp(prefix="facesdk-contract-")
    atexit.register(shutil.rmtree, out, True)
    [result] = list(batch.run([job], out, engine="serial"))
    assert result.status == "failed" and result.error.strip() and "\n" not in result.error


@FAST
@given(st.data())
def test_batch_run_arguments(data: st.DataObject) -> None:
    from facesdk import batch

    key = data.draw(st.sampled_from(["jobs", "out", "engine", "workers", "retries", "address"]))
    out = tempfile.mkdtemp(prefix="facesdk-contract-")
    atexit.register(shutil.rmtree, out, True)
    args: dict[str, Any] = {"jobs": [_BATCH_JOB], "out": out, "engine": "serial"}
    args[key] = data.draw(MALFORMED)
    _outcome(lambda: list(batch.run(**args)))
