"""A killed siwnet-infer leaves only complete rows; --resume completes the file without duplicates."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from siwnet.batch import result_writer, results
from siwnet.commands import infer
from siwnet.runtime.estimate import Estimate

FRAMES = 120
BAD = {"frame_0007.jpg", "frame_0050.jpg"}  # text files with an image name: error rows


@pytest.fixture(scope="module")
def folder(tmp_path_factory, write_frames):
    folder = tmp_path_factory.mktemp("frames")
    for path in write_frames(folder, FRAMES, name="frame_{:04d}"):
        if path.name in BAD:
            path.write_text("not a frame\n")
    return folder


def start(folder, out, model, camera) -> subprocess.Popen:
    command = [
        sys.executable,
        "-m",
        "siwnet.commands.infer",
        str(folder),
        "--model",
        str(model),
        "--calib",
        str(camera),
        "-o",
        str(out),
        "--no-progress",
    ]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def wait_for_rows(out, count: int, process: subprocess.Popen, timeout=60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if out.exists() and out.read_bytes().count(b"\n") >= count + 1:
            return
        assert process.poll() is None, "siwnet-infer ended before it could be stopped"
        time.sleep(0.005)
    raise AssertionError("no rows appeared in time")


def assert_complete_rows(out) -> list[list[str]]:
    text = out.read_text()
    lines = text.splitlines(keepends=True)
    assert lines[0] == ",".join(results.FIELDS) + "\n"
    rows = []
    for line in lines[1:]:
        assert line.endswith("\n"), f"partial row {line!r}"
        (row,) = list(csv.reader([line]))
        assert len(row) == len(results.FIELDS) and row[1] in ("ok", "error"), row
        if row[1] == "ok":
            assert all(row[2:7]) and 0.0 <= float(row[2]) <= 1.0
        rows.append(row)
    return rows


@pytest.mark.parametrize("stop_signal", [signal.SIGTERM, signal.SIGKILL])
@pytest.mark.slow
def test_killed_run_parses_and_resume_completes_it(stop_signal, folder, onnx_model_path, small_camera_path, tmp_path):
    out = tmp_path / "results.csv"
    process = start(folder, out, onnx_model_path, small_camera_path)
    try:
        wait_for_rows(out, 10, process)
        process.send_signal(stop_signal)
        _, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == -stop_signal or process.returncode == 128 + stop_signal
    if stop_signal == signal.SIGTERM:
        assert process.returncode == 128 + signal.SIGTERM and "--resume" in err and "Traceback" not in err
    before = assert_complete_rows(out)
    assert 10 <= len(before) < FRAMES, "the run was not stopped part way"

    code = infer.main(
        [
            str(folder),
            "--model",
            str(onnx_model_path),
            "--calib",
            str(small_camera_path),
            "-o",
            str(out),
            "--resume",
            "--no-progress",
            "-q",
        ]
    )
    assert code == 1  # the two bad inputs still fail
    after = assert_complete_rows(out)
    names = [row[0] for row in after]
    assert len(names) == len(set(names)) == FRAMES  # one row per input, none twice
    assert names == sorted(names)
    assert {row[0].rsplit("/", 1)[1] for row in after if row[1] == "error"} == BAD
    kept = {row[0]: row for row in before if row[1] == "ok"}
    assert all(dict((r[0], r) for r in after)[name] == row for name, row in kept.items())


def test_resume_drops_a_partial_last_line_and_retries_errors(tmp_path):
    out = tmp_path / "results.jsonl"
    good = Estimate(0.5, 0.1, 0.33, 0.66, 0.455)
    with result_writer.ResultWriter(out, "jsonl") as writer:
        writer.write(results.ResultRow.ok("a.jpg", good))
        writer.write(results.ResultRow.failed("b.jpg", "file not found"))
        writer.write(results.ResultRow.ok("c.jpg", good))
    with open(out, "a") as file:
        file.write('{"image": "d.jpg", "status": "ok", "fric')  # killed during a write
    assert [row["image"] for row in results.read_rows(out, "jsonl")] == ["a.jpg", "b.jpg", "c.jpg"]
    with result_writer.ResultWriter(out, "jsonl", resume=True) as writer:
        assert writer.done == {"a.jpg", "c.jpg"}
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [line["image"] for line in lines] == ["a.jpg", "c.jpg"]
    assert lines[0]["friction"] == 0.5 and lines[0]["lower"] == pytest.approx(0.33, abs=1e-7)


def test_numbers_round_trip_exactly_as_float32(tmp_path):
    values = np.random.default_rng(0).random(200).astype(np.float32)
    out = tmp_path / "r.csv"
    with result_writer.ResultWriter(out, "csv") as writer:
        for index, value in enumerate(values):
            writer.write(results.ResultRow.ok(f"{index}.jpg", Estimate(*(float(value),) * 5)))
    read = [np.float32(row["friction"]) for row in results.read_rows(out, "csv")]
    assert np.array_equal(np.array(read), values)
