"""Encoders that turn a clip's frames into the file one platform rule asks for.

:func:`encode` takes a :class:`~facesdk.messaging.rules.Rule` and the clip's
:class:`~facesdk.messaging.frames.Frames` and returns the file's bytes
(:class:`Encoded`), meeting every figure of the rule: the exact size, the byte cap,
frame durations, total duration and frame rate. The encoders are the ecosystem's:
libwebp through Pillow (WebP), Pillow's PNG and GIF writers (APNG, PNG, GIF) and libvpx
through PyAV (WebM, VP9 with alpha).

Meeting a cap. Each format has one ladder of settings from the best file to the
smallest: its quality knob (WebP quality, VP9 CRF, APNG and GIF palette size) down to
a floor at the clip's frame rate, the same at each lower frame rate (every second,
fourth... frame, down to :data:`_MIN_FPS`), and below the floor only at the lowest
rate. A few encodes find the best rung under the cap (:func:`_search`). The size is
never reduced (each platform fixes it) and a clip longer than a rule allows is
refused, not cut. ``Encoded.reduced`` says what was given up.

The same input gives the same bytes: no timestamps, no random identifiers
(``+bitexact`` for the WebM muxer), one encoder thread for libvpx. Nothing here keeps
state between calls, so :func:`encode` may run in threads or processes.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from ..errors import PackagingError
from .frames import Frames
from .rules import Rule

__all__ = ["Encoded", "encode"]

Stack = NDArray[np.uint8]
Box = tuple[int, int, int, int]
# Frames quantized at one frame step: (step, indices, palette, transparent index).
_Quantized = tuple[int, NDArray[np.uint8], NDArray[np.uint8], int]

#: The lowest frame rate a cap may push an animation to (frames per second).
_MIN_FPS = 5.0
#: Each format's ladder, best first, with typical sizes relative to the first
#: (measured on rendered clips; they only choose which rung to try next).
_WEBP_QUALITY = (80, 70, 60, 50, 40, 30, 20)
_WEBP_RATIOS = (1.0, 0.85, 0.8, 0.75, 0.7, 0.64, 0.6)
_VP9_CRF = (30, 34, 38, 42, 46, 50, 56)
_VP9_RATIOS = (1.0, 0.77, 0.57, 0.41, 0.29, 0.23, 0.15)
_APNG_COLOURS = (256, 128, 64, 48, 32)
_APNG_RATIOS = (1.0, 0.98, 0.88, 0.55, 0.5)
_GIF_COLOURS = (256, 128, 64, 48, 32)
_GIF_RATIOS = (1.0, 0.97, 0.96, 0.95, 0.92)
_WEBP_STILL_QUALITY = (90, 80, 70, 60, 50, 40, 30, 20)
_PNG_COLOURS = (0, 256, 128, 64, 32)  # 0: truecolour
#: libwebp's effort (0 fastest, 6 smallest): on rendered clips 2 takes about half the
#: time of 3 or 4 for a file about 3 % larger; a still is cheap enough for 4.
_WEBP_METHOD = 2
_WEBP_STILL_METHOD = 4
#: zlib level of APNG frames: 6 is within 5 % of 9 at an eighth of the time.
_PNG_LEVEL = 6
#: GIF keeps a pixel where alpha >= this; the soft edge it keeps is first blended
#: toward a mid skin-neutral tone, so the 1-bit edge shows no dark or light fringe on
#: either kind of chat background.
_GIF_ALPHA_THRESHOLD = 128
_MATTE = (150, 124, 110)
#: Encodes one file may take while its cap is searched for.
_MAX_ENCODES = 6
#: A file within this share of the cap is kept without trying a better setting.
_CLOSE = 0.85
#: libvpx's options: its fastest real-time mode, one thread and no row threading (the
#: same bytes every time).
_VP9_OPTIONS: Mapping[str, str] = MappingProxyType(
    {
        "b:v": "0",  # constant quality: the CRF alone sets it
        "deadline": "realtime",
        "cpu-used": "8",
        "auto-alt-ref": "0",  # libvpx encodes alpha only without alternate references
        "lag-in-frames": "0",
        "row-mt": "0",
        "flags": "+bitexact",
    }
)


@dataclass(frozen=True)
class Encoded:
    """One encoded file and what went into it.

    Attributes
    ----------
    data : bytes
    width, height : int
    frames : int
        Frames stored (identical neighbours are stored as one longer frame).
    frame_ms : tuple of int
        Each stored frame's duration (empty for a still).
    duration_ms : int
        The animation's length (0 for a still).
    fps : float
        Mean frame rate, frames / duration (0 for a still).
    settings : dict
        The encoder and its settings (quality, colours, CRF, method, fps...).
    reduced : tuple of str
        What was reduced to meet the platform's rules, in words (``quality 80 ->
        60``, ``frame rate 20 -> 10 fps``); empty when nothing was.
    """

    data: bytes
    width: int
    height: int
    frames: int
    frame_ms: tuple[int, ...]
    duration_ms: int
    fps: float
    settings: dict[str, Any] = field(default_factory=dict)
    reduced: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Clip:
    """The frames one encode works on: every ``step``-th frame, at the rule's size.

    ``rgba`` is (n, h, w, 4) uint8, straight alpha; ``box`` is ``(y0, y1, x0, x1)``,
    the smallest box holding every visible pixel of every frame.
    """

    rgba: Stack
    times_ms: tuple[int, ...]
    durations_ms: tuple[int, ...]
    duration_ms: int
    step: int
    loop: bool
    box: Box
    # Quantized frames of this encode call, shared by its clips of every step:
    # (format, colours) -> (step, indices, palette, transparent index).
    palettes: dict[tuple[str, int], _Quantized]


@dataclass(frozen=True)
class _Result:
    data: bytes
    settings: dict[str, Any]
    stored: tuple[int, ...]  # each stored frame's duration (ms)


# An animated encoder: (clip, one setting of its ladder, rule) -> result.
_Encoder = Callable[[_Clip, int, Rule], _Result]


@dataclass(frozen=True)
class _Format:
    """An animated format's encoder and ladder: ``levels`` of its knob, best first,
    the first ``floor`` of them tried at every frame rate; ``ratios``, each level's
    typical size relative to the first."""

    encode: _Encoder
    knob: str
    levels: tuple[int, ...]
    floor: int
    ratios: tuple[float, ...]


def encode(rule: Rule, frames: Frames, *, still: int | None = None) -> Encoded:
    """Encode ``frames`` as the file ``rule`` describes.

    Parameters
    ----------
    rule : Rule
        The platform's rule (:data:`~facesdk.messaging.rules.PLATFORMS`), not ``glb``.
    frames : Frames
        The clip's RGBA frames (straight alpha), at least the rule's size.
    still : int, optional
        The frame a static rule shows (default: the middle one); animated rules
        ignore it.

    Returns
    -------
    Encoded

    Raises
    ------
    PackagingError
        A clip longer than the rule allows, a cap not met even at the smallest
        settings, or arguments of the wrong kind: one line naming the platform.
    """
    if not isinstance(rule, Rule):
        raise PackagingError(f"rule: expected a Rule, got {type(rule).__name__}")
    if not isinstance(frames, Frames):
        raise PackagingError(f"frames: expected Frames, got {type(frames).__name__}")
    if rule.format == "glb":
        raise PackagingError(f"{rule.label}: a GLB is written from the model, not frames")
    _check_frames(rule, frames)
    if rule.animated:
        return _encode_animation(rule, frames)
    index = frames.count // 2 if still is None else still
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise PackagingError(f"{rule.label}: still must be a frame index, got {index!r}")
    if not 0 <= index < frames.count:
        raise PackagingError(
            f"{rule.label}: still frame {index} is outside the clip's {frames.count} frames"
        )
    return _encode_still(rule, frames, int(index))


def _check_frames(rule: Rule, frames: Frames) -> None:
    rgba = frames.rgba
    if not (
        isinstance(rgba, np.ndarray)
        and rgba.dtype == np.uint8
        and rgba.ndim == 4
        and rgba.shape[3] == 4
        and rgba.shape[0] >= 1
    ):
        shape = getattr(rgba, "shape", None)
        raise PackagingError(f"{rule.label}: frames must be (n, h, w, 4) uint8, got {shape}")
    if len(frames.times_ms) != frames.count:
        raise PackagingError(
            f"{rule.label}: {len(frames.times_ms)} frame times for {frames.count} frames"
        )
    if frames.times_ms[0] != 0 or any(d <= 0 for d in frames.durations_ms):
        raise PackagingError(
            f"{rule.label}: frame times must start at 0, increase and end before the clip"
        )
    w, h = frames.size
    if rule.width > w or rule.height > h:
        raise PackagingError(
            f"{rule.label}: frames are {w}x{h}, smaller than the {rule.width}x{rule.height} "
            "the platform needs"
        )


# --- stills --------------------------------------------------------------------------


def _still_frame(frames: Frames, index: int, width: int, height: int) -> Stack:
    """One frame at ``width`` × ``height``, resampled as :meth:`Frames.at` resamples
    (alone: a still needs no other frame resampled)."""
    if (width, height) == frames.size:
        out: Stack = frames.rgba[index]
        return out
    one = Frames(frames.rgba[index : index + 1], (0,), 1, False)
    resized: Stack = np.asarray(one.at(width, height)[0], np.uint8)
    return resized


def _encode_still(rule: Rule, frames: Frames, index: int) -> Encoded:
    rgba = _still_frame(frames, index, rule.width, rule.height)
    image = Image.fromarray(rgba, "RGBA")
    if rule.format == "webp":
        levels: tuple[int, ...] = _WEBP_STILL_QUALITY
        knob = "quality"

        def make(i: int) -> _Result:
            buf = io.BytesIO()
            image.save(
                buf,
                "WEBP",
                lossless=False,
                quality=levels[i],
                alpha_quality=100,
                method=_WEBP_STILL_METHOD,
            )
            settings = {
                "encoder": "libwebp (Pillow)",
                "lossless": False,
                "quality": levels[i],
                "alpha_quality": 100,
                "method": _WEBP_STILL_METHOD,
            }
            return _Result(buf.getvalue(), settings, ())

    elif rule.format == "png":
        levels = _PNG_COLOURS
        knob = "colours"

        def make(i: int) -> _Result:
            buf = io.BytesIO()
            im = image if levels[i] == 0 else _palette_image(rgba, levels[i])
            im.save(buf, "PNG", compress_level=9)
            settings = {
                "encoder": "zlib (Pillow)",
                "colours": levels[i] or "truecolour",
                "compress_level": 9,
            }
            return _Result(buf.getvalue(), settings, ())

    else:
        raise PackagingError(f"{rule.label}: no still encoder for {rule.format}")
    found = _search(len(levels), make, lambda i: 1.0 - 0.1 * i, rule.max_bytes)
    if found.index is None:
        raise _over_cap(rule, found.smallest, f"{knob} {levels[-1]}")
    settings = {**found.result.settings, "still_frame": index}
    reduced = (_step_text(knob, levels[0], levels[found.index]),) if found.index else ()
    return Encoded(found.result.data, rule.width, rule.height, 1, (), 0, 0.0, settings, reduced)


# --- animations ----------------------------------------------------------------------


def _encode_animation(rule: Rule, frames: Frames) -> Encoded:
    if frames.count < 2:
        raise PackagingError(f"{rule.label}: an animation needs at least 2 frames, got 1")
    if rule.max_duration_ms is not None and frames.duration_ms > rule.max_duration_ms:
        raise PackagingError(
            f"{rule.label}: the clip lasts {frames.duration_ms} ms, longer than the "
            f"{rule.max_duration_ms} ms {rule.platform} allows; use a shorter clip"
        )
    fmt = _FORMATS.get(rule.format)
    if fmt is None:
        raise PackagingError(f"{rule.label}: no animated encoder for {rule.format}")
    fps = 1000.0 * frames.count / frames.duration_ms
    first = _first_step(rule, frames)
    steps = _steps(frames.count, first, fps)
    counts = {k: len(range(0, frames.count, k)) for k in steps}
    rungs = [
        (step, level)
        for step in steps
        for level in range(len(fmt.levels) if step == steps[-1] else fmt.floor)
    ]
    sized = frames.at(rule.width, rule.height)
    box = _visible_box(sized[..., 3])
    clips: dict[int, _Clip] = {}
    palettes: dict[tuple[str, int], _Quantized] = {}

    def make(i: int) -> _Result:
        step, level = rungs[i]
        if step not in clips:
            times, durations = _times(frames, step)
            rgba = sized[::step] if step > 1 else sized
            clips[step] = _Clip(
                rgba, times, durations, frames.duration_ms, step, frames.loop, box, palettes
            )
        result = fmt.encode(clips[step], fmt.levels[level], rule)
        result.settings["fps"] = round(1000.0 * len(result.stored) / sum(result.stored), 3)
        result.settings["frame_step"] = step
        return result

    def share(i: int) -> float:
        step, level = rungs[i]
        return counts[step] / counts[first] * fmt.ratios[level]

    found = _search(len(rungs), make, share, rule.max_bytes)
    if found.index is None:
        step, level = rungs[-1]
        lowest = 1000.0 * counts[step] / frames.duration_ms
        raise _over_cap(
            rule, found.smallest, f"{fmt.knob} {fmt.levels[level]}, {_fps_text(lowest)} fps"
        )
    step, level = rungs[found.index]
    result = found.result
    reduced: list[str] = []
    rated = 1000.0 * counts[first] / frames.duration_ms
    if first > 1:
        reduced.append(
            f"frame rate {_fps_text(fps)} -> {_fps_text(rated)} fps "
            f"(the most {rule.platform} allows)"
        )
    if step > first:
        low = 1000.0 * counts[step] / frames.duration_ms
        reduced.append(f"frame rate {_fps_text(rated)} -> {_fps_text(low)} fps")
    if level:
        reduced.append(_step_text(fmt.knob, fmt.levels[0], fmt.levels[level]))
    stored = result.stored
    duration = sum(stored)
    return Encoded(
        result.data,
        rule.width,
        rule.height,
        len(stored),
        stored,
        duration,
        1000.0 * len(stored) / duration,
        result.settings,
        tuple(reduced),
    )


def _times(frames: Frames, step: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Start times and durations of every ``step``-th frame, each lasting until the
    next one kept (the frames :meth:`Frames.every` keeps), without copying pixels."""
    times = frames.times_ms[::step]
    ends = (*times[1:], frames.duration_ms)
    return times, tuple(b - a for a, b in zip(times, ends, strict=True))


