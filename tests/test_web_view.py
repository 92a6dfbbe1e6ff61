"""The viewer page (``facesdk view face.glb``), in Debian's Chromium, headless: the demo's
model loads with no console message and no request that leaves 127.0.0.1, it is drawn,
the jawOpen and joy sliders move the mouth, a clip plays, and the clip's sticker
previews show. ``FACESDK_SCREENSHOTS=1`` also writes docs/images/viewer.png.
"""

from __future__ import annotations

import base64
import io
import itertools
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import pytest
from numpy.typing import NDArray
from PIL import Image

from facesdk.web import Server

from .browser import CHROMIUM, chromium

ROOT = Path(__file__).resolve().parents[1]
VENDOR = ROOT / "python" / "facesdk" / "web" / "static" / "vendor" / "three" / "three.module.js"
SCREENSHOT = ROOT / "docs" / "images" / "viewer.png"
VIEWPORT = {"width": 1280, "height": 800}

if not CHROMIUM.is_file():
    pytest.skip(
        f"no Chromium at {CHROMIUM} (`make install` puts Debian's there)", allow_module_level=True
    )
if not VENDOR.is_file():
    pytest.skip(
        f"three.js is not vendored at {VENDOR.parent} (`make install` copies it)",
        allow_module_level=True,
    )
pytest.importorskip("playwright.sync_api", reason="the Python package playwright is missing")

Image8 = NDArray[np.uint8]


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facesdk.demo import run_demo

    out = tmp_path_factory.mktemp("view")
    run_demo(out, texture_size=512)
    return out / "face.glb"


@pytest.fixture(scope="module")
def server(model: Path) -> Iterator[Server]:
    with Server(model=model) as s:
        yield s


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium() as b:
        yield b


class Viewer:
    """The viewer page, recording what it logs and asks for."""

    def __init__(self, browser: Any, url: str) -> None:
        self.page = browser.new_page(viewport=VIEWPORT)
        self.problems: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", self._console)
        self.page.on("pageerror", lambda e: self.problems.append(f"page error: {e}"))
        self.page.on(
            "requestfailed", lambda r: self.problems.append(f"failed: {r.url} ({r.failure})")
        )
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("response", self._response)
        start = time.perf_counter()
        self.page.goto(url)
        self.page.wait_for_function("() => window.facesdkView !== undefined")
        self.page.evaluate(
            """() => Promise.race([window.facesdkView.ready, new Promise((_, no) =>
                setTimeout(() => no(new Error("not ready in 60 s")), 60000))])"""
        )
        self.load_s = time.perf_counter() - start

    def _console(self, msg: Any) -> None:
        if msg.type in ("error", "warning"):
            self.problems.append(f"console {msg.type}: {msg.text}")

    def _response(self, res: Any) -> None:
        if res.status >= 400:
            self.problems.append(f"HTTP {res.status}: {res.url}")

    def js(self, expr: str) -> Any:
        return self.page.evaluate(expr)

    def set(self, name: str, weight: float) -> None:
        """A slider, as the page's hook sets it (the frame is drawn before it returns)."""
        self.page.evaluate("([n, w]) => window.facesdkView.setWeight(n, w)", [name, weight])

    def canvas(self, *, next_frame: bool = False) -> Image8:
        """The canvas as drawn (its drawing buffer is preserved), as RGB; with
        ``next_frame``, the next frame it draws."""
        url = self.page.evaluate(
            """(next) => Promise.race([
                next ? window.facesdkView.nextFrame() : Promise.resolve(),
                new Promise((_, no) => setTimeout(() => no(new Error("no frame in 20 s")), 20000)),
            ]).then(() => document.getElementById("canvas").toDataURL("image/png"))""",
            next_frame,
        )
        png = base64.b64decode(url.split(",", 1)[1])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def neutral(self) -> Image8:
        """Every slider at 0 and no clip; the canvas then."""
        self.page.evaluate("window.facesdkView.neutral()")
        return self.canvas()

    def close(self) -> None:
        self.page.close()


@pytest.fixture(scope="module")
def viewer(browser: Any, server: Server) -> Iterator[Viewer]:
    """One page for the module's tests (a load takes seconds); each starts from neutral."""
    v = Viewer(browser, server.url)
    yield v
    v.close()


def _diff(a: Image8, b: Image8) -> NDArray[np.float64]:
    """Per pixel, the largest difference of the three channels (0..255)."""
    return np.abs(a.astype(np.float64) - b.astype(np.float64)).max(axis=2)


