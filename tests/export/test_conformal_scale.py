"""`siwnet export --conformal-set`: a set too small for a split-conformal sigma scale is refused,
and the older spellings of the export's flags still work without being offered."""

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")

from siwnet.commands.export import build_parser
from siwnet.commands.export import main as export_main


def test_a_conformal_set_too_small_for_the_level_is_one_line_and_exit_2(checkpoint_path, tmp_path, capsys):
    rows = []
    for i in range(8):
        cv2.imwrite(str(tmp_path / f"bev_{i}.png"), np.full((64, 64, 3), 30 * i, np.uint8))
        rows.append(f"bev_{i}.png,0.{i + 1}")
    labels = tmp_path / "labels.csv"
    labels.write_text("\n".join(rows) + "\n")
    output = tmp_path / "model.onnx"
    code = export_main([str(checkpoint_path), "-o", str(output), "--conformal-set", str(labels)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "8 frames are too few for a split-conformal sigma scale at level 0.9" in err and "at least 9" in err
    assert not output.exists()


def test_the_older_flag_spellings_work_and_are_hidden():
    parser = build_parser("siwnet export")
    old = parser.parse_args(["c.pt", "-o", "m.onnx", "--recalibrate", "v.csv", "--int8", "--calibration-data", "d"])
    new = parser.parse_args(
        ["c.pt", "-o", "m.onnx", "--conformal-set", "v.csv", "--quantize", "--activation-frames", "d"]
    )
    assert vars(old) == vars(new)
    assert (old.conformal_set, old.quantize, old.activation_frames) == ("v.csv", True, "d")
    shown = parser.format_help()
    assert "--conformal-set" in shown and "--activation-frames" in shown and "--quantize" in shown
    assert "--recalibrate" not in shown and "--calibration-data" not in shown and "--int8" not in shown


def test_copies_of_one_frame_are_not_a_conformal_set(checkpoint_path, tmp_path, capsys):
    """Nine copies of one frame would pass the at-least-9 rule and fit the scale to one error."""
    frame = np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8)
    cv2.imwrite(str(tmp_path / "bev.png"), frame)
    rows = ["bev.png,0.5"]
    for i in range(8):
        (tmp_path / f"copy_{i}.png").write_bytes((tmp_path / "bev.png").read_bytes())
        rows.append(f"copy_{i}.png,0.5")
    labels = tmp_path / "labels.csv"
    labels.write_text("\n".join(rows) + "\n")
    output = tmp_path / "model.onnx"
    code = export_main([str(checkpoint_path), "-o", str(output), "--conformal-set", str(labels)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "9 frames but only 1 distinct" in err and "copy_0.png is a copy of" in err and "7 more copies" in err
    assert not output.exists()
