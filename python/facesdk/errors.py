"""The one exception hierarchy of facesdk.

Every error a user can cause is a :class:`FaceSdkError`; the CLI prints its message as one
line and exits with code 2. Anything else escaping facesdk is a bug (exit code 1).
"""

from __future__ import annotations

__all__ = [
    "AdaptationError",
    "ExportError",
    "FaceSdkError",
    "MarksError",
    "PackagingError",
    "PhotoError",
    "ReconstructionError",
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


class ExportError(FaceSdkError):
    """A model could not be written."""


class PackagingError(FaceSdkError):
    """Expression clips could not be packaged for a messaging platform."""
