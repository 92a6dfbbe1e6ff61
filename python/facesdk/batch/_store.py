"""Where a batch's outputs go: a local folder or any fsspec URL, one job's files at a
time, each job complete with its ``job.json`` or absent.

A local folder gets true atomicity: a job's files are written into
``OUT/.facesdk-staging/<id>.<random>/`` and renamed to ``OUT/<id>/`` in one step. An
object store has no rename of folders, so there the files are written under
``OUT/<id>/`` first and ``job.json`` last: a job counts as done only when its
``job.json`` is there and every file it lists has the size and SHA-256 it gives, and a
job that fails (or whose worker dies) has its partial files removed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import BatchError
from ._jobs import Job, is_url

#: The version of ``job.json`` this module writes and reads.
JOB_MANIFEST_VERSION = 1
MANIFEST_NAME = "job.json"
STAGING = ".facesdk-staging"


def _reason(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return " ".join(str(exc).split()) or type(exc).__name__


def _checked_names(files: Mapping[str, bytes]) -> list[str]:
    names = sorted(files)
    for name in names:
        parts = name.split("/")
        if name == MANIFEST_NAME or not name or any(p in ("", ".", "..") for p in parts):
            raise BatchError(f"{name!r}: not a file name a job may write")
    return names


def manifest_for(job: Job, files: Mapping[str, bytes]) -> dict[str, Any]:
    """``job.json``: what the job was and every file it wrote, with size and SHA-256.
    Nothing in it depends on where or when the job ran."""
    from .. import __version__  # noqa: PLC0415

    return {
        "format": "facesdk-job",
        "version": JOB_MANIFEST_VERSION,
        "id": job.id,
        "spec_sha256": job.digest,
        "spec": job.spec,
        "facesdk": __version__,
        "files": [
            {"name": n, "size": len(files[n]), "sha256": hashlib.sha256(files[n]).hexdigest()}
            for n in _checked_names(files)
        ],
    }


def _manifest_bytes(manifest: Mapping[str, Any]) -> bytes:
    return (json.dumps(manifest, indent=1, ensure_ascii=False) + "\n").encode()


class Store:
    """An output root: a local folder (a path or ``file://``) or an fsspec URL."""

    def __init__(self, url: str | os.PathLike[str]) -> None:
        text = os.fspath(url) if isinstance(url, (str, os.PathLike)) else None
        if not isinstance(text, str) or not text or "\x00" in text:
            raise BatchError(f"output: expected a folder or a URL, got {url!r:.60}")
        self.url = text
        self.fs: Any = None
        self.local: Path | None = None
        if not is_url(text) or text.startswith("file://"):
            self.local = Path(text.removeprefix("file://")).absolute()
            self.root = str(self.local)
            if self.local.exists() and not self.local.is_dir():
                raise BatchError(f"{self.local}: exists and is not a folder")
            return
        try:
            import fsspec  # noqa: PLC0415

            self.fs, self.root = fsspec.core.url_to_fs(text)
        except ImportError as exc:
            raise BatchError(
                f"{text}: this kind of URL needs a package that is not installed ({exc}); "
                "for s3:// install s3fs, for gs:// gcsfs"
            ) from None
        except (ValueError, OSError) as exc:
            raise BatchError(f"{text}: not a usable output URL ({_reason(exc)})") from None
        self.root = self.root.rstrip("/")

    @property
    def shared(self) -> bool:
        """Whether another process sees what this one writes (not so for ``memory://``,
        whose files live in one process: there the coordinator writes every job)."""
        return self.fs is None or "memory" not in _protocols(self.fs)

    def where(self, ident: str) -> str:
        """The job's folder, as a user would name it."""
        if self.local is not None:
            return str(self.local / ident)
        return f"{self.url.rstrip('/')}/{ident}"

    # -- reading ----------------------------------------------------------------------

    def _read(self, ident: str, name: str) -> bytes:
        if self.local is not None:
            return (self.local / ident / name).read_bytes()
        return bytes(self.fs.cat_file(f"{self.root}/{ident}/{name}"))

    def complete(self, job: Job) -> dict[str, Any] | None:
        """The job's ``job.json`` when the job is already done with these settings and
        every file it lists is there with its size and SHA-256; else None."""
        try:
            manifest = json.loads(self._read(job.id, MANIFEST_NAME))
        except (OSError, ValueError, UnicodeDecodeError):
            return None
        except Exception:  # an object store's own errors: not there, or not readable
            return None
        if (
            not isinstance(manifest, dict)
            or manifest.get("format") != "facesdk-job"
            or manifest.get("version") != JOB_MANIFEST_VERSION
            or manifest.get("spec_sha256") != job.digest
            or not isinstance(manifest.get("files"), list)
        ):
            return None
        for entry in manifest["files"]:
            try:
                data = self._read(job.id, entry["name"])
            except Exception:
                return None
            if len(data) != entry.get("size") or hashlib.sha256(data).hexdigest() != entry.get(
                "sha256"
            ):
                return None
        return manifest

    # -- writing ----------------------------------------------------------------------

    def commit(self, job: Job, files: Mapping[str, bytes]) -> dict[str, Any]:
        """Write the job's files and its ``job.json`` (replacing what its folder held);
        all or nothing. Raises :class:`BatchError` naming the folder."""
        manifest = manifest_for(job, files)
        if self.local is not None:
            self._commit_local(job.id, files, manifest)
        else:
            self._commit_remote(job.id, files, manifest)
        return manifest

    def _commit_local(
        self, ident: str, files: Mapping[str, bytes], manifest: Mapping[str, Any]
    ) -> None:
        assert self.local is not None
        final = self.local / ident
        tmp = self.local / STAGING / f"{ident}.{uuid.uuid4().hex[:12]}"
        try:
            tmp.mkdir(parents=True)
            for name in _checked_names(files):
                path = tmp / name
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(files[name])
            (tmp / MANIFEST_NAME).write_bytes(_manifest_bytes(manifest))
            if final.is_symlink() or final.exists():
                old = tmp.with_name(tmp.name + ".old")
                os.replace(final, old)
                os.replace(tmp, final)
                _remove(old)
            else:
                os.replace(tmp, final)
        except OSError as exc:
            _remove(tmp)
            raise BatchError(f"{final}: cannot be written ({_reason(exc)})") from None

    def _commit_remote(
        self, ident: str, files: Mapping[str, bytes], manifest: Mapping[str, Any]
    ) -> None:
        prefix = f"{self.root}/{ident}"
        try:
            self.discard(ident)
            for name in _checked_names(files):
                self.fs.pipe_file(f"{prefix}/{name}", files[name])
            self.fs.pipe_file(f"{prefix}/{MANIFEST_NAME}", _manifest_bytes(manifest))
        except BatchError:
            raise
        except Exception as exc:  # each store raises its own kinds
            with contextlib.suppress(Exception):
                self.discard(ident)
            raise BatchError(f"{self.where(ident)}: cannot be written ({_reason(exc)})") from None

    def discard(self, ident: str) -> None:
        """Remove what an unfinished attempt at the job may have left: its staging
        folders here, its partial files in an object store. A finished job's folder
        on a local disk is untouched (it was renamed into place whole)."""
        if self.local is not None:
            staging = self.local / STAGING
            if staging.is_dir():
                for entry in staging.glob(f"{ident}.*"):
                    _remove(entry)
            return
        prefix = f"{self.root}/{ident}"
        try:
            if self.fs.exists(prefix):
                self.fs.rm(prefix, recursive=True)
        except FileNotFoundError:
            pass
        except Exception as exc:
            raise BatchError(f"{self.where(ident)}: cannot be cleared ({_reason(exc)})") from None

    def sweep(self) -> None:
        """Remove the staging folder of batches that stopped (one batch writes into an
        output folder at a time)."""
        if self.local is not None:
            _remove(self.local / STAGING)


def _protocols(fs: Any) -> tuple[str, ...]:
    proto = getattr(fs, "protocol", ())
    return (proto,) if isinstance(proto, str) else tuple(proto)


def _remove(path: Path) -> None:
    if path.is_symlink() or path.is_file():
        with contextlib.suppress(OSError):
            path.unlink()
    elif path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
