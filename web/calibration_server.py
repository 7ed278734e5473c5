"""The routes of the calibration page (`siwnet calibrate web`): the page's files and its JSON API.

GET  /                  the page              GET  /api/calibration   the state (JSON)
PUT  /api/roi           four corners          PUT  /api/ground        the ground geometry
GET  /api/bev.png       the BEV of the frame  GET  /api/frame.jpg     the frame
POST /api/save          write the output file
"""

from __future__ import annotations

from siwnet.web.calibration_editor import CalibrationEditor
from siwnet.web.http_server import PageServer, Response, page_file
from siwnet.web.page_access import PageAccess


def calibration_server(editor: CalibrationEditor, host: str, port: int, access: PageAccess | None = None) -> PageServer:
    """A PageServer for the editor (not yet serving: call serve_forever() or start()); access: its token."""
    routes = {
        ("GET", "/"): lambda request: page_file("calibration.html"),
        ("GET", "/calibration.js"): lambda request: page_file("calibration.js"),
        ("GET", "/style.css"): lambda request: page_file("style.css"),
        ("GET", "/api/calibration"): lambda request: Response.json(editor.state()),
        ("PUT", "/api/roi"): lambda request: Response.json(editor.set_roi(request.body)),
        ("PUT", "/api/ground"): lambda request: Response.json(editor.set_ground(request.body)),
        ("GET", "/api/bev.png"): lambda request: Response(editor.bev_png(), "image/png"),
        ("GET", "/api/frame.jpg"): lambda request: Response(editor.frame_jpeg, "image/jpeg"),
        ("POST", "/api/save"): lambda request: Response.json(editor.save()),
    }
    return PageServer(host, port, routes, access)
