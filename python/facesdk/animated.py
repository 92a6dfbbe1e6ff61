"""The animated face model as a GLB, and reading one back.

:func:`model_glb` writes a :class:`~facesdk.FaceModel` with its expressions: the skin as
a moving ``face`` mesh (the part of the skin any expression moves, with every morph
target: position and normal deltas) and a still ``head`` mesh (the rest, no targets),
both with the texture; the ``eyes`` and the ``mouth`` (teeth, cavity, tongue) as
meshes with the same targets; one animation per clip on every moving mesh's weights;
and, for readers that re-animate the model without its photos, the control mesh, the
data that attaches the skin to it and the landmark frame, as data arrays in the
scene's extras (docs/FORMATS.md). :func:`load_model` reads such a file back into a
FaceModel (the attachment recomputed, exactly as ``facesdk.adapt`` made it), and
:func:`morph_texture_bytes` says what a real-time viewer pays for its targets.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._arrays import check_bool, check_int, check_number, check_path, require
from ._core import DrawOrder, optimize_order, simplify_mesh
from ._io import write_bytes_atomic
from .errors import ExportError, ExpressionError, FaceSdkError
from .export import (
    GlbOptions,
    GltfAnimation,
    GltfImage,
    GltfMaterial,
    GltfMesh,
    GltfPrimitive,
    GltfTarget,
    glb_bytes,
)
from .expressions import Library, MorphSet, default_library, morph_set
from .head import EYE_COLOURS, MOUTH_COLOURS, REGIONS, SKIN, SurfaceMesh
from .landmarks import LANDMARKS

__all__ = [
    "CLIP_FPS",
    "TEXTURE_FORMATS",
    "ModelScene",
    "MorphTextureCost",
    "clip_glb",
    "load_model",
    "model_glb",
    "model_scene",
    "morph_texture_bytes",
    "still_glb",
    "write_model_glb",
]

#: Key frames per second of the clips' animations (LINEAR between them).
CLIP_FPS = 30
TEXTURE_FORMATS = ("jpeg", "png", "webp")
#: The version of the facesdk data in a model GLB's scene extras.
MODEL_VERSION = 1
_EYE_PARTS = [f"{s}_{p}" for s in ("right", "left") for p in ("sclera", "iris", "pupil")]
_MOUTH_PARTS = ["mouth_teeth_upper", "mouth_teeth_lower", "mouth_cavity", "mouth_tongue"]


def _encode_texture(image: NDArray[np.uint8], fmt: str, size: int, quality: int) -> bytes:
    """The texture at ``size`` texels (area-averaged down, never up) as file bytes.

    Pillow resizes and encodes JPEG and WebP (the same libjpeg-turbo bytes as OpenCV's
    encoder), so writing a clip's GLB never loads OpenCV."""
    from PIL import Image  # noqa: PLC0415

    rgb = np.ascontiguousarray(image[..., :3])
    if rgb.shape[0] != size:
        picture = Image.fromarray(rgb)
        factor, rest = divmod(rgb.shape[0], size)
        if factor > 1 and not rest and rgb.shape[1] % factor == 0:
            picture = picture.reduce(factor)  # the mean of each factor x factor block
        else:
            shrink = rgb.shape[0] > size
            filt = Image.Resampling.BOX if shrink else Image.Resampling.BILINEAR
            picture = picture.resize((size, size), filt)
        rgb = np.asarray(picture)
    if fmt == "png":
        from ._io import encode_image  # noqa: PLC0415

        return encode_image(rgb, "png")
    buf = io.BytesIO()
    if fmt == "webp":
        Image.fromarray(rgb).save(buf, format="WEBP", quality=quality, method=4)
    else:
        Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def _clip_animation(name: str, clip: Any, names: Sequence[str]) -> GltfAnimation:
    frames = max(2, round(clip.duration * CLIP_FPS) + 1)
    times = np.linspace(0.0, clip.duration, frames)
    weights = np.zeros((frames, len(names)), np.float32)
    for track, values in clip.weights_at(times).items():
        weights[:, names.index(track)] = values
    return GltfAnimation(name, times.astype(np.float32), weights)


# What simplifying the still skin of a clip may change: a normal by this much (the
# length of the difference, ~3 degrees), the texture coordinates by this many texels.
STILL_NORMAL_TOLERANCE = 0.05
STILL_UV_TOLERANCE_TEXELS = 0.5
#: How far a clip's still skin (what its targets do not move) may stray from the
#: model when simplified: 0.2 mm, a fraction of a pixel in a 512-pixel sticker.
CLIP_STILL_ERROR = 2e-4
#: Bits of a clip's positions, normals and UVs: 15 µm on a 25 cm head, an eighth of
#: a texel of its 512² texture.
CLIP_PRECISION = (13, 7, 11)


_ORDERS: dict[bytes, DrawOrder] = {}


def _draw_order(triangles: NDArray[np.uint32], vertex_count: int) -> DrawOrder:
    """:func:`optimize_order`, remembered for the last few triangle lists: every face
    built at one level of detail has the same triangles, so a backend that writes many
    models orders each primitive once."""
    key = hashlib.blake2b(np.ascontiguousarray(triangles).tobytes(), digest_size=16)
    key.update(vertex_count.to_bytes(8, "little"))
    digest = key.digest()
    hit = _ORDERS.get(digest)
    if hit is None:
        hit = optimize_order(triangles, vertex_count)
        if len(_ORDERS) >= 64:
            _ORDERS.pop(next(iter(_ORDERS)))
        _ORDERS[digest] = hit
    return hit


