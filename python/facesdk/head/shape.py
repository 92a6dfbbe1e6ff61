"""The shape of the generic head: a star-shaped surface around a point inside the skull.

Every surface point is ``CENTRE + r(d) d`` for a unit direction d. The radius r is
built in four layers:

1. the smooth union (polynomial smooth minimum of approximate distance fields) of five
   ellipsoids (cranium, midface, jaw, neck, chin), met by marching and bisecting along
   each ray, so it has no creases where a ray grazes one ellipsoid;
2. the face's relief, designed as heights in front (+Z) of that surface at the point
   where the skin ends up (solved by bisection along the ray, so features do not slide
   down the slanting rays of the lower face): brow ridge and glabella, orbits,
   cheekbones, a nose ridge with a soft-tissue nasion, tip lobule, alae and columella,
   philtrum, both lips along a mouth line, the labiomental fold and the chin, from
   smooth height curves (:class:`_Curve`) with the soft-tissue profile of Farkas
   (1994): glabella 10 mm and nasion 6.5 mm in front of the corneas, the nasion 10 mm
   above the pupils, the tip 22 mm forward 38 mm below them, the vermilions 8 mm
   (ls–sto) and 9 mm (sto–li) high, the labiomental fold 19 mm and the pogonion 30 mm
   below the stomion; then the ears (a shell with a helix rim and a concha) and the
   nostrils;
3. a correction so the surface passes through the 14 anthropometric landmarks of
   :mod:`facesdk.anthropometry` and its subnasale (``PROFILE_MM``: upper lip height
   sn–sto 21 mm, nasal tip protrusion sn–prn 20 mm);
4. the eyelids (:func:`_eyelids`): over each eyeball the skin is at least a lid's
   thickness in front of it, except in the almond-shaped palpebral fissure between
   the lid margins (en–en 33 mm, ex–ex 92 mm), where it lies behind the eyeball so
   the eye shows. Closing the eye moves the upper margin down to the lower one.

The nose's underside rises from the subnasale to the tip and carries two nostril pits
8 mm deep: centred 7 mm either side of the midline, between the columella and the alae
(al–al 35 mm), 5.6 mm wide and 11 mm long from just behind the tip to the alar base.
The pits are hollows of r itself, so the surface stays star-shaped. Being star-shaped,
the surface is closed, free of self-intersections and parametrized by the direction,
which also gives its UV layout; moving vertices along their rays (as the eyelids
close) keeps it so.

All lengths here are millimetres in the head frame (+X to the person's left, +Y up, +Z
out of the face, origin between the pupils); the mesh module converts to metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..anthropometry import MEAN_HEAD_MM, PROFILE_MM

Array = NDArray[np.float64]

#: The point the surface is star-shaped around: behind the eyes, at ear height.
CENTRE = np.array([0.0, 5.0, -75.0])

#: Ellipsoids of the smooth union: centre and semi-axes (mm). Figures follow adult
#: head breadth (eu–eu ≈ 150 mm), length (g–op ≈ 190 mm), height (v–gn ≈ 230 mm).
_ELLIPSOIDS = (
    ((0.0, 22.0, -81.0), (74.0, 98.0, 87.0)),  # cranium
    ((0.0, -28.0, -45.0), (64.0, 78.0, 48.0)),  # midface and cheeks
    ((0.0, -78.0, -38.0), (48.0, 42.0, 40.0)),  # jaw and chin
    ((0.0, -140.0, -85.0), (52.0, 110.0, 56.0)),  # neck
    ((0.0, -101.0, -22.0), (22.0, 17.0, 20.0)),  # chin
)
#: Fillet width (mm) where each ellipsoid after the first joins the union.
_BLEND = (14.0, 14.0, 30.0, 10.0)
NECK_CUT_Y = -175.0  # the neck stub ends in a flat cut here


def _ellipsoid_distance(p: Array, centre: tuple[float, ...], axes: tuple[float, ...]) -> Array:
    """Approximate signed distance (mm) of points p (..., 3) to an ellipsoid's surface:
    the normalised radius minus one, scaled by the gradient's length so it is close to
    Euclidean near the surface (negative inside)."""
    a = np.asarray(axes)
    q = (p - np.asarray(centre)) / a
    k0 = np.sqrt(np.einsum("...i,...i->...", q, q))
    qa = q / a
    k1 = np.sqrt(np.einsum("...i,...i->...", qa, qa))
    out: Array = k0 * (k0 - 1.0) / np.maximum(k1, 1e-9)
    return out


def _smooth_min(a: Array, b: Array, k: float) -> Array:
    """Polynomial smooth minimum: min(a, b) with a fillet of width k (mm)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    out: Array = b + (a - b) * h - k * h * (1.0 - h)
    return out


