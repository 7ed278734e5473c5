"""`siwnet profile`: per-stage figures as a table and JSON, two models alternately, onnxruntime trace."""

from __future__ import annotations

import json
import math
import os
import platform

import cv2
import numpy as np
import onnxruntime
import pytest

from siwnet.commands.main import main
from siwnet.profiler.pinned_workers import (
    CoreChoiceError,
    WorkerEndedError,
    WorkerError,
    WorkerProcess,
    alternate,
    choose_cores,
    parse_cores,
    pin_cores,
)
from siwnet.profiler.profile_worker import RAW_STAGES, STAGES, measure_raw
from siwnet.profiler.profiling import percentile


@pytest.fixture(scope="module")
def frames_folder(tmp_path_factory, write_frames):
    folder = tmp_path_factory.mktemp("frames")
    write_frames(folder, 3)
    return folder


@pytest.fixture(autouse=True)
def keep_affinity():
    """The profiler pins its own process; give the test process its cores back."""
    cores = os.sched_getaffinity(0)
    yield
    os.sched_setaffinity(0, cores)


def check_frame_is_its_stages(stages: dict, parts: tuple[str, ...]) -> None:
    """Each frame's time is the sum of its stages' times, read off the same clock: so, however
    loaded the machine, at every percentile the frame takes at least as long as each of its
    stages, and the slowest frame at most as long as the slowest of every stage together."""
    for key in ("median_ms", "p90_ms", "p99_ms", "max_ms"):
        for part in parts:
            assert stages["frame"][key] >= stages[part][key], (key, part)
    assert stages["frame"]["max_ms"] <= sum(stages[part]["max_ms"] for part in parts) + 1e-6  # float rounding


def check_stages(entry: dict, runs: int) -> None:
    assert set(entry["stages"]) == set(STAGES)
    for stage, figures in entry["stages"].items():
        assert 0 <= figures["median_ms"] <= figures["p90_ms"] <= figures["p99_ms"] <= figures["max_ms"], stage
    stages = entry["stages"]
    check_frame_is_its_stages(
        stages, ("read", "decode", "checks", "warp", "inference")
    )  # the whole frame is its stages
    # Frames per second is 1000 / the mean frame time of the `runs` frames: the mean lies between
    # the slowest frame and the share of frames at or above the (nearest-rank) median times it.
    frame, at_or_above_median = stages["frame"], runs - math.ceil(runs / 2) + 1
    assert 1000 / frame["max_ms"] * (1 - 1e-9) <= entry["frames_per_second"]
    assert entry["frames_per_second"] <= 1000 * runs / (frame["median_ms"] * at_or_above_median) * (1 + 1e-9)


def test_one_model_table_json_and_onnxruntime_trace(
    frames_folder, onnx_model_path, small_camera_path, tmp_path, capsys
):
    report_path, trace = tmp_path / "profile.json", tmp_path / "trace.json"
    last_core = sorted(os.sched_getaffinity(0))[-1]
    code = main(
        [
            "profile",
            "--model",
            str(onnx_model_path),
            "--calib",
            str(small_camera_path),
            "--images",
            str(frames_folder),
            "--runs",
            "8",
            "--warmup",
            "2",
            "--cores",
            f"{last_core},",
            "--threads",
            "1",
            "--json",
            str(report_path),
            "--ort-profile",
            str(trace),
        ]
    )
    assert code == 0
    table = capsys.readouterr().out
    assert "inference" in table and "median" in table and "p99" in table and "frames per second" in table
    report = json.loads(report_path.read_text())
    assert report["cores"] == [last_core] and report["runs"] == 8
    # The figures say which machine they came from, in the JSON and in the table.
    host = report["machine"]
    assert host["onnxruntime"] == onnxruntime.__version__ and host["cores"] == os.cpu_count()
    assert host["cpu"] and host["cpu"] in table and host["architecture"] == platform.machine()
    (entry,) = report["models"]
    check_stages(entry, 8)
    assert report["input"] == "files" and entry["decode_reduction"] == 1 and "raw_frames" not in entry
    frame = entry["stages"]["frame"]
    assert entry["frame_p99_over_median"] == pytest.approx(frame["p99_ms"] / frame["median_ms"])
    events = json.loads(trace.read_text())
    assert any(event.get("cat") == "Node" for event in events)  # onnxruntime's per-operator events


