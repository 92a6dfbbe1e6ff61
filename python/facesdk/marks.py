"""The marks a user placed on the photos: ``marks.json`` version 1 (docs/FORMATS.md).

:func:`load_marks` reads and validates a marks file (or a dict in the same format) into a
:class:`Subject`. Every problem is a :class:`~facesdk.errors.MarksError` whose message
names the file, the image and the field; nothing is guessed or silently repaired.
Importers turn LabelMe JSON and ``view,landmark,x,y`` CSV into the same format.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._io import as_path, write_json_atomic
from .errors import MarksError, PhotoError
from .landmarks import LANDMARK_INDEX, LANDMARKS, VIEWS, closest_name
from .photos import read_photo_info

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

__all__ = [
    "IPD_RANGE_MM",
    "MIN_MARKS_PER_VIEW",
    "MIN_VIEWS_PER_LANDMARK",
    "Subject",
    "View",
    "check_ipd_mm",
    "coverage_table",
    "import_csv",
    "import_labelme",
    "load_marks",
    "save_marks",
]

MIN_MARKS_PER_VIEW = 4
MIN_VIEWS_PER_LANDMARK = 2
DEFAULT_IPD_MM = 63.0
#: Inter-pupillary distances accepted, in millimetres (adults are about 50-75).
IPD_RANGE_MM = (30.0, 100.0)

_log = logging.getLogger(__name__)

_TOP_KEYS = ("version", "subject", "ipd_mm", "images")
_IMAGE_KEYS = ("view", "file", "width", "height", "focal_px", "marks", "hidden", "mask")
_PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp")


@dataclass(frozen=True)
class View:
    """One photo and the marks on it.

    Attributes
    ----------
    view : str
        ``front``, ``forehead``, ``chin``, ``right``, ``left`` or ``extra``.
    width, height : int
        Photo size in pixels, as displayed.
    marks : dict[str, tuple[float, float]]
        Landmark name to ``(x, y)`` pixels, x right, y down, origin at the top-left
        corner. Only visible landmarks are present.
    file : Path or None
        The photo, resolved against the marks file's folder.
    focal_px : float or None
        Focal length in pixels, from the marks file or the photo's EXIF; None when
        unknown (the reconstruction then estimates it).
    focal_source : str
        ``"marks"``, ``"exif"`` or ``"unknown"``.
    hidden : tuple[str, ...]
        Landmarks the user said are not visible in this photo (the marking tool's
        "not visible"), in landmark order. Informative only: an unmarked landmark is
        not visible either way.
    mask : Path or None
        The user's own mask of the person in this photo (white: the person), resolved
        against the marks file's folder; used instead of the automatic segmentation.
    """

    view: str
    width: int
    height: int
    marks: dict[str, tuple[float, float]]
    file: Path | None = None
    focal_px: float | None = None
    focal_source: str = "unknown"
    hidden: tuple[str, ...] = ()
    mask: Path | None = None

    def points(self) -> NDArray[np.float64]:
        """(14, 2) float64 pixel coordinates in landmark order, NaN where not marked."""
        import numpy as np  # noqa: PLC0415

        out = np.full((len(LANDMARKS), 2), np.nan)
        for name, xy in self.marks.items():
            out[LANDMARK_INDEX[name]] = xy
        return out


@dataclass(frozen=True)
class Subject:
    """A person's photos and marks, validated.

    Attributes
    ----------
    views : tuple[View, ...]
    ipd_mm : float
        Inter-pupillary distance that sets the model's real size.
    name : str or None
        The free-text ``subject`` field.
    source : str
        Where the marks came from (a path, or ``"<dict>"``), used in messages.
    """

    views: tuple[View, ...]
    ipd_mm: float = DEFAULT_IPD_MM
    name: str | None = None
    source: str = "<dict>"
    base_dir: Path = field(default_factory=Path.cwd)

    def observations(self) -> NDArray[np.float64]:
        """(F, 14, 2) float64 marks of every view, NaN where a landmark is not marked."""
        import numpy as np  # noqa: PLC0415

        return np.stack([v.points() for v in self.views])

    def to_dict(self) -> dict[str, Any]:
        """The ``marks.json`` document of this subject (file paths relative to base_dir)."""
        images = []
        for v in self.views:
            entry: dict[str, Any] = {"view": v.view}
            if v.file is not None:
                entry["file"] = os.path.relpath(v.file, self.base_dir)
            entry["width"], entry["height"] = v.width, v.height
            if v.focal_source == "marks" and v.focal_px is not None:
                entry["focal_px"] = v.focal_px
            entry["marks"] = {n: list(v.marks[n]) for n in LANDMARKS if n in v.marks}
            if v.hidden:
                entry["hidden"] = list(v.hidden)
            if v.mask is not None:
                entry["mask"] = os.path.relpath(v.mask, self.base_dir)
            images.append(entry)
        doc: dict[str, Any] = {"version": 1}
        if self.name is not None:
            doc["subject"] = self.name
        doc["ipd_mm"] = self.ipd_mm
        doc["images"] = images
        return doc


class _Where:
    """Builds messages that name the file, the image and the field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, where: str, problem: str) -> MarksError:
        return MarksError(
            f"{self.source}: {where}: {problem}" if where else f"{self.source}: {problem}"
        )


