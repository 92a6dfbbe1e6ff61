"""The whole job: marks and photos in, a textured face model out.

:func:`build` runs every stage on a marks file whose images name their photos:
reconstruction (§2.1), adaptation of the generic head (§2.2–2.4) and the texture
from the photos (§2.5); it writes ``reconstruction.json``, ``texture.png``,
``face.glb`` and a preview per photo. :func:`load_face` reads a written ``face.glb``
back for :func:`facesdk.render`, and :func:`view_camera` gives the standard views
around a head.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ._io import check_writable, encode_image, write_bytes_atomic
from ._memory import release_free_memory
from ._views import STANDARD_VIEWS
from .adapt import adapt
from .animated import model_glb, still_glb
from .errors import ExportError, ReconstructionError, RenderError
from .eyelids import fit_eyelids
from .head import SurfaceMesh
from .irises import fit_irises
from .marks import Subject, check_ipd_mm, load_marks
from .model import FaceModel
from .photos import PhotoFiles, load_photo
from .reconstruct import Reconstruction, reconstruct
from .render import Camera, SkinTexture, render
from .texture import build_texture, check_texture_size

if TYPE_CHECKING:
    from .expressions import Library

__all__ = [
    "BUILD_STAGES",
    "STANDARD_VIEWS",
    "BuildResult",
    "LoadedFace",
    "build",
    "convergence_problem",
    "describe_solution",
    "load_face",
    "view_camera",
    "write_picture",
]

#: The stages :func:`build` reports to its ``progress`` callback, in order (``eyelids``,
#: ``irises`` and ``texture`` only when the marks name photos, ``previews`` only when
#: asked for).
BUILD_STAGES = (
    "reconstruct",
    "adapt",
    "eyelids",
    "irises",
    "texture",
    "expressions",
    "previews",
    "export",
    "write",
)
#: Largest side of a picture :func:`view_camera` frames (the renderer's limit).
MAX_PICTURE_SIDE = 16384


@dataclass(frozen=True, repr=False)
class BuildResult:
    """What :func:`build` made and wrote."""

    reconstruction: Reconstruction
    model: FaceModel
    reconstruction_path: Path
    glb_path: Path
    texture_path: Path | None
    previews: list[Path] = field(default_factory=list)

    def __repr__(self) -> str:
        # The default repr prints every vertex and texel of the model.
        rec = self.reconstruction
        tex = self.model.texture
        texture = (
            f"{str(self.texture_path)!r} ({tex.size}x{tex.size})"
            if self.texture_path is not None and tex is not None
            else "None (untextured)"
        )
        previews = (
            f"{len(self.previews)} in {str(self.previews[0].parent)!r}" if self.previews else "none"
        )
        return (
            "BuildResult(\n"
            f"  reconstruction_path={str(self.reconstruction_path)!r},\n"
            f"  glb_path={str(self.glb_path)!r},\n"
            f"  texture_path={texture},\n"
            f"  previews={previews},\n"
            f"  rms_px={rec.rms_px:.2f}, converged={rec.converged}, "
            f"suspect_marks={len(rec.suspect_marks)},\n"
            ")"
        )


def write_png(path: str | os.PathLike[str], image: NDArray[np.uint8]) -> Path:
    """Write an RGB or RGBA image as PNG, atomically."""
    return write_bytes_atomic(path, encode_image(image, "png"))


#: Picture formats :func:`write_picture` writes, by file suffix.
PICTURE_SUFFIXES = {".png": "png", ".jpg": "jpeg", ".jpeg": "jpeg"}


def picture_kind(path: str | os.PathLike[str]) -> str:
    """``"png"`` or ``"jpeg"``, from the suffix of ``path`` (any case); else an
    :class:`~facesdk.errors.ExportError` naming the path and the suffixes known."""
    suffix = Path(path).suffix.lower()
    if suffix not in PICTURE_SUFFIXES:
        raise ExportError(
            f"{path}: unknown picture format {suffix or '(no suffix)'!r}; "
            f"name the file {', '.join(PICTURE_SUFFIXES)}"
        )
    return PICTURE_SUFFIXES[suffix]


def write_picture(
    path: str | os.PathLike[str],
    rgba: NDArray[np.uint8],
    *,
    background: tuple[int, int, int] = (255, 255, 255),
    quality: int = 92,
) -> Path:
    """Write an RGBA rendering as PNG (with its alpha) or JPEG (over ``background``,
    since JPEG has no alpha), as the suffix of ``path`` says, atomically."""
    kind = picture_kind(path)
    if kind == "png":
        return write_png(path, rgba)
    alpha = rgba[..., 3:4].astype(np.float32) / 255.0
    flat = rgba[..., :3] * alpha + np.asarray(background, np.float32) * (1.0 - alpha)
    image = np.clip(np.rint(flat), 0, 255).astype(np.uint8)
    return write_bytes_atomic(path, encode_image(image, "jpeg", quality=quality))


def subject_photos(subject: Subject) -> dict[str, NDArray[np.uint8]]:
    """The RGB photos of a subject's five views, by view name (``extra`` photos, which
    belong to no texture region, are left out)."""
    return {
        view.view: load_photo(view.file)
        for view in subject.views
        if view.file is not None and view.view != "extra"
    }


def subject_photo_files(subject: Subject) -> PhotoFiles:
    """The photos of :func:`subject_photos` as a :class:`~facesdk.photos.PhotoFiles`:
    each decoded when it is looked up, none kept in memory."""
    return PhotoFiles(
        {
            view.view: view.file
            for view in subject.views
            if view.file is not None and view.view != "extra"
        }
    )


def subject_masks(subject: Subject) -> dict[str, NDArray[np.uint8]]:
    """The user's own person masks (``images[].mask``), grey, by view name."""
    out = {}
    for view in subject.views:
        if view.mask is not None and view.view != "extra":
            out[view.view] = load_photo(view.mask).max(axis=2)
    return out