@pytest.mark.slow
def test_two_models_are_measured_alternately_and_compared(
    frames_folder, onnx_model_path, small_camera_path, tmp_path, capsys
):
    second = tmp_path / "copy.onnx"
    second.write_bytes(onnx_model_path.read_bytes())
    code = main(
        [
            "profile",
            "--model",
            str(onnx_model_path),
            str(second),
            "--calib",
            str(small_camera_path),
            "--images",
            str(frames_folder),
            "--runs",
            "10",
            "--warmup",
            "2",
            "--cores",
            "1",
            "--threads",
            "1",
            "--json",
            "-",
        ]
    )
    assert code == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert [entry["model"] for entry in report["models"]] == [str(onnx_model_path), str(second)]
    for entry in report["models"]:
        check_stages(entry, 10)
    assert set(report["ratio"]) == {"inference", "frame"}
    first, second = report["models"]
    for stage in ("inference", "frame"):  # first / second, of the medians
        assert report["ratio"][stage] == pytest.approx(
            first["stages"][stage]["median_ms"] / second["stages"][stage]["median_ms"]
        )
    assert "ratio" in captured.err and f"inference {report['ratio']['inference']:.2f}x" in captured.err


def test_unusable_arguments_exit_2_with_one_line(frames_folder, onnx_model_path, small_camera_path, tmp_path, capsys):
    wrong_size = tmp_path / "wrong"
    wrong_size.mkdir()
    cv2.imwrite(str(wrong_size / "big.jpg"), np.zeros((100, 100, 3), np.uint8))
    base = ["profile", "--calib", str(small_camera_path), "--runs", "2"]
    cases = [
        (["--model", str(tmp_path / "absent.onnx")], "model file not found"),
        (["--model", str(onnx_model_path)] * 3, "one or two models"),
        (["--model", str(onnx_model_path), "--cores", "999"], "--cores 999"),
        (["--model", str(onnx_model_path), "--cores", "0,4096"], "--cores 0,4096"),
        (["--model", str(onnx_model_path), "--images", str(wrong_size)], "frame is 100x100"),
        (["--model", str(onnx_model_path), "--images", str(tmp_path / "none")], "not a folder"),
    ]
    for extra, message in cases:
        assert main(base + extra) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err, (extra, err)


def test_raw_profile_times_bgr_frames_without_read_or_decode(
    frames_folder, onnx_model_path, small_camera_path, tmp_path, capsys
):
    report_path = tmp_path / "raw.json"
    code = main(
        [
            "profile",
            "--raw",
            "--model",
            str(onnx_model_path),
            "--calib",
            str(small_camera_path),
            "--images",
            str(frames_folder),
            "--runs",
            "6",
            "--warmup",
            "1",
            "--cores",
            "1",
            "--threads",
            "1",
            "--json",
            str(report_path),
        ]
    )
    assert code == 0
    table = capsys.readouterr().out
    report = json.loads(report_path.read_text())
    (entry,) = report["models"]
    # Checks, warp, inference and the frame only, in that order, in the JSON and in the table.
    assert report["input"] == "bgr" and list(entry["stages"]) == list(RAW_STAGES) == [
        "checks",
        "warp",
        "inference",
        "frame",
    ]
    rows = [line.split()[0] for line in table.splitlines() if line.startswith("  ") and line.split()[0] in STAGES]
    assert rows == list(RAW_STAGES)
    assert "decode_reduction" not in entry and "decode 1/" not in table and "no read, no decode" in table
    # The three frames of the folder, decoded once at the camera's full size.
    assert entry["raw_frames"] == {"count": 3, "shape": [288, 480, 3]} and "3 BGR frames 480x288" in table
    stages = entry["stages"]
    for figures in stages.values():
        assert 0 <= figures["median_ms"] <= figures["p90_ms"] <= figures["p99_ms"] <= figures["max_ms"]
    check_frame_is_its_stages(stages, ("checks", "warp", "inference"))
    ratio = stages["frame"]["p99_ms"] / stages["frame"]["median_ms"]
    assert entry["frame_p99_over_median"] == pytest.approx(ratio) and ratio >= 1
    assert f"whole frame p99 / median {ratio:.2f}" in table
    # The load average beside the figures.
    load = report["load_average"]
    assert all(len(load[when]) == 3 and min(load[when]) >= 0 for when in ("before", "after"))
    assert f"load average (1, 5, 15 min) before {load['before'][0]:.2f}" in table


