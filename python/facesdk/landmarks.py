"""The 14 feature points of the paper (Erdem, §2) and the five photo directions.

Names use the person's own sides: ``right_pupil`` is the person's right eye, which
appears on the left of a front photo. The order below is the order of every array
facesdk returns with one row per landmark.
"""

from __future__ import annotations

import difflib
from typing import Final

__all__ = ["LANDMARKS", "LANDMARK_INDEX", "VIEWS", "closest_name"]

LANDMARKS: Final[tuple[str, ...]] = (
    "right_pupil",
    "left_pupil",
    "right_eyebrow_inner",
    "left_eyebrow_inner",
    "right_nose_corner",
    "left_nose_corner",
    "nose_tip",
    "right_ear_top",
    "right_ear_bottom",
    "left_ear_top",
    "left_ear_bottom",
    "right_lip_corner",
    "left_lip_corner",
    "lip_center",
)

LANDMARK_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(LANDMARKS)}

#: The five photo directions of the paper, plus ``extra`` for any further photo.
VIEWS: Final[tuple[str, ...]] = ("front", "forehead", "chin", "right", "left", "extra")


def closest_name(name: str, choices: tuple[str, ...] | list[str]) -> str | None:
    """The valid name closest to a misspelt one, or None when nothing is close."""
    match = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.5)
    return match[0] if match else None
