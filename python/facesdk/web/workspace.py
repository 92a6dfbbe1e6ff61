"""The photo folder the marking tool works on: its photos, the marks as the user has them,
and the two files it writes.

- ``marks.draft.json``: everything as it stands after each change (work in progress,
  read back with ``load_marks(..., complete=False)``);
- ``marks.json``: whenever the photos with at least four marks pass the full check
  (every landmark in two photos), those photos and their marks, so that what it holds
  always passes ``facesdk marks check`` and ``facesdk build`` can use it at once.

Both are written atomically. Each photo's direction is guessed from its file name
(``front``, ``forehead``/``above``/``top``, ``chin``/``below``, ``right``, ``left``),
then from the order the photos were taken in (EXIF ``DateTimeOriginal``) in the order of
the photo guide (front, forehead, chin, right, left), then from the file names' order.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._io import write_json_atomic
from ..errors import FaceSdkError, MarksError, PhotoError
from ..marks import MIN_MARKS_PER_VIEW, load_marks
from ..photos import read_photo_info

__all__ = ["DRAFT_NAME", "MARKS_NAME", "Photo", "Workspace", "guess_views"]

MARKS_NAME = "marks.json"
DRAFT_NAME = "marks.draft.json"
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp")
#: The order of the photo guide, which the capture order is matched against.
GUIDE_ORDER = ("front", "forehead", "chin", "right", "left")
_NAME_WORDS = {
    "front": "front",
    "frontal": "front",
    "forehead": "forehead",
    "above": "forehead",
    "top": "forehead",
    "chin": "chin",
    "below": "chin",
    "bottom": "chin",
    "right": "right",
    "left": "left",
}


@dataclass(frozen=True)
class Photo:
    """One photo of the folder."""

    name: str  # relative to the folder, with forward slashes
    path: Path
    width: int
    height: int
    taken: str | None  # EXIF DateTimeOriginal (or DateTime), "YYYY:MM:DD HH:MM:SS"
    guess: str

    def public(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "url": "photos/" + "/".join(_quote(part) for part in self.name.split("/")),
            "width": self.width,
            "height": self.height,
            "view": self.guess,
            "taken": self.taken,
        }


def _quote(part: str) -> str:
    from urllib.parse import quote  # noqa: PLC0415

    return quote(part, safe="")


def _taken(path: Path) -> str | None:
    from PIL import Image  # noqa: PLC0415

    try:
        with Image.open(path) as im:
            exif = im.getexif()
            value = exif.get_ifd(0x8769).get(36867) or exif.get(306)
    except (OSError, ValueError, SyntaxError):
        return None
    return value.strip("\x00 ") if isinstance(value, str) and value.strip("\x00 ") else None


def _name_view(name: str) -> str | None:
    words = re.split(r"[^a-z]+", Path(name).stem.lower())
    found = {_NAME_WORDS[w] for w in words if w in _NAME_WORDS}
    return found.pop() if len(found) == 1 else None


def guess_views(names: list[str], taken: list[str | None]) -> list[str]:
    """Each photo's direction from its file name, else its capture order, else the
    names' order, matched to the photo guide's order; ``extra`` past five."""
    out: list[str | None] = [_name_view(n) for n in names]
    used = {v for v in out if v is not None}
    seen: set[str] = set()
    for i, v in enumerate(out):  # a direction named twice: the later ones are extras
        if v is not None and v in seen:
            out[i] = "extra"
        elif v is not None:
            seen.add(v)
    free = [v for v in GUIDE_ORDER if v not in used]
    rest = [i for i, v in enumerate(out) if v is None]
    rest.sort(key=lambda i: (taken[i] is None, taken[i] or "", names[i]))
    for i in rest:
        out[i] = free.pop(0) if free else "extra"
    return [v or "extra" for v in out]


class Workspace:
    """A folder of photos being marked (see the module's notes)."""

    def __init__(self, folder: Path) -> None:
        if not folder.is_dir():
            raise FaceSdkError(f"{folder}: not a folder of photos")
        self.folder = folder.resolve()
        self.marks_path = self.folder / MARKS_NAME
        self.draft_path = self.folder / DRAFT_NAME
        names = sorted(
            p.name
            for p in self.folder.iterdir()
            if p.suffix.lower() in PHOTO_SUFFIXES and p.is_file() and self._inside(p)
        )
        names += [n for n in self._named_in_marks() if n not in names]
        photos: list[tuple[str, Path, int, int, str | None]] = []
        for n in names:
            path = self.folder / n
            try:
                info = read_photo_info(path)
            except PhotoError:
                continue  # not a photo facesdk can read: not offered
            photos.append((n, path, info.width, info.height, _taken(path)))
        if not photos:
            raise FaceSdkError(f"{folder}: no photos (JPEG, PNG or WebP) in this folder")
        views = guess_views([p[0] for p in photos], [p[4] for p in photos])
        order = (*GUIDE_ORDER, "extra")
        self.photos = sorted(
            (Photo(*p, guess=v) for p, v in zip(photos, views, strict=True)),
            key=lambda p: (order.index(p.guess), p.name),
        )
        self.by_name = {p.name: p for p in self.photos}

    def _inside(self, path: Path) -> bool:
        try:
            return path.resolve().is_relative_to(self.folder)
        except (OSError, RuntimeError):
            return False

    def _named_in_marks(self) -> list[str]:
        """Photos that an existing marks file names inside the folder (``photos/x.jpg``)."""
        out = []
        for source in (self.marks_path, self.draft_path):
            try:
                doc = json.loads(source.read_text(encoding="utf-8"))
                images = doc.get("images", []) if isinstance(doc, dict) else []
            except (OSError, ValueError):
                continue
            for img in images if isinstance(images, list) else []:
                f = img.get("file") if isinstance(img, dict) else None
                if isinstance(f, str) and self.resolve_photo(f, listed=False) is not None:
                    rel = (self.folder / f).resolve().relative_to(self.folder).as_posix()
                    if rel not in out and Path(rel).suffix.lower() in PHOTO_SUFFIXES:
                        out.append(rel)
        return out

    def resolve_photo(self, name: str, *, listed: bool = True) -> Any:
        """The photo's path, or the HTTP status refusing it (403 outside the folder,
        404 not one of its photos); with ``listed`` false, None instead of a status."""
        bad = (
            not name
            or "\x00" in name
            or "\\" in name
            or name.startswith("/")
            or re.match(r"^[A-Za-z]:", name) is not None
            or ".." in name.split("/")
        )
        status = 403
        if not bad:
            try:
                real = (self.folder / name).resolve()
            except (OSError, RuntimeError):
                real = None
            if real is not None and real.is_relative_to(self.folder):
                if not listed:
                    return real
                rel = real.relative_to(self.folder).as_posix()
                if name in self.by_name and rel == Path(name).as_posix() and real.is_file():
                    return real
                status = 404
        return None if not listed else status

    # ------------------------------------------------------------------ documents
    def document(self, doc: Any) -> dict[str, Any]:
        """The page's marks as a ``marks.json`` document: each image's file must be a
        photo of this folder; its size comes from the photo."""
        if not isinstance(doc, dict) or not isinstance(doc.get("images"), list):
            raise MarksError("marks: expected a marks document with an images list")
        out = {k: v for k, v in doc.items() if k != "images"}
        out["version"] = 1
        images = []
        for i, raw in enumerate(doc["images"]):
            if not isinstance(raw, dict):
                raise MarksError(f"marks: images[{i}]: must be an object")
            name = raw.get("file")
            if not isinstance(name, str) or name not in self.by_name:
                raise MarksError(f"marks: images[{i}].file: not a photo of {self.folder}")
            photo = self.by_name[name]
            img = dict(raw)
            img["width"], img["height"] = photo.width, photo.height
            if img.get("hidden") == []:
                del img["hidden"]
            images.append(img)
        out["images"] = images
        return out

    def initial(self) -> tuple[dict[str, Any], str]:
        """The marks to start from and where they came from: the draft when it is
        newer than ``marks.json``, else ``marks.json``, else none; each photo not in
        them is added with its guessed direction."""
        doc: dict[str, Any] = {"version": 1, "images": []}
        source = "new"
        candidates = [p for p in (self.draft_path, self.marks_path) if p.is_file()]
        candidates.sort(key=lambda p: (-p.stat().st_mtime_ns, p != self.draft_path))
        for path in candidates:
            try:
                subject = load_marks(path, complete=path == self.marks_path)
            except FaceSdkError as exc:
                source = f"{path.name} could not be read ({exc}); starting from the photos"
                continue
            doc = subject.to_dict()
            doc["images"] = [img for img in doc["images"] if img.get("file") in self.by_name]
            source = path.name
            break
        taken = {img.get("file") for img in doc["images"]}
        views_used = {img["view"] for img in doc["images"]}
        for p in self.photos:
            if p.name not in taken:
                view = p.guess if p.guess not in views_used or p.guess == "extra" else "extra"
                doc["images"].append({"view": view, "file": p.name, "marks": {}})
                views_used.add(view)
        for img in doc["images"]:
            img.pop("width", None)
            img.pop("height", None)
        return doc, source

    def usable(self, doc: Any) -> tuple[Any, Any, list[str]]:
        """The document as a work-in-progress subject, and as the complete subject of
        its photos with at least four marks (None with the reason when those do not
        pass the check), with the photos that have marks but too few."""
        full = self.document(doc)
        draft = load_marks(full, base_dir=self.folder, complete=False)
        used = [img for img in full["images"] if len(img.get("marks") or {}) >= MIN_MARKS_PER_VIEW]
        left_out = [
            f"{img['view']} ({img['file']}: {len(img.get('marks') or {})} marks)"
            for img in full["images"]
            if 0 < len(img.get("marks") or {}) < MIN_MARKS_PER_VIEW
        ]
        try:
            subject: Any = load_marks({**full, "images": used}, base_dir=self.folder)
        except FaceSdkError as exc:
            subject = str(exc).removeprefix("<dict>: ")
        return draft, subject, left_out

    def save(self, doc: Any) -> dict[str, Any]:
        """Write the draft, and ``marks.json`` when the marked photos pass the check."""
        draft, subject, left_out = self.usable(doc)
        if isinstance(subject, str):
            write_json_atomic(self.draft_path, draft.to_dict())
            return {"draft": True, "marks": False, "message": subject, "left_out": left_out}
        # marks.json first, then the draft: the draft stays the newer of the two, so the
        # next session continues from it (a marks.json edited by hand later is newer).
        write_json_atomic(self.marks_path, subject.to_dict())
        write_json_atomic(self.draft_path, draft.to_dict())
        note = f"{MARKS_NAME} saved: {len(subject.views)} photos"
        if left_out:
            note += f" (not yet: {', '.join(left_out)}, fewer than {MIN_MARKS_PER_VIEW} marks)"
        return {"draft": True, "marks": True, "message": note, "left_out": left_out}
