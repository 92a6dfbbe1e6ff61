"""Expressions on a face: control-node displacements and the morph targets they make.

Each basis shape is a sum of movers (:mod:`.library`) evaluated at the model's control
nodes in the face's frame (:mod:`.fields`); the eyes turn about their centres and the
mouth parts (lower teeth, cavity, tongue) take the movers that name them. The skin
follows the moved control mesh through its attachment in the native rig
(``facesdk-rig``'s ``Morpher`` through ``_core.MorphBuilder``: §2.4's ``Q' = P' + n' d``,
each shape's target made on the native threads while the next shape is evaluated here),
which also recomputes its normals. A recipe is the weighted sum of its shapes' targets,
as a viewer blending them shows it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _core
from .._arrays import require
from ..errors import ExpressionError
from ..head.mesh import vertex_normals
from ..landmarks import LANDMARK_INDEX
from .fields import FaceFrame, kept, smooth_weight
from .library import Gaze, Library, Lid, Move, Oppose, Push, Rotate, Shape, default_library

__all__ = ["SMOOTHING", "MorphSet", "morph_set", "shuts"]

Array = NDArray[np.float64]
F32 = NDArray[np.float32]

#: Passes and strength of the smoothing of each target over the skin (see
#: ``facesdk_rig::Smoothing``): enough to spread the slope changes along control edges
#: over a few skin triangles.
SMOOTHING = (20, 0.5)
#: A lid turns fully within this far (mm) of its eyeball's surface, and fades out over
#: this much farther (toward the brow and the cheek).
LID_FULL_MM, LID_FADE_MM = 1.5, 16.0
#: How far from the mouth line (mm) the lips give way where a shape presses them into
#: each other.
CONTACT_BAND_MM = 6.0
#: Normal changes with every component under this are none (0.6 degrees).
NORMAL_STILL = 0.01
#: Inside the eye opening (behind the eyeball), the part of the opening's height
#: nearest a lid turns with it: fully above ``hi``, not at all below ``lo``.
OPENING_LO, OPENING_HI = 0.15, 0.55
#: The lids meet this far beyond the first skin column at an eye's corner that has no
#: skin behind the eyeball, as a fraction of the azimuth step to the column before it.
CORNER_BEYOND = 0.5
#: Beyond the eye corners the lids' turn fades out over this many degrees of azimuth.
CORNER_FADE_DEG = 30.0
#: A shape whose lids of one eye close at least this fraction of its opening together
#: shuts that eye (see :func:`shuts`).
SHUT_CLOSURE = 0.95


@dataclass(frozen=True)
class Untangling:
    """How a shut eye's lids are kept from folding the skin at its corners (see
    :meth:`_Context._untangled` and ``facesdk_rig::untangle_lids``).

    At the corners the opening narrows to nothing within a few millimetres, faster
    than the control mesh is fine, so the lids' turn alone folds 23-46 control
    triangles an eye over on the test faces. The turn is changed there as little as it
    must be, and the skin may stand off the eyeball a little, so that no triangle's
    normal turns past ``turn_deg`` or its area (along its first normal) shrinks below
    ``min_area`` of its own.

    Attributes
    ----------
    turn_deg, min_area : float
        The bounds each triangle keeps.
    stiffness : float
        The weight of a triangle's shortfall (squared, as a fraction of its area)
        against a node's change (squared degrees).
    lift_cost : float
        The cost of a squared millimetre of standing off, against a squared degree.
    max_lift_mm : float
        The farthest a node stands off for it.
    iterations : int
        L-BFGS iterations.
    risk_deg : float
        Only the triangles the lids' own turn turns past this, and ``rings`` rings of
        nodes around them, take part; the rest keep the lids' turn.
    rings : int
    rim_deg, rim_weight : float
        The lids' rims (the skin off the eyeball within ``rim_deg`` of elevation of a
        margin) change ``rim_weight`` times as dearly, so the margins still meet.
    hidden_mm : float
        Skin this far and more inside the eyeball's sphere is hidden (the eyeball's
        mesh lies a little inside its sphere, so skin just inside it still shows): its
        triangles may fold.
    """

    turn_deg: float = 75.0
    min_area: float = 0.05
    stiffness: float = 1e5
    lift_cost: float = 25.0
    max_lift_mm: float = 1.5
    iterations: int = 300
    risk_deg: float = 60.0
    rings: int = 2
    rim_deg: float = 8.0
    rim_weight: float = 1000.0
    hidden_mm: float = 0.1


UNTANGLING = Untangling()


def shuts(shape: Shape, eye: str) -> bool:
    """Whether ``shape`` shuts ``eye``: its lids of that eye close together by at
    least ``SHUT_CLOSURE`` of the opening.

    The two kinds move the skin between the lids' margins differently. A shape that
    shuts the eye must bring the margins together exactly: the skin there follows the
    nearer lid, and the skin the lids carry is left out of the target's smoothing,
    which would pull the margins apart. A shape that narrows or widens the opening
    spreads the change evenly over the skin between the margins, so no point overtakes
    the one beside it, and the target is smoothed like any other; pressing the slivers
    of skin at the eye's corners into a step as the shutting kind does folded them over
    (the squints, eyeWide, eyeLookDown and cheekSquint, up to 17 triangles a face)."""
    closing = sum(max(m.close, 0.0) for m in shape.movers if isinstance(m, Lid) and m.eye == eye)
    return closing >= SHUT_CLOSURE


@dataclass(frozen=True, eq=False)
class MorphSet:
    """Morph targets of one model, by name.

    Attributes
    ----------
    names : tuple of str
    skin : (T, L, 3) float32, skin_normals : (T, L, 3) float32
        Displacement and normal change of every skin vertex.
    parts : dict of str to ((T, n, 3) float32, (T, n, 3) float32)
        The same for each eye and mouth part (``right_sclera`` … ``mouth_tongue``).
    control : (T, K, 3) float32
        The control-node displacements that made them.
    """

    names: tuple[str, ...]
    skin: F32
    skin_normals: F32
    parts: dict[str, tuple[F32, F32]]
    control: F32

    def index(self, name: str) -> int:
        """Position of a target."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ExpressionError(f"{name!r}: not among these targets") from None


