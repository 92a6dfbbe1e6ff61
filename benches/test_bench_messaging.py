"""The messaging SDK side by side with a peer, in one process.

Run with ``make bench``. The sample subject's face.glb (seed 7, 1024² texture, every
target), read back as a backend reads it:

- speed: one expression (``joy``) for the six default platforms (WhatsApp, Telegram,
  iMessage, Signal, Discord and the clip's GLB), from the face.glb's bytes to the
  package in memory, warm (the second and later calls of a process). Printed: the
  median, the goal (3 s), and how it splits: reading the model, rendering the frames,
  then each encoder on its own (one thread) and all of them as ``package`` runs them
  (threads).
- the peer: the same frames written with each library's defaults as a developer would
  first write them (Pillow's animated WebP at its default quality, truecolour APNG and
  GIF, PyAV's libvpx-vp9 at its default rate), beside ours: bytes, time and whether the
  file meets its platform's cap.
- batch: ``facesdk pack --batch``'s code path, six jobs (one per emotion) for
  WhatsApp and Telegram, with one worker and with two, against running them one after
  another in this process. Printed: jobs per second and the ratios.
"""

from __future__ import annotations

import io
import json
import time
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import pytest
from PIL import Image

import facesdk
from facesdk import batch
from facesdk.expressions import default_library
from facesdk.messaging import FrameStyle, package
from facesdk.messaging.encode import encode
from facesdk.messaging.frames import Frames, clip_times_ms, render_clip
from facesdk.messaging.rules import PLATFORMS, Rule

from .timing import median_time

pytestmark = pytest.mark.bench

GOAL_S = 3.0
DEFAULT = ["whatsapp", "telegram", "imessage", "signal", "discord", "glb"]


