"""Batch work (facesdk.batch) side by side with one process running the jobs in turn.

Run with ``make bench``. The jobs are the sample person's (seed 7) five JPEG photos and
marks, each job a build (default detail, 2048² texture, 1024² in the GLB) chained to a
pack of ``joy`` for WhatsApp and Telegram: what a backend does for a new user.

- throughput: four such jobs in this process one after another (``engine="serial"``),
  then through the local pool with one and with two workers, and as Ray tasks on a
  local Ray instance of 2 CPUs (started before the clock, its start-up printed apart).
  Printed: jobs per second and each one's ratio to the single process.
- one user's cost: a build with six clips for every platform, in a fresh worker:
  wall and CPU seconds, the worker's peak memory, the bytes written; then a build alone
  and a pack alone, each in a fresh worker, with their peaks against the goals (a
  build under 600 MB, a pack job under 300 MB), for the photos at 3 MP and at 12 MP:
  each as the default pool runs it (one worker per core, a core's threads each) and
  with every core's threads in the one worker.
"""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path
from typing import Any

import pytest

from facesdk import batch

pytestmark = pytest.mark.bench

PLATFORMS = ["whatsapp", "telegram", "imessage", "signal", "discord", "gif", "glb"]


def _person(folder: Path, size: tuple[int, int]) -> Path:
    from facesdk.sample import photographed_subject

    return photographed_subject(7, image_size=size).write_photos(folder)


@pytest.fixture(scope="module")
def person(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _person(tmp_path_factory.mktemp("bench-batch") / "3mp", (1512, 2016))


def _user_job(ident: str, marks: Path, clips: Any = ("joy",), platforms: Any = None) -> dict:
    return {
        "id": ident,
        "build": {"marks": str(marks)},
        "pack": {
            "clips": clips if clips == "all" else list(clips),
            "platforms": platforms or ["whatsapp", "telegram"],
        },
    }


def _rate(jobs: list[dict], out: Path, **kwargs: Any) -> float:
    t0 = time.perf_counter()
    results = list(batch.run(jobs, out, **kwargs))
    dt = time.perf_counter() - t0
    assert all(r.status == "ok" for r in results), [r.error for r in results]
    return len(jobs) / dt


def test_batch_throughput(person: Path, tmp_path: Path) -> None:
    import ray

    jobs = [_user_job(f"u{k}", person) for k in range(4)]
    # Warm this process (imports, the head's data) as a long-lived backend would be.
    list(batch.run(jobs[:1], tmp_path / "warm", engine="serial"))
    rates = {"one process": _rate(jobs, tmp_path / "serial", engine="serial")}
    rates["local, 1 worker"] = _rate(jobs, tmp_path / "l1", workers=1)
    rates["local, 2 workers"] = _rate(jobs, tmp_path / "l2", workers=2)
    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    start = time.perf_counter() - t0
    try:
        rates["Ray, 2 CPUs"] = _rate(jobs, tmp_path / "ray", engine="ray")
    finally:
        ray.shutdown()
    base = rates["one process"]
    print(f"\nbatch of {len(jobs)} users (build + joy for WhatsApp and Telegram):")
    for name, rate in rates.items():
        print(f"  {name:17s} {rate:.3f} jobs/s  {rate / base:.2f}x")
    print(f"  (Ray's local instance took {start:.1f} s to start, not counted)")
    assert rates["local, 2 workers"] > rates["local, 1 worker"]


def _fresh(job: dict, out: Path, workers: int = 1) -> tuple[batch.JobResult, float]:
    """The job in a fresh worker process of a pool of ``workers`` (each worker's native
    threads and encoders get its share of the cores): its result and the CPU seconds it
    used."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    [r] = list(batch.run([job], out, workers=workers))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert r.status == "ok", r.error
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return r, cpu


def test_one_users_cost_and_peak_memory(person: Path, tmp_path: Path) -> None:
    r, cpu = _fresh(_user_job("user", person, "all", PLATFORMS), tmp_path / "user")
    print(
        f"\none user (build + six clips for {len(PLATFORMS)} platforms): {r.seconds:.1f} s "
        f"wall, {cpu:.1f} CPU s, peak {r.peak_rss_mb:.0f} MB, {r.files} files, "
        f"{r.bytes / 1e6:.2f} MB written"
    )
    print("  stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in r.stages.items()))
    twelve = _person(tmp_path / "12mp", (3024, 4032))
    # Memory is what caps the workers per machine, so each job is measured as the
    # default pool runs it (one worker per core, each with one core's threads), and with
    # the whole machine's threads too.
    cores = os.cpu_count() or 1
    peaks = {}
    for label, marks in (("3 MP", person), ("12 MP", twelve)):
        for workers in (cores, 1):
            b, cpu = _fresh(
                {"id": "b", "build": {"marks": str(marks)}},
                tmp_path / f"b{label}{workers}",
                workers,
            )
            name = f"build, {label} photos, {cores // workers} thr"
            peaks[name] = (b.peak_rss_mb, b.seconds, cpu, 600)
    model = tmp_path / "user" / "user" / "face.glb"
    for workers in (cores, 1):
        p, cpu = _fresh(
            {"id": "p", "pack": {"model": str(model), "all": True, "platforms": PLATFORMS}},
            tmp_path / f"p{workers}",
            workers,
        )
        peaks[f"pack, 6 clips x 7 platf., {cores // workers} thr"] = (
            p.peak_rss_mb,
            p.seconds,
            cpu,
            300,
        )
    print(f"peak memory of one job in a fresh worker (goal), {cores} cores:")
    for name, (peak, wall, cpu, goal) in peaks.items():
        print(
            f"  {name:36s} {peak:6.0f} MB ({goal} MB: {peak / goal:.2f}x)  "
            f"{wall:5.1f} s wall, {cpu:5.1f} CPU s"
        )
