"""The personalized face model: the generic head adapted to a person (§2.2–2.4)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from .export import GltfMesh
from .head import REGIONS, SurfaceMesh, skin_and_eye_meshes
from .landmarks import LANDMARKS
from .rig import Attachment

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

    def landmark_points(self) -> NDArray[np.float64]:
        """(14, 3) landmarks in :data:`facesdk.LANDMARKS` order."""
        return np.array([self.landmarks[n] for n in LANDMARKS])

    def region_names(self) -> tuple[str, ...]:
        """The names behind :attr:`regions`."""
        return REGIONS

    def gltf_meshes(self) -> list[GltfMesh]:
        """The model's meshes for :func:`facesdk.write_glb`: skin (landmarks in its node's
        extras) and the six eye parts."""
        return skin_and_eye_meshes(self.geometry, self.eyes, self.landmarks)

    def to_trimesh(self) -> Any:
        """The skin as a ``trimesh.Trimesh`` (UVs as its texture visuals)."""
        return trimesh.Trimesh(
            vertices=self.geometry.vertices,
            faces=self.geometry.faces,
            vertex_normals=self.geometry.normals,
            visual=trimesh.visual.TextureVisuals(uv=self.geometry.uvs),  # type: ignore[no-untyped-call]
            process=False,
        )
