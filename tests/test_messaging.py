"""The messaging SDK (``facesdk.messaging``, ``facesdk pack``): every expression of a
face packaged for every platform, each file opened by independent readers (Pillow for
WebP, APNG, GIF and PNG; PyAV for WebM) and held against its platform's rules; the
manifest and WhatsApp's ``contents.json`` against the files; the error contract.

Faces: the sample's photographed subject (built here at 256², written as face.glb and
read back), and a model built from photos of the real head scan in ../shared/assets
(skipped when the scan is absent).
"""

from __future__ import annotations

import hashlib
import importlib
import io
import itertools
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pygltflib
import pytest
from numpy.typing import NDArray
from PIL import Image, ImageSequence

import facesdk
from facesdk import FaceModel, PackagingError
from facesdk.expressions import default_library
from facesdk.messaging import PLATFORMS, Package, PackageFile, package
from facesdk.messaging.frames import FrameStyle, frame_camera, render_clip
from facesdk.messaging.rules import Rule
from facesdk.render import project
from facesdk.sample import photographed_subject

from . import scan as scan_module
from .test_messaging_encode import read_webm

EXPRESSIONS = list(default_library().clips)
ALL = ["whatsapp", "telegram", "imessage", "signal", "discord", "gif", "glb"]


def _sample_model() -> FaceModel:
    sample = photographed_subject(5)
    rec = facesdk.reconstruct(sample.subject.marks)
    m = facesdk.adapt(rec)
    texture = facesdk.build_texture(m, rec.views, sample.photos, size=256)
    return m.with_texture(texture).with_expressions()


@pytest.fixture(scope="module")
def face_glb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample's face.glb, as ``facesdk build`` writes it."""
    path = tmp_path_factory.mktemp("messaging") / "face.glb"
    _sample_model().write_glb(path)
    return path


@pytest.fixture(scope="module")
def pack(face_glb: Path) -> Package:
    """Every expression for every platform: a whole sticker pack."""
    return package(face_glb, EXPRESSIONS, ALL)


def _rule(f: PackageFile) -> Rule:
    matches = [r for r in PLATFORMS[f.platform] if (r.role, r.format) == (f.role, f.format)]
    assert len(matches) == 1, (f.platform, f.role, f.format)
    return matches[0]


def _pil_frames(data: bytes) -> tuple[Image.Image, list[NDArray[np.uint8]], list[int]]:
    image = Image.open(io.BytesIO(data))
    frames, durations = [], []
    for frame in ImageSequence.Iterator(image):
        frames.append(np.asarray(frame.convert("RGBA")))  # loads the frame and its info
        durations.append(round(float(frame.info.get("duration", 0))))
    return image, frames, durations


def _moves_and_loops(frames: list[NDArray[np.uint8]]) -> None:
    """The animation moves, and it loops cleanly: the step from its last frame back to
    its first is no bigger than the steps between its frames."""
    f = [x.astype(np.float64) for x in frames]
    change = [float(np.abs(x - f[0]).mean()) for x in f]
    assert max(change) > 1.0, f"the animation hardly moves: {max(change):.2f}"
    steps = [float(np.abs(b - a).mean()) for a, b in itertools.pairwise(f)]
    jump = float(np.abs(f[0] - f[-1]).mean())
    assert jump <= 1.25 * max(steps), f"the loop jumps: {jump:.2f}, steps up to {max(steps):.2f}"


