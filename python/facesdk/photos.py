"""Reading photos: size and EXIF (orientation, focal length) from the header, pixels by OpenCV.

Marks refer to a photo *as displayed*, after its EXIF orientation is applied, so both
the reported size and the decoded pixels are oriented. A photo that is missing,
truncated, in an unsupported format or absurdly large (a decompression bomb) raises
:class:`~facesdk.errors.PhotoError` before any large allocation; one whose data the
decoder finds corrupt (libjpeg's "Corrupt JPEG data", libpng's errors) raises it
after decoding, instead of giving pixels that are partly grey.

Pillow, OpenCV and numpy are imported when a photo is first read, so that importing
this module (``facesdk marks check --no-photos``) costs nothing.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ._io import as_path
from .errors import PhotoError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray
    from PIL import Image

__all__ = [
    "MAX_PIXELS",
    "PhotoFiles",
    "PhotoInfo",
    "focal_from_exif",
    "load_photo",
    "read_photo_info",
    "typical_focal_px",
]

#: Largest photo accepted, in pixels (a 108-megapixel phone photo is below it).
MAX_PIXELS = 120_000_000
#: Largest photo file accepted, in bytes.
MAX_FILE_BYTES = 512 * 1024 * 1024

_SUPPORTED = {"JPEG": "JPEG", "PNG": "PNG", "WEBP": "WebP"}
_DIAGONAL_35MM = math.hypot(36.0, 24.0)  # mm; the diagonal of a 35 mm film frame


def typical_focal_px(width: int, height: int) -> float:
    """A phone's main camera (26 mm equivalent) at this photo size, in pixels: where
    the reconstruction starts when a photo's focal length is unknown."""
    return 26.0 * math.hypot(width, height) / _DIAGONAL_35MM


# EXIF tags (CIPA DC-008).
_ORIENTATION = 0x0112
_EXIF_IFD = 0x8769
_FOCAL_LENGTH = 0x920A
_FOCAL_35MM = 0xA405
_FOCAL_PLANE_X_RES = 0xA20E
_FOCAL_PLANE_UNIT = 0xA210
_PIXEL_X_DIMENSION = 0xA002
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}


@dataclass(frozen=True)
class PhotoInfo:
    """What the header of a photo says.

    Attributes
    ----------
    path : Path
    format : str
        ``"JPEG"``, ``"PNG"`` or ``"WebP"``.
    width, height : int
        Size as displayed, after the EXIF orientation.
    orientation : int
        The EXIF orientation tag (1 when absent).
    focal_px : float or None
        Focal length in pixels from EXIF, when the header gives enough to compute it.
    """

    path: Path
    format: str
    width: int
    height: int
    orientation: int
    focal_px: float | None


def _number(value: object) -> float | None:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return x if math.isfinite(x) and x > 0 else None


def focal_from_exif(exif: Image.Exif, *, stored_width: int, stored_height: int) -> float | None:
    """Focal length in pixels from EXIF tags, or None.

    ``FocalLengthIn35mmFilm`` is converted through the diagonal of the 35 mm frame; else
    ``FocalLength`` (mm) times ``FocalPlaneXResolution`` (pixels per unit of the sensor),
    rescaled when the stored image is smaller than ``PixelXDimension``.
    """
    sub = exif.get_ifd(_EXIF_IFD)

    def tag(key: int) -> object:
        return sub.get(key, exif.get(key))

    f35 = _number(tag(_FOCAL_35MM))
    if f35 is not None:
        return f35 * math.hypot(stored_width, stored_height) / _DIAGONAL_35MM
    focal_mm = _number(tag(_FOCAL_LENGTH))
    resolution = _number(tag(_FOCAL_PLANE_X_RES))
    unit_raw = tag(_FOCAL_PLANE_UNIT)
    unit_mm = _UNIT_MM.get(int(unit_raw)) if isinstance(unit_raw, int) else 25.4
    if focal_mm is None or resolution is None or unit_mm is None:
        return None
    focal = focal_mm * resolution / unit_mm
    sensor_width = _number(tag(_PIXEL_X_DIMENSION))
    if sensor_width is not None and sensor_width != stored_width:
        focal *= stored_width / sensor_width
    return focal