def _gauss(x: Array, y: Array, cx: float, cy: float, sx: float, sy: float) -> Array:
    out: Array = np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))
    return out


def _base_field(p: Array) -> Array:
    """Signed distance (mm, negative inside) of the smooth union of the ellipsoids."""
    field = _ellipsoid_distance(p, *_ELLIPSOIDS[0])
    for (centre, axes), k in zip(_ELLIPSOIDS[1:], _BLEND, strict=True):
        field = _smooth_min(field, _ellipsoid_distance(p, centre, axes), k)
    return field


def _base_radius(d: Array) -> Array:
    """Distance from CENTRE along unit directions d (n, 3) to the smooth union: the last
    crossing of the field from inside to outside, found on a 5 mm march and refined by
    bisection. The union is star-shaped around CENTRE, so there is one crossing, and
    the radius is as smooth as the field (no creases where a ray grazes one ellipsoid,
    as the radius of a union of ellipsoids has)."""
    t = np.arange(20.0, 266.0, 5.0)
    field = _base_field(CENTRE + t[None, :, None] * d[:, None, :])
    inside = field < 0.0
    last = len(t) - 1 - np.argmax(inside[:, ::-1], axis=1)
    lo, hi = t[last], t[np.minimum(last + 1, len(t) - 1)]
    for _ in range(26):
        mid = 0.5 * (lo + hi)
        out = _base_field(CENTRE + mid[:, None] * d) >= 0.0
        hi = np.where(out, mid, hi)
        lo = np.where(out, lo, mid)
    r: Array = 0.5 * (lo + hi)
    # The neck ends in a flat cut.
    down = d[:, 1] < -1e-6
    cut = (NECK_CUT_Y - CENTRE[1]) / np.where(down, d[:, 1], -1.0)
    return np.where(down, np.minimum(r, cut), r)


#: Nostril openings: the centre of each on the nose's underside (the right one; the
#: left one mirrors it), half-length front to back and half-width (mm), and depth.
NOSTRIL_CENTRE = (-7.0, -46.0, 11.0)
NOSTRIL_HALF_LENGTH = 5.5
NOSTRIL_HALF_WIDTH = 2.8
NOSTRIL_DEPTH = 8.0


def _nostrils(d: Array) -> Array:
    """Depth (mm, inward along d) of the two nostril pits, in directions d (n, 3)."""
    theta = np.arccos(np.clip(d[:, 1], -1.0, 1.0))
    phi = np.arctan2(d[:, 0], d[:, 2])
    out = np.zeros(len(d))
    for sx in (-1.0, 1.0):
        c = np.array(NOSTRIL_CENTRE) * [sx, 1.0, 1.0] - CENTRE
        # Angular half-extents: the pit's size over its distance from the centre; front
        # to back it lies along the underside, which the rays from the centre cross at
        # about 64° (sine 0.9).
        dist = float(np.linalg.norm(c))
        horiz = float(np.hypot(c[0], c[2]))
        t0, p0 = np.arccos(c[1] / dist), np.arctan2(c[0], c[2])
        rho2 = ((phi - p0) * horiz / NOSTRIL_HALF_WIDTH) ** 2 + (
            (theta - t0) * dist / (0.9 * NOSTRIL_HALF_LENGTH)
        ) ** 2
        out += NOSTRIL_DEPTH * np.clip(1.0 - rho2, 0.0, None)
    return out


def _smoothstep(t: Array) -> Array:
    t = np.clip(t, 0.0, 1.0)
    out: Array = t * t * (3.0 - 2.0 * t)
    return out


def _smooth_max(a: Array, b: Array, k: float) -> Array:
    """Polynomial smooth maximum of a and b, with a fillet of width k."""
    return -_smooth_min(-a, -b, k)