def _outline_photos(
    photos: PhotoFiles, rec: Reconstruction, *, surface: bool = True
) -> dict[str, NDArray[np.uint8]]:
    """The photos at the size the adaptation works at, each decoded and shrunk in turn
    (:func:`facesdk.stereo.fit_surface`'s, or without it
    :func:`facesdk.silhouette.fit_outlines`'s, which shrinks them further itself;
    shrunk here, the full photos are never held together)."""
    from . import silhouette, stereo  # noqa: PLC0415

    shrink = stereo.work_photo if surface else silhouette.work_photo
    cameras = {view.view: view for view in rec.views}
    return {name: shrink(photos[name], cameras[name]) for name in photos if name in cameras}


def describe_solution(rec: Reconstruction) -> str:
    """One line on how a reconstruction was reached: its rms, the iterations, whether
    the refinement ran, and whether the solution converged ("+ refinement" only when
    the refinement ran and converged)."""
    text = f"rms {rec.rms_px:.2f} px, {rec.iterations} iterations"
    if not rec.refined:
        return (
            text
            + " (the paper's method alone), "
            + ("converged" if rec.converged else "did not converge")
        )
    if rec.converged:
        return text + f" + refinement ({rec.refine_iterations} steps), converged"
    return text + f", refinement did not converge ({rec.refine_iterations} steps)"


def _suspect_list(rec: Reconstruction, limit: int = 5) -> str:
    items = [
        f"{s['view']} {s['landmark']} ({float(s['residual_px']):.1f} px)"
        for s in rec.suspect_marks[:limit]
    ]
    more = len(rec.suspect_marks) - limit
    return ", ".join(items) + (f" and {more} more" if more > 0 else "")


