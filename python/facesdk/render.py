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
from ._arrays import check_bool, check_int, check_number, numbers, points, require, vector
from ._arrays import triangles as checked_triangles
from ._colour import srgb8
from ._mesh import join
from .errors import FaceSdkError, RenderError

__all__ = [
    "Camera",
    "CameraLike",
    "Rendering",
    "SkinTexture",
    "check_camera",
    "photo_camera",
    "project",
    "render",
    "render_mesh",
]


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
        e = np.array(vector(eye, "look_at: eye", RenderError))
        t = np.array(vector(target, "look_at: target", RenderError))
        focal_px = check_number(focal_px, "look_at: focal_px", RenderError, low=0, low_open=True)
        width = check_int(width, "look_at: width", RenderError, low=1, high=16384)
        height = check_int(height, "look_at: height", RenderError, low=1, high=16384)
        z = t - e
        length = float(np.linalg.norm(z))
        if not (np.isfinite(length) and length > 1e-12):
            raise RenderError("look_at: eye and target must be distinct finite points")
        z /= length
        x = np.cross([0.0, -1.0, 0.0], z)
        if np.linalg.norm(x) < 1e-9:
            raise RenderError(
                "look_at: the view direction is vertical; the image's up is undefined"
            )
        x /= np.linalg.norm(x)
        rotation = np.stack([x, np.cross(z, x), z])
        return cls(rotation, -rotation @ e, float(focal_px), int(width), int(height))


def project(
    points: ArrayLike, camera: CameraLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixel positions (n, 2) and camera-frame depths (n,) of head-frame points (n, 3):
    ``X_cam = R X + t``, ``u = f x / z + width / 2``, ``v = f y / z + height / 2``."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    cam = p @ np.asarray(camera.rotation, np.float64).T + np.asarray(camera.translation, np.float64)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = float(camera.focal_px) * cam[:, :2] / z[:, None]
    uv += np.array([camera.width / 2.0, camera.height / 2.0])
    return uv, z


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


@dataclass(frozen=True)
class _CheckedCamera:
    rotation: NDArray[np.float32]
    translation: list[float]
    focal_px: float
    width: int
    height: int


def check_camera(
    camera: CameraLike, error: type[FaceSdkError] = RenderError, *, what: str = "camera"
) -> _CheckedCamera:
    """A camera's fields checked (a rotation, a finite translation, a positive focal
    length and a size of 1 to 16384 pixels) and ready for the native kernels; ``error``
    is the caller's stage."""
    try:
        fields = (camera.rotation, camera.translation, camera.focal_px, camera.width, camera.height)
    except AttributeError as exc:
        raise error(
            f"{what}: expected a camera (rotation, translation, focal_px, width, height): {exc}"
        ) from None
    rotation = points(fields[0], f"{what}.rotation", error)
    if rotation.shape != (3, 3):
        raise error(f"{what}.rotation: expected shape (3, 3), got {rotation.shape}")
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-3):
        raise error(f"{what}.rotation: not a rotation matrix (R Rᵀ ≠ I)")
    return _CheckedCamera(
        rotation,
        vector(fields[1], f"{what}.translation", error),
        check_number(fields[2], f"{what}.focal_px", error, low=0, low_open=True),
        check_int(fields[3], f"{what}.width", error, low=1, high=16384),
        check_int(fields[4], f"{what}.height", error, low=1, high=16384),
    )


def photo_camera(
    camera: CameraLike, photo: Any, error: type[FaceSdkError], view: str
) -> tuple[Camera, NDArray[np.uint8]]:
    """``camera`` checked and scaled to ``photo``'s size (the photo may be a uniform
    scale of its image), and the photo checked as RGB(A) uint8; ``error`` is the
    caller's stage, ``view`` the photo's name in its messages."""
    cam = check_camera(camera, error, what=f"{view} camera")
    image = np.asarray(photo)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise error(
            f"{view} photo: expected an RGB image (h, w, 3) of uint8, got shape "
            f"{image.shape} of {image.dtype}"
        )
    h, w = image.shape[:2]
    scale = w / cam.width
    if abs(h / cam.height - scale) > 0.01 * scale:
        raise error(
            f"{view} photo: {w}x{h} is not the camera's image ({cam.width}x{cam.height}) "
            "or a uniform scale of it"
        )
    scaled = Camera(
        np.asarray(camera.rotation, np.float64),
        np.asarray(camera.translation, np.float64),
        cam.focal_px * scale,
        w,
        h,
    )
    return scaled, image


