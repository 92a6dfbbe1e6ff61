"""Registration of the photos' contributions to the texture, before they are blended.

Where the model's skin is a few millimetres off the person's, two photos' rays through
one texel meet the person's skin at different places: blended, a feature (a brow's
edge, a freckle, the lips' outline) doubles or blurs along the seam. This step finds,
on a coarse copy of the texture atlas, where each photo's detail lies against the
detail of the photos already registered, and moves where their texels read them so
that they agree. Where a photo is the only one blended (the front photo on most of the
face, each side photo on its side of the head) its texels read it where they did: the
model's front view reproduces the front photo there.

Starting from the front photo, each other photo in turn (the one that overlaps the
registered ones most first):

1. **Detail.** Its colours on the atlas, as brightness, high-passed and scaled by their
   robust spread (so exposure, shading and sharpness matter little), where it sees the
   skin; the registered photos' detail (each read where it was moved) blended the same
   way, favouring the photo that sees each texel most squarely.
2. **Flow.** Dense optical flow (OpenCV's DIS) from the registered detail to this
   photo's, where both see.
3. **Trust.** The flow counts where there is detail to follow, where it makes the two
   agree better in the texel's neighbourhood than no move does and leaves them alike
   there (a local correlation), and where it moves less than :data:`MAX_SHIFT_M` on the
   skin. What counts is smoothed (a Gaussian, normalized by how much counted nearby)
   and fades to nothing where nothing counted, so no photo's texels are torn apart.
4. **Meeting.** The photo and the registered ones move towards each other, each by the
   other's share of the blend at the texel: where they weigh the same both go half
   way, and where one weighs all it stays. Both then show a feature at one place
   wherever they blend.
5. **Check.** The moves are kept when the photo then agrees with the registered ones
   better where they blend; it joins them for the photos after it.

The moves are returned as offsets, in each camera's pixels, of where the texture step
reads each texel's colour (visibility and weights stay those of the texel's own point).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]

#: Side of the atlas the registration works on (texels), at most the texture's.
SIDE = 512
#: Widths below in texels of a 1024-texel atlas (scaled with the atlas): the
#: high-pass that keeps the detail, the neighbourhood a flow must improve, and the
#: Gaussian that smooths what counts.
DETAIL_SIGMA, WINDOW_SIGMA, FLOW_SIGMA = 4.0, 4.0, 12.0
#: A flow counts where it leaves at most this share of the local difference no move
#: leaves, where the two are at least this alike once moved (local correlation), and
#: where the reference's local detail is at least this strong (in units of its robust
#: spread).
IMPROVE, MIN_ALIKE, MIN_DETAIL = 0.8, 0.5, 0.5
#: Where fewer than this share of the texels around counted, the move fades out.
DENSITY = 0.1
#: No texel's read moves farther than this on the skin.
MAX_SHIFT_M = 0.005
#: A photo's moves are kept when they leave at most this share of its difference to the
#: registered photos where they are blended.
KEEP = 0.98
#: Fewer texels than this seen by both: not registered.
MIN_OVERLAP = 2000


@dataclass(frozen=True)
class ViewRegistration:
    """How one photo was registered.

    ``measured`` texels of the atlas had a flow that counted; ``median_mm`` and
    ``p95_mm`` are how far apart on the skin the photo and the registered ones showed
    the same detail, where they blend (each then moved part of the way); ``before`` and
    ``after`` are its detail's RMS difference to theirs there (in units of the detail's
    robust spread), without and with the moves; ``used`` says whether the moves were
    kept."""

    view: str
    measured: int
    median_mm: float
    p95_mm: float
    before: float
    after: float
    used: bool


@dataclass(frozen=True)
class Registration:
    """How the photos' contributions to the texture were registered to the
    ``reference`` photo's (:mod:`facesdk.registration`)."""

    reference: str
    views: tuple[ViewRegistration, ...]
    seconds: float

    def lines(self) -> list[str]:
        if not self.views:
            return [f"no photo overlaps the {self.reference} photo on enough texels to register"]
        parts = []
        for v in self.views:
            if v.used:
                parts.append(
                    f"{v.view} {v.median_mm:.2f} mm apart (median, p95 {v.p95_mm:.2f}), "
                    f"difference {v.before:.2f} -> {v.after:.2f}"
                )
            else:
                parts.append(f"{v.view} kept as it was ({v.measured} texels measured)")
        return [f"to the {self.reference} photo: " + "; ".join(parts) + f" ({self.seconds:.2f} s)"]