def convergence_problem(rec: Reconstruction, source: str) -> str | None:
    """Why a model must not be made from ``rec`` (one line, naming the suspect marks
    and the way to override), or None when it converged."""
    if rec.converged:
        return None
    suspects = (
        f"suspect marks: {_suspect_list(rec)}; check them in the photos, move or delete them"
        if rec.suspect_marks
        else "no single mark stands out; check the marks and the view names"
    )
    steps = f" and {rec.refine_iterations} refinement steps" if rec.refined else ""
    return (
        f"{source}: the reconstruction did not converge (rms {rec.rms_px:.2f} px after "
        f"{rec.iterations} iterations{steps}); {suspects}; or pass --force (force=True) to "
        "use it anyway"
    )


def build(
    marks: str | os.PathLike[str] | Subject | dict[str, Any],
    out_dir: str | os.PathLike[str],
    *,
    texture_size: int = 2048,
    refine: bool = True,
    ipd_mm: float | None = None,
    previews: bool = True,
    force: bool = False,
    base_dir: str | os.PathLike[str] | None = None,
    progress: Callable[[str], None] | None = None,
    detail: str = "default",
    expressions: bool = True,
    library: Library | None = None,
    glb_texture_size: int = 1024,
    outlines: bool = True,
    surface: bool = True,
    eyelids: bool = True,
    irises: bool = True,
    registration: bool = True,
) -> BuildResult:
    """Reconstruct, adapt and texture a face from a marks file and its photos, and give
    it its expressions.

    Writes into ``out_dir``: ``reconstruction.json``, ``texture.png`` (when the marks
    name photos), ``face.glb`` (textured when there is a texture; with every expression
    of ``library`` as morph targets and every clip as an animation, see
    :func:`facesdk.animated.model_glb`) and ``previews/NN_view.png`` (the model rendered
    with each photo's camera). Every stage runs before the first file is written, so an
    error leaves nothing behind.

    Parameters
    ----------
    marks
        A ``marks.json`` path, a dict in that format (relative ``file`` entries resolved
        against ``base_dir``, default the current folder) or a :class:`~facesdk.Subject`.
    force
        Make the model even when the reconstruction did not converge (by default that
        is a :class:`~facesdk.errors.ReconstructionError` naming the suspect marks).
    progress
        Called with each stage's name (:data:`BUILD_STAGES`) as it starts.
    detail
        The generic head's resolution: ``"phone"``, ``"default"`` or ``"high"``.
    expressions, library
        Evaluate the expressions (default: the built-in library) and animate the GLB.
    glb_texture_size
        Side of the texture in ``face.glb`` (``texture.png`` keeps ``texture_size``).
    outlines
        Fit the head to the person's outline in each photo (:mod:`facesdk.silhouette`;
        the masks of ``images[].mask``, else GrabCut): the skull's height and length,
        the forehead, nose bridge, jaw line and chin beyond what the 14 points say.
        The report is ``result.model.outlines``.
    surface
        Fit the face's surface to where the photos agree (:mod:`facesdk.stereo`): how
        full the cheeks are, how deep the eyes sit, beyond what the 14 points and the
        outlines say. The report is ``result.model.surface``.
    eyelids
        Fit each eye's lids to the front photo (:func:`facesdk.fit_eyelids`): the
        generic head's eyes stand wider open than most people's. The report is
        ``result.model.eyelids``.
    irises
        Measure the irises in the front photo and give the model's eyes irises of that
        size (:func:`facesdk.fit_irises`; the generic head's are 12 mm across). The
        report is ``result.model.irises``.
    registration
        Register the photos' contributions to the texture to each other (the front
        photo's first) before they are blended (:mod:`facesdk.registration`), so that
        skin a few millimetres off the person's does not double features along the
        seams between photos. The report is ``result.model.texture.registration``.

    Raises
    ------
    FaceSdkError
        Any stage's error, naming the file and field at fault.
    """
    folder = Path(out_dir)
    check_texture_size(texture_size)
    check_texture_size(glb_texture_size)
    if ipd_mm is not None:
        ipd_mm = check_ipd_mm(ipd_mm)
    check_writable(folder, folder=True)
    subject = marks if isinstance(marks, Subject) else load_marks(marks, base_dir=base_dir)
    stage = progress or (lambda _name: None)

    stage("reconstruct")
    rec = reconstruct(subject, refine=refine, ipd_mm=ipd_mm)
    problem = convergence_problem(rec, subject.source)
    if problem is not None and not force:
        raise ReconstructionError(problem)
    stage("adapt")
    # Each photo is decoded twice, never all at once at full size: here, shrunk to the
    # size the outlines are found at, and in the texture step, one at a time.
    photos = subject_photo_files(subject)
    masks = subject_masks(subject) if outlines else {}
    outline_photos = _outline_photos(photos, rec, surface=surface) if outlines or surface else None
    model = adapt(
        rec,
        detail=detail,
        photos=outline_photos,
        masks=masks,
        outlines=outlines,
        stereo=surface,
    )
    del outline_photos
    release_free_memory()
    # The eyes' fits read the front photo at its full size, each in turn.
    front = next((v for v in rec.views if v.view == "front"), None)
    for name, wanted, fit in (("eyelids", eyelids, fit_eyelids), ("irises", irises, fit_irises)):
        if photos and wanted:
            stage(name)
            if front is not None and "front" in photos:
                model = fit(model, front, photos["front"])
            release_free_memory()
    texture_png = None
    if photos:
        stage("texture")
        texture = build_texture(model, rec.views, photos, size=texture_size, register=registration)
        model = model.with_texture(texture)
        texture_png = encode_image(texture.image, "png")
        del texture
        release_free_memory()
    if expressions:
        stage("expressions")
        model = model.with_expressions(library=library)
    shots: list[tuple[str, bytes]] = []
    if previews:
        stage("previews")
        for i, view in enumerate(rec.views):
            scale = min(1.0, 800 / max(view.width, view.height))
            size = (max(1, round(view.width * scale)), max(1, round(view.height * scale)))
            small = Camera(view.rotation, view.translation, view.focal_px * scale, size[0], size[1])
            shots.append((f"{i:02d}_{view.view}.png", encode_image(render(model, small).rgba)))

    stage("export")
    if model.morphs is not None:
        glb = model_glb(model, library=library, texture_size=glb_texture_size)
    else:
        glb = still_glb(model)
    stage("write")
    rec_path = rec.save(folder / "reconstruction.json")
    texture_path = None
    if texture_png is not None:
        texture_path = write_bytes_atomic(folder / "texture.png", texture_png)
    glb_path = write_bytes_atomic(folder / "face.glb", glb)
    written = [write_bytes_atomic(folder / "previews" / name, data) for name, data in shots]
    return BuildResult(rec, model, rec_path, glb_path, texture_path, written)


