"""Pages off loopback (`calibrate web --host`, `siwnet-stream --http`): they start only with --token-file,
warn when they do, and then answer no request without the token (Bearer, or the cookie of the one-time
link), on every route, from any Host; in Chromium the link is the way in."""

from __future__ import annotations

import http.client
import subprocess
import sys
from pathlib import Path

import pytest

from siwnet.calibration.calibration import DEFAULT_BEV_SIZE
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.runtime.frames import decode_frame
from siwnet.web.calibration_editor import CalibrationEditor
from siwnet.web.calibration_server import calibration_server
from siwnet.web.page_access import COOKIE_NAME, PageAccess
from siwnet.web.stream_server import stream_server
from siwnet.web.stream_watch import StreamWatch

TOKEN = "s3cret-token-0123456789abcdef"
STREAM = [sys.executable, "-m", "siwnet.commands.stream"]


def request(port: int, method: str, path: str, headers: dict | None = None, body: bytes | None = None):
    """(status, headers, body) of one request to 127.0.0.1:port, with exactly the headers given."""
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        connection.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        for name, value in {"Host": f"127.0.0.1:{port}", **(headers or {})}.items():
            connection.putheader(name, value)
        if body is not None:
            connection.putheader("Content-Type", "application/json")
            connection.putheader("Content-Length", str(len(body)))
        connection.endheaders(body)
        response = connection.getresponse()
        return response.status, dict(response.getheaders()), response.read()
    finally:
        connection.close()


def body_of(method: str) -> bytes | None:
    return None if method == "GET" else b"{}"


@pytest.fixture
def token_file(tmp_path) -> Path:
    path = tmp_path / "token"
    path.write_text(TOKEN + "\n")
    return path


def servers(example_frame, tmp_path):
    """Both page servers, on 0.0.0.0 with a token: (name, server, access, announced codes, output file)."""
    from siwnet.commands.model_choice import open_estimator

    frame = decode_frame(example_frame.read_bytes())
    out = tmp_path / "saved.yaml"
    editor = CalibrationEditor(frame, out, False, None, None, DEFAULT_BEV_SIZE)
    estimator = open_estimator(None, True, None, "cpu", 1, "auto", 10**8)
    made = []
    for name, make in (
        ("calibration", lambda access: calibration_server(editor, "0.0.0.0", 0, access)),
        ("stream", lambda access: stream_server(StreamWatch(estimator), "0.0.0.0", 0, access)),
    ):
        codes: list[str] = []
        access = PageAccess(TOKEN, codes.append)
        made.append((name, make(access).start(), access, codes, out))
    return made


def test_no_route_answers_without_the_token_and_every_route_answers_with_it(example_frame, tmp_path):
    for name, server, access, codes, out in servers(example_frame, tmp_path):
        port = server.server_address[1]
        try:
            routes = sorted(server.routes)
            assert len(routes) >= (8 if name == "calibration" else 7)
            for method, path in routes:
                for headers in (
                    {},
                    {"Host": "evil.example"},
                    {"Authorization": "Bearer wrong-token-0123456789"},
                    {"Authorization": TOKEN},
                    {"Cookie": f"{COOKIE_NAME}=guess"},
                    {"Authorization": f"Bearer {TOKEN}x"},
                ):
                    status, answer, _ = request(port, method, path, headers, body_of(method))
                    assert status == 401, (name, method, path, headers, status)
                    assert answer["WWW-Authenticate"] == 'Bearer realm="siwnet"'
                if path == "/api/save":
                    assert not out.exists()  # none of the refused saves wrote it
                status, _, _ = request(
                    port, method, path, {"Authorization": f"Bearer {TOKEN}", "Host": "evil.example"}, body_of(method)
                )
                assert status != 401, (name, method, path)
            assert out.exists()  # written by the save made with the token (the stream page saves nothing)
            # The one-time link: a cookie for the code printed, once.
            status, _, _ = request(port, "GET", "/login?code=not-the-code")
            assert status == 401
            code = access.code
            status, answer, _ = request(port, "GET", f"/login?code={code}")
            assert status == 303 and answer["Location"] == "/"
            cookie = answer["Set-Cookie"]
            assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
            assert codes and codes[-1] != code and access.code == codes[-1]  # the next browser's link, announced
            assert request(port, "GET", f"/login?code={code}")[0] == 401  # spent
            session = {"Cookie": cookie.split(";")[0]}
            assert request(port, "GET", "/", session)[0] == 200
            assert request(port, "GET", "/stream.js" if name == "stream" else "/api/calibration", session)[0] == 200
        finally:
            server.stop()


