"""`siwnet eval` per wheel track: each track's scores, the MAE ratio to the whole ROI, and split
detection counted over labelled-split and labelled-uniform frames only."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.synth import main as synth
from siwnet.labelled.evaluate import evaluate, format_table
from siwnet.labelled.track_scores import split_detection
from siwnet.models import DEFAULT_MODEL, TRACKS_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.synth.drawing import FrameDrawer
from siwnet.synth.scene import make_frame, plain_drive
from siwnet.synth.view import CameraView


def test_split_detection_counts_split_and_uniform_frames_apart():
    target = {"left": np.array([0.1, 0.2, 0.5, 0.5, 0.5, 0.6]), "right": np.array([0.9, 0.8, 0.5, 0.55, 0.5, 0.75])}
    friction = {"left": np.array([0.2, 0.5, 0.5, 0.2, 0.45, 0.6]), "right": np.array([0.8, 0.6, 0.52, 0.5, 0.5, 0.9])}
    found = split_detection(target, friction)
    # Labelled split: frames 0, 1 (gap 0.8, 0.6); uniform: 2, 3, 4 (<= 0.1); frame 5 (0.15) in between.
    assert (found["split_frames"], found["uniform_frames"], found["between_frames"]) == (2, 3, 1)
    assert found["recall"] == 0.5  # frame 1's estimated gap is 0.1
    assert found["false_alarm_rate"] == pytest.approx(1 / 3)  # frame 3 reads 0.3 apart


@pytest.fixture(scope="module")
def split_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("split") / "set"
    assert (
        synth(
            [
                "--out",
                str(out),
                "--count",
                "24",
                "--seed",
                "77",
                "--split-scenes",
                "0.6",
                "--drive-frames",
                "3",
                "--workers",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    return out


def test_eval_scores_each_track_of_the_bundled_tracks_model(split_set):
    result = evaluate(TRACKS_MODEL, split_set / "labels.csv", split_set / "camera.yaml")
    tracks = result["tracks"]
    assert set(tracks) >= {"left", "right", "both", "mae_ratio_to_whole_roi", "split"}
    assert tracks["mae_ratio_to_whole_roi"] == pytest.approx(tracks["both"]["mae"] / result["siwnet"]["mae"])
    split = tracks["split"]
    assert split["split_frames"] + split["uniform_frames"] + split["between_frames"] == result["frames"]
    assert split["split_frames"] > 0 and split["recall"] is not None
    table = format_table(result)
    assert "track left" in table and "split (|f_left - f_right| > 0.2): recall" in table
    # The whole-ROI scores are those of the fp32 model it was built from.
    plain = evaluate(DEFAULT_MODEL, split_set / "labels.csv", split_set / "camera.yaml")
    assert plain["siwnet"] == result["siwnet"] and "tracks" not in plain


def test_ice_under_the_left_wheels_reads_low_on_the_left_only():
    """A frame of the bundled camera, ice in the left wheel track and dry asphalt elsewhere (the
    issue's split-mu case): the whole ROI reads one number between the two; the tracks each their own."""
    calibration = load_calibration(DEFAULT_CAMERA)
    drawer = FrameDrawer(CameraView(calibration), track_labels=True)
    estimator = FrictionEstimator(TRACKS_MODEL, calibration)
    for side, icy in ((1.0, "left"), (-1.0, "right")):
        spec = dataclasses.replace(
            make_frame(plain_drive("dry", split="ice_track", split_side=side), seed=5), split_intensity=0.5
        )
        drawn = drawer.draw(spec)
        _, encoded = cv2.imencode(".jpg", drawn.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        estimate = estimator.estimate(cv2.imdecode(encoded, cv2.IMREAD_COLOR))
        bare = "right" if icy == "left" else "left"
        assert estimate.tracks[icy].friction < 0.35 and estimate.tracks[bare].friction > 0.75, estimate.tracks
        assert abs(estimate.tracks[icy].friction - estimate.tracks[bare].friction) > 0.2
        assert estimate.tracks[icy].upper < estimate.tracks[bare].lower  # the intervals do not overlap
