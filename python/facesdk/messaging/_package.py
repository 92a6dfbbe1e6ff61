"""``package``: a face model and expression clips in, every file a messaging client
needs out, in memory, with a manifest.

Nothing touches the disk until :meth:`Package.write`, which writes the whole package
atomically (a temporary folder renamed into place). No global state: a backend may call
:func:`package` from threads or a process pool.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FaceSdkError, PackagingError
from ..expressions.library import Clip, Library, default_library, parse_library
from .encode import Encoded, encode
from .frames import Frames, FrameStyle, clip_times_ms, render_clip
from .rules import PLATFORMS, Rule, rules_for

__all__ = ["MANIFEST_VERSION", "Package", "PackageFile", "package"]

#: The version of ``manifest.json`` this module writes.
MANIFEST_VERSION = 1
_DEFAULT_EMOJI = ("🙂",)
_IDENTIFIER = re.compile(r"^[A-Za-z0-9_.\-]{1,128}$")


@dataclass(frozen=True)
class PackageFile:
    """One file of a package.

    Attributes
    ----------
    platform, role : str
        Which client it is for and what it is there (``sticker``, ``static``,
        ``tray``, a size name, ``pack``, ``model``).
    name : str
        Its path relative to the manifest (``whatsapp/joy.webp``).
    mime : str
    data : bytes
    format : str
        ``webp``, ``webm``, ``apng``, ``gif``, ``png``, ``glb`` or ``json``.
    width, height, frames : int
        0 for files without pixels (``contents.json``).
    frame_ms : tuple of int
        Each frame's duration.
    fps : float
    duration_ms : int
    clip : str or None
        The expression it plays.
    emoji : tuple of str
        The emoji the clip stands for (a sticker's ``emojis`` on WhatsApp, the
        ``emoji_list`` of Telegram's ``InputSticker``).
    settings : dict
        The encoder's settings.
    reduced : tuple of str
        What was reduced to meet the platform's cap.
    """

    platform: str
    role: str
    name: str
    mime: str
    data: bytes
    format: str = ""
    width: int = 0
    height: int = 0
    frames: int = 0
    frame_ms: tuple[int, ...] = ()
    fps: float = 0.0
    duration_ms: int = 0
    clip: str | None = None
    emoji: tuple[str, ...] = ()
    settings: Mapping[str, Any] = field(default_factory=dict)
    reduced: tuple[str, ...] = ()

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    def entry(self) -> dict[str, Any]:
        """The file's line in ``manifest.json``."""
        return {
            "platform": self.platform,
            "role": self.role,
            "name": self.name,
            "mime": self.mime,
            "format": self.format,
            "bytes": len(self.data),
            "sha256": self.sha256,
            "width": self.width,
            "height": self.height,
            "frames": self.frames,
            "fps": round(self.fps, 3),
            "duration_ms": self.duration_ms,
            "clip": self.clip,
            "emoji": list(self.emoji),
            "settings": dict(self.settings),
            "reduced": list(self.reduced),
        }


@dataclass(frozen=True)
class Package:
    """The files of :func:`package`, in memory, and their manifest."""

    files: tuple[PackageFile, ...]
    clips: tuple[str, ...]
    platforms: tuple[str, ...]
    notes: tuple[str, ...] = ()

    @property
    def manifest(self) -> dict[str, Any]:
        """``manifest.json`` as a document (docs/FORMATS.md)."""
        return {
            "version": MANIFEST_VERSION,
            "clips": list(self.clips),
            "platforms": list(self.platforms),
            "files": [f.entry() for f in self.files],
            "notes": list(self.notes),
        }

    def manifest_bytes(self) -> bytes:
        return (json.dumps(self.manifest, indent=1, ensure_ascii=False) + "\n").encode()

    def file(self, name: str) -> PackageFile:
        """The file called ``name`` (relative to the manifest)."""
        for f in self.files:
            if f.name == name:
                return f
        raise PackagingError(f"{name!r}: no such file in the package")

    def for_platform(self, platform: str) -> list[PackageFile]:
        return [f for f in self.files if f.platform == platform]

    def write(self, folder: str | os.PathLike[str]) -> Path:
        """Write every file and ``manifest.json`` under ``folder``, atomically: the
        files appear together or not at all. An existing ``folder`` must be empty or
        hold a package written before (it is replaced); returns the folder."""
        out = Path(folder)
        if out.exists() and not out.is_dir():
            raise PackagingError(f"{out}: exists and is not a folder")
        if out.is_dir() and any(out.iterdir()) and not (out / "manifest.json").is_file():
            raise PackagingError(
                f"{out}: is not empty and holds no package; choose an empty or new folder"
            )
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        except OSError as exc:
            raise PackagingError(f"{out}: cannot be written ({exc.strerror or exc})") from None
        try:
            for f in self.files:
                path = tmp / f.name
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(f.data)
            (tmp / "manifest.json").write_bytes(self.manifest_bytes())
            if out.is_dir():
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
                os.replace(out, old / "package")
                os.replace(tmp, out)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, out)
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise PackagingError(f"{out}: cannot be written ({exc.strerror or exc})") from None
        return out


