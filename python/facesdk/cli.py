"""The ``facesdk`` command line.

Exit codes: 0 on success, 2 for bad input (one line on stderr that names the file, the
field or the option), 1 for an internal error (a bug: set ``FACESDK_DEBUG=1`` to see the
traceback), 141 when stdout is a pipe closed early (``facesdk ... | head -1``), 130 on
Ctrl-C.

Every number from the command line gets the checks the same value gets in a file or
through the API, when the arguments are parsed, so that nothing runs (and nothing is
written) before a bad value is refused. Subcommands import what they need when they
run: ``facesdk --help`` and ``facesdk marks check`` load neither numpy, OpenCV,
trimesh nor the native module.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any, NoReturn

from ._views import STANDARD_VIEWS
from .errors import FaceSdkError, InternalError, MarksError, PackagingError, ReconstructionError

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
#: What a shell reports for a program that SIGPIPE stopped (128 + 13).
EXIT_BROKEN_PIPE = 141
EXIT_INTERRUPTED = 130

#: Largest side of a rendered picture, the renderer's limit.
MAX_PICTURE_SIDE = 16384


# ----------------------------------------------------------------- argument checks


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other facesdk error."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, except where there is none to show (flags, and
    options that are off unless given)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        default = action.default
        if default is None or default is False or default is argparse.SUPPRESS or default == []:
            return action.help
        return super()._get_help_string(action)


def _number_type(
    name: str, parse: Callable[[str], Any], check: Callable[[Any], Any]
) -> Callable[[str], Any]:
    """An argparse ``type=`` that parses with ``parse`` and validates with ``check``,
    turning either's complaint into a usage error (exit 2, one line naming the option)."""

    def convert(text: str) -> Any:
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {name}") from None
        try:
            return check(value)
        except FaceSdkError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name  # argparse names the type in some messages
    return convert


def _check_ipd(value: float) -> float:
    from .marks import check_ipd_mm

    return check_ipd_mm(value, "")


def _check_texture_size(value: int) -> int:
    from .texture import check_texture_size

    try:
        check_texture_size(value)
    except FaceSdkError as exc:
        raise FaceSdkError(str(exc).removeprefix("size: ")) from None
    return value


def _check_seed(value: int) -> int:
    if value < 0:
        raise FaceSdkError(f"{value} is negative; a seed is a whole number from 0 up")
    return value


def _wxh(text: str) -> tuple[int, int] | None:
    """``WIDTHxHEIGHT`` as two integers, or None when it is not that."""
    w, sep, h = text.strip().lower().partition("x")
    return (int(w), int(h)) if sep and w.isdigit() and h.isdigit() else None


def _picture_size(text: str) -> tuple[int, int]:
    size = _wxh(text)
    if size is None:
        raise argparse.ArgumentTypeError(f"{text!r}: expected WIDTHxHEIGHT, e.g. 512x640")
    if not all(1 <= n <= MAX_PICTURE_SIDE for n in size):
        raise argparse.ArgumentTypeError(
            f"{text}: each side must be from 1 to {MAX_PICTURE_SIDE} pixels"
        )
    return size


def _check_workers(value: int) -> int:
    if not 1 <= value <= 256:
        raise FaceSdkError(f"{value}: must be from 1 to 256")
    return value


def _check_retries(value: int) -> int:
    if not 0 <= value <= 100:
        raise FaceSdkError(f"{value}: must be from 0 to 100")
    return value


_ipd_mm = _number_type("a number of millimetres", float, _check_ipd)
_texture_size = _number_type("a whole number of texels", int, _check_texture_size)
_seed = _number_type("a whole number", int, _check_seed)


def _pairs(values: Sequence[str], what: str) -> dict[str, str]:
    out = {}
    for item in values:
        key, sep, value = item.partition("=")
        if not sep or not key or not value:
            raise MarksError(f"--{what} {item!r}: expected VIEW=VALUE")
        out[key] = value
    return out


def _sizes(values: Sequence[str]) -> dict[str, tuple[int, int]]:
    out = {}
    for view, size in _pairs(values, "size").items():
        parsed = _wxh(size)
        if parsed is None or min(parsed) < 1:
            raise MarksError(
                f"--size {view}={size}: expected WIDTHxHEIGHT in whole pixels, e.g. 3024x4032"
            )
        out[view] = parsed
    return out


def _writable(path: Path, *, folder: bool) -> None:
    from ._io import check_writable

    check_writable(path, folder=folder)


# ------------------------------------------------------------------------ commands


def _print_suspects(rec: Any) -> None:
    for s in rec.suspect_marks:
        print(f"  suspect: {s['view']} {s['landmark']} ({float(s['residual_px']):.1f} px)")


