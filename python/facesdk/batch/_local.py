"""The local engine: a pool of spawned worker processes on this machine.

Each worker runs one job at a time and is watched through its process sentinel, so a
worker that dies (killed, out of memory, a crash in native code) costs only the job it
held: that job's leftovers are removed, it is retried on a fresh worker up to
``retries`` times, and the other jobs go on. Jobs are fed from the (streamed) jobs file
a few at a time, so a file of a million lines never sits in memory.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from ._jobs import Job
from ._store import Store
from ._work import (
    Feed,
    JobResult,
    OnStart,
    Started,
    commit_here,
    failed,
    opencv_threads,
    run_job,
)


def _serve(conn: Connection, threads: int) -> None:
    """A worker: its native thread pools get this process's share of the cores (set
    before the first native call), then it runs the jobs it is sent until told to stop."""
    os.environ["RAYON_NUM_THREADS"] = str(threads)
    opencv_threads(threads)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        job, out, commit = message
        conn.send(run_job(job, out, threads, commit=commit))


@dataclass
class _Worker:
    process: Any
    conn: Connection
    job: Job | None = None
    attempt: int = 0


def run_local(
    jobs: Iterable[Job | JobResult],
    store: Store,
    *,
    workers: int,
    retries: int,
    on_start: OnStart | None = None,
) -> Iterator[JobResult]:
    """Run ``jobs`` (a stream in which a :class:`JobResult` is a line that was refused,
    passed through in order) in ``workers`` processes, yielding results as they come."""
    # Spawned, not forked: a fork of a process whose native thread pools are running can
    # deadlock in the child.
    context = multiprocessing.get_context("spawn")
    share = max(1, (os.cpu_count() or 1) // workers)
    commit = store.shared
    pool: list[_Worker] = []
    waiting: collections.deque[tuple[Job, int]] = collections.deque()
    feed = Feed(jobs)

    def spawn() -> _Worker:
        parent, child = context.Pipe()
        process = context.Process(target=_serve, args=(child, share), daemon=True)
        process.start()
        child.close()
        return _Worker(process, parent)

    def fill() -> Iterator[JobResult]:
        busy = sum(w.job is not None for w in pool)
        yield from feed.take(
            lambda: len(waiting) + busy < 2 * workers, lambda job: waiting.append((job, 1))
        )

    def dispatch() -> None:
        for w in pool:
            if w.job is None and waiting:
                job, attempt = waiting.popleft()
                w.conn.send((job, store.url, commit))
                w.job, w.attempt = job, attempt
                if on_start is not None:
                    pid = w.process.pid or 0
                    on_start(Started(job.id, attempt, f"{os.uname().nodename}:{pid}", pid))

    try:
        yield from fill()
        pool.extend(spawn() for _ in range(min(workers, len(waiting))))
        while True:
            dispatch()
            busy = [w for w in pool if w.job is not None]
            if not busy:
                break
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            for w in busy:
                assert w.job is not None
                job = w.job
                reply = None
                if w.conn in ready:
                    try:
                        reply = w.conn.recv()
                    except (EOFError, OSError):
                        reply = None
                elif w.process.sentinel not in ready:
                    continue
                if reply is not None:
                    result, files = reply
                    w.job = None
                    if files is not None:
                        result = commit_here(store, job, result, files)
                    yield result.again(attempts=w.attempt)
                    continue
                # The worker died holding the job.
                w.process.join(5)
                code = w.process.exitcode
                store.discard(job.id)
                pool.remove(w)
                w.conn.close()
                pool.append(spawn())
                if w.attempt <= retries:
                    waiting.appendleft((job, w.attempt + 1))
                else:
                    how = (
                        f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                    )
                    yield failed(
                        job, f"the worker running it died ({how}), {w.attempt} times"
                    ).again(attempts=w.attempt)
            yield from fill()
    finally:
        for w in pool:
            _stop(w)


def _stop(w: _Worker) -> None:
    try:
        if w.job is None:
            w.conn.send(None)
    except (OSError, ValueError):
        pass
    w.process.join(2 if w.job is None else 0)
    if w.process.is_alive():
        w.process.terminate()
        w.process.join(5)
    w.conn.close()
