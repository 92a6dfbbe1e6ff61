"""The local web server of ``facesdk mark`` and ``facesdk view`` (Starlette under uvicorn).

One server, two pages: the marking tool (``/TOKEN/mark``) over a folder of photos, and
the viewer (``/TOKEN/view``) of a ``face.glb``. What it guarantees:

- it listens on 127.0.0.1 only, and answers 403 to a request whose path does not start
  with the session's random token, or whose ``Host`` is not this server (a page on
  another site that rebinds a name to 127.0.0.1 gets nothing);
- it serves only the photos of the folder (by their names; ``..``, absolute paths and
  links that lead out of the folder are refused), its own pages and scripts, and the
  model; it writes only ``marks.json``, ``marks.draft.json`` and the build's output
  folder, each file atomically; it accepts no uploads and no request body over 1 MiB;
- a malformed request is a 400 with one line, and a closed tab costs nothing.
"""

from __future__ import annotations

import contextlib
import hmac
import json
import mimetypes
import os
import secrets
import socket
import threading
import time
from collections.abc import Awaitable, Callable, MutableMapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import (
    FileResponse,
    JSONResponse,
    PlainTextResponse,
    RedirectResponse,
    Response,
)
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from .._io import as_path
from ..errors import FaceSdkError
from ..landmarks import LANDMARKS, VIEWS
from .workspace import Workspace

__all__ = ["MAX_BODY", "Server", "create_app"]

STATIC = Path(__file__).with_name("static")
#: The largest request body accepted (a marks document is a few kilobytes).
MAX_BODY = 1 << 20

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class _Guard:
    """Refuses (403) what does not carry the token or is addressed to another host."""

    def __init__(self, app: ASGIApp, token: str, port: int) -> None:
        self.app = app
        self.prefix = f"/{token}"
        self.hosts = {f"127.0.0.1:{port}", f"localhost:{port}"}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path: str = scope.get("path", "")
        head = path[: len(self.prefix)]
        host = next((v.decode("latin-1") for k, v in scope["headers"] if k == b"host"), "")
        ok = (
            hmac.compare_digest(head.encode(), self.prefix.encode())
            and path[len(self.prefix) : len(self.prefix) + 1] in ("", "/")
            and host in self.hosts
        )
        if not ok:
            await PlainTextResponse("forbidden\n", status_code=403)(scope, receive, send)
            return
        await self.app(scope, receive, send)


class _BadRequestError(Exception):
    pass


async def _json_body(request: Request) -> Any:
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        raise _BadRequestError("expected a JSON body (Content-Type: application/json)")
    size = request.headers.get("content-length")
    if size is not None and (not size.isdigit() or int(size) > MAX_BODY):
        raise _BadRequestError(f"the body is over {MAX_BODY} bytes")
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_BODY:
            raise _BadRequestError(f"the body is over {MAX_BODY} bytes")
    try:
        return json.loads(body, parse_constant=float)
    except (ValueError, RecursionError) as exc:
        raise _BadRequestError(f"the body is not JSON ({exc})") from None


def _handled(
    fn: Callable[[Request], Awaitable[Response]],
) -> Callable[[Request], Awaitable[Response]]:
    """A route whose bad requests and facesdk errors become a 400 with one line."""

    async def route(request: Request) -> Response:
        try:
            return await fn(request)
        except (_BadRequestError, FaceSdkError) as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)

    return route


@dataclass
class _Build:
    """The state of the one build the marking tool runs at a time."""

    state: str = "idle"  # idle, running, done, failed
    stage: str = ""
    done: int = 0
    error: str = ""
    glb: Path | None = None
    started: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def public(self) -> dict[str, Any]:
        from ..pipeline import BUILD_STAGES  # noqa: PLC0415

        return {
            "state": self.state,
            "stage": self.stage,
            "fraction": round(self.done / len(BUILD_STAGES), 3),
            "error": self.error,
            "model": self.glb is not None,
            "seconds": round(time.monotonic() - self.started, 1) if self.started else 0.0,
        }


