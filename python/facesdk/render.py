"""Software rendering of meshes (the native crate ``facesdk-render``).

Renders use the cameras of the reconstruction (``X_cam = R X + t``, x right, y down,
``u = f x / z + width / 2``), so a mesh can be drawn exactly as a photo saw it. Besides
the antialiased RGBA image (transparent background), every render returns a visibility
buffer: the triangle, its barycentric weights and the depth at each pixel centre, for
the texture step and other visibility queries.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._colour import srgb8
from .errors import ExportError

__all__ = ["Camera", "CameraLike", "Rendering", "SkinTexture", "render", "render_mesh"]


class CameraLike(Protocol):
    """Anything with a reconstruction camera's fields, such as a :class:`ViewPose`."""

    @property
    def rotation(self) -> NDArray[np.float64]: ...
    @property
    def translation(self) -> NDArray[np.float64]: ...
    @property
    def focal_px(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in the reconstruction's conventions (``X_cam = R X + t``)."""

    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    focal_px: float
    width: int
    height: int

    @classmethod
    def look_at(
        cls,
        eye: Sequence[float],
        target: Sequence[float],
        *,
        focal_px: float,
        width: int,
        height: int,
    ) -> Camera:
        """A camera at ``eye`` looking at ``target``, the head frame's +Y up in the image."""
        e, t = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
        z = t - e
        z /= np.linalg.norm(z)
        x = np.cross([0.0, -1.0, 0.0], z)
        if np.linalg.norm(x) < 1e-9:
            raise ExportError(
                "look_at: the view direction is vertical; the image's up is undefined"
            )
        x /= np.linalg.norm(x)
        rotation = np.stack([x, np.cross(z, x), z])
        return cls(rotation, -rotation @ e, float(focal_px), int(width), int(height))


@dataclass(frozen=True)
class Rendering:
    """A render and its visibility buffer.

    Attributes
    ----------
    rgba : (h, w, 4) uint8
        sRGB colour; alpha is the covered fraction of the pixel.
    triangle : (h, w) int32
        Triangle seen at the pixel centre, −1 for background.
    barycentric : (h, w, 2) float32
        Weights of the triangle's second and third corners at the pixel centre.
    depth : (h, w) float32
        Camera-frame z at the pixel centre, +inf for background.
    """

    rgba: NDArray[np.uint8]
    triangle: NDArray[np.int32]
    barycentric: NDArray[np.float32]
    depth: NDArray[np.float32]


def _array(a: ArrayLike, cols: int, what: str) -> NDArray[np.float32]:
    arr = np.asarray(a)
    if arr.ndim != 2 or arr.shape[1] != cols or arr.dtype.kind not in "fiu":
        raise ExportError(f"{what}: expected a real array of shape (n, {cols}), got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def render_mesh(
    positions: ArrayLike,
    triangles: ArrayLike,
    camera: CameraLike,
    *,
    size: tuple[int, int] | None = None,
    normals: ArrayLike | None = None,
    uvs: ArrayLike | None = None,
    texture: ArrayLike | None = None,
    color: Sequence[float] = (0.8, 0.8, 0.8),
    specular: float = 0.05,
    supersample: int = 2,
    ambient: float = 0.2,
    lights: Sequence[tuple[Sequence[float], float]] | None = None,
    cull_back_faces: bool = True,
) -> Rendering:
    """Render a triangle mesh as ``camera`` sees it.

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int, counter-clockwise seen from outside
    camera
        A :class:`~facesdk.ViewPose` or anything with ``rotation``, ``translation``,
        ``focal_px``, ``width`` and ``height``.
    size
        (width, height) of the output; the focal length scales with it. Default: the
        camera's own size.
    normals : (n, 3) float, optional (smooth shading; flat without)
    uvs : (n, 2) float, glTF convention (v down), needed with ``texture``
    texture : (h, w, 3 or 4) uint8, RGB(A), sRGB
    supersample
        Samples per pixel along each axis: 2 is 4× antialiasing.
    lights
        (direction in the camera frame, intensity) pairs; a key and a fill light by
        default.
    """
    pos = _array(positions, 3, "positions")
    tri = np.asarray(triangles)
    if (
        tri.ndim != 2
        or tri.shape[1] != 3
        or tri.dtype.kind not in "iu"
        or (tri.size and tri.min() < 0)
    ):
        raise ExportError("triangles: expected non-negative integer indices of shape (m, 3)")
    width, height = (camera.width, camera.height) if size is None else size
    scale = width / camera.width
    if size is not None and abs(height / camera.height - scale) > 1e-6:
        raise ExportError(f"size {width}x{height} does not keep the camera's aspect ratio")
    tex = None
    if texture is not None:
        tex = np.ascontiguousarray(np.asarray(texture), dtype=np.uint8)
        if tex.ndim != 3 or tex.shape[2] not in (3, 4):
            raise ExportError(f"texture: expected (h, w, 3 or 4) uint8, got {tex.shape}")
    try:
        rgba, triangle, bary, depth = _core.render_mesh(
            pos,
            np.ascontiguousarray(tri, dtype=np.uint32),
            np.ascontiguousarray(camera.rotation, dtype=np.float32),
            [float(c) for c in np.asarray(camera.translation, dtype=np.float64)],
            float(camera.focal_px) * scale,
            int(width),
            int(height),
            normals=None if normals is None else _array(normals, 3, "normals"),
            uvs=None if uvs is None else _array(uvs, 2, "uvs"),
            texture=tex,
            color=[float(c) for c in color][:3],
            specular=float(specular),
            supersample=int(supersample),
            ambient=float(ambient),
            lights=None
            if lights is None
            else [([float(x) for x in d], float(i)) for d, i in lights],
            cull_back_faces=cull_back_faces,
        )
    except (_core.ExportInputError, _core.RigInputError) as exc:
        raise ExportError(f"render: {exc}") from None
    return Rendering(rgba, triangle, bary, depth)


def _atlas(
    texture: Any, colours: Mapping[str, Sequence[float]], parts: Sequence[str]
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """Skin, eyes and mouth in one pass need one texture: the skin's (or a texel of the
    skin colour) with one more row holding the other parts' colours, ``parts`` side by
    side between ``edges``."""
    from .head import SKIN  # noqa: PLC0415

    if texture is not None:
        skin_tex = np.asarray(texture.image, np.uint8)[..., :3]
    else:
        skin_tex = np.array([[srgb8(SKIN[:3])]], np.uint8)
    if skin_tex.shape[1] < len(parts):
        skin_tex = np.repeat(skin_tex, -(-len(parts) // skin_tex.shape[1]), axis=1)
    width = skin_tex.shape[1]
    edges = np.linspace(0, width, len(parts) + 1).round().astype(np.int64)
    part_row = np.zeros((1, width, 3), np.uint8)
    for k, part in enumerate(parts):
        part_row[0, edges[k] : edges[k + 1]] = srgb8(colours[part][:3])
    return np.concatenate([skin_tex, part_row], axis=0), edges


@dataclass(frozen=True, eq=False)
class SkinTexture:
    """A skin texture image (sRGB, in the skin's UV layout) and the irises' linear
    colour: what :func:`render` reads from a model's ``texture``."""

    image: NDArray[np.uint8]
    iris_colour: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class _Scene:
    """What a model's renders share, whatever the camera and expression: every part's
    triangles (as one mesh after the skin's vertices), UVs into one atlas, and the
    positions and normals of the parts other than the skin."""

    key: tuple[int, tuple[str, ...]]
    sources: tuple[Any, ...]
    faces: NDArray[np.uint32]
    uvs: NDArray[np.float32]
    positions: NDArray[np.float32]
    normals: NDArray[np.float32]
    atlas: NDArray[np.uint8]
    skin_faces: int


#: The scenes of the models rendered last, newest last. An entry holds its sources, so
#: their ids cannot be reused while it is here.
_SCENES: list[_Scene] = []
_SCENES_KEPT = 4
#: Renders release the GIL while they draw: threads may look scenes up at once.
_SCENES_LOCK = threading.Lock()


def _scene(model: Any) -> _Scene:
    """The model's :class:`_Scene`, made once for the arrays it comes from: frames of one
    face (any camera, any expression weights) reuse it. A model's arrays are taken as
    immutable, as its frozen dataclass says; a new model (``dataclasses.replace``) or a
    new texture makes a new scene."""
    from .head import EYE_COLOURS, MOUTH_COLOURS  # noqa: PLC0415

    g = model.geometry
    texture = getattr(model, "texture", None)
    extras = {**(getattr(model, "eyes", None) or {}), **(getattr(model, "mouth", None) or {})}
    key = (len(g.vertices), tuple(extras))
    sources = (g.faces, g.uvs, texture, *extras.values())
    with _SCENES_LOCK:
        for k, scene in enumerate(_SCENES):
            if scene.key == key and all(
                a is b for a, b in zip(scene.sources, sources, strict=True)
            ):
                _SCENES.append(_SCENES.pop(k))
                return scene
    colours = {**EYE_COLOURS, **MOUTH_COLOURS}
    if texture is not None and texture.iris_colour is not None:
        colours["iris"] = (*texture.iris_colour, 1.0)
    parts = ("sclera", "iris", "pupil", "teeth", "cavity")
    atlas, edges = _atlas(texture, colours, parts)
    rows, width = atlas.shape[0] - 1, atlas.shape[1]
    squeeze = rows / (rows + 1)
    f_parts = [np.asarray(g.faces, np.int64)]
    uv_parts = [np.asarray(g.uvs, np.float32) * np.array([1.0, squeeze], np.float32)]
    v_parts, n_parts = [np.zeros((0, 3), np.float32)], [np.zeros((0, 3), np.float32)]
    offset = len(g.vertices)
    for name, mesh in extras.items():
        k = parts.index(name.split("_")[1])
        n = len(mesh.vertices)
        u = (edges[k] + edges[k + 1]) / 2 / width
        v_parts.append(np.asarray(mesh.vertices, np.float32))
        f_parts.append(np.asarray(mesh.faces, np.int64) + offset)
        n_parts.append(np.asarray(mesh.normals, np.float32))
        uv_parts.append(np.tile(np.array([u, (rows + 0.5) / (rows + 1)], np.float32), (n, 1)))
        offset += n
    scene = _Scene(
        key=key,
        sources=sources,
        faces=np.ascontiguousarray(np.concatenate(f_parts), dtype=np.uint32),
        uvs=np.ascontiguousarray(np.concatenate(uv_parts), dtype=np.float32),
        positions=np.ascontiguousarray(np.concatenate(v_parts), dtype=np.float32),
        normals=np.ascontiguousarray(np.concatenate(n_parts), dtype=np.float32),
        atlas=atlas,
        skin_faces=len(g.faces),
    )
    with _SCENES_LOCK:
        _SCENES.append(scene)
        del _SCENES[:-_SCENES_KEPT]
    return scene


def render(
    model: Any,
    camera: CameraLike,
    *,
    size: tuple[int, int] | None = None,
    weights: Mapping[str, float] | None = None,
    lit: bool = False,
    supersample: int = 2,
    ambient: float | None = None,
    lights: Sequence[tuple[Sequence[float], float]] | None = None,
    specular: float | None = None,
) -> Rendering:
    """Render a :class:`~facesdk.FaceModel` (skin with its texture, and the eyes) as
    ``camera`` sees it; RGBA with a transparent background, and the skin's visibility
    buffer.

    Parameters
    ----------
    model
        A FaceModel; untextured skin gets the generic skin colour.
    camera
        A reconstruction's view or a :class:`Camera`.
    size
        (width, height) of the output, keeping the camera's aspect; default its own.
    weights
        Morph-target weights by name (the model's ``targets``), for expressions.
    lit
        Shade with the default lights. Off by default: a texture from photos already
        holds the light the photos were taken in.
    ambient, lights, specular
        Shading of every part, overriding what ``lit`` chooses (as in
        :func:`render_mesh`).
    """
    g = model.geometry
    positions = np.asarray(g.vertices, np.float32)
    if weights:
        targets = getattr(model, "targets", {}) or {}
        unknown = sorted(set(weights) - set(targets))
        if unknown:
            raise ExportError(f"weights: the model has no morph targets {unknown}")
        positions = positions + sum(
            float(w) * np.asarray(targets[name], np.float32) for name, w in weights.items()
        )
    shading: dict[str, Any] = (
        {"specular": 0.05} if lit else {"specular": 0.0, "ambient": 1.0, "lights": []}
    )
    for key, value in (("ambient", ambient), ("lights", lights), ("specular", specular)):
        if value is not None:
            shading[key] = value
    scene = _scene(model)
    out = render_mesh(
        np.concatenate([positions, scene.positions]),
        scene.faces,
        camera,
        size=size,
        normals=np.concatenate([np.asarray(g.normals, np.float32), scene.normals]),
        uvs=scene.uvs,
        texture=scene.atlas,
        color=(1.0, 1.0, 1.0),
        supersample=supersample,
        **shading,
    )
    # The visibility buffer names skin triangles only (eye triangles read as -1).
    triangle = np.where(out.triangle < scene.skin_faces, out.triangle, -1).astype(np.int32)
    return Rendering(out.rgba, triangle, out.barycentric, out.depth)