@dataclass(frozen=True, eq=False)
class AtlasView:
    """One photo on the registration atlas: per texel of ``index``, its brightness
    (linear luminance), its viewing-angle weight (0 where it does not see), its weight
    in the blend, and where the texel projects in its camera (pixels)."""

    name: str
    luminance: F32
    angle: F32
    weight: F32
    pixels: F32


def _image(values: NDArray[np.floating], index: NDArray[np.integer], side: int) -> F32:
    shape = (side * side, *values.shape[1:])
    out = np.zeros(shape, np.float32)
    out[index] = values
    return out.reshape(side, side, *values.shape[1:])


def _blur(image: F32, sigma: float) -> F32:
    out: F32 = np.asarray(cv2.GaussianBlur(image, (0, 0), sigma), np.float32)
    return out


def _masked_blur(image: F32, mask: F32, sigma: float) -> F32:
    """Gaussian average of ``image`` over ``mask``'s texels (normalized convolution)."""
    if image.ndim == 3:
        num = _blur(image * mask[..., None], sigma)
        return np.asarray(num / np.maximum(_blur(mask, sigma), 1e-6)[..., None], np.float32)
    return np.asarray(_blur(image * mask, sigma) / np.maximum(_blur(mask, sigma), 1e-6), np.float32)


def _detail(grey: F32, seen: F32, sigma: float) -> F32:
    """Brightness minus its local mean, over the robust spread, where seen (0 beyond)."""
    hp = (grey - _masked_blur(grey, seen, sigma)) * seen
    values = hp[seen > 0]
    spread = 1.4826 * float(np.median(np.abs(values))) if values.size else 0.0
    out: F32 = np.asarray(hp / max(spread, 2.0 / 255.0), np.float32)
    return out


def _eight_bit(detail: F32) -> NDArray[np.uint8]:
    out: NDArray[np.uint8] = np.clip(128.0 + 24.0 * detail, 0, 255).astype(np.uint8)
    return out


