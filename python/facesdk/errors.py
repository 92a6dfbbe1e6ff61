"""The one exception hierarchy of facesdk.

Every error a user can cause is a :class:`FaceSdkError`; the CLI prints its message as one
line and exits with code 2. The native module raises these classes itself (one bridge, in
``crates/facesdk-py/src/errors.rs``): no wrapper re-maps errors. A bug that surfaces as an
error (a native routine panicking) is an :class:`InternalError`, exit code 1; anything
else escaping facesdk is a bug too.
"""

from __future__ import annotations

__all__ = [
    "AdaptationError",
    "BatchError",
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
]


class FaceSdkError(Exception):
    """Base class of every error facesdk raises for bad input or an impossible request."""


class MarksError(FaceSdkError, ValueError):
    """A marks file (or dict) is malformed: names the file, the image and the field."""


class PhotoError(FaceSdkError, OSError):
    """A photo is missing, truncated, unsupported or too large."""


class ReconstructionError(FaceSdkError):
    """The marks do not determine the 3-D feature points and camera poses."""


class AdaptationError(FaceSdkError):
    """The generic head could not be attached to or adapted to the reconstruction."""


class TextureError(FaceSdkError):
    """The texture image could not be made from the photos."""


class ExpressionError(FaceSdkError):
    """An expression, recipe or clip definition is malformed or unknown (names the file
    and the field), or cannot be evaluated on a model."""


class RenderError(FaceSdkError):
    """A mesh or model could not be rendered (bad camera, size, arrays or settings)."""


class ExportError(FaceSdkError):
    """A file could not be written or read back: a GLB, a picture, a model file, an
    output path (bad options, data the writer refuses, a file that is not what it
    should be)."""


class PackagingError(FaceSdkError):
    """Expression clips could not be packaged for a messaging platform."""


class BatchError(FaceSdkError):
    """A batch cannot run: its jobs file cannot be read, its output store cannot be
    reached, or an engine is unknown or not installed. A bad job does not raise this
    (its result carries the reason)."""


class InternalError(FaceSdkError):
    """A bug in facesdk, not in the input: a native routine failed in a way no input
    should cause. The message says which; please report it with the input."""
