"""--frame-timeout: a model run that does not end is stopped, its frames get error rows,
and the run goes on; a run that cannot be stopped ends the run with a clear message.

onnxruntime ends a run at its next node once another thread sets the run's RunOptions
`terminate` flag; the model here is a real ONNX Loop whose trip count grows with the
frame's brightness (zero for a dark frame, about 10^9 for a bright one).
"""

from __future__ import annotations

import csv
import threading

import cv2
import numpy as np
import pytest
from onnx import TensorProto, helper

from siwnet.batch import frame_timeout
from siwnet.batch.folder_run import run_folder
from siwnet.commands import infer
from siwnet.model_contract import INPUT_NAME
from siwnet.runtime.estimator import FrictionEstimator


@pytest.fixture
def loop_model(contract_model, tmp_path):
    """friction = a Loop's count from 0, run 10^9 x (the brightest frame's mean pixel - 100) / 255 times
    (0 if darker)."""
    constant = lambda name, kind, value: helper.make_node(  # noqa: E731
        "Constant", [], [name], value=helper.make_tensor(name, kind, [], [value])
    )
    body = helper.make_graph(
        [
            helper.make_node("Identity", ["cond_in"], ["cond_out"]),
            constant("one", TensorProto.FLOAT, 1.0),
            helper.make_node("Add", ["count_in", "one"], ["count_out"]),
        ],
        "count",
        [
            helper.make_tensor_value_info("i", TensorProto.INT64, []),
            helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
            helper.make_tensor_value_info("count_in", TensorProto.FLOAT, ["N"]),
        ],
        [
            helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
            helper.make_tensor_value_info("count_out", TensorProto.FLOAT, ["N"]),
        ],
    )
    nodes = [
        helper.make_node("Cast", [INPUT_NAME], ["pixels"], to=TensorProto.FLOAT),
        helper.make_node("ReduceMean", ["pixels"], ["mean"], axes=[1, 2, 3], keepdims=0),
        helper.make_node("Sub", ["mean", "mean"], ["zero"]),
        helper.make_node("ReduceMax", ["mean"], ["brightest"], keepdims=0),
        constant("dark", TensorProto.FLOAT, 100.0),
        helper.make_node("Sub", ["brightest", "dark"], ["above_dark"]),
        helper.make_node("Relu", ["above_dark"], ["brightness"]),
        constant("scale", TensorProto.FLOAT, 1e9 / 255),
        helper.make_node("Mul", ["brightness", "scale"], ["trips_float"]),
        helper.make_node("Cast", ["trips_float"], ["trips"], to=TensorProto.INT64),
        constant("go_on", TensorProto.BOOL, True),
        helper.make_node("Loop", ["trips", "go_on", "zero"], ["friction"], body=body),
        constant("tenth", TensorProto.FLOAT, 0.1),
        constant("fifth", TensorProto.FLOAT, 0.2),
        helper.make_node("Add", ["friction", "tenth"], ["sigma"]),
        helper.make_node("Identity", ["friction"], ["lower"]),
        helper.make_node("Add", ["friction", "fifth"], ["upper"]),
    ]
    # No self-test: its answers would run the loop for minutes (they are bright BEVs).
    return contract_model(tmp_path / "loop.onnx", nodes, self_test=False)