@pytest.fixture(scope="module")
def face(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facesdk.sample import photographed_subject

    sample = photographed_subject(7)
    rec = facesdk.reconstruct(sample.subject.marks)
    model = facesdk.adapt(rec)
    texture = facesdk.build_texture(model, rec.views, sample.photos, size=1024)
    path = tmp_path_factory.mktemp("bench-messaging") / "face.glb"
    model.with_texture(texture).with_expressions().write_glb(path)
    return path


@pytest.fixture(scope="module")
def frames(face: Path) -> tuple[Any, Frames]:
    model = facesdk.load_model(face)
    clip = default_library().clips["joy"]
    style = FrameStyle()
    times = clip_times_ms(clip.duration, style.fps)
    weights = clip.weights_at([t / 1000 for t in times])
    return model, render_clip(model, weights, times, round(clip.duration * 1000), 618)


def test_one_expression_for_six_platforms(face: Path, frames: tuple[Any, Frames]) -> None:
    data = face.read_bytes()
    package(data, "joy", DEFAULT)  # warm: imports, caches of this process
    total = median_time(lambda: package(data, "joy", DEFAULT), 3)
    load = median_time(lambda: facesdk.load_model(data), 3)
    model, fr = frames
    clip = default_library().clips["joy"]
    style = FrameStyle()
    times = clip_times_ms(clip.duration, style.fps)
    weights = clip.weights_at([t / 1000 for t in times])
    render = median_time(lambda: render_clip(model, weights, times, 2000, 618, style=style), 2)
    print(
        f"\none expression, six platforms: {total:.2f} s (goal {GOAL_S:.0f} s, ratio "
        f"{total / GOAL_S:.2f}); reading the model {load:.2f} s, rendering "
        f"{fr.count} frames at 618² {render:.2f} s"
    )
    serial = 0.0
    for platform in DEFAULT:
        for rule in PLATFORMS[platform]:
            if rule.format == "glb":
                continue
            fresh = Frames(fr.rgba, fr.times_ms, fr.duration_ms, fr.loop)  # resampling counted
            t0 = time.perf_counter()
            out = encode(rule, fresh)
            dt = time.perf_counter() - t0
            serial += dt
            print(f"  {rule.label:28s} {dt * 1000:6.0f} ms  {len(out.data) / 1e3:6.0f} KB")
    print(
        f"  encoders one after another {serial:.2f} s; in package's threads "
        f"{total - load - render:.2f} s"
    )
    assert total > 0


def _peer(rule: Rule, frames: Frames) -> bytes:
    """The file a developer's first attempt writes: each library's defaults."""
    stack = frames.at(rule.width, rule.height)
    images = [Image.fromarray(f, "RGBA") for f in stack]
    out = io.BytesIO()
    if rule.format == "webm":
        with av.open(out, "w", format="webm") as c:
            s = c.add_stream("libvpx-vp9", rate=Fraction(1000, frames.durations_ms[0]))
            s.width, s.height, s.pix_fmt = rule.width, rule.height, "yuva420p"
            for f in stack:
                for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgba")):
                    c.mux(p)
            for p in s.encode(None):
                c.mux(p)
        return out.getvalue()
    fmt = {"webp": "WEBP", "apng": "PNG", "gif": "GIF"}[rule.format]
    images[0].save(
        out,
        format=fmt,
        save_all=True,
        append_images=images[1:],
        duration=list(frames.durations_ms),
        loop=0,
    )
    return out.getvalue()


def test_beside_each_librarys_defaults(frames: tuple[Any, Frames]) -> None:
    _, fr = frames
    print("\nfile                         ours (KB, ms, cap)   defaults (KB, ms, cap)  bytes")
    for platform in ("whatsapp", "telegram", "signal", "discord", "imessage"):
        for rule in PLATFORMS[platform]:
            if not rule.animated:
                continue
            fresh = Frames(fr.rgba, fr.times_ms, fr.duration_ms, fr.loop)
            fresh.at(rule.width, rule.height)  # resampling not counted for either
            t0 = time.perf_counter()
            ours = encode(rule, fresh).data
            t1 = time.perf_counter()
            theirs = _peer(rule, fresh)
            t2 = time.perf_counter()

            def ok(n: int, rule: Rule = rule) -> str:
                return "ok" if n <= rule.max_bytes else "OVER"

            print(
                f"  {rule.label:26s} {len(ours) / 1e3:6.0f} {1e3 * (t1 - t0):5.0f} "
                f"{ok(len(ours)):4s}   {len(theirs) / 1e3:6.0f} {1e3 * (t2 - t1):5.0f} "
                f"{ok(len(theirs)):4s}   {len(ours) / len(theirs):.2f}"
            )
            assert len(ours) <= rule.max_bytes


def test_batch_keeps_both_cores_busy(face: Path, tmp_path: Path) -> None:
    jobs = tmp_path / "jobs.jsonl"
    names = list(default_library().clips)
    jobs.write_text(
        "".join(
            json.dumps(
                {"id": f"j{k}", "model": str(face), "clip": n, "platforms": "whatsapp,telegram"}
            )
            + "\n"
            for k, n in enumerate(names)
        )
    )
    data = face.read_bytes()
    package(data, "joy", "whatsapp,telegram", threads=1)  # warm
    t0 = time.perf_counter()
    for n in names:
        package(data, n, "whatsapp,telegram", threads=1).write(tmp_path / "serial" / n)
    serial = time.perf_counter() - t0
    rates = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        results = list(batch.run(jobs, tmp_path / f"w{workers}", workers=workers))
        dt = time.perf_counter() - t0
        assert all(r.ok for r in results), [r.error for r in results]
        rates[workers] = len(names) / dt
    base = len(names) / serial
    print(
        f"\nbatch of {len(names)} jobs: one process {base:.2f} jobs/s; 1 worker "
        f"{rates[1]:.2f} jobs/s ({rates[1] / base:.2f}x); 2 workers {rates[2]:.2f} jobs/s "
        f"({rates[2] / base:.2f}x)"
    )