def _check_complete(path: Path, fmt: str) -> None:
    """Reject a file whose end is missing; decoders would silently fill it with grey."""
    size = path.stat().st_size
    with path.open("rb") as handle:
        handle.seek(max(0, size - 4096))
        tail = handle.read()
    if fmt == "JPEG" and b"\xff\xd9" not in tail:
        raise PhotoError(f"{path}: truncated JPEG (no end-of-image marker)")
    if fmt == "PNG" and b"IEND" not in tail:
        raise PhotoError(f"{path}: truncated PNG (no IEND chunk)")


def read_photo_info(path: str | Path, *, max_pixels: int = MAX_PIXELS) -> PhotoInfo:
    """Read a photo's header: format, displayed size, EXIF orientation and focal length.

    Raises
    ------
    PhotoError
        Missing file, unreadable or unsupported format, truncated data, or more than
        ``max_pixels`` pixels.
    """
    from PIL import Image, UnidentifiedImageError  # noqa: PLC0415

    p = as_path(path, "photo", PhotoError)
    if not p.is_file():
        raise PhotoError(f"{p}: photo not found")
    if p.stat().st_size > MAX_FILE_BYTES:
        raise PhotoError(f"{p}: file is larger than {MAX_FILE_BYTES // 2**20} MiB")
    if p.stat().st_size == 0:
        raise PhotoError(f"{p}: file is empty")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(p) as im:
                fmt = im.format or "?"
                stored_w, stored_h = im.size
                if fmt not in _SUPPORTED:
                    raise PhotoError(f"{p}: unsupported format {fmt}; use JPEG, PNG or WebP")
                if stored_w * stored_h > max_pixels:
                    raise PhotoError(
                        f"{p}: {stored_w}x{stored_h} is {stored_w * stored_h / 1e6:.0f} "
                        f"megapixels, more than the limit of {max_pixels / 1e6:.0f}"
                    )
                # Only header metadata: Image.getexif() on a PNG would decode the pixels
                # to look for an eXIf chunk after them.
                exif = Image.Exif()
                if fmt == "PNG":
                    raw = im.info.get("exif")
                    if isinstance(raw, bytes):
                        exif.load(raw)
                else:
                    exif = im.getexif()
    except Image.DecompressionBombError as exc:
        raise PhotoError(f"{p}: image is too large to decode safely ({exc})") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        if isinstance(exc, PhotoError):
            raise
        raise PhotoError(f"{p}: not a readable image ({exc})") from None
    _check_complete(p, fmt)
    orientation_raw = exif.get(_ORIENTATION, 1)
    orientation = orientation_raw if isinstance(orientation_raw, int) else 1
    if orientation not in range(1, 9):
        orientation = 1
    w, h = (stored_h, stored_w) if orientation in (5, 6, 7, 8) else (stored_w, stored_h)
    focal = focal_from_exif(exif, stored_width=stored_w, stored_height=stored_h)
    return PhotoInfo(p, _SUPPORTED[fmt], w, h, orientation, focal)


def _apply_orientation(image: NDArray[np.uint8], orientation: int) -> NDArray[np.uint8]:
    """Turn stored pixels into displayed pixels (EXIF orientation 1-8)."""
    import numpy as np  # noqa: PLC0415

    ops = {
        1: lambda a: a,
        2: lambda a: a[:, ::-1],
        3: lambda a: a[::-1, ::-1],
        4: lambda a: a[::-1],
        5: lambda a: a.transpose(1, 0, 2),
        6: lambda a: a.transpose(1, 0, 2)[:, ::-1],
        7: lambda a: a.transpose(1, 0, 2)[::-1, ::-1],
        8: lambda a: a.transpose(1, 0, 2)[::-1],
    }
    return np.ascontiguousarray(ops[orientation](image))


#: What libjpeg and libpng print when the pixel data itself is damaged (the decoders
#: then fill the rest of the picture with grey, or give up). Other messages, such as
#: libpng's "known incorrect sRGB profile", leave the pixels intact.
_DAMAGE = (
    "Corrupt JPEG data",
    "Premature end of JPEG file",
    "Inconsistent progression sequence",
    "libpng error",
)
# One capture at a time: fd 2 is the process's, and nested swaps would lose output.
_CAPTURE_LOCK = threading.Lock()