class _Session:
    """What one server serves: a photo folder to mark and/or a model to view."""

    def __init__(self, workspace: Workspace | None, model: Path | None, out_dir: Path | None):
        self.workspace = workspace
        self.model = model
        self.out_dir = out_dir
        self.build = _Build()
        self.assist_lock = threading.Lock()
        self.tickets = 0
        self.ticket_lock = threading.Lock()
        self.previews: dict[str, list[Any]] = {}
        self.preview_lock = threading.Lock()

    # ------------------------------------------------------------------ marking
    def need_workspace(self) -> Workspace:
        if self.workspace is None:
            raise _BadRequestError("this server shows a model only (facesdk view): nothing to mark")
        return self.workspace

    def assist(self, doc: Any, revision: int) -> dict[str, Any]:
        from .assist import advise  # noqa: PLC0415

        ws = self.need_workspace()
        with self.ticket_lock:
            self.tickets += 1
            ticket = self.tickets
        with self.assist_lock:
            if ticket != self.tickets:  # a newer change is waiting: skip this one
                return {"revision": revision, "stale": True}
            out = advise(ws.document(doc), ws.folder)
        out["revision"] = revision
        return out

    def start_build(self, doc: Any) -> None:
        ws = self.need_workspace()
        assert self.out_dir is not None
        _draft, subject, _left_out = ws.usable(doc)
        if isinstance(subject, str):
            raise _BadRequestError(f"the marks are not complete yet: {subject}")
        with self.build.lock:
            if self.build.state == "running":
                raise _BadRequestError("a build is running already")
            self.build = _Build(state="running", started=time.monotonic())
        threading.Thread(target=self._run_build, args=(subject,), daemon=True).start()

    def _run_build(self, subject: Any) -> None:
        from ..pipeline import BUILD_STAGES, build  # noqa: PLC0415

        job = self.build
        assert self.out_dir is not None

        def progress(stage: str) -> None:
            job.stage = stage
            job.done = BUILD_STAGES.index(stage) if stage in BUILD_STAGES else job.done

        try:
            build(subject, self.out_dir, progress=progress)
        except FaceSdkError as exc:
            job.error, job.state = str(exc), "failed"
            return
        except Exception as exc:
            job.error, job.state = f"internal error (a bug): {exc!r}", "failed"
            return
        job.glb = self.out_dir / "face.glb"
        self.model = job.glb
        self.previews.clear()
        job.done, job.stage, job.state = len(BUILD_STAGES), "done", "done"

    # ------------------------------------------------------------------ viewing
    def preview(self, clip: str) -> list[dict[str, Any]]:
        from ..messaging import package  # noqa: PLC0415

        if self.model is None:
            raise _BadRequestError("no model yet: build one first")
        with self.preview_lock:
            if clip not in self.previews:
                pkg = package(self.model, clip, ("telegram", "whatsapp", "imessage", "gif"))
                self.previews[clip] = [f for f in pkg.files if f.width and f.frames > 1]
            files = self.previews[clip]
        return [
            {
                "platform": f.platform,
                "role": f.role,
                "name": f.name,
                "mime": f.mime,
                "bytes": len(f.data),
                "width": f.width,
                "height": f.height,
                "frames": f.frames,
                "duration_ms": f.duration_ms,
                "url": f"previews/{clip}/{i}",
            }
            for i, f in enumerate(files)
        ]


