"""The self-test of a baked model for a large camera costs about one frame of memory, not gigabytes.

A baked model's known answers are frame-sized textures: they are drawn in bands of rows
(bit for bit the textures drawn whole) and, when large, run one at a time in one buffer.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from siwnet.runtime import known_answers
from siwnet.runtime.known_answers import known_inputs, known_outputs, texture_specs
from siwnet.runtime.session import open_session

REPO = Path(__file__).resolve().parents[2]
MODELS = {"fp32": REPO / "models" / "siwnet-demo.onnx", "int8": REPO / "models" / "siwnet-demo-int8.onnx"}
BIN = Path(sys.executable).parent
# Runs a command and prints its peak resident memory (this process has no other child).
PEAK_RSS = (
    "import resource, subprocess, sys; done = subprocess.run(sys.argv[1:]); "
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024); sys.exit(done.returncode)"
)


@pytest.mark.parametrize("shape", [(1536, 1920), (97, 33, 3), (1024, 1920, 3)])
def test_textures_drawn_in_bands_are_the_textures_drawn_whole(monkeypatch, shape):
    specs = texture_specs(None, quantised=True)
    monkeypatch.setattr(known_answers, "BAND_PIXELS", 1 << 40)  # the whole texture in one band
    whole = known_inputs(specs, shape)
    for band_pixels in (1, 1000, 4099):  # one row a band, and bands that end inside the grid's cells
        monkeypatch.setattr(known_answers, "BAND_PIXELS", band_pixels)
        assert np.array_equal(known_inputs(specs, shape), whole), band_pixels


@pytest.mark.parametrize("model", MODELS)
def test_known_answers_one_at_a_time_equal_the_batch(monkeypatch, model):
    session = open_session(MODELS[model])
    specs = texture_specs(None, quantised=True)
    batch = known_outputs(session, specs)
    monkeypatch.setattr(known_answers, "MAX_BATCH_BYTES", 0)
    single = known_outputs(session, specs)
    for name, values in batch.items():
        assert values.shape == single[name].shape == (3,)
        assert np.allclose(values, single[name], rtol=0, atol=1e-6), name


def peak_rss(*command) -> tuple[subprocess.CompletedProcess, int]:
    done = subprocess.run(
        [sys.executable, "-c", PEAK_RSS, *map(str, command)], check=False, capture_output=True, text=True, timeout=600
    )
    return done, int(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_a_large_camera_bakes_and_loads_in_bounded_memory(tmp_path, model):
    pytest.importorskip("onnx")
    from siwnet.calibration.create import calibration_from_points
    from siwnet.calibration.writing import save_calibration

    side = 8192  # a frame is 201 MB; before, the bake took 7.1 GB and every load 6.7 GB
    camera = tmp_path / "large.yaml"
    points = [[2458, 3277], [5734, 3277], [8028, 8028], [164, 8028]]
    save_calibration(calibration_from_points((side, side), points, camera_name="large"), camera)
    baked = tmp_path / "large.onnx"
    done, bake_bytes = peak_rss(BIN / "siwnet", "bake", MODELS[model], "--calib", camera, "-o", baked)
    assert done.returncode == 0, done.stderr
    # Loading runs the self-test; the frame (of another camera) is then refused in its row.
    done, load_bytes = peak_rss(
        BIN / "siwnet-infer",
        REPO / "examples" / "frames" / "000000.jpg",
        "--model",
        baked,
        "--format",
        "jsonl",
        "-o",
        tmp_path / "rows.jsonl",
    )
    assert done.returncode == 1, done.stderr
    row = json.loads((tmp_path / "rows.jsonl").read_text())
    assert row["status"] == "error" and "baked for 8192x8192 frames" in row["error"]
    # Measured 0.63 GB (fp32) and 0.40 GB to load: a frame, the process and onnxruntime.
    assert bake_bytes < 1.2e9 and load_bytes < 0.9e9, (bake_bytes, load_bytes)
