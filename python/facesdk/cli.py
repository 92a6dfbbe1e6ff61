"""The ``facesdk`` command line.

Exit codes: 0 on success, 2 for bad input (the message names the file and the field),
1 for an internal error (a bug: set ``FACESDK_DEBUG=1`` to see the traceback).
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .errors import ExportError, FaceSdkError, MarksError

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2


def _pairs(values: Sequence[str], what: str) -> dict[str, str]:
    out = {}
    for item in values:
        key, sep, value = item.partition("=")
        if not sep or not key or not value:
            raise MarksError(f"--{what} {item!r}: expected VIEW=VALUE")
        out[key] = value
    return out


def _wxh(text: str) -> tuple[int, int] | None:
    """``WIDTHxHEIGHT`` as two integers, or None when it is not that."""
    w, sep, h = text.lower().partition("x")
    return (int(w), int(h)) if sep and w.isdigit() and h.isdigit() else None


def _sizes(values: Sequence[str]) -> dict[str, tuple[int, int]]:
    out = {}
    for view, size in _pairs(values, "size").items():
        parsed = _wxh(size)
        if parsed is None:
            raise MarksError(f"--size {view}={size}: expected WIDTHxHEIGHT, e.g. 3024x4032")
        out[view] = parsed
    return out


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    from .marks import load_marks
    from .overlay import write_overlays
    from .reconstruct import reconstruct

    subject = load_marks(args.marks, check_photos=not args.no_photos)
    result = reconstruct(subject, refine=not args.no_refine, ipd_mm=args.ipd_mm)
    result.save(args.output)
    print(
        f"{args.output}: {len(result.views)} views, rms {result.rms_px:.2f} px, "
        f"{result.iterations} iterations" + (" + refinement" if result.refined else "")
    )
    for v in result.views:
        focal = f"{v.focal_px:.0f} px" + (" (estimated)" if v.focal_estimated else "")
        print(f"  {v.view:9s} rms {v.rms_px:6.2f} px  focal {focal}")
    for s in result.suspect_marks:
        print(f"  suspect: {s['view']} {s['landmark']} ({s['residual_px']:.1f} px)")
    if args.overlay:
        paths = write_overlays(subject, result, args.overlay)
        print(f"{args.overlay}: {len(paths)} overlay pictures")
    return EXIT_OK


def _cmd_marks_check(args: argparse.Namespace) -> int:
    from .marks import coverage_table, load_marks

    subject = load_marks(args.marks, check_photos=not args.no_photos)
    print(f"{args.marks}: valid, {len(subject.views)} photos, ipd {subject.ipd_mm:g} mm")
    print(coverage_table(subject))
    return EXIT_OK


def _write_imported(doc: dict[str, object], output: Path) -> int:
    from .marks import load_marks, save_marks

    # Validate before writing: a marks file that facesdk cannot read is never written.
    subject = load_marks(doc, base_dir=output.resolve().parent)
    save_marks(subject, output)
    print(f"{output}: {len(subject.views)} photos")
    return EXIT_OK


def _cmd_import_labelme(args: argparse.Namespace) -> int:
    from .marks import import_labelme

    named = [f for f in args.files if "=" in f]
    plain = [f for f in args.files if "=" not in f]
    if named and plain:
        raise MarksError("give either VIEW=FILE pairs or plain files named after their views")
    source = _pairs(named, "files") if named else plain
    return _write_imported(import_labelme(source, ipd_mm=args.ipd_mm), args.output)


def _cmd_import_csv(args: argparse.Namespace) -> int:
    from .marks import import_csv

    doc = import_csv(
        args.csv, photos=_pairs(args.photo, "photo"), sizes=_sizes(args.size), ipd_mm=args.ipd_mm
    )
    return _write_imported(doc, args.output)


def _cmd_head_export(args: argparse.Namespace) -> int:
    from .export import write_glb
    from .head import generic_head, head_meshes

    head = generic_head(detail=args.detail)
    path = write_glb(args.output, head_meshes(head, with_control_mesh=args.with_control_mesh))
    print(f"{path}: generic head, {head.geometry.n_vertices} vertices")
    return EXIT_OK


def _cmd_head_info(args: argparse.Namespace) -> int:
    from .head import _counts, generic_head

    for key, value in _counts(generic_head(detail=args.detail)).items():
        print(f"{key}: {value}")
    return EXIT_OK


def _print_build(result: Any) -> None:
    rec = result.reconstruction
    print(f"  {result.reconstruction_path}: rms {rec.rms_px:.2f} px, {rec.iterations} iterations")
    tex = result.model.texture
    if result.texture_path is not None and tex is not None:
        seen = 100.0 * float(tex.seen.mean())
        print(
            f"  {result.texture_path}: {tex.size}x{tex.size} from {len(tex.views)} photos "
            f"({seen:.0f} % of the texels seen), {tex.timings['total']:.2f} s"
        )
    print(f"  {result.glb_path}: the textured face model (glTF binary)")
    if result.previews:
        print(f"  {result.previews[0].parent}: {len(result.previews)} previews")


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    result = run_demo(args.output, seed=args.seed, texture_size=args.texture_size)
    print(f"sample subject (seed {args.seed}) written to {result.out_dir}")
    print(f"  {result.photos[0].parent}: {len(result.photos)} photos")
    print(f"  {result.marks_path}")
    _print_build(result.build)
    print(f"  {result.out_dir / 'overlays'}: {len(result.overlays)} overlay pictures")
    print(f"  3-D error against the known head: {result.error_mm:.2f} mm RMS over 14 points")
    return EXIT_OK


def _cmd_build(args: argparse.Namespace) -> int:
    from .pipeline import build

    result = build(
        args.marks,
        args.output,
        texture_size=args.texture_size,
        refine=not args.no_refine,
        ipd_mm=args.ipd_mm,
    )
    print(f"{args.marks}: face model written to {args.output}")
    _print_build(result)
    return EXIT_OK


def _cmd_render(args: argparse.Namespace) -> int:
    from .pipeline import load_face, view_camera, write_png
    from .render import render

    face = load_face(args.face)
    size = _wxh(args.size)
    if size is None:
        raise ExportError(f"--size {args.size}: expected WIDTHxHEIGHT, e.g. 512x640")
    image = render(face, view_camera(args.view, size=size), lit=args.lit).rgba
    path = write_png(args.output, image)
    print(f"{path}: {args.face} from the {args.view}, {size[0]}x{size[1]}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``facesdk`` (exposed for documentation and tests)."""
    parser = argparse.ArgumentParser(
        prog="facesdk",
        description="Personalized 3-D faces from five marked photos.",
    )
    parser.add_argument("--version", action="version", version=f"facesdk {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "reconstruct",
        help="3-D feature points and camera poses from marks.json",
        description="Reconstruct the 14 feature points and every photo's camera (paper §2.1) "
        "and write reconstruction.json.",
    )
    p.add_argument("marks", type=Path, help="marks.json (version 1)")
    p.add_argument("-o", "--output", type=Path, default=Path("reconstruction.json"))
    p.add_argument("--overlay", type=Path, metavar="DIR", help="write one overlay picture per view")
    p.add_argument("--no-refine", action="store_true", help="the paper's iteration alone")
    p.add_argument("--ipd-mm", type=float, help="inter-pupillary distance (overrides marks.json)")
    p.add_argument(
        "--no-photos", action="store_true", help="do not open the photos (width/height required)"
    )
    p.set_defaults(run=_cmd_reconstruct)

    marks = sub.add_parser(
        "marks", help="check and import marks", description="Check and import marks."
    )
    msub = marks.add_subparsers(dest="marks_command", required=True, metavar="ACTION")
    c = msub.add_parser(
        "check",
        help="validate marks.json and show which landmark is marked where",
        description="Validate a marks file and print a table of which landmark is marked "
        "in which view.",
    )
    c.add_argument("marks", type=Path)
    c.add_argument("--no-photos", action="store_true", help="do not open the photos")
    c.set_defaults(run=_cmd_marks_check)

    imp = msub.add_parser(
        "import",
        help="convert annotation-tool output to marks.json",
        description="Convert annotation-tool output to marks.json.",
    )
    isub = imp.add_subparsers(dest="format", required=True, metavar="FORMAT")
    lm = isub.add_parser(
        "labelme",
        help="LabelMe JSON, one file per photo",
        description="Import LabelMe JSON files (point shapes labelled with landmark names). "
        "Name the files after their views (front.json, right.json, ...) or pass VIEW=FILE.",
    )
    lm.add_argument("files", nargs="+", help="FILE or VIEW=FILE")
    lm.add_argument("-o", "--output", type=Path, default=Path("marks.json"))
    lm.add_argument("--ipd-mm", type=float)
    lm.set_defaults(run=_cmd_import_labelme)
    cs = isub.add_parser(
        "csv",
        help="CSV with the header view,landmark,x,y",
        description="Import a CSV with the header view,landmark,x,y. Each view needs its photo "
        "(VIEW.jpg beside the CSV, or --photo VIEW=FILE) or its size (--size VIEW=WxH).",
    )
    cs.add_argument("csv", type=Path)
    cs.add_argument("-o", "--output", type=Path, default=Path("marks.json"))
    cs.add_argument("--photo", action="append", default=[], metavar="VIEW=FILE")
    cs.add_argument("--size", action="append", default=[], metavar="VIEW=WxH")
    cs.add_argument("--ipd-mm", type=float)
    cs.set_defaults(run=_cmd_import_csv)

    head = sub.add_parser(
        "head", help="the generic head", description="The project's generic head."
    )
    hsub = head.add_subparsers(dest="head_command", required=True, metavar="ACTION")
    he = hsub.add_parser(
        "export",
        help="write the generic head as GLB",
        description="Write the generic head (skin, eyes, optionally the control mesh) as GLB, "
        "with the 14 landmarks in the head node's extras.",
    )
    he.add_argument("output", type=Path)
    he.add_argument("--with-control-mesh", action="store_true")
    he.add_argument("--detail", choices=["default", "high"], default="default")
    he.set_defaults(run=_cmd_head_export)
    hi = hsub.add_parser(
        "info",
        help="counts and proportions of the generic head",
        description="Print the counts and proportions of the generic head.",
    )
    hi.add_argument("--detail", choices=["default", "high"], default="default")
    hi.set_defaults(run=_cmd_head_info)

    b = sub.add_parser(
        "build",
        help="the whole job: marks.json and its photos to a textured face.glb",
        description="Reconstruct (§2.1), adapt the generic head (§2.2-2.4) and make the "
        "texture from the photos that marks.json names (§2.5); write reconstruction.json, "
        "texture.png, face.glb and previews/.",
    )
    b.add_argument("marks", type=Path, help="marks.json (version 1) naming the photos")
    b.add_argument("-o", "--output", type=Path, default=Path("out/face"))
    b.add_argument(
        "--texture-size", type=int, default=2048, help="side of the texture (a power of two)"
    )
    b.add_argument("--no-refine", action="store_true", help="the paper's iteration alone")
    b.add_argument("--ipd-mm", type=float, help="inter-pupillary distance (overrides marks.json)")
    b.set_defaults(run=_cmd_build)

    from .pipeline import STANDARD_VIEWS

    r = sub.add_parser(
        "render",
        help="render a face.glb from a standard view",
        description="Render a face (the face.glb that build or demo wrote, or the generic "
        "head's GLB) from a standard view, as an RGBA PNG.",
    )
    r.add_argument("face", type=Path, help="face.glb")
    r.add_argument("--view", choices=list(STANDARD_VIEWS), default="front")
    r.add_argument("-o", "--output", type=Path, default=Path("front.png"))
    r.add_argument("--size", default="512x640", help="WIDTHxHEIGHT of the picture")
    r.add_argument("--lit", action="store_true", help="shade with lights (texture unlit otherwise)")
    r.set_defaults(run=_cmd_render)

    d = sub.add_parser(
        "demo",
        help="run the whole job on the built-in sample subject",
        description="Photograph the built-in sample subject, build its textured face model "
        "from the photos and marks, write everything and compare with the known truth.",
    )
    d.add_argument("-o", "--output", type=Path, default=Path("out/demo"))
    d.add_argument("--seed", type=int, default=7, help="which sample person")
    d.add_argument("--texture-size", type=int, default=2048, help="side of the texture")
    d.set_defaults(run=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facesdk`` script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.run(args)
        return code
    except FaceSdkError as exc:
        message = " ".join(str(exc).split())
        print(f"facesdk: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("facesdk: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: report it in one line unless debugging
        if os.environ.get("FACESDK_DEBUG"):
            traceback.print_exc()
        else:
            print(
                f"facesdk: internal error: {type(exc).__name__}: {exc} "
                "(set FACESDK_DEBUG=1 for the traceback)",
                file=sys.stderr,
            )
        return EXIT_INTERNAL


if __name__ == "__main__":
    raise SystemExit(main())