def _first_step(rule: Rule, frames: Frames) -> int:
    """The smallest frame step that meets the rule's frame rate and frame durations."""
    for step in range(1, frames.count + 1):
        times, durations = _times(frames, step)
        if rule.max_fps is not None and 1000.0 * len(times) / frames.duration_ms > (
            rule.max_fps + 1e-9
        ):
            continue
        if rule.min_frame_ms is not None and min(durations) < rule.min_frame_ms:
            continue
        return step
    raise PackagingError(
        f"{rule.label}: the clip's {frames.duration_ms} ms cannot meet {rule.platform}'s "
        "frame rules at any frame rate"
    )


def _steps(count: int, first: int, fps: float) -> list[int]:
    """Frame steps to try: ``first``, then lower frame rates down to :data:`_MIN_FPS`.
    Only steps that divide the clip's frames evenly (every stored frame then lasts as
    long), and the lowest allowed rate, which is always tried."""
    last = max(first, int(fps / _MIN_FPS + 1e-9))
    steps = [first, *(k for k in range(first + 1, last + 1) if count % k == 0)]
    if steps[-1] != last:
        steps.append(last)
    return steps


@dataclass(frozen=True)
class _Found:
    index: int | None  # the rung kept, None when none fits
    result: _Result
    smallest: int
    encodes: int


