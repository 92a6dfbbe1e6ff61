"""Renders of a GLB by three.js in headless Chromium, for tests that want a renderer that
is not the project's own (``tools/render_gltf.mjs``; ``make test`` installs Node's
``three`` and ``playwright-core`` and Debian's ``chromium``).

:func:`render_gltf` renders one or more views in one browser start and returns, per
view, the RGBA image and the camera three.js used, with which model-frame points can be
projected to pixels and pixels cast back as rays. With ``poses`` (:class:`Pose`: morph
weights, or an animation stopped at a time) it renders every view in each pose, all with
the same cameras, so that poses compare pixel by pixel.

Where the browser or the Node packages are missing, :func:`require_browser` skips the
test with the reason, except under CI (``CI=true``), where it fails: CI must run them.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "render_gltf.mjs"
#: The browser: $FACESDK_CHROMIUM, else Debian's.
CHROMIUM = Path(os.environ.get("FACESDK_CHROMIUM", "/usr/bin/chromium"))
#: Its flags where the tests drive it from Python (the web tools' pages), as
#: tools/render_gltf.mjs starts it: WebGL on SwiftShader, the background services off
#: (this machine's network is closed). Not --disable-gpu: with it the compositor is
#: software and reads every WebGL frame back, and Chromium then logs "GPU stall due to
#: ReadPixels" warnings to the page's console at random.
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

Array = NDArray[np.float64]


class RenderError(RuntimeError):
    """The tool failed; ``status`` is its exit status (2 usage, 3 model, 4 browser)."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.status = status


def missing() -> str | None:
    """Why the browser renderer cannot run here, or None when it can."""
    if shutil.which("node") is None:
        return "node is not installed"
    for package in ("three", "playwright-core"):
        if not (ROOT / "node_modules" / package / "package.json").is_file():
            return f"the npm package {package} is not installed (run `make install`)"
    if not CHROMIUM.is_file():
        return f"no Chromium at {CHROMIUM} (`make install` installs Debian's chromium)"
    return None


@contextlib.contextmanager
def chromium() -> Iterator[Any]:
    """Debian's Chromium, headless, under Python Playwright (closed on leaving)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=list(CHROMIUM_ARGS)
        )
        try:
            yield browser
        finally:
            browser.close()


def require_browser() -> None:
    """Skip the calling test when the renderer cannot run, or fail under CI."""
    reason = missing()
    if reason is None:
        return
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"browser renderer unavailable in CI: {reason}")
    pytest.skip(f"browser renderer unavailable: {reason}")


@dataclass(frozen=True)
class BrowserView:
    """One rendered view: the image (H, W, 4) uint8 RGBA and the camera that made it."""

    name: str
    image: NDArray[np.uint8]
    eye: Array
    target: Array
    up: Array
    fov_deg: float
    focal_px: float
    view_matrix: Array  # (4, 4): model frame to camera frame (x right, y up, z back)
    projection_matrix: Array  # (4, 4): camera frame to WebGL clip space
    pose: str = ""
    #: The morph weights three.js drew with: per mesh (three.js's name), the non-zero ones.
    influences: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def coverage(self) -> NDArray[np.bool_]:
        """Where the model is drawn (alpha at least half; needs a transparent background)."""
        out: NDArray[np.bool_] = self.image[..., 3] >= 128
        return out

    def on_white(self) -> NDArray[np.uint8]:
        """The image as RGB over a white background."""
        alpha = self.image[..., 3:4].astype(np.float64) / 255.0
        rgb = self.image[..., :3] * alpha + 255.0 * (1.0 - alpha)
        out: NDArray[np.uint8] = np.round(rgb).astype(np.uint8)
        return out

    def project(self, points: ArrayLike) -> Array:
        """(n, 2) pixel coordinates (x right, y down, origin at the top-left corner of
        the image) of model-frame points (n, 3)."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        clip = np.c_[p, np.ones(len(p))] @ (self.projection_matrix @ self.view_matrix).T
        ndc = clip[:, :2] / clip[:, 3:4]
        out: Array = np.stack(
            [(ndc[:, 0] + 1.0) / 2.0 * self.width, (1.0 - ndc[:, 1]) / 2.0 * self.height],
            axis=1,
        )
        return out

    def rays(self, pixels: ArrayLike) -> tuple[Array, Array]:
        """Model-frame origin (3,) and unit directions (n, 3) of the rays through pixels
        (n, 2), in :meth:`project`'s pixel coordinates."""
        px = np.atleast_2d(np.asarray(pixels, dtype=np.float64))
        ndc = np.stack([px[:, 0] / self.width * 2.0 - 1.0, 1.0 - px[:, 1] / self.height * 2.0])
        fx, fy = self.projection_matrix[0, 0], self.projection_matrix[1, 1]
        d_cam = np.stack([ndc[0] / fx, ndc[1] / fy, -np.ones(len(px))], axis=1)
        rot = self.view_matrix[:3, :3]  # camera-from-model rotation
        d = d_cam @ rot  # = (rot.T @ d_cam.T).T
        out: Array = d / np.linalg.norm(d, axis=1, keepdims=True)
        return self.eye.copy(), out

    def on_plane(self, pixels: ArrayLike, point: ArrayLike, normal: ArrayLike) -> Array:
        """Model-frame points (n, 3) where the rays through pixels meet a plane."""
        origin, d = self.rays(pixels)
        q, n = np.asarray(point, dtype=np.float64), np.asarray(normal, dtype=np.float64)
        t = ((q - origin) @ n) / (d @ n)
        out: Array = origin + t[:, None] * d
        return out


