"""Mean adult positions of the 14 feature points, from published craniofacial norms.

The figures follow Farkas, *Anthropometry of the Head and Face* (2nd ed., Raven Press,
1994) and Farkas, Katic & Forrest, "International anthropometric study of facial
morphology in various ethnic groups/races" (J. Craniofac. Surg. 16(4), 2005), rounded
to the millimetre and averaged over sexes:

- inter-pupillary distance 63 mm; inner eyebrow ends about 12 mm from the midline and
  22 mm above the pupils;
- nose width (al–al) 35 mm, nose tip (prn) 38 mm below the pupils and 22 mm in front of
  them, alar base 44 mm below the pupils;
- mouth width (ch–ch) 50 mm, stomion 71 mm below the pupils;
- ear length (sa–sba) 60 mm, ears set about 145 mm apart and 85 mm behind the pupils;
- upper lip height (sn–sto) 21 mm and nasal tip protrusion (sn–prn) 20 mm, which put
  the subnasale 50 mm below the pupils and 16 mm behind the nose tip
  (:data:`PROFILE_MM`);
- for the generic head's shape (:mod:`facesdk.head.shape`): eye fissures from the inner
  canthi 33 mm apart (en–en) to the outer 92 mm apart (ex–ex), the outer about 2 mm
  higher; soft-tissue glabella about 10 mm and nasion about 6.5 mm in front of the
  corneas, the nasion 10 mm above the pupils; vermilion heights 8 mm (ls–sto) and
  9 mm (sto–li); the labiomental fold about 19 mm and the pogonion about 30 mm below
  the stomion (sto–gn 48 mm).

facesdk uses the mean head as a start for the factorization and, in the synthetic
subjects, as the centre of the per-person variation. It is not the generic head mesh.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from .landmarks import LANDMARKS

__all__ = ["MEAN_HEAD_MM", "PROFILE_MM", "mean_head_points"]

#: Head frame, millimetres: +X to the person's left, +Y up, +Z out of the face, origin
#: between the pupils.
MEAN_HEAD_MM: Final[dict[str, tuple[float, float, float]]] = {
    "right_pupil": (-31.5, 0.0, 0.0),
    "left_pupil": (31.5, 0.0, 0.0),
    "right_eyebrow_inner": (-12.0, 22.0, 7.0),
    "left_eyebrow_inner": (12.0, 22.0, 7.0),
    "right_nose_corner": (-17.5, -44.0, 2.0),
    "left_nose_corner": (17.5, -44.0, 2.0),
    "nose_tip": (0.0, -38.0, 22.0),
    "right_ear_top": (-72.0, 8.0, -88.0),
    "right_ear_bottom": (-68.0, -52.0, -82.0),
    "left_ear_top": (72.0, 8.0, -88.0),
    "left_ear_bottom": (68.0, -52.0, -82.0),
    "right_lip_corner": (-25.0, -72.0, -2.0),
    "left_lip_corner": (25.0, -72.0, -2.0),
    "lip_center": (0.0, -71.0, 8.0),
}


#: Points of the midline profile that are not among the 14 feature points, same frame
#: and units: the subnasale (sn), where the columella meets the upper lip.
PROFILE_MM: Final[dict[str, tuple[float, float, float]]] = {
    "subnasale": (0.0, -50.0, 6.0),
}


def mean_head_points() -> NDArray[np.float64]:
    """(14, 3) float64 mean feature points in metres, landmark order, centred."""
    pts = np.array([MEAN_HEAD_MM[n] for n in LANDMARKS]) / 1000.0
    out: NDArray[np.float64] = pts - pts.mean(axis=0)
    return out