def test_raw_stages_add_up_to_the_frame():
    """measure_raw's arithmetic on a clock that advances 1 ms in the checks, 2 ms in the warp and 5 ms in inference."""
    ticks = iter([0.000, 0.001, 0.003, 0.008, 0.010, 0.011, 0.013, 0.018])

    class Estimator:
        def __init__(self):
            self.warped = []

        def check(self, frame, data=None):
            assert data is None  # a camera driver's frame: no bytes to read the JPEG layout from
            return frame

        def warp(self, frame):
            self.warped.append(int(frame[0, 0, 0]))
            return frame

        def estimate_bevs(self, bevs):
            assert bevs.shape == (1, 2, 2, 3)

    estimator = Estimator()
    frames = [np.full((2, 2, 3), value, np.uint8) for value in (10, 20)]
    times = measure_raw(estimator, frames, 2, 1, clock=lambda: next(ticks))
    assert list(times) == list(RAW_STAGES)
    assert times["checks"] == pytest.approx([1.0, 1.0])
    assert times["warp"] == pytest.approx([2.0, 2.0]) and times["inference"] == pytest.approx([5.0, 5.0])
    assert times["frame"] == pytest.approx([8.0, 8.0])
    assert estimator.warped == [20, 10]  # from start_index on, round the list


def test_raw_profile_refuses_unusable_frames_in_one_line(onnx_model_path, small_camera_path, tmp_path, capsys):
    wrong_size = tmp_path / "wrong"
    wrong_size.mkdir()
    cv2.imwrite(str(wrong_size / "big.jpg"), np.zeros((100, 100, 3), np.uint8))
    code = main(
        [
            "profile",
            "--raw",
            "--model",
            str(onnx_model_path),
            "--calib",
            str(small_camera_path),
            "--images",
            str(wrong_size),
            "--runs",
            "2",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "frame is 100x100" in err and err.count("\n") == 1 and "Traceback" not in err


def test_percentile_is_nearest_rank():
    values = list(range(1, 101))
    assert (percentile(values, 0.5), percentile(values, 0.9), percentile(values, 0.99)) == (50, 90, 99)
    assert percentile([7.0], 0.99) == 7.0


def test_cores_are_a_count_or_a_list_of_allowed_ones():
    allowed = sorted(os.sched_getaffinity(0))
    assert (parse_cores("2"), parse_cores("3,"), parse_cores("0, 1")) == (2, [3], [0, 1])
    assert choose_cores(len(allowed)) == allowed and choose_cores([allowed[-1]]) == [allowed[-1]]
    for bad in (0, len(allowed) + 1, [], [allowed[-1] + 1], "two"):
        with pytest.raises(CoreChoiceError) as caught:
            choose_cores(parse_cores(bad) if isinstance(bad, str) else bad)
        assert isinstance(caught.value, ValueError)
        assert str(caught.value) == (
            f"give a count from 1 to {len(allowed)} or a list of these cores: {','.join(map(str, allowed))}"
        )
    assert pin_cores([allowed[-1]]) == [allowed[-1]] and os.sched_getaffinity(0) == {allowed[-1]}


ECHO_WORKER = """
import sys
from siwnet.profiler.pinned_workers import reply, serve
reply({"ready": True})
serve({"echo": lambda *words: {"words": list(words)}, "exit": lambda code: sys.exit(int(code))})
"""


def test_worker_answers_until_it_dies_then_says_so():
    worker = WorkerProcess(["-c", ECHO_WORKER], name="the echo worker")
    assert worker.ready == {"ready": True}
    assert worker.request("echo a b") == {"words": ["a", "b"]}
    with pytest.raises(WorkerEndedError, match=r"^the echo worker ended unexpectedly \(exit code 3\)$") as caught:
        worker.request("exit 3")
    assert caught.value.exit_code == 3
    with pytest.raises(WorkerEndedError):  # and again, not a BrokenPipeError
        worker.request("echo")
    worker.close()


def test_worker_that_cannot_start_or_will_not_stop():
    with pytest.raises(WorkerError, match="^no such model$"):
        WorkerProcess(["-c", 'print(\'{"error": "no such model"}\')'])
    with pytest.raises(WorkerEndedError, match=r"exit code 4\)$"):
        WorkerProcess(["-c", "raise SystemExit(4)"])
    stubborn = WorkerProcess(["-c", "import time; print('{}', flush=True); time.sleep(60)"])
    stubborn.close(timeout=0.5)
    # Killed (SIGKILL) once the timeout ran out: left to end by itself, it would have exited with 0.
    assert stubborn.process.returncode == -9


def test_turns_alternate_in_rotating_order():
    assert list(alternate(2, runs=5, block=2)) == [(0, 2), (1, 2), (1, 2), (0, 2), (0, 1), (1, 1)]
    assert list(alternate(1, runs=3, block=3)) == [(0, 3)]
    assert list(alternate(0, runs=3, block=1)) == []
