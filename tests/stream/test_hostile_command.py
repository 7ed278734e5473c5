"""siwnet-stream against hostile outputs, signals and cameras: one line, the right exit code, nothing lost."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from siwnet.commands import stream

# The console script's entry point, which blocks the stop signals before its imports.
SCRIPT = [sys.executable, "-c", "import sys; from siwnet.commands.main import stream; sys.exit(stream())"]


def folder_stream(tmp_path, *extra):
    folder = tmp_path / "watch"
    folder.mkdir(exist_ok=True)
    return [str(folder), "--int8", "--threads", "1", "--stale-after", "0.2", *extra]


def one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_a_file_that_is_not_a_record_file_is_refused_and_left_as_it_was(tmp_path, capsys):
    other = tmp_path / "results.parquet"
    other.write_bytes(b"PAR1\x15\x04binary table PAR1")
    assert stream.main(folder_stream(tmp_path, "--duration", "0.5", "-o", str(other))) == 2
    assert "is not a siwnet-stream record file" in one_line(capsys.readouterr().err)
    assert other.read_bytes() == b"PAR1\x15\x04binary table PAR1"


def test_a_record_file_is_appended_to_and_a_cut_last_line_is_ended_first(tmp_path, capsys):
    out = tmp_path / "records.jsonl"
    assert stream.main(folder_stream(tmp_path, "--duration", "0.5", "-o", str(out), "-q")) == 0
    first = out.read_text()
    out.write_text(first + '{"schema": 1, "seq"')  # a record cut short by a kill
    assert stream.main(folder_stream(tmp_path, "--duration", "0.5", "-o", str(out), "-q")) == 0
    lines = out.read_text().splitlines()
    assert lines[len(first.splitlines())] == '{"schema": 1, "seq"'
    assert all(json.loads(line)["status"] == "stale" for i, line in enumerate(lines) if i != len(first.splitlines()))


def test_a_full_disk_is_one_line_and_exit_2(tmp_path, capsys):
    assert stream.main(folder_stream(tmp_path, "--duration", "2", "-o", "/dev/full")) == 2
    assert "cannot write to /dev/full: No space left on device" in one_line(capsys.readouterr().err)


def test_a_fifo_without_a_reader_is_refused_at_once(tmp_path, capsys):
    fifo = tmp_path / "records.fifo"
    os.mkfifo(fifo)
    start = time.monotonic()
    assert stream.main(folder_stream(tmp_path, "--duration", "1", "-o", str(fifo))) == 2
    assert time.monotonic() - start < 30  # loading the model, not waiting for a reader
    assert "is a FIFO that no program reads" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize(
    "reply,message",
    [
        (b"\x00\x01garbage\r\n\r\n", "a malformed HTTP response (BadStatusLine"),
        (
            b"HTTP/1.0 200 OK\r\n" + b"".join(b"X-%d: y\r\n" % i for i in range(150)) + b"\r\n",
            "got more than 100 headers",
        ),
    ],
)
def test_a_garbled_camera_at_the_start_is_one_line_and_exit_2(mjpeg_server, capsys, reply, message):
    with mjpeg_server.ScriptedCamera(lambda number, sock, stopped: sock.sendall(reply)) as server:
        assert stream.main([server.url, "--int8", "--threads", "1", "--duration", "2"]) == 2
    assert message in one_line(capsys.readouterr().err)


def test_duration_bounds_a_start_on_headers_that_trickle_in(mjpeg_server, capsys):
    def script(number, sock, stopped):
        for byte in mjpeg_server.HEADERS[:-2] + b"X-Slow: " + b"y" * 10000:
            if stopped.is_set():
                return
            sock.sendall(bytes([byte]))
            time.sleep(0.01)

    with mjpeg_server.ScriptedCamera(script) as server:
        start = time.monotonic()
        assert stream.main([server.url, "--int8", "--threads", "1", "--duration", "1.5"]) == 2
        assert time.monotonic() - start < 1.5 + 10  # the model's loading, then at most --duration
    assert "no complete HTTP response within 1.5 s" in one_line(capsys.readouterr().err)


def _start(tmp_path, *extra):
    out = tmp_path / "records.jsonl"
    process = subprocess.Popen(
        [*SCRIPT, *folder_stream(tmp_path, "-o", str(out), *extra)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return process, out


def _wait_for_records(out, process, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not (out.exists() and out.read_text().count("\n") >= 1):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)


@pytest.mark.parametrize("delay_s", [0.25, 0.4, 0.8])  # from the end of the interpreter's own start (~0.1 s)
@pytest.mark.slow
def test_sigterm_during_the_start_ends_with_exit_0(tmp_path, delay_s):
    process, _ = _start(tmp_path)
    try:
        time.sleep(delay_s)
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 0, (process.returncode, stderr)
    assert "stopped by SIGTERM" in stderr


def test_repeated_sigterms_end_with_exit_0_and_the_summary(tmp_path):
    process, out = _start(tmp_path)
    try:
        _wait_for_records(out, process)
        for _ in range(20):
            process.send_signal(signal.SIGTERM)
            time.sleep(0.01)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 0, (process.returncode, stderr)
    assert "stopped by SIGTERM" in stderr and "stale records" in stderr


@pytest.mark.slow
def test_sighup_is_said_and_the_stream_goes_on(tmp_path):
    process, out = _start(tmp_path)
    try:
        _wait_for_records(out, process)
        process.send_signal(signal.SIGHUP)
        time.sleep(0.6)
        assert process.poll() is None
        before = out.read_text().count("\n")
        time.sleep(0.5)
        assert out.read_text().count("\n") > before  # still writing records
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 0, stderr
    lines = stderr.splitlines()
    assert len(lines) == 2 and "SIGHUP: nothing to reload" in lines[0] and "stopped by SIGTERM" in lines[1]


def test_a_file_name_that_is_not_utf8_is_a_record_in_the_file_not_a_crash(tmp_path):
    process, out = _start(tmp_path, "--settle", "0.05")
    try:
        _wait_for_records(out, process)
        open(os.path.join(os.fsencode(tmp_path / "watch"), b"bad\xff.jpg"), "wb").close()
        deadline = time.monotonic() + 30
        while "bad\\\\xff.jpg" not in out.read_text(errors="replace"):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 0 and "Traceback" not in stderr, stderr
    records = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    assert any(r["status"] == "error" and r["error"].startswith("bad\\xff.jpg: ") for r in records)