def _moving(deltas: NDArray[np.float32]) -> NDArray[np.bool_]:
    """Per vertex, whether any of the (targets, n, 3) deltas moves it (-0.0 counts as
    none)."""
    out: NDArray[np.bool_] = _core.moving_vertices(require(deltas, np.float32))
    return out


def _used(triangles: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """The vertices (of ``n``) some of ``triangles`` use, in increasing order."""
    used = np.zeros(n, bool)
    used[triangles.ravel()] = True
    return np.flatnonzero(used)


def _rows(targets: NDArray[np.float32], keep: NDArray[np.int64]) -> NDArray[np.float32]:
    """(T, len(keep), 3) the rows ``keep`` of every target (T, n, 3)."""
    out: NDArray[np.float32] = _core.gather_rows(
        require(targets, np.float32), require(keep, np.uint32)
    )
    return out


def _sub(values: NDArray[Any], keep: NDArray[np.int64]) -> NDArray[Any]:
    return np.ascontiguousarray(values[keep])


def _part_primitives(
    parts: Mapping[str, SurfaceMesh],
    order: Sequence[str],
    morphs: MorphSet,
    colours: Mapping[str, tuple[float, float, float, float]],
    still_error: float | None = None,
) -> list[GltfPrimitive]:
    out = []
    for name in order:
        if name not in parts:
            continue
        mesh = parts[name]
        pos, nrm = morphs.parts.get(name, (None, None))
        faces = np.asarray(mesh.faces, np.uint32)
        still = (pos is None or not np.any(pos)) and (nrm is None or not np.any(nrm))
        if still_error is not None and still:
            # A part no included target moves (the eyes of an emotion clip): fewer
            # triangles, as for the still skin.
            faces = np.asarray(
                simplify_mesh(
                    np.asarray(mesh.vertices, np.float32),
                    np.asarray(mesh.normals, np.float32),
                    np.zeros((0, 2), np.float32),
                    faces,
                    np.zeros(0, bool),
                    float(still_error),
                    STILL_NORMAL_TOLERANCE,
                    1.0,
                ).triangles,
                np.uint32,
            )
        draw = _draw_order(faces, len(mesh.vertices))
        vs = np.asarray(draw.vertices, np.int64)
        normals = _sub(np.asarray(mesh.normals), vs)
        zero = np.zeros((len(vs), 3), np.float32)
        p = None if pos is None else _rows(pos, vs)
        n = None if nrm is None else _rows(nrm, vs)
        targets = [
            GltfTarget(zero if p is None else p[t], None if n is None else n[t])
            for t in range(len(morphs.names))
        ]
        material = GltfMaterial(name, colours[name.split("_")[1]], roughness=0.5)
        out.append(
            GltfPrimitive(
                _sub(np.asarray(mesh.vertices), vs),
                np.asarray(draw.triangles, np.int64),
                normals=normals,
                material=material,
                targets=targets,
            )
        )
    return out


def _rig_arrays(
    model: Any,
    face_v: NDArray[np.int64],
    head_v: NDArray[np.int64],
    face_t: NDArray[np.int64],
    head_t: NDArray[np.int64],
) -> dict[str, NDArray[Any]]:
    """What a reader needs to rebuild the model's skin in its own order and re-attach it
    to its control mesh (see docs/FORMATS.md, "face.glb")."""
    att = model.attachment
    order = np.concatenate([face_t, head_t])
    # Per skin triangle, in the file's order (the face's, then the head's): its texture
    # region (bits 0-2) and whether it borders another region (bit 3).
    info = np.asarray(model.regions, np.uint8)[order] | (
        np.asarray(model.boundary, np.uint8)[order] << 3
    )
    out: dict[str, NDArray[Any]] = {
        "skin_face_vertices": face_v,
        "skin_head_vertices": head_v,
        "skin_triangle_info": info,
        "control_vertices": np.asarray(model.control_vertices, np.float32),
        "control_faces": np.asarray(model.control_faces, np.int64),
        "control_welds": np.asarray(att.control_welds, np.int64).ravel(),
        "landmark_nodes": np.asarray(model.landmark_nodes, np.int64),
        "landmark_weights": np.asarray(model.landmark_weights, np.float32),
        "seam": np.asarray(model.seam, np.int64).ravel(),
    }
    sides = getattr(model, "attach_sides", None)
    if sides is not None:
        for k, lip in ((1, "upper"), (2, "lower")):
            out[f"lip_{lip}_nodes"] = np.flatnonzero(np.asarray(sides[0]) == k)
            out[f"lip_{lip}_control_triangles"] = np.flatnonzero(np.asarray(sides[1]) == k)
    for name, idx in model.parts.items():
        out[f"part:{name}"] = np.asarray(idx, np.int64)
    # An empty list (no skin moves: no face mesh; a part with no vertex) is left out,
    # as glTF has no empty accessor; a reader takes a missing one as empty.
    return {k: v for k, v in out.items() if np.asarray(v).size}


def model_scene(
    model: Any,
    *,
    targets: Sequence[str] | None = None,
    clips: Sequence[str] | None = None,
    library: Library | None = None,
    morphs: MorphSet | None = None,
    texture_format: str = "jpeg",
    texture_size: int = 1024,
    texture_quality: int = 88,
    quantize: bool = True,
    meshopt: bool = True,
    sparse: bool = True,
    precision: tuple[int, int, int] = (14, 8, 12),
    rig: bool = True,
    still_error: float | None = None,
) -> ModelScene:
    """What :func:`model_glb` writes, before encoding (its parameters): the meshes,
    animations, rig arrays, scene extras and options, for comparing encoders on the
    same data or writing other formats."""
    lib = library or default_library()
    if texture_format not in TEXTURE_FORMATS:
        raise ExportError(
            f"texture_format: expected one of {', '.join(TEXTURE_FORMATS)}, got {texture_format!r}"
        )
    check_int(texture_size, "texture_size", ExportError, low=16, high=8192)
    if texture_size & (texture_size - 1):
        raise ExportError(f"texture_size: must be a power of two, got {texture_size}")
    check_int(texture_quality, "texture_quality", ExportError, low=1, high=100)
    if not isinstance(precision, (tuple, list)) or len(precision) != 3:
        raise ExportError(f"precision: expected (position, normal, uv) bits, got {precision!r}")
    for bits, name, high in zip(precision, ("position", "normal", "uv"), (16, 8, 16), strict=True):
        check_int(bits, f"precision ({name} bits)", ExportError, low=2, high=high)
    if still_error is not None:
        check_number(still_error, "still_error", ExportError, low=0.0, high=0.01)
        if rig:
            raise ExportError("still_error: needs rig=False (the rig describes the full skin)")
    for flag, value in (
        ("quantize", quantize),
        ("meshopt", meshopt),
        ("sparse", sparse),
        ("rig", rig),
    ):
        check_bool(value, flag, ExportError)
    clip_names = list(lib.clips) if clips is None else [str(c) for c in clips]
    for c in clip_names:
        if c not in lib.clips:
            raise ExpressionError(f"clip {c!r}: no such clip")
    names = list(lib.target_names()) if targets is None else [str(t) for t in targets]
    for c in clip_names:
        for track in lib.clips[c].tracks:
            if track not in names:
                names.append(track)
    if morphs is None or list(morphs.names) != names:
        cached = getattr(model, "morphs", None)
        if cached is not None and list(cached.names) == names:
            morphs = cached
        elif cached is not None and set(names) <= set(cached.names):
            morphs = _select(cached, names)
        else:
            morphs = morph_set(model, names, library=lib)

    g = model.geometry
    faces = np.asarray(g.faces, np.int64)
    if still_error is None:
        moving = _moving(morphs.skin) | _moving(morphs.skin_normals)
    else:
        # Simplifying anyway: skin that moves less than half the allowed error (and
        # turns less than half the normal tolerance) counts as still.
        moving = (
            np.linalg.norm(morphs.skin, axis=2).max(axis=0, initial=0.0) > still_error / 2
        ) | (
            np.linalg.norm(morphs.skin_normals, axis=2).max(axis=0, initial=0.0)
            > STILL_NORMAL_TOLERANCE / 2
        )
    face_t = np.flatnonzero(moving[faces].any(axis=1))
    head_t = np.flatnonzero(~moving[faces].any(axis=1))
    texture = getattr(model, "texture", None)
    image = None
    if texture is not None:
        size = min(texture_size, int(texture.image.shape[0]))
        data = _encode_texture(np.asarray(texture.image), texture_format, size, texture_quality)
        fallback = (
            _encode_texture(np.asarray(texture.image), "jpeg", size, texture_quality)
            if texture_format == "webp"
            else None
        )
        image = GltfImage(data, fallback)
    skin_material = GltfMaterial(
        "skin", (1.0, 1.0, 1.0, 1.0) if image is not None else SKIN, texture=image, roughness=0.7
    )
    meshes = []
    marks = {n: [round(float(c), 7) for c in model.landmarks[n]] for n in LANDMARKS}
    face_v = _used(faces[face_t], len(g.vertices))
    head_v = _used(faces[head_t], len(g.vertices))

    def local(vs: NDArray[np.int64], ts: NDArray[np.int64]) -> NDArray[np.int64]:
        remap = np.full(len(g.vertices), -1, np.int64)
        remap[vs] = np.arange(len(vs))
        out: NDArray[np.int64] = remap[faces[ts]]
        return out

    def ordered(
        vs: NDArray[np.int64], ts: NDArray[np.int64], tris: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        # Vertex-cache order of the triangles, vertices in order of first use: fast to
        # draw, and neighbours next to each other compress well (targets included).
        order = _draw_order(tris.astype(np.uint32), len(vs))
        return (
            vs[np.asarray(order.vertices, np.int64)],
            ts[np.asarray(order.triangle_order, np.int64)],
            np.asarray(order.triangles, np.int64),
        )

    def simplified(
        vs: NDArray[np.int64], tris: NDArray[np.int64], max_error: float
    ) -> NDArray[np.int64]:
        # The still skin with fewer triangles; its border with the face (and the
        # texture seams, whose vertices are split) stays, so nothing cracks.
        uv = (
            np.asarray(g.uvs, np.float32)[vs] if g.uvs is not None else np.zeros((0, 2), np.float32)
        )
        s = simplify_mesh(
            np.asarray(g.vertices, np.float32)[vs],
            np.asarray(g.normals, np.float32)[vs],
            np.ascontiguousarray(uv),
            tris.astype(np.uint32),
            np.zeros(0, bool),
            max_error,
            STILL_NORMAL_TOLERANCE,
            STILL_UV_TOLERANCE_TEXELS / texture_size,
        )
        return np.asarray(s.triangles, np.int64)

    def skin_primitive(
        vs: NDArray[np.int64], tris: NDArray[np.int64], with_targets: bool
    ) -> GltfPrimitive:
        normals = _sub(np.asarray(g.normals), vs)
        tgt = []
        if with_targets and len(names):
            pos = _rows(morphs.skin, vs)
            nrm = _rows(morphs.skin_normals, vs)
            tgt = [GltfTarget(pos[t], nrm[t]) for t in range(len(names))]
        return GltfPrimitive(
            _sub(np.asarray(g.vertices), vs),
            tris,
            normals=normals,
            uvs=_sub(np.asarray(g.uvs), vs),
            material=skin_material,
            targets=tgt,
        )

    face_tris = head_tris = np.zeros((0, 3), np.int64)
    if face_t.size:
        face_v, face_t, face_tris = ordered(face_v, face_t, local(face_v, face_t))
    if head_t.size:
        head_tris = local(head_v, head_t)
        if still_error is not None:
            head_tris = simplified(head_v, head_tris, float(still_error))
            head_t = np.zeros(len(head_tris), np.int64)  # new triangles: no rig
        head_v, head_t, head_tris = ordered(head_v, head_t, head_tris)

    if face_t.size:
        meshes.append(
            GltfMesh("face", [skin_primitive(face_v, face_tris, True)], target_names=names)
        )
    if head_t.size:
        meshes.append(
            GltfMesh(
                "head",
                [skin_primitive(head_v, head_tris, False)],
                extras={"facesdk": {"landmarks": marks, "regions": list(REGIONS)}},
            )
        )
    iris = None if texture is None or texture.iris_colour is None else texture.iris_colour
    eye_colours = dict(EYE_COLOURS)
    if iris is not None:
        eye_colours["iris"] = (float(iris[0]), float(iris[1]), float(iris[2]), 1.0)
    eyes = _part_primitives(model.eyes, _EYE_PARTS, morphs, eye_colours, still_error)
    if eyes:
        meshes.append(GltfMesh("eyes", eyes, target_names=names))
    mouth = _part_primitives(model.mouth, _MOUTH_PARTS, morphs, MOUTH_COLOURS, still_error)
    if mouth:
        meshes.append(GltfMesh("mouth", mouth, target_names=names))
    if not head_t.size:
        # Every vertex moves in some target: the landmarks go on the face's node.
        meshes[0] = GltfMesh(
            "face",
            meshes[0].primitives,
            target_names=names,
            extras={"facesdk": {"landmarks": marks, "regions": list(REGIONS)}},
        )
    animations = [_clip_animation(c, lib.clips[c], names) for c in clip_names]
    extras = {
        "facesdk": {
            "version": MODEL_VERSION,
            "landmarks": marks,
            "regions": list(REGIONS),
            "targets": names,
            "clips": {c: round(lib.clips[c].duration, 4) for c in clip_names},
            "skin_vertices": len(g.vertices),
            "skin_triangles": len(faces),
        }
    }
    arrays = _rig_arrays(model, face_v, head_v, face_t, head_t) if rig else None
    scene = ModelScene(
        meshes,
        animations,
        arrays,
        extras,
        GlbOptions(
            quantize=quantize,
            meshopt=meshopt,
            sparse=sparse,
            position_bits=precision[0],
            normal_bits=precision[1],
            uv_bits=precision[2],
        ),
    )
    return scene


@dataclass(frozen=True)
class ModelScene:
    """What :func:`model_glb` hands the GLB writer: meshes, animations, rig arrays,
    scene extras and encoding options (see :func:`model_scene`)."""

    meshes: list[GltfMesh]
    animations: list[GltfAnimation]
    arrays: dict[str, NDArray[Any]] | None
    extras: dict[str, Any]
    options: GlbOptions


def model_glb(
    model: Any,
    *,
    targets: Sequence[str] | None = None,
    clips: Sequence[str] | None = None,
    library: Library | None = None,
    morphs: MorphSet | None = None,
    texture_format: str = "jpeg",
    texture_size: int = 1024,
    texture_quality: int = 88,
    quantize: bool = True,
    meshopt: bool = True,
    sparse: bool = True,
    precision: tuple[int, int, int] = (14, 8, 12),
    rig: bool = True,
    still_error: float | None = None,
) -> bytes:
    """The animated GLB of a face model.

    Parameters
    ----------
    model
        A :class:`~facesdk.FaceModel` (its ``morphs`` are used when they hold the
        targets asked for, else they are evaluated here).
    targets
        Morph targets to include (names of shapes and recipes); default: all of the
        library's, plus whatever the clips use.
    clips
        Clips to include as animations; default: all of the library's.
    library
        Expression definitions; default: the built-in library.
    morphs
        Morph targets already evaluated for this model.
    texture_format, texture_size, texture_quality
        ``"jpeg"``, ``"png"`` or ``"webp"`` (``EXT_texture_webp`` with a JPEG fallback);
        the side in texels (a power of two, at most the model's); JPEG/WebP quality.
    quantize, meshopt, sparse
        ``KHR_mesh_quantization``, ``EXT_meshopt_compression``, sparse targets.
    precision
        Bits of the quantized positions, normals and UVs (see :class:`GlbOptions`);
        the default (14, 8, 12) is gltfpack's: positions within 8 µm on a 25 cm head,
        UVs within an eighth of a texel at 1024².
    rig
        Store the control mesh and the skin's attachment data for re-animation.
    still_error
        Simplify the skin that no included target moves, up to this error in metres
        (its border with the moving face and its texture seams stay exact); needs
        ``rig=False``, since the rig describes the full skin. ``None``: every triangle.

    Raises
    ------
    ExportError
        Bad options, or a model that cannot be written.
    ExpressionError
        An unknown target or clip.
    """
    scene = model_scene(
        model,
        targets=targets,
        clips=clips,
        library=library,
        morphs=morphs,
        texture_format=texture_format,
        texture_size=texture_size,
        texture_quality=texture_quality,
        quantize=quantize,
        meshopt=meshopt,
        sparse=sparse,
        precision=precision,
        rig=rig,
        still_error=still_error,
    )
    return glb_bytes(
        scene.meshes,
        animations=scene.animations,
        arrays=scene.arrays,
        extras=scene.extras,
        options=scene.options,
    )


def _select(morphs: MorphSet, names: Sequence[str]) -> MorphSet:
    idx = [morphs.names.index(n) for n in names]
    return MorphSet(
        tuple(names),
        morphs.skin[idx],
        morphs.skin_normals[idx],
        {k: (p[idx], n[idx]) for k, (p, n) in morphs.parts.items()},
        morphs.control[idx],
    )


def still_glb(model: Any) -> bytes:
    """The model without expressions: skin, eyes and mouth as still meshes (the texture
    as PNG), as :meth:`facesdk.FaceModel.gltf_meshes` lays them out."""
    return glb_bytes(model.gltf_meshes())


def write_model_glb(model: Any, path: str | os.PathLike[str], **options: Any) -> Path:
    """Write :func:`model_glb` to ``path`` atomically; returns the path."""
    return write_bytes_atomic(check_path(path, "path", ExportError), model_glb(model, **options))


# --------------------------------------------------------------------- morph cost


@dataclass(frozen=True)
class MorphTextureCost:
    """What a real-time viewer such as three.js allocates for a file's morph targets:
    per moving mesh, a float texture of vertices × targets × 16 bytes, twice that with
    normal targets."""

    per_mesh: dict[str, int]

    @property
    def total(self) -> int:
        """Bytes over all meshes."""
        return sum(self.per_mesh.values())


def morph_texture_bytes(data: bytes) -> MorphTextureCost:
    """The morph-target texture memory of a GLB (see :class:`MorphTextureCost`)."""
    gltf = _gltf(data)
    per = {}
    for mesh in gltf.meshes:
        cost = 0
        for p in mesh.primitives:
            targets = p.targets or []
            if not targets:
                continue
            count = gltf.accessors[p.attributes.POSITION].count
            texels = 1 + int(any("NORMAL" in t for t in targets))
            cost += 16 * count * len(targets) * texels
        if cost:
            per[mesh.name or "?"] = cost
    return MorphTextureCost(per)


# --------------------------------------------------------------------- reading


class _Json:
    """A glTF JSON object with attribute access, as pygltflib gives it (``None`` for an
    absent property); ``extras``, ``extensions`` and morph ``targets`` stay plain.
    Parsing a model's JSON into pygltflib's dataclasses takes about a second (some two
    thousand accessors); this takes milliseconds."""

    __slots__ = ("_d", "_seen")
    _PLAIN = frozenset({"extras", "extensions", "targets"})

    def __init__(self, d: dict[str, Any]) -> None:
        self._d = d
        self._seen: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        try:
            return self._seen[name]
        except KeyError:
            pass
        value = self._d.get(name)
        out = value if name in _Json._PLAIN else _json(value)
        self._seen[name] = out
        return out


def _json(value: Any) -> Any:
    if isinstance(value, dict):
        return _Json(value)
    if isinstance(value, list):
        return [_json(v) for v in value]
    return value


class _Glb(_Json):
    """A GLB's JSON (attribute access) and its binary chunk."""

    __slots__ = ("_blob",)

    def __init__(self, doc: dict[str, Any], blob: bytes) -> None:
        super().__init__(doc)
        self._blob = blob

    def binary_blob(self) -> bytes:
        return self._blob


def _gltf(data: bytes) -> Any:
    from .export import decompress_glb  # noqa: PLC0415

    plain = decompress_glb(data)
    if len(plain) < 20 or plain[:4] != b"glTF":
        raise ExportError("not a GLB (no glTF header)")
    doc: Any = None
    blob = b""
    pos = 12
    while pos + 8 <= len(plain):
        length = int.from_bytes(plain[pos : pos + 4], "little")
        kind = plain[pos + 4 : pos + 8]
        chunk = plain[pos + 8 : pos + 8 + length]
        if len(chunk) < length:
            raise ExportError("not a readable GLB (a chunk is cut short)")
        if kind == b"JSON" and doc is None:
            try:
                doc = json.loads(chunk)
            except (ValueError, UnicodeDecodeError) as exc:
                raise ExportError(f"not a readable GLB (its JSON: {exc})") from None
        elif kind == b"BIN\x00" and not blob:
            blob = chunk
        pos += 8 + length + (-length % 4)
    if not isinstance(doc, dict):
        raise ExportError("not a readable GLB (no JSON chunk)")
    return _Glb(doc, blob)


_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_DIMS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_NORMALIZE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


class _Reader:
    """Accessors of a (decompressed) GLB as float64 rows: normalized integers mapped as
    glTF says, sparse values applied."""

    def __init__(self, gltf: Any, where: str) -> None:
        self.gltf = gltf
        self.where = where
        self.blob = np.frombuffer(gltf.binary_blob() or b"", np.uint8)

    def _rows(
        self, view: int, offset: int, count: int, dtype: Any, dims: int, stride: int | None
    ) -> NDArray[Any]:
        v = self.gltf.bufferViews[view]
        size = np.dtype(dtype).itemsize * dims
        step = stride or size
        start = (v.byteOffset or 0) + offset
        end = start + (count - 1) * step + size if count else start
        if end > len(self.blob) or end > (v.byteOffset or 0) + v.byteLength or step < size:
            raise ExportError(f"{self.where}: an accessor reaches past its buffer")
        if step == size:
            raw = self.blob[start:end]
        else:
            at = start + np.arange(count)[:, None] * step + np.arange(size)[None, :]
            raw = np.ascontiguousarray(self.blob[at])
        rows: NDArray[Any] = raw.view(dtype).reshape(count, dims)
        return rows

    def accessor(self, index: int) -> NDArray[np.float64]:
        try:
            a = self.gltf.accessors[index]
            dtype, dims = _DTYPES[a.componentType], _DIMS[a.type]
        except (IndexError, KeyError, TypeError):
            raise ExportError(f"{self.where}: accessor {index} is missing or malformed") from None
        out = np.zeros((a.count, dims))
        if a.bufferView is not None:
            stride = self.gltf.bufferViews[a.bufferView].byteStride
            out = self._rows(a.bufferView, a.byteOffset or 0, a.count, dtype, dims, stride).astype(
                float
            )
        if a.sparse is not None:
            s = a.sparse
            idx = (
                self._rows(
                    s.indices.bufferView,
                    s.indices.byteOffset or 0,
                    s.count,
                    _DTYPES[s.indices.componentType],
                    1,
                    None,
                )
                .ravel()
                .astype(np.int64)
            )
            out[idx] = self._rows(
                s.values.bufferView, s.values.byteOffset or 0, s.count, dtype, dims, None
            )
        if a.normalized:
            out = np.maximum(out / _NORMALIZE[a.componentType], -1.0)
        return out

    def node_transform(self, mesh_index: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        for n in self.gltf.nodes:
            if n.mesh == mesh_index:
                return np.asarray(n.translation or [0, 0, 0], float), np.asarray(
                    n.scale or [1, 1, 1], float
                )
        return np.zeros(3), np.ones(3)


def is_model_glb(path: str | os.PathLike[str]) -> bool:
    """Whether a file is a GLB whose JSON carries facesdk's model data (read from its
    first chunk only)."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(20)
            if len(head) < 20 or head[:4] != b"glTF":
                return False
            length = int.from_bytes(head[12:16], "little")
            if head[16:20] != b"JSON" or length > 64 * 1024 * 1024:
                return False
            doc = json.loads(handle.read(length))
    except (OSError, ValueError):
        return False
    scenes = doc.get("scenes") or [{}]
    info = (scenes[doc.get("scene", 0) or 0].get("extras") or {}).get("facesdk")
    return isinstance(info, dict) and info.get("version") == MODEL_VERSION and "arrays" in info


def load_model(
    source: str | os.PathLike[str] | bytes, *, targets: Sequence[str] | None = None
) -> Any:
    """A :class:`~facesdk.FaceModel` from a ``face.glb`` that facesdk wrote (a path or
    the file's bytes): skin, eyes, mouth, texture, landmarks, regions, parts, control
    mesh and attachment (recomputed from the stored rig data, as ``facesdk.adapt``
    made it) and every morph target the file carries, or of those only the ones named
    in ``targets`` (each target of the skin and its parts is 1 MB: a job that plays a
    few clips need not hold all of them).

    Raises
    ------
    ExportError
        The file is missing, not a GLB, or not a model written by facesdk (with the
        rig data, ``rig=True``).
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data, where = bytes(source), "GLB bytes"
    else:
        path = check_path(source, "source", ExportError)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise ExportError(f"{path}: no such file") from None
        except OSError as exc:
            raise ExportError(f"{path}: cannot be read ({exc})") from None
        where = str(path)
    try:
        gltf = _gltf(data)
    except FaceSdkError as exc:
        raise ExportError(f"{where}: {exc}") from None
    del data
    wanted = None if targets is None else {str(t) for t in targets}
    try:
        return _model_from(gltf, where, wanted)
    except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
        raise ExportError(f"{where}: not a face model written by facesdk ({exc!r})") from None


def _model_from(gltf: Any, where: str, wanted: set[str] | None = None) -> Any:
    from .model import FaceModel  # noqa: PLC0415
    from .render import SkinTexture  # noqa: PLC0415
    from .rig import attach  # noqa: PLC0415

    scene = gltf.scenes[gltf.scene or 0]
    info = (scene.extras or {}).get("facesdk")
    if not isinstance(info, dict) or info.get("version") != MODEL_VERSION or "arrays" not in info:
        raise ExportError(
            f"{where}: no facesdk model data (version {MODEL_VERSION}) in the scene's extras"
        )
    r = _Reader(gltf, where)
    arrays = {k: r.accessor(int(v)) for k, v in info["arrays"].items()}

    def ints(name: str) -> NDArray[np.int64]:
        """A stored integer array: (n,) for scalars, (n, 3) for vectors; a missing one
        is empty (the writer leaves empty lists out)."""
        if name not in arrays:
            return np.zeros(0, np.int64)
        values = np.rint(arrays[name]).astype(np.int64)
        out: NDArray[np.int64] = values[:, 0] if values.shape[1] == 1 else values
        return out

    meshes = {m.name: (i, m) for i, m in enumerate(gltf.meshes)}
    n_skin, n_tris = int(info["skin_vertices"]), int(info["skin_triangles"])
    positions = np.zeros((n_skin, 3))
    normals = np.zeros((n_skin, 3))
    uvs = np.zeros((n_skin, 2))
    faces = np.zeros((n_tris, 3), np.int64)
    stored = list(info.get("targets", []))
    # The stored targets read (all, or those wanted), by their index in the file.
    keep = [k for k, name in enumerate(stored) if wanted is None or name in wanted]
    slot = {k: j for j, k in enumerate(keep)}
    names = [stored[k] for k in keep]
    skin_targets = np.zeros((len(names), n_skin, 3), np.float32)
    skin_normal_targets = np.zeros_like(skin_targets)

    def primitive(
        mesh_name: str, k: int = 0
    ) -> tuple[Any, NDArray[np.float64], NDArray[np.float64]]:
        i, m = meshes[mesh_name]
        t, s = r.node_transform(i)
        return m.primitives[k], t, s

    skin_faces = []
    for mesh_name, vkey in (("face", "skin_face_vertices"), ("head", "skin_head_vertices")):
        if mesh_name not in meshes:
            continue
        p, t, s = primitive(mesh_name)
        vs = ints(vkey)
        positions[vs] = r.accessor(p.attributes.POSITION) * s + t
        normals[vs] = r.accessor(p.attributes.NORMAL)
        uvs[vs] = r.accessor(p.attributes.TEXCOORD_0)
        skin_faces.append(vs[np.rint(r.accessor(p.indices)).astype(np.int64).reshape(-1, 3)])
        for k, target in enumerate(p.targets or []):
            j = slot.get(k)
            if j is None:
                continue
            skin_targets[j, vs] = r.accessor(target["POSITION"]) * s
            if "NORMAL" in target:
                skin_normal_targets[j, vs] = r.accessor(target["NORMAL"])
    faces = np.concatenate(skin_faces) if skin_faces else faces
    if len(faces) != n_tris:
        raise ExportError(f"{where}: {len(faces)} skin triangles, the extras say {n_tris}")
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    geometry = SurfaceMesh(
        positions.astype(np.float32),
        faces.astype(np.uint32),
        normals.astype(np.float32),
        uvs.astype(np.float32),
    )

    def part_meshes(
        mesh_name: str, order: Sequence[str]
    ) -> tuple[dict[str, SurfaceMesh], dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]]]:
        out: dict[str, SurfaceMesh] = {}
        moves: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]] = {}
        if mesh_name not in meshes:
            return out, moves
        i, m = meshes[mesh_name]
        t, s = r.node_transform(i)
        for p in m.primitives:
            material = gltf.materials[p.material] if p.material is not None else None
            part = str(material.name) if material is not None else ""
            if part not in order:
                continue
            v = r.accessor(p.attributes.POSITION) * s + t
            n = r.accessor(p.attributes.NORMAL)
            f = np.rint(r.accessor(p.indices)).astype(np.int64).reshape(-1, 3)
            out[part] = SurfaceMesh(
                v.astype(np.float32),
                f.astype(np.uint32),
                (n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)).astype(
                    np.float32
                ),
                np.zeros((len(v), 2), np.float32),
            )
            read = [tt for k, tt in enumerate(p.targets or []) if k in slot]
            pos = np.zeros((len(read), len(v), 3), np.float32)
            nrm = np.zeros((len(read), len(v), 3), np.float32)
            for j, tt in enumerate(read):
                pos[j] = r.accessor(tt["POSITION"]) * s
                if "NORMAL" in tt:
                    nrm[j] = r.accessor(tt["NORMAL"])
            moves[part] = (pos, nrm) if p.targets else (pos[:0], nrm[:0])
        return out, moves

    eyes, eye_moves = part_meshes("eyes", _EYE_PARTS)
    mouth, mouth_moves = part_meshes("mouth", _MOUTH_PARTS)
    texture = None
    material = None
    for key in ("face", "head"):
        if key in meshes:
            p = meshes[key][1].primitives[0]
            material = gltf.materials[p.material] if p.material is not None else None
            break
    iris = None
    for mat in gltf.materials:
        if mat.name == "right_iris" and mat.pbrMetallicRoughness is not None:
            iris = np.asarray(mat.pbrMetallicRoughness.baseColorFactor[:3], np.float64)
    if (
        material is not None
        and material.pbrMetallicRoughness is not None
        and material.pbrMetallicRoughness.baseColorTexture is not None
    ):
        image = _image(gltf, r, material.pbrMetallicRoughness.baseColorTexture.index, where)
        texture = SkinTexture(image, iris)
    parts = {k.split(":", 1)[1]: ints(k).astype(np.uint32) for k in arrays if k.startswith("part:")}
    control = arrays["control_vertices"].astype(np.float32)
    control_faces = ints("control_faces").reshape(-1, 3).astype(np.uint32)
    welds = ints("control_welds").reshape(-1, 2)
    sides = {}
    if "lip_upper_nodes" in arrays:
        node_sides = np.zeros(n_skin, np.uint8)
        triangle_sides = np.zeros(len(control_faces), np.uint8)
        for k, lip in ((1, "upper"), (2, "lower")):
            node_sides[ints(f"lip_{lip}_nodes")] = k
            triangle_sides[ints(f"lip_{lip}_control_triangles")] = k
        sides = {"node_sides": node_sides, "triangle_sides": triangle_sides}
    attachment = attach(positions.astype(np.float32), control, control_faces, welds=welds, **sides)
    landmarks = {n: np.asarray(v, np.float64) for n, v in info["landmarks"].items()}
    morphs = MorphSet(
        tuple(names),
        skin_targets,
        skin_normal_targets,
        {**eye_moves, **mouth_moves},
        np.zeros((len(names), len(control), 3), np.float32),
    )
    return FaceModel(
        geometry=geometry,
        control_vertices=control,
        control_faces=control_faces,
        attachment=attachment,
        landmarks=landmarks,
        landmark_nodes=ints("landmark_nodes").reshape(-1, 3),
        landmark_weights=arrays["landmark_weights"].reshape(-1, 3),
        eyes=eyes,
        regions=(ints("skin_triangle_info") & 7).astype(np.uint8),
        boundary=(ints("skin_triangle_info") & 8).astype(bool),
        parts=parts,
        mouth=mouth,
        texture=texture,
        seam=ints("seam").reshape(-1, 2).astype(np.uint32),
        morphs=morphs if names else None,
        attach_sides=(
            sides["node_sides"].astype(np.uint8),
            sides["triangle_sides"].astype(np.uint8),
        )
        if sides
        else None,
    )


