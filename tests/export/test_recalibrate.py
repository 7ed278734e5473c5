"""`siwnet export --recalibrate`: a set too small for split-conformal recalibration is refused."""

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")

from siwnet.commands.export import main as export_main  # noqa: E402


def test_a_recalibration_set_too_small_for_the_level_is_one_line_and_exit_2(checkpoint_path, tmp_path, capsys):
    rows = []
    for i in range(8):
        cv2.imwrite(str(tmp_path / f"bev_{i}.png"), np.full((64, 64, 3), 30 * i, np.uint8))
        rows.append(f"bev_{i}.png,0.{i + 1}")
    labels = tmp_path / "labels.csv"
    labels.write_text("\n".join(rows) + "\n")
    output = tmp_path / "model.onnx"
    code = export_main([str(checkpoint_path), "-o", str(output), "--recalibrate", str(labels)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "8 frames are too few to recalibrate a 0.9 interval" in err and "at least 9" in err
    assert not output.exists()
