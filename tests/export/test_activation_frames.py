"""The int8 frames: copies of one frame are refused, so a held-out frame is never an activation frame."""

import cv2
import numpy as np
import pytest

from siwnet.export import ExportError
from siwnet.export.activation_frames import load_activation_frames
from siwnet.labelled.distinct_frames import DuplicateFramesError, check_distinct


def _frames(folder, count, seed=0):
    folder.mkdir(exist_ok=True)
    rng = np.random.default_rng(seed)
    for i in range(count):
        cv2.imwrite(str(folder / f"bev_{i}.png"), rng.integers(0, 255, (48, 48, 3), np.uint8))


def test_distinct_frames_load_and_say_so(tmp_path):
    _frames(tmp_path / "frames", 4)
    split = load_activation_frames(tmp_path / "frames")
    assert len(split.activation_bevs) + len(split.holdout_bevs) == 4
    assert "3 activation and 1 held-out distinct frames" in split.describe()


def test_one_frame_as_activation_and_held_out_frame_is_refused(tmp_path):
    """Two copies of one frame split into one activation and one held-out frame: a drift of ~0 that means nothing."""
    _frames(tmp_path / "frames", 1)
    (tmp_path / "frames" / "bev_1.png").write_bytes((tmp_path / "frames" / "bev_0.png").read_bytes())
    with pytest.raises(ExportError, match=r"2 frames but only 1 distinct: .*bev_1.png is a copy of .*bev_0.png"):
        load_activation_frames(tmp_path / "frames")


def test_check_distinct_counts_frames_and_names_the_first_copy(tmp_path):
    _frames(tmp_path, 3)
    paths = sorted(tmp_path.glob("*.png"))
    assert check_distinct(paths, "set") == 3
    (tmp_path / "again.png").write_bytes(paths[1].read_bytes())
    with pytest.raises(
        DuplicateFramesError,
        match=r"set: 4 frames but only 3 distinct: .*again.png is a copy of "
        r".*bev_1.png; a copy adds no evidence",
    ):
        check_distinct(paths + [tmp_path / "again.png"], "set")


def test_held_out_frames_bring_their_states_and_lightings(tmp_path):
    """A `siwnet synth` folder as held-out frames: its metadata.jsonl says what each frame shows."""
    import json

    from siwnet.commands.main import main as siwnet_main

    assert (
        siwnet_main(
            [
                "synth",
                "--out",
                str(tmp_path / "synth"),
                "--size",
                "480x288",
                "--count",
                "6",
                "--seed",
                "8",
                "--drive-frames",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    _frames(tmp_path / "activation", 3)
    split = load_activation_frames(tmp_path / "activation", held_out=tmp_path / "synth" / "labels.csv")
    records = [json.loads(line) for line in (tmp_path / "synth" / "metadata.jsonl").read_text().splitlines()]
    assert len(split.activation_bevs) == 3 and len(split.holdout_bevs) == 6 and split.holdout_friction is not None
    assert split.holdout_conditions.road_states == tuple(r["road_state"] for r in records)
    assert split.holdout_conditions.lightings == tuple(r["lighting"]["kind"] for r in records)
    # The same frames from the frames folder: the metadata one level up is found too.
    again = load_activation_frames(tmp_path / "activation", held_out=tmp_path / "synth" / "frames")
    assert again.holdout_conditions == split.holdout_conditions and again.holdout_friction is None


def test_held_out_frames_that_are_activation_frames_are_refused(tmp_path):
    _frames(tmp_path / "frames", 4)
    with pytest.raises(ExportError, match=r"4 of its frames are activation frames too"):
        load_activation_frames(tmp_path / "frames", held_out=tmp_path / "frames")


def test_a_broken_metadata_record_is_named(tmp_path):
    _frames(tmp_path / "frames", 8)
    (tmp_path / "metadata.jsonl").write_text('{"image": "frames/bev_0.png", "road_state": "dry"}\n')
    with pytest.raises(
        ExportError,
        match=r"metadata.jsonl, line 1: not a frame record with image, road_state and "
        r"lighting.kind",
    ):
        load_activation_frames(tmp_path / "frames")