def _rotation(axis: Array, degrees: float) -> Array:
    """The rotation matrix about a unit axis (right-handed)."""
    a = math.radians(degrees)
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    out: Array = np.eye(3) + math.sin(a) * k + (1.0 - math.cos(a)) * (k @ k)
    return out


def _rotate_each(rel: Array, cross: Array, along: Array, degrees: Array) -> Array:
    """Displacement of each point ``rel`` (n, 3) turned about its own unit axis k (n, 3)
    by its own angle (n,) (Rodrigues' formula, vectorized), given k × rel (``cross``)
    and (k · rel) k (``along``), which do not depend on the angle."""
    t = np.radians(degrees)[:, None]
    cos = np.cos(t)
    turned = rel * cos + cross * np.sin(t) + along * (1.0 - cos)
    out: Array = np.where(np.abs(degrees)[:, None] > 1e-9, turned - rel, 0.0)
    return out


def _leaving(outside: Array, inside: Array, centre: Array, radius: float) -> Array:
    """The point on the skin edge from ``outside`` to ``inside`` (an eye's lid margin
    vertex and its neighbour behind the eyeball) where it meets the eyeball's surface
    (centre and radius in model units); ``outside`` itself if the edge does not reach
    the surface."""
    d_out = float(np.linalg.norm(outside - centre)) - radius
    d_in = float(np.linalg.norm(inside - centre)) - radius
    t = d_out / (d_out - d_in) if d_out > d_in else 0.0
    out: Array = outside + min(max(t, 0.0), 1.0) * (inside - outside)
    return out


def _by_azimuth(az: Array, el: Array) -> tuple[Array, Array]:
    """A margin's samples in the order of their azimuths."""
    order = np.argsort(az, kind="stable")
    return az[order], el[order]


def _ending(
    margin: tuple[Array, Array], az: float, el: float, toward: float
) -> tuple[Array, Array]:
    """A margin's samples (azimuth-sorted) up to a corner at (``az``, ``el``) on its
    ``toward`` side (-1: smaller azimuths), the corner included."""
    a, e = margin
    keep = (a - az) * toward < 0
    return _by_azimuth(np.append(a[keep], az), np.append(e[keep], el))


@dataclass(frozen=True)
class _LidProfile:
    """One eye's opening, as the lids' margins' elevation (degrees, from the eyeball's
    centre in the face's frame) by azimuth."""

    centre: Array
    radius_mm: float
    upper: tuple[Array, Array]
    lower: tuple[Array, Array]

    def at(self, azimuth: Array) -> tuple[Array, Array, Array]:
        """The margins' elevations at each azimuth, and 1 between the corners fading
        to 0 beyond them."""
        bu = np.interp(azimuth, *self.upper)
        bl = np.minimum(np.interp(azimuth, *self.lower), bu)
        first = min(self.upper[0][0], self.lower[0][0])
        last = max(self.upper[0][-1], self.lower[0][-1])
        beyond = np.maximum(np.maximum(first - azimuth, azimuth - last), 0.0)
        fade = smooth_weight(beyond / CORNER_FADE_DEG)
        return bu, bl, fade


@dataclass(frozen=True)
class _LidGeometry:
    """Points near one eye (``near``: their indices) as its lids' fields need them: from
    the eye's centre (``rel``, model units; ``rho``, mm), the parts of ``rel`` across
    and along the axis its meridian turns about (``cross``, ``along``: see
    :func:`_rotate_each`), the opening and corner fade at their azimuths, where they lie
    against the margins (``m``: 0 at the lower margin, 1 at the upper; ``margin_deg``:
    how far in elevation from the nearer one), their reach
    weight, and where they lie across the eye (``across``: −1 at the inner corner, 1 at
    the outer, held beyond them)."""

    near: NDArray[np.int64]
    rel: Array
    cross: Array
    along: Array
    rho: Array
    opening: Array
    fade: Array
    band: NDArray[np.bool_]
    beyond_upper: NDArray[np.bool_]
    beyond_lower: NDArray[np.bool_]
    on_ball: NDArray[np.bool_]
    margin_deg: Array
    m: Array
    reach: Array
    across: Array


#: Mouth parts on one side of the mouth line whatever their position: the upper teeth
#: with the skull, the lower teeth and the tongue with the jaw.
_PART_SIDE = {"mouth_teeth_upper": 1, "mouth_teeth_lower": -1, "mouth_tongue": -1}


