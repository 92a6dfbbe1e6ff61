"""The person's irises, from the front photo.

The generic eyeball's iris is 12.0 mm across, but people's irises (the visible
"white-to-white" diameter) range from about 10.5 to 13 mm, and a face with irises of
the wrong size looks at you wrongly. This module measures each iris in the front photo
and gives the model's eyes irises of that size:

1. Each eye's iris is found around the projection of its centre (the eyeball's front,
   where the pupil was marked), along rays within :data:`RAY_DEG` of the horizontal on
   both sides: above and below, the lids usually cover the iris's edge. Along each ray
   the limbus is the strongest rise in luminance (iris to white) between
   :data:`SEARCH_MM` of the centre, inside the model's opening (its lids, fitted
   already by :func:`facesdk.fit_eyelids`, or the generic head's), where the samples
   beyond it are the white of the eye: bright, and of a chromaticity unlike the
   skin's.
2. A circle is fitted to the edge points of both sides, the farthest from it left out
   in turn, and its radius turned into millimetres at the iris's depth.
3. Irises are the same size in both eyes: each eye's measure counts by its rays, and
   both irises get the result. The pupil scales with the iris; the eyeball, its size
   and the sclera's shape stay.

An eye whose iris is not found (shut, too small in the photo, no clear edge on either
side) does not count; where neither is found the model keeps its irises, and the report
says why.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._mesh import fit_sphere
from .errors import AdaptationError

__all__ = [
    "IrisFit",
    "IrisMeasure",
    "fit_irises",
    "iris_radius_mm",
    "measure_irises",
    "with_irises",
]

Array = NDArray[np.float64]

#: The irises' radius (mm) is kept between these: the visible iris of adults is 10.5-13
#: mm across, and of nearly everyone 9.5-14.
RADIUS_MM = (4.75, 7.0)
#: Where along each ray the limbus is looked for (mm from the iris's centre).
SEARCH_MM = (3.9, 7.8)
#: The rays: this many on each side, spread over this many degrees either side of
#: the horizontal.
RAYS, RAY_DEG = 13, 32.0
#: Samples along a ray (per pixel), and the smoothing of the luminance along it (px).
PER_PX, SMOOTH_PX = 4, 0.6
#: An edge counts when the luminance beyond it (the white) is at least ``RISE`` times
#: that before it (the iris) and at least ``WHITE`` of the skin's; the white is looked
#: at from ``AWAY_PX`` beyond the edge, over as many pixels again.
RISE, WHITE, AWAY_PX = 1.25, 0.45, 1.5
#: An eye is measured when at least this many rays on each side found the edge...
MIN_RAYS = 3
#: ... and its iris stands at least this many pixels in radius in the photo.
MIN_PIXELS = 5.0
#: An edge point this many times the robust spread (at least ``FIT_TOL_PX``) off the
#: fitted circle is left out, and the circle fitted again.
FIT_SPREAD, FIT_TOL_PX = 3.0, 0.75


class IrisMeasure(NamedTuple):
    """One eye's iris in a photo: its radius (mm; NaN when not measured), the rays that
    found its edge and, when it was not measured, why."""

    radius_mm: float
    rays: int
    why: str = ""


@dataclass(frozen=True)
class IrisFit:
    """How the model's irises were fitted to a photo (``view``): what each eye
    measured (``measured``: side to :class:`IrisMeasure`) and the radius (mm) both
    irises had before and after."""

    view: str
    measured: dict[str, IrisMeasure]
    radius_mm: tuple[float, float]
    note: str = ""

    def lines(self) -> list[str]:
        """Lines for a report: one per eye, and what both irises became."""
        out = []
        for side in ("right", "left"):
            m = self.measured.get(side)
            if m is None:
                continue
            if m.rays:
                out.append(
                    f"{side} eye: {2 * m.radius_mm:.1f} mm across "
                    f"({m.rays} of {2 * RAYS} rays found its edge)"
                )
            else:
                out.append(f"{side} eye: {m.why}")
        before, after = self.radius_mm
        text = f"both eyes: {2 * before:.1f} -> {2 * after:.1f} mm across"
        out.append(text + (f"; {self.note}" if self.note else ""))
        return out


# ------------------------------------------------------------------------ the eyes


class _Eye(NamedTuple):
    centre: Array  # model units
    axis: Array  # unit, out through the pupil
    radius: float  # model units
    iris: float  # polar angle of the iris's edge (radians)
    unit: float  # model units per mm


def _eye(model: Any, side: str) -> _Eye:
    eyes = getattr(model, "eyes", {}) or {}
    names = [f"{side}_{p}" for p in ("sclera", "iris", "pupil")]
    if any(eyes.get(n) is None for n in names):
        raise AdaptationError(f"model: no {side} eyeball (sclera, iris and pupil meshes)")
    sclera, iris, pupil = (np.asarray(eyes[n].vertices, np.float64) for n in names)
    centre, radius = fit_sphere(np.concatenate([sclera, iris, pupil]))
    axis = pupil.mean(axis=0) - centre
    norm = float(np.linalg.norm(axis))
    if not (np.isfinite(radius) and radius > 0 and norm > 1e-3 * radius):
        raise AdaptationError(f"model: the {side} eyeball is not a sphere with a pupil")
    axis /= norm
    d = iris - centre
    cos = (d @ axis) / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
    angle = float(np.arccos(np.clip(cos.min(), -1.0, 1.0)))
    # The eyeballs are 24 mm across on every model (metres on a built one).
    unit = 1e-3 if radius < 1.0 else 1.0
    return _Eye(centre, axis, radius, angle, unit)


def iris_radius_mm(model: Any, side: str) -> float:
    """The radius (mm) of one eye's (``right``, ``left``) iris on ``model``, as seen
    from in front: the radius of the circle where it meets the white."""
    e = _eye(model, side)
    return float(e.radius * np.sin(e.iris) / e.unit)


def with_irises(model: Any, radii_mm: dict[str, float]) -> Any:
    """``model`` with each eye's (``side``: radius in mm) iris that size, its pupil in
    proportion; the eyeball keeps its centre, size and turn, and any expressions are
    dropped (evaluate them again on the result)."""
    eyes = dict(model.eyes)
    changed = False
    for side, radius_mm in radii_mm.items():
        e = _eye(model, side)
        r = float(radius_mm)
        if not (np.isfinite(r) and 0.0 < r * e.unit < 0.95 * e.radius):
            raise AdaptationError(
                f"irises: {side} radius {radius_mm!r} mm is not inside the eyeball "
                f"({e.radius / e.unit:.1f} mm)"
            )
        target = float(np.arcsin(r * e.unit / e.radius))
        if abs(target - e.iris) < 1e-9:
            continue
        changed = True
        for part in ("sclera", "iris", "pupil"):
            mesh = eyes[f"{side}_{part}"]
            v = np.asarray(mesh.vertices, np.float64)
            moved, normals = _remapped(v, e, target)
            eyes[f"{side}_{part}"] = replace(
                mesh, vertices=moved.astype(np.float32), normals=normals.astype(np.float32)
            )
    if not changed:
        return model
    return replace(model, eyes=eyes, morphs=None)


def _remapped(v: Array, e: _Eye, target: float) -> tuple[Array, Array]:
    """Points on an eyeball moved along their meridians so that its iris's edge (polar
    angle ``e.iris``) goes to ``target``: polar angles inside it in proportion, the
    white's between it and the back pole likewise. Their distance from the centre stays."""
    rel = v - e.centre
    dist = np.linalg.norm(rel, axis=1, keepdims=True)
    d = rel / np.maximum(dist, 1e-12)
    cos = np.clip(d @ e.axis, -1.0, 1.0)
    theta = np.arccos(cos)
    new = np.where(
        theta <= e.iris,
        theta * (target / e.iris),
        target + (theta - e.iris) * (np.pi - target) / (np.pi - e.iris),
    )
    across = d - cos[:, None] * e.axis
    norm = np.linalg.norm(across, axis=1, keepdims=True)
    # At the poles the meridian is any: such points stay.
    pole = norm[:, 0] < 1e-9
    u = across / np.maximum(norm, 1e-12)
    nd = np.cos(new)[:, None] * e.axis + np.sin(new)[:, None] * u
    nd[pole] = d[pole]
    out: Array = e.centre + nd * dist
    return out, nd


