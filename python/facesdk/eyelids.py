"""The person's eye openings, from the front photo.

The generic head's eyes stand 13 mm open at the pupil, a little more than most people's
(10–11 mm), so a model left with them stares. This module measures, in the front photo,
where each eye's upper and lower lid margins are, against where the model puts them,
and moves the model's lids there in its rest pose:

1. The model's margins (where its lids leave the eyeball, from inner corner to outer)
   are projected into the photo with its camera. Across the middle of each eye, the
   photo is sampled along the segment from the upper margin to the lower one, and
   beyond both ends.
2. The skin's colour is learnt from the samples well outside both margins (the lid
   and the skin below the eye): the median and robust spread of its chromaticity, and
   its median luminance. Along each segment the run of samples unlike the skin (of
   another chromaticity: the white of the eye, most irises; or much darker or
   brighter: the pupil, a dark iris, the lash line) around the middle is the opening
   the photo shows; its ends are the margins. Shading darkens the skin but hardly
   changes its chromaticity, so the shadow under a lid's edge stays skin.
3. Each lid's offset along the segments, as a fraction of the model's opening, is
   fitted over the columns by a line across the eye (the farthest columns left out in
   turn): its level in the middle and its tilt toward the outer corner. That is what
   the lid closes (or, negative, opens): the expressions' own lid movers
   (:class:`facesdk.expressions.library.Lid`, the kind that narrows an eye without
   shutting it) move it there, the skin and the control mesh together, and the 14
   landmarks stay where they were. Measured again on the moved model, what is left is
   added once more.

An eye the photo shows nearly shut keeps 35 % of the generic opening, so that its lids
still have an opening to close and to open; one it shows shut, or where no opening is
found, keeps the generic head's lids. The report says which.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._colour import LUMA
from .errors import AdaptationError

__all__ = ["EyeFit", "EyeMeasure", "EyelidFit", "fit_eyelids", "measure_eyelids", "with_eyelids"]

Array = NDArray[np.float64]

#: The most the lids of one eye may close together, as a fraction of the generic
#: opening: the rest of it stays open, for the expressions' lids to close and open.
MAX_CLOSURE = 0.65
#: How far either lid may open past the generic head's margin (fraction of the opening).
MAX_OPENING = 0.3
#: The most a lid's closure may change from the eye's middle to a corner (its tilt),
#: and the columns a tilt is measured from (at least, and some on each side).
MAX_TILT = 0.15
TILT_COLUMNS = 10
#: The columns across each eye the opening is measured in, between these fractions of
#: the eye's width (the corners' slivers are too thin to measure).
COLUMNS = 25
SPAN = (0.22, 0.78)
#: Where along each column (0 at the model's upper margin, 1 at its lower) the photo is
#: sampled, and where the skin's colour is learnt: beyond the margins by these fractions.
REACH = 0.75
SKIN_BAND = (0.3, 0.7)
#: A sample is unlike the skin when its chromaticity is more than ``UNLIKE`` of the
#: skin's robust spreads (each at least ``MIN_SPREAD``) from the skin's median, or its
#: luminance under ``DARK`` or over ``BRIGHT`` times the skin's.
UNLIKE = 5.0
MIN_SPREAD = 0.006
DARK, BRIGHT = 0.4, 1.6
#: An eye is measured when at least this fraction of its columns shows an opening, and
#: its opening stands at least this many pixels tall in the photo.
MIN_COLUMNS = 0.4
MIN_PIXELS = 6.0
#: Where no opening shows and under this fraction of the samples inside the model's
#: opening are unlike the skin, the photo shows the eye shut.
SHUT_UNLIKE = 0.05


@dataclass(frozen=True)
class EyeFit:
    """One eye's lids as fitted to the front photo.

    ``upper`` and ``lower``: how far each margin moved from the generic head's, as a
    fraction of its opening (positive: toward the other lid), in the eye's middle;
    ``upper_tilt`` and ``lower_tilt``: how much more each moved at the outer corner (and
    less at the inner), linearly across the eye. ``columns``: the columns
    of the photo that showed the opening (of :data:`COLUMNS`). ``opening_mm``: the
    model's opening at its tallest before and after. ``note``: why the fit was held
    back, if it was.
    """

    side: str
    upper: float
    lower: float
    columns: int
    opening_mm: tuple[float, float]
    note: str = ""
    upper_tilt: float = 0.0
    lower_tilt: float = 0.0

    def line(self) -> str:
        """One line for a report."""
        if self.columns == 0:
            return f"{self.side} eye: {self.note}"
        before, after = self.opening_mm
        text = (
            f"{self.side} eye: upper lid {100 * self.upper:+.0f} % (tilt "
            f"{100 * self.upper_tilt:+.0f}), lower lid {100 * self.lower:+.0f} % (tilt "
            f"{100 * self.lower_tilt:+.0f}) of the opening ({before:.1f} -> {after:.1f} mm, "
            f"{self.columns} of {COLUMNS} columns)"
        )
        return text + (f"; {self.note}" if self.note else "")


@dataclass(frozen=True)
class EyelidFit:
    """How the model's lids were fitted to a photo (``view``), eye by eye."""

    view: str
    eyes: tuple[EyeFit, ...]

    def lines(self) -> list[str]:
        return [e.line() for e in self.eyes]


