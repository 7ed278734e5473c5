"""siwnet-infer on folders of every accepted image format, unreadable sub-folders and non-images."""

from __future__ import annotations

import csv
import os

import cv2
import numpy as np
import pytest

from siwnet.batch import inputs
from siwnet.commands import infer


def rows_of(path) -> dict[str, dict]:
    with open(path, newline="") as file:
        return {os.path.basename(row["image"]): row for row in csv.DictReader(file)}


@pytest.mark.slow
def test_a_folder_of_every_format_gets_a_row_per_frame_and_counts_what_it_skipped(
    tmp_path, textured_frame, onnx_model_path, small_camera_path, capsys
):
    folder = tmp_path / "frames"
    folder.mkdir()
    frame = textured_frame(3, noise=10)
    for name in ("a.png", "b.tif", "c.tiff", "d.bmp", "e.webp", "f.ppm", "g.jpg"):
        assert cv2.imwrite(str(folder / name), frame)
    assert cv2.imwrite(str(folder / "h.pgm"), cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
    assert cv2.imwrite(str(folder / "i_16bit.tiff"), frame.astype(np.uint16) * 257)
    (folder / "notes.txt").write_text("not a frame\n")
    (folder / "capture.log").write_text("not a frame either\n")
    out = tmp_path / "r.csv"
    code = infer.main([str(folder), "--model", str(onnx_model_path), "--calib", str(small_camera_path), "-o", str(out)])
    assert code == 1
    rows = rows_of(out)
    assert sorted(rows) == ["a.png", "b.tif", "c.tiff", "d.bmp", "e.webp", "f.ppm", "g.jpg", "h.pgm", "i_16bit.tiff"]
    assert all(rows[n]["status"] == "ok" for n in rows if n != "i_16bit.tiff")
    assert rows["i_16bit.tiff"]["status"] == "error" and "bit depth minus 8" in rows["i_16bit.tiff"]["error"]
    # Lossless formats of the same frame give the same friction as the PNG.
    for name in ("b.tif", "c.tiff", "d.bmp", "f.ppm"):
        assert rows[name]["friction"] == rows["a.png"]["friction"], name
    summary = capsys.readouterr().err
    assert "8 ok, 1 failed" in summary and "2 files in the folders skipped as not images" in summary


def test_an_unreadable_sub_folder_gets_an_error_row(
    tmp_path, textured_frame, onnx_model_path, small_camera_path, monkeypatch
):
    folder = tmp_path / "drive"
    (folder / "locked").mkdir(parents=True)
    assert cv2.imwrite(str(folder / "a.jpg"), textured_frame(1, noise=10))
    assert cv2.imwrite(str(folder / "locked" / "b.jpg"), textured_frame(2, noise=10))
    real_scandir = os.scandir

    def scandir(path):  # as for a folder without read permission (the tests may run as root)
        if os.path.basename(os.fspath(path)) == "locked":
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_scandir(path)

    monkeypatch.setattr(os, "scandir", scandir)
    assert [name for name, _ in inputs.collect_inputs([str(folder)], recursive=True)] == [
        str(folder / "a.jpg"),
        str(folder / "locked"),
    ]
    out = tmp_path / "r.csv"
    code = infer.main(
        [str(folder), "-r", "--model", str(onnx_model_path), "--calib", str(small_camera_path), "-o", str(out)]
    )
    assert code == 1
    rows = rows_of(out)
    assert rows["a.jpg"]["status"] == "ok"
    assert rows["locked"]["status"] == "error"
    assert "cannot read this folder (Permission denied)" in rows["locked"]["error"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads folders without read permission")
def test_a_folder_without_read_permission_gets_an_error_row(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0)
    try:
        assert [name for name, _ in inputs.collect_inputs([str(tmp_path)], recursive=True)] == [str(locked)]
    finally:
        locked.chmod(0o755)