# ----------------------------------------------------------------------- measuring


def measure_irises(model: Any, camera: Any, photo: NDArray[np.uint8]) -> dict[str, IrisMeasure]:
    """Each eye's (``right``, ``left``) iris radius (mm) in ``photo`` (RGB, the size of
    ``camera``'s image): see the module's description."""
    from .eyelids import _context  # noqa: PLC0415
    from .render import photo_camera  # noqa: PLC0415

    camera, photo = photo_camera(camera, photo, AdaptationError, "front")
    return _measure(model, _context(model), camera, photo)


def _opening_polygon(ctx: Any, side: str, camera: Any) -> NDArray[np.float32]:
    """The model's eye opening (between its lid margins, corner to corner) as a
    polygon in the photo."""
    from .eyelids import _margins  # noqa: PLC0415
    from .render import project  # noqa: PLC0415

    top, bottom, _ = _margins(ctx, side, span=(0.0, 1.0), columns=61)
    pt, _ = project(top, camera)
    pb, _ = project(bottom, camera)
    out: NDArray[np.float32] = np.concatenate([pt, pb[::-1]]).astype(np.float32)
    return out


def _measure(model: Any, ctx: Any, camera: Any, photo: NDArray[np.uint8]) -> dict[str, IrisMeasure]:
    import cv2  # noqa: PLC0415

    from .eyelids import SKIN_BAND, _linear_rgb, _margins  # noqa: PLC0415
    from .render import project  # noqa: PLC0415

    h, w = photo.shape[:2]
    out: dict[str, IrisMeasure] = {}
    for side in ("right", "left"):
        e = _eye(model, side)
        # The iris's plane: its centre on the axis, and its radius's scale in pixels.
        limbus = e.centre + e.axis * e.radius * np.cos(e.iris)
        r_model = e.radius * np.sin(e.iris)
        cam_x = np.asarray(camera.rotation, np.float64)[0]
        u = cam_x - (cam_x @ e.axis) * e.axis
        u /= max(float(np.linalg.norm(u)), 1e-12)
        v = np.cross(e.axis, u)
        ring = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
        circle = limbus + r_model * (np.cos(ring)[:, None] * u + np.sin(ring)[:, None] * v)
        (c_px,), (z,) = project(limbus[None], camera)
        ring_px, ring_z = project(circle, camera)
        if z <= 0 or np.any(ring_z <= 0):
            out[side] = IrisMeasure(float("nan"), 0, "not in the photo")
            continue
        px_per_mm = float(np.mean(np.linalg.norm(ring_px - c_px, axis=1))) / (r_model / e.unit)
        if px_per_mm * SEARCH_MM[1] < MIN_PIXELS or not np.isfinite(px_per_mm):
            out[side] = IrisMeasure(
                float("nan"), 0, f"too small in the photo ({px_per_mm * r_model / e.unit:.0f} px)"
            )
            continue
        lo, hi = SEARCH_MM[0] * px_per_mm, SEARCH_MM[1] * px_per_mm
        if not (
            c_px[0] - 1.5 * hi >= 0
            and c_px[0] + 1.5 * hi <= w - 1
            and c_px[1] - hi >= 0
            and c_px[1] + hi <= h - 1
        ):
            out[side] = IrisMeasure(float("nan"), 0, "not in the photo")
            continue
        # Where the opening is: the rays are read only inside it.
        poly = _opening_polygon(ctx, side, camera)
        x0, y0 = np.floor(poly.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(poly.max(axis=0)).astype(int) + 2
        mask = np.zeros((max(y1 - y0, 1), max(x1 - x0, 1)), np.uint8)
        cv2.fillPoly(mask, [np.round((poly - [x0, y0]) * 4).astype(np.int32)], 1, shift=2)
        # The skin's colour, as the lid fit learns it: beyond both margins.
        top, bottom, _ = _margins(ctx, side)
        pt, _ = project(top, camera)
        pb, _ = project(bottom, camera)
        s = np.concatenate([-np.linspace(*SKIN_BAND, 8), 1.0 + np.linspace(*SKIN_BAND, 8)])
        skin_xy = pt[:, None, :] + s[None, :, None] * (pb - pt)[:, None, :]
        skin = _linear_rgb(photo, skin_xy.reshape(-1, 2))
        skin = skin[np.isfinite(skin).all(axis=1)]
        if len(skin) < 20:
            out[side] = IrisMeasure(float("nan"), 0, "not in the photo")
            continue
        points, rays = _edges(photo, c_px, lo, hi, px_per_mm, mask, (x0, y0), skin)
        if min(rays) < MIN_RAYS:
            why = (
                "no edge of the iris found (the eye may be shut)"
                if not (rays[0] or rays[1])
                else "the iris's edge found on one side only"
            )
            out[side] = IrisMeasure(float("nan"), 0, why)
            continue
        radius_px, kept = _circle(points, c_px)
        if radius_px is None:
            out[side] = IrisMeasure(float("nan"), 0, "its edge is not a circle")
            continue
        out[side] = IrisMeasure(radius_px / px_per_mm, kept)
    return out


def _edges(
    photo: NDArray[np.uint8],
    centre: Array,
    lo: float,
    hi: float,
    px_per_mm: float,
    mask: NDArray[np.uint8],
    origin: tuple[int, int],
    skin: Array,
) -> tuple[Array, tuple[int, int]]:
    """The limbus's points (n, 2) along the rays either side of ``centre`` (pixels),
    and how many rays on each side found it."""
    from ._colour import LUMA  # noqa: PLC0415
    from .eyelids import _linear_rgb, _unlike_skin  # noqa: PLC0415

    y_skin = float(np.median(skin @ LUMA))
    away = round(AWAY_PX * PER_PX)
    n = int(np.ceil((hi + 2 * AWAY_PX + 2.0) * PER_PX))
    r = np.arange(n) / PER_PX
    angles = np.radians(np.linspace(-RAY_DEG, RAY_DEG, RAYS))
    points, found = [], [0, 0]
    kernel = np.exp(-0.5 * (np.arange(-3 * PER_PX, 3 * PER_PX + 1) / (SMOOTH_PX * PER_PX)) ** 2)
    kernel /= kernel.sum()
    for k, sign in enumerate((-1.0, 1.0)):
        for a in angles:
            d = np.array([sign * np.cos(a), np.sin(a)])
            xy = centre + r[:, None] * d
            rgb = _linear_rgb(photo, xy)
            if not np.isfinite(rgb).all():
                continue
            ij = np.floor(xy).astype(int) - origin
            ok = (
                (ij[:, 0] >= 0)
                & (ij[:, 1] >= 0)
                & (ij[:, 0] < mask.shape[1])
                & (ij[:, 1] < mask.shape[0])
            )
            inside = np.zeros(n, bool)
            inside[ok] = mask[ij[ok, 1], ij[ok, 0]] > 0
            # How far the ray stays in the opening.
            leave = np.flatnonzero(~inside & (r > 0.5 * lo))
            end = r[leave[0]] if leave.size else r[-1]
            y = np.convolve(rgb @ LUMA, kernel, mode="same")
            slope = np.gradient(y)
            window = np.flatnonzero((r >= lo) & (r <= min(hi, end - AWAY_PX - 1.0)))
            if window.size < 3:
                continue
            white = _unlike_skin(rgb, skin)
            best = None
            for i in window[np.argsort(slope[window])[::-1][:4]]:
                if slope[i] <= 0 or i < away or i + 2 * away >= n:
                    continue
                before = float(np.median(y[i - away - 2 * away : i - away + 1]))
                after = float(np.median(y[i + away : i + 2 * away + 1]))
                if (
                    after >= RISE * max(before, 1e-4)
                    and after >= WHITE * y_skin
                    and white[i + away : i + 2 * away + 1].mean() > 0.5
                ):
                    best = i
                    break
            if best is None:
                continue
            # The rise's peak to a fraction of a sample.
            s0, s1, s2 = slope[best - 1], slope[best], slope[best + 1]
            den = s0 - 2 * s1 + s2
            shift = 0.5 * (s0 - s2) / den if den < 0 else 0.0
            radius = r[best] + float(np.clip(shift, -0.5, 0.5)) / PER_PX
            points.append(centre + radius * d)
            found[k] += 1
    return np.array(points, np.float64).reshape(-1, 2), (found[0], found[1])


def _circle(points: Array, mark: Array) -> tuple[float | None, int]:
    """The radius (pixels) of the circle through the edge points, leaving out in turn
    the farthest from it, and the points it kept; None when it is not one about the
    mark."""
    keep = np.ones(len(points), bool)
    centre, radius = mark, float(np.median(np.linalg.norm(points - mark, axis=1)))
    for _ in range(6):
        p = points[keep]
        a = np.column_stack([2 * p, np.ones(len(p))])
        sol = np.linalg.lstsq(a, np.sum(p**2, axis=1), rcond=None)[0]
        centre = sol[:2]
        radius = float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))
        res = np.abs(np.linalg.norm(points - centre, axis=1) - radius)
        spread = 1.4826 * float(np.median(res[keep]))
        tol = max(FIT_SPREAD * spread, FIT_TOL_PX)
        new = res <= tol
        if new.sum() < 2 * MIN_RAYS or np.array_equal(new, keep):
            break
        keep = new
    if not np.isfinite(radius) or np.linalg.norm(centre - mark) > 0.35 * radius:
        return None, 0
    return radius, int(keep.sum())


