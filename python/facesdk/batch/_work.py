"""One job's work, the same whichever engine runs it: build (marks and photos → a
model), pack (a model → stickers for each platform), commit (the files and ``job.json``).

A job runs in two halves so that an engine may run them as two tasks and pass the built
model between them through its object store (:mod:`facesdk.batch._ray`): :func:`start`
checks whether the job is done already and builds; :func:`finish` packs and commits.
Neither raises for a bad job: its result carries the one-line reason.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import BatchError, FaceSdkError
from ._jobs import Job, is_url
from ._store import Store

__all__ = ["Feed", "JobResult", "Started", "finish", "run_job", "start"]


@dataclass(frozen=True)
class JobResult:
    """What became of one job.

    Attributes
    ----------
    id, line
        The job's id and its line in the jobs file (0 when not from a file).
    status
        ``ok`` (done now), ``skipped`` (done before, verified against its ``job.json``)
        or ``failed``.
    error
        The one-line reason a job failed, naming the file and the field.
    seconds
        Wall time of the job (all attempts' last one), and ``stages`` per stage: the
        build's (``load``, ``reconstruct``, ``adapt``, ``texture``, ``expressions``,
        ``previews``, ``export``), ``pack`` and ``commit``.
    files, bytes
        How many files the job's folder holds and their total size (``job.json`` aside).
    attempts
        How many times the job was started (more than one when a worker died).
    worker
        The process that ran the job's last stage (``host:pid``); ``peak_rss_mb`` its
        peak memory so far, which bounds what one job of this kind needs.
    """

    id: str
    status: str
    line: int = 0
    error: str = ""
    seconds: float = 0.0
    stages: dict[str, float] = field(default_factory=dict)
    files: int = 0
    bytes: int = 0
    attempts: int = 1
    worker: str = ""
    peak_rss_mb: float = 0.0

    @property
    def ok(self) -> bool:
        """Whether the job's outputs are complete (done now or before)."""
        return self.status in ("ok", "skipped")

    def to_dict(self) -> dict[str, Any]:
        """The result line's fields (docs/FORMATS.md, "Batch results")."""
        return {
            "id": self.id,
            "line": self.line,
            "status": self.status,
            "error": self.error,
            "seconds": round(self.seconds, 3),
            "stages": {k: round(v, 3) for k, v in self.stages.items()},
            "files": self.files,
            "bytes": self.bytes,
            "attempts": self.attempts,
            "worker": self.worker,
            "peak_rss_mb": round(self.peak_rss_mb, 1),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), ensure_ascii=False)

    def again(self, **changes: Any) -> JobResult:
        fields = self.__dict__ | changes
        return JobResult(**fields)


@dataclass(frozen=True)
class Started:
    """Event: an engine handed a job to a worker (``on_start`` of :func:`facesdk.batch.run`)."""

    id: str
    attempt: int
    worker: str
    pid: int


def worker_name() -> str:
    return f"{os.uname().nodename}:{os.getpid()}"


def reset_peak() -> None:
    """Start this process's peak-memory count afresh (Linux: ``clear_refs`` 5), so that
    a worker reports each job's own peak rather than the largest job's so far."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def peak_rss_mb() -> float:
    """This process's peak resident memory since :func:`reset_peak` (MB)."""
    # VmHWM, not ru_maxrss: a spawned process's ru_maxrss starts at its parent's.
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1 << 20) if sys.platform == "darwin" else peak / 1024


def failed(
    job: Job, message: str, *, seconds: float = 0.0, stages: dict[str, float] | None = None
) -> JobResult:
    line = " ".join(message.split())
    if not line.startswith(job.where):
        line = f"{job.where}: {line}"
    return JobResult(
        job.id,
        "failed",
        job.line,
        line,
        seconds,
        dict(stages or {}),
        worker=worker_name(),
        peak_rss_mb=peak_rss_mb(),
    )


def done(
    job: Job,
    status: str,
    manifest: dict[str, Any],
    seconds: float = 0.0,
    stages: dict[str, float] | None = None,
) -> JobResult:
    """The result of a job whose files are all there, as ``manifest`` lists them."""
    entries = manifest["files"]
    return JobResult(
        job.id,
        status,
        job.line,
        seconds=seconds,
        stages=dict(stages or {}),
        files=len(entries),
        bytes=sum(int(e["size"]) for e in entries),
        worker=worker_name(),
        peak_rss_mb=peak_rss_mb(),
    )