def _frozen(values: Any) -> Array:
    """A read-only float64 copy (the frame keeps derived coordinates of such arrays)."""
    out = np.array(values, np.float64)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class _ContactBand:
    order: NDArray[np.int64]
    xs: Array
    x: Array
    fade: Array
    side: Array


class _Context:
    """What every expression evaluated on one model shares."""

    def __init__(self, model: Any, library: Library) -> None:
        self.model = model
        self.library = library
        self.frame = FaceFrame(model, library.anchors)
        self.control = _frozen(model.control_vertices)
        att = model.attachment
        self.forced = np.zeros(len(self.control), np.int8)
        welds = np.asarray(att.control_welds, np.int64).reshape(-1, 2)
        self.forced[welds[:, 0]] = 1
        self.forced[welds[:, 1]] = -1
        #: (n, 2) control nodes at the same place on the mouth's cut: (upper, lower).
        self.welds = welds
        self.parts = {n: _frozen(m.vertices) for n, m in model.mouth.items()}
        self.part_forced = {
            n: np.full(len(v), _PART_SIDE.get(n, 0), np.int8) for n, v in self.parts.items()
        }
        self.eyes = {n: np.asarray(m.vertices, np.float64) for n, m in model.eyes.items()}
        self._shapes: dict[str, tuple[Array, dict[str, Array]]] = {}
        self._pending: dict[tuple[str, str], Future[tuple[Array, Array]]] = {}
        self._lid_points: dict[tuple[str, int], tuple[Array, _LidGeometry | None]] = {}

    @cached_property
    def control_normals(self) -> Array:
        out: Array = _core.control_normals(
            require(self.control, np.float32), require(self.model.control_faces, np.uint32)
        ).astype(np.float64)
        return out

    def lid_profile(self, side: str) -> _LidProfile:
        if side not in self._lids:
            self._lids[side] = self._make_lid_profile(side)
        return self._lids[side]

    @cached_property
    def _lids(self) -> dict[str, _LidProfile]:
        return {}

    def _make_lid_profile(self, side: str) -> _LidProfile:
        """The opening of one eye as this face has it: in every skin column across the
        eye (``eye_grid_*``, the head's grid around it), the run of skin behind the
        eyeball around the eye's height, bounded by the last lid vertex above it and the
        first below, and the margins where the skin between those and the run meets the
        eyeball; the columns just beyond the run's ends are the corners, where the lids
        meet."""
        centre, radius = self.frame.eye(side)
        parts = self.model.parts
        flat = np.asarray(parts.get(f"eye_grid_{side}", []), np.int64)
        n_rows = int(np.asarray(parts.get(f"eye_grid_{side}_rows", [0]))[0])
        if n_rows < 3 or flat.size % n_rows or flat.size < 3 * n_rows:
            raise ExpressionError(f"model: no skin grid around the {side} eye")
        columns = flat.reshape(-1, n_rows)
        g = np.asarray(self.model.geometry.vertices, np.float64)
        r_mm = radius / self.frame.unit
        runs: dict[int, tuple[int, int]] = {}
        for k, col in enumerate(columns):
            local = self.frame.local(g[col], centre)
            inside = (np.linalg.norm(local, axis=1) < r_mm - 0.05) & (local[:, 2] > -0.1 * r_mm)
            if not inside.any():
                continue
            hits = np.flatnonzero(inside)
            start = int(hits[np.argmin(np.abs(local[hits, 1]))])
            top = bottom = start
            while top > 0 and inside[top - 1]:
                top -= 1
            while bottom < n_rows - 1 and inside[bottom + 1]:
                bottom += 1
            runs[k] = (max(top - 1, 0), min(bottom + 1, n_rows - 1))
        if len(runs) < 2:
            raise ExpressionError(f"model: the {side} eye has no opening between its lids")
        # Each margin where it leaves the eyeball: in each column, the point on the skin
        # edge from the margin vertex to its neighbour in the run that lies on the
        # eyeball's surface. A lid point turns along its own meridian, so the margins
        # must be known by azimuth where the lids meet: a skin column is not a meridian
        # of the eyeball, and at an eye's corner its last step onto the eyeball may run
        # across the meridians by 10 degrees and more (a margin vertex's own azimuth
        # there would put the margin where the lid is not, and the lids would meet short
        # of it). Turned by the opening there, the points where the skin leaves the
        # eyeball meet on it; the rims beyond them close over it.
        up: list[Array] = []
        down: list[Array] = []
        corner = []
        ordered = sorted(runs)
        for wanted in (ordered[0] - 1, *ordered, ordered[-1] + 1):
            k = min(max(wanted, 0), len(columns) - 1)
            corner.append(k not in runs)
            col = g[columns[k]]
            if k in runs:
                top, bottom = runs[k]
                up.append(_leaving(col[top], col[top + 1], centre, radius))
                down.append(_leaving(col[bottom], col[bottom - 1], centre, radius))
            else:
                # A corner: no skin behind the eyeball, but the rows straddling the
                # eye's height may still leave some eyeball between them; they meet.
                local = self.frame.local(col, centre)
                j = int(np.argmin(np.abs(local[:, 1])))
                top, bottom = (j, j + 1) if local[j, 1] >= 0 else (j - 1, j)
                up.append(col[max(top, 0)])
                down.append(col[min(bottom, n_rows - 1)])
        az_u, el_u, _ = self._spherical(np.array(up), centre)
        az_d, el_d, _ = self._spherical(np.array(down), centre)
        upper = _by_azimuth(az_u[1:-1], el_u[1:-1])
        lower = _by_azimuth(az_d[1:-1], el_d[1:-1])
        middle = float(np.median(np.concatenate([upper[0], lower[0]])))
        for i, toward in ((0, -1.0), (len(up) - 1, 1.0)):
            # A corner (where the grid has a column beyond the opening; else the margins
            # end at the last column's vertices, still apart): both margins end where
            # the lids meet there, and a margin vertex of a neighbouring column that
            # lies beyond it in azimuth is left out, or the lid would open past its
            # corner and shear the skin there as it closes.
            at_az = 0.5 * (az_u[i] + az_d[i])
            if corner[i] and (at_az - middle) * toward > 0:
                # The corner column's skin lies on the eyeball or just in front of it, and
                # the lids meet beyond it (half a column's step here): it follows them a
                # little, or the skin between it and the turning lids, which can only
                # move along their meridians, would leave a sliver of eyeball at the
                # corner (1 mm tall on a real face).
                j = i - int(toward)
                step = abs(at_az - 0.5 * (az_u[j] + az_d[j]))
                at_az += toward * CORNER_BEYOND * step
                at_el = 0.5 * (el_u[i] + el_d[i])
                upper = _ending(upper, at_az, at_el, toward)
                lower = _ending(lower, at_az, at_el, toward)
        return _LidProfile(centre, r_mm, upper, lower)

    def _spherical(self, points: Array, centre: Array) -> tuple[Array, Array, Array]:
        """Azimuth (toward +x), elevation (toward +y), both in degrees, and distance (mm)
        of points from an eye's centre, in the face's frame."""
        local = self.frame.local(points, centre)
        az = np.degrees(np.arctan2(local[:, 0], local[:, 2]))
        el = np.degrees(np.arctan2(local[:, 1], np.hypot(local[:, 0], local[:, 2])))
        return az, el, np.linalg.norm(local, axis=1)

    # ---------------------------------------------------------------- movers

    def _lid_geometry(self, eye: str, points: Array) -> _LidGeometry | None:
        """Where ``points`` lie around one eye, as every lid of that eye needs it (kept
        per eye and read-only point set: an eye's lids share it)."""
        return kept(self._lid_points, (eye, id(points)), points, lambda: self._lid_at(eye, points))

    def _lid_at(self, eye: str, points: Array) -> _LidGeometry | None:
        prof = self.lid_profile(eye)
        # Only points within the lid's reach of the eye move: the rest is zero.
        rho_all = np.linalg.norm(points - prof.centre, axis=1) / self.frame.unit
        near = np.flatnonzero(rho_all < prof.radius_mm + LID_FULL_MM + LID_FADE_MM)
        geo = None
        if near.size:
            sub = points[near]
            az, el, rho = self._spherical(sub, prof.centre)
            bu, bl, fade = prof.at(az)
            opening = np.maximum(bu - bl, 0.0)
            # Azimuth grows toward +x, the person's left: the right eye's outer corner
            # is its first, the left eye's its last.
            first = min(prof.upper[0][0], prof.lower[0][0])
            last = max(prof.upper[0][-1], prof.lower[0][-1])
            toward = -1.0 if eye == "right" else 1.0
            across = np.clip(
                toward * (az - 0.5 * (first + last)) / max(0.5 * (last - first), 1e-9), -1, 1
            )
            a = np.radians(az)
            rel = sub - prof.centre
            # Each point turns along its own meridian of the eyeball: about the
            # horizontal axis perpendicular to its azimuth.
            axes = np.stack([np.cos(a), np.zeros_like(a), -np.sin(a)], axis=1) @ self.frame.axes
            geo = _LidGeometry(
                near=near,
                rel=rel,
                cross=np.cross(axes, rel),
                along=np.sum(axes * rel, axis=1, keepdims=True) * axes,
                rho=rho,
                opening=opening,
                fade=fade,
                band=(el > bl) & (el < bu),  # between the margins' elevations
                beyond_upper=el >= bu,
                beyond_lower=el <= bl,
                on_ball=rho < prof.radius_mm,
                margin_deg=np.minimum(np.abs(el - bu), np.abs(el - bl)),
                m=np.where(opening > 0, (el - bl) / np.maximum(opening, 1e-9), 0.0),
                # The lid's own skin, on the eyeball, turns fully; skin farther out
                # (toward the brow, the temple, the cheek) less and less, stretching
                # as a lid does.
                reach=smooth_weight((rho - prof.radius_mm - LID_FULL_MM) / LID_FADE_MM),
                across=across,
            )
        return geo

    def _lid_field(self, lid: Lid, points: Array, shut: bool, tilt: float = 0.0) -> Array:
        """Displacement of points by a lid's turn about its eyeball's centre (see
        :meth:`_lid_angles`)."""
        geo = self._lid_geometry(lid.eye, points)
        if geo is None:
            return np.zeros_like(points)
        return self._lid_turn(geo, self._lid_angles(lid, geo, shut, tilt), len(points))

    def _lid_angles(self, lid: Lid, geo: _LidGeometry, shut: bool, tilt: float = 0.0) -> Array:
        """How far (degrees, positive: down) a lid turns each of ``geo``'s points about
        its eyeball's centre, as part of a shape that shuts the eye or not (see
        :func:`shuts`; :meth:`_lid_turn` turns them); with ``tilt`` (only
        where the eye is not shut), the lid closes by ``lid.close + tilt`` at the outer
        corner and ``lid.close − tilt`` at the inner, linearly between."""
        reach, on_ball, m = geo.reach, geo.on_ball, geo.m
        upper = lid.which == "upper"
        beyond = geo.beyond_upper if upper else geo.beyond_lower
        sign = 1.0 if upper else -1.0
        # How near this lid's margin a point between the margins is (0 at the other's).
        near = np.clip(m if upper else 1.0 - m, 0.0, 1.0)
        if shut:
            # Between the margins, in a shape that shuts the eye: the skin on the
            # eyeball (the hidden skin that joins the lids) by how near this lid's
            # margin it is; the upper lid's rim off the eyeball likewise, times its
            # reach, so that a margin vertex turns with its lid whichever side of the
            # margin's sampled curve it falls and the rim reaches the lower margin whole
            # when the lid shuts. The lower lid's rim off the eyeball (at the corners)
            # in proportion to how near its margin it is: rising, it then never pushes
            # that skin over the skin above it. Opening wider, the lid rises off the
            # eyeball and the skin behind it stays.
            side = 1.0 - smooth_weight((near - OPENING_LO) / (OPENING_HI - OPENING_LO))
            off = (side if upper else near) * reach
            in_band = np.where(on_ball, 0.0 if lid.close < 0 else side, off)
        else:
            # Narrowing or widening: each lid carries the skin between the margins, on
            # the eyeball and off it, in proportion to its nearness, so the opening's
            # skin keeps its order.
            in_band = np.where(on_ball, near, near * reach)
        w = np.where(geo.band, in_band, np.where(beyond, reach, 0.0)) * geo.fade
        close = lid.close + (tilt * geo.across if tilt and not shut else 0.0)
        out: Array = sign * close * geo.opening * w
        return out

    def _lid_turn(
        self, geo: _LidGeometry, angles: Array, n: int, extra_mm: Array | float = 0.0
    ) -> Array:
        """Displacement of ``n`` points, of which ``geo.near`` turn by ``angles``
        (degrees; positive: down) along their meridians of the eyeball."""
        out = np.zeros((n, 3))
        rho, on_ball = geo.rho, geo.on_ball
        # Each point turns along its own meridian of the eyeball, so its elevation
        # changes by exactly the angle, at the eye's corners as in its middle.
        rel = geo.rel
        turn = _rotate_each(rel, geo.cross, geo.along, angles)
        # A morph target is a straight line from neutral to its end, so at weight 1/2 a
        # lid turned by θ about the eyeball's centre would pass 1 − cos(θ/2) of its
        # radius inside it (a millimetre for a blink), and the eye would show through
        # the closing lid. The lid's end therefore stands out from the eyeball by
        # 2ρ(1 − cos(θ/2)), which keeps the chord at about its radius all the way, as a
        # closed lid stands out over the cornea (2-3 mm in front of the sclera's
        # sphere, which this eyeball does not have). Hidden skin stays behind.
        half = np.radians(np.abs(angles)) / 2.0
        lift_mm = np.where(on_ball, 0.0, 2.0 * rho * (1.0 - np.cos(half))) + extra_mm
        moved = rel + turn
        outward = moved / np.maximum(np.linalg.norm(moved, axis=1, keepdims=True), 1e-12)
        out[geo.near] = turn + outward * (lift_mm * self.frame.unit)[:, None]
        return out

    def _untangled(self, eye: str, geo: _LidGeometry, angles: Array) -> tuple[Array, Array]:
        """The turns ``angles`` (degrees) of the control nodes ``geo.near`` of a shut
        eye, changed as little as they must be so that no control triangle near it
        folds (see :class:`Untangling`), and how much farther off the eyeball each node
        then stands (mm)."""
        u = UNTANGLING
        n = len(geo.near)
        prof = self.lid_profile(eye)
        local = np.full(len(self.control), -1, np.int64)
        local[geo.near] = np.arange(n)
        faces = local[np.asarray(self.model.control_faces, np.int64)]
        faces = faces[(faces >= 0).all(axis=1)]
        hidden = geo.rho < prof.radius_mm - u.hidden_mm
        faces = faces[~hidden[faces].all(axis=1)]
        unit = self.frame.unit
        rel = geo.rel / unit
        start = np.asarray(angles, np.float64)
        # The triangles the lids' own turn brings near turning over, and a few rings of
        # nodes around them, make the problem.
        moved = rel + _rotate_each(geo.rel, geo.cross, geo.along, start) / unit

        def normals(p: Array) -> Array:
            out: Array = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
            return out

        n0, n1 = normals(rel), normals(moved)
        cos = np.sum(n0 * n1, axis=1) / np.maximum(
            np.linalg.norm(n0, axis=1) * np.linalg.norm(n1, axis=1), 1e-30
        )
        free = np.zeros(n, bool)
        free[faces[cos < math.cos(math.radians(u.risk_deg))].ravel()] = True
        if not free.any():
            return start, np.zeros(n)
        for _ in range(u.rings):
            free[faces[free[faces].any(axis=1)].ravel()] = True
        touched = free[faces].any(axis=1)
        sub = np.unique(faces[touched])
        # In an order that does not depend on the side (the eye's own frame, mirrored
        # for the right eye), so that mirror-image eyes make the same problem.
        key = np.round(
            self.frame.local(self.control[geo.near][sub], prof.centre)
            * [1.0 if eye == "left" else -1.0, 1.0, 1.0],
            4,
        )
        sub = sub[np.lexsort((key[:, 0], key[:, 1], key[:, 2]))]
        at_sub = np.full(n, -1, np.int64)
        at_sub[sub] = np.arange(len(sub))
        tri = at_sub[faces[touched]]
        first = np.argmin(tri, axis=1)
        tri = np.stack([tri[np.arange(len(tri)), (first + k) % 3] for k in range(3)], axis=1)
        by = np.sort(tri, axis=1)
        tri = tri[np.lexsort((by[:, 2], by[:, 1], by[:, 0]))]
        # The lids' rims change dearly, so the margins still meet.
        rim = ~geo.on_ball & ~geo.band & (geo.margin_deg < u.rim_deg)
        weights = np.where(free, np.where(rim, u.rim_weight, 1.0), 0.0)
        turns, lifts, _, _ = _core.untangle_lids(
            np.ascontiguousarray(rel[sub]),
            np.ascontiguousarray(geo.cross[sub] / unit),
            np.ascontiguousarray(geo.along[sub] / unit),
            np.ascontiguousarray(geo.on_ball[sub]),
            np.ascontiguousarray(tri, np.uint32),
            np.ascontiguousarray(start[sub]),
            np.ascontiguousarray(weights[sub]),
            min_area=u.min_area,
            min_cos=math.cos(math.radians(u.turn_deg)),
            stiffness=u.stiffness,
            lift_cost=u.lift_cost,
            max_lift=u.max_lift_mm,
            iterations=u.iterations,
        )
        out = start.copy()
        out[sub] = turns
        lifted = np.zeros(n)
        lifted[sub] = lifts
        return out, lifted

    def _gaze(self, gaze: Gaze) -> dict[str, Array]:
        centre, _ = self.frame.eye(gaze.eye)
        x_axis, y_axis = self.frame.axes[0], self.frame.axes[1]
        rot = _rotation(y_axis, gaze.yaw) @ _rotation(x_axis, -gaze.pitch)
        out = {}
        for name, v in self.eyes.items():
            if name.startswith(f"{gaze.eye}_"):
                rel = v - centre
                out[name] = rel @ rot.T - rel
        return out

    def _field(
        self,
        mover: Move | Rotate | Push,
        points: Array,
        forced: NDArray[np.int8],
        normals: Array | None,
    ) -> Array:
        w = self.frame.weight(mover.region, points, forced)[:, None]
        if isinstance(mover, Move):
            out: Array = w * self.frame.vector(mover.vector)
            return out
        if isinstance(mover, Rotate):
            c = self.frame.point(mover.pivot)
            rot = _rotation(self.frame.direction(mover.axis), mover.degrees)
            rel = points - c
            out = w * (rel @ rot.T - rel)
            return out
        if normals is None:
            return np.zeros_like(points)
        out = w * normals * (mover.mm * self.frame.unit)
        return out

    def shape(self, shape: Shape) -> tuple[Array, dict[str, Array]]:
        """A shape's displacement of the control nodes (K, 3) and of the parts it moves."""
        if shape.name in self._shapes:
            return self._shapes[shape.name]
        control = np.zeros_like(self.control)
        parts: dict[str, Array] = {}
        for m in shape.movers:
            if isinstance(m, Lid):
                if not shuts(shape, m.eye):
                    control += self._lid_field(m, self.control, False)
            elif isinstance(m, Oppose):
                other, _ = self.shape(self.library.shapes[m.shape])
                control -= self.frame.weight(m.region, self.control, self.forced)[:, None] * other
            elif isinstance(m, Gaze):
                for name, d in self._gaze(m).items():
                    parts[name] = parts.get(name, 0.0) + d
            else:
                if getattr(m, "skin", True):
                    control += self._field(m, self.control, self.forced, self.control_normals)
                for name in getattr(m, "parts", ()):
                    if name in self.parts:
                        d = self._field(m, self.parts[name], self.part_forced[name], None)
                        parts[name] = parts.get(name, 0.0) + d
        for eye, (geo, angles) in self._shut_turns(shape).items():
            pending = self._pending.pop((shape.name, eye), None)
            turned, lifted = (
                pending.result() if pending is not None else self._untangled(eye, geo, angles)
            )
            control += self._lid_turn(geo, turned, len(self.control), lifted)
        if shape.contact:
            control = self._in_contact(control)
        self._shapes[shape.name] = (control, parts)
        return control, parts

    def _shut_turns(self, shape: Shape) -> dict[str, tuple[_LidGeometry, Array]]:
        """For each eye ``shape`` shuts, its control nodes' geometry and the turn
        (degrees) its lids give them together: the lids turn each node along the same
        meridian, so their turns add."""
        out: dict[str, tuple[_LidGeometry, Array]] = {}
        for m in shape.movers:
            if isinstance(m, Lid) and shuts(shape, m.eye):
                geo = self._lid_geometry(m.eye, self.control)
                if geo is not None:
                    angles = self._lid_angles(m, geo, True)
                    if m.eye in out:
                        angles = angles + out[m.eye][1]
                    out[m.eye] = (geo, angles)
        return out

    def untangle_ahead(self, shapes: Sequence[Shape], pool: Executor) -> None:
        """Start the untangling (:meth:`_untangled`) of the eyes ``shapes`` shut on
        ``pool``, so that it runs (natively, without the interpreter's lock) while
        other shapes are evaluated; :meth:`shape` takes the result."""
        for shape in shapes:
            if shape.name in self._shapes:
                continue
            for eye, (geo, angles) in self._shut_turns(shape).items():
                key = (shape.name, eye)
                if key not in self._pending:
                    self._pending[key] = pool.submit(self._untangled, eye, geo, angles)

    def _in_contact(self, control: Array) -> Array:
        """Where the shape would push one lip's edge through the other's (measured at
        the welded pairs of control nodes along the mouth's cut), both lips move by
        half the overlap instead, the upper up and the lower down, in a band that fades
        over ``CONTACT_BAND_MM`` from the mouth line: the lips press together and
        flatten. A smooth field, so the skin's smoothing keeps it."""
        welds = self.welds
        if not len(welds):
            return control
        frame = self.frame
        up = frame.axes[1]
        gap = (control[welds[:, 0]] - control[welds[:, 1]]) @ up / frame.unit  # mm
        if not (gap < 0).any():
            return control
        band = self._contact_band
        overlap = np.maximum(-gap[band.order], 0.0)
        amount = np.interp(band.x, band.xs, overlap) * band.fade
        if not amount.any():
            return control
        out: Array = control + (0.5 * amount * band.side * frame.unit)[:, None] * up
        return out

    @cached_property
    def _contact_band(self) -> _ContactBand:
        """What :meth:`_in_contact` needs of the neutral face: the cut's welded nodes
        in order along the mouth, and each control node's place along the mouth line,
        its fade away from the line and beyond the corners, and its side."""
        frame = self.frame
        welds = self.welds
        origin = frame.landmarks[LANDMARK_INDEX["lip_center"]]
        at = frame.local(self.control[welds[:, 0]], origin)
        order = np.argsort(at[:, 0])
        xs = at[order, 0]
        local = frame.local(self.control, origin)
        line_y = np.interp(local[:, 0], xs, at[order, 1])
        beyond = np.maximum(np.maximum(xs[0] - local[:, 0], local[:, 0] - xs[-1]), 0.0)
        fade = smooth_weight(beyond / CONTACT_BAND_MM) * smooth_weight(
            np.abs(local[:, 1] - line_y) / CONTACT_BAND_MM
        )
        lower = frame.below_mouth(self.control, self.forced)
        side = 1.0 - 2.0 * lower  # +1 above the line (and the upper cut), -1 below
        return _ContactBand(order, xs, local[:, 0], fade, side)

    def target(self, weights: Mapping[str, float]) -> tuple[Array, dict[str, Array]]:
        """The displacement of a weighted sum of shapes."""
        control = np.zeros_like(self.control)
        parts: dict[str, Array] = {}
        for name, w in weights.items():
            if name not in self.library.shapes:
                raise ExpressionError(f"{name!r}: no such shape")
            c, p = self.shape(self.library.shapes[name])
            control += w * c
            for k, d in p.items():
                parts[k] = parts.get(k, 0.0) + w * d
        return control, parts