@dataclass(frozen=True)
class Pose:
    """A pose to render (``render_gltf(poses=...)``): morph weights by target name, after
    the animation ``clip`` (when given) stopped at ``time`` seconds."""

    name: str
    morph: Mapping[str, float] = field(default_factory=dict)
    clip: str | None = None
    time: float = 0.0

    def argument(self) -> str:
        """The tool's ``--pose NAME:SPEC``."""
        items = [] if self.clip is None else [f"@{self.clip}={self.time!r}"]
        items += [f"{k}={float(w)!r}" for k, w in self.morph.items()]
        return f"{self.name}:{','.join(items)}"


@dataclass(frozen=True)
class BrowserRender:
    """What :func:`render_gltf` returns: the views by name (of the first pose) and what
    the tool reported: per pose its views, the animations (name: duration in seconds)
    and the browser console's errors and warnings (empty when all went well)."""

    views: dict[str, BrowserView]
    renderer: str
    meshes: list[str]
    morph_targets: list[str]
    bounds_min: Array
    bounds_max: Array
    poses: dict[str, dict[str, BrowserView]] = field(default_factory=dict)
    animations: dict[str, float] = field(default_factory=dict)
    console: list[str] = field(default_factory=list)

    def __getitem__(self, view: str) -> BrowserView:
        return self.views[view]


def render_gltf(
    model: Path | str,
    out_dir: Path | str,
    *,
    views: Sequence[str] = ("front",),
    size: int | tuple[int, int] = 512,
    timeout_s: float = 90.0,
    extra_args: Sequence[str] = (),
    poses: Sequence[Pose] = (),
) -> BrowserRender:
    """Render views of a GLB with ``tools/render_gltf.mjs``, writing ``out_dir/VIEW.png``
    (``out_dir/POSE_VIEW.png`` with ``poses``).

    ``extra_args`` are more of the tool's options (``--fov 15``, ``--eye x,y,z``,
    ``--background white``, ``--morph joy=1`` ...). Raises :class:`RenderError` with
    the tool's message when it fails; the browser is ended when the tool is.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    w, h = (size, size) if isinstance(size, int) else size
    pose_args = [a for p in poses for a in ("--pose", p.argument())]
    command = [
        "node",
        str(TOOL),
        str(model),
        str(out / ("{pose}_{view}.png" if poses else "{view}.png")),
        "--view",
        ",".join(views),
        "--size",
        f"{w}x{h}",
        "--chromium",
        str(CHROMIUM),
        "--timeout",
        str(max(1, int(timeout_s) - 5)),
        *extra_args,
        *pose_args,
    ]
    # Its own process group, so that on a time-out the browser goes with the tool.
    with subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    ) as proc:
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            raise RenderError(f"render_gltf.mjs took over {timeout_s} s", 4) from None
    if proc.returncode != 0:
        raise RenderError(stderr.strip() or f"exit status {proc.returncode}", proc.returncode)
    report = json.loads(stdout)
    by_pose: dict[str, dict[str, BrowserView]] = {}
    for v in report["views"]:
        cam = v["camera"]
        with Image.open(v["file"]) as im:
            image = np.asarray(im.convert("RGBA"), dtype=np.uint8).copy()
        by_pose.setdefault(v["pose"], {})[v["view"]] = BrowserView(
            name=v["view"],
            image=image,
            eye=np.asarray(cam["eye"], dtype=np.float64),
            target=np.asarray(cam["target"], dtype=np.float64),
            up=np.asarray(cam["up"], dtype=np.float64),
            fov_deg=float(cam["fov_deg"]),
            focal_px=float(cam["focal_px"]),
            view_matrix=np.asarray(cam["view_matrix"], dtype=np.float64),
            projection_matrix=np.asarray(cam["projection_matrix"], dtype=np.float64),
            pose=v["pose"],
            influences={
                mesh: {k: float(x) for k, x in weights.items()}
                for mesh, weights in v["influences"].items()
            },
        )
    return BrowserRender(
        views=next(iter(by_pose.values())),
        renderer=str(report["renderer"]),
        meshes=list(report["meshes"]),
        morph_targets=list(report["morph_targets"]),
        bounds_min=np.asarray(report["bounds"]["min"], dtype=np.float64),
        bounds_max=np.asarray(report["bounds"]["max"], dtype=np.float64),
        poses=by_pose,
        animations={a["name"]: float(a["duration"]) for a in report["animations"]},
        console=list(report["console"]),
    )