@dataclass
class Half:
    """What :func:`start` hands to :func:`finish`: the build's files (the model among
    them), the stage times so far, or the job's final result when it ended there."""

    files: dict[str, bytes]
    stages: dict[str, float]
    seconds: float
    result: JobResult | None = None
    peak_mb: float = 0.0


class _Clock:
    """Stage times from a ``progress`` callback that names each stage as it starts."""

    def __init__(self, stages: dict[str, float], first: str) -> None:
        self.stages = stages
        self.name = first
        self.t = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.stages[self.name] = self.stages.get(self.name, 0.0) + now - self.t
        self.name, self.t = name, now

    def stop(self) -> None:
        self("")
        self.stages.pop("", None)


def _fetch(url: str, what: str) -> bytes:
    try:
        import fsspec  # noqa: PLC0415

        with fsspec.open(url, "rb") as handle:
            return bytes(handle.read())
    except ImportError as exc:
        raise BatchError(
            f"{what}: {url}: this kind of URL needs a package that is not installed ({exc})"
        ) from None
    except FileNotFoundError:
        raise BatchError(f"{what}: {url}: no such file") from None
    except Exception as exc:
        raise BatchError(f"{what}: {url}: cannot be read ({' '.join(str(exc).split())})") from None


def _local_marks(url: str, folder: Path) -> Path:
    """A marks file at a URL, with the photos and masks it names (relative to it),
    copied into ``folder``; the copy's path."""
    data = _fetch(url, "build.marks")
    try:
        doc = json.loads(data)
    except ValueError as exc:
        raise BatchError(f"build.marks: {url}: not JSON ({exc})") from None
    base = url.rsplit("/", 1)[0]
    images = doc.get("images") if isinstance(doc, dict) else None
    for k, image in enumerate(images if isinstance(images, list) else []):
        for key in ("file", "mask"):
            name = image.get(key) if isinstance(image, dict) else None
            if not isinstance(name, str) or not name:
                continue
            if is_url(name) or name.startswith("/") or ".." in name.split("/"):
                raise BatchError(
                    f"build.marks: {url}: images[{k}].{key}: must be a path relative to "
                    "the marks file"
                )
            target = folder / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(_fetch(f"{base}/{name}", f"images[{k}].{key}"))
    path = folder / "marks.json"
    path.write_bytes(data)
    return path