def _image(gltf: Any, r: _Reader, texture_index: int, where: str) -> NDArray[np.uint8]:
    """The texture's pixels (RGB), decoded by Pillow: a job that only packs clips then
    never loads OpenCV (40 MB of a worker's memory)."""
    from PIL import Image, UnidentifiedImageError  # noqa: PLC0415

    tex = gltf.textures[texture_index]
    source = tex.source
    if source is None and tex.extensions and "EXT_texture_webp" in tex.extensions:
        source = tex.extensions["EXT_texture_webp"]["source"]
    img = gltf.images[source]
    view = gltf.bufferViews[img.bufferView]
    raw = bytes(r.blob[(view.byteOffset or 0) : (view.byteOffset or 0) + view.byteLength])
    try:
        with Image.open(io.BytesIO(raw)) as image:
            return np.asarray(image.convert("RGB"), np.uint8)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        raise ExportError(f"{where}: the texture image cannot be decoded") from None


def clip_glb(
    source: Any,
    clip: str,
    *,
    library: Library | None = None,
    texture_size: int = 512,
    texture_format: str = "jpeg",
    texture_quality: int = 85,
) -> bytes:
    """A GLB with one clip of a model: only the morph targets the clip animates, a
    small texture, quantized and meshopt-compressed, without the rig data; what a chat
    message or a phone plays.

    Parameters
    ----------
    source
        A :class:`~facesdk.FaceModel`, or a ``face.glb`` that facesdk wrote (path or
        bytes).
    clip
        The clip's name (its targets are evaluated on the model's rig when the model
        does not carry them).

    Raises
    ------
    ExpressionError
        An unknown clip.
    ExportError
        A file that is not a facesdk model, or bad options.
    """
    lib = library or default_library()
    if not isinstance(clip, str) or clip not in lib.clips:
        raise ExpressionError(
            f"clip {clip!r}: no such clip (there are {', '.join(lib.clips) or 'none'})"
        )
    model = source if hasattr(source, "geometry") else load_model(source)
    names = list(lib.clips[clip].tracks)
    return model_glb(
        model,
        targets=names,
        clips=[clip],
        library=lib,
        texture_format=texture_format,
        texture_size=texture_size,
        texture_quality=texture_quality,
        rig=False,
        still_error=CLIP_STILL_ERROR,
        precision=CLIP_PRECISION,
    )