def _image_label(index: int, view: object) -> str:
    return f'images[{index}] (view "{view}")' if isinstance(view, str) else f"images[{index}]"


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _unknown_keys(obj: Mapping[str, Any], allowed: tuple[str, ...]) -> list[str]:
    return [k for k in obj if k not in allowed]


def _suggest(name: object, choices: tuple[str, ...]) -> str:
    # Keys of a dict given to load_marks need not be strings.
    close = closest_name(str(name), choices)
    return f' (did you mean "{close}"?)' if close else f" (valid: {', '.join(choices)})"


def _shown(value: object) -> str:
    """``value`` as an error message shows it: its JSON where it has one, else a short
    ``repr`` (an array, bytes or another Python object passed to the API)."""
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_ipd_mm(value: object, where: str = "ipd_mm") -> float:
    """``value`` as an inter-pupillary distance in millimetres, or a
    :class:`~facesdk.errors.MarksError` that starts with ``where`` (the file and field,
    or the argument; nothing when empty) and says what a valid value is.

    The same check for ``ipd_mm`` in a marks file, the ``ipd_mm=`` arguments of the API
    and ``--ipd-mm`` on the command line: a value outside :data:`IPD_RANGE_MM` would
    scale the model to no human size.
    """
    low, high = IPD_RANGE_MM
    prefix = f"{where}: " if where else ""
    if not _is_number(value) or not math.isfinite(float(value)):  # type: ignore[arg-type]
        raise MarksError(f"{prefix}must be a number of millimetres, got {_shown(value)}")
    ipd = float(value)  # type: ignore[arg-type]
    if not low <= ipd <= high:
        raise MarksError(
            f"{prefix}{ipd:g} mm is not a human inter-pupillary distance "
            f"({low:g}-{high:g} mm; adults are about 50-75)"
        )
    return ipd


def _positive_number(value: object, where: str, what: str, w: _Where) -> float:
    if not _is_number(value):
        raise w.error(where, f"{what} must be a number, got {_shown(value)}")
    x = float(value)  # type: ignore[arg-type]
    if not math.isfinite(x):
        raise w.error(where, f"{what} must be finite, got {value}")
    if x <= 0:
        raise w.error(where, f"{what} must be positive, got {value}")
    return x