def _box(v: Viewer, shape: tuple[int, ...], centre: str, half: float) -> tuple[slice, slice]:
    """Rows and columns of a square of ``half`` inter-lip-corner widths about a landmark."""
    right = np.asarray(v.js("facesdkView.project('right_lip_corner')"))
    left = np.asarray(v.js("facesdkView.project('left_lip_corner')"))
    cx, cy = v.js(f"facesdkView.project('{centre}')")
    r = half * float(np.linalg.norm(left - right))
    ys = slice(max(0, int(cy - r)), min(shape[0], int(cy + r)))
    xs = slice(max(0, int(cx - r)), min(shape[1], int(cx + r)))
    return ys, xs


def test_loads_with_no_console_message_and_stays_local(viewer: Viewer, server: Server) -> None:
    print(f"viewer ready in {viewer.load_s:.1f} s")
    assert viewer.problems == []
    assert viewer.requests, "no request recorded"
    for url in viewer.requests:
        # data: URLs are the page's own; blob: ones carry the origin that made them
        parts = urlsplit(url.removeprefix("blob:"))
        if parts.scheme == "data":
            continue
        assert (parts.scheme, parts.hostname, parts.port) == ("http", "127.0.0.1", server.port), url
        if not url.startswith("blob:"):
            assert parts.path.startswith(f"/{server.token}/"), url
    asked = {urlsplit(u).path.removeprefix(f"/{server.token}/") for u in viewer.requests}
    for path in ("view", "static/view.js", "static/vendor/three/three.module.js", "model.glb"):
        assert path in asked, (path, sorted(asked))
    shapes = viewer.js("facesdkView.shapes")
    assert len(shapes) == 52 and "jawOpen" in shapes
    assert set(viewer.js("facesdkView.clips")) >= {"joy", "surprise"}
    # one slider per ARKit shape and per recipe, one button per clip
    assert viewer.page.locator("input[data-kind=shape]").count() == 52
    recipes = viewer.js("Object.keys(facesdkView.recipes)")
    assert viewer.page.locator("input[data-kind=recipe]").count() == len(recipes)
    assert viewer.page.locator("#clips button").count() == len(viewer.js("facesdkView.clips"))


def test_the_model_is_drawn(viewer: Viewer) -> None:
    image = viewer.neutral()
    background = np.asarray(viewer.js("facesdkView.background"), dtype=np.uint8)
    drawn = _diff(image, background[None, None, :]) > 12
    assert drawn.mean() > 0.1, f"only {drawn.mean():.1%} of the canvas differs from the background"
    # framed: the head is inside the canvas, about its middle
    ys, xs = np.nonzero(drawn)
    h, w = drawn.shape
    assert 0.3 * w < xs.mean() < 0.7 * w and 0.25 * h < ys.mean() < 0.75 * h
    assert ys.min() > 0 and ys.max() < h - 1, "the head is cut by the canvas' edge"
    # the texture, not a flat colour: many distinct colours on the head
    assert len(np.unique(image[drawn].reshape(-1, 3), axis=0)) > 500


def test_sliders_move_the_mouth(viewer: Viewer) -> None:
    neutral = viewer.neutral()
    mouth = _box(viewer, neutral.shape, "lip_center", 0.75)
    brows = _box(viewer, neutral.shape, "right_eyebrow_inner", 0.5)

    viewer.set("jawOpen", 1.0)
    assert viewer.js("facesdkView.weights().jawOpen") == 1.0
    jaw = _diff(viewer.canvas(), neutral)
    assert (jaw[mouth] > 20).mean() > 0.1, f"jawOpen changed {(jaw[mouth] > 20).mean():.1%}"
    assert jaw[mouth].mean() > 4 * jaw[brows].mean() + 1

    viewer.set("jawOpen", 0.0)
    back = _diff(viewer.canvas(), neutral)
    assert back.max() <= 2, "the neutral face did not come back"

    viewer.set("joy", 1.0)
    weights = viewer.js("facesdkView.weights()")
    recipe = viewer.js("facesdkView.recipes.joy")
    for shape, w in recipe.items():
        assert weights[shape] == pytest.approx(w)
    joy = _diff(viewer.canvas(), neutral)
    assert (joy[mouth] > 20).mean() > 0.05, f"joy changed {(joy[mouth] > 20).mean():.1%}"
    # a shape slider adds to the recipes, and the sum is clamped to 1
    viewer.set("mouthSmileLeft", 0.5)
    assert viewer.js("facesdkView.weights().mouthSmileLeft") == 1.0
    viewer.set("mouthSmileLeft", 0.1)
    assert viewer.js("facesdkView.weights().mouthSmileLeft") == pytest.approx(0.95)
    # the page's own slider shows it
    slider = viewer.page.locator("input[data-name=joy]")
    assert float(slider.input_value()) == 1.0

    if os.environ.get("FACESDK_SCREENSHOTS") == "1":
        viewer.set("mouthSmileLeft", 0.0)
        viewer.page.locator("#shapes details").nth(3).evaluate("(d) => { d.open = true; }")
        SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
        viewer.page.screenshot(path=str(SCREENSHOT))
    assert viewer.problems == []