def _search(
    count: int, make: Callable[[int], _Result], share: Callable[[int], float], cap: int
) -> _Found:
    """The first of ``count`` rungs (sizes falling along them) whose file is at most
    ``cap`` bytes, found with few encodes.

    The best rung is tried first (usually enough). Each next try is the middle of the
    rungs between the closest known to miss and to fit whose predicted size is within
    5 % of the cap: the prediction scales ``share`` (each rung's typical size relative
    to the first's) by the latest size measured. The search stops at a fit within
    :data:`_CLOSE` of the cap, when no rung is left to try, or after
    :data:`_MAX_ENCODES` encodes; the last rung is always tried before giving up.
    """
    results: dict[int, _Result] = {}

    def size(i: int) -> int:
        if i not in results:
            results[i] = make(i)
        return len(results[i].data)

    def done(i: int | None) -> _Found:
        smallest = min(len(r.data) for r in results.values())
        return _Found(i, results[0 if i is None else i], smallest, len(results))

    if size(0) <= cap:
        return done(0)
    scale = size(0) / share(0)
    fit: int | None = None
    miss = 0
    probe: int | None = next(
        (i for i in range(1, count) if scale * share(i) <= 0.95 * cap), count - 1
    )
    while probe is not None and len(results) < _MAX_ENCODES:
        n = size(probe)
        if n <= cap:
            fit = probe
            if n >= _CLOSE * cap:
                break
        else:
            miss = max(miss, probe)
        scale = n / share(probe)
        upper = count if fit is None else fit
        left = [i for i in range(miss + 1, upper) if scale * share(i) <= 1.05 * cap]
        probe = left[len(left) // 2] if left else None
    if fit is None and count - 1 > miss and size(count - 1) <= cap:
        fit = count - 1
    return done(fit)


def _over_cap(rule: Rule, smallest: int, bottom: str) -> PackagingError:
    return PackagingError(
        f"{rule.label}: the smallest file is {smallest} bytes (at {bottom}), over "
        f"{rule.platform}'s cap of {rule.max_bytes} bytes"
    )


def _step_text(knob: str, before: int, after: int) -> str:
    return f"{knob} {before or 'truecolour'} -> {after}"


def _fps_text(fps: float) -> str:
    return f"{round(fps, 2):g}"


# --- pixels --------------------------------------------------------------------------


def _visible_box(alpha: NDArray[np.uint8]) -> Box:
    """``(y0, y1, x0, x1)``: the smallest box holding every visible pixel of every
    frame of ``alpha`` (n, h, w); the top-left pixel when none is visible."""
    seen = alpha.max(axis=0) > 0
    rows = np.flatnonzero(seen.any(axis=1))
    cols = np.flatnonzero(seen.any(axis=0))
    if not len(rows):
        return 0, 1, 0, 1
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _words(rgba: Stack) -> NDArray[np.uint32]:
    """Each RGBA pixel of ``rgba`` (..., 4) as one 32-bit word (a view): whole pixels
    move in one pass instead of one per channel."""
    return rgba.view(np.uint32)[..., 0]


def _word(r: int, g: int, b: int, a: int) -> np.uint32:
    word: np.uint32 = np.array([r, g, b, a], np.uint8).view(np.uint32)[0]
    return word


def _blended(px: Stack) -> Stack:
    """The colour (k, 3) of pixels ``px`` (k, 4) blended toward :data:`_MATTE` by one
    minus their alpha."""
    wide = px.astype(np.uint16)
    a = wide[:, 3:4]
    rgb = (wide[:, :3] * a + np.asarray(_MATTE, np.uint16) * (255 - a) + 127) // 255
    out: Stack = np.asarray(rgb, np.uint8)
    return out


# --- palettes ------------------------------------------------------------------------


def _quantized(
    make_box: Callable[[], Stack], colours: int, size: tuple[int, int], at: Box
) -> tuple[NDArray[np.uint8], NDArray[np.uint8], int]:
    """One palette of at most ``colours`` RGBA entries for every frame of the box that
    ``make_box`` makes (n, bh, bw, 4; C-contiguous, colour 0 wherever alpha is 0), and
    each pixel's index into it, placed at ``at`` on canvases of ``size`` (h, w) that
    are transparent elsewhere. (The box is made here, so that it is freed as soon as
    it is quantized: it is four times the indices' size.)

    Pillow's fast octree quantizes all frames at once, so every frame maps into the
    same palette, without dithering (which would defeat both PNG's and GIF's
    compression and the changed-rectangle search). Near-opaque and near-transparent
    entries are snapped to 255 and 0.

    Returns ``(indices (n, h, w) uint8, palette (k, 4) uint8, transparent index)``.
    """
    box = make_box()
    n, bh, bw = box.shape[:3]
    h, w = size
    clear_px = box[..., 3] == 0
    inside = bool(clear_px.any())
    first_clear = int(np.argmax(clear_px))
    del clear_px
    outside = (bh, bw) != (h, w)
    # An entry is kept free for the canvas outside the box when no transparent
    # pixel inside gets one from the octree.
    k = colours if inside or not outside else colours - 1
    q = Image.fromarray(box.reshape(n * bh, bw, 4), "RGBA").quantize(
        k, method=Image.Quantize.FASTOCTREE
    )
    del box
    pal = np.asarray(q.getpalette("RGBA") or (), np.uint8).reshape(-1, 4).copy()
    alpha = pal[:, 3]
    alpha[alpha >= 252] = 255
    alpha[alpha <= 3] = 0
    pal[alpha == 0, :3] = 0
    inner = np.asarray(q).reshape(n, bh, bw)
    del q
    if inside:
        # Every transparent pixel has the same colour, so the same entry.
        clear = int(inner.reshape(-1)[first_clear])
    else:
        clear = len(pal)
        pal = np.concatenate([pal, np.zeros((1, 4), np.uint8)])
    if not outside:
        return inner, pal, clear
    y0, y1, x0, x1 = at
    indices = np.full((n, h, w), clear, np.uint8)
    indices[:, y0:y1, x0:x1] = inner
    return indices, pal, clear


def _palette_box(rgba: Stack, box: Box) -> Stack:
    """The ``box`` of ``rgba`` (n, h, w, 4), C-contiguous, colour 0 where alpha is 0
    (so every transparent pixel is the one colour the octree sees)."""
    y0, y1, x0, x1 = box
    inner = rgba[:, y0:y1, x0:x1]
    words = np.where(inner[..., 3] == 0, np.uint32(0), _words(inner))
    return words[..., None].view(np.uint8)


def _clip_palette(
    clip: _Clip, kind: str, colours: int, prepare: Callable[[_Clip], Stack]
) -> tuple[NDArray[np.uint8], NDArray[np.uint8], int]:
    """:func:`_quantized` for ``clip``'s frames prepared by ``prepare`` (their box),
    reusing the frames of an earlier, finer step of the same call when one holds them
    (every second frame of a clip quantized at full rate, with its palette)."""
    hit = clip.palettes.get((kind, colours))
    if hit is not None and clip.step % hit[0] == 0:
        step, indices, pal, clear = hit
        return indices[:: clip.step // step], pal, clear
    h, w = clip.rgba.shape[1:3]
    indices, pal, clear = _quantized(lambda: prepare(clip), colours, (h, w), clip.box)
    if hit is None or clip.step < hit[0]:
        clip.palettes[kind, colours] = (clip.step, indices, pal, clear)
    return indices, pal, clear


def _palette_image(rgba: Stack, colours: int) -> Image.Image:
    """``rgba`` (h, w, 4) as a palette image of at most ``colours`` RGBA entries."""
    h, w = rgba.shape[:2]
    idx, pal, _ = _quantized(
        lambda: _palette_box(rgba[None], (0, h, 0, w)), colours, (h, w), (0, h, 0, w)
    )
    image = Image.fromarray(idx[0], "P")
    image.putpalette(pal.tobytes(), "RGBA")
    return image


def _merged(
    indices: NDArray[np.uint8], durations: Sequence[int]
) -> tuple[list[NDArray[np.uint8]], list[int]]:
    """Identical neighbouring frames made one frame lasting as long as both."""
    frames = [indices[0]]
    lengths = [int(durations[0])]
    for f, d in zip(indices[1:], durations[1:], strict=True):
        if np.array_equal(f, frames[-1]):
            lengths[-1] += int(d)
        else:
            frames.append(f)
            lengths.append(int(d))
    return frames, lengths


def _p_images(frames: Sequence[NDArray[np.uint8]], palette: bytes, mode: str) -> list[Image.Image]:
    images = []
    for f in frames:
        im = Image.fromarray(f, "P")
        im.putpalette(palette, mode)
        images.append(im)
    return images


def _chunks(data: bytes) -> Iterator[tuple[bytes, bytes]]:
    """The ``(type, payload)`` of each chunk of a PNG file."""
    pos = 8
    while pos + 8 <= len(data):
        (n,) = struct.unpack_from(">I", data, pos)
        yield data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        pos += 12 + n


def _apng_delays(data: bytes) -> tuple[int, ...]:
    """Each stored frame's delay (ms) from an APNG's ``fcTL`` chunks."""
    out = []
    for tag, body in _chunks(data):
        if tag == b"fcTL":
            num, den = struct.unpack_from(">HH", body, 20)
            out.append(round(1000 * num / (den or 100)))
    return tuple(out)


def _gif_delays(data: bytes) -> tuple[int, ...]:
    """Each stored frame's delay (ms) from a GIF's graphic control extensions."""
    out: list[int] = []
    delay = 0
    flags = data[10]
    pos = 13 + (3 << ((flags & 7) + 1) if flags & 0x80 else 0)
    while pos < len(data) and data[pos] != 0x3B:
        if data[pos] == 0x21:
            if data[pos + 1] == 0xF9:
                delay = 10 * int.from_bytes(data[pos + 4 : pos + 6], "little")
            pos += 2
        else:  # 0x2C, an image: descriptor, local colour table, LZW code size
            flags = data[pos + 9]
            pos += 10 + (3 << ((flags & 7) + 1) if flags & 0x80 else 0) + 1
            out.append(delay)
        while data[pos]:
            pos += data[pos] + 1
        pos += 1
    return tuple(out)


# --- WebP ----------------------------------------------------------------------------


def _webp(clip: _Clip, quality: int, rule: Rule) -> _Result:
    rgba = clip.rgba
    if rule.full_first_frame:
        # libwebp stores a first frame cropped to where it differs from an empty
        # canvas; one faint pixel (alpha 1 of 255: invisible) in two opposite corners
        # of every frame keeps the first frame whole and leaves the later ones as
        # small as they were.
        rgba = rgba.copy()
        for y, x in ((0, 0), (-1, -1)):
            rgba[:, y, x, 3] = np.maximum(rgba[:, y, x, 3], 1)
    images = [Image.fromarray(f, "RGBA") for f in rgba]
    buf = io.BytesIO()
    # libwebp encodes each frame between kmin and kmax both as a key frame and as a
    # change and keeps the smaller; a sticker is never seeked, so the first frame is
    # the only key frame (less than half the time, and no larger files).
    images[0].save(
        buf,
        "WEBP",
        save_all=True,
        append_images=images[1:],
        duration=list(clip.durations_ms),
        loop=0 if (rule.loop or clip.loop) else 1,
        lossless=False,
        quality=quality,
        alpha_quality=100,
        method=_WEBP_METHOD,
        minimize_size=False,
        allow_mixed=False,
        kmin=len(images),
        kmax=len(images) + 1,
    )
    data = buf.getvalue()
    settings = {
        "encoder": "libwebp (Pillow)",
        "lossless": False,
        "quality": quality,
        "alpha_quality": 100,
        "method": _WEBP_METHOD,
        "key_frames": "first only",
    }
    return _Result(data, settings, _webp_durations(data))


def _webp_durations(data: bytes) -> tuple[int, ...]:
    """Each stored frame's duration (ms) from an animated WebP's ``ANMF`` chunks."""
    out = []
    pos = 12
    while pos + 8 <= len(data):
        (n,) = struct.unpack_from("<I", data, pos + 4)
        if data[pos : pos + 4] == b"ANMF":
            out.append(int.from_bytes(data[pos + 20 : pos + 23], "little"))
        pos += 8 + n + (n & 1)
    return tuple(out)


# --- WebM ----------------------------------------------------------------------------


def _webm(clip: _Clip, crf: int, rule: Rule) -> _Result:
    import av  # noqa: PLC0415  (PyAV loads FFmpeg's libraries: only when a WebM is made)

    n, h, w = clip.rgba.shape[:3]
    y0, y1, x0, x1 = clip.box
    # Colour under fully transparent pixels is a skin-neutral matte: 4:2:0 chroma
    # then mixes the face's edge with it rather than with black, and the hidden
    # background is one flat colour that costs no bits.
    matte = _word(*_MATTE, 0)
    canvas = np.empty((h, w, 4), np.uint8)
    _words(canvas)[...] = matte
    tb = Fraction(1, 1000)
    buf = io.BytesIO()
    options = {**_VP9_OPTIONS, "crf": str(crf)}
    pix_fmt = rule.pixel_format or "yuva420p"
    with av.open(buf, "w", format="webm", container_options={"fflags": "+bitexact"}) as out:
        rate = Fraction(1000 * n, clip.duration_ms)
        stream = out.add_stream("libvpx-vp9", rate=rate, options=options)
        stream.width = w
        stream.height = h
        stream.pix_fmt = pix_fmt
        stream.time_base = tb
        stream.codec_context.time_base = tb
        stream.codec_context.thread_count = 1
        for k in range(n):
            inner = clip.rgba[k, y0:y1, x0:x1]
            _words(canvas[y0:y1, x0:x1])[...] = np.where(inner[..., 3] == 0, matte, _words(inner))
            frame = av.VideoFrame.from_ndarray(canvas, format="rgba").reformat(format=pix_fmt)
            frame.pts = clip.times_ms[k]
            frame.time_base = tb
            frame.duration = clip.durations_ms[k]
            out.mux(stream.encode(frame))
        out.mux(stream.encode(None))
    settings = {
        "encoder": "libvpx-vp9 (PyAV)",
        "crf": crf,
        "b:v": 0,
        "deadline": _VP9_OPTIONS["deadline"],
        "cpu-used": int(_VP9_OPTIONS["cpu-used"]),
        "pix_fmt": pix_fmt,
        "threads": 1,
    }
    return _Result(buf.getvalue(), settings, clip.durations_ms)


# --- APNG ----------------------------------------------------------------------------


def _apng(clip: _Clip, colours: int, rule: Rule) -> _Result:
    indices, pal, _ = _clip_palette(clip, "apng", colours, lambda c: _palette_box(c.rgba, c.box))
    frames, lengths = _merged(indices, clip.durations_ms)
    images = _p_images(frames, pal.tobytes(), "RGBA")
    buf = io.BytesIO()
    # Each frame replaces (blend SOURCE) only the rectangle that changed since the
    # previous one, which stays on the canvas (disposal NONE); Pillow finds the
    # rectangle.
    images[0].save(
        buf,
        "PNG",
        save_all=True,
        append_images=images[1:],
        duration=lengths,
        loop=0 if (rule.loop or clip.loop) else 1,
        disposal=0,
        blend=0,
        compress_level=_PNG_LEVEL,
    )
    data = buf.getvalue()
    settings = {
        "encoder": "zlib (Pillow)",
        "colours": colours,
        "palette": "shared by all frames, fast octree",
        "dither": False,
        "compress_level": _PNG_LEVEL,
        "frames_stored": "changed rectangles (disposal none, blend source)",
    }
    return _Result(data, settings, _apng_delays(data))


# --- GIF -----------------------------------------------------------------------------


def _gif_durations(durations: Sequence[int]) -> list[int]:
    """Durations in whole hundredths (GIF's unit), rounded at each frame's end so the
    animation keeps its length; in milliseconds."""
    ends = np.round(np.cumsum(np.asarray(durations, np.int64)) / 10.0).astype(np.int64)
    return [10 * int(d) for d in np.diff(ends, prepend=0)]


def _gif_box(clip: _Clip) -> Stack:
    """The box of ``clip``'s frames as GIF shows them: pixels of alpha at least
    :data:`_GIF_ALPHA_THRESHOLD` opaque (the softer ones blended toward
    :data:`_MATTE`), the rest (0, 0, 0, 0), which the octree gives an entry apart
    from every kept pixel's: the GIF's transparent index."""
    y0, y1, x0, x1 = clip.box
    inner = clip.rgba[:, y0:y1, x0:x1]
    keep = inner[..., 3] >= _GIF_ALPHA_THRESHOLD
    words = _words(inner) | _word(0, 0, 0, 255)
    words[~keep] = 0
    box = words[..., None].view(np.uint8)
    edge = np.nonzero(keep & (inner[..., 3] < 255))
    box[edge[0], edge[1], edge[2], :3] = _blended(inner[edge])
    return box


def _gif(clip: _Clip, colours: int, rule: Rule) -> _Result:
    indices, pal, clear = _clip_palette(clip, "gif", colours, _gif_box)
    frames, lengths = _merged(indices, _gif_durations(clip.durations_ms))
    images = _p_images(frames, pal[:, :3].tobytes(), "RGB")
    buf = io.BytesIO()
    extra: dict[str, Any] = {"loop": 0} if (rule.loop or clip.loop) else {}
    # Disposal 2 clears each frame's rectangle before the next, so pixels the face
    # leaves become transparent again (a GIF frame cannot make a pixel transparent).
    images[0].save(
        buf,
        "GIF",
        save_all=True,
        append_images=images[1:],
        duration=lengths,
        disposal=2,
        transparency=clear,
        background=clear,
        optimize=False,
        **extra,
    )
    data = buf.getvalue()
    settings = {
        "encoder": "LZW (Pillow)",
        "colours": colours,
        "palette": "shared by all frames, fast octree",
        "dither": False,
        "alpha_threshold": _GIF_ALPHA_THRESHOLD,
        "edge_matte": list(_MATTE),
        "disposal": 2,
    }
    return _Result(data, settings, _gif_delays(data))


_FORMATS: Mapping[str, _Format] = MappingProxyType(
    {
        "webp": _Format(_webp, "quality", _WEBP_QUALITY, 4, _WEBP_RATIOS),
        "webm": _Format(_webm, "crf", _VP9_CRF, 4, _VP9_RATIOS),
        "apng": _Format(_apng, "colours", _APNG_COLOURS, 3, _APNG_RATIOS),
        "gif": _Format(_gif, "colours", _GIF_COLOURS, 3, _GIF_RATIOS),
    }
)
