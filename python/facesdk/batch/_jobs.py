"""The batch jobs format (docs/FORMATS.md, "Batch jobs"): reading and checking lines.

Everything here is pure and cheap (no photo or model is opened): the coordinator checks
every line as it streams past, and the engines run only jobs that passed.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import BatchError

#: The version of the jobs format this module reads (a line may say ``"version": 1``).
JOBS_VERSION = 1

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,127}$")
_DETAILS = ("phone", "default", "high")
_BUILD_KEYS = {
    "marks",
    "texture_size",
    "glb_texture_size",
    "detail",
    "outlines",
    "surface",
    "eyelids",
    "irises",
    "registration",
    "previews",
    "refine",
    "force",
    "ipd_mm",
}
_PACK_KEYS = {"model", "clips", "clip", "all", "platforms", "pack_name", "publisher", "identifier"}
#: A line of ``facesdk pack --batch``'s first form: the pack section's keys at the top.
_SHORT_KEYS = _PACK_KEYS | {"id", "version"}
_TOP_KEYS = {"id", "version", "build", "pack"}


@dataclass(frozen=True)
class Job:
    """One checked job: its id, the line it came from and its stages' settings.

    ``build`` and ``pack`` are plain dicts in the normalised form of docs/FORMATS.md
    (paths made absolute, defaults filled in); either may be ``None`` but not both.
    A chained job's ``pack`` has no ``model``: it packs the model its build made.
    """

    id: str
    line: int
    build: dict[str, Any] | None
    pack: dict[str, Any] | None
    where: str

    @property
    def spec(self) -> dict[str, Any]:
        """What the job's outputs depend on, as written in its ``job.json``."""
        spec: dict[str, Any] = {"id": self.id}
        if self.build is not None:
            spec["build"] = self.build
        if self.pack is not None:
            spec["pack"] = self.pack
        return spec

    @property
    def digest(self) -> str:
        """SHA-256 of :attr:`spec` in canonical JSON: a rerun skips the job when the
        ``job.json`` already there has the same."""
        text = json.dumps(self.spec, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
        return hashlib.sha256(text.encode()).hexdigest()


def is_url(text: str) -> bool:
    """Whether ``text`` names a file through fsspec (``s3://…``) rather than a path."""
    return re.match(r"^[A-Za-z][A-Za-z0-9+.\-]*://", text) is not None


def _resolve(value: str, base: Path | None) -> str:
    if is_url(value) or base is None or Path(value).is_absolute():
        return value
    return str(base / value)


def _whole(value: object, where: str, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise BatchError(f"{where}: must be a whole number from {low} to {high}, got {value!r:.60}")
    return value


def _flag(value: object, where: str) -> bool:
    if not isinstance(value, bool):
        raise BatchError(f"{where}: must be true or false, got {value!r:.60}")
    return value


def _text(value: object, where: str) -> str:
    if not isinstance(value, str) or not value.strip() or "\x00" in value:
        raise BatchError(f"{where}: must be a non-empty string, got {value!r:.60}")
    return value


def _unknown(section: Mapping[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(section) - allowed)
    if extra:
        raise BatchError(
            f"{where}: unknown key{'s' if len(extra) > 1 else ''} {', '.join(map(repr, extra))} "
            f"(expected {', '.join(sorted(allowed))})"
        )


def _build_section(raw: object, where: str, base: Path | None) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise BatchError(f"{where}: must be an object, got {raw!r:.60}")
    _unknown(raw, _BUILD_KEYS, where)
    if "marks" not in raw:
        raise BatchError(f"{where}.marks: missing (a marks.json path or URL)")
    out: dict[str, Any] = {"marks": _resolve(_text(raw["marks"], f"{where}.marks"), base)}
    for key, default in (("texture_size", 2048), ("glb_texture_size", 1024)):
        size = _whole(raw.get(key, default), f"{where}.{key}", 64, 8192)
        if size & (size - 1):
            raise BatchError(f"{where}.{key}: must be a power of two, got {size}")
        out[key] = size
    detail = raw.get("detail", "default")
    if not isinstance(detail, str) or detail not in _DETAILS:
        raise BatchError(
            f"{where}.detail: expected one of {', '.join(_DETAILS)}, got {detail!r:.60}"
        )
    out["detail"] = detail
    for key, default in (
        ("outlines", True),
        ("surface", True),
        ("eyelids", True),
        ("irises", True),
        ("registration", True),
        ("previews", False),
        ("refine", True),
        ("force", False),
    ):
        out[key] = _flag(raw.get(key, default), f"{where}.{key}")
    ipd = raw.get("ipd_mm")
    if ipd is not None and (
        not isinstance(ipd, (int, float)) or isinstance(ipd, bool) or not 40 <= ipd <= 90
    ):
        raise BatchError(f"{where}.ipd_mm: must be a number of millimetres from 40 to 90 or null")
    out["ipd_mm"] = ipd
    return out


def _pack_section(raw: object, where: str, base: Path | None, *, chained: bool) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise BatchError(f"{where}: must be an object, got {raw!r:.60}")
    _unknown(raw, _PACK_KEYS, where)
    out: dict[str, Any] = {}
    if chained:
        if "model" in raw:
            raise BatchError(f"{where}.model: a job that builds packs the model it builds")
    elif "model" not in raw:
        raise BatchError(f"{where}.model: missing (a face.glb path or URL, or a build section)")
    else:
        out["model"] = _resolve(_text(raw["model"], f"{where}.model"), base)
    given = [k for k in ("clips", "clip", "all") if k in raw]
    if len(given) != 1:
        raise BatchError(f'{where}.clips: give one of clips (a list), clip (a name) or "all": true')
    if given[0] == "all":
        if raw["all"] is not True:
            raise BatchError(f"{where}.all: must be true (or leave it out), got {raw['all']!r:.60}")
        out["clips"] = "all"
    elif given[0] == "clip":
        out["clips"] = [_text(raw["clip"], f"{where}.clip")]
    else:
        clips = raw["clips"]
        if isinstance(clips, str) and clips == "all":
            out["clips"] = "all"
        elif isinstance(clips, list) and clips and all(isinstance(c, str) and c for c in clips):
            out["clips"] = list(dict.fromkeys(clips))
        else:
            raise BatchError(f'{where}.clips: must be a list of expression names or "all"')
    platforms = raw.get("platforms", "whatsapp")
    if isinstance(platforms, str):
        platforms = [p.strip() for p in platforms.split(",") if p.strip()]
    if (
        not isinstance(platforms, list)
        or not platforms
        or not all(isinstance(p, str) and p for p in platforms)
    ):
        raise BatchError(f"{where}.platforms: must be platform names (a list or 'a,b')")
    out["platforms"] = list(dict.fromkeys(platforms))
    for key in ("pack_name", "publisher", "identifier"):
        if key in raw:
            out[key] = _text(raw[key], f"{where}.{key}")
    return out


def parse_job(raw: object, where: str, *, line: int = 0, base: Path | None = None) -> Job:
    """Check one job (a parsed JSON line) and give it in normalised form.

    ``where`` names it in messages (``jobs.jsonl:3``); ``base`` is the folder relative
    paths are read against (the jobs file's). Raises :class:`BatchError` naming the field.
    """
    if not isinstance(raw, dict):
        raise BatchError(f"{where}: a job must be a JSON object, got {type(raw).__name__}")
    version = raw.get("version", JOBS_VERSION)
    if not isinstance(version, int) or isinstance(version, bool) or version != JOBS_VERSION:
        raise BatchError(
            f"{where}: version: this facesdk reads version {JOBS_VERSION}, got {version!r:.20}"
        )
    ident = raw.get("id")
    if not isinstance(ident, str) or not _ID.fullmatch(ident) or ident in (".", ".."):
        raise BatchError(
            f"{where}: id: must be 1-128 letters, digits, '_', '-' or '.' starting with a "
            f"letter or digit (a folder name), got {ident!r:.60}"
        )
    if "build" not in raw and "pack" not in raw and "model" in raw:
        # The short form: a pack job's settings at the top of the line.
        _unknown(raw, _SHORT_KEYS, where)
        section = {k: v for k, v in raw.items() if k not in ("id", "version")}
        return Job(ident, line, None, _pack_section(section, where, base, chained=False), where)
    _unknown(raw, _TOP_KEYS, where)
    if "build" not in raw and "pack" not in raw:
        raise BatchError(f"{where}: nothing to do: give a build section, a pack section or both")
    build = _build_section(raw["build"], f"{where}: build", base) if "build" in raw else None
    pack = (
        _pack_section(raw["pack"], f"{where}: pack", base, chained=build is not None)
        if "pack" in raw
        else None
    )
    return Job(ident, line, build, pack, where)


def read_lines(
    source: str | os.PathLike[str] | Iterable[Mapping[str, Any] | str],
) -> tuple[Iterator[tuple[int, object]], str, Path | None]:
    """The raw jobs of a JSON Lines file (streamed, never read whole) or of an iterable
    of dicts / JSON strings: ``(line number, parsed value or the reason it is not
    JSON)``, the name to use in messages and the folder relative paths are read against.
    """
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        try:
            handle = path.open("r", encoding="utf-8")
        except (OSError, ValueError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise BatchError(f"{path}: cannot be read ({reason})") from None

        def lines() -> Iterator[tuple[int, object]]:
            with handle:
                number = 0
                while True:
                    try:
                        raw = handle.readline()
                    except (OSError, UnicodeDecodeError) as exc:
                        yield number + 1, _Bad(f"{path}:{number + 1}: cannot be read ({exc})")
                        return
                    if not raw:
                        return
                    number += 1
                    if raw.strip():
                        yield number, _parse_json(raw, f"{path}:{number}")

        return lines(), str(path), path.parent.resolve()

    try:
        if isinstance(source, (Mapping, bytes, bytearray)):
            raise TypeError
        stream = iter(source)
    except TypeError:
        raise BatchError(
            f"jobs: expected a jobs file or an iterable of jobs, got {type(source).__name__}"
        ) from None

    def items() -> Iterator[tuple[int, object]]:
        for number, item in enumerate(stream, 1):
            yield (
                number,
                _parse_json(item, f"jobs[{number - 1}]") if isinstance(item, str) else item,
            )

    return items(), "jobs", Path.cwd()


class _Bad(str):
    """A line that is not a job: the reason, as a str subclass to tell it from a job
    that happens to be a JSON string."""


def _parse_json(text: str, where: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        return _Bad(f"{where}: not JSON ({exc.msg} at column {exc.colno})")


def not_a_job(value: object) -> str | None:
    """The reason a line of :func:`read_lines` is not a job at all, else None."""
    return str(value) if isinstance(value, _Bad) else None