# ------------------------------------------------------------------------- moving


def _context(model: Any) -> Any:
    from .expressions import default_library  # noqa: PLC0415
    from .expressions.evaluate import _Context  # noqa: PLC0415

    return _Context(model, default_library())


def _opening_mm(ctx: Any, side: str) -> float:
    """The model's opening at its tallest (mm along the eyeball)."""
    prof = ctx.lid_profile(side)
    az = np.linspace(
        min(prof.upper[0][0], prof.lower[0][0]), max(prof.upper[0][-1], prof.lower[0][-1]), 181
    )
    up, low, _ = prof.at(az)
    return float(np.radians(np.max(up - low)) * prof.radius_mm)


def with_eyelids(model: Any, closures: dict[str, tuple[float, ...]]) -> Any:
    """``model`` with each eye's (``side``: (upper, lower) or (upper, lower,
    upper_tilt, lower_tilt)) lids moved in its rest pose by those fractions of its
    opening (positive: closing; a tilt adds to the closure toward the outer corner and
    takes from it toward the inner, see :class:`EyeFit`), the skin and the control mesh
    together; the landmarks stay, the attachment is made anew and any expressions are
    dropped (evaluate them again on the result)."""
    if not any(c for pair in closures.values() for c in pair):
        return model
    return _reattached(_moved(model, closures, _context(model)))


def _moved(model: Any, closures: dict[str, tuple[float, ...]], ctx: Any) -> Any:
    """The model (``ctx`` its expressions' context) with each eye's lids moved by its
    (upper, lower[, upper_tilt, lower_tilt]) fractions in its skin and control nodes
    (attachment kept)."""
    from .expressions.library import Lid  # noqa: PLC0415

    skin = np.array(model.geometry.vertices, np.float64)
    skin.flags.writeable = False
    d_skin = np.zeros_like(skin)
    for side, values in closures.items():
        upper, lower, *tilts = (float(x) for x in values)
        up_tilt, low_tilt = [*tilts, 0.0, 0.0][:2]
        for which, c, tilt in (("upper", upper, up_tilt), ("lower", lower, low_tilt)):
            if c or tilt:
                d_skin += ctx._lid_field(Lid(side, which, c), skin, False, tilt)
    moved = (skin + d_skin).astype(np.float32)
    # Every control node is a skin vertex: it moves to exactly where its vertex does
    # (the attachment then finds it there, as on the adapted head).
    index = _control_on_skin(model)
    control = np.array(model.control_vertices, np.float32)
    changed = np.any(d_skin[index] != 0.0, axis=1)
    control[changed] = moved[index[changed]]
    geometry = replace(model.geometry, vertices=moved)
    return replace(model, geometry=geometry, control_vertices=control, morphs=None)


def _control_on_skin(model: Any) -> NDArray[np.int64]:
    """The skin vertex each control node of ``model`` is (its generic head's)."""
    from .adapt import _control_vertices_on_skin  # noqa: PLC0415
    from .head import DETAILS, generic_head  # noqa: PLC0415

    n_skin, n_control = len(model.geometry.vertices), len(model.control_vertices)
    for detail in ("default", *(d for d in DETAILS if d != "default")):
        head = generic_head(detail=detail)
        if len(head.geometry.vertices) == n_skin and len(head.control_vertices) == n_control:
            return _control_vertices_on_skin(head)
    raise AdaptationError("model: its skin and control mesh are not a generic head's")


