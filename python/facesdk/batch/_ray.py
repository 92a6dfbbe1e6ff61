"""The Ray engine: the same job functions as Ray tasks, on a local Ray instance or a
cluster (``pip install 'facesdk[ray]'``).

- A job is two tasks: :func:`~facesdk.batch._work.start` (skip or build) and
  :func:`~facesdk.batch._work.finish` (pack and commit). The second takes the first's
  result as an argument, so the built model travels through Ray's object store to
  whichever node packs it, never through the driver.
- Ray retries a task whose worker died (``retries`` times); a job whose tasks still
  fail has its leftovers removed and is reported failed.
- At most twice as many jobs as the cluster has CPUs are in flight: the driver reads
  the jobs file as results come back (back-pressure).
- Workers write their jobs' outputs themselves (an object store URL, or a folder every
  node mounts); only for ``memory://``, which lives in the driver's process, do they
  hand the files back for the driver to write.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from typing import Any

from ..errors import BatchError
from ._jobs import Job
from ._store import Store
from ._work import Feed, JobResult, commit_here, failed, finish, start


def _ray() -> Any:
    try:
        import ray  # noqa: PLC0415
    except ImportError:
        raise BatchError("engine ray: Ray is not installed (pip install 'facesdk[ray]')") from None
    return ray


def run_ray(
    jobs: Iterable[Job | JobResult],
    store: Store,
    *,
    workers: int | None,
    retries: int,
    address: str | None,
) -> Iterator[JobResult]:
    """Run ``jobs`` as Ray tasks, yielding results as they complete. Connects to
    ``address`` (``ray://host:10001``, or ``auto``) or to the instance this process
    already has, else starts a local one of ``workers`` CPUs and stops it at the end."""
    ray = _ray()
    started_here = False
    if not ray.is_initialized():
        try:
            if address is None:
                ray.init(
                    num_cpus=workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level=logging.WARNING,
                )
            else:
                ray.init(
                    address=address,
                    log_to_driver=False,
                    logging_level=logging.WARNING,
                )
        except Exception as exc:  # Ray raises ConnectionError, RuntimeError, ValueError …
            where = address or "a local Ray instance"
            raise BatchError(
                f"engine ray: cannot start or reach {where} ({' '.join(str(exc).split())[:300]})"
            ) from None
        started_here = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1)) or 1
        # One CPU per task, and the task's native thread pools sized to match.
        env = {
            "env_vars": {
                "RAYON_NUM_THREADS": "1",
                "OMP_NUM_THREADS": "1",
                "OPENCV_FOR_THREADS_NUM": "1",
            }
        }
        options = {"num_cpus": 1, "max_retries": retries, "runtime_env": env}
        first = ray.remote(**options)(start)
        second = ray.remote(**options)(finish)
        commit = store.shared
        flying: dict[Any, Job] = {}
        feed = Feed(jobs)

        def launch(job: Job) -> None:
            half = first.remote(job, store.url, 1)
            flying[second.remote(job, store.url, half, 1, commit=commit)] = job

        while True:
            yield from feed.take(lambda: len(flying) < 2 * cpus, launch)
            if not flying:
                break
            done, _ = ray.wait(list(flying), num_returns=1)
            for ref in done:
                job = flying.pop(ref)
                try:
                    result, files = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    store.discard(job.id)
                    reason = type(exc).__name__
                    if isinstance(exc, ray.exceptions.RayTaskError):
                        reason = type(exc.cause).__name__ if exc.cause is not None else reason
                    yield failed(
                        job, f"the Ray task running it failed ({reason}) after {retries} retries"
                    ).again(attempts=0)
                    continue
                if files is not None:
                    result = commit_here(store, job, result, files)
                yield result.again(attempts=0)
    finally:
        if started_here:
            ray.shutdown()
