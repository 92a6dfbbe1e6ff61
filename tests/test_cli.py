"""The ``facesdk`` command: exit codes, one-line errors, outputs written whole or not at all."""

from __future__ import annotations

import io
import json
import os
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
    # The likeness figures against the known head (facesdk.likeness; 0.2 mm, 0.994,
    # 36 dB, +7 dB when written).
    shape, pixels = [line for line in out.stdout.splitlines() if "likeness: " in line]
    assert float(shape.split("face surface ")[1].split(" mm")[0]) < 0.5
    assert float(shape.split("skull above the brows ")[1].split(" mm")[0]) < 1.0
    assert float(shape.split("IoU ")[1].split(" ")[0]) > 0.98
    assert float(pixels.split("eyes: ")[1].split(" dB")[0]) > 33.0
    assert float(pixels.split("(")[1].split(" dB")[0]) > 3.0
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

    photographed_subject(5).write_photos(tmp_path, views=("front", "right", "left"))
    doc = json.loads(marks.read_text())
    out = run("build", marks, "-o", tmp_path / "some", "--texture-size", "256")
    assert out.returncode == 0, out.stderr
    assert "from 3 photos" in out.stdout
    # The lids are fitted to the front photo, each eye reported; or kept, on request.
    fitted = [line for line in out.stdout.splitlines() if "eyelids:" in line]
    assert len(fitted) == 2 and "upper lid" in fitted[0] and "of 25 columns" in fitted[0]
    # The face is fitted to where the photos agree.
    assert "surface: " in out.stdout and "face points measured" in out.stdout
    # So are the irises: each eye's measure, and both irises' size.
    irises = [line for line in out.stdout.splitlines() if "irises:" in line]
    assert len(irises) == 3 and "mm across" in irises[0], irises
    assert "irises: both eyes: 12.0 -> " in irises[2]
    # The photos are registered to the front one before they are blended.
    registered = [line for line in out.stdout.splitlines() if "registration:" in line]
    assert len(registered) == 1 and "to the front photo: " in registered[0], registered
    assert "right " in registered[0] and "left " in registered[0]
    kept = run(
        "build",
        marks,
        "-o",
        tmp_path / "kept",
        "--texture-size",
        "64",
        "--no-eyelids",
        "--no-irises",
        "--no-surface",
        "--no-registration",
        "--no-expressions",
    )
    assert kept.returncode == 0, kept.stderr
    assert "eyelids:" not in kept.stdout and "irises:" not in kept.stdout
    assert "surface:" not in kept.stdout and "registration:" not in kept.stdout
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


# ---------------------------------------------------------------- issue 10: day one


def one_line_error(out: subprocess.CompletedProcess[str], *needles: str | Path) -> str:
    """The one stderr line of a refused command (exit 2), holding every needle."""
    assert out.returncode == 2, (out.returncode, out.stdout, out.stderr)
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    for needle in needles:
        assert str(needle) in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.parametrize(
    ("args", "option", "problem"),
    [
        (["build", "M", "--ipd-mm", "-5"], "--ipd-mm", "-5 mm is not a human"),
        (["build", "M", "--ipd-mm", "0"], "--ipd-mm", "0 mm is not a human"),
        (["build", "M", "--ipd-mm", "5"], "--ipd-mm", "5 mm is not a human"),
        (["build", "M", "--ipd-mm", "500"], "--ipd-mm", "500 mm is not a human"),
        (["build", "M", "--ipd-mm", "nan"], "--ipd-mm", "must be a number of millimetres"),
        (["build", "M", "--ipd-mm", "abc"], "--ipd-mm", "'abc' is not a number of millimetres"),
        (["reconstruct", "M", "--ipd-mm", "-5"], "--ipd-mm", "-5 mm is not a human"),
        (["reconstruct", "M", "--ipd-mm", "500"], "--ipd-mm", "(30-100 mm"),
        (["marks", "import", "csv", "M", "--ipd-mm", "5"], "--ipd-mm", "5 mm is not a human"),
        (["marks", "import", "labelme", "M", "--ipd-mm", "5"], "--ipd-mm", "5 mm"),
        (["build", "M", "--texture-size", "1000"], "--texture-size", "power of two"),
        (["build", "M", "--texture-size", "0"], "--texture-size", "got 0"),
        (["build", "M", "--texture-size", "1e3"], "--texture-size", "'1e3' is not a whole"),
        (["demo", "--texture-size", "1000"], "--texture-size", "power of two"),
        (["demo", "--seed", "-1"], "--seed", "-1 is negative"),
        (["demo", "--seed", "x"], "--seed", "'x' is not a whole number"),
        (["render", "F", "--size", "0x0"], "--size", "0x0: each side must be from 1 to 16384"),
        (["render", "F", "--size", "10x0"], "--size", "10x0: each side must be from 1"),
        (["render", "F", "--size", "99999x10"], "--size", "each side must be from 1 to 16384"),
        (["render", "F", "--size", "garbage"], "--size", "expected WIDTHxHEIGHT"),
    ],
)
def test_every_number_on_the_command_line_is_checked(
    tmp_path: Path, marks_doc: dict[str, Any], args: list[str], option: str, problem: str
) -> None:
    """Refused when the arguments are parsed: exit 2, one line naming the option, and
    nothing run or written (the output folder does not appear)."""
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    argv = [str(marks) if a == "M" else str(tmp_path / "face.glb") if a == "F" else a for a in args]
    out = run(*argv, "-o", tmp_path / "out", cwd=tmp_path)
    line = one_line_error(out, f"argument {option}: ", problem)
    assert line.startswith(f"facesdk {args[0]}" if args[0] != "marks" else "facesdk marks")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["marks.json"]