def _check_size(size: Sequence[object]) -> tuple[int, int]:
    if len(size) != 2 or not all(
        isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_PICTURE_SIDE for n in size
    ):
        raise RenderError(
            f"size: expected (width, height), whole numbers from 1 to {MAX_PICTURE_SIDE}, "
            f"got {tuple(size)!r}"
        )
    return int(size[0]), int(size[1])  # type: ignore[call-overload]


def view_camera(
    name: str, *, size: tuple[int, int] = (512, 640), distance_m: float = 0.7
) -> Camera:
    """A camera of :data:`STANDARD_VIEWS` looking at a head in its own frame (+Y up, +Z
    out of the face), framing the head at ``distance_m``."""
    if name not in STANDARD_VIEWS:
        raise RenderError(f"view {name!r}: expected one of {', '.join(STANDARD_VIEWS)}")
    width, height = _check_size(size)
    if not (isinstance(distance_m, (int, float)) and math.isfinite(distance_m) and distance_m > 0):
        raise RenderError(f"distance_m: expected a positive number of metres, got {distance_m!r}")
    yaw, pitch = (math.radians(a) for a in STANDARD_VIEWS[name])
    direction = np.array(
        [math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)]
    )
    target = np.array([0.0, -0.02, -0.04])
    # A head about 0.3 m tall fills 90 % of the frame's height.
    focal = 0.9 * height * distance_m / 0.3
    eye = target + distance_m * direction
    return Camera.look_at(
        [float(c) for c in eye],
        [float(c) for c in target],
        focal_px=focal,
        width=width,
        height=height,
    )