class _Curve:
    """A smooth function of one variable through knots: linear between them, then
    smoothed with a Gaussian of ``sigma`` (mm) on a 0.1 mm table, so it has no kinks."""

    def __init__(self, knots: tuple[tuple[float, float], ...], sigma: float) -> None:
        kx, ky = np.array(sorted(knots), dtype=np.float64).T
        self.x = np.arange(kx.min() - 4 * sigma, kx.max() + 4 * sigma + 0.05, 0.1)
        raw = np.interp(self.x, kx, ky)
        half = int(np.ceil(4 * sigma / 0.1))
        kernel = np.exp(-0.5 * (np.arange(-half, half + 1) * 0.1 / sigma) ** 2)
        padded = np.concatenate([np.full(half, raw[0]), raw, np.full(half, raw[-1])])
        self.y = np.convolve(padded, kernel / kernel.sum(), mode="valid")

    def __call__(self, t: Array) -> Array:
        out: Array = np.interp(t, self.x, self.y)
        return out


# Heights (mm, forward of the base surface) along the midline, from the glabella to the
# chin, and the half-widths of the features carrying them. Farkas (1994) soft-tissue
# profile: glabella about 10 mm and nasion about 6.5 mm in front of the corneal plane,
# the nasion 10 mm above the pupils (n–prn 48 mm), the nose tip 22 mm forward at 38 mm
# below the pupils, columella down to the subnasale, the upper lip's vermilion 8 mm
# (ls–sto) and the lower lip's 9 mm (sto–li), the labiomental fold 19 mm below the
# stomion and the pogonion 32 mm below it (sto–gn 48 mm).
_DORSUM = _Curve(
    (
        (18.0, 0.0),
        (12.0, 0.2),
        (6.0, 1.5),
        (-2.0, 5.2),
        (-12.0, 8.8),
        (-22.0, 12.6),
        (-30.0, 16.0),
        (-35.0, 18.2),
        (-39.0, 18.8),
        (-43.0, 16.0),
        (-47.0, 7.5),
        (-50.0, 2.6),
        (-54.0, 1.5),
        (-58.0, 0.0),
    ),
    sigma=1.6,
)
#: Half-width (Gaussian sigma, mm) of the nose: broad at the root, narrow on the
#: dorsum, widest at the tip lobule, narrow again at the columella.
_NOSE_WIDTH = _Curve(
    ((16.0, 8.0), (6.0, 6.5), (-14.0, 5.6), (-30.0, 6.6), (-38.0, 7.4), (-46.0, 5.0), (-54.0, 7.0)),
    sigma=2.5,
)
#: The mouth line (y, mm) at the midline and its droop toward the corners.
MOUTH_Y = -71.0
_UPPER_LIP = _Curve(  # by height above the mouth line
    (
        (0.0, 4.4),
        (1.5, 7.0),
        (4.0, 8.6),
        (6.5, 8.9),
        (8.5, 8.2),
        (11.5, 5.4),
        (15.0, 3.8),
        (19.0, 3.6),
        (24.0, 0.0),
    ),
    sigma=0.9,
)
_LOWER_LIP = _Curve(  # by depth below the mouth line
    (
        (0.0, 4.6),
        (2.0, 5.6),
        (4.5, 6.8),
        (7.5, 7.4),
        (10.5, 5.6),
        (14.0, 2.0),
        (18.0, 0.4),
        (24.0, 0.0),
    ),
    sigma=1.0,
)