def _check_file(f: PackageFile) -> None:
    rule = _rule(f)
    where = f.name
    assert len(f.data) <= rule.max_bytes, (where, len(f.data), rule.max_bytes)
    assert hashlib.sha256(f.data).hexdigest() == f.sha256
    assert f.mime == rule.mime
    if rule.format == "glb":
        gltf = pygltflib.GLTF2.load_from_bytes(f.data)
        assert [a.name for a in gltf.animations] == [f.clip]
        assert any(p.targets for m in gltf.meshes for p in m.primitives)
        return
    if rule.format == "webm":
        read = read_webm(f.data)
        x = read.extra
        assert x["container"] == "matroska,webm" and x["codec"] in ("vp9", "libvpx-vp9"), x
        assert x["videos"] == 1 and x["audios"] == 0, "a sticker has no sound"
        assert x["alpha_mode"] == "1" and x["pixel_formats"] == {"yuva420p"}, x
        assert read.size == (f.width, f.height)
        assert max(f.width, f.height) == 512 and min(f.width, f.height) <= 512
        assert rule.max_fps is not None and x["rate"] <= rule.max_fps + 1e-6, (where, x)
        assert rule.max_duration_ms is not None
        assert sum(read.durations) <= rule.max_duration_ms, (where, read.durations)
        assert len(read.frames) == f.frames
        # Alpha: the corners are transparent, the face opaque.
        alpha = read.frames[len(read.frames) // 2][..., 3]
        assert alpha[:8, :8].max() < 20 and alpha[f.height // 2, f.width // 2] > 235, where
        _moves_and_loops(read.frames)
        return
    image, frames, durations = _pil_frames(f.data)
    fmt = {"webp": "WEBP", "apng": "PNG", "png": "PNG", "gif": "GIF"}[rule.format]
    assert image.format == fmt, where
    assert image.size == (rule.width, rule.height) == (f.width, f.height), where
    assert len(frames) == f.frames, where
    for frame in frames:
        a = frame[..., 3]
        # (WhatsApp's first frame keeps its full canvas by two corner pixels of alpha
        # 1/255: invisible.)
        assert a[:4, :4].max() <= 1, f"{where}: the background is not transparent"
        assert a[rule.height // 2, rule.width // 2] == 255, f"{where}: the face is not opaque"
    if not rule.animated:
        assert len(frames) == 1
        return
    assert getattr(image, "is_animated", False), where
    if rule.loop:
        assert image.info.get("loop") == 0, f"{where}: does not loop forever"
    if rule.min_frame_ms is not None:
        assert min(durations) >= rule.min_frame_ms, where
    if rule.max_duration_ms is not None:
        assert sum(durations) <= rule.max_duration_ms, where
    assert sum(durations) == f.duration_ms, where
    if rule.max_fps is not None:
        assert len(frames) / (sum(durations) / 1000) <= rule.max_fps + 1e-6
    _moves_and_loops(frames)


def test_every_file_of_every_expression_meets_its_platforms_rules(pack: Package) -> None:
    assert set(pack.clips) == set(EXPRESSIONS)
    kinds = {(f.platform, f.role, f.format) for f in pack.files}
    for platform in ALL:
        for rule in PLATFORMS[platform]:
            assert (platform, rule.role, rule.format) in kinds, rule
    for f in pack.files:
        if f.role == "pack":
            continue
        _check_file(f)
    # One sticker of each kind per expression; one tray icon per pack.
    for platform in ALL:
        for rule in PLATFORMS[platform]:
            kind = (platform, rule.role, rule.format)
            n = sum(1 for f in pack.files if (f.platform, f.role, f.format) == kind)
            assert n == (1 if rule.role == "tray" else len(EXPRESSIONS)), kind


def test_the_mouth_and_the_eyes_move(pack: Package, face_glb: Path) -> None:
    """Every expression's WhatsApp sticker, against the neutral face rendered with the
    same camera path: it differs around the mouth and the eyes (the blink), and hardly
    on the crown of the head, where no expression reaches."""
    model = facesdk.load_model(face_glb)
    lm = model.landmarks

    def box(points: list[str], pad: float, cam: Any) -> tuple[slice, slice]:
        uv, _ = project(np.array([lm[p] for p in points]), cam)
        lo, hi = uv.min(0) - pad, uv.max(0) + pad
        return slice(int(lo[1]), int(hi[1])), slice(int(lo[0]), int(hi[0]))

    for clip in EXPRESSIONS:
        f = pack.file(f"whatsapp/{clip}.webp")
        _, frames, durations = _pil_frames(f.data)
        times = [int(t) for t in np.cumsum([0, *durations[:-1]])]
        neutral = render_clip(model, {}, times, f.duration_ms, 512).rgba
        cam = frame_camera(model, 0, f.duration_ms, 512)
        mouth = box(["left_lip_corner", "right_lip_corner", "lip_center"], 14, cam)
        eyes = box(["left_pupil", "right_pupil"], 12, cam)
        (brow,), _ = project(np.array([lm["left_eyebrow_inner"]]), cam)
        crown = (slice(int(brow[1]) - 110, int(brow[1]) - 60), slice(206, 306))

        def change(
            region: tuple[slice, slice], frames: Any = frames, neutral: Any = neutral
        ) -> float:
            return max(
                float(np.abs(a[region][..., :3].astype(float) - b[region][..., :3]).mean())
                for a, b in zip(frames, neutral, strict=True)
            )

        still = change(crown)
        assert still < 4.0, (clip, still)
        assert change(mouth) > 2.0 * still + 1.0, (clip, change(mouth), still)
        assert change(eyes) > 2.0 * still + 1.0, (clip, change(eyes), still)


def test_the_manifest_and_the_pack_describe_the_files(pack: Package, tmp_path: Path) -> None:
    out = pack.write(tmp_path / "pack")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["version"] == 1
    listed = {e["name"]: e for e in manifest["files"]}
    on_disk = {
        str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and p.name != "manifest.json"
    }
    assert set(listed) == on_disk
    keys = {"platform", "name", "mime", "bytes", "sha256", "width", "height", "frames"}
    keys |= {"fps", "duration_ms", "settings"}
    for name, e in listed.items():
        assert keys <= set(e), name
        data = (out / name).read_bytes()
        assert e["bytes"] == len(data) and e["sha256"] == hashlib.sha256(data).hexdigest()
    contents = json.loads((out / "whatsapp" / "contents.json").read_text())
    (sp,) = contents["sticker_packs"]
    for key in ("identifier", "name", "publisher", "tray_image_file", "stickers"):
        assert sp[key], key
    assert sp["animated_sticker_pack"] is True
    assert (out / "whatsapp" / sp["tray_image_file"]).is_file()
    with Image.open(out / "whatsapp" / sp["tray_image_file"]) as tray:
        assert tray.format == "PNG" and tray.size == (96, 96)
    assert 3 <= len(sp["stickers"]) <= 30
    for s in sp["stickers"]:
        assert (out / "whatsapp" / s["image_file"]).is_file()
        assert 1 <= len(s["emojis"]) <= 3
    # Telegram's InputSticker needs the emoji: the manifest carries them.
    for e in manifest["files"]:
        if e["platform"] == "telegram":
            assert 1 <= len(e["emoji"]) <= 20


def test_the_face_is_framed_the_same_way_in_every_clip(face_glb: Path) -> None:
    """The landmarks land on the same pixels in every clip's first frame (the framing
    comes from them, not from the pose), and inside the frame with a margin."""
    model = facesdk.load_model(face_glb)
    points = model.landmark_points()
    seen = []
    for clip in default_library().clips.values():
        cam = frame_camera(model, 0, round(clip.duration * 1000), 512)
        uv, _ = project(points, cam)
        seen.append(uv)
    for uv in seen[1:]:
        np.testing.assert_allclose(uv, seen[0], atol=1e-6)
    assert seen[0].min() > 0.15 * 512 and seen[0].max() < 0.85 * 512


def test_the_same_input_gives_the_same_bytes_from_threads(face_glb: Path) -> None:
    data = face_glb.read_bytes()

    def one(_: int) -> dict[str, str]:
        p = package(data, "surprise", ["telegram", "signal"])
        return {f.name: f.sha256 for f in p.files}

    with ThreadPoolExecutor(2) as pool:
        a, b = pool.map(one, range(2))
    assert a == b and len(a) == 3


def test_a_single_sticker_has_no_pack_and_says_why(face_glb: Path) -> None:
    p = package(face_glb, "joy", "whatsapp")
    assert {f.role for f in p.files} == {"sticker", "static", "tray"}
    assert any("3 to 30" in n for n in p.notes)


def test_a_clip_definition_is_packaged(face_glb: Path) -> None:
    wink = {
        "name": "wink",
        "duration": 1.2,
        "emoji": ["😉"],
        "tracks": {"eyeBlinkLeft": [[0.0, 0.0], [0.5, 1.0], [0.7, 1.0], [1.2, 0.0]]},
    }
    p = package(face_glb, wink, ["discord"])
    (f,) = p.files
    assert f.name == "discord/wink.png" and f.clip == "wink" and f.emoji == ("😉",)
    _check_file(f)


@pytest.mark.parametrize(
    ("clip", "platforms", "says"),
    [
        ("joy", ["whatsap"], "whatsapp"),
        ("jyo", ["telegram"], "joy"),
        ("joy", [], "none given"),
        ({"name": "x", "duration": 1.0}, ["gif"], "tracks"),
    ],
)
def test_bad_requests_are_one_clear_line(
    face_glb: Path, clip: Any, platforms: list[str], says: str
) -> None:
    with pytest.raises(PackagingError) as err:
        package(face_glb, clip, platforms)
    message = str(err.value)
    assert says in message and "\n" not in message


def test_files_facesdk_did_not_write_are_refused(face_glb: Path, tmp_path: Path) -> None:
    data = face_glb.read_bytes()
    cut = tmp_path / "cut.glb"
    cut.write_bytes(data[: len(data) // 2])
    import trimesh

    other = tmp_path / "box.glb"
    trimesh.creation.box().export(other)
    for bad in (cut, other, tmp_path / "missing.glb", b"not a glb"):
        with pytest.raises(PackagingError) as err:
            package(bad, "joy", ["glb"])
        assert "\n" not in str(err.value)
        if isinstance(bad, Path):
            assert str(bad) in str(err.value)


def test_a_cap_that_cannot_be_met_writes_nothing(
    face_glb: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from facesdk.messaging import rules

    tight = {**rules.PLATFORMS}
    tight["signal"] = tuple(replace(r, max_bytes=2000) for r in rules.PLATFORMS["signal"])
    monkeypatch.setattr(rules, "PLATFORMS", tight)
    package_module = importlib.import_module("facesdk.messaging._package")

    monkeypatch.setattr(package_module, "PLATFORMS", tight, raising=False)
    out = tmp_path / "out"
    with pytest.raises(PackagingError) as err:
        p = package(face_glb, "joy", ["signal"], style=FrameStyle(fps=10))
        p.write(out)
    assert "2000" in str(err.value) and "\n" not in str(err.value)
    assert not out.exists()


def test_write_is_atomic_and_refuses_a_foreign_folder(face_glb: Path, tmp_path: Path) -> None:
    p = package(face_glb, "sadness", ["discord"], style=FrameStyle(fps=10))
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(PackagingError):
        p.write(busy)
    assert sorted(x.name for x in busy.iterdir()) == ["notes.txt"]
    out = p.write(tmp_path / "ok")
    again = p.write(out)  # a package written before is replaced
    assert sorted(x.name for x in tmp_path.iterdir() if x.name.startswith(".")) == []
    assert (again / "discord" / "sadness.png").is_file()


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "facesdk.cli", *map(str, args)],
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_cli_pack_and_batch(face_glb: Path, tmp_path: Path) -> None:
    out = tmp_path / "joy"
    r = _cli("pack", face_glb, "--expression", "joy", "--platform", "telegram,glb", "-o", out)
    assert r.returncode == 0, r.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert {e["name"] for e in manifest["files"]} == {
        "telegram/joy.webm",
        "telegram/joy.webp",
        "glb/joy.glb",
    }
    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text(
        json.dumps({"id": "good", "model": str(face_glb), "clip": "fear", "platforms": "glb"})
        + "\n"
        + json.dumps({"id": "bad", "model": "nowhere.glb", "clip": "fear", "platforms": "glb"})
        + "\n"
        + "{not json\n"
    )
    r = _cli("pack", "--batch", jobs, "-o", tmp_path / "batch", "--workers", "2")
    assert r.returncode == 2, r.stderr
    results = {d["line"]: d for d in map(json.loads, r.stdout.splitlines())}
    assert results[1]["status"] == "ok" and results[1]["files"] == 2, r.stdout  # + manifest
    assert results[2]["status"] == "failed" and "pack.model" in results[2]["error"]
    assert "nowhere.glb" in results[2]["error"]
    assert results[3]["status"] == "failed" and "not JSON" in results[3]["error"]
    assert "3 jobs" in r.stderr and "1 done" in r.stderr and "2 failed" in r.stderr
    assert (tmp_path / "batch" / "good" / "glb" / "fear.glb").is_file()
    assert not (tmp_path / "batch" / "bad").exists()
    r = _cli("pack", face_glb, "--expression", "joy", "--platform", "fax", "-o", tmp_path / "x")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "fax" in r.stderr


@pytest.fixture(scope="module")
def scan_model() -> FaceModel:
    if not scan_module.ASSET.exists():
        pytest.skip(f"the head scan is not here: {scan_module.ASSET}")
    subject = scan_module.photograph(scan_module.load_scan(scan_module.ASSET, texture_size=1024))
    rec = facesdk.reconstruct(subject.marks)
    model = facesdk.adapt(rec)
    texture = facesdk.build_texture(model, rec.views, subject.photos, size=512)
    return model.with_texture(texture)


def test_the_scan_built_from_photos_packages_within_every_rule(scan_model: FaceModel) -> None:
    p = package(scan_model, EXPRESSIONS, ALL)
    for f in p.files:
        if f.role != "pack":
            _check_file(f)