def test_non_finite_mark_on_the_command_line_names_image_and_landmark(
    tmp_path: Path, marks_doc: dict[str, Any]
) -> None:
    marks_doc["images"][0]["marks"]["nose_tip"] = [123456.5, 7.0]
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc).replace("123456.5", "1e999"))
    line = one_line_error(run("marks", "check", marks))
    assert line.startswith(f'facesdk: error: {marks}: images[0] (view "front"): marks.nose_tip: ')


def _unconverged(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every reconstruction come out unconverged, with one suspect mark, as the
    far mis-clicks of issue 10 did (whatever the reconstruction now makes of them)."""
    import dataclasses

    import facesdk.pipeline
    from facesdk.reconstruct import reconstruct

    def unconverged(*args: Any, **kwargs: Any) -> Any:
        rec = reconstruct(*args, **kwargs)
        suspect = {"view": "front", "landmark": "nose_tip", "residual_px": 512.25}
        return dataclasses.replace(rec, converged=False, rms_px=15.3, suspect_marks=[suspect])

    monkeypatch.setattr(facesdk.pipeline, "reconstruct", unconverged)
    # The module, not facesdk.reconstruct: that name is the function.
    monkeypatch.setattr(sys.modules["facesdk.reconstruct"], "reconstruct", unconverged)


def test_build_refuses_an_unconverged_reconstruction_unless_forced(
    tmp_path: Path,
    marks_doc: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from facesdk import ReconstructionError
    from facesdk.cli import main
    from facesdk.pipeline import build

    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    _unconverged(monkeypatch)
    out_dir = tmp_path / "face"
    assert main(["build", str(marks), "-o", str(out_dir)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    [line] = captured.err.strip().splitlines()
    assert line == (
        f"facesdk: error: {marks}: the reconstruction did not converge (rms 15.30 px after "
        f"{line.split('after ')[1].split(' iterations')[0]} iterations and "
        f"{line.split('iterations and ')[1].split(' refinement')[0]} refinement steps); "
        "suspect marks: front nose_tip (512.2 px); check them in the photos, move or delete "
        "them; or pass --force (force=True) to use it anyway"
    )
    assert not out_dir.exists()
    with pytest.raises(ReconstructionError, match=r"did not converge .* front nose_tip"):
        build(marks, out_dir)
    assert not out_dir.exists()

    assert main(["build", str(marks), "-o", str(out_dir), "--force"]) == 0
    captured = capsys.readouterr()
    assert (out_dir / "face.glb").is_file()
    assert "+ refinement" not in captured.out
    assert ", refinement did not converge (" in captured.out
    assert "  suspect: front nose_tip (512.2 px)" in captured.out
    assert captured.err == (
        "facesdk: warning: the reconstruction did not converge; written anyway (--force)\n"
    )


def test_reconstruct_refuses_an_unconverged_reconstruction_unless_forced(
    tmp_path: Path,
    marks_doc: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from facesdk.cli import main

    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    _unconverged(monkeypatch)
    output = tmp_path / "rec.json"
    assert main(["reconstruct", str(marks), "-o", str(output), "--overlay", "ov"]) == 2
    err = capsys.readouterr().err
    assert "did not converge" in err and "front nose_tip (512.2 px)" in err and "--force" in err
    assert not output.exists() and not (tmp_path / "ov").exists()
    assert main(["reconstruct", str(marks), "-o", str(output), "--force"]) == 0
    assert json.loads(output.read_text())["converged"] is False


def test_build_summary_says_how_it_converged_and_names_suspects(
    tmp_path: Path, marks_doc: dict[str, Any]
) -> None:
    """A 40 px mis-click: set aside, named, and the rest converges; "+ refinement"
    only when the refinement ran; "untextured" when no photo was given."""
    marks_doc["images"][0]["marks"]["nose_tip"][0] += 40
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    out = run("build", marks, "-o", tmp_path / "a", "--texture-size", "256")
    assert out.returncode == 0, out.stderr
    assert out.stderr == ""  # no progress on a pipe
    lines = out.stdout.splitlines()
    rec_line = next(x for x in lines if "reconstruction.json:" in x)
    assert " + refinement (" in rec_line and rec_line.endswith(" steps), converged")
    rms = float(rec_line.split("rms ")[1].split(" px")[0])
    assert rms < 2.0
    suspect = next(x for x in lines if "suspect:" in x)
    assert suspect.startswith("  suspect: front nose_tip (") and suspect.endswith(" px)")
    assert 30.0 < float(suspect.split("(")[1].split(" px")[0]) < 50.0
    assert any("face.glb: the untextured face model" in x and "names no photos" in x for x in lines)
    out = run("build", marks, "-o", tmp_path / "b", "--no-refine", "--texture-size", "256")
    assert out.returncode == 0, out.stderr
    assert "+ refinement" not in out.stdout
    assert "(the paper's method alone), converged" in out.stdout


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_build_shows_progress_on_a_terminal_only(
    tmp_path: Path, marks_doc: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    from facesdk.cli import main

    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert main(["build", str(marks), "-o", str(tmp_path / "face")]) == 0
    shown = terminal.getvalue()
    stages = [part.split("...")[0] for part in shown.split("\r\x1b[K") if part]
    # No photos, so no texture stage.
    assert stages == [
        f"facesdk build: {s}"
        for s in ("reconstruct", "adapt", "expressions", "previews", "export", "write")
    ]
    assert shown.endswith("\r\x1b[K")  # wiped before the summary
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # a pipe or a file: no progress
    assert main(["build", str(marks), "-o", str(tmp_path / "again")]) == 0
    assert sys.stderr.getvalue() == ""


def test_ordinary_mistakes_with_paths_are_one_line(
    tmp_path: Path, marks_doc: dict[str, Any]
) -> None:
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    a_dir = tmp_path / "a_dir"
    a_dir.mkdir()
    one_line_error(run("build", marks, "-o", a_file), f"{a_file}: is a file, not a folder")
    one_line_error(run("build", marks, "-o", a_file / "sub"), f"{a_file}: is a file, not a folder")
    one_line_error(run("reconstruct", marks, "-o", a_dir), f"{a_dir}: is a folder; give the name")
    one_line_error(
        run("reconstruct", marks, "-o", tmp_path / "r.json", "--overlay", a_file),
        f"{a_file}: is a file, not a folder",
    )
    one_line_error(
        run("marks", "import", "csv", "x.csv", "-o", a_dir), f"{a_dir}: is a folder; give the name"
    )
    one_line_error(run("head", "export", a_dir), f"{a_dir}: is a folder")
    one_line_error(
        run("render", "x.glb", "-o", tmp_path / "x.gif"), "x.gif: unknown picture format"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir", "a_file", "marks.json"]
    assert list(a_dir.iterdir()) == []


def _unwritable_folder(tmp_path: Path) -> Path:
    """A folder this process cannot write into: by mode, or (as root, whom modes do not
    stop) a special file system's."""
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        return locked
    return Path("/sys")


def test_unwritable_output_folder_is_one_line(tmp_path: Path, marks_doc: dict[str, Any]) -> None:
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    locked = _unwritable_folder(tmp_path)
    try:
        one_line_error(
            run("build", marks, "-o", locked / "face"), f"{locked}: permission denied", "face"
        )
        one_line_error(
            run("reconstruct", marks, "-o", locked / "rec.json"),
            f"{locked}: permission denied (cannot write {locked / 'rec.json'})",
        )
        assert not (locked / "face").exists() and not (locked / "rec.json").exists()
    finally:
        if locked != Path("/sys"):
            locked.chmod(0o700)


@pytest.mark.parametrize("args", [["marks", "check", "M"], ["--help"], ["build", "--help"]])
def test_a_closed_pipe_ends_quietly(
    tmp_path: Path, marks_doc: dict[str, Any], args: list[str]
) -> None:
    """``facesdk marks check ... | head -1``: the reader is gone before facesdk writes;
    exit 141 (as a tool that SIGPIPE stopped), nothing on stderr, no traceback."""
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps(marks_doc))
    reader, writer = os.pipe()
    os.close(reader)
    try:
        out = subprocess.run(
            [str(SCRIPT), *(str(marks) if a == "M" else a for a in args)],
            stdout=writer,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
            check=False,
        )
    finally:
        os.close(writer)
    assert out.stderr == ""
    # argparse itself swallows a failed write of the help text, and exits 0.
    assert out.returncode == (141 if args[0] == "marks" else 0)