def fit_irises(model: Any, camera: Any, photo: NDArray[np.uint8], *, view: str = "front") -> Any:
    """``model`` with irises of the size ``photo`` (the front photo, RGB, as
    ``camera`` took it) shows (see the module's description); the report is the
    result's ``irises`` (:class:`IrisFit`)."""
    from .eyelids import _context  # noqa: PLC0415
    from .render import photo_camera  # noqa: PLC0415

    camera, photo = photo_camera(camera, photo, AdaptationError, view)
    before = float(np.mean([iris_radius_mm(model, s) for s in ("right", "left")]))
    found = _measure(model, _context(model), camera, photo)
    counted = [(m.radius_mm, m.rays) for m in found.values() if m.rays]
    if not counted:
        report = IrisFit(view, found, (before, before), "not measured: they stay as they were")
        return replace(model, irises=report)
    radius = float(np.average([c[0] for c in counted], weights=[c[1] for c in counted]))
    note = ""
    lo, hi = RADIUS_MM
    if not lo <= radius <= hi:
        note = (
            f"measured {2 * radius:.1f} mm across, outside {2 * lo:.1f}-{2 * hi:.1f} mm; "
            f"held at {2 * min(max(radius, lo), hi):.1f} mm"
        )
        radius = min(max(radius, lo), hi)
    fitted = with_irises(model, {"right": radius, "left": radius})
    return replace(fitted, irises=IrisFit(view, found, (before, radius), note))
