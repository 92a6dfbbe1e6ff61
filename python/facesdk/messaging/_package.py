"""``package``: a face model and expression clips in, every file a messaging client
needs out, in memory, with a manifest.

Nothing touches the disk until :meth:`Package.write`, which writes the whole package
atomically (a temporary folder renamed into place). No global state: a backend may call
:func:`package` from threads or a process pool.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import shutil
import tempfile
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from .._memory import release_free_memory
from ..errors import FaceSdkError, PackagingError
from ..expressions.library import Clip, Library, default_library, parse_library
from .encode import Encoded, _visible_box, encode
from .frames import Frames, FrameStyle, _resized, clip_times_ms, render_clip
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


def _model(model: Any, targets: Sequence[str] | None = None) -> Any:
    """The model to package: a FaceModel as it is, or one read from a face.glb (with
    only the morph targets ``targets``, when given: the clips' tracks)."""
    if hasattr(model, "geometry") and hasattr(model, "landmarks"):
        return model
    if isinstance(model, (str, os.PathLike, bytes, bytearray, memoryview)):
        from ..animated import load_model  # noqa: PLC0415

        where = f"{os.fspath(model)}" if isinstance(model, (str, os.PathLike)) else "model"
        try:
            return load_model(
                bytes(model) if not isinstance(model, (str, os.PathLike)) else model,
                targets=targets,
            )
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


def _tracks(clips: Sequence[Clip]) -> list[str]:
    """The morph targets the clips play."""
    return sorted({t for c in clips for t in c.tracks})


def _posed(model: Any, clips: list[Clip], library: Library) -> Any:
    """``model`` carrying the morph targets the clips play."""
    needed = _tracks(clips)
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


class _Resampled:
    """A clip's frames at each smaller size its rules ask for, made once per size as
    :meth:`Frames.at` makes them and dropped once the last rule of that size is
    encoded.

    They are made from the premultiplied frames, of which only the box that holds
    every visible pixel is kept (outside it every frame is transparent, which
    premultiplied is zero), made when the first size is asked for (the encoders at the
    frames' own size run first: they need not share the memory with them) and dropped
    once every size is made: from then on the full-size frames need not be held."""

    def __init__(self, frames: Frames, rules: Sequence[Rule]) -> None:
        self._left = Counter((r.width, r.height) for r in rules)
        self._unmade = set(self._left)
        self._timing = (frames.times_ms, frames.duration_ms, frames.loop)
        self._size = frames.size
        self._box = (0, 1, 0, 1)
        self._frames: Frames | None = frames if self._left else None
        self._pre: NDArray[np.uint8] | None = None
        self._sized: dict[tuple[int, int], Frames] = {}
        self._lock = threading.Lock()
        self._size_locks = {key: threading.Lock() for key in self._left}

    def frames(self, rule: Rule) -> Frames:
        """The clip's frames at ``rule``'s size (as :meth:`Frames.at` gives them)."""
        key = (rule.width, rule.height)
        with self._size_locks[key]:
            hit = self._sized.get(key)
            if hit is not None:
                return hit
            with self._lock:
                if self._pre is None:
                    self._premultiply()
                pre = self._pre
            assert pre is not None
            w, h = self._size
            y0, y1, x0, x1 = self._box
            canvas = np.zeros((h, w, 4), np.uint8)
            stack = np.empty((len(pre), key[1], key[0], 4), np.uint8)
            for k, inner in enumerate(pre):
                canvas[y0:y1, x0:x1] = inner
                image = Image.frombuffer("RGBa", (w, h), canvas, "raw", "RGBa", 0, 1)
                stack[k] = _resized(image, key)
            out = Frames(stack, *self._timing)
            del pre, stack, canvas
            with self._lock:
                self._sized[key] = out
                self._unmade.discard(key)
                if not self._unmade:
                    self._pre = None
            return out

    def _premultiply(self) -> None:
        assert self._frames is not None
        rgba = self._frames.rgba
        self._box = y0, y1, x0, x1 = _visible_box(rgba[..., 3])
        pre = np.empty((len(rgba), y1 - y0, x1 - x0, 4), np.uint8)
        for k, frame in enumerate(rgba):
            inner = np.ascontiguousarray(frame[y0:y1, x0:x1])
            pre[k] = np.asarray(Image.fromarray(inner, "RGBA").convert("RGBa"))
        self._pre, self._frames = pre, None

    def done(self, rule: Rule) -> None:
        """One rule of this size encoded."""
        key = (rule.width, rule.height)
        with self._lock:
            self._left[key] -= 1
            if not self._left[key]:
                self._sized.pop(key, None)


def _side_by_side(jobs: Sequence[Callable[[], PackageFile]], threads: int) -> list[PackageFile]:
    """Each job's result, in order; the jobs taken in turn by up to ``threads``
    threads, the calling thread one of them (what it frees goes back to the main heap,
    which gives memory back to the system; a helper thread's heap keeps some for good).
    After a failure no job is started; the first failure (in order) is raised."""
    results: list[PackageFile | None] = [None] * len(jobs)
    errors: list[tuple[int, BaseException]] = []
    order = iter(range(len(jobs)))
    lock = threading.Lock()

    def drain() -> None:
        while True:
            with lock:
                k = None if errors else next(order, None)
            if k is None:
                return
            try:
                results[k] = jobs[k]()
            except BaseException as exc:  # re-raised below, in the caller's thread
                with lock:
                    errors.append((k, exc))

    helpers = min(threads, len(jobs)) - 1
    if helpers > 0:
        with ThreadPoolExecutor(helpers) as pool:
            running = [pool.submit(drain) for _ in range(helpers)]
            drain()
            for task in running:
                task.result()
    else:
        drain()
    if errors:
        raise min(errors, key=lambda e: e[0])[1]
    return [r for r in results if r is not None]


def _clip_files(
    face: Any,
    clip: Clip,
    todo: Sequence[Rule],
    lib: Library,
    size: int,
    style: FrameStyle,
    threads: int,
    stage: Callable[[str], None],
) -> list[PackageFile]:
    """The files of one clip, in the order of ``todo``: its frames rendered at
    ``size`` (none when 0: only GLBs), then every rule encoded, the encoders side by
    side. What reads the frames at their own size (that size, the stills) runs first;
    then the frames are premultiplied in place and resampled, one size at a time, for
    the rest, largest first."""
    still = 0
    holder: list[Frames | None] = [None]  # the frames at their own size, while read
    sized: _Resampled | None = None
    resized: set[int] = set()
    if size:
        stage(f"{clip.name}: rendering")
        frames, still = _frames_for(face, clip, size, style)
        holder[0] = frames
        width, height = frames.size
        resized = {
            k
            for k, r in enumerate(todo)
            if r.format != "glb"
            and r.animated
            and (r.width, r.height) != (width, height)
            and r.width <= width
            and r.height <= height
        }
        sized = _Resampled(frames, [todo[k] for k in sorted(resized)])
        del frames
    readers = [sum(1 for k, r in enumerate(todo) if k not in resized and r.format != "glb")]
    lock = threading.Lock()

    def make(k: int) -> PackageFile:
        rule = todo[k]
        stage(f"{clip.name}: {rule.platform} {rule.role}")
        if rule.format == "glb":
            return _glb_file(rule, face, clip, lib)
        if k in resized:
            assert sized is not None
            try:
                return _file(rule, clip, encode(rule, sized.frames(rule), still=still))
            finally:
                sized.done(rule)
        frames = holder[0]
        assert frames is not None
        try:
            return _file(rule, clip, encode(rule, frames, still=still))
        finally:
            del frames
            with lock:
                readers[0] -= 1
                if not readers[0]:
                    holder[0] = None

    # The encoders release the GIL and run side by side. At their own size the largest
    # files first keeps the threads busy; resampled, the smallest sizes first, so that
    # the largest is made last, when the premultiplied frames go.
    def rank(k: int) -> tuple[int, int]:
        area = todo[k].width * todo[k].height
        return (1, area) if k in resized else (0, -area)

    order = sorted(range(len(todo)), key=rank)
    made = _side_by_side([functools.partial(make, k) for k in order], threads)
    done = dict(zip(order, made, strict=True))
    return [done[k] for k in range(len(todo))]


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
    face = _posed(_model(model, _tracks(clips)), clips, lib)
    release_free_memory()  # what reading the model freed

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
        todo = [r for r in rules if not (r.role == "tray" and c is not clips[0])]
        files.extend(
            _clip_files(face, c, todo, lib, size if pixel_rules else 0, style, threads, stage)
        )
        release_free_memory()  # the clip's frames and what its encoders freed
    if "whatsapp" in wanted:
        pack, why = _whatsapp_pack(
            files, clips, name=pack_name, publisher=publisher, identifier=identifier
        )
        if pack is not None:
            files.append(pack)
        if why is not None:
            notes.append(why)
    return Package(tuple(files), tuple(c.name for c in clips), tuple(wanted), tuple(notes))
