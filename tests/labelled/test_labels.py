"""Labels CSV: both formats, relative and absolute paths, and one report for every bad row."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from siwnet.labelled.labels import (
    LabelsError,
    parse_timestamp,
    read_labels,
    write_labels,
)
from siwnet.model_contract import (
    GRIP_RANGE,
    friction_from_grip,
    grip_from_friction,
)

GRIP_MIN, GRIP_MAX = GRIP_RANGE


def make_images(folder: Path, names: list[str]) -> None:
    for name in names:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\xff\xd8\xff")  # existence is what the labels check looks at


def refused(folder: Path, images: list[str], text: str) -> LabelsError:
    """The images and folder/labels.csv holding text: reading it must fail; the error."""
    make_images(folder, images)
    (folder / "labels.csv").write_text(text)
    with pytest.raises(LabelsError) as caught:
        read_labels(folder / "labels.csv")
    return caught.value


def test_reference_format_relative_and_absolute_paths(tmp_path):
    make_images(tmp_path, ["frames/a.jpg", "frames/b.jpg"])
    absolute = tmp_path / "frames" / "b.jpg"
    csv = tmp_path / "labels.csv"
    csv.write_text(f"frames/a.jpg,0.82\n{absolute},0.09\n")
    labels = read_labels(csv)
    assert labels.header is None
    assert [frame.image for frame in labels.frames] == [tmp_path / "frames" / "a.jpg", absolute]
    assert [frame.grip for frame in labels.frames] == [0.82, 0.09]
    assert labels.frames[0].friction == pytest.approx(1.0)
    assert labels.frames[1].friction == pytest.approx(0.0)
    assert not labels.has_groups and not labels.has_timestamps


def test_paths_are_relative_to_the_csv_not_the_working_directory(tmp_path, monkeypatch):
    make_images(tmp_path / "data", ["x.jpg"])
    (tmp_path / "data" / "labels.csv").write_text("x.jpg,0.5\n")
    monkeypatch.chdir(tmp_path)
    labels = read_labels(Path("data/labels.csv"))
    assert labels.frames[0].image == (tmp_path / "data" / "x.jpg").resolve()


def test_headed_format_with_iso_and_seconds_timestamps(tmp_path):
    make_images(tmp_path, ["a.jpg", "b.jpg", "c.jpg"])
    csv = tmp_path / "labels.csv"
    csv.write_text(
        "group,image,timestamp,grip,note\n"
        "drive1,a.jpg,2025-01-31T08:15:00Z,0.41,first\n"
        "drive1,b.jpg,2025-01-31T08:15:02.5+00:00,0.43,\n"
        "drive2,c.jpg,1738311300,0.70,x\n"
    )
    labels = read_labels(csv)
    assert labels.header == ("group", "image", "timestamp", "grip", "note")
    assert labels.has_groups and labels.has_timestamps
    first, second, third = labels.frames
    assert second.timestamp - first.timestamp == pytest.approx(2.5)
    assert first.timestamp == pytest.approx(1738311300.0)  # 2025-01-31T08:15:00Z
    assert third.timestamp == 1738311300.0
    assert [frame.group for frame in labels.frames] == ["drive1", "drive1", "drive2"]
    assert third.grip == 0.70 and third.line == 4


def test_blank_and_comment_lines_are_skipped_and_line_numbers_stay_physical(tmp_path):
    error = refused(tmp_path, ["a.jpg"], "# recorded 2025-02-01\n\na.jpg,0.3\n\nmissing.jpg,0.3\n")
    assert [line for line, _ in error.problems] == [5]


def test_every_bad_row_is_reported_together_by_line(tmp_path):
    error = refused(
        tmp_path,
        ["ok.jpg"],
        "image,grip,timestamp,group\n"  # 1
        "ok.jpg,0.5,10,g1\n"  # 2 fine
        "gone.jpg,0.5,11,g1\n"  # 3 missing file
        "ok.jpg,0.95,12,g1\n"  # 4 grip above the range
        "ok.jpg,0.05,13,g1\n"  # 5 grip below the range
        "ok.jpg,slippery,14,g1\n"  # 6 not a number
        "ok.jpg,0.5,yesterday,g1\n"  # 7 bad timestamp
        "ok.jpg,0.5,15\n"  # 8 a cell short
        "gone2.jpg,1.2,16,g1\n"  # 9 two problems on one row
        "ok.jpg,0.5,17,\n"  # 10 empty group
        "ok.jpg,nan,18,g2\n",  # 11 nan is not a grip
    )
    lines = [line for line, _ in error.problems]
    assert lines == [3, 4, 5, 6, 7, 8, 9, 9, 10, 11]
    message = str(error)
    assert "\n" not in message
    assert str(tmp_path / "labels.csv") in message and "10 bad rows" in message
    for line in set(lines):
        assert f"line {line}:" in message
    assert "gone.jpg not found" in message and "0.95 outside 0.09 ... 0.82" in message
    assert "'slippery' is not a number" in message and "'yesterday'" in message
    assert "line 2:" not in message


def test_reference_format_bad_rows_include_line_one(tmp_path):
    error = refused(tmp_path, ["a.jpg"], "a.jpg,high\na.jpg,0.5\na.jpg,0.5,extra\n")
    assert [line for line, _ in error.problems] == [1, 3]


@pytest.mark.parametrize(
    "content, expected",
    [
        ("", "no rows"),
        ("\n# only a comment\n", "no rows"),
        ("image,grip\n", "a header but no rows"),
        ("image,timestamp\na.jpg,1\n", "lacks column(s) grip"),
        ("image,grip,grip\na.jpg,0.5,0.5\n", "repeats column(s) grip"),
    ],
)
def test_unusable_files_get_one_clear_message(tmp_path, content, expected):
    csv = tmp_path / "labels.csv"
    csv.write_text(content)
    with pytest.raises(LabelsError, match=re.escape(expected)):
        read_labels(csv)


def test_missing_and_non_text_files(tmp_path):
    with pytest.raises(LabelsError, match="file not found"):
        read_labels(tmp_path / "nothing.csv")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81 not utf-8")
    with pytest.raises(LabelsError, match="not UTF-8"):
        read_labels(binary)
    with pytest.raises(LabelsError, match="not a file"):
        read_labels(tmp_path)


def test_file_check_can_be_skipped(tmp_path):
    csv = tmp_path / "labels.csv"
    csv.write_text("nowhere.jpg,0.5\n")
    assert read_labels(csv, check_files=False).frames[0].grip == 0.5


def test_range_ends_and_friction_conversion():
    assert friction_from_grip(GRIP_MIN) == 0.0
    assert friction_from_grip(GRIP_MAX) == pytest.approx(1.0)
    for friction in (0.0, 0.25, 0.5, 1.0):
        assert friction_from_grip(grip_from_friction(friction)) == pytest.approx(friction)
    assert grip_from_friction(0.5) == pytest.approx(0.455)


def test_timestamp_parsing():
    assert parse_timestamp("12.5") == 12.5
    assert parse_timestamp("1970-01-01T00:01:00") == 60.0  # naive means UTC
    assert parse_timestamp("1970-01-01T02:00:00+02:00") == 0.0
    for bad in ("inf", "soon", "2025-13-01T00:00:00"):
        with pytest.raises(ValueError):
            parse_timestamp(bad)
    assert math.isfinite(parse_timestamp("2025-01-31T08:15:00.250Z"))


def test_write_keeps_the_format_and_rewrites_relative_paths(tmp_path):
    make_images(tmp_path / "data", ["frames/a.jpg", "frames/b.jpg"])
    absolute = tmp_path / "data" / "frames" / "b.jpg"
    source = tmp_path / "data" / "labels.csv"
    source.write_text(f'image,grip,group,note\nframes/a.jpg,0.40,g1,"a, quoted"\n{absolute},0.50,g2,\n')
    labels = read_labels(source)
    out = tmp_path / "elsewhere" / "subset.csv"
    out.parent.mkdir()
    write_labels(out, labels, labels.frames)
    assert out.read_text().splitlines() == [
        "image,grip,group,note",
        '../data/frames/a.jpg,0.40,g1,"a, quoted"',
        f"{absolute},0.50,g2,",
    ]
    again = read_labels(out)
    assert [frame.image for frame in again.frames] == [frame.image for frame in labels.frames]

    reference = tmp_path / "data" / "reference.csv"
    reference.write_text("frames/a.jpg,0.4\n")
    plain = read_labels(reference)
    write_labels(tmp_path / "data" / "copy.csv", plain, plain.frames)
    assert (tmp_path / "data" / "copy.csv").read_text() == "frames/a.jpg,0.4\n"