def test_host_evil_example_without_the_token_writes_nothing(example_frame, tmp_path, token_file):
    out = tmp_path / "cam.yaml"
    process = subprocess.Popen(
        [
            str(Path(sys.executable).with_name("siwnet")),
            "calibrate",
            "web",
            str(example_frame),
            "--calib",
            DEFAULT_CAMERA,
            "-o",
            str(out),
            "--host",
            "0.0.0.0",
            "--port",
            "0",
            "--token-file",
            str(token_file),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first, warning, link = (process.stdout.readline().strip() for _ in range(3))
        assert first.startswith("calibration page on http://0.0.0.0:"), (first, process.stderr.read())
        assert warning.startswith(
            "warning: the calibration page listens on 0.0.0.0, which other machines reach: "
            f"every request needs the token of {token_file}"
        )
        assert link.startswith("calibration page: one-time login link http://0.0.0.0:") and "/login?code=" in link
        port = int(first.split(":")[2].split("/")[0])
        for headers in ({"Host": "evil.example"}, {"Host": "evil.example", "Origin": "http://evil.example"}):
            status, _, _ = request(port, "POST", "/api/save", headers, b"{}")
            assert status == 401 and not out.exists()
        status, _, _ = request(port, "POST", "/api/save", {"Authorization": f"Bearer {TOKEN}"}, b"{}")
        assert status == 200 and out.is_file()
    finally:
        process.send_signal(2)
        process.wait(10)


@pytest.mark.parametrize("command", ["calibrate", "stream"])
def test_a_page_off_loopback_refuses_to_start_without_a_token(command, example_frame, tmp_path, free_port):
    if command == "calibrate":
        base = [
            str(Path(sys.executable).with_name("siwnet")),
            "calibrate",
            "web",
            str(example_frame),
            "-o",
            str(tmp_path / "cam.yaml"),
            "--host",
            "0.0.0.0",
            "--port",
            "0",
        ]
        option = "--host 0.0.0.0"
        prog = "siwnet calibrate"
    else:
        base = [*STREAM, str(example_frame.parent), "--int8", "--http", f"0.0.0.0:{free_port()}", "--duration", "3"]
        option = "--http 0.0.0.0"
        prog = "siwnet-stream"
    ran = subprocess.run(base, capture_output=True, text=True, timeout=60)
    assert ran.returncode == 2 and ran.stdout == ""
    assert ran.stderr.strip().splitlines() == [
        f"{prog}: {option}: a page on an address other machines reach needs "
        "--token-file FILE (every request must then carry its token; "
        "docs/stream.md#pages-off-loopback)"
    ]
    (tmp_path / "short").write_text("abc\n")
    ran = subprocess.run([*base, "--token-file", str(tmp_path / "short")], capture_output=True, text=True, timeout=60)
    assert ran.returncode == 2 and "expected one token of at least 16 printable characters" in ran.stderr
    assert len(ran.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_one_time_link_lets_chromium_in_and_nothing_else_does(
    example_frame, tmp_path, token_file, chromium, mjpeg_camera, free_port
):
    out = tmp_path / "cam.yaml"
    process = subprocess.Popen(
        [
            str(Path(sys.executable).with_name("siwnet")),
            "calibrate",
            "web",
            str(example_frame),
            "--calib",
            DEFAULT_CAMERA,
            "-o",
            str(out),
            "--host",
            "0.0.0.0",
            "--port",
            "0",
            "--token-file",
            str(token_file),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lines = [process.stdout.readline().strip() for _ in range(3)]
        link = lines[2].split()[-1].replace("0.0.0.0", "127.0.0.1")
        base = link.split("/login")[0] + "/"
        stranger = chromium.new_context()
        assert stranger.new_page().goto(base).status == 401  # no link, no page
        stranger.close()
        context = chromium.new_context(viewport={"width": 1400, "height": 900})
        page = context.new_page()
        errors = []
        page.on("console", lambda message: message.type == "error" and errors.append(message.text))
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.goto(link)
        assert page.url == base  # redirected to the page, the code gone from the address bar
        page.wait_for_selector('circle[data-corner="TL"]')
        page.wait_for_function(
            "document.getElementById('bev').complete && document.getElementById('bev').naturalWidth === 324"
        )
        page.click("#save")
        page.wait_for_function("document.getElementById('save-result').textContent !== ''")
        assert page.locator("#save-result").inner_text() == f"wrote {out}" and out.is_file()
        assert errors == []
        # The same link in another browser: spent.
        late = chromium.new_context()
        assert late.new_page().goto(link).status == 401
        late.close()
        # The next link, printed for the next browser, works once.
        announced = process.stdout.readline().strip()
        assert announced.startswith("calibration page: next one-time login link ")
        other = chromium.new_context()
        assert other.new_page().goto(announced.split()[-1].replace("0.0.0.0", "127.0.0.1")).status == 200
        other.close()
        context.close()
    finally:
        process.send_signal(2)
        process.wait(10)
    # The live page: its link in Chromium shows the camera; without it, 401.
    port = free_port()
    with mjpeg_camera(10) as camera:
        stream = subprocess.Popen(
            [
                *STREAM,
                camera.url,
                "--int8",
                "--rate",
                "4",
                "--threads",
                "1",
                "-o",
                str(tmp_path / "records.jsonl"),
                "--http",
                f"0.0.0.0:{port}",
                "--token-file",
                str(token_file),
                "--duration",
                "40",
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            warning, link_line = (stream.stderr.readline().strip() for _ in range(2))
            assert warning.startswith("siwnet-stream: warning: the live page listens on 0.0.0.0"), warning
            link = link_line.split()[-1].replace("0.0.0.0", "127.0.0.1")
            context = chromium.new_context()
            assert context.new_page().goto(f"http://127.0.0.1:{port}/api/frame.jpg").status == 401
            page = context.new_page()
            errors = []
            page.on("console", lambda message: message.type == "error" and errors.append(message.text))
            page.goto(link)
            page.wait_for_function("document.getElementById('frame').naturalWidth === 1280", timeout=30000)
            assert errors == []
            context.close()
        finally:
            stream.send_signal(15)
            assert stream.wait(30) == 0


def test_a_loopback_page_keeps_its_host_check_and_asks_for_a_token_when_given_one(example_frame, tmp_path):
    frame = decode_frame(example_frame.read_bytes())
    editor = CalibrationEditor(frame, tmp_path / "saved.yaml", False, None, None, DEFAULT_BEV_SIZE)
    server = calibration_server(editor, "127.0.0.1", 0, PageAccess(TOKEN)).start()
    port = server.server_address[1]
    try:
        assert request(port, "GET", "/api/calibration")[0] == 401
        assert request(port, "GET", "/api/calibration", {"Authorization": f"Bearer {TOKEN}"})[0] == 200
        # The Host check comes first: the token does not make a rebound name acceptable on loopback.
        assert (
            request(port, "POST", "/api/save", {"Authorization": f"Bearer {TOKEN}", "Host": "evil.example"}, b"{}")[0]
            == 403
        )
        assert not (tmp_path / "saved.yaml").exists()
    finally:
        server.stop()
    with pytest.raises(ValueError, match="serves only with a token"):
        calibration_server(editor, "0.0.0.0", 0)  # the library refuses too, not only the commands
