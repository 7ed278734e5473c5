"""siwnet-stream's per-wheel-track numbers: the JSON lines, CSV rows, UDP datagrams and /api/latest of a run with the
tracks model and a camera file with tracks carry siwnet-infer's track keys with siwnet-infer's
numbers for the same frames; a run without tracks (either side) has the records it always had."""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

from siwnet.batch.results import FIELDS, TRACK_FIELDS
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.infer import main as infer
from siwnet.models import DEFAULT_MODEL, TRACKS_MODEL
from siwnet.stream.csv_records import CSV_FIELDS
from siwnet.stream.records import StreamRecord

COMMAND = [sys.executable, "-m", "siwnet.commands.stream"]
JSON_KEYS = list(CSV_FIELDS)  # the JSON line's keys of a run without tracks, in order


def camera_without_tracks(tmp_path):
    path = tmp_path / "no_tracks.yaml"
    path.write_text(
        "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    )
    return path


@pytest.fixture
def free_port():
    def pick() -> int:
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            return probe.getsockname()[1]

    return pick


def latest(port):
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/latest", timeout=10) as response:
            return json.loads(response.read())
    except urllib.error.HTTPError:
        return None  # 503: no record yet


def stream_folder(repo_root, tmp_path, free_port, model, camera, output, frames=3, extra=()):
    """siwnet-stream on a watch folder that the test fills with `frames` example frames and one broken
    file, as a recorder does (a .part file renamed, one after the other); (records file, the last
    /api/latest answer, the frames' names in order)."""
    folder = tmp_path / "spool"
    folder.mkdir(exist_ok=True)
    port = free_port()
    process = subprocess.Popen(
        [
            *COMMAND,
            str(folder),
            "--model",
            str(model),
            "--calib",
            str(camera),
            "-o",
            str(output),
            "--http",
            f"127.0.0.1:{port}",
            "--threads",
            "1",
            "--settle",
            "0.1",
            "--stale-after",
            "30",
            "--duration",
            "90",
            *extra,
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    names = []
    try:
        assert "live page on http://127.0.0.1:" in process.stderr.readline()
        sources = sorted((repo_root / "examples" / "frames").glob("*.jpg"))[:frames]
        contents = [path.read_bytes() for path in sources] + [b"\xff\xd8 not a frame"]
        for k, data in enumerate(contents):
            name = f"{k:02d}_{'broken' if k == len(sources) else sources[k].stem}.jpg"
            part = folder / f"{name}.part"
            part.write_bytes(data)
            part.rename(folder / name)
            names.append(name)
            # One frame at a time: the newest frame wins, and here every frame must get its record.
            deadline = time.monotonic() + 60
            while (answer := latest(port)) is None or answer["seq"] < k:
                assert time.monotonic() < deadline and process.poll() is None, "no record for a new frame"
                time.sleep(0.1)
    finally:
        process.send_signal(15)
        stderr = process.stderr.read()
        assert process.wait(30) == 0, stderr
    return answer, names


def infer_rows(folder_files, tmp_path, model, camera):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    for name, data in folder_files:
        (inputs / name).write_bytes(data)
    output = tmp_path / "infer.jsonl"
    infer([str(inputs), "--model", str(model), "--calib", str(camera), "-o", str(output), "-q", "--threads", "1"])
    return [json.loads(line) for line in output.read_text().splitlines()]


@pytest.mark.slow
def test_a_tracks_run_has_infers_track_keys_and_numbers_in_its_records_and_api(repo_root, tmp_path, free_port):
    out = tmp_path / "records.jsonl"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", 0))
        udp.settimeout(2.0)
        udp_target = ["--udp", f"127.0.0.1:{udp.getsockname()[1]}"]
        answer, names = stream_folder(
            repo_root, tmp_path, free_port, TRACKS_MODEL, DEFAULT_CAMERA, out, extra=udp_target
        )
        datagrams = [json.loads(udp.recv(65535)) for _ in range(4)]
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert datagrams == records  # each record's datagram, track keys and all
    assert [r["status"].replace("late", "ok") for r in records] == ["ok", "ok", "ok", "error"], records
    assert all(list(r) == JSON_KEYS + list(TRACK_FIELDS) for r in records)
    assert all(r[key] is None for key in TRACK_FIELDS for r in records[3:])  # no numbers on an error record
    assert answer == records[-1]  # /api/latest is the newest JSON line, key for key
    spool = tmp_path / "spool"
    expected = infer_rows(
        [(name, (spool / name).read_bytes()) for name in names], tmp_path, TRACKS_MODEL, DEFAULT_CAMERA
    )
    assert [os.path.basename(row["image"]) for row in expected] == names
    for record, row in zip(records[:3], expected[:3], strict=True):
        # The same frame through the same model: the whole-ROI and the track numbers to the last digit.
        assert {key: record[key] for key in (*FIELDS[2:7], *TRACK_FIELDS)} == {
            key: row[key] for key in (*FIELDS[2:7], *TRACK_FIELDS)
        }
        for track in ("left", "right"):
            assert 0 <= record[f"lower_{track}"] <= record[f"friction_{track}"] <= record[f"upper_{track}"] <= 1
    # Wheel tracks that read differently: these are two numbers, not one copied twice.
    assert any(r["friction_left"] != r["friction_right"] for r in records[:3])


@pytest.mark.slow
def test_csv_records_of_a_tracks_run_have_the_track_columns_after_error(repo_root, tmp_path, free_port):
    out = tmp_path / "records.csv"
    answer, _ = stream_folder(repo_root, tmp_path, free_port, TRACKS_MODEL, DEFAULT_CAMERA, out, frames=1)
    with open(out, newline="") as file:
        rows = list(csv.DictReader(file))
    assert tuple(rows[0]) == CSV_FIELDS + TRACK_FIELDS
    assert [row["status"].replace("late", "ok") for row in rows] == ["ok", "error"]
    assert float(rows[0]["friction_left"]) >= 0 and rows[1]["friction_left"] == ""
    assert rows[1] == {key: "" if value is None else str(value) for key, value in answer.items()}


@pytest.mark.slow
@pytest.mark.parametrize("side", ["model", "camera"])
def test_a_run_without_tracks_on_either_side_keeps_the_records_and_api_it_had(side, repo_root, tmp_path, free_port):
    model, camera = (
        (DEFAULT_MODEL, DEFAULT_CAMERA) if side == "model" else (TRACKS_MODEL, camera_without_tracks(tmp_path))
    )
    out = tmp_path / "records.jsonl"
    answer, _ = stream_folder(repo_root, tmp_path, free_port, model, camera, out, frames=1)
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["status"].replace("late", "ok") for r in records] == ["ok", "error"]
    assert all(list(r) == JSON_KEYS for r in records) and list(answer) == JSON_KEYS
    csv_out = tmp_path / "records.csv"
    (tmp_path / "spool").rename(tmp_path / "spool-first")
    stream_folder(repo_root, tmp_path, free_port, model, camera, csv_out, frames=1)
    assert csv_out.read_text().splitlines()[0] == ",".join(CSV_FIELDS)


def test_a_record_of_a_tracks_run_without_numbers_has_the_track_keys_null():
    record = StreamRecord(0, "stale", None, None, None, None, None, error="no frame for 1.0 s", tracks=True)
    values = record.as_dict()
    assert list(values) == JSON_KEYS + list(TRACK_FIELDS) and all(values[key] is None for key in TRACK_FIELDS)
    assert list(StreamRecord(0, "stale", None, None, None, None, None).as_dict()) == JSON_KEYS


@pytest.mark.slow
def test_fused_records_and_rows_keep_their_tracks_fused(repo_root, tmp_path, free_port):
    out = tmp_path / "records.jsonl"
    _, names = stream_folder(
        repo_root, tmp_path, free_port, TRACKS_MODEL, DEFAULT_CAMERA, out, extra=["--smooth", "60"]
    )
    records = [json.loads(line) for line in out.read_text().splitlines()]
    spool = tmp_path / "spool"
    frames = infer_rows([(name, (spool / name).read_bytes()) for name in names], tmp_path, TRACKS_MODEL, DEFAULT_CAMERA)
    assert [r["status"].replace("late", "ok") for r in records] == ["ok", "ok", "ok", "error"]
    for record in records[:3]:
        assert all(record[key] is not None for key in TRACK_FIELDS)  # fused, not dropped
        for track in ("left", "right"):
            assert record[f"lower_{track}"] <= record[f"friction_{track}"] <= record[f"upper_{track}"]
    # The first frame's own numbers; then each track fused with the frames before it, as the whole road is.
    assert records[0]["friction_left"] == frames[0]["friction_left"]
    assert records[2]["friction_left"] != frames[2]["friction_left"]
    assert records[2]["sigma_left"] < frames[2]["sigma_left"]
    # siwnet-infer --smooth: every ok row has its tracks, so the run resumes from its own file.
    inputs, output = tmp_path / "inputs", tmp_path / "fused.csv"
    argv = [str(inputs), "--model", str(TRACKS_MODEL), "--calib", str(DEFAULT_CAMERA), "-o", str(output), "-q"]
    assert infer([*argv, "--smooth", "60"]) == 1  # the broken frame: an error row
    complete = output.read_text()
    with open(output, newline="") as file:
        rows = list(csv.DictReader(file))
    assert all(row["friction_left"] != "" for row in rows if row["status"] == "ok")
    assert infer([*argv, "--smooth", "60", "--resume"]) == 1 and output.read_text() == complete


@pytest.mark.slow
def test_a_csv_record_file_of_a_run_without_tracks_is_not_appended_to_by_one_with_them(tmp_path):
    out = tmp_path / "records.csv"
    before = ",".join(CSV_FIELDS) + "\n" + "1,0,stale,,,,,,,,,,,1000.0,,0,no frame for 1.0 s\n"
    out.write_text(before)
    argv = [*COMMAND, str(tmp_path / "none.avi"), "--model", str(TRACKS_MODEL), "--calib", str(DEFAULT_CAMERA)]
    done = subprocess.run([*argv, "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "without wheel tracks" in done.stderr and out.read_text() == before
