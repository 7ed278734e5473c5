"""siwnet-infer's per-track columns: present only when the model and the camera file both have
wheel tracks, the existing columns unchanged, and a camera whose strips are not the model's
refused in one line before any row is written."""

from __future__ import annotations

import csv
import json

import pytest

from siwnet.batch.results import FIELDS, TRACK_FIELDS
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.calibrate import main as calibrate
from siwnet.commands.infer import main as infer
from siwnet.models import DEFAULT_MODEL

pytest.importorskip("torch")  # the tracks model fixture exports one


def rows(path):
    with open(path, newline="") as stream:
        return list(csv.reader(stream))


@pytest.fixture()
def frames(repo_root, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for path in sorted((repo_root / "examples" / "frames").glob("*.jpg"))[:3]:
        (folder / path.name).write_bytes(path.read_bytes())
    (folder / "z_broken.jpg").write_bytes(b"\xff\xd8 not a frame")
    return folder


def camera_without_tracks(tmp_path):
    path = tmp_path / "no_tracks.yaml"
    path.write_text(
        "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    )
    return path


def test_track_columns_follow_the_whole_roi_ones_which_stay_as_they_were(tracks_model, frames, tmp_path):
    path, _, _ = tracks_model
    plain, tracked = tmp_path / "plain.csv", tmp_path / "tracked.csv"
    assert (
        infer([str(frames), "--model", str(DEFAULT_MODEL), "--calib", str(DEFAULT_CAMERA), "-o", str(plain), "-q"]) == 1
    )
    assert infer([str(frames), "--model", str(path), "--calib", str(DEFAULT_CAMERA), "-o", str(tracked), "-q"]) == 1
    before, after = rows(plain), rows(tracked)
    assert before[0] == list(FIELDS) and after[0] == list(FIELDS) + list(TRACK_FIELDS)
    assert TRACK_FIELDS == (
        "friction_left",
        "sigma_left",
        "lower_left",
        "upper_left",
        "friction_right",
        "sigma_right",
        "lower_right",
        "upper_right",
    )
    for old, new in zip(before[1:], after[1:]):
        assert new[: len(FIELDS)] == old  # the whole-ROI numbers to the last digit
        if new[1] == "ok":
            for track in (0, 4):
                friction, sigma, lower, upper = (float(v) for v in new[len(FIELDS) + track : len(FIELDS) + track + 4])
                assert 0 <= lower <= friction <= upper <= 1 and sigma > 0
        else:  # the broken frame: an error row with empty track cells, the others still ok
            assert new[len(FIELDS) :] == [""] * 8 and "z_broken" in new[0]
    assert [r[1] for r in after[1:]] == ["ok", "ok", "ok", "error"]


def test_jsonl_rows_carry_the_track_keys(tracks_model, frames, tmp_path):
    path, _, _ = tracks_model
    output = tmp_path / "out.jsonl"
    infer([str(frames), "--model", str(path), "--calib", str(DEFAULT_CAMERA), "-o", str(output), "-q"])
    records = [json.loads(line) for line in output.read_text().splitlines()]
    assert list(records[0]) == list(FIELDS) + list(TRACK_FIELDS)
    assert records[0]["friction_left"] is not None and records[-1]["friction_left"] is None


def test_a_camera_without_tracks_gives_the_old_header(tracks_model, frames, tmp_path):
    path, _, _ = tracks_model
    output = tmp_path / "out.csv"
    infer([str(frames), "--model", str(path), "--calib", str(camera_without_tracks(tmp_path)), "-o", str(output), "-q"])
    assert rows(output)[0] == list(FIELDS)


def test_a_camera_whose_tracks_are_not_the_models_is_refused(tracks_model, frames, tmp_path, capsys):
    path, _, _ = tracks_model
    camera = tmp_path / "wide.yaml"
    assert calibrate(["tracks", str(DEFAULT_CAMERA), "--track-width", "1.8", "-o", str(camera)]) == 0
    output = tmp_path / "out.csv"
    capsys.readouterr()
    assert infer([str(frames), "--model", str(path), "--calib", str(camera), "-o", str(output), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "left wheel track" in err and "siwnet calibrate tracks" in err, err
    assert not output.exists()


def test_resume_keeps_the_track_columns(tracks_model, frames, tmp_path):
    path, _, _ = tracks_model
    output = tmp_path / "out.csv"
    argv = [str(frames), "--model", str(path), "--calib", str(DEFAULT_CAMERA), "-o", str(output), "-q"]
    infer(argv)
    complete = output.read_text()
    lines = complete.splitlines(keepends=True)
    output.write_text("".join(lines[:2]) + lines[2][:30])  # a run killed while writing its second row
    infer([*argv, "--resume"])
    assert output.read_text() == complete
    # Resuming it with a whole-ROI model would mix two kinds of rows: refused, the file left as it was.
    assert (
        infer(
            [
                str(frames),
                "--model",
                str(DEFAULT_MODEL),
                "--calib",
                str(DEFAULT_CAMERA),
                "-o",
                str(output),
                "-q",
                "--resume",
            ]
        )
        == 2
    )
    assert output.read_text() == complete
