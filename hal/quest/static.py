"""Plain HTTP on the link's port: the WebXR page's built files and the robot model description.

``GET /`` serves ``index.html`` of the static folder, ``GET /<file>`` any file inside it (never
outside: paths are resolved and checked; never a dotfile or anything in a dot folder, which
answer 404 like a missing file; a path over ``MAX_PATH_CHARS`` answers 414), ``GET /model.json``
the JSON from a caller's callable.
The WebSocket endpoint ``/ws`` is left to the handshake.
"""

from __future__ import annotations

import http
import json
import mimetypes
from collections.abc import Callable
from pathlib import Path, PurePath, PurePosixPath
from typing import Any

from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from hal.quest.protocol import WS_PATH

ModelProvider = Callable[[], Any]
MAX_STATIC_BYTES = 64 * 1024 * 1024
#: Longest request path served [characters]; file systems refuse longer names anyway.
MAX_PATH_CHARS = 1024


def response(status: http.HTTPStatus, body: bytes, content_type: str) -> Response:
    headers = Headers(
        [
            ("Content-Type", content_type),
            ("Content-Length", str(len(body))),
            ("Cache-Control", "no-cache"),
            ("Connection", "close"),
        ]
    )
    return Response(status.value, status.phrase, headers, body)


def _text(status: http.HTTPStatus, message: str) -> Response:
    return response(status, f"{message}\n".encode(), "text/plain; charset=utf-8")


class StaticSite:
    """Answers non-WebSocket GETs; returns None for requests the WebSocket handshake should take."""

    def __init__(self, static_dir: str | Path | None, model: ModelProvider | None = None) -> None:
        self.root = None if static_dir is None else Path(static_dir).resolve()
        self.model = model

    def __call__(self, request: Request) -> Response | None:
        path = request.path.split("?", 1)[0]
        if path == WS_PATH or path.startswith(WS_PATH + "/"):
            return None
        if path == "/model.json":
            return self._model()
        return self._file(path)

    def _model(self) -> Response:
        if self.model is None:
            return _text(http.HTTPStatus.NOT_FOUND, "no robot model description is served")
        try:
            data = self.model()
            body = data if isinstance(data, bytes) else json.dumps(data).encode()
        except Exception as exc:  # the provider is caller code; answer 500, keep serving
            return _text(http.HTTPStatus.INTERNAL_SERVER_ERROR, f"model.json failed: {exc}")
        return response(http.HTTPStatus.OK, body, "application/json")

    def _file(self, path: str) -> Response:
        if self.root is None:
            return _text(http.HTTPStatus.NOT_FOUND, "no static folder configured (WebXR page)")
        if len(path) > MAX_PATH_CHARS:
            return _text(http.HTTPStatus.REQUEST_URI_TOO_LONG,
                         f"path of {len(path)} characters; at most {MAX_PATH_CHARS}")  # fmt: skip
        rel = path.lstrip("/") or "index.html"
        not_found = _text(http.HTTPStatus.NOT_FOUND, f"{path[:200]} not found")
        try:
            target = (self.root / rel).resolve()
            if not target.is_relative_to(self.root):
                return _text(http.HTTPStatus.FORBIDDEN, "path outside the static folder")
            if target.is_dir():
                target = target / "index.html"
            hidden = _hidden(PurePosixPath(rel)) or _hidden(target.relative_to(self.root))
            if hidden or not target.is_file() or target.stat().st_size > MAX_STATIC_BYTES:
                return not_found
            body = target.read_bytes()
        except (OSError, ValueError):  # a name too long for the file system, a NUL, a file gone
            return not_found
        ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        if target.suffix in (".js", ".mjs"):
            ctype = "text/javascript"
        return response(http.HTTPStatus.OK, body, ctype)


def _hidden(rel: PurePath) -> bool:
    """Whether a relative path names a dotfile or goes through a dot folder (never served)."""
    return any(part.startswith(".") and part not in (".", "..") for part in rel.parts)
