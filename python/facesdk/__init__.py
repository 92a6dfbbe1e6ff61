"""facesdk: personalized, animatable 3-D faces from five photos.

The public API; everything else is internal. Conventions (units, frames, landmark
names) are in the README and docs/FORMATS.md.

Names are imported on first use (PEP 562), so that ``import facesdk`` and the command
line start at once instead of loading OpenCV, trimesh and the native module first;
``from facesdk import X`` and ``facesdk.X`` work as with eager imports.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from . import errors
    from ._core import __version__
    from .adapt import GlobalFit, LocalFit, adapt, global_adaptation, local_adaptation
    from .animated import load_model
    from .errors import (
        AdaptationError,
        ExportError,
        ExpressionError,
        FaceSdkError,
        InternalError,
        MarksError,
        PackagingError,
        PhotoError,
        ReconstructionError,
        RenderError,
        TextureError,
    )
    from .export import (
        GlbOptions,
        GltfAnimation,
        GltfImage,
        GltfMaterial,
        GltfMesh,
        GltfPrimitive,
        GltfTarget,
        decompress_glb,
        glb_bytes,
        write_glb,
    )
    from .eyelids import fit_eyelids
    from .irises import fit_irises
    from .landmarks import LANDMARKS, VIEWS
    from .marks import (
        Subject,
        View,
        coverage_table,
        import_csv,
        import_labelme,
        load_marks,
        save_marks,
    )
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
    "ExpressionError",
    "FaceModel",
    "FaceSdkError",
    "GlbOptions",
    "GlobalFit",
    "GltfAnimation",
    "GltfImage",
    "GltfMaterial",
    "GltfMesh",
    "GltfPrimitive",
    "GltfTarget",
    "InternalError",
    "LocalFit",
    "MarksError",
    "PackagingError",
    "PaperOptions",
    "PhotoError",
    "PhotoInfo",
    "Reconstruction",
    "ReconstructionError",
    "RenderError",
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
    "decompress_glb",
    "deform",
    "errors",
    "fit_eyelids",
    "fit_irises",
    "glb_bytes",
    "global_adaptation",
    "import_csv",
    "import_labelme",
    "load_marks",
    "load_model",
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

#: The module that defines each public name (``errors`` is the module itself).
_HOME = {
    "__version__": "_core",
    "errors": "errors",
    **dict.fromkeys(
        ("GlobalFit", "LocalFit", "adapt", "global_adaptation", "local_adaptation"), "adapt"
    ),
    **dict.fromkeys(
        (
            "AdaptationError",
            "ExportError",
            "ExpressionError",
            "FaceSdkError",
            "InternalError",
            "MarksError",
            "PackagingError",
            "PhotoError",
            "ReconstructionError",
            "RenderError",
            "TextureError",
        ),
        "errors",
    ),
    **dict.fromkeys(
        (
            "GlbOptions",
            "GltfAnimation",
            "GltfImage",
            "GltfMaterial",
            "GltfMesh",
            "GltfPrimitive",
            "GltfTarget",
            "decompress_glb",
            "glb_bytes",
            "write_glb",
        ),
        "export",
    ),
    **dict.fromkeys(("LANDMARKS", "VIEWS"), "landmarks"),
    **dict.fromkeys(
        (
            "Subject",
            "View",
            "coverage_table",
            "import_csv",
            "import_labelme",
            "load_marks",
            "save_marks",
        ),
        "marks",
    ),
    "FaceModel": "model",
    "fit_eyelids": "eyelids",
    "fit_irises": "irises",
    "load_model": "animated",
    **dict.fromkeys(("PhotoInfo", "load_photo", "read_photo_info"), "photos"),
    **dict.fromkeys(
        ("PaperOptions", "Reconstruction", "ViewPose", "load_reconstruction", "reconstruct"),
        "reconstruct",
    ),
    **dict.fromkeys(("Camera", "Rendering", "render", "render_mesh"), "render"),
    **dict.fromkeys(("Attachment", "attach", "deform"), "rig"),
    **dict.fromkeys(("Texture", "build_texture"), "texture"),
}

if not TYPE_CHECKING:  # mypy sees the imports above; a __getattr__ would hide typos

    class _Package(types.ModuleType):
        """Keeps ``facesdk.reconstruct``, ``facesdk.render`` and ``facesdk.adapt`` the
        functions: importing a submodule of the same name sets the package attribute
        to the submodule, which an eager ``from .reconstruct import reconstruct``
        used to overwrite right after."""

        def __setattr__(self, name: str, value: object) -> None:
            if name in _SHADOWED and isinstance(value, types.ModuleType):
                value = getattr(value, name)
            super().__setattr__(name, value)

    _SHADOWED = frozenset(n for n, home in _HOME.items() if n == home != "errors")
    sys.modules[__name__].__class__ = _Package

    def __getattr__(name: str) -> object:
        home = _HOME.get(name)
        if home is None and not name.startswith("__"):
            # ``facesdk.pipeline`` and other submodules, as after an eager import.
            try:
                return importlib.import_module(f"{__name__}.{name}")
            except ModuleNotFoundError as exc:
                if exc.name != f"{__name__}.{name}":
                    raise
        if home is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        module = importlib.import_module(f"{__name__}.{home}")
        # ``errors`` is the module itself; ``reconstruct`` and the like its function.
        value = module if name == "errors" else getattr(module, name)
        globals()[name] = value  # later lookups skip __getattr__
        return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