def _output_size(cam: _CheckedCamera, size: object, error: type[FaceSdkError]) -> tuple[int, int]:
    """(width, height) of a render at ``size``, which must keep the camera's aspect to
    within rounding to whole pixels."""
    if size is None:
        return cam.width, cam.height
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise error(f"size: expected (width, height), got {size!r}")
    width = check_int(size[0], "size: width", error, low=1, high=16384)
    height = check_int(size[1], "size: height", error, low=1, high=16384)
    if abs(height - cam.height * width / cam.width) > 1.0:
        raise error(
            f"size {width}x{height} does not keep the camera's aspect ratio "
            f"({cam.width}x{cam.height})"
        )
    return width, height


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
    pos = points(positions, "positions", RenderError)
    tri = checked_triangles(triangles, pos.shape[0], "triangles", RenderError, allow_empty=True)
    cam = check_camera(camera)
    width, height = _output_size(cam, size, RenderError)
    n = pos.shape[0]

    def per_vertex(values: ArrayLike, name: str, cols: int) -> NDArray[np.float32]:
        out = points(values, name, RenderError, cols=cols)
        if out.shape[0] != n:
            raise RenderError(f"{name}: {out.shape[0]} rows, positions has {n}")
        return out

    tex = None
    if texture is not None:
        tex = np.asarray(texture)
        if tex.ndim != 3 or tex.shape[2] not in (3, 4) or tex.dtype != np.uint8 or tex.size == 0:
            raise RenderError(
                f"texture: expected an (h, w, 3 or 4) uint8 image, got {tex.shape} of {tex.dtype}"
            )
        if uvs is None:
            raise RenderError("texture: a texture needs uvs")
        tex = require(tex, np.uint8)
    colour = numbers(color, "color", RenderError).ravel()
    if colour.shape not in ((3,), (4,)) or not np.isfinite(colour).all():
        raise RenderError(f"color: expected RGB, three numbers, got {color!r}")
    return _draw(
        pos,
        tri,
        cam,
        (width, height),
        normals=None if normals is None else per_vertex(normals, "normals", 3),
        uvs=None if uvs is None else per_vertex(uvs, "uvs", 2),
        texture=tex,
        colour=[float(c) for c in colour[:3]],
        specular=check_number(specular, "specular", RenderError),
        supersample=check_int(supersample, "supersample", RenderError, low=1, high=8),
        ambient=check_number(ambient, "ambient", RenderError),
        lights=_checked_lights(lights),
        cull_back_faces=check_bool(cull_back_faces, "cull_back_faces", RenderError),
    )


def _checked_lights(
    lights: Sequence[tuple[Sequence[float], float]] | None,
) -> list[tuple[Any, float]] | None:
    if lights is None:
        return None
    if not isinstance(lights, (list, tuple)):
        raise RenderError(f"lights: expected a list of (direction, intensity), got {lights!r}")
    out = []
    for k, light in enumerate(lights):
        try:
            direction, intensity = light
        except (TypeError, ValueError):
            raise RenderError(f"lights[{k}]: expected (direction, intensity)") from None
        out.append(
            (
                vector(direction, f"lights[{k}]: direction", RenderError),
                check_number(intensity, f"lights[{k}]: intensity", RenderError),
            )
        )
    return out


def _draw(
    positions: NDArray[np.float32],
    triangles: NDArray[np.uint32],
    cam: _CheckedCamera,
    size: tuple[int, int],
    **options: Any,
) -> Rendering:
    """The native render of checked arrays (the native side checks the indices again:
    a caller that built its arrays itself may skip the Python checks)."""
    width, height = size
    out = _core.render_mesh(
        positions,
        triangles,
        cam.rotation,
        cam.translation,
        cam.focal_px * width / cam.width,
        width,
        height,
        **options,
    )
    return Rendering(out.rgba, out.triangle, out.barycentric, out.depth)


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

    @property
    def size(self) -> int:
        """Side of the image in texels."""
        return int(self.image.shape[0])

    def png_bytes(self) -> bytes:
        """The image as PNG."""
        from ._io import encode_image  # noqa: PLC0415

        return encode_image(self.image, "png")

    def jpeg_bytes(self, quality: int = 92) -> bytes:
        """The image as JPEG."""
        from ._io import encode_image  # noqa: PLC0415

        return encode_image(self.image, "jpeg", quality=quality)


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
    #: Each part's name and its vertices' range in ``positions``.
    spans: tuple[tuple[str, int, int], ...] = ()


