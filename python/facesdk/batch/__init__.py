"""Batch work at scale: ``build`` and ``pack`` jobs from a JSON Lines file, on a local
process pool or a Ray cluster, written to a folder or any fsspec URL.

>>> from facesdk import batch
>>> for result in batch.run("jobs.jsonl", "s3://bucket/faces", engine="local"):  # doctest: +SKIP
...     print(result.to_json())

The jobs format, ``job.json`` and the result lines are in docs/FORMATS.md ("Batch
jobs"). What holds whatever the engine:

- each job's outputs go to ``OUT/<id>/`` with a ``job.json`` that lists every file
  with its size and SHA-256; they appear whole or not at all;
- a rerun skips every job whose ``job.json`` is there for the same settings and whose
  files match it, so a batch that stopped resumes where it stopped;
- a bad job, or one whose worker dies more than ``retries`` times, gets a failed result
  with a one-line reason and leaves nothing behind; the others go on;
- the same jobs give byte-identical files through every engine.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

from ..errors import BatchError, FaceSdkError
from ._jobs import JOBS_VERSION, Job, not_a_job, parse_job, read_lines
from ._store import JOB_MANIFEST_VERSION, MANIFEST_NAME, Store
from ._work import JobResult, OnStart, Started, done, run_job

__all__ = [
    "ENGINES",
    "JOBS_VERSION",
    "JOB_MANIFEST_VERSION",
    "MANIFEST_NAME",
    "Job",
    "JobResult",
    "Started",
    "jobs_of",
    "run",
]

#: The engines :func:`run` knows: a process pool here, a Ray cluster, or this process.
ENGINES = ("local", "ray", "serial")


def jobs_of(
    source: str | os.PathLike[str] | Iterable[Mapping[str, Any] | str],
) -> Iterator[Job | JobResult]:
    """The checked jobs of a JSON Lines file (streamed) or an iterable of dicts or JSON
    strings, in order; a line that is not a job, or reuses an earlier job's id, comes as
    a failed :class:`JobResult` in its place. Relative paths in a file are read
    against the file's folder, else against the current folder."""
    lines, name, base = read_lines(source)  # here: an unreadable file raises at once
    return _checked(lines, name, base)


def _checked(
    lines: Iterator[tuple[int, object]], name: str, base: Any
) -> Iterator[Job | JobResult]:
    # 8-byte digests of the ids seen: a million ids in tens of MB.
    seen: dict[bytes, int] = {}
    for number, raw in lines:
        where = f"{name}:{number}"
        reason = not_a_job(raw)
        if reason is not None:
            yield JobResult("?", "failed", number, reason)
            continue
        try:
            job = parse_job(raw, where, line=number, base=base)
        except FaceSdkError as exc:
            ident = raw.get("id") if isinstance(raw, dict) else None
            message = " ".join(str(exc).split())
            yield JobResult(ident if isinstance(ident, str) else "?", "failed", number, message)
            continue
        key = hashlib.blake2b(job.id.encode(), digest_size=8).digest()
        if key in seen:
            yield JobResult(
                job.id, "failed", number, f"{where}: id {job.id!r} is used by line {seen[key]} too"
            )
            continue
        seen[key] = number
        yield job


def _whole(value: object, what: str, low: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise BatchError(f"{what}: must be a whole number from {low} up, got {value!r:.40}")
    return value


def run(
    jobs: str | os.PathLike[str] | Iterable[Mapping[str, Any] | str],
    out: str | os.PathLike[str],
    *,
    engine: str = "local",
    workers: int | None = None,
    retries: int = 2,
    address: str | None = None,
    on_start: OnStart | None = None,
) -> Iterator[JobResult]:
    """Run a batch, yielding one :class:`JobResult` per job as jobs finish.

    Parameters
    ----------
    jobs
        A JSON Lines file (read as it runs, never whole), or an iterable of job dicts
        or JSON strings.
    out
        A folder, or an fsspec URL (``s3://bucket/prefix``, ``gs://…``,
        ``memory://…``); each job's files go to ``OUT/<id>/``.
    engine
        ``local`` (default): ``workers`` spawned processes here (default one per
        core). ``ray``: Ray tasks on the instance this process has, on ``address``
        (``ray://host:10001``), or on a local one of ``workers`` CPUs. ``serial``: one
        job after another in this process.
    retries
        How many times a job whose worker died is started again.
    on_start
        Called with a :class:`Started` as the local engine hands a job to a worker.

    The arguments are checked here, before the first result is asked for: a bad one,
    an unreadable jobs file or an output that cannot be reached raises
    :class:`~facesdk.errors.BatchError`. A bad job never raises: its result says why.
    """
    if not isinstance(engine, str) or engine not in ENGINES:
        raise BatchError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r:.40}")
    n = _whole(workers, "workers", 1) if workers is not None else (os.cpu_count() or 1)
    retries = _whole(retries, "retries", 0)
    if address is not None and (engine != "ray" or not isinstance(address, str) or not address):
        raise BatchError("address: only for engine ray (ray://host:10001 or auto)")
    if on_start is not None and not callable(on_start):
        raise BatchError(f"on_start: expected a function or None, got {on_start!r:.40}")
    store = Store(out)
    stream = jobs_of(jobs)
    if engine == "ray":
        from ._ray import _ray  # noqa: PLC0415

        _ray()  # installed, or one line now
    return _run(stream, store, engine, n, retries, address, on_start, workers is not None)


def _skip_done(stream: Iterator[Job | JobResult], store: Store) -> Iterator[Job | JobResult]:
    for item in stream:
        manifest = store.complete(item) if isinstance(item, Job) else None
        yield (
            item
            if manifest is None or not isinstance(item, Job)
            else done(item, "skipped", manifest)
        )


def _run(
    stream: Iterator[Job | JobResult],
    store: Store,
    engine: str,
    workers: int,
    retries: int,
    address: str | None,
    on_start: OnStart | None,
    workers_given: bool,
) -> Iterator[JobResult]:
    store.sweep()
    if not store.shared and engine != "serial":
        # Workers cannot see a memory:// store: the coordinator tells done jobs.
        stream = _skip_done(stream, store)
    try:
        if engine == "local":
            from ._local import run_local  # noqa: PLC0415

            yield from run_local(stream, store, workers=workers, retries=retries, on_start=on_start)
        elif engine == "ray":
            from ._ray import run_ray  # noqa: PLC0415

            yield from run_ray(
                stream,
                store,
                workers=workers if workers_given or address is None else None,
                retries=retries,
                address=address,
            )
        else:
            for item in stream:
                if isinstance(item, JobResult):
                    yield item
                    continue
                if on_start is not None:
                    on_start(Started(item.id, 1, "", os.getpid()))
                yield run_job(item, store.url)[0]
    finally:
        store.sweep()