def _reattached(model: Any) -> Any:
    """The model with its 14 landmarks' skin put back where they were (a smooth field,
    as the adaptation moves them), its normals and its attachment made anew."""
    from .adapt import _spline_adaptation  # noqa: PLC0415
    from .expressions.evaluate import _skin_welds  # noqa: PLC0415
    from .head.mesh import vertex_normals  # noqa: PLC0415
    from .landmarks import LANDMARKS  # noqa: PLC0415
    from .rig import attach  # noqa: PLC0415

    nodes = np.asarray(model.landmark_nodes, np.int64)
    weights = np.asarray(model.landmark_weights, np.float64)
    # The pupils' skin points sit behind the eyeballs, in the openings the lids move:
    # held are the others (the pupils are the eyeballs' fronts, which stay).
    keep = np.array([not n.endswith("_pupil") for n in LANDMARKS])
    targets = np.array([model.landmarks[n] for n in LANDMARKS], np.float64)[keep]
    moved, _ = _spline_adaptation(
        np.asarray(model.geometry.vertices, np.float64), [], nodes[keep], weights[keep], targets
    )
    # Each control node is where its skin vertex is, exactly, as the attachment expects.
    geometry = moved.astype(np.float32)
    control = geometry[_control_on_skin(model)].astype(np.float64)
    # The UV seam and the mouth's cut share normals, as on the adapted head.
    welds, _ = _skin_welds(model)
    normals = vertex_normals(geometry, np.asarray(model.geometry.faces), welds)
    sides = model.attach_sides
    att = attach(
        geometry.astype(np.float32),
        control,
        model.control_faces,
        node_sides=None if sides is None else sides[0],
        triangle_sides=None if sides is None else sides[1],
        welds=np.asarray(model.attachment.control_welds).reshape(-1, 2),
    )
    skin = replace(
        model.geometry,
        vertices=geometry.astype(np.float32),
        normals=normals.astype(np.float32),
    )
    return replace(
        model,
        geometry=skin,
        control_vertices=control.astype(np.float32),
        attachment=att,
        morphs=None,
    )


# ------------------------------------------------------------------------ measuring


def _margins(
    ctx: Any, side: str, *, span: tuple[float, float] = SPAN, columns: int = COLUMNS
) -> tuple[Array, Array, Array]:
    """Points (model units) on the upper and lower margins of one eye, at ``columns``
    azimuths across the ``span`` of the opening (0 at one corner, 1 at the other), and
    the opening there (degrees)."""
    prof = ctx.lid_profile(side)
    frame = ctx.frame
    first = max(prof.upper[0][0], prof.lower[0][0])
    last = min(prof.upper[0][-1], prof.lower[0][-1])
    az = first + (last - first) * np.linspace(span[0], span[1], columns)
    up, low, _ = prof.at(az)

    def points(el: Array) -> Array:
        a, e = np.radians(az), np.radians(el)
        d = np.stack([np.cos(e) * np.sin(a), np.sin(e), np.cos(e) * np.cos(a)], axis=1)
        out: Array = prof.centre + (d * prof.radius_mm) @ frame.axes * frame.unit
        return out

    return points(up), points(low), up - low


def _columns_across(ctx: Any, side: str) -> Array:
    """Where the :data:`COLUMNS` columns of :func:`_margins` lie across the eye: −1 at
    its inner corner, 1 at its outer (as the lid movers' tilt counts it)."""
    prof = ctx.lid_profile(side)
    first = max(prof.upper[0][0], prof.lower[0][0])
    last = min(prof.upper[0][-1], prof.lower[0][-1])
    az = first + (last - first) * np.linspace(SPAN[0], SPAN[1], COLUMNS)
    lo = min(prof.upper[0][0], prof.lower[0][0])
    hi = max(prof.upper[0][-1], prof.lower[0][-1])
    toward = -1.0 if side == "right" else 1.0
    out: Array = np.clip(toward * (az - 0.5 * (lo + hi)) / max(0.5 * (hi - lo), 1e-9), -1, 1)
    return out


