"""Recordings that survive a power cut: siwnet-stream's JSONL, CSV and MCAP files after SIGKILL at random moments.

The stream runs as a process on a 10 fps MJPEG camera stand-in and also sends every record as
a UDP datagram to the test, which notes when each arrived; after the kill, every record that
arrived 1 s or more before it must be in the file, equal to its datagram, with nothing missing
before it. MCAP files are read with the mcap library's stream reader and with Foxglove's
(@mcap/core, examples/mcap_reader), neither told that the file was cut short.
"""

import csv
import io
import json
import random
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from siwnet.models import DEFAULT_INT8_MODEL
from siwnet.stream.csv_records import CSV_FIELDS, HEADER

COMMAND = [sys.executable, "-m", "siwnet.commands.stream"]
FORMATS = ("jsonl", "csv", "mcap")
LOSS_S = 1.0  # the goal: at most the last second of records lost


class DatagramLog:
    """Each record's datagram with its arrival time on this host's monotonic clock, from a thread."""

    def __init__(self):
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(0.1)
        self.address = f"127.0.0.1:{self.socket.getsockname()[1]}"
        self.arrivals: list[tuple[float, dict]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.socket.recv(65535)
            except TimeoutError:
                continue
            self.arrivals.append((time.monotonic(), json.loads(data)))

    def close(self):
        time.sleep(0.2)  # what was sent before the kill is in the socket's buffer: take it too
        self._stop.set()
        self._thread.join()
        self.socket.close()


def read_jsonl(path):
    lines = path.read_bytes().split(b"\n")
    records = [json.loads(line) for line in lines[:-1]]  # every complete line is a record
    return records


def read_csv(path):
    text = path.read_text(encoding="utf-8")
    assert text.startswith(HEADER)
    complete = text[: text.rfind("\n") + 1]  # a row cut short by the kill is not a record yet
    rows = list(csv.DictReader(io.StringIO(complete)))
    assert all(None not in row and len(row) == len(CSV_FIELDS) for row in rows)
    return [
        {
            "seq": int(row["seq"]),
            "status": row["status"],
            "friction": float(row["friction"]) if row["friction"] else None,
        }
        for row in rows
    ]


def read_mcap_python(path):
    """The mcap library's stream reader, up to where the file ends (EndOfFile at a cut)."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory

    factory, schemas, decoders, messages = DecoderFactory(), {}, {}, []
    with open(path, "rb") as file:
        try:
            for record in StreamReader(file, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    decoders[record.id] = factory.decoder_for(record.message_encoding, schemas[record.schema_id])
                elif isinstance(record, Message):
                    message = decoders[record.channel_id](record.data)
                    messages.append({"seq": record.sequence, "status": message.status, "friction": message.friction})
        except EndOfFile:
            pass
    return messages


def read_mcap_foxglove(reader, path):
    messages, end = reader.read(path)
    return [{"seq": m["sequence"], "status": m["status"], "friction": m["friction"]} for m in messages], end


STATUS_CODES = {"ok": 0, "late": 1, "error": 2, "stale": 3}


def same(record: dict, datagram: dict, kind: str) -> bool:
    if kind == "jsonl":
        return record == datagram
    status = STATUS_CODES[datagram["status"]] if kind == "mcap" else datagram["status"]
    friction = datagram["friction"]
    if friction is None:
        return record["status"] == status and (record["friction"] is None or record["friction"] != record["friction"])
    return record["status"] == status and record["friction"] == pytest.approx(friction, abs=1e-6)


def start_stream(url, camera, out, log):
    return subprocess.Popen(
        [
            *COMMAND,
            url,
            "--model",
            str(DEFAULT_INT8_MODEL),
            "--calib",
            str(camera),
            "-o",
            str(out),
            "--udp",
            log.address,
            "--threads",
            "1",
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def kill_and_check(kind, url, camera, tmp_path, foxglove, after_s: float, run: int):
    out = tmp_path / f"run{run}.{kind}"
    log = DatagramLog()
    process = start_stream(url, camera, out, log)
    try:
        deadline = time.monotonic() + 60
        while not log.arrivals:
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "no record in time"
            time.sleep(0.01)
        time.sleep(after_s)
        killed_at = time.monotonic()
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
        process.stderr.close()
        log.close()
    due = [datagram for arrived, datagram in log.arrivals if arrived <= killed_at - LOSS_S]
    readings = {
        "jsonl": lambda: [read_jsonl(out)],
        "csv": lambda: [read_csv(out)],
        "mcap": lambda: [read_mcap_python(out), read_mcap_foxglove(foxglove, out)[0]],
    }[kind]()
    for records in readings:
        assert [r["seq"] for r in records] == list(range(len(records)))  # nothing lost before the last one
        assert len(records) >= len(due), (kind, after_s, len(records), len(due))
        assert all(same(records[d["seq"]], d, kind) for d in due), (kind, after_s)
        # the oldest record lost: how long before the kill it had arrived (0 when none was lost)
        lost = [killed_at - arrived for arrived, datagram in log.arrivals if datagram["seq"] >= len(records)]
        print(
            f"{kind} kill {run} at {after_s:.3f} s: {len(records)} records read, {len(log.arrivals)} sent, "
            f"oldest lost {1000 * max(lost, default=0):.0f} ms before the kill"
        )
    return len(due)


def kills(count: int, kind: str, mjpeg_server, small_jpegs, small_camera_path, tmp_path, foxglove):
    if kind == "mcap":
        pytest.importorskip("mcap_ros2")
        foxglove.skip_if_missing()
    moments = random.Random(f"{kind}-{count}").sample(range(4000), count)  # ms after the first record
    checked = 0
    with mjpeg_server.MjpegServer(small_jpegs, fps=10) as server:
        for run, moment in enumerate(moments):
            checked += kill_and_check(kind, server.url, small_camera_path, tmp_path, foxglove, moment / 1000, run)
    assert checked > 0  # some kills came late enough that records were due


@pytest.mark.parametrize("kind", FORMATS)
@pytest.mark.slow
def test_sigkill_loses_at_most_the_last_second(
    kind, mjpeg_server, small_jpegs, small_camera_path, tmp_path, foxglove_mcap_reader
):
    kills(3, kind, mjpeg_server, small_jpegs, small_camera_path, tmp_path, foxglove_mcap_reader)


@pytest.mark.slow
@pytest.mark.parametrize("kind", FORMATS)
def test_sigkill_at_twenty_random_moments_loses_at_most_the_last_second(
    kind, mjpeg_server, small_jpegs, small_camera_path, tmp_path, foxglove_mcap_reader
):
    kills(20, kind, mjpeg_server, small_jpegs, small_camera_path, tmp_path, foxglove_mcap_reader)


@pytest.mark.slow
def test_a_clean_end_writes_the_mcap_summary_both_readers_see(
    mjpeg_server, small_jpegs, small_camera_path, tmp_path, foxglove_mcap_reader
):
    pytest.importorskip("mcap_ros2")
    foxglove_mcap_reader.skip_if_missing()
    from mcap.reader import make_reader

    out = tmp_path / "drive.mcap"
    log = DatagramLog()
    with mjpeg_server.MjpegServer(small_jpegs, fps=10) as server:
        process = start_stream(server.url, small_camera_path, out, log)
        deadline = time.monotonic() + 60
        while len(log.arrivals) < 15:
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=30) == 0, process.stderr.read().decode()
        process.stderr.close()
    log.close()
    with open(out, "rb") as file:
        summary = make_reader(file).get_summary()
    assert summary.statistics.message_count == len(log.arrivals) >= 15
    assert summary.statistics.chunk_count >= 2 and len(summary.chunk_indexes) == summary.statistics.chunk_count
    messages, end = read_mcap_foxglove(foxglove_mcap_reader, out)
    assert end["complete"] and end["unread_bytes"] == 0 and end["statistics_message_count"] == len(messages)
    assert all(same(m, d, "mcap") for m, (_, d) in zip(messages, log.arrivals, strict=True))


@pytest.mark.slow
def test_csv_records_are_the_json_fields_appended_under_one_header(
    mjpeg_server, small_jpegs, small_camera_path, tmp_path
):
    out = tmp_path / "records.csv"
    with mjpeg_server.MjpegServer(small_jpegs, fps=10) as server:
        for _ in range(2):  # a restarted service appends under the same header
            log = DatagramLog()
            done = subprocess.run(
                [
                    *COMMAND,
                    server.url,
                    "--model",
                    str(DEFAULT_INT8_MODEL),
                    "--calib",
                    str(small_camera_path),
                    "-o",
                    str(out),
                    "--udp",
                    log.address,
                    "--threads",
                    "1",
                    "--duration",
                    "1.5",
                    "--quiet",
                ],
                capture_output=True,
                text=True,
                timeout=120,
            )
            log.close()
            assert done.returncode == 0, done.stderr
    text = out.read_text(encoding="utf-8")
    assert text.count(HEADER) == 1 and text.startswith(HEADER)
    rows = list(csv.DictReader(io.StringIO(text)))
    assert tuple(rows[0]) == CSV_FIELDS == tuple(log.arrivals[0][1])
    second_run = rows[-len(log.arrivals) :]
    assert second_run[0]["seq"] == "0" and len(rows) > len(second_run)
    for row, (_, datagram) in zip(second_run, log.arrivals, strict=True):
        assert row == {name: "" if value is None else str(value) for name, value in datagram.items()}


def test_a_csv_file_of_another_kind_is_refused_and_left_as_it_was(small_camera_path, tmp_path):
    out = tmp_path / "labels.csv"
    out.write_text("image,grip\nframe.jpg,0.4\n")
    done = subprocess.run(
        [
            *COMMAND,
            "http://127.0.0.1:9/none",
            "--model",
            str(DEFAULT_INT8_MODEL),
            "--calib",
            str(small_camera_path),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert "not a siwnet-stream CSV record file" in done.stderr
    assert out.read_text() == "image,grip\nframe.jpg,0.4\n"
