"""The marking tool (``facesdk mark``), driven as a user would: Debian's Chromium, headless,
clicks the sample subject's known landmarks on its five photos through zoom and pan,
and the saved ``marks.json`` is held against the truth. Also its live help (residuals,
suspect marks, suggestions), and the server's refusals.
"""

from __future__ import annotations

import http.client
import json
import os
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from facesdk._io import encode_image
from facesdk.landmarks import LANDMARKS
from facesdk.marks import load_marks
from facesdk.sample import PhotographedSubject, photographed_subject
from facesdk.web import Server
from facesdk.web.assist import advise
from facesdk.web.workspace import Workspace, guess_views

from .browser import CHROMIUM, chromium

SCREENSHOTS = Path(__file__).resolve().parents[1] / "docs" / "images"


@pytest.fixture(scope="module")
def sample() -> PhotographedSubject:
    return photographed_subject(7)


def _truth(sample: PhotographedSubject) -> dict[str, dict[str, tuple[float, float]]]:
    """Each photo's visible landmarks where they truly project (no marking noise)."""
    out = {}
    for cam, img in zip(sample.subject.cameras, sample.subject.marks["images"], strict=True):
        uv = cam.project(sample.subject.points)
        out[cam.view] = {
            n: (float(uv[i, 0]), float(uv[i, 1]))
            for i, n in enumerate(LANDMARKS)
            if n in img["marks"]
        }
    return out


@pytest.fixture(scope="module")
def truth(sample: PhotographedSubject) -> dict[str, dict[str, tuple[float, float]]]:
    return _truth(sample)


