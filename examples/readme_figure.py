"""Draw the README's figure from the built-in sample subject.

Five panels, one per photo, cropped to the face: the marks (green rings), their
reprojections from the reconstruction (blue dots) and lines joining the landmarks; a
sixth panel shows the reconstructed 3-D points from the front and from the side.

    .venv/bin/python examples/readme_figure.py docs/images/reconstruction.png
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

import facesdk
from facesdk.demo import run_demo

LINES = [
    ("right_pupil", "left_pupil"),
    ("right_eyebrow_inner", "left_eyebrow_inner"),
    ("right_nose_corner", "nose_tip"),
    ("nose_tip", "left_nose_corner"),
    ("right_lip_corner", "lip_center"),
    ("lip_center", "left_lip_corner"),
    ("right_ear_top", "right_ear_bottom"),
    ("left_ear_top", "left_ear_bottom"),
]
SIZE = 240


def _panel(points: dict[str, np.ndarray], marks: dict[str, np.ndarray], title: str) -> np.ndarray:
    panel = np.full((SIZE, SIZE, 3), 250, np.uint8)
    every = np.array(list(points.values()) + list(marks.values()))
    lo, hi = every.min(axis=0), every.max(axis=0)
    scale = 0.8 * SIZE / max(float(np.max(hi - lo)), 1e-9)
    centre = (lo + hi) / 2

    def px(p: np.ndarray) -> tuple[int, int]:
        q = (p - centre) * scale + SIZE / 2
        return round(float(q[0])), round(float(q[1]))

    for a, b in LINES:
        if a in points and b in points:
            cv2.line(panel, px(points[a]), px(points[b]), (200, 170, 120), 1, cv2.LINE_AA)
    for p in marks.values():
        cv2.circle(panel, px(p), 5, (60, 180, 60), 1, cv2.LINE_AA)
    for p in points.values():
        cv2.circle(panel, px(p), 2, (220, 110, 20), -1, cv2.LINE_AA)
    cv2.putText(panel, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (40, 40, 40), 1, cv2.LINE_AA)
    return panel


def figure(out: Path, *, seed: int = 7) -> Path:
    with tempfile.TemporaryDirectory() as tmp:
        result = run_demo(tmp, seed=seed, texture_size=256)
        subject = facesdk.load_marks(result.marks_path)
    rec = result.reconstruction
    panels = []
    for view, pose in zip(subject.views, rec.views, strict=True):
        uv = pose.project(rec.points)
        names = [n for n in facesdk.LANDMARKS if n in view.marks]
        proj = {n: uv[facesdk.LANDMARKS.index(n)] for n in names}
        marks = {n: np.array(view.marks[n]) for n in names}
        panels.append(_panel(proj, marks, f"{view.view} photo"))
    # The 3-D points: front view (x, -y) and side view (-z, -y) of the head frame.
    named = list(zip(facesdk.LANDMARKS, rec.points, strict=True))
    panels.insert(
        3, _panel({n: np.array([p[0], -p[1]]) for n, p in named}, {}, "3-D points, front")
    )
    panels.append(_panel({n: np.array([-p[2], -p[1]]) for n, p in named}, {}, "3-D points, side"))
    legend = np.full((SIZE, SIZE, 3), 250, np.uint8)
    for k, (text, colour) in enumerate(
        [
            ("green ring: mark", (60, 180, 60)),
            ("blue dot: reprojection", (220, 110, 20)),
            (f"rms {rec.rms_px:.2f} px", (40, 40, 40)),
            (f"3-D error {result.error_mm:.2f} mm", (40, 40, 40)),
        ]
    ):
        cv2.putText(
            legend, text, (12, 60 + 34 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA
        )
    panels.append(legend)
    out.parent.mkdir(parents=True, exist_ok=True)
    grid = np.concatenate(
        [np.concatenate(panels[:4], axis=1), np.concatenate(panels[4:8], axis=1)], axis=0
    )
    cv2.imwrite(str(out), grid)
    return out


if __name__ == "__main__":
    print(figure(Path(sys.argv[1] if len(sys.argv) > 1 else "reconstruction.png")))