def _lip_pairs(model: Any) -> NDArray[np.uint32]:
    """(n, 2) the skin's twin vertices along the mouth's cut: (upper lip, lower lip)."""
    parts = model.parts
    pairs = np.stack(
        [
            np.asarray(parts.get("mouth_upper", []), np.int64),
            np.asarray(parts.get("mouth_lower", []), np.int64),
        ],
        axis=-1,
    ).reshape(-1, 2)
    return require(pairs, np.uint32)


def _skin_welds(model: Any) -> tuple[NDArray[np.uint32], NDArray[np.uint32]]:
    """(normal welds, smoothing welds): the UV seam and the mouth's cut share normals
    (the closed mouth shades as one surface); only the seam is one surface for
    smoothing."""
    seam = np.asarray(getattr(model, "seam", np.zeros((0, 2))), np.int64).reshape(-1, 2)
    parts = model.parts
    slit = np.stack(
        [
            np.asarray(parts.get("mouth_upper", []), np.int64),
            np.asarray(parts.get("mouth_lower", []), np.int64),
        ],
        axis=-1,
    ).reshape(-1, 2)
    return require(np.concatenate([seam, slit]), np.uint32), require(seam, np.uint32)


def morph_set(
    model: Any,
    names: Sequence[str] | None = None,
    *,
    library: Library | None = None,
    smoothing: tuple[int, float] = SMOOTHING,
) -> MorphSet:
    """The morph targets ``names`` (default: every shape and recipe of the library) of
    ``model``: for each, the displacement and normal change of the skin and of every
    eye and mouth part.

    Raises
    ------
    ExpressionError
        An unknown name, or a model without the landmarks, eyes, eyelids or mouth cut
        the definitions refer to.
    """
    lib = library or default_library()
    wanted = tuple(lib.target_names() if names is None else names)
    recipes = {name: lib.weights_of(name) for name in wanted}
    # The basis shapes the targets need, each deformed once; a recipe is the weighted
    # sum of its shapes' targets, as a viewer blending them would show it.
    basis = list(dict.fromkeys(s for w in recipes.values() for s, x in w.items() if x))
    # The shapes that shut an eye come last: their lids are untangled on another thread
    # while the others are evaluated.
    shutting = [n for n in basis if any(shuts(lib.shapes[n], eye) for eye in ("right", "left"))]
    basis = [n for n in basis if n not in shutting] + shutting
    ctx = _Context(model, lib)
    with ThreadPoolExecutor(max_workers=1) as pool:
        ctx.untangle_ahead([lib.shapes[n] for n in shutting], pool)
        return _morph_set(model, ctx, lib, wanted, recipes, basis, smoothing)


