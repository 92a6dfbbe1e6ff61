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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ._io import encode_image, write_bytes_atomic
from .adapt import adapt
from .errors import ExportError
from .head import SurfaceMesh
from .marks import Subject, load_marks
from .model import FaceModel
from .photos import load_photo
from .reconstruct import Reconstruction, reconstruct
from .render import Camera, SkinTexture, render
from .texture import build_texture, check_texture_size

__all__ = ["STANDARD_VIEWS", "BuildResult", "LoadedFace", "build", "load_face", "view_camera"]

#: Standard preview directions: (yaw, pitch) in degrees, yaw toward the person's left.
STANDARD_VIEWS = {
    "front": (0.0, 0.0),
    "right": (-90.0, 0.0),
    "left": (90.0, 0.0),
    "forehead": (0.0, 35.0),
    "chin": (0.0, -35.0),
    "three-quarter-right": (-40.0, 5.0),
    "three-quarter-left": (40.0, 5.0),
}


@dataclass(frozen=True)
class BuildResult:
    """What :func:`build` made and wrote."""

    reconstruction: Reconstruction
    model: FaceModel
    reconstruction_path: Path
    glb_path: Path
    texture_path: Path | None
    previews: list[Path] = field(default_factory=list)


def write_png(path: str | os.PathLike[str], image: NDArray[np.uint8]) -> Path:
    """Write an RGB or RGBA image as PNG, atomically."""
    return write_bytes_atomic(path, encode_image(image, "png"))


def subject_photos(subject: Subject) -> dict[str, NDArray[np.uint8]]:
    """The RGB photos of a subject's five views, by view name (``extra`` photos, which
    belong to no texture region, are left out)."""
    out = {}
    for view in subject.views:
        if view.file is not None and view.view != "extra":
            out[view.view] = np.asarray(
                cv2.cvtColor(load_photo(view.file), cv2.COLOR_BGR2RGB), np.uint8
            )
    return out


def build(
    marks: str | os.PathLike[str] | Subject,
    out_dir: str | os.PathLike[str],
    *,
    texture_size: int = 2048,
    refine: bool = True,
    ipd_mm: float | None = None,
    previews: bool = True,
) -> BuildResult:
    """Reconstruct, adapt and texture a face from a marks file and its photos.

    Writes into ``out_dir``: ``reconstruction.json``, ``texture.png`` (when the marks
    name photos), ``face.glb`` (textured when there is a texture) and
    ``previews/NN_view.png`` (the model rendered with each photo's camera).

    Raises
    ------
    FaceSdkError
        Any stage's error, naming the file and field at fault.
    """
    folder = Path(out_dir)
    check_texture_size(texture_size)
    subject = marks if isinstance(marks, Subject) else load_marks(marks)
    rec = reconstruct(subject, refine=refine, ipd_mm=ipd_mm)
    rec_path = rec.save(folder / "reconstruction.json")
    model = adapt(rec)
    photos = subject_photos(subject)
    texture_path = None
    if photos:
        texture = build_texture(model, rec.views, photos, size=texture_size)
        model = model.with_texture(texture)
        texture_path = write_png(folder / "texture.png", texture.image)
    glb_path = model.write_glb(folder / "face.glb")
    written = []
    if previews:
        for i, view in enumerate(rec.views):
            scale = min(1.0, 800 / max(view.width, view.height))
            size = (max(1, round(view.width * scale)), max(1, round(view.height * scale)))
            small = Camera(view.rotation, view.translation, view.focal_px * scale, size[0], size[1])
            image = render(model, small).rgba
            written.append(write_png(folder / "previews" / f"{i:02d}_{view.view}.png", image))
    return BuildResult(rec, model, rec_path, glb_path, texture_path, written)


def view_camera(
    name: str, *, size: tuple[int, int] = (512, 640), distance_m: float = 0.7
) -> Camera:
    """A camera of :data:`STANDARD_VIEWS` looking at a head in its own frame (+Y up, +Z
    out of the face), framing the head at ``distance_m``."""
    if name not in STANDARD_VIEWS:
        raise ExportError(f"view {name!r}: expected one of {', '.join(STANDARD_VIEWS)}")
    yaw, pitch = (math.radians(a) for a in STANDARD_VIEWS[name])
    direction = np.array(
        [math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)]
    )
    target = np.array([0.0, -0.02, -0.04])
    width, height = size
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


@dataclass(frozen=True, eq=False)
class LoadedFace:
    """A face read back from a GLB that facesdk wrote: enough to render it."""

    geometry: SurfaceMesh
    eyes: dict[str, SurfaceMesh]
    texture: SkinTexture | None
    mouth: dict[str, SurfaceMesh] = field(default_factory=dict)
    targets: dict[str, NDArray[np.float32]] = field(default_factory=dict)


def load_face(path: str | os.PathLike[str]) -> LoadedFace:
    """Read the skin, eyes and texture of a ``face.glb`` (or the generic head's GLB)."""
    import trimesh  # noqa: PLC0415

    file = Path(path)
    if not file.is_file():
        raise ExportError(f"{file}: no such file")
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