def _warp(image: F32, grid: F32, move: F32) -> F32:
    """``image`` read at each texel plus ``move`` (bilinear; edges repeated)."""
    at = grid + move
    out: F32 = np.asarray(
        cv2.remap(image, at[..., 0], at[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
        np.float32,
    )
    return out


def _smoothed(flow: F32, counts: F32, sigma: float, spacing: F32) -> F32:
    """The flow where it counts, smoothed (normalized convolution), fading out where
    little counted nearby and held within :data:`MAX_SHIFT_M` on the skin."""
    density = _blur(counts, sigma)
    move = _blur(flow * counts[..., None], sigma) / np.maximum(density, 1e-6)[..., None]
    move *= np.clip(density / DENSITY, 0.0, 1.0)[..., None]
    far = np.linalg.norm(move, axis=2) * spacing
    move *= np.minimum(1.0, MAX_SHIFT_M / np.maximum(far, 1e-12))[..., None]
    out: F32 = np.asarray(move, np.float32)
    return out


def _spacing(points: F32, skin: F32) -> F32:
    """The skin's length per texel (metres) at each texel of the atlas; the median
    where a neighbour is off the skin."""
    step = np.full(skin.shape, np.nan, np.float32)
    dx = np.linalg.norm(points[:, 1:] - points[:, :-1], axis=2)
    dy = np.linalg.norm(points[1:] - points[:-1], axis=2)
    both_x = (skin[:, 1:] > 0) & (skin[:, :-1] > 0)
    both_y = (skin[1:] > 0) & (skin[:-1] > 0)
    sx = np.where(both_x, dx, np.nan)
    sy = np.where(both_y, dy, np.nan)
    step[:, :-1] = sx
    step[:-1] = np.where(np.isnan(step[:-1]), sy, np.fmax(step[:-1], sy))
    finite = step[np.isfinite(step)]
    # Seams of the layout (a neighbour far across a cut) are not the texel's size.
    typical = float(np.median(finite)) if finite.size else 1e-3
    step = np.where(np.isfinite(step) & (step < 4 * typical), step, typical)
    return np.asarray(step, np.float32)


def register(
    side: int,
    index: NDArray[np.integer],
    points: NDArray[np.floating],
    views: Sequence[AtlasView],
    reference: int,
) -> tuple[list[F32 | None], Registration]:
    """Register each of ``views`` to the reference photo and to those registered
    before it, on a ``side``-texel atlas whose skin texels are ``index`` (row * side +
    column) at surface ``points``.

    Returns, per view, its shift map (``side`` square, two channels: the offset in its
    camera's pixels of where each texel's colour is read; None for a photo left as it
    was) and the report. The maps keep the atlas's own resolution: a coarser one would
    carry the blend bands' moves onto skin that one photo alone shows."""
    t0 = time.perf_counter()
    scale = side / 1024
    detail_sigma = max(1.0, DETAIL_SIGMA * scale)
    window = max(1.0, WINDOW_SIGMA * scale)
    flow_sigma = max(2.0, FLOW_SIGMA * scale)
    skin = _image(np.ones(len(index), np.float32), index, side)
    spacing = _spacing(_image(np.asarray(points, np.float32), index, side), skin)
    ys, xs = np.mgrid[0:side, 0:side].astype(np.float32)
    grid = np.ascontiguousarray(np.stack([xs, ys], axis=2))
    del xs, ys

    details: list[F32] = []
    angles: list[F32] = []
    weights: list[F32] = []
    for v in views:
        grey = np.sqrt(np.clip(v.luminance, 0.0, None)).astype(np.float32)
        seen = _image((v.angle > 0).astype(np.float32), index, side)
        details.append(_detail(_image(grey, index, side), seen, detail_sigma))
        angles.append(_image(v.angle.astype(np.float32), index, side))
        weights.append(_image(v.weight.astype(np.float32), index, side))
    # Each photo's move on the atlas: where its texels read it.
    moves = [np.zeros((side, side, 2), np.float32) for _ in views]
    registered = [reference]
    reports: list[ViewRegistration] = []
    left = [k for k in range(len(views)) if k != reference]
    dis = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    full_trust = float((angles[reference] ** 4).max())

    def composite(moved: Sequence[F32]) -> tuple[F32, F32, F32]:
        """The registered photos' detail, each read where it is moved to, blended
        favouring who sees squarely (angle^4); the blend's weight; their photo weight."""
        total = np.zeros((side, side), np.float32)
        trust = np.zeros((side, side), np.float32)
        share = np.zeros((side, side), np.float32)
        for k in registered:
            t = angles[k] ** 4
            total += _warp(details[k], grid, moved[k]) * t
            trust += t
            share += weights[k]
        out = np.where(trust > 1e-6, total / np.maximum(trust, 1e-12), 0.0).astype(np.float32)
        return out, trust, share

    while left:
        ref, trust, theirs = composite(moves)
        overlaps = [int(((angles[k] > 0) & (trust > 1e-6)).sum()) for k in left]
        pick = int(np.argmax(overlaps))
        k = left.pop(pick)
        if overlaps[pick] < MIN_OVERLAP:
            continue
        v = views[k]
        both = ((angles[k] > 0) & (trust > 1e-6)).astype(np.float32)
        ref *= both
        x = details[k] * both
        flow = np.zeros((side, side, 2), np.float32)
        flow = np.asarray(dis.calc(_eight_bit(ref), _eight_bit(x), flow), np.float32)
        moved = _warp(x, grid, flow)
        e0 = _masked_blur((ref - x) ** 2, both, window)
        e1 = _masked_blur((ref - moved) ** 2, both, window)
        strength = _masked_blur(ref**2, both, window)
        # How alike the two are around each texel once moved (a local correlation).
        alike = _masked_blur(ref * moved, both, window) / np.sqrt(
            np.maximum(strength * _masked_blur(moved**2, both, window), 1e-12)
        )
        length = np.linalg.norm(flow, axis=2) * spacing
        inner = cv2.erode(both, np.ones((5, 5), np.uint8))
        counts = (
            (inner > 0)
            & (e1 < IMPROVE * e0)
            & (alike > MIN_ALIKE)
            & (strength > MIN_DETAIL**2)
            & (length < MAX_SHIFT_M)
        ).astype(np.float32)
        # Less trust where the registered photos see the skin at a slant.
        counts *= np.clip(trust / max(full_trust, 1e-12), 0.0, 1.0) ** 0.25
        apart = _smoothed(flow, counts, flow_sigma, spacing) * skin[..., None]
        # The two meet: each moves towards the other by the other's share of the blend,
        # so where one is alone (its share 1) it keeps what it saw, and where they
        # blend both show the skin at one place.
        mine = weights[k]
        share = np.where(mine + theirs > 1e-6, mine / np.maximum(mine + theirs, 1e-6), 0.0)
        share = share.astype(np.float32)[..., None]
        trial = list(moves)
        trial[k] = np.asarray(apart * (1.0 - share), np.float32)
        for j in registered:
            trial[j] = np.asarray(moves[j] - apart * share, np.float32)

        # Where it is blended with the registered photos, do they agree better?
        blended = (mine > 0.02) & (theirs > 0.02) & (both > 0)
        ref_after, _, _ = composite(trial)
        x_after = _warp(details[k], grid, trial[k])
        before = float(np.sqrt(np.mean((ref - x)[blended] ** 2))) if blended.any() else 0.0
        diff = (ref_after - x_after)[blended]
        after = float(np.sqrt(np.mean(diff**2))) if blended.any() else 0.0
        mm = np.linalg.norm(apart, axis=2)[blended] * spacing[blended] * 1e3
        used = bool(blended.any() and counts.sum() > 0 and after <= KEEP * before)
        reports.append(
            ViewRegistration(
                v.name,
                int((counts > 0).sum()),
                float(np.median(mm)) if mm.size else 0.0,
                float(np.quantile(mm, 0.95)) if mm.size else 0.0,
                before,
                after if used else before,
                used,
            )
        )
        if used:
            moves = trial
        registered.append(k)
    shifts: list[F32 | None] = [
        _pixel_shifts(v, index, side, skin, grid, m) if np.any(m) else None
        for v, m in zip(views, moves, strict=True)
    ]
    return shifts, Registration(views[reference].name, tuple(reports), time.perf_counter() - t0)


def _pixel_shifts(
    view: AtlasView, index: NDArray[np.integer], side: int, skin: F32, grid: F32, move: F32
) -> F32:
    """The atlas moves as offsets of the camera's pixels: where the texel ``move`` away
    projects, less where the texel itself does (none where that leaves the skin)."""
    pixels = _image(np.nan_to_num(np.asarray(view.pixels, np.float32), nan=0.0), index, side)
    px = np.where(skin[..., None] > 0, pixels, _masked_blur(pixels, skin, 2.0))
    there = _warp(px, grid, move)
    on_skin = _warp(skin, grid, move) > 0.999
    out: F32 = np.where(on_skin[..., None], there - px, 0.0).astype(np.float32)
    return out


@dataclass(frozen=True, eq=False)
class Reads:
    """Where texels of a ``size``-texel texture lie on a shift map of side ``small``,
    as :func:`shifts_at` reads them (made once per set of texels, read for every
    photo)."""

    n: int
    x: F32
    y: F32

    @classmethod
    def of(cls, index: NDArray[np.integer], size: int, small: int) -> Reads:
        n = len(index)
        rows, cols = np.divmod(np.asarray(index, np.int64), size)
        f = small / size
        # remap takes maps of fewer than 32767 columns: the texels in rows of 1024.
        width = 1024
        padded = max(1, -(-n // width)) * width
        x = np.zeros(padded, np.float32)
        y = np.zeros(padded, np.float32)
        x[:n] = (cols + 0.5) * f - 0.5
        y[:n] = (rows + 0.5) * f - 0.5
        return cls(n, x.reshape(-1, width), y.reshape(-1, width))


def shifts_at(shift: F32, reads: Reads) -> F32:
    """(n, 2) float32: ``shift`` (a map from :func:`register`) at the texels of
    ``reads`` (bilinear, edges repeated)."""
    out = cv2.remap(shift, reads.x, reads.y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(np.asarray(out, np.float32).reshape(-1, 2)[: reads.n])


__all__ = ["AtlasView", "Reads", "Registration", "ViewRegistration", "register", "shifts_at"]