def _morph_set(
    model: Any,
    ctx: _Context,
    lib: Library,
    wanted: tuple[str, ...],
    recipes: dict[str, dict[str, float]],
    basis: list[str],
    smoothing: tuple[int, float],
) -> MorphSet:
    att = model.attachment
    normal_welds, smooth_welds = _skin_welds(model)
    builder = _core.MorphBuilder(
        att.triangle.view(np.uint32),
        att.weights,
        att.distance,
        require(ctx.control, np.float32),
        att.control_faces,
        att.control_welds,
        require(model.geometry.faces, np.uint32),
        normal_welds,
        smooth_welds,
        iterations=int(smoothing[0]),
        strength=float(smoothing[1]),
        contacts=_lip_pairs(model),
        up=[float(x) for x in ctx.frame.axes[1]],
    )
    # Smoothing leaves out the skin hidden behind the eyeballs, which joins the lids and
    # which a shut eye's lids fold away, and, in the shapes that shut an eye, the skin
    # its lids carry: their turn over the eyeball is smooth already, and the margins
    # must meet. A shape that narrows or widens an eye smooths all the skin around it,
    # the hidden skin too: its lids spread their change evenly over it, and smoothing
    # the skin it joins without it would tear the two apart where they meet, at the
    # lids' margins (a fold or two at the corners on most faces).
    skin = np.asarray(model.geometry.vertices, np.float64)
    near_eye: dict[str, NDArray[np.bool_]] = {}
    hidden_in: dict[str, NDArray[np.bool_]] = {}
    for side in ("right", "left"):
        centre, radius = ctx.frame.eye(side)
        rho = np.linalg.norm(skin - centre, axis=1)
        hidden_in[side] = rho < radius
        near_eye[side] = rho < radius + (LID_FULL_MM + LID_FADE_MM) * ctx.frame.unit
    # Each shape's skin target starts on the native threads as soon as its control
    # displacement is known, while the next shape is evaluated here.
    shapes = []
    for name in basis:
        shape = lib.shapes[name]
        c, moves = ctx.shape(shape)
        eyes = {m.eye for m in shape.movers if isinstance(m, Lid)}
        skip = np.zeros(len(skin), bool)
        for side in ("right", "left"):
            if side not in eyes:
                skip |= hidden_in[side]
            elif shuts(shape, side):
                skip |= hidden_in[side] | near_eye[side]
        c32 = require(c, np.float32)
        builder.add(c32, skip, shape.contact)
        shapes.append((c32, moves))
    control = (
        np.stack([c for c, _ in shapes])
        if shapes
        else np.zeros((0, *ctx.control.shape), np.float32)
    )
    # Each target as weights of the basis rows (a shape is its own row): the native
    # rig sums the skin's, here the control nodes' and the parts'.
    rows = [[(basis.index(k), x) for k, x in recipes[name].items() if x] for name in wanted]
    mix = np.zeros((len(wanted), len(basis)), np.float32)
    for t, terms in enumerate(rows):
        for k, x in terms:
            mix[t, k] += np.float32(x)
    n_skin = len(skin)
    if basis:
        # The skin's sums are made natively as soon as the last target is, while the
        # parts' targets are made here.
        builder.seal(mix)
    parts_basis: dict[str, tuple[F32, F32]] = {}
    for name, mesh in {**model.eyes, **model.mouth}.items():
        rest = np.asarray(mesh.vertices, np.float64)
        faces = np.asarray(mesh.faces, np.int64)
        rest_n = np.asarray(mesh.normals, np.float64)
        pos = np.zeros((len(basis), len(rest), 3), np.float32)
        nrm = np.zeros_like(pos)
        for t, (_, moves) in enumerate(shapes):
            d = moves.get(name)
            if d is None or not np.any(d):
                continue
            pos[t] = d
            dn = vertex_normals(rest + d, faces, np.zeros((0, 2), np.int64)) - rest_n
            # Changes under 0.6 degrees are none, as on the skin (facesdk-rig).
            small = np.all(np.abs(dn) < NORMAL_STILL, axis=1)
            nrm[t] = np.where(small[:, None], 0.0, dn)
        parts_basis[name] = (pos, nrm)

    if basis:
        out = builder.finish()
        skin_pos, skin_nrm = out.positions, out.normals
    else:
        skin_pos = np.zeros((len(wanted), n_skin, 3), np.float32)
        skin_nrm = np.zeros_like(skin_pos)
    # The control nodes' and every part's recipes mixed natively (a BLAS product
    # would leave its threads spinning beside the native rig's).
    mixed = iter(
        _core.mix_rows([control, *(x for pair in parts_basis.values() for x in pair)], mix)
    )
    control_out = next(mixed)
    parts = {k: (next(mixed), next(mixed)) for k in parts_basis}
    return MorphSet(wanted, skin_pos, skin_nrm, parts, control_out)