@contextlib.contextmanager
def _decoder_messages() -> Iterator[list[str]]:
    """Collect what the C decoders print on stderr while the block runs.

    libjpeg and libpng report corrupt data only by printing a warning (OpenCV gives no
    other channel), so fd 2 is pointed at a temporary file for the call. Lines that are
    not decoder damage reports (another thread's output, harmless warnings) are written
    back to stderr afterwards. When fd 2 cannot be redirected nothing is collected.
    """
    lines: list[str] = []
    with _CAPTURE_LOCK, tempfile.TemporaryFile() as sink:
        try:
            if sys.stderr is not None:
                sys.stderr.flush()  # Python's own buffered output goes out first
            saved = os.dup(2)
        except (OSError, ValueError):  # no stderr at all (a daemon), or a closed one
            saved = -1
        if saved < 0:
            yield lines
            return
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            others = []
            for line in sink.read().decode("utf-8", "replace").splitlines(keepends=True):
                if any(key in line for key in _DAMAGE):
                    lines.append(line.strip())
                else:
                    others.append(line)
            if others:
                with contextlib.suppress(OSError):
                    os.write(2, "".join(others).encode("utf-8"))


def load_photo(path: str | Path, *, max_pixels: int = MAX_PIXELS) -> NDArray[np.uint8]:
    """Decode a photo as displayed: (height, width, 3) uint8 RGB.

    RGB is what every facesdk function that takes photos expects
    (:func:`~facesdk.build_texture`, the photos of :func:`facesdk.pipeline.build`).
    OpenCV users convert with ``cv2.cvtColor(image, cv2.COLOR_RGB2BGR)``.

    Raises
    ------
    PhotoError
        As :func:`read_photo_info`, or when the pixels cannot be decoded or the decoder
        reports corrupt data (a file cut short, damaged bytes); the message names the
        file.
    """
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    info = read_photo_info(path, max_pixels=max_pixels)
    data = np.fromfile(info.path, dtype=np.uint8)
    # OpenCV 4.10 decodes straight to RGB; older versions swap channels afterwards.
    rgb_flag = getattr(cv2, "IMREAD_COLOR_RGB", None)
    flags = (cv2.IMREAD_COLOR if rgb_flag is None else rgb_flag) | cv2.IMREAD_IGNORE_ORIENTATION
    with _decoder_messages() as messages:
        image = cv2.imdecode(data, flags)
    if messages:
        reason = messages[0].removeprefix("libpng error: ")
        raise PhotoError(
            f"{info.path}: damaged {info.format} data ({reason}); the file is cut short "
            "or corrupt, copy it again from the camera"
        )
    if image is None:
        raise PhotoError(f"{info.path}: the {info.format} data could not be decoded")
    if rgb_flag is None:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    oriented = _apply_orientation(np.asarray(image, dtype=np.uint8), info.orientation)
    if oriented.shape[:2] != (info.height, info.width):
        raise PhotoError(
            f"{info.path}: decoded size {oriented.shape[1]}x{oriented.shape[0]} "
            f"does not match the header's {info.width}x{info.height}"
        )
    return oriented


class PhotoFiles(Mapping[str, "NDArray[np.uint8]"]):
    """Photos by name, decoded from their files (:func:`load_photo`) each time one is
    looked up, and never kept: a mapping to hand :func:`facesdk.build_texture`, which
    looks each photo up once, so that the photos are never all in memory at once (five
    12-megapixel photos are 180 MB). Membership, iteration and ``len`` read no file."""

    def __init__(
        self, files: Mapping[str, str | os.PathLike[str]], *, max_pixels: int = MAX_PIXELS
    ) -> None:
        self._files = {str(name): Path(os.fspath(file)) for name, file in files.items()}
        self._max_pixels = max_pixels

    def __getitem__(self, name: str) -> NDArray[np.uint8]:
        return load_photo(self._files[name], max_pixels=self._max_pixels)

    def __contains__(self, name: object) -> bool:
        return name in self._files

    def __iter__(self) -> Iterator[str]:
        return iter(self._files)

    def __len__(self) -> int:
        return len(self._files)

    def __repr__(self) -> str:
        files = {name: str(file) for name, file in self._files.items()}
        return f"PhotoFiles({files!r})"
