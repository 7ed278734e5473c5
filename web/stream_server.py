"""The routes of the stream page (`siwnet-stream --http`): the page's files and its JSON API.

GET /               the page                 GET /api/latest     the newest record (JSON line schema)
GET /api/history    the last minutes' records GET /api/frame.jpg  the newest annotated frame
"""

from __future__ import annotations

import re

from siwnet.web.http_server import PageServer, Response, WebRequestError, page_file
from siwnet.web.page_access import PageAccess
from siwnet.web.stream_watch import StreamWatch


def stream_server(watch: StreamWatch, host: str, port: int, access: PageAccess | None = None) -> PageServer:
    """A PageServer for the watch (not yet serving: call start()); access: its token."""

    def history(request) -> Response:
        after = (request.query.get("after") or ["-1"])[0]
        if not re.fullmatch(r"-?[0-9]{1,18}", after):  # a record number: int() would take "1_0" or fail on "--5"
            raise WebRequestError(f"after={after!r}: expected a record number")
        return Response.json(watch.history(int(after)))

    routes = {
        ("GET", "/"): lambda request: page_file("stream.html"),
        ("GET", "/stream.js"): lambda request: page_file("stream.js"),
        ("GET", "/style.css"): lambda request: page_file("style.css"),
        ("GET", "/api/latest"): lambda request: Response.json(watch.latest()),
        ("GET", "/api/history"): history,
        ("GET", "/api/frame.jpg"): lambda request: Response(watch.frame_jpeg(), "image/jpeg"),
    }
    return PageServer(host, port, routes, access)