def _photos(sample: PhotographedSubject, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for view, rgb in sample.photos.items():
        (folder / f"{view}.jpg").write_bytes(encode_image(rgb, "jpeg", quality=93))
    return folder


@pytest.fixture
def folder(sample: PhotographedSubject, tmp_path: Path) -> Path:
    return _photos(sample, tmp_path / "photos")


def _doc(truth: dict[str, dict[str, tuple[float, float]]]) -> dict[str, Any]:
    images = []
    for view, marks in truth.items():
        images.append(
            {"view": view, "file": f"{view}.jpg", "marks": {n: list(xy) for n, xy in marks.items()}}
        )
    return {"version": 1, "images": images}


# ----------------------------------------------------------------- the live help


def test_advice_once_complete_names_a_misplaced_mark_and_suggests_a_missing_one(
    folder: Path, truth: dict[str, dict[str, tuple[float, float]]]
) -> None:
    doc = _doc(truth)
    front = doc["images"][0]
    assert front["view"] == "front"
    del front["marks"]["nose_tip"]
    x, y = truth["front"]["left_pupil"]
    front["marks"]["left_pupil"] = [x + 25.0, y]
    out = advise(doc, folder)
    assert out["state"] == "solved", out["message"]
    assert [(s["view"], s["landmark"]) for s in out["suspects"]] == [("front", "left_pupil")]
    assert out["suspects"][0]["residual_px"] == pytest.approx(25.0, abs=3.0)
    got = np.array(out["suggestions"]["0"]["nose_tip"])
    assert np.linalg.norm(got - truth["front"]["nose_tip"]) < 3.0
    # Residuals of the good marks are sub-pixel (the clicks are exact).
    good = [r for n, r in out["residuals"]["1"].items()]
    assert max(good) < 1.0


def test_advice_before_completion_is_a_rough_guide_from_the_mean_head(
    folder: Path, truth: dict[str, dict[str, tuple[float, float]]]
) -> None:
    doc = _doc(truth)
    for img in doc["images"][1:]:
        img["marks"] = {}
    front = doc["images"][0]["marks"]
    for name in ("nose_tip", "right_lip_corner", "left_lip_corner", "lip_center"):
        del front[name]
    out = advise(doc, folder)
    assert out["state"] == "partial"
    assert out["suspects"] == []
    sug = out["suggestions"]["0"]
    assert set(sug) >= {"nose_tip", "right_lip_corner", "left_lip_corner", "lip_center"}
    # A guide, not the answer: within a few percent of the face's width (300 px here).
    for name in ("nose_tip", "right_lip_corner", "left_lip_corner", "lip_center"):
        assert np.linalg.norm(np.array(sug[name]) - truth["front"][name]) < 40.0, name
    assert (
        advise(
            {"version": 1, "images": [{"view": "front", "file": "front.jpg", "marks": {}}]}, folder
        )["state"]
        == "waiting"
    )


def test_suggestions_skip_landmarks_that_face_away(
    folder: Path, truth: dict[str, dict[str, tuple[float, float]]]
) -> None:
    doc = _doc(truth)
    out = advise(doc, folder)
    right = next(i for i, img in enumerate(doc["images"]) if img["view"] == "right")
    # The right profile sees no left ear and no left pupil.
    suggested = set(out["suggestions"].get(str(right), {}))
    assert not suggested & {"left_ear_top", "left_ear_bottom", "left_pupil"}, suggested


# ----------------------------------------------------------------- the workspace


def test_views_are_guessed_from_names_then_capture_order() -> None:
    names = ["IMG_1.jpg", "IMG_2.jpg", "my-LEFT-side.jpg", "IMG_3.jpg", "IMG_4.jpg", "IMG_5.jpg"]
    taken = ["2026:01:01 10:00:03", "2026:01:01 10:00:01", None, "2026:01:01 10:00:02", None, None]
    assert guess_views(names, taken) == ["chin", "front", "left", "forehead", "right", "extra"]


def test_marks_json_is_written_only_when_it_passes_the_check(
    folder: Path, truth: dict[str, dict[str, tuple[float, float]]]
) -> None:
    ws = Workspace(folder)
    doc, source = ws.initial()
    assert source == "new"
    assert [img["view"] for img in doc["images"]] == ["front", "forehead", "chin", "right", "left"]
    doc["images"][0]["marks"] = {n: list(xy) for n, xy in truth["front"].items()}
    out = ws.save(doc)
    assert out["draft"] and not out["marks"]
    assert not (folder / "marks.json").exists()
    assert load_marks(folder / "marks.draft.json", complete=False).views[0].marks
    full = _doc(truth)
    full["images"][3]["hidden"] = ["left_pupil"]
    full["images"][1]["marks"] = dict(list(full["images"][1]["marks"].items())[:2])
    out = ws.save(full)
    # The forehead photo's two marks are kept in the draft only.
    assert out["marks"], out
    assert out["left_out"] == ["forehead (forehead.jpg: 2 marks)"]
    subject = load_marks(folder / "marks.json")
    assert [v.view for v in subject.views] == ["front", "chin", "right", "left"]
    assert subject.views[2].hidden == ("left_pupil",)
    # Reopened, the draft (newer) is where work continues.
    again, source = Workspace(folder).initial()
    assert source == "marks.draft.json"
    assert len(again["images"][1]["marks"]) == 2


def test_the_draft_refuses_malformed_fields(folder: Path) -> None:
    ws = Workspace(folder)
    doc, _ = ws.initial()
    doc["images"][0]["marks"] = {"nose_tipp": [1, 2]}
    with pytest.raises(
        Exception, match=r'marks.nose_tipp: unknown landmark \(did you mean "nose_tip"'
    ):
        ws.save(doc)
    doc["images"][0]["marks"] = {"nose_tip": [1, 2]}
    doc["images"][0]["hidden"] = ["nose_tip"]
    with pytest.raises(Exception, match=r"hidden\[0\]: nose_tip is marked in this photo"):
        ws.save(doc)
    doc["images"][0]["hidden"] = []
    doc["images"][0]["file"] = "../secret.jpg"
    with pytest.raises(Exception, match=r"images\[0\].file: not a photo of"):
        ws.save(doc)
    assert not (folder / "marks.draft.json").exists()


# ----------------------------------------------------------------- the server's refusals


def _raw(
    server: Server,
    path: str,
    *,
    method: str = "GET",
    host: str | None = None,
    body: bytes | None = None,
    headers: dict[str, str] | None = None,
) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    conn.putheader("Host", host or f"127.0.0.1:{server.port}")
    for k, v in (headers or {}).items():
        conn.putheader(k, v)
    if body is not None:
        conn.putheader("Content-Length", str(len(body)))
    conn.endheaders(body)
    res = conn.getresponse()
    out = res.status, res.read()
    conn.close()
    return out


def test_the_server_refuses_what_it_must(folder: Path, tmp_path: Path) -> None:
    outside = tmp_path / "outside.jpg"
    shutil.copy(folder / "front.jpg", outside)
    (folder / "link.jpg").symlink_to(outside)
    (folder / "notes.txt").write_text("private")
    (folder / "sub").mkdir()
    (folder / "sub" / "x.jpg").symlink_to(outside)
    before = sorted(p.name for p in folder.iterdir())
    with Server(photos=folder) as s:
        assert s.socket.getsockname()[0] == "127.0.0.1"
        t = s.token
        assert _raw(s, f"/{t}/photos/front.jpg")[0] == 200
        assert _raw(s, "/")[0] == 403
        assert _raw(s, "/mark")[0] == 403
        wrong = t[:-1] + ("y" if t[-1] == "x" else "x")  # one character off, never the token
        assert _raw(s, f"/{wrong}/mark")[0] == 403
        assert _raw(s, f"/{t}x/mark")[0] == 403
        assert _raw(s, f"/{t}/mark", host="evil.example:80")[0] == 403
        assert _raw(s, f"/{t}/mark", host=f"evil.example:{s.port}")[0] == 403
        for bad in (
            "../outside.jpg",
            "%2e%2e/outside.jpg",
            "..%2foutside.jpg",
            "/etc/passwd",
            "%2fetc%2fpasswd",
            "link.jpg",
            "sub/x.jpg",
            "sub/../../outside.jpg",
            "..\\outside.jpg",
        ):
            code, _ = _raw(s, f"/{t}/photos/{bad}")
            assert code == 403, (bad, code)
        assert _raw(s, f"/{t}/photos/notes.txt")[0] == 404
        assert _raw(s, f"/{t}/photos/missing.jpg")[0] == 404
        assert _raw(s, f"/{t}/static/../server.py")[0] in (403, 404)
        # No uploads, no other writes.
        assert _raw(s, f"/{t}/photos/front.jpg", method="PUT", body=b"x")[0] == 405
        assert _raw(s, f"/{t}/photos/front.jpg", method="DELETE")[0] == 405
        json_h = {"Content-Type": "application/json"}
        code, body = _raw(s, f"/{t}/api/marks", method="POST", body=b"{not json", headers=json_h)
        assert code == 400 and b"not JSON" in body
        code, body = _raw(
            s, f"/{t}/api/marks", method="POST", body=b"{}", headers={"Content-Type": "text/plain"}
        )
        assert code == 400
        big = b'{"images": [' + b" " * (2 << 20) + b"]}"
        assert _raw(s, f"/{t}/api/marks", method="POST", body=big, headers=json_h)[0] == 400
        code, body = _raw(
            s,
            f"/{t}/api/marks",
            method="POST",
            body=json.dumps(
                {"images": [{"file": "/etc/passwd", "view": "front", "marks": {}}]}
            ).encode(),
            headers=json_h,
        )
        assert code == 400 and b"not a photo of" in body
        code, _ = _raw(s, f"/{t}/api/assist", method="POST", body=b"[1, 2]", headers=json_h)
        assert code == 400
        # Garbage on the socket, a request cut short, a closed connection: the server
        # goes on answering.
        cut_short = (
            f"POST /{t}/api/marks HTTP/1.1\r\nHost: 127.0.0.1:{s.port}\r\n"
            "Content-Type: application/json\r\nContent-Length: 5000\r\n\r\n"
            '{"images": ['
        ).encode()
        for junk in (
            b"\x16\x03\x01\x02\x00garbage\r\n\r\n",
            b"GET /x HTTP/1.1\r\nHost",
            b"",
            cut_short,
        ):
            with socket.create_connection(("127.0.0.1", s.port), timeout=5) as sock:
                sock.sendall(junk)
        assert _raw(s, f"/{t}/api/session")[0] == 200
    after = sorted(p.name for p in folder.iterdir())
    assert after == before  # refused requests wrote nothing


def test_the_command_line_serves_and_stops(folder: Path) -> None:
    with subprocess.Popen(
        [sys.executable, "-m", "facesdk.cli", "mark", str(folder), "--no-browser"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    ) as proc:
        try:
            assert proc.stdout is not None
            line = proc.stdout.readline()
            assert line.startswith("facesdk mark: http://127.0.0.1:"), line
            url = line.split(": ", 1)[1].strip()
            port = int(url.split(":")[2].split("/")[0])
            token = url.split("/")[3]
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
            conn.request("GET", f"/{token}/api/session")
            res = conn.getresponse()
            assert res.status == 200
            assert len(json.loads(res.read())["photos"]) == 5
            conn.close()
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    assert proc.returncode in (0, -15)


# ----------------------------------------------------------------- in the browser


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not CHROMIUM.is_file():
        pytest.skip(f"no Chromium at {CHROMIUM} (make install puts Debian's there)")
    with chromium() as b:
        yield b


class _Page:
    """The marking page, with the helpers a test needs to click where a landmark is."""

    def __init__(self, browser: Any, url: str) -> None:
        self.page = browser.new_page(viewport={"width": 1400, "height": 900})
        self.problems: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", self._console)
        self.page.on("pageerror", lambda e: self.problems.append(f"pageerror: {e}"))
        self.page.on("requestfailed", lambda r: self.problems.append(f"failed: {r.url}"))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.open(url)

    def _console(self, msg: Any) -> None:
        if msg.type in ("error", "warning"):
            self.problems.append(f"{msg.type}: {msg.text}")

    def open(self, url: str) -> None:
        self.page.goto(url)
        self.page.evaluate("window.facesdkMark.ready")

    def state(self) -> dict[str, Any]:
        out: dict[str, Any] = self.page.evaluate("window.facesdkMark.state()")
        return out

    def idle(self) -> None:
        self.page.evaluate("window.facesdkMark.idle()")

    def client(self, xy: tuple[float, float]) -> tuple[float, float]:
        cx, cy = self.page.evaluate(f"window.facesdkMark.toClient({xy[0]}, {xy[1]})")
        return float(cx), float(cy)

    def zoom_to(self, xy: tuple[float, float], scale: float) -> None:
        """Fit the photo (key 0), then zoom with the wheel about the point until at least
        ``scale`` screen pixels per photo pixel, then pan it with a right-button drag."""
        self.page.keyboard.press("0")
        while self.page.evaluate("window.facesdkMark.scale()") < scale:
            self.page.mouse.move(*self.client(xy))
            self.page.mouse.wheel(0, -400)
        cx, cy = self.client(xy)
        self.page.mouse.move(cx, cy)
        self.page.mouse.down(button="right")
        self.page.mouse.move(cx - 37, cy + 23, steps=3)
        self.page.mouse.up(button="right")

    def click_at(self, xy: tuple[float, float]) -> None:
        self.zoom_to(xy, 2.0)
        cx, cy = self.client(xy)
        self.page.mouse.click(round(cx), round(cy))


def test_marking_the_sample_in_the_browser(
    browser: Any, folder: Path, truth: dict[str, dict[str, tuple[float, float]]]
) -> None:
    with Server(photos=folder) as s:
        ui = _Page(browser, s.url)
        tabs = [img["view"] for img in ui.state()["doc"]["images"]]
        assert tabs == ["front", "forehead", "chin", "right", "left"]
        for i, view in enumerate(tabs):
            ui.page.keyboard.press(str(i + 1))
            for name in LANDMARKS:
                assert ui.state()["current"] == name, (view, name)
                if name in truth[view]:
                    ui.click_at(truth[view][name])
                else:
                    ui.page.keyboard.press("n")
        ui.idle()
        subject = load_marks(folder / "marks.json")
        for v in subject.views:
            assert set(v.marks) == set(truth[v.view])
            assert set(v.hidden) == set(LANDMARKS) - set(truth[v.view])
            err = [np.hypot(*(np.array(v.marks[n]) - truth[v.view][n])) for n in v.marks]
            assert max(err) < 1.0, (v.view, max(err))
        state = ui.state()
        assert state["advice"]["state"] == "solved"
        assert state["advice"]["suspects"] == []

        # Reloaded, the marks are there again (read from disk).
        ui.open(s.url)
        again = ui.state()["doc"]
        for img, v in zip(again["images"], subject.views, strict=True):
            assert {k: tuple(xy) for k, xy in img["marks"].items()} == v.marks
        assert ui.page.locator("#landmarks li.done").count() == len(truth["front"])

        # A mark dragged 25 px off is flagged, on the canvas's list and in the diagram.
        x, y = truth["front"]["left_pupil"]
        ui.zoom_to((x, y), 1.0)
        scale = ui.page.evaluate("window.facesdkMark.scale()")
        cx, cy = ui.client((x, y))
        ui.page.mouse.move(cx, cy)
        ui.page.mouse.down()
        ui.page.mouse.move(cx + 25 * scale, cy, steps=5)
        ui.page.mouse.up()
        ui.idle()
        suspects = ui.state()["advice"]["suspects"]
        assert [(s["view"], s["landmark"]) for s in suspects] == [("front", "left_pupil")]
        assert ui.page.locator('#landmarks li.suspect[data-landmark="left_pupil"]').count() == 1
        assert ui.page.locator('#dots circle.suspect[data-landmark="left_pupil"]').count() == 1
        moved = load_marks(folder / "marks.json").views[0].marks["left_pupil"]
        assert np.hypot(moved[0] - x - 25, moved[1] - y) < 1.5
        # Undo puts it back.
        ui.page.keyboard.press("Control+z")
        ui.idle()
        back = load_marks(folder / "marks.json").views[0].marks["left_pupil"]
        assert np.hypot(back[0] - x, back[1] - y) < 1.0
        assert ui.state()["advice"]["suspects"] == []

        # Remove a mark, accept the suggestion (key A): within 3 px of the truth.
        ui.page.keyboard.press("2")
        ui.page.locator('#landmarks li[data-landmark="nose_tip"]').click()
        ui.page.keyboard.press("Delete")
        ui.idle()
        assert ui.page.locator('#landmarks li[data-landmark="nose_tip"] button').count() == 1
        ui.page.keyboard.press("a")
        ui.idle()
        got = load_marks(folder / "marks.json").views[1].marks["nose_tip"]
        err = float(np.hypot(*(np.array(got) - truth["forehead"]["nose_tip"])))
        assert err < 3.0, err
        if os.environ.get("FACESDK_SCREENSHOTS") == "1":
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            ui.page.keyboard.press("1")
            ui.page.keyboard.press("0")
            ui.page.screenshot(path=str(SCREENSHOTS / "mark.png"))

        # Build: a progress bar, then the viewer opens on the model.
        with ui.page.context.expect_page(timeout=180_000) as opened:
            ui.page.locator("#build").click()
            ui.page.wait_for_selector("#build-progress:not([hidden])", timeout=10_000)
        viewer = opened.value
        viewer.wait_for_load_state()
        assert viewer.url == f"{s.base}view"
        viewer.evaluate("window.facesdkView.ready")
        assert "built in" in ui.page.locator("#status").inner_text()
        assert (folder / "model" / "face.glb").is_file()
        assert (folder / "model" / "reconstruction.json").is_file()
        viewer.close()
        assert ui.problems == []
        assert all(
            u.startswith(f"http://127.0.0.1:{s.port}/") or u.startswith("data:")
            for u in ui.requests
        )
        ui.page.close()


@pytest.mark.parametrize("count", [2, 3])
def test_a_photo_with_few_marks_gets_suggestions_from_its_direction(
    folder: Path, truth: dict[str, dict[str, tuple[float, float]]], count: int
) -> None:
    doc = _doc(truth)
    forehead = doc["images"][1]
    assert forehead["view"] == "forehead"
    kept = ["right_pupil", "left_pupil", "nose_tip"][:count]
    forehead["marks"] = {n: forehead["marks"][n] for n in kept}
    out = advise(doc, folder)
    # The other four photos are complete: the reconstruction runs without this one.
    assert out["state"] == "solved", out["message"]
    sug = out["suggestions"]["1"]
    assert not set(sug) & set(kept)
    err = {
        n: float(np.hypot(*(np.array(xy) - truth["forehead"][n])))
        for n, xy in sug.items()
        if n in truth["forehead"]
    }
    assert len(err) >= 8
    # A guide from the photo's direction alone: closer with a third mark.
    assert np.median(list(err.values())) < (60.0 if count == 2 else 25.0), err
