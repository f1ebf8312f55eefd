"""The dashboard's static files, served from memory.

A page load asks for some twenty small modules at once. Starlette's ``StaticFiles`` answers each through
several thread-pool hops (a stat, an open, chunked reads), which on a busy 2-core machine costs 10-15 ms a file
and a third of a second for the page; these answers are a dictionary lookup. Each file is read once, and read
again when its modification time changes, so an edited file is served as edited (a new file needs a restart).
Browsers revalidate every load (``Cache-Control: no-cache``) and get ``304 Not Modified`` for what they hold,
so an upgraded dashboard is never mixed with a cached older module.

``dashboard.js`` (and its source map) is no file: it is every module the page uses, joined by
:mod:`app.dashboard_bundle` on the first request and again when one of them changes, so a first visit makes
one request for its code where it made twenty.
"""

from __future__ import annotations

import hashlib
import mimetypes
import os
from dataclasses import dataclass
from pathlib import Path

from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.responses import Response
from starlette.types import Receive, Scope, Send

from app.dashboard_bundle import build_bundle

INDEX = "index.html"
BUNDLE = "dashboard.js"
BUNDLE_MAP = "dashboard.js.map"
TYPES = {".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8"}
"""Content types that must not depend on the machine's mime database (modules need a JavaScript type)."""


@dataclass(frozen=True)
class _File:
    body: bytes
    mtime_ns: int
    content_type: str
    etag: str

    @classmethod
    def of(cls, body: bytes, mtime_ns: int, content_type: str) -> _File:
        return cls(body, mtime_ns, content_type, f'"{hashlib.sha1(body).hexdigest()}"')


class DashboardFiles:
    """An ASGI app serving every file under ``directory`` (as found at start) at its relative path; a folder's
    path serves its ``index.html``. Only GET and HEAD (405 for a file's other methods, 404 for other paths)."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self._paths = {
            path.relative_to(directory).as_posix(): path
            for path in sorted(directory.rglob("*"))
            if path.is_file()
        }
        self._files: dict[str, _File] = {}
        self._bundle: tuple[tuple[str, ...], tuple[int, ...], _File, _File] | None = None
        """(the modules in it, their modification times, the script, its source map)"""

    def _modification_times(self, names: tuple[str, ...]) -> tuple[int, ...]:
        times = []
        for name in names:
            try:
                times.append(os.stat(self.directory / name).st_mtime_ns)
            except OSError:
                times.append(-1)  # gone: the next build says which import names no file
        return tuple(times)

    def _load_bundle(self, name: str) -> _File:
        if self._bundle is None or self._modification_times(self._bundle[0]) != self._bundle[1]:
            bundle = build_bundle(self.directory)
            script = f"{bundle.script}//# sourceMappingURL={BUNDLE_MAP}\n".encode()
            self._bundle = (
                bundle.modules,
                self._modification_times(bundle.modules),
                _File.of(script, 0, TYPES[".js"]),
                _File.of(bundle.source_map.encode(), 0, "application/json"),
            )
        return self._bundle[2] if name == BUNDLE else self._bundle[3]

    def _load(self, name: str) -> _File | None:
        if name in (BUNDLE, BUNDLE_MAP):
            return self._load_bundle(name)
        path = self._paths.get(name)
        if path is None:
            return None
        try:
            mtime_ns = os.stat(path).st_mtime_ns
        except OSError:
            return None
        cached = self._files.get(name)
        if cached is not None and cached.mtime_ns == mtime_ns:
            return cached
        body = path.read_bytes()
        content_type = TYPES.get(path.suffix) or (
            mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        )
        loaded = _File.of(body, mtime_ns, content_type)
        self._files[name] = loaded
        return loaded

    def _resolve(self, url_path: str) -> _File | None:
        name = url_path.lstrip("/")
        if name == "" or name.endswith("/"):
            name += INDEX
        return self._load(name) or self._load(f"{name}/{INDEX}")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        assert scope["type"] == "http"  # mounted under FastAPI: websockets never reach here
        path, root = scope["path"], scope.get("root_path", "")
        found = self._resolve(path[len(root) :] if path.startswith(root) else path)
        if found is None:
            # The app's handler turns this into a 405 where the path is an API path asked with another method.
            raise HTTPException(status_code=404)
        if scope["method"] not in ("GET", "HEAD"):
            raise HTTPException(status_code=405, headers={"Allow": "GET, HEAD"})
        headers = {"ETag": found.etag, "Cache-Control": "no-cache"}
        if Headers(scope=scope).get("if-none-match") == found.etag:
            response = Response(status_code=304, headers=headers)
        else:
            response = Response(
                found.body if scope["method"] == "GET" else b"",
                media_type=found.content_type,
                headers={**headers, "Content-Length": str(len(found.body))},
            )
        await response(scope, receive, send)
