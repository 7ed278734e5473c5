"""siwnet-stream as a process: the bundled camera and model on a live stream, SIGTERM, refusals at start."""

import json
import signal
import socket
import subprocess
import sys
import time

import pytest

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands import stream
from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL
from siwnet.runtime.estimator import FrictionEstimator

COMMAND = [sys.executable, "-m", "siwnet.commands.stream"]


def wait_for_lines(path, count: int, process, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not (path.exists() and path.read_text().count("\n") >= count):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no records in time"
        time.sleep(0.05)


@pytest.mark.slow
def test_the_bundled_camera_and_model_on_a_live_stream_with_udp(mjpeg_server, repo_root, tmp_path):
    """1920x1024 example frames at 30 fps; each record's friction is the one siwnet-infer's estimator gives
    the frame it names (the server sends the 8 example frames in turn, from frame 0 for each client)."""
    paths = sorted((repo_root / "examples" / "frames").glob("*.jpg"))
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(5.0)
    out = tmp_path / "records.jsonl"
    with mjpeg_server.MjpegServer([p.read_bytes() for p in paths], fps=30) as server:
        done = subprocess.run(
            [
                *COMMAND,
                server.url,
                "--rate",
                "1",
                "--duration",
                "3",
                "-o",
                str(out),
                "--udp",
                f"127.0.0.1:{receiver.getsockname()[1]}",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    datagrams = [json.loads(receiver.recv(65535)) for _ in lines]
    receiver.close()
    records = [json.loads(line) for line in lines]
    assert 2 <= len(records) <= 4 and datagrams == records  # --rate 1 for 3 s
    assert all(r["status"] in ("ok", "late") for r in records)
    estimator = FrictionEstimator(DEFAULT_MODEL, DEFAULT_CAMERA)
    for record in records:
        expected = estimator.estimate_file(paths[record["frame"] % len(paths)])
        assert record["friction"] == pytest.approx(expected.friction, abs=1e-6)
        assert record["upper"] == pytest.approx(expected.upper, abs=1e-6)
    assert "estimates" in done.stderr and "frame age p50" in done.stderr and done.stderr.count("\n") == 1


def test_sigterm_mid_stream_ends_cleanly_with_every_line_complete(
    mjpeg_server, small_jpegs, small_camera_path, tmp_path
):
    out = tmp_path / "records.jsonl"
    with mjpeg_server.MjpegServer(small_jpegs, fps=30) as server:
        process = subprocess.Popen(
            [
                *COMMAND,
                server.url,
                "--model",
                str(DEFAULT_INT8_MODEL),
                "--calib",
                str(small_camera_path),
                "-o",
                str(out),
                "--threads",
                "1",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            wait_for_lines(out, 5, process)
            process.send_signal(signal.SIGTERM)
            _, stderr = process.communicate(timeout=30)
        finally:
            process.kill()
    assert process.returncode == 0, stderr
    text = out.read_text()
    assert text.endswith("\n")
    records = [json.loads(line) for line in text.splitlines()]
    assert [r["seq"] for r in records] == list(range(len(records))) and len(records) >= 5
    assert "stopped by SIGTERM" in stderr and f"{len(records)} estimates" in stderr


@pytest.mark.parametrize(
    "arguments,message",
    [
        (["http://127.0.0.1:9/stream"], "cannot open http://127.0.0.1:9/stream"),
        (["no-such-video.avi"], "no-such-video.avi: no such file"),
        (["{folder}", "--every-frame"], "--every-frame is for video files"),
        (["{folder}", "--rate", "0"], "--rate must be more than 0"),
        (["{folder}", "--udp", "localhost"], "expected HOST:PORT"),
        (["{folder}", "--model", "missing.onnx"], "missing.onnx: model file not found"),
    ],
)
def test_what_keeps_the_stream_from_starting_is_one_line_and_exit_2(tmp_path, arguments, message, capsys):
    arguments = [a.format(folder=tmp_path) for a in arguments]
    assert stream.main(arguments if "--model" in arguments else [*arguments, "--int8"]) == 2
    captured = capsys.readouterr()
    assert message in captured.err and captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert captured.out == ""