def _parse_hidden(
    raw: object, label: str, marks: Mapping[str, object], w: _Where
) -> tuple[str, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise w.error(f"{label}: hidden", f"must be a list of landmark names, got {_shown(raw)}")
    for i, name in enumerate(raw):
        where = f"{label}: hidden[{i}]"
        if not isinstance(name, str) or name not in LANDMARK_INDEX:
            raise w.error(
                where, f"unknown landmark {_shown(name)}" + _suggest(str(name), LANDMARKS)
            )
        if name in marks:
            raise w.error(where, f"{name} is marked in this photo, so it cannot be hidden")
    return tuple(n for n in LANDMARKS if n in raw)


def _parse_mask(
    raw: object, label: str, base_dir: Path, size: tuple[int, int], w: _Where, *, check: bool
) -> Path | None:
    if raw is None:
        return None
    if not isinstance(raw, str) or not raw or "\x00" in raw:
        raise w.error(f"{label}: mask", "must be a non-empty string (an image file name)")
    path = (base_dir / raw).resolve()
    if check:
        try:
            info = read_photo_info(path)
        except PhotoError as exc:
            raise w.error(f"{label}: mask", str(exc)) from None
        if abs(info.width * size[1] - info.height * size[0]) > 0.01 * info.height * size[0]:
            raise w.error(
                f"{label}: mask",
                f"{info.width}x{info.height} is not the photo's {size[0]}x{size[1]} "
                "(or a uniform scale of it)",
            )
    return path


def _parse_image(
    index: int, raw: object, base_dir: Path, w: _Where, *, check_photos: bool, complete: bool
) -> View:
    if not isinstance(raw, dict):
        raise w.error(f"images[{index}]", "must be an object")
    label = _image_label(index, raw.get("view"))
    for key in _unknown_keys(raw, _IMAGE_KEYS):
        raise w.error(f"{label}: {key}", "unknown key" + _suggest(key, _IMAGE_KEYS))
    view = raw.get("view")
    if view is None:
        raise w.error(f"{label}: view", "missing (one of " + ", ".join(VIEWS) + ")")
    if not isinstance(view, str) or view not in VIEWS:
        raise w.error(f"{label}: view", f"unknown view {_shown(view)}" + _suggest(str(view), VIEWS))

    file: Path | None = None
    info = None
    if "file" in raw:
        if not isinstance(raw["file"], str) or not raw["file"] or "\x00" in raw["file"]:
            raise w.error(f"{label}: file", "must be a non-empty string (a file name)")
        file = (base_dir / raw["file"]).resolve()
        if check_photos:
            try:
                info = read_photo_info(file)
            except PhotoError as exc:
                raise w.error(f"{label}: file", str(exc)) from None

    size: list[int] = []
    for key in ("width", "height"):
        value = raw.get(key)
        if value is None:
            if info is None:
                raise w.error(
                    f"{label}: {key}", "missing (required when there is no photo to read it from)"
                )
            size.append(info.width if key == "width" else info.height)
            continue
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise w.error(f"{label}: {key}", f"must be a positive integer, got {_shown(value)}")
        size.append(value)
    width, height = size
    if info is not None and (width, height) != (info.width, info.height):
        raise w.error(
            f"{label}: width/height",
            f"{width}x{height} does not match the photo {info.path.name}, which is "
            f"{info.width}x{info.height} as displayed (after EXIF orientation)",
        )

    focal: float | None = None
    focal_source = "unknown"
    if raw.get("focal_px") is not None:
        focal = _positive_number(raw["focal_px"], f"{label}: focal_px", "focal_px", w)
        focal_source = "marks"
    elif info is not None and info.focal_px is not None:
        focal, focal_source = info.focal_px, "exif"

    marks_raw = raw.get("marks")
    if marks_raw is None:
        raise w.error(f"{label}: marks", "missing")
    if not isinstance(marks_raw, dict):
        raise w.error(f"{label}: marks", "must be an object mapping landmark names to [x, y]")
    marks: dict[str, tuple[float, float]] = {}
    for name, xy in marks_raw.items():
        where = f"{label}: marks.{name}"
        if name not in LANDMARK_INDEX:
            raise w.error(where, "unknown landmark" + _suggest(name, LANDMARKS))
        if not isinstance(xy, list) or len(xy) != 2 or not all(_is_number(c) for c in xy):
            raise w.error(where, f"must be [x, y] with two numbers, got {_shown(xy)}")
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise w.error(where, f"non-finite coordinate {xy}")
        if not (0.0 <= x <= width and 0.0 <= y <= height):
            raise w.error(where, f"[{x:g}, {y:g}] is outside the {width}x{height} image")
        marks[name] = (x, y)
    hidden = _parse_hidden(raw.get("hidden"), label, marks, w)
    mask = _parse_mask(raw.get("mask"), label, base_dir, (width, height), w, check=check_photos)
    if complete and len(marks) < MIN_MARKS_PER_VIEW:
        raise w.error(
            f"{label}: marks",
            f"only {len(marks)} landmark(s) marked; a photo needs at least {MIN_MARKS_PER_VIEW}",
        )
    return View(view, width, height, marks, file, focal, focal_source, hidden, mask)


def _parse(
    doc: object, source: str, base_dir: Path, *, check_photos: bool, complete: bool = True
) -> Subject:
    w = _Where(source)
    if not isinstance(doc, dict):
        raise w.error("", "the document must be a JSON object")
    for key in _unknown_keys(doc, _TOP_KEYS):
        raise w.error(key, "unknown key" + _suggest(key, _TOP_KEYS))
    if "version" not in doc:
        raise w.error("version", "missing (this reader understands version 1)")
    version = doc["version"]
    if not isinstance(version, int) or isinstance(version, bool) or version != 1:
        raise w.error(
            "version", f"unsupported version {_shown(version)} (this reader understands 1)"
        )
    name = doc.get("subject")
    if name is not None and not isinstance(name, str):
        raise w.error("subject", "must be a string")
    ipd = DEFAULT_IPD_MM
    if doc.get("ipd_mm") is not None:
        ipd = check_ipd_mm(doc["ipd_mm"], f"{source}: ipd_mm")
    images = doc.get("images")
    if images is None:
        raise w.error("images", "missing")
    if not isinstance(images, list):
        raise w.error("images", "must be a list")
    if complete and len(images) < 2:
        raise w.error(
            "images", f"{len(images)} image(s); at least 2 are needed (the method uses 5)"
        )
    views = [
        _parse_image(i, raw, base_dir, w, check_photos=check_photos, complete=complete)
        for i, raw in enumerate(images)
    ]
    seen: dict[str, int] = {}
    for i, v in enumerate(views):
        if v.view != "extra" and v.view in seen:
            raise w.error(
                f"{_image_label(i, v.view)}: view",
                f'duplicated view "{v.view}" (also images[{seen[v.view]}])',
            )
        seen[v.view] = i
    for name_ in LANDMARKS if complete else ():
        where_seen = [v.view for v in views if name_ in v.marks]
        if len(where_seen) < MIN_VIEWS_PER_LANDMARK:
            seen_text = f"only in {where_seen[0]}" if where_seen else "in no photo"
            raise w.error(
                f"landmark {name_}",
                f"marked {seen_text}; every landmark must be marked in at least "
                f"{MIN_VIEWS_PER_LANDMARK} photos",
            )
    return Subject(tuple(views), ipd, name, source, base_dir)


def load_marks(
    source: str | os.PathLike[str] | Mapping[str, Any],
    *,
    base_dir: str | os.PathLike[str] | None = None,
    check_photos: bool = True,
    complete: bool = True,
) -> Subject:
    """Read and validate a ``marks.json`` (a path) or a dict in the same format.

    Parameters
    ----------
    source
        Path of a marks file, or the parsed document.
    base_dir
        Folder that relative ``file`` paths are resolved against; defaults to the marks
        file's folder (or the current folder for a dict).
    check_photos
        Read the header of every listed photo (existence, size, EXIF focal). Turn off to
        reconstruct from marks whose photos are elsewhere; then ``width`` and
        ``height`` are required.
    complete
        Require what a reconstruction needs: at least 2 photos, 4 marks on each and
        every landmark in at least 2 photos. Turn off to read work in progress (the
        marking tool's ``marks.draft.json``); every field is still checked.

    Raises
    ------
    MarksError
        Naming the file, the image and the field.
    """
    base = None if base_dir is None else as_path(base_dir, "base_dir", MarksError)
    if isinstance(source, Mapping):
        return _parse(
            dict(source),
            "<dict>",
            base or Path.cwd(),
            check_photos=check_photos,
            complete=complete,
        )
    path = as_path(source, "marks", MarksError)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MarksError(f"{path}: marks file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MarksError(f"{path}: cannot be read ({exc})") from None
    try:
        # NaN and Infinity (not JSON, but Python writes them) parse to floats, as 1e999
        # does, so that the field checks below refuse them naming the image and field.
        doc = json.loads(text, parse_constant=float)
    except json.JSONDecodeError as exc:
        raise MarksError(
            f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except (ValueError, RecursionError) as exc:
        raise MarksError(f"{path}: not a marks document ({exc})") from None
    return _parse(doc, str(path), base or path.parent, check_photos=check_photos, complete=complete)


def save_marks(subject: Subject, path: str | os.PathLike[str]) -> Path:
    """Write ``subject`` as ``marks.json`` version 1 (atomically)."""
    target = Path(path)
    rebased = Subject(
        subject.views, subject.ipd_mm, subject.name, str(target), target.parent.resolve()
    )
    return write_json_atomic(target, rebased.to_dict())


# ---------------------------------------------------------------------------- importers


def _view_from_name(name: str) -> str | None:
    stem = Path(name).stem.lower()
    return stem if stem in VIEWS[:-1] else None


def _find_photo(folder: Path, stem: str) -> Path | None:
    for suffix in _PHOTO_SUFFIXES:
        for candidate in (folder / f"{stem}{suffix}", folder / f"{stem}{suffix.upper()}"):
            if candidate.is_file():
                return candidate
    return None


def import_labelme(
    files: Mapping[str, str | os.PathLike[str]] | Iterable[str | os.PathLike[str]],
    *,
    ipd_mm: float | None = None,
) -> dict[str, Any]:
    """Build a marks document from LabelMe JSON files, one per photo.

    ``files`` maps view names to LabelMe files, or lists files whose name (or whose
    ``imagePath``) is a view name such as ``front.json``. Point shapes labelled with
    landmark names become marks; other shapes are ignored. Returns the document
    (validate it with :func:`load_marks`).

    A file whose ``imagePath`` names a photo that does not exist is imported without
    its photo, and a warning naming both is logged on the ``facesdk.marks`` logger (the
    ``facesdk`` command prints it on stderr).
    """
    items: list[tuple[str | None, Path]]
    if isinstance(files, (str, os.PathLike)):
        files = [files]  # one file, not the characters of its name
    if isinstance(files, Mapping):
        items = []
        for view, p in files.items():
            if not isinstance(view, str):
                raise MarksError(f"files: view names must be strings, got {view!r}")
            items.append((view, as_path(p, f"files[{view!r}]", MarksError)))
    else:
        try:
            listed = list(files) if not isinstance(files, (bytes, bytearray)) else None
        except TypeError:  # not iterable after all (a 0-d array)
            listed = None
        if listed is None:
            raise MarksError(f"files: expected LabelMe file names, got {_shown(files)}")
        items = [(None, as_path(p, "files", MarksError)) for p in listed]
    images = []
    for given_view, path in items:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise MarksError(f"{path}: LabelMe file not found") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MarksError(f"{path}: not a LabelMe JSON file ({exc})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("shapes"), list):
            raise MarksError(f"{path}: shapes: missing; not a LabelMe JSON file")
        image_path = doc.get("imagePath")
        view = given_view
        if view is None:
            view = _view_from_name(path.name) or (
                _view_from_name(image_path) if isinstance(image_path, str) else None
            )
        if view is None or view not in VIEWS:
            raise MarksError(
                f"{path}: cannot tell which view this is; name it front.json, right.json, ... "
                "or pass VIEW=FILE"
            )
        marks: dict[str, list[float]] = {}
        for k, shape in enumerate(doc["shapes"]):
            if not isinstance(shape, dict) or shape.get("shape_type", "point") != "point":
                continue
            label = shape.get("label")
            where = f"{path}: shapes[{k}]"
            if not isinstance(label, str) or label not in LANDMARK_INDEX:
                raise MarksError(
                    f"{where}: label: unknown landmark {_shown(label)}"
                    + _suggest(str(label), LANDMARKS)
                )
            pts = shape.get("points")
            if not (
                isinstance(pts, list)
                and len(pts) == 1
                and isinstance(pts[0], list)
                and len(pts[0]) == 2
            ):
                raise MarksError(f"{where}: points: a point shape needs exactly one [x, y]")
            if label in marks:
                raise MarksError(f"{where}: label: {label} is marked twice in this photo")
            marks[label] = [pts[0][0], pts[0][1]]
        entry: dict[str, Any] = {"view": view}
        if isinstance(image_path, str) and image_path and "\x00" not in image_path:
            photo = (path.parent / image_path).resolve()
            if photo.is_file():
                entry["file"] = str(photo)
            else:
                # Not an error: marks without their photo still reconstruct. But the
                # model will have no texture from this view, which the user must hear.
                _log.warning(
                    "%s: imagePath %s: no such photo (%s); the %s view is imported "
                    "without its photo",
                    path,
                    _shown(image_path),
                    photo,
                    view,
                )
        for key, src in (("width", "imageWidth"), ("height", "imageHeight")):
            if src in doc:
                entry[key] = doc[src]
        entry["marks"] = marks
        images.append(entry)
    out: dict[str, Any] = {"version": 1}
    if ipd_mm is not None:
        out["ipd_mm"] = ipd_mm
    out["images"] = images
    return out


def import_csv(
    path: str | os.PathLike[str],
    *,
    photos: Mapping[str, str | os.PathLike[str]] | None = None,
    sizes: Mapping[str, tuple[int, int]] | None = None,
    ipd_mm: float | None = None,
) -> dict[str, Any]:
    """Build a marks document from a CSV with the header ``view,landmark,x,y``.

    A CSV carries no image size, so each view needs a photo (``photos[view]``, or a file
    named ``VIEW.jpg``/``.png``/``.webp`` beside the CSV) or a size (``sizes[view] =
    (width, height)``).
    """
    p = as_path(path, "csv", MarksError)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise MarksError(f"{p}: CSV file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MarksError(f"{p}: cannot be read ({exc})") from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None or [h.strip().lower() for h in header] != ["view", "landmark", "x", "y"]:
        raise MarksError(f"{p}: line 1: the header must be exactly view,landmark,x,y")
    per_view: dict[str, dict[str, list[float]]] = {}
    for lineno, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 4:
            raise MarksError(f"{p}: line {lineno}: expected 4 columns, got {len(row)}")
        view, name, xs, ys = (c.strip() for c in row)
        if view not in VIEWS:
            raise MarksError(
                f"{p}: line {lineno}: view: unknown view {view!r}" + _suggest(view, VIEWS)
            )
        if view == "extra":
            raise MarksError(f"{p}: line {lineno}: view: extra views cannot be told apart in CSV")
        if name not in LANDMARK_INDEX:
            raise MarksError(
                f"{p}: line {lineno}: landmark: unknown landmark {name!r}"
                + _suggest(name, LANDMARKS)
            )
        try:
            x, y = float(xs), float(ys)
        except ValueError:
            raise MarksError(f"{p}: line {lineno}: x/y: not numbers ({xs!r}, {ys!r})") from None
        marks = per_view.setdefault(view, {})
        if name in marks:
            raise MarksError(f"{p}: line {lineno}: landmark: {name} appears twice for view {view}")
        marks[name] = [x, y]
    images = []
    for view, marks in per_view.items():
        entry: dict[str, Any] = {"view": view}
        photo = (
            as_path(photos[view], f"photos[{view!r}]", MarksError)
            if photos and view in photos
            else _find_photo(p.parent, view)
        )
        if photo is not None:
            entry["file"] = str(photo.resolve())
        elif sizes and view in sizes:
            size = sizes[view]
            if not (isinstance(size, (tuple, list)) and len(size) == 2):
                raise MarksError(f"sizes[{view!r}]: expected (width, height), got {size!r}")
            entry["width"], entry["height"] = size  # load_marks checks the numbers
        else:
            raise MarksError(
                f"{p}: view {view}: no photo {view}.jpg beside the CSV and no size given; "
                "pass --photo VIEW=FILE or --size VIEW=WIDTHxHEIGHT"
            )
        entry["marks"] = marks
        images.append(entry)
    out: dict[str, Any] = {"version": 1}
    if ipd_mm is not None:
        out["ipd_mm"] = ipd_mm
    out["images"] = images
    return out


def coverage_table(subject: Subject) -> str:
    """A text table: which landmark is marked in which view, and what is missing."""
    headers = [v.view for v in subject.views]
    width = max(len(n) for n in LANDMARKS)
    cols = [max(len(h), 3) for h in headers]
    lines = [
        "landmark".ljust(width)
        + "  "
        + "  ".join(h.ljust(c) for h, c in zip(headers, cols, strict=True))
        + "  views"
    ]
    for name in LANDMARKS:
        cells = ["x" if name in v.marks else "-" for v in subject.views]
        count = sum(c == "x" for c in cells)
        lines.append(
            name.ljust(width)
            + "  "
            + "  ".join(c.ljust(w) for c, w in zip(cells, cols, strict=True))
            + f"  {count}"
        )
    counts = [len(v.marks) for v in subject.views]
    lines.append(
        "marks".ljust(width)
        + "  "
        + "  ".join(str(n).ljust(w) for n, w in zip(counts, cols, strict=True))
    )
    missing = [
        f"{v.view}: {', '.join(n for n in LANDMARKS if n not in v.marks)}"
        for v in subject.views
        if len(v.marks) < len(LANDMARKS)
    ]
    if missing:
        lines.append("")
        lines.append("not marked (treated as not visible):")
        lines.extend(f"  {m}" for m in missing)
    return "\n".join(lines)