def test_a_rust_panic_is_one_line_saying_it_is_a_bug(
    tmp_path: Path,
    marks_doc: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """pyo3 raises a panic as ``pyo3_runtime.PanicException``, a BaseException that
    ``except Exception`` lets through as a traceback."""
    from facesdk import cli

    panic = type("PanicException", (BaseException,), {"__module__": "pyo3_runtime"})

    def explode(args: Any) -> int:
        raise panic("index out of bounds: the len is 3 but the index is 7\n(at raster.rs)")

    monkeypatch.setattr(cli, "_cmd_marks_check", explode)
    monkeypatch.delenv("FACESDK_DEBUG", raising=False)
    assert cli.main(["marks", "check", "x.json"]) == 1
    captured = capsys.readouterr()
    assert captured.err == (
        "facesdk: internal error (a bug, please report): PanicException: index out of "
        "bounds: the len is 3 but the index is 7 (at raster.rs) (set FACESDK_DEBUG=1 for "
        "the traceback)\n"
    )
    # The bindings' own panics arrive as InternalError: a FaceSdkError, but exit 1.
    from facesdk import InternalError

    def bug(args: Any) -> int:
        raise InternalError(
            "facesdk bug: the native routine render failed (boom); please report it with "
            "the input that caused it"
        )

    monkeypatch.setattr(cli, "_cmd_marks_check", bug)
    assert cli.main(["marks", "check", "x.json"]) == 1
    assert capsys.readouterr().err == (
        "facesdk: internal error (a bug, please report): the native routine render failed "
        "(boom); please report it with the input that caused it (set FACESDK_DEBUG=1 for the "
        "traceback)\n"
    )
    # Other BaseExceptions are not facesdk's to swallow.
    stop = type("Stop", (BaseException,), {})

    def interrupt(args: Any) -> int:
        raise stop

    monkeypatch.setattr(cli, "_cmd_marks_check", interrupt)
    with pytest.raises(stop):
        cli.main(["marks", "check", "x.json"])


def test_help_shows_every_default() -> None:
    expected = {
        ("build",): ["(default: out/face)", "(default: 2048)"],
        ("reconstruct",): ["(default: reconstruction.json)"],
        ("render",): ["(default: front)", "(default: 512x640)", "(default: VIEW.png)"],
        ("demo",): ["(default: out/demo)", "(default: 7)", "(default: 2048)"],
        ("marks", "import", "csv"): ["(default: marks.json)"],
        ("marks", "import", "labelme"): ["(default: marks.json)"],
        ("head", "export"): ["(default: default)"],
        ("head", "info"): ["(default: default)"],
    }
    for command, defaults in expected.items():
        out = run(*command, "--help")
        assert out.returncode == 0, out.stderr
        text = " ".join(out.stdout.split())
        for default in defaults:
            assert default in text, (command, default)
        assert "(default: None)" not in text and "(default: False)" not in text


def test_render_writes_the_format_its_name_says(tmp_path: Path) -> None:
    generic = tmp_path / "generic.glb"
    assert run("head", "export", generic).returncode == 0
    out = run("render", generic, "-o", tmp_path / "x.jpg", "--size", "128x160")
    assert out.returncode == 0, out.stderr
    data = (tmp_path / "x.jpg").read_bytes()
    assert data[:3] == b"\xff\xd8\xff" and data[-2:] == b"\xff\xd9"
    image = cv2.imread(str(tmp_path / "x.jpg"))
    assert image.shape == (160, 128, 3)
    assert image[2, 2].min() > 245  # the transparent background becomes white
    out = run("render", generic, "-o", tmp_path / "x.PNG", "--size", "128x160")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "x.PNG").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cv2.imread(str(tmp_path / "x.PNG"), cv2.IMREAD_UNCHANGED).shape == (160, 128, 4)
    # Without -o the picture is named after the view.
    out = run("render", generic, "--view", "left", "--size", "64x80", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "left.png").is_file() and not (tmp_path / "front.png").exists()
    assert out.stdout.startswith("left.png: ")


def test_labelme_import_warns_about_a_missing_photo(
    tmp_path: Path, marks_doc: dict[str, Any]
) -> None:
    files = []
    for img in marks_doc["images"]:
        doc = {
            "shapes": [{"label": n, "points": [xy]} for n, xy in img["marks"].items()],
            "imagePath": f"{img['view']}.jpg",
            "imageWidth": img["width"],
            "imageHeight": img["height"],
        }
        path = tmp_path / f"{img['view']}.json"
        path.write_text(json.dumps(doc))
        files.append(path)
    out = run("marks", "import", "labelme", *files, "-o", tmp_path / "marks.json")
    assert out.returncode == 0, out.stderr
    warnings = out.stderr.splitlines()
    assert len(warnings) == 5
    assert warnings[0].startswith(f'facesdk: warning: {files[0]}: imagePath "front.jpg": no such')
    assert warnings[0].endswith("the front view is imported without its photo")