@pytest.fixture
def frames(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    # Textured, one pixel of each 2x2 cell standing out (mean 30 and 200): a uniform frame is no view of
    # the road, nor is one without contrast or without a bright part (frame_checks.py).
    rows, columns = np.indices((288, 480))
    odd = ((rows % 2 == 0) & (columns % 2 == 0))[..., None]
    patterns = {30: np.where(odd, 90, -30), 200: np.where(odd, -84, 28)}
    for name, level in (("a_dark.png", 30), ("b_bright.png", 200), ("c_dark.png", 30)):
        cv2.imwrite(str(folder / name), (level + patterns[level]).astype(np.uint8).repeat(3, axis=2))
    return folder


def test_a_model_that_never_returns_gives_an_error_row_and_the_run_goes_on(
    frames, loop_model, small_camera_path, tmp_path
):
    output = tmp_path / "results.csv"
    # 10^9 loop iterations would take many minutes: the bright frame's error row says it was stopped.
    code = infer.main(
        [
            str(frames),
            "--model",
            str(loop_model),
            "--skip-self-test",
            "--calib",
            str(small_camera_path),
            "-o",
            str(output),
            "--frame-timeout",
            "0.5",
            "-q",
        ]
    )
    with open(output, newline="") as stream:
        rows = {row["image"].rsplit("/", 1)[-1]: row for row in csv.DictReader(stream)}
    assert code == 1
    assert rows["a_dark.png"]["status"] == "ok" and rows["c_dark.png"]["status"] == "ok"
    assert float(rows["a_dark.png"]["friction"]) == 0.0
    assert rows["b_bright.png"]["status"] == "error"
    assert "did not finish within the time limit (0.5 s per frame)" in rows["b_bright.png"]["error"]


def test_the_session_serves_the_next_run_after_a_stopped_one(loop_model):
    estimator = FrictionEstimator(loop_model, None, self_test=False)
    watchdog = frame_timeout.FrameTimeout(0.3)
    try:
        bright = np.full((1, 324, 324, 3), 200, np.uint8)
        with watchdog.run(1) as watch, pytest.raises(Exception, match="terminate"):
            estimator.estimate_bevs(bright, watch.options)
        assert watch.terminated
        with watchdog.run(1) as watch:
            estimate = estimator.estimate_bevs(np.zeros((1, 324, 324, 3), np.uint8), watch.options)[0]
        assert not watch.terminated and estimate.valid and estimate.friction == 0.0
    finally:
        watchdog.close()


class IgnoresTerminate:
    """A session whose run never looks at its RunOptions, as a hung operator would."""

    def __init__(self, session):
        self.session = session
        self.release = threading.Event()

    def run(self, names, feeds, options=None):
        if feeds[INPUT_NAME].mean() > 100:
            self.release.wait(timeout=60)
            # Released by the test: the real model would loop for minutes and keep the process alive.
            raise RuntimeError("released")
        return self.session.run(names, feeds)


def test_a_run_that_cannot_be_stopped_ends_the_run_with_a_message(
    frames, loop_model, tmp_path, monkeypatch, small_camera_path
):
    monkeypatch.setattr(frame_timeout, "STUCK_GRACE_SECONDS", 0.5)
    estimator = FrictionEstimator(loop_model, small_camera_path, self_test=False)
    stuck = IgnoresTerminate(estimator.session)
    estimator.session = stuck
    inputs = [(path.name, path) for path in sorted(frames.iterdir())]
    output = tmp_path / "results.csv"
    try:
        summary = run_folder(estimator, inputs, output, "csv", workers=1, frame_timeout=0.3)
    finally:
        stuck.release.set()
    assert summary.model_stuck is not None and "could not be stopped" in summary.model_stuck
    with open(output, newline="") as stream:
        assert [row["status"] for row in csv.DictReader(stream)] == ["ok"]  # the row before stays written


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_a_bad_frame_timeout_is_refused(value, frames, small_camera_path, capsys):
    assert infer.main([str(frames), "--calib", str(small_camera_path), "--frame-timeout", value]) == 2
    assert "--frame-timeout must be a number of seconds >= 0" in capsys.readouterr().err


def test_the_fleet_s_scorer_stops_a_model_run_over_its_limit(frames, loop_model, small_camera_path):
    from siwnet.calibration.reading import load_calibration
    from siwnet.fleet.scoring import FrameScorer, rows_from_columns

    scorer = FrameScorer(
        loop_model.read_bytes(), load_calibration(small_camera_path), frame_timeout=0.5, self_test=False
    )
    names = sorted(str(path) for path in frames.iterdir())
    rows = rows_from_columns(
        scorer({"image": np.array(names, dtype=object), "location": np.array(names, dtype=object)})
    )
    by_name = {row.name.rsplit("/", 1)[-1]: row for row in rows}
    assert by_name["a_dark.png"].status == "ok" and by_name["c_dark.png"].status == "ok"
    assert by_name["b_bright.png"].status == "error"
    assert "did not finish within the time limit (0.5 s per frame)" in by_name["b_bright.png"].error