#: The scenes of the models rendered last, newest last. An entry holds its sources, so
#: their ids cannot be reused while it is here.
_SCENES: list[_Scene] = []
_SCENES_KEPT = 4
#: Renders release the GIL while they draw: threads may look scenes up at once.
_SCENES_LOCK = threading.Lock()


def _part_kind(name: object) -> str:
    """What an eye or mouth part is (``right_iris`` → ``iris``, ``mouth_teeth_lower`` →
    ``teeth``): its colour."""
    words = str(name).split("_")
    return words[1] if len(words) > 1 else ""


def _scene(model: Any) -> _Scene:
    """The model's :class:`_Scene`, made once for the arrays it comes from: frames of one
    face (any camera, any expression weights) reuse it. A model's arrays are taken as
    immutable, as its frozen dataclass says; a new model (``dataclasses.replace``) or a
    new texture makes a new scene."""
    from .head import EYE_COLOURS, MOUTH_COLOURS  # noqa: PLC0415

    g = model.geometry
    texture = getattr(model, "texture", None)
    eyes, mouth = getattr(model, "eyes", None) or {}, getattr(model, "mouth", None) or {}
    if not (isinstance(eyes, Mapping) and isinstance(mouth, Mapping)):
        raise RenderError("model: eyes and mouth must map part names to meshes")
    extras = {**eyes, **mouth}
    key = (len(g.vertices), tuple(extras))
    sources = (g.faces, g.uvs, texture, *extras.values())
    with _SCENES_LOCK:
        for k, scene in enumerate(_SCENES):
            if scene.key == key and all(
                a is b for a, b in zip(scene.sources, sources, strict=True)
            ):
                _SCENES.append(_SCENES.pop(k))
                return scene
    parts = ("sclera", "iris", "pupil", "teeth", "cavity", "tongue")
    for name, mesh in extras.items():
        if _part_kind(name) not in parts or not all(
            hasattr(mesh, k) for k in ("vertices", "faces", "normals")
        ):
            raise RenderError(f"model part {name!r}: not an eye or mouth part facesdk knows")
        v = points(mesh.vertices, f"model part {name!r}: vertices", RenderError)
        checked_triangles(mesh.faces, len(v), f"model part {name!r}: faces", RenderError)
        if points(mesh.normals, f"model part {name!r}: normals", RenderError).shape != v.shape:
            raise RenderError(f"model part {name!r}: normals and vertices differ in number")
    uvs = points(g.uvs, "model.geometry.uvs", RenderError, cols=2)
    if len(uvs) != len(g.vertices):
        raise RenderError("model.geometry: uvs and vertices differ in number")
    if texture is not None:
        image = np.asarray(getattr(texture, "image", None))
        if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
            raise RenderError("model.texture: expected an image of (h, w, 3) uint8")
    colours = {**EYE_COLOURS, **MOUTH_COLOURS}
    iris = getattr(texture, "iris_colour", None)
    if iris is not None:
        r, g_, b = vector(iris, "model.texture.iris_colour", RenderError)
        colours["iris"] = (r, g_, b, 1.0)
    atlas, edges = _atlas(texture, colours, parts)
    rows, width = atlas.shape[0] - 1, atlas.shape[1]
    squeeze = rows / (rows + 1)
    uv_parts = [uvs * np.array([1.0, squeeze], np.float32)]
    for name, mesh in extras.items():
        k = parts.index(_part_kind(name))
        u = (edges[k] + edges[k + 1]) / 2 / width
        row = np.array([u, (rows + 0.5) / (rows + 1)], np.float32)
        uv_parts.append(np.tile(row, (len(mesh.vertices), 1)))
    # The skin's vertices change with every frame, so the scene holds only the rest; its
    # triangles index the skin's vertices first.
    skin = (np.zeros((len(g.vertices), 3), np.float32), g.faces)
    vertices, faces, _ = join([skin, *((m.vertices, m.faces) for m in extras.values())])
    normals = [np.zeros((0, 3), np.float32), *(m.normals for m in extras.values())]
    scene = _Scene(
        key=key,
        sources=sources,
        faces=require(faces, np.uint32),
        uvs=require(np.concatenate(uv_parts), np.float32),
        positions=require(vertices[len(g.vertices) :], np.float32),
        normals=require(np.concatenate(normals), np.float32),
        atlas=atlas,
        skin_faces=len(g.faces),
        spans=tuple(
            (str(name), int(a), int(b))
            for name, a, b in zip(
                extras,
                np.cumsum([0] + [len(m.vertices) for m in extras.values()])[:-1],
                np.cumsum([len(m.vertices) for m in extras.values()]),
                strict=True,
            )
        ),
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
        Expression weights by name (the model's :attr:`~facesdk.FaceModel.morphs`): the
        skin, eyes and mouth posed as the morph targets say.
    lit
        Shade with the default lights. Off by default: a texture from photos already
        holds the light the photos were taken in.
    ambient, lights, specular
        Shading of every part, overriding what ``lit`` chooses (as in
        :func:`render_mesh`).
    """
    g = getattr(model, "geometry", None)
    if g is None or not all(hasattr(g, k) for k in ("vertices", "faces", "normals", "uvs")):
        raise RenderError(
            f"model: expected a FaceModel (or a face read back from a GLB), got "
            f"{type(model).__name__}"
        )
    positions = points(g.vertices, "model.geometry.vertices", RenderError)
    skin_normals = points(g.normals, "model.geometry.normals", RenderError)
    if skin_normals.shape != positions.shape:
        raise RenderError("model.geometry: normals and vertices differ in number")
    if weights is not None and not isinstance(weights, Mapping):
        raise RenderError(f"weights: expected a mapping of target name to weight, got {weights!r}")
    morphs = getattr(model, "morphs", None)
    posed: list[tuple[int, float]] = []
    if weights:
        names = tuple(getattr(morphs, "names", ()))
        unknown = sorted(str(k) for k in weights if k not in names)
        if unknown:
            raise RenderError(f"weights: the model has no morph targets {unknown}")
        for name, w in weights.items():
            x = check_number(w, f"weights[{name!r}]", RenderError)
            if x:
                posed.append((names.index(name), x))
    if posed and morphs is not None:
        positions = positions.copy()
        skin_normals = skin_normals.copy()
        for k, x in posed:
            positions += x * np.asarray(morphs.skin[k], np.float32)
            skin_normals += x * np.asarray(morphs.skin_normals[k], np.float32)
    shading: dict[str, Any] = (
        {"specular": 0.05}
        if check_bool(lit, "lit", RenderError)
        else {"specular": 0.0, "ambient": 1.0, "lights": []}
    )
    for key, value in (("ambient", ambient), ("lights", lights), ("specular", specular)):
        if value is not None:
            shading[key] = value
    scene = _scene(model)
    part_positions, part_normals = scene.positions, scene.normals
    if posed and morphs is not None:
        part_positions, part_normals = part_positions.copy(), part_normals.copy()
        for name, start, stop in scene.spans:
            moves = morphs.parts.get(name)
            if moves is None:
                continue
            for k, x in posed:
                part_positions[start:stop] += x * moves[0][k]
                part_normals[start:stop] += x * moves[1][k]
    # The arrays are the model's, checked above or when its scene was built: drawn
    # without render_mesh's checks of every vertex and index (the native side checks
    # the indices again).
    cam = check_camera(camera)
    out = _draw(
        require(np.concatenate([positions, part_positions]), np.float32),
        scene.faces,
        cam,
        _output_size(cam, size, RenderError),
        normals=require(np.concatenate([skin_normals, part_normals]), np.float32),
        uvs=require(scene.uvs, np.float32),
        texture=require(scene.atlas, np.uint8),
        colour=[1.0, 1.0, 1.0],
        specular=check_number(shading["specular"], "specular", RenderError),
        supersample=check_int(supersample, "supersample", RenderError, low=1, high=8),
        ambient=check_number(shading.get("ambient", 0.2), "ambient", RenderError),
        lights=_checked_lights(shading.get("lights")),
        cull_back_faces=True,
    )
    # The visibility buffer names skin triangles only (eye triangles read as -1).
    triangle = np.where(out.triangle < scene.skin_faces, out.triangle, -1).astype(np.int32)
    return Rendering(out.rgba, triangle, out.barycentric, out.depth)