def test_a_clip_plays(viewer: Viewer) -> None:
    neutral = viewer.neutral()
    mouth = _box(viewer, neutral.shape, "lip_center", 1.5)
    duration = float(viewer.js("facesdkView.durations.joy"))
    # looped, so that however slowly software WebGL draws, the frames are mid-clip
    viewer.js("facesdkView.play('joy', {previews: false, loop: true})")
    start = time.perf_counter()
    images = [viewer.canvas(next_frame=True) for _ in range(3)]
    print(f"joy ({duration:.1f} s): 3 frames in {time.perf_counter() - start:.1f} s")
    assert viewer.js("facesdkView.playing()")
    moved = [float(_diff(a, neutral)[mouth].mean()) for a in images]
    steps = [float(_diff(a, b)[mouth].mean()) for a, b in itertools.pairwise(images)]
    assert max(moved) > 3, f"the face did not move: {moved}"
    assert max(steps) > 0.2, f"the face did not change from frame to frame: {steps}"
    viewer.page.locator("#stop").click()
    assert not viewer.js("facesdkView.playing()")
    assert _diff(viewer.canvas(next_frame=True), neutral).max() <= 2, "Stop left the face moved"

    # played once (no loop), it stops by itself, and the sliders' face comes back
    viewer.js("facesdkView.play('joy', {previews: false, loop: false})")
    assert viewer.js("facesdkView.playing()")
    viewer.page.wait_for_function(
        "() => !window.facesdkView.playing()", timeout=1000 * (duration + 20)
    )
    assert _diff(viewer.canvas(next_frame=True), neutral).max() <= 2
    assert viewer.problems == []


def test_the_clip_stickers_are_shown(viewer: Viewer) -> None:
    viewer.neutral()
    viewer.page.locator("#clips button", has_text="surprise").click()
    viewer.page.wait_for_function(
        "() => [...document.querySelectorAll('#previews img')].some((i) => i.naturalWidth > 0)",
        timeout=45_000,
    )
    # every file once loaded: an image with its size, a video with its frames
    viewer.page.wait_for_function(
        """() => [...document.querySelectorAll('#previews img, #previews video')].every(
            (e) => (e.tagName === 'IMG' ? e.complete && e.naturalWidth > 0 : e.readyState >= 2))""",
        timeout=20_000,
    )
    shown = viewer.js(
        """[...document.querySelectorAll('#previews figure')].map((f) => ({
            tag: f.firstElementChild.tagName, mime: f.dataset.mime,
            width: f.firstElementChild.naturalWidth ?? f.firstElementChild.videoWidth,
            caption: f.querySelector('figcaption').textContent}))"""
    )
    assert shown, "no preview shown"
    for item in shown:
        assert item["tag"] == ("VIDEO" if item["mime"].startswith("video/") else "IMG"), item
        assert item["width"] > 0, item
        assert "×" in item["caption"] and "KB" in item["caption"], item
    platforms = {item["caption"].split(" ")[0] for item in shown}
    assert {"telegram", "whatsapp", "imessage"} <= platforms, platforms
    assert viewer.problems == []


def test_says_so_when_three_is_not_installed(browser: Any, server: Server) -> None:
    """Without the vendored three.js (api/session's vendor false) the page says what to
    run, and asks for no script of three's."""
    page = browser.new_page(viewport=VIEWPORT)
    problems: list[str] = []
    asked: list[str] = []
    page.on("console", lambda m: m.type in ("error", "warning") and problems.append(m.text))
    page.on("pageerror", lambda e: problems.append(str(e)))
    page.on("request", lambda r: asked.append(r.url))

    def no_vendor(route: Any) -> None:
        body = route.fetch().json()
        route.fulfill(json={**body, "vendor": False})

    try:
        page.route("**/api/session", no_vendor)
        page.goto(server.url)
        page.wait_for_function("() => window.facesdkView !== undefined")
        error = page.evaluate("window.facesdkView.ready.then(() => null, (e) => e.message)")
        assert error is not None and "make install" in error
        status = page.locator("#status")
        assert status.is_visible()
        assert "three.js is not installed" in status.inner_text()
        assert "make install" in status.inner_text()
        assert not [u for u in asked if "/vendor/" in u]
        assert problems == []
    finally:
        page.close()