@dataclass(frozen=True, eq=False, repr=False)
class LoadedFace:
    """A face read back from a GLB that facesdk wrote: enough to render it."""

    geometry: SurfaceMesh
    eyes: dict[str, SurfaceMesh]
    texture: SkinTexture | None
    mouth: dict[str, SurfaceMesh] = field(default_factory=dict)

    def __repr__(self) -> str:
        texture = "untextured"
        if self.texture is not None:
            h, w = np.shape(self.texture.image)[:2]
            texture = f"texture {w}x{h}"
        return (
            f"LoadedFace({len(self.geometry.vertices)} skin vertices, {texture}, "
            f"eyes {sorted(self.eyes)}, mouth {sorted(self.mouth)})"
        )


def load_face(path: str | os.PathLike[str]) -> Any:
    """Read a face to render: a ``face.glb`` that ``facesdk build`` wrote as the
    :class:`~facesdk.FaceModel` it holds (:func:`facesdk.load_model`, expressions
    included), any other GLB with a ``head`` mesh (the generic head's) as its skin,
    eyes and texture."""
    import trimesh  # noqa: PLC0415

    file = Path(path)
    if not file.is_file():
        raise ExportError(f"{file}: no such file")
    from .animated import is_model_glb, load_model  # noqa: PLC0415

    if is_model_glb(file):
        return load_model(file)
    try:
        scene = trimesh.load(str(file), force="scene", process=False)
    except Exception as exc:  # trimesh raises many kinds on a damaged file
        raise ExportError(f"{file}: not a readable GLB ({exc})") from None
    meshes: dict[str, Any] = dict(getattr(scene, "geometry", {}))
    if "head" not in meshes:
        raise ExportError(f"{file}: no mesh named 'head' (not a facesdk face)")

    def surface(mesh: Any) -> SurfaceMesh:
        uv = getattr(mesh.visual, "uv", None)
        uvs = np.zeros((len(mesh.vertices), 2)) if uv is None else np.asarray(uv).copy()
        # trimesh flips v to OpenGL's convention; glTF's is v down.
        if uv is not None:
            uvs[:, 1] = 1.0 - uvs[:, 1]
        return SurfaceMesh(
            np.asarray(mesh.vertices, np.float32),
            np.asarray(mesh.faces, np.uint32),
            np.asarray(mesh.vertex_normals, np.float32),
            uvs.astype(np.float32),
        )

    head = meshes["head"]
    material = getattr(head.visual, "material", None)
    picture = getattr(material, "baseColorTexture", None)
    texture = None
    iris = None
    iris_mesh = meshes.get("right_iris")
    if iris_mesh is not None:
        factor = getattr(getattr(iris_mesh.visual, "material", None), "baseColorFactor", None)
        if factor is not None:
            iris = np.asarray(factor[:3], np.float64) / 255.0
    if picture is not None:
        texture = SkinTexture(np.asarray(picture.convert("RGB"), np.uint8), iris)
    parts = {name: surface(m) for name, m in meshes.items() if name != "head" and "_" in name}
    eyes = {n: m for n, m in parts.items() if not n.startswith("mouth_")}
    mouth = {n: m for n, m in parts.items() if n.startswith("mouth_")}
    return LoadedFace(surface(head), eyes, texture, mouth)
