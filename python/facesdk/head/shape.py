"""The shape of the generic head: a star-shaped surface around a point inside the skull.

Every surface point is ``CENTRE + r(d) d`` for a unit direction d. The radius r is a
smooth union of a few ellipsoids (cranium, face, jaw, neck) plus sculpted features
(brow ridge, eye sockets, nose, cheekbones, lips, chin, ears), then corrected so the
surface passes through the 14 anthropometric landmarks of
:mod:`facesdk.anthropometry` and its subnasale (``PROFILE_MM``: upper lip height sn–sto
21 mm, nasal tip protrusion sn–prn 20 mm).

The nose's underside rises from the subnasale to the tip (the dorsum fades out over
the 18 mm below the tip instead of ending in a step), and carries two nostril pits 8 mm
deep: centred 7 mm either side of the midline, between the columella and the alae
(al–al 35 mm), 5.2 mm wide and 11 mm long from just behind the tip to the alar base.
The pits are hollows of r itself, so the surface stays star-shaped. Being star-shaped,
the surface is closed, free of self-intersections and parametrized by the direction,
which also gives its UV layout.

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
)
_BLEND = 12.0  # exponent of the smooth maximum
NECK_CUT_Y = -175.0  # the neck stub ends in a flat cut here


def _ray_ellipsoid(d: Array, centre: tuple[float, ...], axes: tuple[float, ...]) -> Array:
    """Distance from CENTRE along unit directions d (n, 3) to an ellipsoid's surface."""
    a = np.asarray(axes)
    o = (CENTRE - np.asarray(centre)) / a
    v = d / a
    qa = np.sum(v * v, axis=1)
    qb = 2.0 * (v @ o)
    qc = float(o @ o) - 1.0
    disc = np.maximum(qb * qb - 4 * qa * qc, 0.0)
    t: Array = (-qb + np.sqrt(disc)) / (2 * qa)
    return np.maximum(t, 1e-3)


def _gauss(x: Array, y: Array, cx: float, cy: float, sx: float, sy: float) -> Array:
    out: Array = np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))
    return out


def _base_radius(d: Array) -> Array:
    radii = np.stack([_ray_ellipsoid(d, c, a) for c, a in _ELLIPSOIDS])
    r: Array = np.sum(radii**_BLEND, axis=0) ** (1.0 / _BLEND)
    # The neck ends in a flat cut.
    down = d[:, 1] < -1e-6
    cut = (NECK_CUT_Y - CENTRE[1]) / np.where(down, d[:, 1], -1.0)
    return np.where(down, np.minimum(r, cut), r)


#: Nostril openings: the centre of each on the nose's underside (the right one; the
#: left one mirrors it), half-length front to back and half-width (mm), and depth.
NOSTRIL_CENTRE = (-7.0, -46.0, 11.0)
NOSTRIL_HALF_LENGTH = 5.5
NOSTRIL_HALF_WIDTH = 2.6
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


def _features(p: Array, d: Array) -> Array:
    """Sculpted relief (mm, along d) at base surface points p (n, 3)."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    front = np.clip((d[:, 2] - 0.15) / 0.5, 0.0, 1.0) ** 1.5
    ax = np.abs(x)
    relief = np.zeros(len(p))
    # Brow ridge over both eyes, and the glabella between them.
    relief += 2.0 * _gauss(ax, y, 24.0, 24.0, 16.0, 5.5) + 1.0 * _gauss(x, y, 0.0, 22.0, 9.0, 7.0)
    # Eye sockets: deep under the brow, shallow toward the cheeks.
    relief -= 1.2 * _gauss(ax, y, 31.5, 2.0, 13.0, 8.5)
    # Nose: dorsum from the nasion down to the tip, the tip, the alae.
    t = np.clip((14.0 - y) / 46.0, 0.0, 1.0)  # 0 at the nasion, 1 at the tip
    # Below the tip the dorsum fades smoothly, so the columella is a sloping underside
    # that the sampling resolves (and the nostrils can open in), not a step.
    under = np.clip((-32.0 - y) / 18.0, 0.0, 1.0)
    dorsum = (3.0 + 14.0 * t**1.3) * np.exp(-0.5 * (x / (5.5 + 4.0 * t)) ** 2)
    relief += dorsum * (y < 16.0) * 0.5 * (1.0 + np.cos(np.pi * under))
    relief += 4.0 * _gauss(x, y, 0.0, -37.0, 7.0, 5.0)
    relief += 2.5 * _gauss(ax, y, 16.0, -43.0, 5.0, 4.5)
    # Columella and philtrum down to the upper lip.
    relief += 6.0 * _gauss(x, y, 0.0, -50.0, 6.0, 5.0)
    # Lips, with the lip line between them, and the mouth corners.
    relief += 7.0 * _gauss(x, y, 0.0, -64.0, 20.0, 4.5) + 7.0 * _gauss(x, y, 0.0, -78.0, 18.0, 5.0)
    relief -= 2.5 * _gauss(x, y, 0.0, -71.0, 22.0, 2.0)
    relief -= 2.0 * _gauss(ax, y, 26.0, -71.0, 4.0, 4.0)
    # Labiomental fold and chin.
    relief -= 2.5 * _gauss(x, y, 0.0, -88.0, 16.0, 5.0)
    relief += 6.0 * _gauss(x, y, 0.0, -101.0, 15.0, 8.0)
    # Cheekbones.
    relief += 5.0 * _gauss(ax, y, 45.0, -22.0, 12.0, 10.0)
    relief *= front
    relief -= _nostrils(d)
    # Ears: a shell whose outer face stands at the ears' lateral position (68 mm at the
    # lobe, 72 mm at the top, set back 7 mm in the bowl), blended into the head at its
    # outline.
    side = np.clip((np.abs(d[:, 0]) - 0.35) / 0.3, 0.0, 1.0)
    ez, ey = z - (-86.0), y - (-22.0)
    rho = np.sqrt((ez / 16.0) ** 2 + (ey / 32.0) ** 2)
    outer = 68.0 + (y + 52.0) * (4.0 / 60.0)
    bowl = 7.0 * np.exp(-0.5 * (((ez - 3.0) / 6.5) ** 2 + ((ey + 5.0) / 11.0) ** 2))
    reach = np.maximum(outer - bowl - ax, 0.0) / np.maximum(np.abs(d[:, 0]), 0.2)
    blend = np.clip((1.15 - rho) / 0.3, 0.0, 1.0) ** 2 * (
        3 - 2 * np.clip((1.15 - rho) / 0.3, 0.0, 1.0)
    )
    relief += side * blend * reach
    return relief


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

    def radius(self, d: Array) -> Array:
        """Radius (mm) along unit directions d (n, 3)."""
        out: Array = self._uncorrected(d) + _correction_basis(d, self.anchor_dirs) @ self.amplitudes
        return out

    def points(self, d: Array) -> Array:
        """Surface points (mm) along unit directions d (n, 3)."""
        out: Array = CENTRE + self.radius(d)[:, None] * d
        return out
