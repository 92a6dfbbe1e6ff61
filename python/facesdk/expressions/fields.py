"""Displacement fields of expressions, evaluated in a face's own frame (Erdem, §2.4).

An expression moves the control nodes (and the eye and mouth parts that ride on no
control mesh); the skin follows through the attachment. Every quantity of a definition
is in millimetres at an inter-pupillary distance of 63 mm, in the face's frame: +x the
person's left, +y up, +z out of the face. :class:`FaceFrame` turns them into metres
for one face: the axes from its landmarks (as the reconstruction's head frame), the
scale from its pupils, points from its landmarks, eyes and mouth line; so one
definition fits every face built from photos.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from .._mesh import fit_sphere
from ..errors import ExpressionError
from ..landmarks import LANDMARK_INDEX, LANDMARKS
from ..reconstruction import head_frame

__all__ = ["FaceFrame", "Point", "Region", "smooth_weight"]

Array = NDArray[np.float64]
T = TypeVar("T")
MM = 1e-3
#: The inter-pupillary distance the definitions are written for (mm).
REFERENCE_IPD_MM = 63.0
#: Half-width (mm) of the soft change from one side of the mouth line to the other at
#: the mouth corners; it widens away from them, so the cheeks stretch smoothly.
MOUTH_SIDE_WIDTH_MM = 1.5
MOUTH_SIDE_WIDENING = 0.6


def kept(cache: dict[Any, tuple[Any, T]], key: Any, points: Any, make: Callable[[], T]) -> T:
    """``make()`` for a point set, kept in ``cache`` under ``key`` while ``points`` is a
    read-only array (so it cannot change; ``key`` holds ``id(points)``, and the array
    kept beside the value makes sure a new array at the same address is not taken for
    it)."""
    hit = cache.get(key)
    if hit is not None and hit[0] is points:
        return hit[1]
    value = make()
    if isinstance(points, np.ndarray) and not points.flags.writeable:
        cache[key] = (points, value)
    return value


def smooth_weight(t: Array) -> Array:
    """1 at t ≤ 0, 0 at t ≥ 1, between them Wendland's C² bump (1 − t)⁴ (4t + 1): smooth
    enough that no crease shows where a region ends."""
    t = np.clip(t, 0.0, 1.0)
    out: Array = (1.0 - t) ** 4 * (4.0 * t + 1.0)
    return out


@dataclass(frozen=True)
class Point:
    """A point of the face: a landmark or anchor, or the mean of some, plus an offset
    (mm, frame axes)."""

    names: tuple[str, ...]
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Region:
    """Where a mover acts: an ellipsoid around ``centre`` with ``radii`` (mm, frame
    axes), weight 1 inside ``core`` (a fraction of the radii) and falling smoothly to 0
    at its surface; optionally only one side of the mouth line (``mouth`` is
    ``"upper"`` or ``"lower"``: the lips part along it)."""

    centre: Point
    radii: tuple[float, float, float]
    core: float = 0.0
    mouth: str | None = None


class FaceFrame:
    """One face's frame: where a definition's points are, and how long its millimetres.

    Parameters
    ----------
    model
        A :class:`~facesdk.FaceModel` (its landmarks, eyes, mouth cut and parts).
    anchors
        Named points of the definitions (``{name: Point}``), in terms of landmarks and
        of each other.
    """

    def __init__(self, model: Any, anchors: Mapping[str, Point]) -> None:
        marks = getattr(model, "landmarks", None)
        if not isinstance(marks, Mapping) or any(n not in marks for n in LANDMARKS):
            raise ExpressionError("model: the 14 landmarks are missing")
        self.landmarks = np.array([np.asarray(marks[n], np.float64) for n in LANDMARKS])
        if not np.isfinite(self.landmarks).all():
            raise ExpressionError("model: the landmarks are not finite")
        ipd = float(
            np.linalg.norm(
                self.landmarks[LANDMARK_INDEX["left_pupil"]]
                - self.landmarks[LANDMARK_INDEX["right_pupil"]]
            )
        )
        if not ipd > 0:
            raise ExpressionError("model: the pupils coincide")
        #: Metres per millimetre of a definition.
        self.unit = ipd / REFERENCE_IPD_MM
        #: (3, 3): rows are the frame's x, y, z axes in model coordinates.
        self.axes = head_frame(self.landmarks)
        self._model = model
        self._anchors = dict(anchors)
        self._resolved: dict[str, Array] = {}
        self._frames: dict[int, tuple[Array, Array]] = {}
        self._sorted: dict[int, tuple[Array, tuple[NDArray[np.intp], Array]]] = {}
        self._weights: dict[tuple[Region, int, int], tuple[Array, Any, Array]] = {}

    # ------------------------------------------------------------------ conversions

    def vector(self, mm: Sequence[float]) -> Array:
        """A displacement given in mm (frame axes) in model metres."""
        out: Array = self.unit * (np.asarray(mm, np.float64) @ self.axes)
        return out

    def direction(self, v: Sequence[float]) -> Array:
        """A unit direction given in frame axes, in model coordinates."""
        d = np.asarray(v, np.float64) @ self.axes
        n = float(np.linalg.norm(d))
        if not n > 0:
            raise ExpressionError(f"axis {list(v)}: must not be zero")
        out: Array = d / n
        return out

    def local(self, points: Array, origin: Array) -> Array:
        """Model points as mm in the frame, relative to ``origin``."""
        out: Array = self._in_frame(points) - self._origin_in_frame(origin)
        return out

    def _origin_in_frame(self, origin: Array) -> Array:
        out: Array = (np.asarray(origin, np.float64) @ self.axes.T) / self.unit
        return out

    def _in_frame(self, points: Array) -> Array:
        # The same few point sets (control nodes, each part's vertices) are asked for
        # by every mover: their frame coordinates are kept, keyed by the array itself.
        out: Array = kept(
            self._frames,
            id(points),
            points,
            lambda: (np.asarray(points, np.float64) @ self.axes.T) / self.unit,
        )
        return out

    def _slab(self, points: Array, framed: Array, low: float, high: float) -> NDArray[np.intp]:
        """Indices of the points whose frame x may lie in (low, high): a superset, from
        the points sorted by x (kept per read-only point set, as their coordinates)."""

        def by_x() -> tuple[NDArray[np.intp], Array]:
            order = np.argsort(framed[:, 0], kind="stable")
            return order, framed[order, 0]

        order, xs = kept(self._sorted, id(points), points, by_x)
        # A hair wider than the interval: the box test decides at its edges.
        pad = 1e-9 * max(1.0, abs(low), abs(high))
        lo, hi = np.searchsorted(xs, [low - pad, high + pad])
        out: NDArray[np.intp] = order[lo:hi]
        return out

    # ------------------------------------------------------------------ points

    def point(self, p: Point) -> Array:
        """A point in model coordinates."""
        at = np.mean([self._named(n, ()) for n in p.names], axis=0)
        out: Array = at + self.vector(p.offset)
        return out

    def _named(self, name: str, stack: tuple[str, ...]) -> Array:
        if name in LANDMARK_INDEX:
            out: Array = self.landmarks[LANDMARK_INDEX[name]]
            return out
        if name in ("left_eye_centre", "right_eye_centre"):
            return self.eye(name.split("_", maxsplit=1)[0])[0]
        if name in self._resolved:
            return self._resolved[name]
        if name not in self._anchors:
            raise ExpressionError(f"point {name!r}: not a landmark, eye centre or anchor")
        if name in stack:
            raise ExpressionError(f"anchor {name!r}: defined in terms of itself")
        p = self._anchors[name]
        at = np.mean([self._named(n, (*stack, name)) for n in p.names], axis=0)
        self._resolved[name] = at + self.vector(p.offset)
        return self._resolved[name]

    def eye(self, side: str) -> tuple[Array, float]:
        """Centre and radius of one eyeball (a sphere through its sclera)."""
        return self._eyes[side]

    @cached_property
    def _eyes(self) -> dict[str, tuple[Array, float]]:
        eyes = getattr(self._model, "eyes", {}) or {}
        out = {}
        for side in ("right", "left"):
            sclera = eyes.get(f"{side}_sclera")
            if sclera is None:
                raise ExpressionError(f"model: no {side}_sclera mesh")
            out[side] = fit_sphere(np.asarray(sclera.vertices, np.float64))
        return out

    # ------------------------------------------------------------------ the mouth line

    @cached_property
    def _mouth_line(self) -> tuple[Array, Array, Array]:
        """The line where the lips meet, as frame (x, y) mm samples relative to the lip
        centre landmark, sorted by x."""
        g = np.asarray(self._model.geometry.vertices, np.float64)
        upper = np.asarray(self._model.parts.get("mouth_upper", []), np.int64)
        origin = self.landmarks[LANDMARK_INDEX["lip_center"]]
        corners = self.local(
            self.landmarks[[LANDMARK_INDEX["right_lip_corner"], LANDMARK_INDEX["left_lip_corner"]]],
            origin,
        )
        pts = np.concatenate([self.local(g[upper], origin), corners]) if upper.size else corners
        order = np.argsort(pts[:, 0])
        return origin, pts[order, 0], pts[order, 1]

    def below_mouth(self, points: Array, forced: NDArray[np.int8] | None = None) -> Array:
        """How much each point belongs to the lower side of the mouth line (0 above, 1
        below, smooth in between; ``forced`` +1 / −1 marks points that are on the upper
        / lower side whatever their position: the two sides of the cut)."""
        origin, xs, ys = self._mouth_line
        local = self.local(points, origin)
        line_y = np.interp(local[:, 0], xs, ys)
        beyond = np.maximum(np.abs(local[:, 0]) - np.abs(xs[[0, -1]]).min(), 0.0)
        width = MOUTH_SIDE_WIDTH_MM + MOUTH_SIDE_WIDENING * beyond
        t = (line_y - local[:, 1]) / width
        out = smooth_weight(0.5 - 0.5 * t)
        if forced is not None:
            out = np.where(forced > 0, 0.0, np.where(forced < 0, 1.0, out))
        return out

    # ------------------------------------------------------------------ regions

    def weight(
        self, region: Region, points: Array, forced: NDArray[np.int8] | None = None
    ) -> Array:
        """The region's weight (n,) at model points (n, 3) (kept for read-only point
        sets: many shapes share a region, the jaw's, the lips')."""
        key = (region, id(points), id(forced))
        hit = self._weights.get(key)
        if hit is not None and hit[0] is points and hit[1] is forced:
            return hit[2]
        w = self._weight(region, points, forced)
        if isinstance(points, np.ndarray) and not points.flags.writeable:
            w.flags.writeable = False
            self._weights[key] = (points, forced, w)
        return w

    def _weight(self, region: Region, points: Array, forced: NDArray[np.int8] | None) -> Array:
        centre = self.point(region.centre)
        radii = np.asarray(region.radii, np.float64)
        # The ellipsoid's bounding box first: most points of a face are outside it.
        # Those within its extent along x (a slab of the points sorted by x) are the
        # only candidates; the box test is the same on them.
        framed = self._in_frame(points)
        offset = self._origin_in_frame(centre)
        candidates = self._slab(points, framed, offset[0] - radii[0], offset[0] + radii[0])
        local = framed[candidates] - offset
        a = np.abs(local)
        inside = (a[:, 0] < radii[0]) & (a[:, 1] < radii[1]) & (a[:, 2] < radii[2])
        idx, local = candidates[inside], local[inside]
        w = np.zeros(len(framed))
        if not idx.size:
            return w
        r = np.sqrt(np.sum((local / radii) ** 2, axis=1))
        core = region.core
        sub = smooth_weight((r - core) / max(1.0 - core, 1e-9))
        if region.mouth is not None:
            lower = self.below_mouth(
                np.asarray(points)[idx], None if forced is None else forced[idx]
            )
            sub = sub * (lower if region.mouth == "lower" else 1.0 - lower)
        w[idx] = sub
        return w
