"""The personalized face model: the generic head adapted to a person (§2.2–2.4)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .export import GltfImage, GltfMesh
from .head import REGIONS, SurfaceMesh, skin_and_eye_meshes
from .landmarks import LANDMARKS
from .rig import Attachment

if TYPE_CHECKING:
    from .expressions import Library, MorphSet
    from .render import SkinTexture
    from .texture import Texture

__all__ = ["FaceModel"]


@dataclass(frozen=True, eq=False)
class FaceModel:
    """A person's head: geometry riding on a control mesh, with everything the later
    stages need (metres, head frame).

    Attributes
    ----------
    geometry : SurfaceMesh
        The adapted skin (positions, faces, normals, UVs).
    control_vertices : (K, 3) float32, control_faces : (M, 3) uint32
        The adapted control mesh; moving its nodes (``facesdk.deform``) moves the skin.
    attachment : Attachment
        The skin's attachment to the control mesh (§2.3).
    landmarks : dict[str, (3,) float64]
        The 14 landmarks on the adapted model (pupils: the front of the eyeballs).
    landmark_nodes, landmark_weights : (14, 3)
        Each skin landmark as a triangle's vertices and barycentric weights.
    eyes : dict[str, SurfaceMesh]
    regions : (T,) uint8, boundary : (T,) bool
        Texture regions of the skin triangles (see :data:`facesdk.head.REGIONS`).
    parts : dict[str, (n,) uint32]
        Named vertex groups.
    mouth : dict[str, SurfaceMesh]
        The mouth interior (teeth, cavity) behind the lips, seen when the mouth opens.
    morphs : MorphSet or None
        Expressions as morph targets of the skin, eyes and mouth (see
        :meth:`with_expressions`); what :func:`facesdk.render` poses by weight and the
        GLB carries.
    texture : Texture, SkinTexture or None
        The skin's texture from the photos (:func:`facesdk.build_texture`; see
        :meth:`with_texture`), or the image alone for a model read back from a GLB.
    seam : (n, 2) uint32
        Skin vertex pairs at the same place on the UV seam (they shade as one).
    attach_sides : ((L,) uint8, (M,) uint8) or None
        The side of the mouth's cut of each skin node and control triangle, which the
        attachment keeps the lips to (see :func:`facesdk.attach`).
    outlines : facesdk.silhouette.OutlineFit or None
        How the head was fitted to the photos' outlines (:func:`facesdk.adapt` with
        photos): the person's mask in each photo and the distances before and after.
    surface : facesdk.stereo.SurfaceFit or None
        How the face's surface was fitted to where the photos agree
        (:func:`facesdk.adapt` with photos): the points measured and how far from the
        model the photos put them, before and after.
    eyelids : facesdk.eyelids.EyelidFit or None
        How the lids were fitted to the front photo (:func:`facesdk.fit_eyelids`): how
        far each lid moved and the openings before and after.
    irises : facesdk.irises.IrisFit or None
        How the irises were fitted to the front photo (:func:`facesdk.fit_irises`):
        what each eye measured and the irises' size before and after.
    """

    geometry: SurfaceMesh
    control_vertices: NDArray[np.float32]
    control_faces: NDArray[np.uint32]
    attachment: Attachment
    landmarks: dict[str, NDArray[np.float64]]
    landmark_nodes: NDArray[np.int64]
    landmark_weights: NDArray[np.float64]
    eyes: dict[str, SurfaceMesh]
    regions: NDArray[np.uint8]
    boundary: NDArray[np.bool_]
    parts: dict[str, NDArray[np.uint32]] = field(default_factory=dict)
    mouth: dict[str, SurfaceMesh] = field(default_factory=dict)
    morphs: MorphSet | None = None
    texture: Texture | SkinTexture | None = None
    seam: NDArray[np.uint32] = field(default_factory=lambda: np.zeros((0, 2), np.uint32))
    attach_sides: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None
    outlines: Any = None
    surface: Any = None
    eyelids: Any = None
    irises: Any = None

    def with_expressions(self, names: Any = None, *, library: Library | None = None) -> FaceModel:
        """This model with its expressions evaluated as morph targets: ``names`` (shapes
        and recipes) or all of the library's (:func:`facesdk.expressions.morph_set`)."""
        from .expressions import morph_set  # noqa: PLC0415

        return replace(self, morphs=morph_set(self, names, library=library))

    def with_texture(self, texture: Texture) -> FaceModel:
        """This model with ``texture`` on its skin (and the irises in its colour)."""
        return replace(self, texture=texture)

    def landmark_points(self) -> NDArray[np.float64]:
        """(14, 3) landmarks in :data:`facesdk.LANDMARKS` order."""
        return np.array([self.landmarks[n] for n in LANDMARKS])

    def region_names(self) -> tuple[str, ...]:
        """The names behind :attr:`regions`."""
        return REGIONS

    def gltf_meshes(self, *, jpeg: bool = False) -> list[GltfMesh]:
        """The model's meshes for :func:`facesdk.write_glb`: skin (landmarks in its node's
        extras; textured with :meth:`texture_bytes` when the model has a texture, as
        JPEG with ``jpeg``) and the six eye parts."""
        iris = None if self.texture is None else self.texture.iris_colour
        rgba = None if iris is None else (float(iris[0]), float(iris[1]), float(iris[2]), 1.0)
        data = self.texture_bytes(jpeg=jpeg)
        return skin_and_eye_meshes(
            self.geometry,
            self.eyes,
            self.landmarks,
            texture=None if data is None else GltfImage(data),
            iris=rgba,
            mouth=self.mouth,
        )

    def texture_bytes(self, *, jpeg: bool = False) -> bytes | None:
        """The texture as PNG (or JPEG) bytes for :func:`facesdk.write_glb`, if any."""
        if self.texture is None:
            return None
        return self.texture.jpeg_bytes() if jpeg else self.texture.png_bytes()

    def write_glb(self, path: Any, *, jpeg: bool = False, **options: Any) -> Any:
        """Write the model as GLB, atomically; returns the path. With expressions
        (:attr:`morphs`), the animated model of :func:`facesdk.animated.model_glb`
        (``options`` are its keywords); without, the still skin and parts (the texture
        as PNG, or JPEG with ``jpeg``)."""
        if self.morphs is not None:
            from .animated import write_model_glb  # noqa: PLC0415

            return write_model_glb(self, path, **options)
        from .export import write_glb  # noqa: PLC0415

        return write_glb(path, self.gltf_meshes(jpeg=jpeg))

    def to_trimesh(self) -> Any:
        """The skin as a ``trimesh.Trimesh`` (UVs as its texture visuals)."""
        import trimesh  # noqa: PLC0415  (trimesh and the SciPy it loads: 60 MB, 0.6 s)

        return trimesh.Trimesh(
            vertices=self.geometry.vertices,
            faces=self.geometry.faces,
            vertex_normals=self.geometry.normals,
            visual=trimesh.visual.TextureVisuals(uv=self.geometry.uvs),  # type: ignore[no-untyped-call]
            process=False,
        )
