"""siwnet-infer keeps memory flat: 400 frames peak within 10% of 50 frames."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# Runs siwnet-infer as a child and prints the child's peak resident set (KiB).
PEAK_OF_CHILD = (
    "import resource, subprocess, sys\n"
    "code = subprocess.run([sys.executable, '-m', 'siwnet.commands.infer', *sys.argv[1:]]).returncode\n"
    "assert code == 0, code\n"
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
)


def peak_rss_kib(folder, out, model, camera) -> int:
    args = [str(folder), "--model", str(model), "--calib", str(camera), "-o", str(out), "--no-progress", "-q"]
    result = subprocess.run([sys.executable, "-c", PEAK_OF_CHILD, *args], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return int(result.stdout.strip())


@pytest.mark.slow
def test_peak_memory_does_not_grow_with_the_number_of_frames(
    tmp_path, onnx_model_path, small_camera_path, write_frames
):
    unique = write_frames(tmp_path / "unique", 50)
    few, many = tmp_path / "few", tmp_path / "many"
    few.mkdir(), many.mkdir()
    for index in range(400):
        source = unique[index % 50]
        os.link(source, many / f"f{index:03d}.jpg")
        if index < 50:
            os.link(source, few / f"f{index:03d}.jpg")

    peak_few = peak_rss_kib(few, tmp_path / "few.csv", onnx_model_path, small_camera_path)
    peak_many = peak_rss_kib(many, tmp_path / "many.csv", onnx_model_path, small_camera_path)
    assert (tmp_path / "many.csv").read_text().count("\n") == 401  # every frame ran
    assert peak_many <= 1.10 * peak_few, (peak_few, peak_many)
