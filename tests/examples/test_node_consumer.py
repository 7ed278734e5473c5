"""The Node.js consumer (examples/node) of a baked model gives siwnet-infer's numbers.

Runs wherever `node` and the example's node_modules are present (`make install-dev` runs
`npm ci --ignore-scripts` there); says why it skips elsewhere.
"""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("onnx")

from siwnet.commands.bake import main as bake_main
from siwnet.runtime.estimator import FrictionEstimator

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "node"
NODE = shutil.which("node")
pytestmark = [
    pytest.mark.skipif(NODE is None, reason="node is not installed (the Node.js consumer needs Node.js 18 or later)"),
    pytest.mark.skipif(
        not (EXAMPLE / "node_modules" / "onnxruntime-node").is_dir(),
        reason="examples/node/node_modules is missing: run `make install-dev` (npm ci --ignore-scripts)",
    ),
]


@pytest.mark.slow
def test_node_gives_the_numbers_of_siwnet_infer(tmp_path):
    model = tmp_path / "camera-siwnet-demo.onnx"
    assert (
        bake_main(
            [str(REPO / "models/siwnet-demo.onnx"), "--calib", str(REPO / "examples/camera.yaml"), "-o", str(model)]
        )
        == 0
    )
    frames = sorted((REPO / "examples" / "frames").glob("*.jpg"))
    estimator = FrictionEstimator(model, None)
    raw = []
    for path in frames:  # the decoded pixels, as a camera pipeline would hand them over
        raw.append(tmp_path / f"{path.stem}.bgr")
        raw[-1].write_bytes(estimator.decode(path.read_bytes()).tobytes())
    node = subprocess.run(
        [NODE, str(EXAMPLE / "friction.js"), str(model), *map(str, raw)], capture_output=True, text=True, timeout=300
    )
    assert node.returncode == 0, node.stderr
    ours = [json.loads(line) for line in node.stdout.splitlines()]
    infer = subprocess.run(
        [
            sys.executable,
            "-c",
            "from siwnet.commands.main import infer; raise SystemExit(infer())",
            str(REPO / "examples/frames"),
            "--model",
            str(model),
            "-o",
            str(tmp_path / "infer.csv"),
        ],
        capture_output=True,
        text=True,
    )
    assert infer.returncode == 0, infer.stderr
    with open(tmp_path / "infer.csv") as stream:
        reference = list(csv.DictReader(stream))
    assert len(ours) == len(reference) == len(frames)
    for row, expected in zip(ours, reference):
        for key in ("friction", "sigma", "lower", "upper", "grip"):
            assert abs(row[key] - float(expected[key])) <= 1e-5, (expected["image"], key)


@pytest.mark.slow
def test_node_refuses_a_frame_of_the_wrong_size(tmp_path):
    model = tmp_path / "camera-siwnet-demo.onnx"
    assert (
        bake_main(
            [
                str(REPO / "models/siwnet-demo.onnx"),
                "--calib",
                str(REPO / "examples/camera.yaml"),
                "-o",
                str(model),
            ]
        )
        == 0
    )
    frame = tmp_path / "short.bgr"
    frame.write_bytes(bytes(100))
    node = subprocess.run(
        [NODE, str(EXAMPLE / "friction.js"), str(model), str(frame)], capture_output=True, text=True, timeout=300
    )
    assert node.returncode == 1 and "the model takes 5898240 (1024 x 1920 x 3)" in node.stderr


@pytest.mark.slow
def test_node_reads_jpegs_with_a_pure_javascript_decoder(tmp_path):
    # jpeg-js rounds its colour conversion down (about half a grey level darker than
    # libjpeg-turbo), so its numbers are near siwnet-infer's, not equal to them.
    model = tmp_path / "camera-siwnet-demo.onnx"
    assert (
        bake_main(
            [str(REPO / "models/siwnet-demo.onnx"), "--calib", str(REPO / "examples/camera.yaml"), "-o", str(model)]
        )
        == 0
    )
    frames = sorted((REPO / "examples" / "frames").glob("*.jpg"))
    node = subprocess.run(
        [NODE, str(EXAMPLE / "friction.js"), str(model), *map(str, frames)], capture_output=True, text=True, timeout=300
    )
    assert node.returncode == 0, node.stderr
    estimator = FrictionEstimator(model, None)
    differences = [
        abs(json.loads(line)["friction"] - estimator.estimate_file(path).friction)
        for line, path in zip(node.stdout.splitlines(), frames)
    ]
    assert len(differences) == len(frames) and max(differences) <= 0.03
