"""The ``facesdk`` command: exit codes, one-line errors, outputs written whole or not at all."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from .test_marks import CASES, _edit

SCRIPT = Path(sys.executable).with_name("facesdk")


def run(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(SCRIPT), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
        check=False,
    )


def test_script_is_installed_and_has_help() -> None:
    assert SCRIPT.exists()
    for sub in (
        [],
        ["reconstruct"],
        ["marks"],
        ["marks", "check"],
        ["marks", "import", "labelme"],
        ["marks", "import", "csv"],
        ["demo"],
    ):
        out = run(*sub, "--help")
        assert out.returncode == 0, out.stderr
        assert "usage: facesdk" in out.stdout
    assert run("--version").stdout.startswith("facesdk ")
    assert run("nonsense").returncode == 2


def test_reconstruct_writes_json_and_overlays(tmp_path: Path, marks_doc: dict[str, Any]) -> None:
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("reconstruct", marks, "-o", tmp_path / "rec.json", "--overlay", tmp_path / "ov")
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "rec.json").read_text())
    assert doc["version"] == 1 and len(doc["views"]) == 5
    pictures = sorted((tmp_path / "ov").glob("*.png"))
    assert [p.name for p in pictures] == [
        "00_front.png",
        "01_forehead.png",
        "02_chin.png",
        "03_right.png",
        "04_left.png",
    ]
    image = cv2.imread(str(pictures[0]))
    w, h = marks_doc["images"][0]["width"], marks_doc["images"][0]["height"]
    scale = min(1.0, 2048 / max(w, h))
    assert image.shape[:2] == (round(h * scale), round(w * scale))


def test_overlay_marks_suspects_in_red(tmp_path: Path, marks_doc: dict[str, Any]) -> None:
    front = marks_doc["images"][0]
    front["marks"]["nose_tip"][0] += 40
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("reconstruct", marks, "-o", tmp_path / "rec.json", "--overlay", tmp_path / "ov")
    assert out.returncode == 0, out.stderr
    assert "suspect: front nose_tip" in out.stdout
    image = cv2.imread(str(tmp_path / "ov" / "00_front.png"))
    scale = min(1.0, 2048 / max(front["width"], front["height"]))
    x, y = (round(c * scale) for c in front["marks"]["nose_tip"])
    patch = image[y - 12 : y + 13, x - 12 : x + 13].reshape(-1, 3).astype(int)
    reddish = (patch[:, 2] > 180) & (patch[:, 1] < 90) & (patch[:, 0] < 90)
    assert reddish.sum() > 5


@pytest.mark.parametrize("how", sorted(CASES))
def test_bad_marks_exit_2_with_one_line(
    tmp_path: Path, marks_doc: dict[str, Any], how: str
) -> None:
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(_edit(marks_doc, how)))
    output = tmp_path / "rec.json"
    out = run("reconstruct", marks, "-o", output, "--overlay", tmp_path / "ov")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert str(marks) in lines[0] and CASES[how][0] in lines[0]
    assert "Traceback" not in out.stderr
    assert not output.exists() and not (tmp_path / "ov").exists()
    assert list(tmp_path.iterdir()) == [marks]  # no temporary files left either


def test_not_json_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "marks.json"
    bad.write_text("{nope")
    for target in (bad, tmp_path / "absent.json"):
        out = run("reconstruct", target, "-o", tmp_path / "rec.json")
        assert out.returncode == 2 and str(target) in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "rec.json").exists()


def test_degenerate_marks_exit_2(tmp_path: Path, marks_doc: dict[str, Any]) -> None:
    img = marks_doc["images"][0]
    for i, n in enumerate(img["marks"]):
        img["marks"][n] = [100.0 + 10 * i, 200.0 + 5 * i]
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("reconstruct", marks, "-o", tmp_path / "rec.json")
    assert out.returncode == 2
    assert "view front" in out.stderr and "line" in out.stderr
    assert not (tmp_path / "rec.json").exists()


def test_marks_check_prints_the_table(tmp_path: Path, marks_doc: dict[str, Any]) -> None:
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("marks", "check", marks)
    assert out.returncode == 0
    assert "valid, 5 photos" in out.stdout
    assert "nose_tip" in out.stdout and "not marked" in out.stdout
    del marks_doc["images"][1]["marks"]["nose_tip"]
    for img in marks_doc["images"][2:]:
        img["marks"].pop("nose_tip", None)
    marks.write_text(json.dumps(marks_doc))
    out = run("marks", "check", marks)
    assert out.returncode == 2 and "nose_tip" in out.stderr


def test_import_csv_and_labelme(tmp_path: Path, marks_doc: dict[str, Any]) -> None:
    rows = ["view,landmark,x,y"]
    sizes = []
    for img in marks_doc["images"]:
        rows += [f"{img['view']},{n},{x},{y}" for n, (x, y) in img["marks"].items()]
        sizes += ["--size", f"{img['view']}={img['width']}x{img['height']}"]
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    out = run("marks", "import", "csv", tmp_path / "m.csv", "-o", tmp_path / "a.json", *sizes)
    assert out.returncode == 0, out.stderr
    files = []
    for img in marks_doc["images"]:
        doc = {
            "shapes": [
                {"label": n, "points": [xy], "shape_type": "point"}
                for n, xy in img["marks"].items()
            ],
            "imageWidth": img["width"],
            "imageHeight": img["height"],
            "imagePath": "",
        }
        path = tmp_path / f"lm_{img['view']}.json"
        path.write_text(json.dumps(doc))
        files.append(f"{img['view']}={path}")
    out = run("marks", "import", "labelme", *files, "-o", tmp_path / "b.json")
    assert out.returncode == 0, out.stderr
    a = json.loads((tmp_path / "a.json").read_text())
    b = json.loads((tmp_path / "b.json").read_text())
    assert a["images"] == b["images"]
    out = run(
        "marks",
        "import",
        "csv",
        tmp_path / "m.csv",
        "-o",
        tmp_path / "c.json",
        "--size",
        "front=12",
    )
    assert out.returncode == 2 and "WIDTHxHEIGHT" in out.stderr
    assert not (tmp_path / "c.json").exists()


def test_demo_runs_the_sample_subject(tmp_path: Path) -> None:
    out = run("demo", "-o", tmp_path / "demo", "--texture-size", "1024")
    assert out.returncode == 0, out.stderr
    demo = tmp_path / "demo"
    for name in ("marks.json", "reconstruction.json", "truth.json", "face.glb", "texture.png"):
        assert (demo / name).is_file()
    from .test_export import validate

    report = validate(demo / "face.glb")
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0
    assert len(list((demo / "overlays").glob("*.png"))) == 5
    assert len(list((demo / "previews").glob("*.png"))) == 5
    assert sorted(p.name for p in (demo / "photos").glob("*.jpg")) == sorted(
        f"{v}.jpg" for v in ("front", "forehead", "chin", "right", "left")
    )
    error_mm = float(out.stdout.split("known head: ")[1].split(" mm")[0])
    assert error_mm < 1.5
    rec = json.loads((demo / "reconstruction.json").read_text())
    truth = json.loads((demo / "truth.json").read_text())
    assert np.isfinite(rec["rms_px"]) and len(truth["cameras"]) == 5
    texture = cv2.imread(str(demo / "texture.png"))
    assert texture.shape == (1024, 1024, 3)
    # The marks name the photos, so the same folder builds again with `facesdk build`,
    # as a user's own would.
    again = run("build", demo / "marks.json", "-o", tmp_path / "again", "--texture-size", "256")
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "again" / "face.glb").is_file()
    # And `facesdk render` draws the face from a standard view.
    shot = run(
        "render", demo / "face.glb", "--view", "three-quarter-left", "-o", tmp_path / "q.png"
    )
    assert shot.returncode == 0, shot.stderr
    image = cv2.imread(str(tmp_path / "q.png"), cv2.IMREAD_UNCHANGED)
    assert image.shape == (640, 512, 4)
    face = image[..., 3] == 255
    assert 0.15 < face.mean() < 0.8
    # Skin colour from the texture, not the untextured default.
    skin = image[face][:, :3].astype(float).mean(axis=0)
    assert np.all(skin > 40) and skin[2] > skin[0]  # BGR: red above blue


def test_render_rejects_bad_input(tmp_path: Path) -> None:
    out = run("render", tmp_path / "none.glb", "-o", tmp_path / "x.png")
    assert out.returncode == 2 and "no such file" in out.stderr
    (tmp_path / "broken.glb").write_bytes(b"glTF not really")
    out = run("render", tmp_path / "broken.glb", "-o", tmp_path / "x.png")
    assert out.returncode == 2 and "broken.glb" in out.stderr
    generic = tmp_path / "generic.glb"
    assert run("head", "export", generic).returncode == 0
    out = run("render", generic, "--size", "big", "-o", tmp_path / "x.png")
    assert out.returncode == 2 and "WIDTHxHEIGHT" in out.stderr
    assert not (tmp_path / "x.png").exists()
    out = run("render", generic, "--view", "front", "-o", tmp_path / "g.png")
    assert out.returncode == 0, out.stderr


def test_reconstruct_with_photo_files_and_exif_focal(
    tmp_path: Path, marks_doc: dict[str, Any]
) -> None:
    """Photos on disk: sizes checked against them, focal from EXIF, overlays drawn on them."""
    from PIL import Image

    for img in marks_doc["images"]:
        w, h = img["width"], img["height"]
        photo = Image.new("RGB", (w // 8, h // 8), (90, 120, 160)).resize((w, h))
        exif = Image.Exif()
        # FocalLengthIn35mmFilm (integer mm) that gives back this photo's focal length.
        exif.get_ifd(0x8769)[0xA405] = round(img["focal_px"] * np.hypot(36, 24) / np.hypot(w, h))
        photo.save(tmp_path / f"{img['view']}.jpg", quality=80, exif=exif.tobytes())
        img["file"] = f"{img['view']}.jpg"
        del img["focal_px"], img["width"], img["height"]
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("reconstruct", marks, "-o", tmp_path / "rec.json", "--overlay", tmp_path / "ov")
    assert out.returncode == 0, out.stderr
    rec = json.loads((tmp_path / "rec.json").read_text())
    assert not any(v["focal_estimated"] for v in rec["views"])
    assert rec["rms_px"] < 3.0  # the EXIF focal is rounded to whole millimetres
    overlay = cv2.imread(str(tmp_path / "ov" / "00_front.png"))
    # The photo's colour shows through (not the blank canvas).
    assert abs(int(overlay[5, 5, 0]) - 160) < 10 and abs(int(overlay[5, 5, 2]) - 90) < 10


def test_head_export_and_info(tmp_path: Path) -> None:
    out = run("head", "export", tmp_path / "generic.glb", "--with-control-mesh")
    assert out.returncode == 0, out.stderr
    scene = __import__("trimesh").load(tmp_path / "generic.glb", force="scene")
    assert {"head", "control", "right_iris", "left_pupil"} <= set(scene.geometry)
    info = run("head", "info")
    assert info.returncode == 0
    assert "inter-pupillary distance (mm): 63.0" in info.stdout
    assert "control nodes:" in info.stdout


def test_build_without_photos_and_with_some(tmp_path: Path, marks_doc: dict[str, Any]) -> None:
    """No photos: an untextured model. Photos for three views: a texture whose other
    regions come from the photos that see them."""
    from facesdk.sample import photographed_subject

    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("build", marks, "-o", tmp_path / "plain", "--texture-size", "256")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "plain" / "face.glb").is_file()
    assert not (tmp_path / "plain" / "texture.png").exists()

    sample = photographed_subject(5)
    doc = copy.deepcopy(sample.subject.marks)
    for img in doc["images"]:
        if img["view"] in ("front", "right", "left"):
            name = f"{img['view']}.png"
            cv2.imwrite(
                str(tmp_path / name), cv2.cvtColor(sample.photos[img["view"]], cv2.COLOR_RGB2BGR)
            )
            img["file"] = name
    marks.write_text(json.dumps(doc))
    out = run("build", marks, "-o", tmp_path / "some", "--texture-size", "256")
    assert out.returncode == 0, out.stderr
    assert "from 3 photos" in out.stdout
    texture = cv2.imread(str(tmp_path / "some" / "texture.png"))
    assert texture.shape == (256, 256, 3)
    # A photo whose size disagrees with its marks is refused before anything is written.
    doc["images"][0]["width"] += 10
    marks.write_text(json.dumps(doc))
    out = run("build", marks, "-o", tmp_path / "bad", "--texture-size", "256")
    assert out.returncode == 2 and "marks.json" in out.stderr
    assert not (tmp_path / "bad").exists()
    # So is a texture size that is not a power of two.
    doc["images"][0]["width"] -= 10
    marks.write_text(json.dumps(doc))
    out = run("build", marks, "-o", tmp_path / "odd", "--texture-size", "1000")
    assert out.returncode == 2 and "power of two" in out.stderr
    assert not (tmp_path / "odd").exists()
