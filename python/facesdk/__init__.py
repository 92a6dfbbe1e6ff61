"""facesdk: personalized, animatable 3-D faces from five photos.

The public API; everything else is internal. Conventions (units, frames, landmark
names) are in the README and docs/FORMATS.md.
"""

from __future__ import annotations

from . import errors
from ._core import __version__
from .adapt import GlobalFit, LocalFit, adapt, global_adaptation, local_adaptation
from .errors import (
    AdaptationError,
    ExportError,
    FaceSdkError,
    MarksError,
    PackagingError,
    PhotoError,
    ReconstructionError,
    TextureError,
)
from .export import GltfMesh, MorphAnimation, glb_bytes, write_glb
from .landmarks import LANDMARKS, VIEWS
from .marks import Subject, View, coverage_table, import_csv, import_labelme, load_marks, save_marks
from .model import FaceModel
from .photos import PhotoInfo, load_photo, read_photo_info
from .reconstruct import (
    PaperOptions,
    Reconstruction,
    ViewPose,
    load_reconstruction,
    reconstruct,
)
from .render import Camera, Rendering, render, render_mesh
from .rig import Attachment, attach, deform
from .texture import Texture, build_texture

__all__ = [
    "LANDMARKS",
    "VIEWS",
    "AdaptationError",
    "Attachment",
    "Camera",
    "ExportError",
    "FaceModel",
    "FaceSdkError",
    "GlobalFit",
    "GltfMesh",
    "LocalFit",
    "MarksError",
    "MorphAnimation",
    "PackagingError",
    "PaperOptions",
    "PhotoError",
    "PhotoInfo",
    "Reconstruction",
    "ReconstructionError",
    "Rendering",
    "Subject",
    "Texture",
    "TextureError",
    "View",
    "ViewPose",
    "__version__",
    "adapt",
    "attach",
    "build_texture",
    "coverage_table",
    "deform",
    "errors",
    "glb_bytes",
    "global_adaptation",
    "import_csv",
    "import_labelme",
    "load_marks",
    "load_photo",
    "load_reconstruction",
    "local_adaptation",
    "read_photo_info",
    "reconstruct",
    "render",
    "render_mesh",
    "save_marks",
    "write_glb",
]