def _face_heights(x: Array, y: Array) -> Array:
    """How far (mm, along +Z) the face's features stand in front of the base surface at
    (x, y)."""
    ax = np.abs(x)
    dz = np.zeros(len(x))
    # Brow ridge over both eyes, strongest above the inner third of the orbit, and the
    # glabella between them; the forehead above them is left to the cranium.
    dz += 2.6 * _gauss(ax, y, 22.0, 24.0, 13.0, 5.0) + 3.4 * _gauss(x, y, 0.0, 22.5, 7.5, 5.0)
    dz += 1.2 * _gauss(ax, y, 40.0, 18.0, 9.0, 5.0)  # the lateral orbital rim
    # Orbits: the hollow the eyeballs sit in, deepest under the brow (the upper lid's
    # sulcus) and at the inner corner, shallow toward the cheek.
    dz -= 4.2 * _gauss(ax, y, 30.0, 5.0, 11.0, 7.5)
    dz -= 1.5 * _gauss(ax, y, 19.0, 4.0, 4.0, 5.0)
    # Cheekbones (the malar eminences) below and outside the orbits, the hollow of the
    # cheek below them, and the infraorbital rim.
    dz += 4.5 * _gauss(ax, y, 44.0, -20.0, 11.0, 8.5)
    dz += 1.6 * _gauss(ax, y, 30.0, -14.0, 10.0, 4.0)
    dz -= 1.4 * _gauss(ax, y, 46.0, -50.0, 10.0, 10.0)
    # The nose: a ridge from the root down to the tip and the columella, the tip's two
    # domes, the alae round the nostrils, the alar grooves around them.
    width = _NOSE_WIDTH(y)
    dz += _DORSUM(y) * np.exp(-0.5 * (x / width) ** 2)
    dz += 1.0 * _gauss(ax, y, 4.5, -37.5, 3.5, 3.5)
    dz += 6.5 * _gauss(ax, y, 13.5, -42.0, 4.6, 4.0)
    dz -= 1.3 * _gauss(ax, y, 19.5, -41.0, 1.8, 4.5)
    # The lips, along the mouth line (slightly lower at the corners): the upper lip from
    # the subnasale (philtrum) to its vermilion, the lower lip and the labiomental fold,
    # both narrowing to the mouth corners, which sink into the cheeks.
    line = MOUTH_Y - 1.2 * (x / 25.0) ** 2
    above, below = y - line, line - y
    lip_w = np.exp(-0.5 * (ax / 15.5) ** 2.6)
    # Both lips start from the same height at the line, so the relief is continuous.
    zero = np.zeros(1)
    lips = 4.5 + np.where(
        above >= 0.0, _UPPER_LIP(above) - _UPPER_LIP(zero), _LOWER_LIP(below) - _LOWER_LIP(zero)
    )
    dz += lips * lip_w
    # The lip line: a narrow groove between the vermilions, its lower flank gentler (the
    # rays from the centre reach the lower lip from above).
    dz -= 1.2 * np.exp(-0.5 * (above / np.where(above > 0, 0.7, 2.0)) ** 2) * lip_w
    # The philtrum: a shallow groove between two ridges, from the columella to the lip.
    ph = _smoothstep((above - 8.0) / 2.0) * _smoothstep((20.0 - above) / 3.0)
    dz += ph * (0.6 * np.exp(-0.5 * ((ax - 5.0) / 1.6) ** 2) - 0.4 * np.exp(-0.5 * (x / 2.0) ** 2))
    dz -= 1.6 * _gauss(ax, y, 26.5, MOUTH_Y - 1.5, 3.0, 3.5)
    # The chin: the soft tissue over the mental protuberance, below the fold.
    dz += 4.0 * _gauss(x, y, 0.0, -102.0, 13.0, 6.5)
    dz -= 2.4 * _gauss(x, y, 0.0, -89.5, 14.0, 3.5)  # the labiomental fold
    return dz