def _model(model: Any) -> Any:
    if hasattr(model, "geometry") and hasattr(model, "landmarks"):
        return model
    if isinstance(model, (str, os.PathLike, bytes, bytearray, memoryview)):
        from ..animated import load_model  # noqa: PLC0415

        where = f"{os.fspath(model)}" if isinstance(model, (str, os.PathLike)) else "model"
        try:
            return load_model(bytes(model) if not isinstance(model, (str, os.PathLike)) else model)
        except FaceSdkError as exc:
            text = str(exc)
            raise PackagingError(text if text.startswith(where) else f"{where}: {text}") from None
    raise PackagingError(
        f"model: expected a FaceModel or a face.glb (path or bytes), got {type(model).__name__}"
    )


def _clips(clips: Any, library: Library) -> tuple[list[Clip], Library]:
    """The clips asked for, and a library holding them all (their recipes evaluated on
    the model by name)."""
    if isinstance(clips, (str, Clip, Mapping)):
        clips = [clips]
    if not isinstance(clips, Iterable) or isinstance(clips, (bytes, bytearray)):
        raise PackagingError(
            f"clip: expected an expression name, a clip or a list of them, got {clips!r}"
        )
    out: list[Clip] = []
    for k, c in enumerate(list(clips)):
        if isinstance(c, str):
            if c not in library.clips:
                from ..landmarks import closest_name  # noqa: PLC0415

                close = closest_name(c, list(library.clips))
                hint = f' (did you mean "{close}"?)' if close else ""
                raise PackagingError(
                    f"clip {c!r}: no such expression{hint}; there are {', '.join(library.clips)}"
                )
            out.append(library.clips[c])
        elif isinstance(c, Clip):
            out.append(c)
        elif isinstance(c, Mapping):
            name = str(c.get("name", f"clip{k + 1}"))
            body = {key: value for key, value in c.items() if key != "name"}
            try:
                lib = parse_library({"version": 1, "clips": {name: body}}, f"clip {name!r}")
                merged = library.merged(lib)
            except FaceSdkError as exc:
                raise PackagingError(str(exc)) from None
            out.append(merged.clips[name])
        else:
            raise PackagingError(f"clip[{k}]: expected a name or a clip, got {type(c).__name__}")
    if not out:
        raise PackagingError("clip: no clips given")
    names = [c.name for c in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise PackagingError(f"clip: {', '.join(twice)} given twice")
    for c in out:
        if not re.fullmatch(r"[A-Za-z0-9_\-]{1,64}", c.name):
            raise PackagingError(
                f"clip {c.name!r}: a clip's name becomes a file name: letters, digits, _ and -"
            )
    extra = {c.name: c for c in out if library.clips.get(c.name) is not c}
    if extra:
        try:
            library = library.merged(Library(clips=extra))
        except FaceSdkError as exc:
            raise PackagingError(str(exc)) from None
    return out, library


def _posed(model: Any, clips: list[Clip], library: Library) -> Any:
    """``model`` carrying the morph targets the clips play."""
    needed = sorted({t for c in clips for t in c.tracks})
    have = set(getattr(getattr(model, "morphs", None), "names", ()))
    if set(needed) <= have:
        return model
    try:
        return model.with_expressions(needed, library=library)
    except FaceSdkError as exc:
        raise PackagingError(f"model: its expressions cannot be evaluated ({exc})") from None


def _still_index(weights: Mapping[str, Sequence[float]], count: int) -> int:
    """The frame a static sticker shows: the expression at its height, eyes open."""
    score = np.zeros(count)
    for name, values in weights.items():
        v = np.abs(np.asarray(values))
        score += -2.0 * v if name == "blink" else v
    return int(np.argmax(score))


def _frames_for(model: Any, clip: Clip, size: int, style: FrameStyle) -> tuple[Frames, int]:
    times = clip_times_ms(clip.duration, style.fps)
    weights = clip.weights_at([t / 1000.0 for t in times])
    frames = render_clip(
        model,
        weights,
        times,
        round(clip.duration * 1000),
        size,
        style=style,
        loop=clip.loop,
    )
    return frames, _still_index(weights, len(times))


def _file(rule: Rule, clip: Clip, encoded: Encoded) -> PackageFile:
    return PackageFile(
        platform=rule.platform,
        role=rule.role,
        name=f"{rule.platform}/{rule.file_name(clip.name)}",
        mime=rule.mime,
        data=encoded.data,
        format=rule.format,
        width=encoded.width,
        height=encoded.height,
        frames=encoded.frames,
        frame_ms=encoded.frame_ms,
        fps=encoded.fps,
        duration_ms=encoded.duration_ms,
        clip=clip.name,
        emoji=clip.emoji or _DEFAULT_EMOJI,
        settings=encoded.settings,
        reduced=encoded.reduced,
    )


def _glb_file(rule: Rule, model: Any, clip: Clip, library: Library) -> PackageFile:
    from ..animated import clip_glb  # noqa: PLC0415

    attempts: list[tuple[int, int]] = [(512, 85), (384, 80), (256, 75), (192, 70)]
    data = b""
    reduced: list[str] = []
    settings: dict[str, Any] = {}
    for k, (size, quality) in enumerate(attempts):
        try:
            data = clip_glb(
                model, clip.name, library=library, texture_size=size, texture_quality=quality
            )
        except FaceSdkError as exc:
            raise PackagingError(f"glb: {clip.name}: {exc}") from None
        settings = {"texture_px": size, "texture_quality": quality, "texture_format": "jpeg"}
        if len(data) <= rule.max_bytes:
            if k:
                reduced.append(f"texture {attempts[0][0]} -> {size} px")
            break
    else:
        raise PackagingError(
            f"glb: {clip.name}: {len(data)} bytes at the smallest texture, over the "
            f"{rule.max_bytes}-byte cap"
        )
    return PackageFile(
        platform=rule.platform,
        role=rule.role,
        name=f"{rule.platform}/{rule.file_name(clip.name)}",
        mime=rule.mime,
        data=data,
        format=rule.format,
        duration_ms=round(clip.duration * 1000),
        clip=clip.name,
        settings=settings,
        reduced=tuple(reduced),
    )


def _whatsapp_pack(
    files: list[PackageFile],
    clips: list[Clip],
    *,
    name: str,
    publisher: str,
    identifier: str,
) -> tuple[PackageFile | None, str | None]:
    """``whatsapp/contents.json`` as WhatsApp's sticker sample apps read it, or the
    reason there is none (a pack holds 3 to 30 stickers)."""
    from .rules import WHATSAPP_PACK  # noqa: PLC0415

    stickers = [f for f in files if f.platform == "whatsapp" and f.role == "sticker"]
    tray = [f for f in files if f.platform == "whatsapp" and f.role == "tray"]
    if not WHATSAPP_PACK.min_stickers <= len(stickers) <= WHATSAPP_PACK.max_stickers:
        return None, (
            f"whatsapp: no contents.json: a pack holds {WHATSAPP_PACK.min_stickers} to "
            f"{WHATSAPP_PACK.max_stickers} stickers, this package has {len(stickers)}"
        )
    emoji = {c.name: (c.emoji or _DEFAULT_EMOJI)[: WHATSAPP_PACK.max_emoji] for c in clips}
    doc = {
        "android_play_store_link": "",
        "ios_app_store_link": "",
        "sticker_packs": [
            {
                "identifier": identifier,
                "name": name,
                "publisher": publisher,
                "tray_image_file": Path(tray[0].name).name,
                "image_data_version": "1",
                "avoid_cache": False,
                "publisher_email": "",
                "publisher_website": "",
                "privacy_policy_website": "",
                "license_agreement_website": "",
                "animated_sticker_pack": True,
                "stickers": [
                    {
                        "image_file": Path(f.name).name,
                        "emojis": list(emoji[f.clip or ""]),
                        "accessibility_text": f"{name}: {f.clip}",
                    }
                    for f in stickers
                ],
            }
        ],
    }
    data = (json.dumps(doc, indent=1, ensure_ascii=False) + "\n").encode()
    return PackageFile(
        "whatsapp", "pack", "whatsapp/contents.json", "application/json", data, "json"
    ), None


def package(
    model: Any,
    clip: Any,
    platforms: str | Iterable[str] = ("whatsapp", "telegram", "imessage", "signal", "discord"),
    *,
    library: Library | None = None,
    style: FrameStyle | None = None,
    pack_name: str = "My face",
    publisher: str = "facesdk",
    identifier: str | None = None,
    progress: Callable[[str], None] | None = None,
    threads: int | None = None,
) -> Package:
    """Package expression clips of a face for messaging clients.

    Parameters
    ----------
    model
        A :class:`~facesdk.FaceModel`, or a ``face.glb`` written by ``facesdk build``
        (path or bytes).
    clip
        An expression name (``joy``), a :class:`~facesdk.expressions.Clip`, a clip
        definition in ``clips.json``'s form (with a ``name``), or a list of them (a
        sticker pack).
    platforms
        Any of ``glb``, ``whatsapp``, ``telegram``, ``imessage``, ``signal``,
        ``discord``, ``gif`` (a list, or one comma-separated string).
    library
        Where clip names are looked up (default: the built-in library).
    style
        How frames are rendered (:class:`FrameStyle`).
    pack_name, publisher, identifier
        The WhatsApp pack's metadata (``contents.json``; written for 3 to 30
        stickers). The identifier defaults to one made from the pack's name.
    progress
        Called with the stage (``[1/14] joy: rendering``, ``[5/14] joy: telegram
        sticker``) as each begins (from the encoders' threads too).
    threads
        Encoders run at once (default: one per core, at most 4); 1 in a process
        pool that already keeps every core busy. The bytes do not depend on it.

    Returns
    -------
    Package
        The files in memory and their manifest; :meth:`Package.write` writes them.

    Raises
    ------
    PackagingError
        An unknown platform or expression, a model facesdk did not write or a damaged
        file, or a platform's cap that cannot be met: one line, and nothing written.
    """
    if isinstance(platforms, str):
        platforms = [p.strip() for p in platforms.split(",") if p.strip()]
    if not isinstance(platforms, Iterable):
        raise PackagingError(f"platforms: expected platform names, got {platforms!r}")
    wanted = list(dict.fromkeys(platforms))
    if not wanted:
        raise PackagingError(f"platforms: none given (there are {', '.join(PLATFORMS)})")
    rules = rules_for(wanted)
    for what, value in (("pack_name", pack_name), ("publisher", publisher)):
        if not isinstance(value, str) or not 0 < len(value) <= 128:
            raise PackagingError(f"{what}: must be 1 to 128 characters, got {value!r}")
    if identifier is None:
        identifier = re.sub(r"[^A-Za-z0-9_.\-]+", "_", pack_name).strip("_") or "facesdk"
    if not isinstance(identifier, str) or not _IDENTIFIER.fullmatch(identifier):
        raise PackagingError(
            f"identifier: must be 1 to 128 letters, digits, '_', '-' or '.', got {identifier!r}"
        )
    if threads is None:
        threads = min(4, os.cpu_count() or 1)
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise PackagingError(f"threads: must be a whole number from 1 up, got {threads!r}")
    style = style or FrameStyle()
    if not isinstance(style, FrameStyle):
        raise PackagingError(f"style: expected a FrameStyle, got {type(style).__name__}")
    lib = library or default_library()
    clips, lib = _clips(clip, lib)
    face = _posed(_model(model), clips, lib)

    pixel_rules = [r for r in rules if r.format != "glb"]
    size = max((max(r.width, r.height) for r in pixel_rules), default=0)
    files: list[PackageFile] = []
    notes: list[str] = []
    steps_total = sum(
        (1 if pixel_rules else 0)
        + sum(1 for r in rules if not (r.role == "tray" and c is not clips[0]))
        for c in clips
    )
    steps_done = [0]
    steps_lock = threading.Lock()

    def stage(text: str) -> None:
        if progress is None:
            return
        with steps_lock:
            steps_done[0] += 1
            k = steps_done[0]
        progress(f"[{k}/{steps_total}] {text}")

    for c in clips:
        frames: Frames | None = None
        still = 0
        if pixel_rules:
            stage(f"{c.name}: rendering")
            frames, still = _frames_for(face, c, size, style)
        todo = [r for r in rules if not (r.role == "tray" and c is not clips[0])]

        def make(
            rule: Rule, c: Clip = c, frames: Frames | None = frames, still: int = still
        ) -> PackageFile:
            stage(f"{c.name}: {rule.platform} {rule.role}")
            if rule.format == "glb":
                return _glb_file(rule, face, c, lib)
            assert frames is not None
            return _file(rule, c, encode(rule, frames, still=still))

        if threads > 1 and len(todo) > 1:
            # The encoders release the GIL; the largest files first keeps both busy.
            order = sorted(range(len(todo)), key=lambda k: -todo[k].width * todo[k].height)
            with ThreadPoolExecutor(threads) as pool:
                done = dict(zip(order, pool.map(make, [todo[k] for k in order]), strict=True))
            files.extend(done[k] for k in range(len(todo)))
        else:
            files.extend(make(rule) for rule in todo)
    if "whatsapp" in wanted:
        pack, why = _whatsapp_pack(
            files, clips, name=pack_name, publisher=publisher, identifier=identifier
        )
        if pack is not None:
            files.append(pack)
        if why is not None:
            notes.append(why)
    return Package(tuple(files), tuple(c.name for c in clips), tuple(wanted), tuple(notes))
