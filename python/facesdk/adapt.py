"""Adaptation of the generic head to a person (Erdem, §2.2 and §2.4).

:func:`global_adaptation` is §2.2: from the ear tops r1, r2, the inner eyebrow ends f1,
f2 and the lip centre b of both heads it rotates the generic head so that V aligns with
v (and U's plane with u's), scales it along the person's axes by ‖u‖/‖U‖, ‖v‖/‖V‖ and
the depth ratio, and moves it so that the eyebrow mid-points coincide.

The depth factor prints in the paper as (‖w‖² − ‖v‖²)^½ / ‖W‖, which is imaginary for
human proportions (‖w‖ < ‖v‖); facesdk reads it as the ratio of the depth extents: the
component of w orthogonal to the u–v plane over the same component of W.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from .errors import AdaptationError
from .landmarks import LANDMARK_INDEX, LANDMARKS

__all__ = ["GlobalFit", "global_adaptation"]

Array = NDArray[np.float64]
_FIVE = ("right_ear_top", "left_ear_top", "right_eyebrow_inner", "left_eyebrow_inner", "lip_center")


@dataclass(frozen=True)
class GlobalFit:
    """``X' = linear @ (X − source_anchor) + target_anchor`` (§2.2).

    Attributes
    ----------
    linear : (3, 3) float64
        Rotation and per-axis scale together.
    rotation : (3, 3) float64
        The rotation alone (V onto v, U's plane onto u's).
    scale : (3,) float64
        ‖u‖/‖U‖, ‖v‖/‖V‖ and the depth ratio, along the person's axes.
    source_anchor, target_anchor : (3,) float64
        The eyebrow mid-points of the generic head and of the person.
    """

    linear: Array
    rotation: Array
    scale: Array
    source_anchor: Array
    target_anchor: Array

    def apply(self, points: ArrayLike) -> Array:
        """Map (n, 3) points of the generic head."""
        p = np.asarray(points, dtype=np.float64)
        out: Array = (p - self.source_anchor) @ self.linear.T + self.target_anchor
        return out


def _five(points: ArrayLike | Mapping[str, ArrayLike], name: str) -> Array:
    if isinstance(points, Mapping):
        missing = [n for n in _FIVE if n not in points]
        if missing:
            raise AdaptationError(f"{name}: missing {', '.join(missing)}")
        arr = np.array([np.asarray(points[n], dtype=np.float64) for n in _FIVE])
    else:
        full = np.asarray(points, dtype=np.float64)
        if full.shape != (len(LANDMARKS), 3):
            raise AdaptationError(
                f"{name}: expected the 14 landmarks as shape (14, 3), got {full.shape}"
            )
        arr = full[[LANDMARK_INDEX[n] for n in _FIVE]]
    if arr.shape != (5, 3) or not np.isfinite(arr).all():
        raise AdaptationError(f"{name}: the five points must be finite 3-vectors")
    return np.ascontiguousarray(arr)


def global_adaptation(
    generic: ArrayLike | Mapping[str, ArrayLike], person: ArrayLike | Mapping[str, ArrayLike]
) -> GlobalFit:
    """The §2.2 transform taking the generic head's feature points to the person's.

    Parameters
    ----------
    generic, person
        (14, 3) arrays in :data:`facesdk.LANDMARKS` order, or mappings from landmark
        name to point (only the ear tops, inner eyebrow ends and lip centre are used).

    Raises
    ------
    AdaptationError
        When either set of points is degenerate (coincident, aligned, or flat).
    """
    try:
        linear, src, dst, scale, rotation = _core.global_fit(
            _five(generic, "generic"), _five(person, "person")
        )
    except _core.RigInputError as exc:
        raise AdaptationError(str(exc)) from None
    return GlobalFit(
        linear=linear, rotation=rotation, scale=scale, source_anchor=src, target_anchor=dst
    )
