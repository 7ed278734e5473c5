"""Integers of hundreds of digits in a calibration file: one short line, exit code 2.

YAML integers have no size limit; float() of a 400-digit one raised OverflowError (a
traceback from `calibrate check`, `siwnet-infer --calib` and `calibrate ground
--intrinsics`), and one of 5000 digits made PyYAML raise ValueError.
"""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from siwnet.commands import calibrate, infer

HUGE = "1" * 400


def with_number(text: str, pattern: str, number: str) -> str:
    """text with the first number after pattern replaced."""
    changed, count = re.subn(rf"({pattern})-?[0-9.]+", lambda m: m.group(1) + number, text, count=1)
    assert count == 1, pattern
    return changed


def one_short_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and len(err) < 300, err
    return err


@pytest.mark.parametrize(
    "pattern,number,message",
    [
        (r"data: \[", HUGE, "camera_matrix.data[0]: <an integer of about 400 digits> is not finite"),
        (r"data: \[", "-" + HUGE, "camera_matrix.data[0]: <an integer of about 400 digits> is not finite"),
        (r"height_m: ", HUGE, "siwnet.mount.height_m: <an integer of about 400 digits> is not finite"),
        (r"near: ", HUGE, "siwnet.ground_roi_m.near: <an integer of about 400 digits> is not finite"),
        (r"image_width: ", HUGE, "image_width: <an integer of about 400 digits>; expected an integer from 1 to 16384"),
        (r"bev_size: \[", HUGE, "siwnet.bev_size: [<an integer of about 400 digits>, 324]; expected [width, height]"),
        (r"  rows: ", HUGE, "camera_matrix: rows <an integer of about 400 digits>, cols 3"),
        (r"version: ", HUGE, "siwnet.version: <an integer of about 400 digits> is not supported"),
        (r"data: \[", "1" * 5000, "holds a value that cannot be read (Exceeds the limit (4300 digits)"),
    ],
)
def test_calibrate_check_and_siwnet_infer_refuse_huge_integers(pattern, number, message, repo_root, tmp_path, capsys):
    camera = tmp_path / "camera.yaml"
    camera.write_text(
        with_number((repo_root / "cameras" / "seeingthroughfog_stereo_left.yaml").read_text(), pattern, number)
    )
    assert calibrate.main(["check", str(camera)]) == 2
    assert message in one_short_line(capsys)
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), np.zeros((1024, 1920, 3), np.uint8))
    assert infer.main([str(frame), "--calib", str(camera), "-o", str(tmp_path / "r.csv")]) == 2
    assert message in one_short_line(capsys)
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("pattern,number", [(r"data: \[", HUGE), (r"image_height: ", HUGE), (r"data: \[", "-" + HUGE)])
def test_calibrate_ground_refuses_huge_integers_in_the_intrinsics(pattern, number, camera_info_path, tmp_path, capsys):
    intrinsics = tmp_path / "info.yaml"
    intrinsics.write_text(with_number(camera_info_path.read_text(), pattern, number))
    out = tmp_path / "camera.yaml"
    assert calibrate.main(["ground", "--intrinsics", str(intrinsics), "--height", "1.4", "-o", str(out)]) == 2
    assert "<an integer of about 400 digits>" in one_short_line(capsys)
    assert not out.exists()