def _warn_forced(rec: Any) -> None:
    if not rec.converged:
        print(
            "facesdk: warning: the reconstruction did not converge; written anyway (--force)",
            file=sys.stderr,
        )


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    from .marks import load_marks
    from .pipeline import convergence_problem, describe_solution
    from .reconstruct import reconstruct

    _writable(args.output, folder=False)
    if args.overlay:
        _writable(args.overlay, folder=True)
    subject = load_marks(args.marks, check_photos=not args.no_photos)
    result = reconstruct(subject, refine=not args.no_refine, ipd_mm=args.ipd_mm)
    problem = convergence_problem(result, subject.source)
    if problem is not None and not args.force:
        raise ReconstructionError(problem)
    result.save(args.output)
    print(f"{args.output}: {len(result.views)} views, {describe_solution(result)}")
    for v in result.views:
        focal = f"{v.focal_px:.0f} px" + (" (estimated)" if v.focal_estimated else "")
        print(f"  {v.view:9s} rms {v.rms_px:6.2f} px  focal {focal}")
    _print_suspects(result)
    if args.overlay:
        from .overlay import write_overlays

        paths = write_overlays(subject, result, args.overlay)
        print(f"{args.overlay}: {len(paths)} overlay pictures")
    _warn_forced(result)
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

    _writable(args.output, folder=False)
    named = [f for f in args.files if "=" in f]
    plain = [f for f in args.files if "=" not in f]
    if named and plain:
        raise MarksError("give either VIEW=FILE pairs or plain files named after their views")
    source = _pairs(named, "files") if named else plain
    return _write_imported(import_labelme(source, ipd_mm=args.ipd_mm), args.output)


def _cmd_import_csv(args: argparse.Namespace) -> int:
    from .marks import import_csv

    _writable(args.output, folder=False)
    doc = import_csv(
        args.csv, photos=_pairs(args.photo, "photo"), sizes=_sizes(args.size), ipd_mm=args.ipd_mm
    )
    return _write_imported(doc, args.output)


def _cmd_head_export(args: argparse.Namespace) -> int:
    from .export import write_glb
    from .head import generic_head, head_meshes

    _writable(args.output, folder=False)
    head = generic_head(detail=args.detail)
    path = write_glb(args.output, head_meshes(head, with_control_mesh=args.with_control_mesh))
    print(f"{path}: generic head, {head.geometry.n_vertices} vertices")
    return EXIT_OK


def _cmd_head_info(args: argparse.Namespace) -> int:
    from .head import _counts, generic_head

    for key, value in _counts(generic_head(detail=args.detail)).items():
        print(f"{key}: {value}")
    return EXIT_OK


def _print_build(result: Any, marks: object) -> None:
    from .pipeline import describe_solution

    rec = result.reconstruction
    print(f"  {result.reconstruction_path}: {describe_solution(rec)}")
    _print_suspects(rec)
    tex = result.model.texture
    if result.texture_path is not None and tex is not None:
        seen = 100.0 * float(tex.seen.mean())
        print(
            f"  {result.texture_path}: {tex.size}x{tex.size} from {len(tex.views)} photos "
            f"({seen:.0f} % of the texels seen), {tex.timings['total']:.2f} s"
        )
        if tex.registration is not None:
            for line in tex.registration.lines():
                print(f"  registration: {line}")
        print(f"  {result.glb_path}: the textured face model, {_glb_details(result.glb_path)}")
    else:
        print(
            f"  {result.glb_path}: the untextured face model ({marks} names no photos, so "
            f"the skin has a plain colour), {_glb_details(result.glb_path)}"
        )
    if result.previews:
        print(f"  {result.previews[0].parent}: {len(result.previews)} previews")


class _Progress:
    """The stage ``build`` is at, on one line of a terminal, wiped when done."""

    def __init__(self, stream: IO[str], command: str) -> None:
        self.stream = stream
        self.command = command
        self.shown = False

    def __call__(self, stage: str) -> None:
        self.stream.write(f"\r\x1b[K{self.command}: {stage}...")
        self.stream.flush()
        self.shown = True

    def clear(self) -> None:
        if self.shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


def _progress(command: str) -> _Progress | None:
    """Progress for a terminal; none for a pipe or a file, whose reader wants results."""
    stream = sys.stderr
    isatty = getattr(stream, "isatty", None)
    return _Progress(stream, command) if isatty is not None and isatty() else None


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    result = run_demo(args.output, seed=args.seed, texture_size=args.texture_size)
    print(f"sample subject (seed {args.seed}) written to {result.out_dir}")
    print(f"  {result.photos[0].parent}: {len(result.photos)} photos")
    print(f"  {result.marks_path}")
    _print_build(result.build, result.marks_path)
    _print_outlines(result.build.model)
    _print_fits(result.build.model)
    print(f"  {result.out_dir / 'overlays'}: {len(result.overlays)} overlay pictures")
    print(f"  3-D error against the known head: {result.error_mm:.2f} mm RMS over 14 points")
    if result.likeness is not None:
        for line in result.likeness.lines():
            print(f"  likeness: {line}")
    return EXIT_OK