def _features(p: Array, d: Array) -> Array:
    """Sculpted relief (mm, along d) at base surface points p (n, 3).

    The face's relief is designed as heights in front of the base surface at the point
    where the relief puts the skin (not at the base point: the rays slant down over the
    lower face, and a relief read at the base point would slide down with them), found
    by bisection along the ray; the ears stand out sideways.
    """
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    ax = np.abs(x)
    front = _smoothstep((d[:, 2] - 0.1) / 0.55)
    along = front / np.maximum(d[:, 2], 0.35)
    # Solve relief = along * heights(p + relief d) by bisection: the left side minus
    # the right grows with the relief wherever the face is seen from the centre.
    relief = np.zeros(len(p))
    face = front > 0.0
    pf, df, af = p[face], d[face], along[face]
    lo, hi = np.full(len(pf), -25.0), np.full(len(pf), 75.0)
    for _ in range(28):
        mid = 0.5 * (lo + hi)
        q = pf + mid[:, None] * df
        above = mid > af * _face_heights(q[:, 0], q[:, 1])
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    relief[face] = 0.5 * (lo + hi)
    relief -= _nostrils(d)
    # Ears: a shell whose outer face stands at the ears' lateral position (68 mm at the
    # lobe, 72 mm at the top), blended into the head at its outline. The helix is a rim
    # 2.5 mm proud along the upper and back edge (not over the lobe); inside it the
    # scapha and the bowl are set back, deepest (9 mm) in the concha in front of the
    # antihelix, above the lobe and behind the tragus.
    side = np.clip((np.abs(d[:, 0]) - 0.35) / 0.3, 0.0, 1.0)
    ez, ey = z - (-86.0), y - (-22.0)
    rho = np.sqrt((ez / 16.0) ** 2 + (ey / 32.0) ** 2)
    helix = 2.5 * np.exp(-0.5 * ((rho - 0.86) / 0.07) ** 2) * _smoothstep((ey + 12.0) / 10.0)
    outer = 68.0 + (y + 52.0) * (4.0 / 60.0) + helix
    bowl = 5.0 * np.exp(-0.5 * (((ez - 1.0) / 8.0) ** 2 + ((ey + 3.0) / 14.0) ** 2))
    bowl += 4.0 * np.exp(-0.5 * (((ez - 4.0) / 4.0) ** 2 + ((ey + 7.0) / 6.0) ** 2))
    reach = np.maximum(outer - bowl - ax, 0.0) / np.maximum(np.abs(d[:, 0]), 0.2)
    blend = np.clip((1.15 - rho) / 0.3, 0.0, 1.0) ** 2 * (
        3 - 2 * np.clip((1.15 - rho) / 0.3, 0.0, 1.0)
    )
    relief += side * blend * reach
    return relief


#: Eyeball radius (mm); the front of each eyeball is the anthropometric pupil point.
EYE_RADIUS = 12.0
#: The eyelids: skin this thick (mm) over the eyeball, and the skin in the eye opening
#: this far behind it (the eyeball shows there).
LID_THICKNESS = 1.2
POCKET_DEPTH = 1.6
#: Width (mm) of the lid margin, where the skin passes from the lid into the opening.
LID_MARGIN = 0.8
#: The palpebral fissure of each eye (mm, lateral distance from the midline and height):
#: inner canthus (en–en 33 mm) and outer canthus (ex–ex 92 mm), the outer about 2 mm
#: higher (a canthal tilt of 4°), after Farkas (1994). The opening stands 13 mm high at
#: the pupil, a little more than the mean 10–11 mm (ps–pi), so the whole iris (11.7 mm
#: across) shows with the eyes open.
CANTHUS_INNER = (16.5, -0.8)
CANTHUS_OUTER = (46.0, 1.2)
FISSURE_UP = 6.6
FISSURE_DOWN = 6.6


def eye_centre(side: str) -> Array:
    """Centre (mm) of an eyeball (``"right"`` or ``"left"``): the pupil point is its front."""
    pupil = np.array(MEAN_HEAD_MM[f"{side}_pupil"], dtype=np.float64)
    out: Array = pupil - [0.0, 0.0, EYE_RADIUS]
    return out


def fissure(lateral: Array) -> tuple[Array, Array]:
    """Heights (mm) of the upper and lower lid margins of an open eye, at lateral distances
    from the midline; both equal the canthal line outside the opening."""
    (x0, y0), (x1, y1) = CANTHUS_INNER, CANTHUS_OUTER
    s = (lateral - 0.5 * (x0 + x1)) / (0.5 * (x1 - x0))
    line = y0 + (lateral - x0) * (y1 - y0) / (x1 - x0)
    bump = np.clip(1.0 - s * s, 0.0, None) ** 0.6
    # The upper lid's highest point is a little toward the nose, the lower lid's lowest a
    # little toward the temple.
    upper: Array = line + FISSURE_UP * bump * (1.0 - 0.1 * s)
    lower: Array = line - FISSURE_DOWN * bump * (1.0 + 0.1 * s)
    return upper, lower


def _ray_sphere(d: Array, centre: Array, radius: float) -> tuple[Array, NDArray[np.bool_]]:
    """Distance from CENTRE along unit directions d to where each ray leaves a sphere,
    and whether it meets the sphere at all."""
    o = CENTRE - centre
    b = d @ o
    disc = b * b - (float(o @ o) - radius * radius)
    hit = disc > 0.0
    t: Array = -b + np.sqrt(np.maximum(disc, 0.0))
    return t, hit