def create_app(
    *,
    token: str,
    port: int,
    photos: str | os.PathLike[str] | None = None,
    model: str | os.PathLike[str] | None = None,
    out_dir: str | os.PathLike[str] | None = None,
) -> ASGIApp:
    """The ASGI application of one session (see the module's notes)."""
    workspace = Workspace(Path(photos)) if photos is not None else None
    if workspace is not None and out_dir is None:
        out_dir = workspace.folder / "model"
    session = _Session(
        workspace,
        Path(model).resolve() if model is not None else None,
        Path(out_dir).resolve() if out_dir is not None else None,
    )

    async def index(request: Request) -> Response:
        page = "mark" if session.workspace is not None else "view"
        return RedirectResponse(str(request.url_for("page", name=page)), status_code=303)

    async def page(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in ("mark", "view"):
            return PlainTextResponse("not found\n", status_code=404)
        headers = {
            "Cache-Control": "no-store",
            # Nothing leaves the machine: scripts, images and requests from this server only.
            # ('wasm-unsafe-eval': meshoptimizer's decoder is WebAssembly; no eval.)
            "Content-Security-Policy": "default-src 'self' blob: data:; "
            "script-src 'self' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'",
            "Referrer-Policy": "no-referrer",
        }
        return FileResponse(STATIC / f"{name}.html", headers=headers)

    @_handled
    async def session_info(request: Request) -> Response:
        out: dict[str, Any] = {
            "landmarks": list(LANDMARKS),
            "views": list(VIEWS),
            "model": session.model is not None,
            "vendor": (STATIC / "vendor" / "three" / "three.module.js").is_file(),
        }
        if session.workspace is not None:
            ws = session.workspace
            out["folder"] = str(ws.folder)
            out["photos"] = [p.public() for p in ws.photos]
            out["doc"], out["source"] = ws.initial()
            out["out_dir"] = str(session.out_dir)
        return JSONResponse(out)

    @_handled
    async def photo(request: Request) -> Response:
        ws = session.need_workspace()
        found = ws.resolve_photo(request.path_params["path"])
        if isinstance(found, int):
            return PlainTextResponse(
                "forbidden\n" if found == 403 else "not found\n", status_code=found
            )
        return FileResponse(found, headers={"Cache-Control": "no-cache"})

    @_handled
    async def save(request: Request) -> Response:
        ws = session.need_workspace()
        body = await _json_body(request)
        return JSONResponse(await run_in_threadpool(ws.save, body))

    @_handled
    async def assist(request: Request) -> Response:
        body = await _json_body(request)
        if not isinstance(body, dict) or not isinstance(body.get("revision"), int):
            raise _BadRequestError("expected {doc, revision}")
        out = await run_in_threadpool(session.assist, body.get("doc"), body["revision"])
        return JSONResponse(out)

    @_handled
    async def build(request: Request) -> Response:
        if request.method == "POST":
            body = await _json_body(request)
            await run_in_threadpool(session.start_build, body)
        return JSONResponse(session.build.public())

    @_handled
    async def model_file(request: Request) -> Response:
        if session.model is None or not session.model.is_file():
            return PlainTextResponse("no model\n", status_code=404)
        return FileResponse(
            session.model, media_type="model/gltf-binary", headers={"Cache-Control": "no-store"}
        )

    @_handled
    async def expressions(request: Request) -> Response:
        from ..expressions import default_library  # noqa: PLC0415

        lib = default_library()
        return JSONResponse(
            {
                "shapes": list(lib.shapes),
                "recipes": {
                    name: {k: v for k, v in r.weights.items() if v}
                    for name, r in lib.recipes.items()
                },
                "clips": {name: {"duration": c.duration} for name, c in lib.clips.items()},
            }
        )

    @_handled
    async def previews(request: Request) -> Response:
        clip = request.query_params.get("clip", "")
        return JSONResponse({"clip": clip, "files": await run_in_threadpool(session.preview, clip)})

    async def preview_file(request: Request) -> Response:
        files = session.previews.get(request.path_params["clip"], [])
        n = request.path_params["n"]
        if not n.isdigit() or int(n) >= len(files):
            return PlainTextResponse("not found\n", status_code=404)
        f = files[int(n)]
        return Response(f.data, media_type=f.mime, headers={"Cache-Control": "no-store"})

    routes = [
        Route("/", index),
        Route("/api/session", session_info),
        Route("/api/marks", save, methods=["POST"]),
        Route("/api/assist", assist, methods=["POST"]),
        Route("/api/build", build, methods=["GET", "POST"]),
        Route("/api/expressions", expressions),
        Route("/api/previews", previews),
        Route("/previews/{clip}/{n}", preview_file),
        Route("/model.glb", model_file),
        Route("/photos/{path:path}", photo),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
        Route("/{name}", page, name="page"),
    ]
    app = Starlette(routes=[Mount(f"/{token}", routes=routes)])
    return _Guard(app, token, port)


mimetypes.add_type("text/javascript", ".js")
mimetypes.add_type("text/javascript", ".mjs")


class Server:
    """A running server on 127.0.0.1, in a background thread.

    ``with Server(photos=folder) as s: print(s.url)``; :meth:`serve_forever` runs it in
    the calling thread instead (the command line).
    """

    def __init__(
        self,
        *,
        photos: str | os.PathLike[str] | None = None,
        model: str | os.PathLike[str] | None = None,
        out_dir: str | os.PathLike[str] | None = None,
        port: int = 0,
    ) -> None:
        import uvicorn  # noqa: PLC0415

        if photos is None and model is None:
            raise FaceSdkError("give a photo folder to mark or a model to view")
        if photos is not None:
            photos = as_path(photos, "photos", FaceSdkError)
        if out_dir is not None:
            out_dir = as_path(out_dir, "out_dir", FaceSdkError)
        if model is not None:
            from ..animated import load_model  # noqa: PLC0415

            model = as_path(model, "model", FaceSdkError)
            load_model(model)  # not a facesdk face.glb: refused here, not in the browser
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise FaceSdkError(f"port: expected a whole number 0-65535 (0: any), got {port!r}")
        self.token = secrets.token_urlsafe(18)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.socket.bind(("127.0.0.1", port))
            # Listening from here: a browser opened before the server runs is queued.
            self.socket.listen(64)
        except OSError as exc:
            self.socket.close()
            raise FaceSdkError(
                f"--port {port}: cannot listen on 127.0.0.1 ({exc.strerror})"
            ) from None
        self.port = int(self.socket.getsockname()[1])
        try:
            app = create_app(
                token=self.token, port=self.port, photos=photos, model=model, out_dir=out_dir
            )
        except BaseException:
            self.socket.close()
            raise
        config = uvicorn.Config(
            app, log_level="warning", access_log=False, lifespan="off", timeout_graceful_shutdown=1
        )
        self._server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None
        self.page = "mark" if photos is not None else "view"

    @property
    def url(self) -> str:
        """The page's address, token included."""
        return f"http://127.0.0.1:{self.port}/{self.token}/{self.page}"

    @property
    def base(self) -> str:
        """The session's root (``http://127.0.0.1:PORT/TOKEN/``)."""
        return f"http://127.0.0.1:{self.port}/{self.token}/"

    def serve_forever(self) -> None:
        """Serve in this thread until interrupted (Ctrl+C)."""
        with contextlib.suppress(KeyboardInterrupt):
            self._server.run(sockets=[self.socket])

    def start(self) -> Server:
        """Serve from a background thread; returns once the server listens."""
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [self.socket]}, daemon=True
        )
        self._thread.start()
        deadline = time.monotonic() + 10
        while not self._server.started and time.monotonic() < deadline:
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        """Stop the background server and close its socket."""
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10)
        self.socket.close()

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