def _line(u: Array, f: Array) -> tuple[float, float]:
    """The line ``f ≈ a + b u`` through the columns' fractions, the farthest from it
    (beyond three robust spreads, and 0.03) left out and the line fitted again: its
    level in the eye's middle and its tilt to the outer corner."""
    keep = np.ones(len(u), bool)
    a, b = float(np.median(f)), 0.0
    for _ in range(3):
        design = np.column_stack([np.ones(int(keep.sum())), u[keep]])
        a, b = (float(x) for x in np.linalg.lstsq(design, f[keep], rcond=None)[0])
        res = np.abs(f - a - b * u)
        new = res <= max(3.0 * 1.4826 * float(np.median(res[keep])), 0.03)
        if np.array_equal(new, keep) or new.sum() < TILT_COLUMNS:
            break
        keep = new
    return a, b


def _linear_rgb(photo: NDArray[np.uint8], xy: Array) -> Array:
    """Linear RGB (0–1) of the photo at pixel positions xy (n, 2), bilinear; NaN off
    the image."""
    import cv2  # noqa: PLC0415

    from ._colour import srgb8_to_linear  # noqa: PLC0415

    h, w = photo.shape[:2]
    out = np.full((len(xy), 3), np.nan)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
    if not inside.any():
        return out
    x0 = int(max(np.floor(xy[inside, 0].min()) - 1, 0))
    y0 = int(max(np.floor(xy[inside, 1].min()) - 1, 0))
    x1 = int(min(np.ceil(xy[inside, 0].max()) + 2, w))
    y1 = int(min(np.ceil(xy[inside, 1].max()) + 2, h))
    crop = srgb8_to_linear(np.ascontiguousarray(photo[y0:y1, x0:x1, :3])).astype(np.float32)
    mx = (xy[:, 0] - x0).astype(np.float32).reshape(1, -1)
    my = (xy[:, 1] - y0).astype(np.float32).reshape(1, -1)
    sampled = cv2.remap(crop, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out[inside] = sampled.reshape(-1, 3)[inside]
    return out


def _unlike_skin(rgb: Array, skin: Array) -> NDArray[np.bool_]:
    """Which colours (..., 3; linear RGB) are not the skin's, whose samples are
    ``skin`` (n, 3): another chromaticity (the white of the eye, most irises), or much
    darker (the pupil, a dark iris, the lashes) or brighter. Shading changes the skin's
    brightness but hardly its chromaticity, so the shadow under a lid's edge stays
    skin."""

    def chroma(c: Array) -> Array:
        out: Array = c / np.maximum(c.sum(axis=-1, keepdims=True), 1e-6)
        return out[..., :2]

    ch = chroma(skin)
    centre = np.median(ch, axis=0)
    spread = np.maximum(1.4826 * np.median(np.abs(ch - centre), axis=0), MIN_SPREAD)
    y_skin = float(np.median(skin @ LUMA))
    dist = np.linalg.norm((chroma(rgb) - centre) / spread, axis=-1)
    y = rgb @ LUMA
    out: NDArray[np.bool_] = (dist > UNLIKE) | (y < DARK * y_skin) | (y > BRIGHT * y_skin)
    return out


def _run_ends(unlike: NDArray[np.bool_], s: Array, gap: int) -> tuple[float, float] | None:
    """The ends (in s) of the run of ``unlike`` samples around the middle of the
    model's opening (s = 0.5; else the longest run overlapping 0..1), gaps of up to
    ``gap`` samples closed."""
    u = unlike.copy()
    idx = np.flatnonzero(u)
    if idx.size == 0:
        return None
    step = np.diff(idx)
    short = (step > 1) & (step <= gap + 1)
    for a, b in zip(idx[:-1][short], idx[1:][short], strict=True):
        u[a:b] = True
    edges = np.flatnonzero(np.diff(np.concatenate([[0], u.astype(np.int8), [0]])))
    runs = list(zip(edges[::2], edges[1::2] - 1, strict=True))
    mid = int(np.argmin(np.abs(s - 0.5)))
    chosen = next(((a, b) for a, b in runs if a <= mid <= b), None)
    if chosen is None:
        inside = [(a, b) for a, b in runs if s[b] >= 0.0 and s[a] <= 1.0]
        if not inside:
            return None
        chosen = max(inside, key=lambda r: r[1] - r[0])
    a, b = chosen
    if a == 0 or b == len(s) - 1:
        return None  # the run leaves the sampled segment: not an opening
    return float(s[a]), float(s[b])


class EyeMeasure(NamedTuple):
    """One eye's lids in a photo against the model's: the fractions of the model's
    opening each lid stands closer to the other (negative: farther) in the eye's
    middle, the columns the opening showed in (0: not measured) and, when it was not,
    why; and how much closer each stands at the outer corner than in the middle (its
    tilt; as much farther at the inner), when enough columns on both sides show it."""

    upper: float
    lower: float
    columns: int
    why: str = ""
    upper_tilt: float = 0.0
    lower_tilt: float = 0.0


def measure_eyelids(model: Any, camera: Any, photo: NDArray[np.uint8]) -> dict[str, EyeMeasure]:
    """Where each eye's (``right``, ``left``) lid margins are in ``photo`` (RGB, the
    size of ``camera``'s image), against the model's."""
    return _measure(_context(model), camera, photo)


def _measure(ctx: Any, camera: Any, photo: NDArray[np.uint8]) -> dict[str, EyeMeasure]:
    """:func:`measure_eyelids` of the model ``ctx`` is the expressions' context of."""
    from .render import project  # noqa: PLC0415

    out: dict[str, EyeMeasure] = {}
    for side in ("right", "left"):
        top, bottom, _ = _margins(ctx, side)
        (pt, zt), (pb, zb) = project(top, camera), project(bottom, camera)
        h, w = photo.shape[:2]
        both = np.concatenate([pt, pb])
        if not (
            np.all(zt > 0)
            and np.all(zb > 0)
            and np.all(both >= 0)
            and np.all(both[:, 0] <= w - 1)
            and np.all(both[:, 1] <= h - 1)
        ):
            out[side] = EyeMeasure(0.0, 0.0, 0, "not in the photo")
            continue
        length = float(np.median(np.linalg.norm(pb - pt, axis=1)))
        if not np.isfinite(length) or length < MIN_PIXELS:
            out[side] = EyeMeasure(0.0, 0.0, 0, f"too small in the photo ({length:.0f} px open)")
            continue
        # Samples about every third of a pixel along each column.
        n = int(np.clip(3.0 * length * (1.0 + 2.0 * REACH), 40, 2000))
        s = np.linspace(-REACH, 1.0 + REACH, n)
        xy = pt[:, None, :] + s[None, :, None] * (pb - pt)[:, None, :]
        rgb = _linear_rgb(photo, xy.reshape(-1, 2)).reshape(len(pt), n, 3)
        band = ((s <= -SKIN_BAND[0]) & (s >= -SKIN_BAND[1])) | (
            (s >= 1.0 + SKIN_BAND[0]) & (s <= 1.0 + SKIN_BAND[1])
        )
        skin = rgb[:, band].reshape(-1, 3)
        skin = skin[np.isfinite(skin).all(axis=1)]
        if len(skin) < 20:
            out[side] = EyeMeasure(0.0, 0.0, 0, "not in the photo")
            continue
        unlike = _unlike_skin(np.nan_to_num(rgb), skin)
        gap = max(1, round(0.04 * n))
        ups, lows, cols = [], [], []
        for k in range(len(pt)):
            if not np.isfinite(rgb[k]).all():
                continue
            ends = _run_ends(unlike[k], s, gap)
            if ends is None:
                continue
            ups.append(ends[0])
            lows.append(1.0 - ends[1])
            cols.append(k)
        found = len(ups)
        if found < MIN_COLUMNS * COLUMNS:
            opening = (s >= 0.0) & (s <= 1.0)
            shut = float(unlike[:, opening].mean()) < SHUT_UNLIKE
            why = (
                "no opening in the photo: it looks shut"
                if shut
                else "no clear opening in the photo"
            )
            out[side] = EyeMeasure(0.0, 0.0, 0, why)
            continue
        u = _columns_across(ctx, side)[cols]
        if found >= TILT_COLUMNS and (u < 0).sum() >= 3 and (u > 0).sum() >= 3:
            # The tilt per unit of ``u``: to the corners, as the lid movers count it.
            (up, up_tilt), (low, low_tilt) = _line(u, np.array(ups)), _line(u, np.array(lows))
            out[side] = EyeMeasure(up, low, found, "", up_tilt, low_tilt)
        else:
            out[side] = EyeMeasure(float(np.median(ups)), float(np.median(lows)), found)
    return out


def _clip_tilt(tilt: float, level: float) -> float:
    """A lid's tilt held to :data:`MAX_TILT` and to what keeps both its ends within
    the closing and opening limits, given its closure in the middle."""
    room = max(min(MAX_CLOSURE - level, level + MAX_OPENING), 0.0)
    return float(np.clip(tilt, -min(MAX_TILT, room), min(MAX_TILT, room)))


def fit_eyelids(
    model: Any, camera: Any, photo: NDArray[np.uint8], *, view: str = "front", passes: int = 2
) -> Any:
    """``model`` with its lids where ``photo`` (the front photo, RGB, as ``camera``
    took it) shows them (see the module's description); the report is the result's
    ``eyelids`` (:class:`EyelidFit`)."""
    from .render import photo_camera  # noqa: PLC0415

    camera, photo = photo_camera(camera, photo, AdaptationError, view)
    ctx = _context(model)
    before = {side: _opening_mm(ctx, side) for side in ("right", "left")}
    total = {side: [0.0, 0.0] for side in ("right", "left")}
    tilts = {side: [0.0, 0.0] for side in ("right", "left")}
    columns = {side: 0 for side in ("right", "left")}
    notes = {side: "" for side in ("right", "left")}
    current = model
    for k in range(passes):
        if k:
            ctx = _context(current)
        found = _measure(ctx, camera, photo)
        moves: dict[str, tuple[float, ...]] = {}
        for side, (up, low, cols, why, up_tilt, low_tilt) in found.items():
            if cols == 0:
                if k == 0:
                    notes[side] = f"{why}; its lids are the generic head's"
                continue
            columns[side] = cols
            # This pass's fractions are of the current opening: in the generic opening's
            # (to first order across the eye, for the tilts).
            (t_up, t_low), (tt_up, tt_low) = total[side], tilts[side]
            left = 1.0 - t_up - t_low
            want_up = float(np.clip(t_up + up * left, -MAX_OPENING, MAX_CLOSURE))
            want_low = float(np.clip(t_low + low * left, -MAX_OPENING, MAX_CLOSURE))
            want_tu = tt_up + up_tilt * left - up * (tt_up + tt_low)
            want_tl = tt_low + low_tilt * left - low * (tt_up + tt_low)
            if want_up + want_low > MAX_CLOSURE:
                notes[side] = (
                    f"the photo shows it nearly shut; it keeps {100 * (1 - MAX_CLOSURE):.0f} % "
                    "of its opening"
                )
                scale = MAX_CLOSURE / (want_up + want_low)
                want_up, want_low = want_up * scale, want_low * scale
                want_tu, want_tl = want_tu * scale, want_tl * scale
            # Neither end of a lid goes past the limits of its middle.
            want_tu = _clip_tilt(want_tu, want_up)
            want_tl = _clip_tilt(want_tl, want_low)
            d_up = (want_up - t_up) / max(left, 1e-6)
            d_low = (want_low - t_low) / max(left, 1e-6)
            d_tu = (want_tu - tt_up + d_up * (tt_up + tt_low)) / max(left, 1e-6)
            d_tl = (want_tl - tt_low + d_low * (tt_up + tt_low)) / max(left, 1e-6)
            total[side] = [want_up, want_low]
            tilts[side] = [want_tu, want_tl]
            if max(abs(d_up), abs(d_low), abs(d_tu), abs(d_tl)) > 1e-4:
                moves[side] = (d_up, d_low, d_tu, d_tl)
        if not moves:
            break
        current = _moved(current, moves, ctx)
    if current is not model:
        current = _reattached(current)
    ctx = _context(current)
    eyes = tuple(
        EyeFit(
            side,
            total[side][0],
            total[side][1],
            columns[side],
            (before[side], _opening_mm(ctx, side)),
            notes[side],
            tilts[side][0],
            tilts[side][1],
        )
        for side in ("right", "left")
    )
    return replace(current, eyelids=EyelidFit(view, eyes))