def _eyelids(r: Array, d: Array, closure: tuple[float, float]) -> Array:
    """The radius r along d with the eyes' lids and openings: over each eyeball the skin
    is at least a lid's thickness in front of it, except in the opening between the lid
    margins, where it lies behind the eyeball. ``closure`` (right, left) in [0, 1] brings
    each upper margin down to the lower one: at 1 the lid covers the whole eye."""
    for side, sx, amount in (("right", -1.0, closure[0]), ("left", 1.0, closure[1])):
        centre = eye_centre(side)
        q = CENTRE + r[:, None] * d
        # The face around the eye (not the back of the head behind it).
        near = (
            (np.abs(q[:, 0] - centre[0]) < 24.0)
            & (np.abs(q[:, 1] - centre[1]) < 20.0)
            & (q[:, 2] > centre[2] - 30.0)
        )
        if not near.any():
            continue
        qn, dn, rn = q[near], d[near], r[near]
        upper, lower = fissure(sx * qn[:, 0])
        upper = upper + float(amount) * (lower - upper)
        opening = (1.0 - _smoothstep((qn[:, 1] - upper) / LID_MARGIN + 1.0)) * (
            1.0 - _smoothstep((lower - qn[:, 1]) / LID_MARGIN + 1.0)
        )
        t_lid, hit_lid = _ray_sphere(dn, centre, EYE_RADIUS + LID_THICKNESS)
        lid = _smooth_max(rn, np.where(hit_lid, t_lid, rn - 10.0), 2.0)
        t_eye, hit_eye = _ray_sphere(dn, centre, EYE_RADIUS)
        # In the corners of the opening, beyond the eyeball, the skin dips 4 mm.
        pocket = _smooth_max(np.where(hit_eye, t_eye - POCKET_DEPTH, rn - 10.0), rn - 4.0, 1.5)
        r = r.copy()
        r[near] = lid + opening * (pocket - lid)
    return r


def _landmark_targets() -> tuple[list[str], Array]:
    names = list(MEAN_HEAD_MM)
    return names, np.array([MEAN_HEAD_MM[n] for n in names], dtype=np.float64)


def _direction(p: Array) -> Array:
    v = p - CENTRE
    out: Array = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return out


def _correction_basis(d: Array, anchors: Array) -> Array:
    """(n, k) smooth bumps on the sphere of directions, centred at the anchors'."""
    cos = np.clip(d @ anchors.T, -1.0, 1.0)
    out: Array = np.exp(-(1.0 - cos) / (2.0 * 0.045**2))
    return out


class HeadShape:
    """The radius function, with a correction that puts the landmarks on the surface."""

    def __init__(self) -> None:
        names, targets = _landmark_targets()
        self.landmark_names = names
        self.landmark_targets = targets
        # The pupils are on the eyeballs, which stand proud of the skin: the skin there
        # is left where the socket puts it, a little behind.
        keep = [i for i, n in enumerate(names) if not n.endswith("_pupil")]
        # The profile points (the subnasale) are held the same way.
        targets = np.concatenate([targets[keep], np.array(list(PROFILE_MM.values()))])
        self.anchor_dirs = _direction(targets)
        target_r = np.linalg.norm(targets - CENTRE, axis=1)
        # Solve the bump amplitudes so that r(anchor) hits every landmark's radius; the
        # bumps overlap a little, so it is a small linear system.
        basis = _correction_basis(self.anchor_dirs, self.anchor_dirs)
        self.amplitudes = np.zeros(len(targets))
        self.amplitudes = np.linalg.solve(basis, target_r - self._uncorrected(self.anchor_dirs))

    def _uncorrected(self, d: Array) -> Array:
        r = _base_radius(d)
        p = CENTRE + r[:, None] * d
        return r + _features(p, d)

    def radius(self, d: Array, *, closure: tuple[float, float] = (0.0, 0.0)) -> Array:
        """Radius (mm) along unit directions d (n, 3); ``closure`` (right, left) closes
        the eyelids, 0 open, 1 shut."""
        r = self._uncorrected(d) + _correction_basis(d, self.anchor_dirs) @ self.amplitudes
        return _eyelids(r, d, closure)

    def points(self, d: Array, *, closure: tuple[float, float] = (0.0, 0.0)) -> Array:
        """Surface points (mm) along unit directions d (n, 3)."""
        out: Array = CENTRE + self.radius(d, closure=closure)[:, None] * d
        return out