def _library(files: Sequence[Path]) -> Any:
    from .expressions import load_library

    return load_library(*files)


def _print_outlines(model: Any) -> None:
    fit = getattr(model, "outlines", None)
    if fit is None or not fit.views:
        return
    parts = []
    for v in fit.views:
        mm = "" if v.used else " (left out)"
        parts.append(f"{v.view} IoU {v.iou_before:.3f} -> {v.iou_after:.3f}{mm}")
    print("  outlines: " + ", ".join(parts))
    for note in fit.notes:
        print(f"  note: {note}")


def _print_fits(model: Any) -> None:
    """The reports of the fits to the photos beyond the outlines: the face's surface,
    the lids and the irises (a line each, and one per eye)."""
    for attr in ("surface", "eyelids", "irises"):
        fit = getattr(model, attr, None)
        if fit is None:
            continue
        for line in fit.lines():
            print(f"  {attr}: {line}")


def _cmd_build(args: argparse.Namespace) -> int:
    from .pipeline import build

    if args.overlay is not None:
        _writable(args.overlay, folder=True)
    library = _library(args.expressions) if args.expressions else None
    progress = _progress("facesdk build")
    try:
        result = build(
            args.marks,
            args.output,
            texture_size=args.texture_size,
            refine=not args.no_refine,
            ipd_mm=args.ipd_mm,
            force=args.force,
            progress=progress,
            detail=args.detail,
            expressions=not args.no_expressions,
            library=library,
            glb_texture_size=args.glb_texture_size,
            outlines=not args.no_outlines,
            surface=not args.no_surface,
            eyelids=not args.no_eyelids,
            irises=not args.no_irises,
            registration=not args.no_registration,
        )
    finally:
        if progress is not None:
            progress.clear()
    print(f"{args.marks}: face model written to {args.output}")
    _print_build(result, args.marks)
    _print_outlines(result.model)
    _print_fits(result.model)
    if args.overlay is not None:
        from .marks import load_marks
        from .overlay import write_outline_overlays, write_overlays
        from .pipeline import subject_photos

        subject = load_marks(args.marks)
        paths = write_overlays(subject, result.reconstruction, args.overlay)
        paths += write_outline_overlays(result.model, subject_photos(subject), args.overlay)
        print(f"{args.overlay}: {len(paths)} overlay pictures")
    _warn_forced(result.reconstruction)
    return EXIT_OK


def _expressions_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--expressions",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="expression definitions (JSON) to add to the built-in ones; repeatable",
    )


def _workers_option(parser: argparse.ArgumentParser, help: str) -> None:
    parser.add_argument(
        "--workers",
        type=_number_type("a whole number", int, _check_workers),
        default=None,
        metavar="N",
        help=help,
    )


def _glb_details(source: Path | bytes) -> str:
    """A GLB's size and the morph-target memory a real-time viewer gives it."""
    from .animated import morph_texture_bytes

    data = source.read_bytes() if isinstance(source, Path) else source
    cost = morph_texture_bytes(data)
    size = f"{len(data) / 1e6:.2f} MB" if len(data) >= 1e6 else f"{len(data) / 1e3:.0f} KB"
    if not cost.per_mesh:
        return f"glTF binary, {size}, no morph targets"
    return (
        f"glTF binary, {size}; a real-time viewer keeps {cost.total / 1e6:.1f} MB of "
        "morph-target textures ("
        + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in cost.per_mesh.items())
        + ")"
    )


def _cmd_clip(args: argparse.Namespace) -> int:
    from .animated import clip_glb

    output = args.output if args.output is not None else Path(f"{args.expression}.glb")
    _writable(output, folder=False)
    library = _library(args.expressions)
    data = clip_glb(
        args.face,
        args.expression,
        library=library,
        texture_size=args.texture_size,
        texture_format=args.texture_format,
    )
    from ._io import write_bytes_atomic

    path = write_bytes_atomic(output, data)
    print(f"{path}: {_glb_details(data)}")
    return EXIT_OK


def _size_text(n: int) -> str:
    return f"{n / 1e6:.2f} MB" if n >= 1e6 else f"{n / 1e3:.0f} KB"


