"""Draw the README's face figure from the built-in sample subject.

Top row: three of the sample's photos (front, right, chin), cropped to the head.
Bottom row: the textured face model facesdk built from all five, rendered with the
same three reconstructed cameras; right, two views no photo was taken from.

    .venv/bin/python examples/readme_face.py docs/images/face.png
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

import facesdk
from facesdk.demo import run_demo
from facesdk.pipeline import view_camera

SIZE = 240


def _crop(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The square around ``mask``'s pixels, resized to SIZE."""
    ys, xs = np.nonzero(mask)
    cy, cx = (ys.min() + ys.max()) // 2, (xs.min() + xs.max()) // 2
    half = int(0.55 * max(ys.max() - ys.min(), xs.max() - xs.min()))
    pad = np.pad(image, ((half, half), (half, half), (0, 0)), mode="edge")
    square = pad[cy : cy + 2 * half, cx : cx + 2 * half]
    return cv2.resize(square, (SIZE, SIZE), interpolation=cv2.INTER_AREA)


def _on_white(rgba: np.ndarray) -> np.ndarray:
    alpha = rgba[..., 3:4] / 255.0
    return (rgba[..., :3] * alpha + 250 * (1 - alpha)).astype(np.uint8)


def figure(out: Path, *, seed: int = 7) -> Path:
    with tempfile.TemporaryDirectory() as tmp:
        result = run_demo(tmp, seed=seed, texture_size=1024)
    model, rec = result.build.model, result.reconstruction
    top, bottom = [], []
    for name in ("front", "right", "chin"):
        view = next(v for v in rec.views if v.view == name)
        render = facesdk.render(model, view)
        mask = render.rgba[..., 3] > 0
        top.append(_crop(result.sample.photos[name], mask))
        bottom.append(_crop(_on_white(render.rgba), mask))
    for name in ("three-quarter-left", "forehead"):
        render = facesdk.render(model, view_camera(name, size=(480, 600)))
        picture = _crop(_on_white(render.rgba), render.rgba[..., 3] > 0)
        (top if len(top) < 4 else bottom).append(picture)
    grid = np.concatenate([np.concatenate(top, axis=1), np.concatenate(bottom, axis=1)], axis=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    return out


if __name__ == "__main__":
    print(figure(Path(sys.argv[1] if len(sys.argv) > 1 else "face.png")))