def _read_folder(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _build(job: Job, stages: dict[str, float]) -> dict[str, bytes]:
    from ..pipeline import build  # noqa: PLC0415

    spec = job.build
    assert spec is not None
    clock = _Clock(stages, "load")
    with tempfile.TemporaryDirectory(prefix="facesdk-job-") as tmp:
        marks = spec["marks"]
        if is_url(marks):
            marks = str(_local_marks(marks, Path(tmp) / "in"))
        out = Path(tmp) / "out"
        build(
            marks,
            out,
            texture_size=spec["texture_size"],
            glb_texture_size=spec["glb_texture_size"],
            detail=spec["detail"],
            outlines=spec["outlines"],
            surface=spec["surface"],
            eyelids=spec["eyelids"],
            irises=spec["irises"],
            registration=spec["registration"],
            previews=spec["previews"],
            refine=spec["refine"],
            force=spec["force"],
            ipd_mm=spec["ipd_mm"],
            progress=clock,
        )
        clock.stop()
        stages.pop("write", None)  # build's own write, into the temporary folder
        return _read_folder(out)


def _pack(job: Job, built: dict[str, bytes] | None, threads: int | None) -> dict[str, bytes]:
    from ..expressions.library import default_library  # noqa: PLC0415
    from ..messaging import package  # noqa: PLC0415

    spec = job.pack
    assert spec is not None
    if built is not None:
        model: Any = built["face.glb"]
    elif is_url(spec["model"]):
        model = _fetch(spec["model"], "pack.model")
    else:
        model = spec["model"]
        if not Path(model).is_file():
            raise BatchError(f"pack.model: {model}: no such file")
    clips = list(default_library().clips) if spec["clips"] == "all" else spec["clips"]
    meta = {k: spec[k] for k in ("pack_name", "publisher", "identifier") if k in spec}
    pkg = package(model, clips, spec["platforms"], threads=threads, **meta)
    files = {f.name: f.data for f in pkg.files}
    files["manifest.json"] = pkg.manifest_bytes()
    return files


def opencv_threads(threads: int) -> None:
    """OpenCV's thread pool sized to ``threads``: set now where OpenCV is loaded, else
    when it loads (a job that only packs never loads it)."""
    os.environ["OPENCV_FOR_THREADS_NUM"] = str(threads)
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        cv2.setNumThreads(threads)


def start(job: Job, out: str, threads: int | None = None) -> Half:
    """The first half: stop at once when the job is done already (verified), else
    build when the job has a build section."""
    t0 = time.perf_counter()
    reset_peak()
    if threads is not None:
        opencv_threads(threads)
    stages: dict[str, float] = {}
    try:
        store = Store(out)
        manifest = store.complete(job)
        if manifest is not None:
            return Half(
                {}, stages, 0.0, done(job, "skipped", manifest, time.perf_counter() - t0, stages)
            )
        files = _build(job, stages) if job.build is not None else {}
    except FaceSdkError as exc:
        return Half(
            {}, stages, 0.0, failed(job, str(exc), seconds=time.perf_counter() - t0, stages=stages)
        )
    except MemoryError:
        return Half({}, stages, 0.0, failed(job, "out of memory", seconds=time.perf_counter() - t0))
    except Exception as exc:  # a bug: this job fails, the others go on
        return Half({}, stages, 0.0, failed(job, f"internal error: {type(exc).__name__}: {exc}"))
    return Half(files, stages, time.perf_counter() - t0, peak_mb=peak_rss_mb())


def finish(
    job: Job, out: str, half: Half, threads: int | None = None, *, commit: bool = True
) -> tuple[JobResult, dict[str, bytes] | None]:
    """The second half: pack when the job has a pack section, then commit the files
    (or, with ``commit=False``, hand them back for the coordinator to commit)."""
    if half.result is not None:
        return half.result, None
    if half.files:  # a build ran in the first half: count this half's peak alone
        reset_peak()
    t0 = time.perf_counter()
    stages = dict(half.stages)
    before = half.seconds
    try:
        files = dict(half.files)
        if job.pack is not None:
            t = time.perf_counter()
            files.update(_pack(job, half.files if job.build is not None else None, threads))
            stages["pack"] = time.perf_counter() - t
        if not commit:
            seconds = before + time.perf_counter() - t0
            peak = max(peak_rss_mb(), half.peak_mb)
            result = JobResult(job.id, "ok", job.line, seconds=seconds, stages=stages)
            return result.again(worker=worker_name(), peak_rss_mb=peak), files
        t = time.perf_counter()
        manifest = Store(out).commit(job, files)
        stages["commit"] = time.perf_counter() - t
    except FaceSdkError as exc:
        return failed(job, str(exc), seconds=before + time.perf_counter() - t0, stages=stages), None
    except MemoryError:
        return failed(job, "out of memory", seconds=before + time.perf_counter() - t0), None
    except Exception as exc:
        return failed(job, f"internal error: {type(exc).__name__}: {exc}"), None
    result = done(job, "ok", manifest, before + time.perf_counter() - t0, stages)
    return result.again(peak_rss_mb=max(result.peak_rss_mb, half.peak_mb)), None


def run_job(
    job: Job, out: str, threads: int | None = None, *, commit: bool = True
) -> tuple[JobResult, dict[str, bytes] | None]:
    """Both halves in this process."""
    return finish(job, out, start(job, out, threads), threads, commit=commit)


def commit_here(store: Store, job: Job, result: JobResult, files: dict[str, bytes]) -> JobResult:
    """Commit in the coordinator the files a worker handed back (``memory://``)."""
    t = time.perf_counter()
    try:
        manifest = store.commit(job, files)
    except FaceSdkError as exc:
        return failed(job, str(exc), seconds=result.seconds, stages=result.stages)
    stages = dict(result.stages, commit=time.perf_counter() - t)
    return done(job, "ok", manifest, result.seconds + stages["commit"], stages).again(
        worker=result.worker, peak_rss_mb=result.peak_rss_mb
    )


OnStart = Callable[[Started], None]


class Feed:
    """A stream of jobs (a :class:`JobResult` in it is a line that was refused), read
    only as far as an engine has room: this is the back-pressure that keeps a jobs file
    of a million lines out of memory."""

    def __init__(self, jobs: Iterable[Job | JobResult]) -> None:
        self._source = iter(jobs)
        self.exhausted = False

    def take(self, room: Callable[[], bool], accept: Callable[[Job], None]) -> Iterator[JobResult]:
        """While ``room()`` holds, pass the next job to ``accept``; yield the refused
        lines met on the way, in order."""
        while not self.exhausted and room():
            item = next(self._source, None)
            if item is None:
                self.exhausted = True
            elif isinstance(item, JobResult):
                yield item
            else:
                accept(item)