def _run_batch(
    jobs: Path,
    out: str,
    *,
    engine: str = "local",
    workers: int | None = None,
    retries: int = 2,
    address: str | None = None,
) -> int:
    """``facesdk batch`` and ``facesdk pack --batch``: one result line (JSON) per job on
    stdout, a progress bar on a terminal's stderr and a summary there at the end."""
    import time

    from . import batch
    from .batch._jobs import is_url

    if not is_url(out):
        _writable(Path(out), folder=True)
    results = batch.run(jobs, out, engine=engine, workers=workers, retries=retries, address=address)
    bar = sys.stderr.isatty()
    total = _count_jobs(jobs) if bar else 0
    counts = {"ok": 0, "skipped": 0, "failed": 0}
    t0 = time.perf_counter()
    for r in results:
        counts[r.status] += 1
        if bar:
            sys.stderr.write("\r\x1b[K")
        print(r.to_json(), flush=True)
        if bar:
            sys.stderr.write(_batch_bar(counts, total, time.perf_counter() - t0))
            sys.stderr.flush()
    if bar:
        sys.stderr.write("\r\x1b[K")
    done = sum(counts.values())
    seconds = time.perf_counter() - t0
    print(
        f"facesdk batch: {done} job{'' if done == 1 else 's'} in {seconds:.1f} s "
        f"({done / max(seconds, 1e-9):.2f} jobs/s): "
        f"{counts['ok']} done, {counts['skipped']} done before, {counts['failed']} failed; "
        f"outputs in {out}",
        file=sys.stderr,
    )
    return EXIT_OK if counts["failed"] == 0 else EXIT_BAD_INPUT


def _count_jobs(path: Path) -> int:
    try:
        with path.open("rb") as handle:
            return sum(1 for line in handle if line.strip())
    except OSError:
        return 0


def _batch_bar(counts: dict[str, int], total: int, seconds: float) -> str:
    done = sum(counts.values())
    rate = done / max(seconds, 1e-9)
    width = 30
    filled = round(width * done / total) if total else 0
    eta = f", {max(0, total - done) / rate:.0f} s left" if total and rate > 0 else ""
    return (
        f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total or '?'} jobs, "
        f"{counts['failed']} failed, {rate:.2f} jobs/s{eta}"
    )


def _cmd_pack_batch(args: argparse.Namespace) -> int:
    if args.face is not None:
        raise PackagingError("pack --batch: give the jobs file, not a face.glb as well")
    return _run_batch(args.batch, str(args.output), workers=args.workers)


def _cmd_batch(args: argparse.Namespace) -> int:
    return _run_batch(
        args.jobs,
        args.output,
        engine=args.engine,
        workers=args.workers,
        retries=args.retries,
        address=args.address,
    )


def _cmd_pack(args: argparse.Namespace) -> int:
    if args.batch is not None:
        return _cmd_pack_batch(args)
    from .messaging import package

    if args.face is None:
        raise PackagingError("pack: give a face.glb (or --batch JOBS.jsonl)")
    library = _library(args.expressions)
    if args.all_expressions:
        clips: Any = list(library.clips)
    elif args.expression:
        clips = [c.strip() for item in args.expression for c in item.split(",") if c.strip()]
    else:
        raise PackagingError("pack: give --expression NAME or --all-expressions")
    _writable(args.output, folder=True)
    progress = _progress("facesdk pack")
    try:
        pkg = package(
            args.face,
            clips,
            args.platform,
            library=library,
            pack_name=args.pack_name,
            publisher=args.publisher,
            progress=progress,
        )
    finally:
        if progress is not None:
            progress.clear()
    out = pkg.write(args.output)
    for f in pkg.files:
        shape = f" {f.width}x{f.height}" if f.width else ""
        frames = f", {f.frames} frames, {f.duration_ms} ms" if f.frames > 1 else ""
        reduced = f" (reduced: {'; '.join(f.reduced)})" if f.reduced else ""
        print(f"  {f.name}: {_size_text(len(f.data))}{shape}{frames}{reduced}")
    for note in pkg.notes:
        print(f"  note: {note}")
    print(f"{out / 'manifest.json'}: {len(pkg.files)} files")
    return EXIT_OK


def _cmd_expressions(args: argparse.Namespace) -> int:
    lib = _library(args.expressions)
    shapes = [s for s in lib.shapes.values()]
    print(f"{len(shapes)} basis shapes (ARKit blend shapes; 'Left' is the person's left):")
    width = max(len(s.name) for s in shapes) if shapes else 0
    for s in shapes:
        print(f"  {s.name.ljust(width)}  {s.description}")
    print(f"{len(lib.recipes)} recipes (weighted sums of shapes):")
    width = max((len(n) for n in lib.recipes), default=0)
    for r in lib.recipes.values():
        terms = ", ".join(f"{k} {v:g}" for k, v in r.weights.items() if v)
        print(f"  {r.name.ljust(width)}  {r.description} [{terms}]")
    print(f"{len(lib.clips)} clips:")
    for c in lib.clips.values():
        print(f"  {c.name}  {c.duration:g} s, tracks {', '.join(c.tracks)}: {c.description}")
    return EXIT_OK


def _serve(server: Any, args: argparse.Namespace, what: str) -> int:
    print(f"facesdk {what}: {server.url}")
    print("  (only this machine can open it; Ctrl+C stops the server)", flush=True)
    if not args.no_browser:
        import threading
        import webbrowser

        threading.Timer(0.3, webbrowser.open, args=(server.url,)).start()
    server.serve_forever()
    return EXIT_OK


