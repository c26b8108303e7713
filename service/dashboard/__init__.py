"""The dashboard: one static page over the /v1 API, served at ``/`` by ``primo serve``.

``index.html``, ``app.js`` and ``style.css`` in this folder are the whole of it: vanilla
JavaScript, no build step, nothing fetched from elsewhere. The page itself is public (it holds
no data); everything it shows comes from /v1, with the API key the page asks for when the server
has one (sent as ``Authorization: Bearer KEY`` on every request, the event stream read with
``fetch`` since ``EventSource`` cannot send headers). Assets are served by name from a fixed
table, never from a path in the request.
"""
from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse

from ..errors import ApiError

FOLDER = Path(__file__).parent
# name -> media type: the files the page is made of.
ASSETS = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
          "style.css": "text/css; charset=utf-8"}
# The page is small and changes with the server's version: the browser asks again every time.
HEADERS = {"Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"}


def mount(app: FastAPI) -> None:
    """Serve the page at ``/`` and its assets at ``/dashboard/NAME`` (outside the OpenAPI schema)."""

    @app.get("/", include_in_schema=False)
    def dashboard() -> FileResponse:
        return FileResponse(FOLDER / "index.html", media_type=ASSETS["index.html"], headers=HEADERS)

    @app.get("/dashboard/{name}", include_in_schema=False)
    def asset(name: str) -> FileResponse:
        if name not in ASSETS:
            raise ApiError(404, "not_found", f"no dashboard file {name!r}; files: {', '.join(ASSETS)}")
        return FileResponse(FOLDER / name, media_type=ASSETS[name], headers=HEADERS)
