"""``facesdk batch`` (facesdk.batch): the jobs format, the engines, resuming, faults.

The subject is the sample's photographed person at 1 MP with the phone-sized head, so a
build job takes a few seconds. Every output is checked against its ``job.json`` (sizes
and SHA-256), the same jobs are run through the local pool, Ray and this process and
their files compared byte for byte, and workers are killed by their pid in the middle
of a job.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from facesdk import batch
from facesdk.batch._jobs import parse_job
from facesdk.errors import BatchError

PHOTO_SIZE = (756, 1008)
BUILD = {"detail": "phone", "texture_size": 256, "glb_texture_size": 256, "outlines": False}


@pytest.fixture(scope="module")
def person(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A marks.json and its five JPEG photos."""
    from facesdk.sample import photographed_subject

    folder = tmp_path_factory.mktemp("person")
    return photographed_subject(5, image_size=PHOTO_SIZE).write_photos(folder)


@pytest.fixture(scope="module")
def face(person: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A face.glb built by a serial batch job."""
    out = tmp_path_factory.mktemp("face")
    [r] = batch.run([{"id": "f", "build": {"marks": str(person), **BUILD}}], out, engine="serial")
    assert r.status == "ok", r.error
    return out / "f" / "face.glb"


def jobs_file(folder: Path, jobs: list[Any]) -> Path:
    path = folder / "jobs.jsonl"
    path.write_text("".join((j if isinstance(j, str) else json.dumps(j)) + "\n" for j in jobs))
    return path


def verified(folder: Path) -> dict[str, bytes]:
    """Every file of a job's folder, after checking each against its job.json (and that
    the folder holds nothing else)."""
    manifest = json.loads((folder / "job.json").read_text())
    assert manifest["format"] == "facesdk-job" and manifest["version"] == 1
    files = {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in folder.rglob("*")
        if p.is_file() and p.name != "job.json"
    }
    assert sorted(files) == [e["name"] for e in manifest["files"]]
    for e in manifest["files"]:
        data = files[e["name"]]
        assert len(data) == e["size"] and hashlib.sha256(data).hexdigest() == e["sha256"]
    files["job.json"] = (folder / "job.json").read_bytes()
    return files


def no_leftovers(out: Path) -> None:
    assert not (out / ".facesdk-staging").exists()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name or p.name.startswith(".")]


# ------------------------------------------------------------------------- the format


def test_jobs_are_checked_field_by_field(tmp_path: Path) -> None:
    base = tmp_path
    job = parse_job(
        {"id": "u1", "build": {"marks": "u1/marks.json"}, "pack": {"all": True}}, "j:1", base=base
    )
    assert job.build is not None and job.build["marks"] == str(base / "u1" / "marks.json")
    assert job.build["previews"] is False and job.build["texture_size"] == 2048
    assert job.pack == {"clips": "all", "platforms": ["whatsapp"]}
    short = parse_job({"id": "u2", "model": "s3://b/u2.glb", "clip": "joy"}, "j:2", base=base)
    assert short.build is None and short.pack is not None
    assert short.pack["model"] == "s3://b/u2.glb" and short.pack["clips"] == ["joy"]
    # The digest follows the settings, not the key order or defaults spelt out.
    same = parse_job({"model": "s3://b/u2.glb", "clips": ["joy"], "id": "u2"}, "j", base=base)
    assert same.digest == short.digest
    other = parse_job({"id": "u2", "model": "s3://b/u2.glb", "clip": "fear"}, "j", base=base)
    assert other.digest != short.digest
    bad = {
        '"x"': "a job must be a JSON object",
        '{"id": "../up", "model": "m.glb", "clip": "joy"}': "j:9: id:",
        '{"id": "a"}': "nothing to do",
        '{"id": "a", "version": 2, "pack": {}}': "version",
        '{"id": "a", "build": {}}': "build.marks: missing",
        '{"id": "a", "build": {"marks": "m", "texture_size": 1000}}': "power of two",
        '{"id": "a", "build": {"marks": "m", "detail": "ultra"}}': "build.detail",
        '{"id": "a", "build": {"marks": "m", "outlines": "yes"}}': "build.outlines",
        '{"id": "a", "build": {"marks": "m", "eyelids": 1}}': "build.eyelids",
        '{"id": "a", "build": {"marks": "m", "irises": "no"}}': "build.irises",
        '{"id": "a", "build": {"marks": "m", "surface": 0}}': "build.surface",
        '{"id": "a", "build": {"marks": "m", "registration": 1}}': "build.registration",
        '{"id": "a", "build": {"marks": "m", "colour": 1}}': "unknown key 'colour'",
        '{"id": "a", "build": {"marks": "m"}, "pack": {"model": "x.glb", "clip": "joy"}}': (
            "pack.model: a job that builds"
        ),
        '{"id": "a", "pack": {"clip": "joy"}}': "pack.model: missing",
        '{"id": "a", "pack": {"model": "m.glb"}}': "pack.clips",
        '{"id": "a", "pack": {"model": "m.glb", "clips": []}}': "pack.clips",
        '{"id": "a", "pack": {"model": "m.glb", "clip": "joy", "platforms": 3}}': (
            "pack.platforms"
        ),
        '{"id": "a", "model": "m.glb", "clip": "joy", "build": 1}': "unknown keys 'clip', 'model'",
    }
    for text, needle in bad.items():
        with pytest.raises(BatchError) as err:
            parse_job(json.loads(text), "j:9", base=base)
        assert needle in str(err.value) and "\n" not in str(err.value), (text, err.value)


def test_bad_lines_and_arguments_get_one_line_each(tmp_path: Path, face: Path) -> None:
    good = {"id": "ok", "pack": {"model": str(face), "clip": "joy", "platforms": "gif"}}
    path = jobs_file(
        tmp_path,
        [good, "{oops", json.dumps({"id": "ok", "model": "x.glb", "clip": "joy"}), "[1, 2]"],
    )
    results = {r.line: r for r in batch.run(path, tmp_path / "out", engine="serial")}
    assert results[1].status == "ok"
    assert results[2].status == "failed" and results[2].error.startswith(f"{path}:2: not JSON")
    assert "used by line 1" in results[3].error
    assert "must be a JSON object" in results[4].error
    verified(tmp_path / "out" / "ok")
    for kwargs, needle in (
        ({"engine": "spark"}, "engine"),
        ({"workers": 0}, "workers"),
        ({"retries": -1}, "retries"),
        ({"address": "ray://h:1"}, "address: only for engine ray"),
    ):
        with pytest.raises(BatchError, match=needle):
            batch.run(path, tmp_path / "out", **kwargs)
    with pytest.raises(BatchError, match=r"nowhere\.jsonl"):
        batch.run(tmp_path / "nowhere.jsonl", tmp_path / "out")
    (tmp_path / "file").write_text("x")
    with pytest.raises(BatchError, match="not a folder"):
        batch.run(path, tmp_path / "file")
    with pytest.raises(BatchError, match=r"not installed|not a usable"):
        batch.run(path, "nosuchproto://bucket/x")


def test_the_jobs_file_is_streamed_not_read_whole(tmp_path: Path) -> None:
    pulled = 0

    def jobs() -> Iterator[dict[str, Any]]:
        nonlocal pulled
        for k in range(10_000):
            pulled += 1
            yield {"id": f"j{k}", "pack": {"model": str(tmp_path / "none.glb"), "clip": "joy"}}

    results = batch.run(jobs(), tmp_path / "out", engine="local", workers=2)
    first = next(results)
    assert first.status == "failed" and "none.glb" in first.error
    assert pulled <= 2 * 2 + 1  # one job running and one waiting per worker
    results.close()


# ------------------------------------------------------------------------- the engines


def _mixed_jobs(person: Path, face: Path) -> list[dict[str, Any]]:
    return [
        {
            "id": "chained",
            "build": {"marks": str(person), **BUILD},
            "pack": {"clips": ["joy"], "platforms": ["whatsapp", "telegram"]},
        },
        {"id": "pack-only", "pack": {"model": str(face), "clip": "surprise", "platforms": "gif"}},
        {"id": "broken", "pack": {"model": str(face.parent / "missing.glb"), "clip": "joy"}},
    ]


def test_every_engine_writes_the_same_bytes(tmp_path: Path, person: Path, face: Path) -> None:
    jobs = jobs_file(tmp_path, _mixed_jobs(person, face))
    outputs = {}
    for engine in ("local", "ray", "serial"):
        out = tmp_path / engine
        results = {r.id: r for r in batch.run(jobs, out, engine=engine, workers=2)}
        assert results["chained"].status == "ok", results["chained"].error
        assert results["pack-only"].status == "ok", results["pack-only"].error
        assert results["broken"].status == "failed"
        assert "pack.model" in results["broken"].error and "missing.glb" in results["broken"].error
        assert not (out / "broken").exists()
        stages = results["chained"].stages
        assert {"adapt", "texture", "export", "pack", "commit"} <= set(stages), stages
        outputs[engine] = {ident: verified(out / ident) for ident in ("chained", "pack-only")}
        no_leftovers(out)
    chained = outputs["local"]["chained"]
    assert {"face.glb", "reconstruction.json", "texture.png", "manifest.json"} <= set(chained)
    assert {"whatsapp/joy.webp", "telegram/joy.webm", "telegram/joy.webp"} <= set(chained)
    for engine in ("ray", "serial"):
        for ident, files in outputs["local"].items():
            other = outputs[engine][ident]
            assert sorted(other) == sorted(files), (engine, ident)
            differ = [n for n in files if files[n] != other[n]]
            assert not differ, (engine, ident, differ)


def test_a_rerun_does_only_what_is_missing(tmp_path: Path, face: Path) -> None:
    jobs = [
        {"id": f"p{k}", "pack": {"model": str(face), "clip": clip, "platforms": "gif"}}
        for k, clip in enumerate(("joy", "fear", "anger"))
    ]
    path = jobs_file(tmp_path, jobs)
    out = tmp_path / "out"
    assert {r.status for r in batch.run(path, out, workers=2)} == {"ok"}
    first = {j["id"]: verified(out / j["id"]) for j in jobs}
    assert {r.status for r in batch.run(path, out, workers=2)} == {"skipped"}
    # A damaged file, a missing file, a changed job: those three are done again.
    gif = out / "p0" / "gif" / "joy.gif"
    gif.write_bytes(gif.read_bytes()[:-10])
    (out / "p1" / "manifest.json").unlink()
    jobs[2]["pack"]["platforms"] = "gif,glb"
    path = jobs_file(tmp_path, [*jobs, {"id": "p3", "model": str(face), "clip": "joy"}])
    statuses = {r.id: r.status for r in batch.run(path, out, workers=2)}
    assert statuses == {"p0": "ok", "p1": "ok", "p2": "ok", "p3": "ok"}
    assert verified(out / "p0") == first["p0"] and verified(out / "p1") == first["p1"]
    assert "glb/anger.glb" in verified(out / "p2")
    assert {r.status for r in batch.run(path, out, workers=1)} == {"skipped"}
    no_leftovers(out)


def test_memory_and_file_urls(tmp_path: Path, person: Path, face: Path) -> None:
    import fsspec

    fs = fsspec.filesystem("memory")
    url = "memory://facesdk-test/out"
    jobs = [
        {"id": "m1", "pack": {"model": face.as_uri(), "clip": "joy", "platforms": "gif"}},
        {"id": "m2", "model": str(face), "clip": "fear", "platforms": "gif"},
    ]
    for engine in ("local", "serial"):
        with contextlib.suppress(FileNotFoundError):
            fs.rm("/facesdk-test", recursive=True)
        results = list(batch.run(jobs, url, engine=engine, workers=2))
        assert [r.status for r in results] == ["ok", "ok"], [r.error for r in results]
        manifest = json.loads(fs.cat_file("/facesdk-test/out/m1/job.json"))
        for e in manifest["files"]:
            data = fs.cat_file(f"/facesdk-test/out/m1/{e['name']}")
            assert hashlib.sha256(data).hexdigest() == e["sha256"]
        assert {r.status for r in batch.run(jobs, url, engine=engine, workers=2)} == {"skipped"}
    # The marks and photos read through a URL: file:// is read by every worker.
    r = next(
        batch.run(
            [{"id": "u", "build": {"marks": person.as_uri(), **BUILD}}],
            tmp_path / "urls",
            workers=1,
        )
    )
    assert r.status == "ok", r.error
    assert verified(tmp_path / "urls" / "u")["face.glb"][:4] == b"glTF"


# ----------------------------------------------------------------------------- faults


def _kill_after(pid: int, seconds: float) -> None:
    def go() -> None:
        time.sleep(seconds)
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)

    threading.Thread(target=go, daemon=True).start()


def test_a_killed_worker_costs_only_its_job(tmp_path: Path, person: Path, face: Path) -> None:
    jobs = [
        {"id": "victim", "build": {"marks": str(person), **BUILD}, "pack": {"clip": "joy"}},
        *(
            {"id": f"p{k}", "pack": {"model": str(face), "clip": c, "platforms": "gif"}}
            for k, c in enumerate(("joy", "fear", "sadness"))
        ),
    ]
    killed: list[int] = []

    def on_start(event: batch.Started) -> None:
        if event.id == "victim" and event.attempt == 1:
            killed.append(event.pid)
            _kill_after(event.pid, 1.5)  # in the middle of the build

    out = tmp_path / "out"
    results = {r.id: r for r in batch.run(jobs, out, workers=2, on_start=on_start)}
    assert killed and all(r.status == "ok" for r in results.values()), results
    assert results["victim"].attempts == 2 and results["p0"].attempts == 1
    assert results["victim"].worker != f"{os.uname().nodename}:{killed[0]}"
    for ident in results:
        verified(out / ident)
    no_leftovers(out)

    # With no retries the job is reported, nothing of it is left, the others are done.
    def always(event: batch.Started) -> None:
        if event.id == "victim":
            _kill_after(event.pid, 1.0)

    out = tmp_path / "once"
    results = {r.id: r for r in batch.run(jobs, out, workers=2, retries=0, on_start=always)}
    assert results["victim"].status == "failed", results["victim"]
    assert "worker running it died (signal 9)" in results["victim"].error
    assert not (out / "victim").exists()
    assert all(results[f"p{k}"].status == "ok" for k in range(3))
    no_leftovers(out)
    # The rerun does the one job that is missing.
    statuses = {r.id: r.status for r in batch.run(jobs, out, workers=2)}
    assert statuses == {"victim": "ok", "p0": "skipped", "p1": "skipped", "p2": "skipped"}


def _ray_workers_running(task: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                if (entry / "cmdline").read_bytes().startswith(f"ray::{task}".encode()):
                    pids.append(int(entry.name))
    return pids


def test_ray_retries_a_job_whose_worker_died(tmp_path: Path, person: Path, face: Path) -> None:
    jobs = [
        {"id": "victim", "build": {"marks": str(person), **BUILD}},
        {"id": "other", "pack": {"model": str(face), "clip": "joy", "platforms": "gif"}},
    ]
    killed: list[int] = []

    def hunter() -> None:
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            pids = _ray_workers_running("start")
            if pids:
                time.sleep(1.0)  # into the build
                for pid in pids:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
                        killed.append(pid)
            time.sleep(0.05)

    thread = threading.Thread(target=hunter, daemon=True)
    thread.start()
    out = tmp_path / "out"
    results = {r.id: r for r in batch.run(jobs, out, engine="ray", workers=2)}
    thread.join(5)
    assert killed, "no Ray worker was seen running the build"
    assert all(r.status == "ok" for r in results.values()), results
    for ident in results:
        verified(out / ident)
    no_leftovers(out)


def test_missing_and_truncated_photos(tmp_path: Path, person: Path, face: Path) -> None:
    doc = json.loads(person.read_text())
    for name, damage in (("missing", "gone"), ("truncated", "cut")):
        folder = tmp_path / name
        (folder / "photos").mkdir(parents=True)
        for img in doc["images"]:
            data = (person.parent / img["file"]).read_bytes()
            if img["view"] == "left":
                if damage == "cut":
                    (folder / img["file"]).write_bytes(data[: len(data) // 3])
            else:
                (folder / img["file"]).write_bytes(data)
        (folder / "marks.json").write_text(json.dumps(doc))
    jobs = [
        {"id": "missing", "build": {"marks": str(tmp_path / "missing" / "marks.json"), **BUILD}},
        {"id": "cut", "build": {"marks": str(tmp_path / "truncated" / "marks.json"), **BUILD}},
        {"id": "good", "pack": {"model": str(face), "clip": "joy", "platforms": "gif"}},
    ]
    out = tmp_path / "out"
    results = {r.id: r for r in batch.run(jobs, out, workers=2)}
    assert results["good"].status == "ok"
    for ident in ("missing", "cut"):
        r = results[ident]
        assert r.status == "failed" and "left.jpg" in r.error and "\n" not in r.error, r.error
        assert not (out / ident).exists()
    verified(out / "good")
    no_leftovers(out)


@contextlib.contextmanager
def _tmpfs(where: Path, options: str) -> Iterator[Path]:
    where.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
        check=False,
        capture_output=True,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.decode().strip()})")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.mark.skipif(sys.platform != "linux" or os.geteuid() != 0, reason="mounts a tmpfs")
def test_a_full_or_read_only_output(tmp_path: Path, face: Path) -> None:
    jobs = [
        {"id": f"p{k}", "pack": {"model": str(face), "clip": c, "platforms": "gif,glb"}}
        for k, c in enumerate(("joy", "fear"))
    ]
    with _tmpfs(tmp_path / "full", "size=600k") as full:
        results = list(batch.run(jobs, full, workers=2))
        assert len(results) == 2
        for r in results:
            if r.status == "ok":
                verified(full / r.id)
            else:
                assert "No space left on device" in r.error and str(full / r.id) in r.error
                assert not (full / r.id).exists()
        assert any(r.status == "failed" for r in results)
        no_leftovers(full)
    with _tmpfs(tmp_path / "ro", "ro,size=1m") as ro:
        results = list(batch.run(jobs, ro, workers=2))
        assert all(r.status == "failed" and "Read-only file system" in r.error for r in results), (
            results
        )
        assert not list(ro.iterdir())


def test_cli_batch(tmp_path: Path, face: Path) -> None:
    jobs = jobs_file(
        tmp_path,
        [
            {"id": "a", "pack": {"model": str(face), "clip": "joy", "platforms": "gif"}},
            {"id": "b", "pack": {"model": "nowhere.glb", "clip": "joy"}},
        ],
    )
    cmd = [sys.executable, "-m", "facesdk.cli", "batch", str(jobs), "-o", str(tmp_path / "out")]
    r = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    assert {d["id"]: d["status"] for d in lines} == {"a": "ok", "b": "failed"}
    assert lines[0].keys() >= {"stages", "seconds", "error", "attempts", "peak_rss_mb"}
    assert "Traceback" not in r.stderr and "2 jobs" in r.stderr and "1 failed" in r.stderr
    jobs.write_text(jobs.read_text().splitlines()[0] + "\n")
    r = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and json.loads(r.stdout)["status"] == "skipped", r.stderr
    r = subprocess.run([*cmd, "--engine", "spark"], check=False, capture_output=True, text=True)
    assert r.returncode == 2 and "spark" in r.stderr and "Traceback" not in r.stderr
    # Through Ray: the same lines, and on stderr only facesdk's summary, not Ray's log.
    out = [*cmd[:-1], str(tmp_path / "ray"), "--engine", "ray", "--workers", "1"]
    r = subprocess.run(out, check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and json.loads(r.stdout)["status"] == "ok", r.stderr
    said = r.stderr.strip().splitlines()
    assert len(said) == 1 and said[0].startswith("facesdk batch: 1 job in"), r.stderr


def test_ray_keeps_its_log_off_the_callers_stderr(
    tmp_path: Path, face: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """Starting a local Ray instance prints nothing of Ray's between the results."""
    job = {"id": "r", "pack": {"model": str(face), "clip": "joy", "platforms": "gif"}}
    [r] = list(batch.run([job], tmp_path / "out", engine="ray", workers=1))
    assert r.status == "ok", r.error
    err = capfd.readouterr().err
    assert "Ray instance" not in err and " INFO " not in err, err