def _cmd_mark(args: argparse.Namespace) -> int:
    from .web import Server

    if not args.photos.is_dir():
        raise FaceSdkError(f"{args.photos}: not a folder of photos")
    if args.output is not None:
        _writable(args.output, folder=True)
    server = Server(photos=args.photos, out_dir=args.output, port=args.port)
    return _serve(server, args, "mark")


def _cmd_view(args: argparse.Namespace) -> int:
    from .animated import load_model
    from .web import Server

    load_model(args.face)  # a file that is not a facesdk face.glb: one line, exit 2
    return _serve(Server(model=args.face, port=args.port), args, "view")


def _cmd_render(args: argparse.Namespace) -> int:
    from .pipeline import picture_kind, view_camera, write_picture

    output = args.output if args.output is not None else Path(f"{args.view}.png")
    picture_kind(output)
    _writable(output, folder=False)
    from .pipeline import load_face
    from .render import render

    face = load_face(args.face)
    image = render(face, view_camera(args.view, size=args.size), lit=args.lit).rgba
    path = write_picture(output, image)
    print(f"{path}: {args.face} from the {args.view}, {args.size[0]}x{args.size[1]}")
    return EXIT_OK


# -------------------------------------------------------------------------- parser


class _VersionAction(argparse.Action):
    """``--version``, which reads the version from the native module only when asked."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        kwargs.setdefault("help", "print the version and exit")
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_args: Any, **_kwargs: Any) -> None:
        from . import __version__

        print(f"facesdk {__version__}")
        parser.exit()


def _sub(group: Any, name: str, *, help: str, description: str) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = group.add_parser(
        name, help=help, description=description, formatter_class=_Formatter
    )
    return parser


_IPD_HELP = "inter-pupillary distance in mm, 30-100 (overrides marks.json)"
#: The generic head's levels of detail (facesdk.head.DETAILS, not imported: --help must
#: start at once).
_DETAILS = ["phone", "default", "high"]
_FORCE_HELP = (
    "write the result even when the reconstruction did not converge (by default that "
    "is refused, naming the suspect marks)"
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``facesdk`` (exposed for documentation and tests)."""
    parser = _Parser(
        prog="facesdk",
        description="Personalized 3-D faces from five marked photos.",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _sub(
        sub,
        "reconstruct",
        help="3-D feature points and camera poses from marks.json",
        description="Reconstruct the 14 feature points and every photo's camera (paper §2.1) "
        "and write reconstruction.json. A reconstruction that does not converge is refused "
        "(exit 2, naming the suspect marks) unless --force is given.",
    )
    p.add_argument("marks", type=Path, help="marks.json (version 1)")
    p.add_argument(
        "-o", "--output", type=Path, default=Path("reconstruction.json"), help="file to write"
    )
    p.add_argument("--overlay", type=Path, metavar="DIR", help="write one overlay picture per view")
    p.add_argument("--no-refine", action="store_true", help="the paper's iteration alone")
    p.add_argument("--ipd-mm", type=_ipd_mm, metavar="MM", help=_IPD_HELP)
    p.add_argument(
        "--no-photos", action="store_true", help="do not open the photos (width/height required)"
    )
    p.add_argument("--force", action="store_true", help=_FORCE_HELP)
    p.set_defaults(run=_cmd_reconstruct)

    marks = _sub(sub, "marks", help="check and import marks", description="Check and import marks.")
    msub = marks.add_subparsers(dest="marks_command", required=True, metavar="ACTION")
    c = _sub(
        msub,
        "check",
        help="validate marks.json and show which landmark is marked where",
        description="Validate a marks file and print a table of which landmark is marked "
        "in which view.",
    )
    c.add_argument("marks", type=Path, help="marks.json (version 1)")
    c.add_argument("--no-photos", action="store_true", help="do not open the photos")
    c.set_defaults(run=_cmd_marks_check)

    imp = _sub(
        msub,
        "import",
        help="convert annotation-tool output to marks.json",
        description="Convert annotation-tool output to marks.json.",
    )
    isub = imp.add_subparsers(dest="format", required=True, metavar="FORMAT")
    lm = _sub(
        isub,
        "labelme",
        help="LabelMe JSON, one file per photo",
        description="Import LabelMe JSON files (point shapes labelled with landmark names). "
        "Name the files after their views (front.json, right.json, ...) or pass VIEW=FILE. "
        "A photo that a file's imagePath names but that does not exist is left out, with a "
        "warning.",
    )
    lm.add_argument("files", nargs="+", help="FILE or VIEW=FILE")
    lm.add_argument("-o", "--output", type=Path, default=Path("marks.json"), help="file to write")
    lm.add_argument("--ipd-mm", type=_ipd_mm, metavar="MM", help="inter-pupillary distance, 30-100")
    lm.set_defaults(run=_cmd_import_labelme)
    cs = _sub(
        isub,
        "csv",
        help="CSV with the header view,landmark,x,y",
        description="Import a CSV with the header view,landmark,x,y. Each view needs its photo "
        "(VIEW.jpg beside the CSV, or --photo VIEW=FILE) or its size (--size VIEW=WxH).",
    )
    cs.add_argument("csv", type=Path, help="the CSV file")
    cs.add_argument("-o", "--output", type=Path, default=Path("marks.json"), help="file to write")
    cs.add_argument(
        "--photo", action="append", default=[], metavar="VIEW=FILE", help="a view's photo"
    )
    cs.add_argument(
        "--size", action="append", default=[], metavar="VIEW=WxH", help="a view's photo size"
    )
    cs.add_argument("--ipd-mm", type=_ipd_mm, metavar="MM", help="inter-pupillary distance, 30-100")
    cs.set_defaults(run=_cmd_import_csv)

    head = _sub(sub, "head", help="the generic head", description="The project's generic head.")
    hsub = head.add_subparsers(dest="head_command", required=True, metavar="ACTION")
    he = _sub(
        hsub,
        "export",
        help="write the generic head as GLB",
        description="Write the generic head (skin, eyes, optionally the control mesh) as GLB, "
        "with the 14 landmarks in the head node's extras.",
    )
    he.add_argument("output", type=Path, help="the GLB file to write")
    he.add_argument("--with-control-mesh", action="store_true", help="include the control mesh")
    he.add_argument("--detail", choices=_DETAILS, default="default", help="mesh resolution")
    he.set_defaults(run=_cmd_head_export)
    hi = _sub(
        hsub,
        "info",
        help="counts and proportions of the generic head",
        description="Print the counts and proportions of the generic head.",
    )
    hi.add_argument("--detail", choices=_DETAILS, default="default", help="mesh resolution")
    hi.set_defaults(run=_cmd_head_info)

    b = _sub(
        sub,
        "build",
        help="the whole job: marks.json and its photos to a textured face.glb",
        description="Reconstruct (§2.1), adapt the generic head (§2.2-2.4) and make the "
        "texture from the photos that marks.json names (§2.5); write reconstruction.json, "
        "texture.png, face.glb and previews/. Nothing is written when a stage fails, nor "
        "when the reconstruction does not converge (unless --force). On a terminal the "
        "stage is shown on stderr.",
    )
    b.add_argument("marks", type=Path, help="marks.json (version 1) naming the photos")
    b.add_argument(
        "-o", "--output", type=Path, default=Path("out/face"), help="folder to write into"
    )
    b.add_argument(
        "--texture-size",
        type=_texture_size,
        default=2048,
        metavar="N",
        help="side of the texture (a power of two, 64-8192)",
    )
    b.add_argument("--no-refine", action="store_true", help="the paper's iteration alone")
    b.add_argument("--ipd-mm", type=_ipd_mm, metavar="MM", help=_IPD_HELP)
    b.add_argument("--force", action="store_true", help=_FORCE_HELP)
    b.add_argument(
        "--detail",
        choices=_DETAILS,
        default="default",
        help="resolution of the head: phone (about 14k skin vertices, light morph targets "
        "for phones), default (about 30k) or high (about 100k)",
    )
    b.add_argument(
        "--glb-texture-size",
        type=_texture_size,
        default=1024,
        metavar="N",
        help="side of the texture inside face.glb",
    )
    _expressions_option(b)
    b.add_argument(
        "--no-expressions", action="store_true", help="write a still face.glb, no morph targets"
    )
    b.add_argument(
        "--no-outlines",
        action="store_true",
        help="shape the head from the 14 points alone, not also from the photos' outlines",
    )
    b.add_argument(
        "--no-surface",
        action="store_true",
        help="keep the face's surface as the points and outlines shape it, not fitted to "
        "where the photos agree",
    )
    b.add_argument(
        "--no-eyelids",
        action="store_true",
        help="keep the generic head's eye openings, not fitted to the front photo",
    )
    b.add_argument(
        "--no-irises",
        action="store_true",
        help="keep the generic head's irises (12 mm across), not measured in the front photo",
    )
    b.add_argument(
        "--no-registration",
        action="store_true",
        help="blend the photos into the texture as they are, not registered to each other first",
    )
    b.add_argument(
        "--overlay",
        type=Path,
        metavar="DIR",
        help="write the marks and the outlines used (the person's mask) over each photo",
    )
    b.set_defaults(run=_cmd_build)

    c = _sub(
        sub,
        "clip",
        help="one expression clip of a face.glb as a small GLB",
        description="Write a GLB with one clip of a face.glb that build wrote: only the morph "
        "targets the clip uses, a phone-sized texture, quantized and compressed (meshopt). "
        "A clip or expression from --expressions files that face.glb lacks is evaluated on "
        "the model's own rig.",
    )
    c.add_argument("face", type=Path, help="face.glb written by facesdk build")
    c.add_argument("--expression", required=True, metavar="NAME", help="the clip to write")
    c.add_argument(
        "-o", "--output", type=Path, metavar="FILE", help="GLB to write (default: NAME.glb)"
    )
    c.add_argument(
        "--texture-size", type=_texture_size, default=512, metavar="N", help="side of the texture"
    )
    c.add_argument(
        "--texture-format",
        choices=["jpeg", "png", "webp"],
        default="jpeg",
        help="texture image format (webp carries a JPEG fallback)",
    )
    _expressions_option(c)
    c.set_defaults(run=_cmd_clip)

    pk = _sub(
        sub,
        "pack",
        help="expression clips as stickers for messaging apps",
        description="Render expression clips of a face.glb and encode them as every file "
        "the chosen messaging platforms need (WhatsApp and Telegram stickers, iMessage, "
        "Signal and Discord APNG, GIF, the clip's GLB), each within its platform's limits, "
        "with a manifest.json; --batch runs a JSON Lines file of such jobs in a process pool "
        "(the same as facesdk batch).",
    )
    pk.add_argument("face", type=Path, nargs="?", help="face.glb written by facesdk build")
    pk.add_argument(
        "--expression",
        action="append",
        default=[],
        metavar="NAME[,NAME]",
        help="clip(s) to package (repeatable, or comma-separated)",
    )
    pk.add_argument(
        "--all-expressions", action="store_true", help="every clip: a whole sticker pack"
    )
    pk.add_argument(
        "--platform",
        default="whatsapp,telegram,imessage,signal,discord,glb",
        metavar="LIST",
        help="comma-separated: whatsapp, telegram, imessage, signal, discord, gif, glb "
        "(default: all but gif)",
    )
    pk.add_argument(
        "-o", "--output", type=Path, required=True, metavar="DIR", help="folder to write into"
    )
    pk.add_argument("--pack-name", default="My face", help="sticker pack name (WhatsApp)")
    pk.add_argument("--publisher", default="facesdk", help="sticker pack publisher (WhatsApp)")
    pk.add_argument("--batch", type=Path, metavar="JOBS.jsonl", help="a JSON Lines file of jobs")
    _workers_option(pk, "processes for --batch (default: one per core)")
    _expressions_option(pk)
    pk.set_defaults(run=_cmd_pack)

    bt = _sub(
        sub,
        "batch",
        help="run build and pack jobs from a JSON Lines file, here or on a Ray cluster",
        description="Run the build and pack jobs of a JSON Lines file (docs/FORMATS.md, "
        "'Batch jobs') into OUT/<id>/ for each job, OUT a folder or an fsspec URL "
        "(s3://bucket/prefix). Each job's files appear whole with their job.json, or not at "
        "all; a rerun skips the jobs already done, so a stopped batch resumes. One result "
        "line (JSON) per job on stdout; exit code 2 when any job failed.",
    )
    bt.add_argument("jobs", type=Path, help="the jobs file (JSON Lines)")
    bt.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="a folder or an fsspec URL"
    )
    bt.add_argument(
        "--engine",
        choices=["local", "ray", "serial"],
        default="local",
        help="local: a process pool here (default); ray: Ray tasks (pip install "
        "'facesdk[ray]'); serial: one job after another in this process",
    )
    _workers_option(
        bt, "processes (local), or CPUs of the Ray instance it starts (default: one per core)"
    )
    bt.add_argument(
        "--retries",
        type=_number_type("a whole number", int, _check_retries),
        default=2,
        metavar="N",
        help="times a job whose worker died is started again",
    )
    bt.add_argument(
        "--address",
        default=None,
        metavar="URL",
        help="the Ray cluster to run on (ray://host:10001, or auto); default: start one here",
    )
    bt.set_defaults(run=_cmd_batch)

    e = _sub(
        sub,
        "expressions",
        help="list the expression shapes, recipes and clips",
        description="List the basis shapes (the 52 ARKit blend shapes), the recipes (emotions, "
        "visemes, blink) and the clips, with the files given by --expressions added.",
    )
    _expressions_option(e)
    e.set_defaults(run=_cmd_expressions)

    r = _sub(
        sub,
        "render",
        help="render a face.glb from a standard view",
        description="Render a face (the face.glb that build or demo wrote, or the generic "
        "head's GLB) from a standard view, as an RGBA PNG (.png) or a JPEG on white (.jpg).",
    )
    r.add_argument("face", type=Path, help="face.glb")
    r.add_argument(
        "--view", choices=list(STANDARD_VIEWS), default="front", help="direction to look from"
    )
    r.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="FILE",
        help="picture to write, .png or .jpg (default: VIEW.png)",
    )
    r.add_argument(
        "--size",
        type=_picture_size,
        default="512x640",
        metavar="WxH",
        help=f"WIDTHxHEIGHT of the picture, each side 1-{MAX_PICTURE_SIDE}",
    )
    r.add_argument("--lit", action="store_true", help="shade with lights (texture unlit otherwise)")
    r.set_defaults(run=_cmd_render)

    d = _sub(
        sub,
        "demo",
        help="run the whole job on the built-in sample subject",
        description="Photograph the built-in sample subject, build its textured face model "
        "from the photos and marks, write everything and compare with the known truth.",
    )
    d.add_argument(
        "-o", "--output", type=Path, default=Path("out/demo"), help="folder to write into"
    )
    d.add_argument("--seed", type=_seed, default=7, metavar="N", help="which sample person")
    d.add_argument(
        "--texture-size",
        type=_texture_size,
        default=2048,
        metavar="N",
        help="side of the texture (a power of two, 64-8192)",
    )
    d.set_defaults(run=_cmd_demo)

    m = _sub(
        sub,
        "mark",
        help="mark the 14 landmarks on a folder of photos, in the browser",
        description="Serve the marking tool for the photos of a folder on 127.0.0.1 (behind a "
        "random token in its address) and open it in the browser. Every change is saved "
        "next to the photos: marks.draft.json always, marks.json whenever the marks pass "
        "`facesdk marks check`. Its Build button writes the model into --output.",
    )
    m.add_argument("photos", type=Path, help="folder of the photos (JPEG, PNG or WebP)")
    m.add_argument(
        "-o", "--output", type=Path, metavar="DIR", help="the build's folder (default PHOTOS/model)"
    )
    _serve_options(m)
    m.set_defaults(run=_cmd_mark)

    v = _sub(
        sub,
        "view",
        help="look at a face.glb in the browser: expressions, clips, stickers",
        description="Serve the viewer of a face.glb on 127.0.0.1 (behind a random token in its "
        "address) and open it in the browser: orbit and zoom, a slider per expression and "
        "per ARKit shape, the clips, and the messaging stickers of a clip.",
    )
    v.add_argument("face", type=Path, help="face.glb (from facesdk build)")
    _serve_options(v)
    v.set_defaults(run=_cmd_view)
    return parser


def _check_port(value: int) -> int:
    if not 0 <= value <= 65535:
        raise FaceSdkError(f"expected 0-65535 (0: a free port), got {value}")
    return value


_port = _number_type("a port number", int, _check_port)


def _serve_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--port",
        type=_port,
        default=0,
        help="port on 127.0.0.1 (0: a free one)",
    )
    parser.add_argument(
        "--no-browser", action="store_true", help="print the address only; open no browser"
    )


# --------------------------------------------------------------------- entry point


class _StderrHandler(logging.Handler):
    """facesdk's log warnings (a photo the LabelMe importer left out) as
    ``facesdk: warning: ...`` lines on whatever ``sys.stderr`` is when they happen."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"facesdk: warning: {record.getMessage()}", file=sys.stderr)


_HANDLER = _StderrHandler(logging.WARNING)


def _is_panic(exc: BaseException) -> bool:
    # pyo3 raises Rust panics as pyo3_runtime.PanicException, a BaseException; the
    # bindings turn their own into InternalError, but a panic outside them still could.
    kind = type(exc)
    return kind.__name__ == "PanicException" and kind.__module__.startswith("pyo3_runtime")


def _internal_error(exc: BaseException) -> int:
    if os.environ.get("FACESDK_DEBUG"):
        traceback.print_exception(type(exc), exc, exc.__traceback__)
    else:
        what = " ".join(str(exc).split())
        if isinstance(exc, InternalError):  # its message already says it is a bug
            what = what.removeprefix("facesdk bug: ")
        else:
            what = f"{type(exc).__name__}: {what}"
        print(
            f"facesdk: internal error (a bug, please report): {what} "
            "(set FACESDK_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
    return EXIT_INTERNAL


def _broken_pipe() -> int:
    # The reader went away (``| head``): say nothing, and point stdout at /dev/null so
    # that the interpreter's last flush at exit does not fail again (Python's docs,
    # "Note on SIGPIPE").
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass
    return EXIT_BROKEN_PIPE


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facesdk`` script; returns the exit code."""
    logger = logging.getLogger("facesdk")
    if _HANDLER not in logger.handlers:
        logger.addHandler(_HANDLER)
    try:
        args = build_parser().parse_args(argv)
        code: int = args.run(args)
        # A closed pipe shows on the last write; make it happen here, not at exit.
        sys.stdout.flush()
        return code
    except SystemExit as exc:  # --help, --version and usage errors
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            return _broken_pipe()
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except InternalError as exc:  # a FaceSdkError, but a bug (a native panic), not input
        return _internal_error(exc)
    except FaceSdkError as exc:
        message = " ".join(str(exc).split())
        print(f"facesdk: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        return _broken_pipe()
    except KeyboardInterrupt:
        print("facesdk: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug: report it in one line unless debugging
        return _internal_error(exc)
    except BaseException as exc:
        if _is_panic(exc):
            return _internal_error(exc)
        raise


if __name__ == "__main__":
    raise SystemExit(main())
