"""Shared fixtures. Training-side fixtures skip where the [train] extra is not installed.

Tests live in folders named after the package they test (tests/runtime/ for siwnet.runtime, ...);
pytest's importlib mode lets two folders hold files of the same name, so no __init__.py.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import signal
import subprocess
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import pytest

from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL, INPUT_NAME, INPUT_SIZE, OUTPUT_NAMES, contract_metadata

# Tests stop and interrupt their child processes with SIGINT. A test run started in the
# background of a non-interactive shell (`make test &`) ignores SIGINT, and children inherit
# an ignored signal: take it back, so that they get the default a terminal gives.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file())

# Prepended to the code run_without_torch runs: any import of torch, onnx or onnxscript fails.
BLOCK_TORCH_AND_ONNX = textwrap.dedent("""
    import sys
    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in ('torch', 'onnx', 'onnxscript'):
                raise ImportError(f'{name} is blocked in this test', name=name)
    sys.meta_path.insert(0, Block())
""")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository: the first folder above tests/ that holds pyproject.toml."""
    return REPO


class FoxgloveMcapReader:
    """examples/mcap_reader/read_friction.js: Foxglove's MCAP reader (@mcap/core) in Node.js."""

    folder = REPO / "examples" / "mcap_reader"

    def skip_if_missing(self) -> None:
        if shutil.which("node") is None:
            pytest.skip("node is not installed")
        if not (self.folder / "node_modules" / "@mcap" / "core").is_dir():
            pytest.skip(
                "examples/mcap_reader/node_modules is missing: run `make install-dev` (npm ci --ignore-scripts)"
            )

    def read(self, path: Path) -> tuple[list[dict], dict]:
        """(one dict per message line, the end line's "end") of an MCAP file; the test skips without node."""
        self.skip_if_missing()
        done = subprocess.run(
            ["node", str(self.folder / "read_friction.js"), str(path)], capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr
        *messages, end = [json.loads(line) for line in done.stdout.splitlines()]
        assert end["end"]["messages"] == len(messages)
        return messages, end["end"]


@pytest.fixture(scope="session")
def foxglove_mcap_reader() -> FoxgloveMcapReader:
    return FoxgloveMcapReader()


@pytest.fixture(scope="session")
def camera_info_path(repo_root) -> Path:
    """The SeeingThroughFog camera's intrinsics (a ROS camera_info file) from examples/."""
    return repo_root / "examples" / "seeingthroughfog_camera_info.yaml"


@pytest.fixture(scope="session")
def run_without_torch():
    """run_without_torch(code, timeout=300): runs the (dedented) Python code in a fresh
    interpreter in which torch, onnx and onnxscript cannot be imported, as on a board
    with only the deployment dependencies; returns the CompletedProcess (text output)."""

    def run(code: str, timeout: float = 300) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-c", BLOCK_TORCH_AND_ONNX + textwrap.dedent(code)],
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    return run


def _textured_frame(seed: int, size: tuple[int, int] = (480, 288), grain: int = 8, noise: float = 0.0) -> np.ndarray:
    width, height = size
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (max(height // grain, 2), max(width // grain, 2), 3), dtype=np.uint8)
    image = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    if noise:
        image = np.clip(image + rng.normal(0, noise, (height, width, 3)), 0, 255).astype(np.uint8)
    return image


def _damaged_jpeg(data: bytes, kind: str, rng) -> bytes:
    position = rng.randrange(4, len(data) - 2)
    if kind == "bit flip":
        damaged = bytearray(data)
        damaged[position] ^= 1 << rng.randrange(8)
        return bytes(damaged)
    if kind == "truncation":
        return data[:position]
    if kind == "truncation + FF D9":
        return data[:position] + b"\xff\xd9"
    return data[:position] + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9))) + data[position:]


@pytest.fixture(scope="session")
def damaged_jpeg():
    """damaged_jpeg(data, kind, rng) -> one damaged copy of a JPEG, at a place drawn from the
    random.Random rng: kind "bit flip", "truncation", "truncation + FF D9" or "inserted bytes"
    (1-8 random bytes). The SOI marker is kept, so that it is still taken for a JPEG."""
    return _damaged_jpeg


@pytest.fixture(scope="session")
def textured_frame():
    """textured_frame(seed, size=(480, 288), grain=8, noise=0.0) -> a BGR uint8 frame: random
    coarse colour noise (one cell per grain x grain pixels) resized with INTER_CUBIC, plus
    Gaussian pixel noise of standard deviation noise. Smooth, so it compresses like a camera
    frame; the same seed gives the same frame. The default size is small_camera_path's."""
    return _textured_frame


@pytest.fixture(scope="session")
def write_frames():
    """write_frames(folder, count, seed=0, size=(480, 288), suffix=".jpg", name="frame_{:04d}",
    grain=8, noise=0.0, quality=95) -> the paths written, in order: count textured_frame
    pictures (frame i from seed + i; a tuple grain is cycled through the frames) named
    name.format(i) + suffix in folder (made if missing); JPEGs at the given quality."""

    def write(
        folder: Path,
        count: int,
        seed: int = 0,
        size: tuple[int, int] = (480, 288),
        suffix: str = ".jpg",
        name: str = "frame_{:04d}",
        grain: int | Sequence[int] = 8,
        noise: float = 0.0,
        quality: int = 95,
    ) -> list[Path]:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        grains = (grain,) if isinstance(grain, int) else tuple(grain)
        params = [cv2.IMWRITE_JPEG_QUALITY, quality] if suffix.lower() in (".jpg", ".jpeg") else []
        paths = []
        for index in range(count):
            path = folder / (name.format(index) + suffix)
            frame = _textured_frame(seed + index, size, grains[index % len(grains)], noise)
            if not cv2.imwrite(str(path), frame, params):
                raise OSError(f"could not write {path}")
            paths.append(path)
        return paths

    return write


# The metadata of a conforming test model, written by the contract's own writer: the
# training set's normalisation, the default interval level and no real weights.
CONTRACT_TEST_METADATA = contract_metadata(
    mean=(0.39497562, 0.37916522, 0.35401782),
    std=(0.12773657, 0.12749068, 0.12992096),
    interval_level=DEFAULT_INTERVAL_LEVEL,
    sigma_scale=1.0,
    quantization="none",
    weights_sha256="0" * 64,
    trained_on="nothing (test model)",
)


@pytest.fixture(scope="session")
def contract_model():
    """contract_model(path, nodes, metadata=None, *, with_metadata=True, input_name=INPUT_NAME,
    input_type=TensorProto.UINT8, outputs=OUTPUT_NAMES, check=True) -> path: saves a small ONNX
    model (opset 17, IR 8) whose graph is `nodes` (onnx.helper nodes that compute the outputs
    from the input), with the contract's input [N, INPUT_SIZE, INPUT_SIZE, 3] and one float [N]
    output per name in `outputs`. Its metadata is CONTRACT_TEST_METADATA updated with `metadata`,
    where a value None drops that key; with_metadata=False writes no metadata at all.
    check=False skips onnx.checker (for a graph the checker refuses, e.g. an unknown operator).
    self_test=True stamps the model's known answers (its own outputs) and graph hash where
    onnxruntime can run it, so that the runtime's self-test at load passes; False leaves them out.
    Skips where onnx (the [train] extra) is not installed."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    def build(
        path: Path,
        nodes: Sequence,
        metadata: dict[str, str | None] | None = None,
        *,
        with_metadata: bool = True,
        input_name: str = INPUT_NAME,
        input_type: int = TensorProto.UINT8,
        outputs: Sequence[str] = OUTPUT_NAMES,
        check: bool = True,
        self_test: bool = True,
    ) -> Path:
        graph = helper.make_graph(
            list(nodes),
            "contract-test-model",
            [helper.make_tensor_value_info(input_name, input_type, ["N", INPUT_SIZE, INPUT_SIZE, 3])],
            [helper.make_tensor_value_info(name, TensorProto.FLOAT, ["N"]) for name in outputs],
        )
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
        model.ir_version = 8
        if with_metadata:
            props = {**CONTRACT_TEST_METADATA, **(metadata or {})}
            helper.set_model_props(model, {key: value for key, value in props.items() if value is not None})
        if check:
            onnx.checker.check_model(model)
        if self_test and with_metadata:
            from siwnet.export.self_test import stamp_self_test

            with contextlib.suppress(Exception):  # a graph onnxruntime cannot run keeps no self-test
                stamp_self_test(model, model, verify=False)
        onnx.save(model, str(path))
        return Path(path)

    return build


@pytest.fixture(scope="session")
def checkpoint_path(tmp_path_factory):
    """A randomly initialised SIWNet (fixed seed) saved as a siwnet checkpoint."""
    torch = pytest.importorskip("torch")
    from siwnet.training.checkpoint import Checkpoint, save_checkpoint
    from siwnet.training.model import SIWNet

    torch.manual_seed(0)
    model = SIWNet()
    # Non-trivial BN statistics, so that the export exercises them.
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.1, 0.1)
            module.running_var.uniform_(0.5, 1.5)
    path = tmp_path_factory.mktemp("checkpoint") / "random.pt"
    save_checkpoint(Checkpoint(model.state_dict(), trained_on="random weights (test fixture)"), path)
    return path


@pytest.fixture(scope="session")
def onnx_model_path(checkpoint_path, tmp_path_factory):
    """The random checkpoint exported to the ONNX model contract (fp32, 90% interval)."""
    from siwnet.export.onnx_export import export_onnx
    from siwnet.training.checkpoint import load_checkpoint

    path = tmp_path_factory.mktemp("onnx") / "random.onnx"
    export_onnx(load_checkpoint(checkpoint_path), path)
    return path


@pytest.fixture(scope="session")
def small_camera_path(tmp_path_factory):
    """A 480x288 camera whose road ROI covers most of the frame, for fast runtime tests
    (frames of this size decode in about a millisecond; the BEV is the model's 324x324)."""
    from siwnet.calibration.create import calibration_from_points
    from siwnet.calibration.writing import save_calibration

    calibration = calibration_from_points(
        (480, 288), [[150, 60], [330, 60], [470, 280], [10, 280]], camera_name="small"
    )
    path = tmp_path_factory.mktemp("camera") / "small.yaml"
    save_calibration(calibration, path)
    return path


@pytest.fixture(scope="session")
def signing_key(tmp_path_factory):
    """signing_key(name) -> (PRIVATE.pem, PUBLIC.pem): a fresh EC P-256 key pair made for the tests (never committed).
    Skips where cryptography (the [signing] extra) is not installed."""
    pytest.importorskip("cryptography")
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    folder = tmp_path_factory.mktemp("keys")
    made: dict[str, tuple[Path, Path]] = {}

    def make(name: str = "fleet") -> tuple[Path, Path]:
        if name not in made:
            key = ec.generate_private_key(ec.SECP256R1())
            private, public = folder / f"{name}.pem", folder / f"{name}.pub"
            private.write_bytes(
                key.private_bytes(
                    serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
                )
            )
            public.write_bytes(
                key.public_key().public_bytes(
                    serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
                )
            )
            made[name] = (private, public)
        return made[name]

    return make


@pytest.fixture(scope="session")
def sign_files():
    """sign_files(*paths, key=PRIVATE.pem): `siwnet sign` as a user runs it (in this process); asserts it signed."""
    pytest.importorskip("model_signing")
    from siwnet.commands.main import main

    def sign(*paths: Path, key: Path) -> None:
        assert main(["sign", *map(str, paths), "--key", str(key)]) == 0

    return sign


@pytest.fixture(scope="session")
def tracks_model(tmp_path_factory):
    """A per-track model built from the bundled fp32 model (track heads starting from its whole-ROI
    heads, untrained) for the bundled camera's wheel tracks: (path, TrackHeads, export differences)."""
    pytest.importorskip("torch")
    from siwnet.calibration.reading import load_calibration
    from siwnet.calibration.wheel_tracks import column_weights, track_columns
    from siwnet.cameras import DEFAULT_CAMERA
    from siwnet.export.from_onnx import checkpoint_from_onnx
    from siwnet.export.track_model import export_tracks_model
    from siwnet.models import DEFAULT_MODEL
    from siwnet.training.track_head import TrackHeads

    calibration = load_calibration(DEFAULT_CAMERA)
    spans = track_columns(calibration, calibration.wheel_tracks)
    weights = np.array([column_weights(spans[name], 324, 11) for name in ("left", "right")])
    heads = TrackHeads.from_model(checkpoint_from_onnx(DEFAULT_MODEL).model(), weights, sigma_scale=1.3)
    path = tmp_path_factory.mktemp("tracks") / "tracks.onnx"
    differences = export_tracks_model(DEFAULT_MODEL, heads, spans, "test fixture: untrained track heads", path)
    return path, heads, differences


class StripPixels:
    """Where a rendered picture (batch/render.py, 1280 wide) should show the wheel tracks, from the camera
    file's geometry projected here: each strip's corners (BEV columns of calibration/wheel_tracks.py, the
    BEV's first and last rows) taken through the inverse of bev_from_image, scaled to the picture."""

    WIDTH, GAUGE_HEIGHT, INSET_SIDE = 1280, 120, 358

    def __init__(self, calibration, width: int = WIDTH):
        """width: of the frame as the picture shows it (a render's 1280, a page's screenshot, ...)."""
        from siwnet.calibration.wheel_tracks import track_columns

        assert not calibration.has_distortion  # straight edges: a pinhole camera
        self.COLOURS = {"left": (255, 160, 0), "right": (200, 0, 255)}  # BGR, as the preview draws them
        self.calibration = calibration
        self.scale = width / calibration.image_width
        self.view_height = int(round(calibration.image_height * self.scale))
        height = calibration.bev_size[1]
        image_from_bev = np.linalg.inv(calibration.bev_from_image)
        self.columns = track_columns(calibration, calibration.wheel_tracks)
        self.corners = {}
        for name, (first, last) in self.columns.items():
            bev = np.array([[first, 0, 1], [last, 0, 1], [last, height - 1, 1], [first, height - 1, 1]], np.float64)
            image = bev @ image_from_bev.T
            self.corners[name] = image[:, :2] / image[:, 2:] * self.scale  # TL, TR, BR, BL of the strip

    def near(self, picture, point, name, radius=2, tolerance=60) -> bool:
        """Whether the track's colour is within `radius` pixels of point (x, y)."""
        x, y = int(round(point[0])), int(round(point[1]))
        patch = picture[y - radius : y + radius + 1, x - radius : x + radius + 1].astype(int)
        return bool((np.abs(patch - self.COLOURS[name]).max(axis=2) < tolerance).any())

    def edge_points(self, name, offset=0.0, steps=24):
        """Points along the strip's two long edges (away from its ends and label), moved `offset`
        pixels outwards (negative: inwards)."""
        tl, tr, br, bl = self.corners[name]
        points = []
        for t in np.linspace(0.1, 0.7, steps):
            left, right = tl + t * (bl - tl), tr + t * (br - tr)
            outwards = (left - right) / np.linalg.norm(left - right)
            points += [left + offset * outwards, right - offset * outwards]
        return points

    def share_on_edges(self, picture, name, offset=0.0, **kwargs) -> float:
        points = self.edge_points(name, offset)
        return sum(self.near(picture, p, name, **kwargs) for p in points) / len(points)

    def inset_share(self, picture, name, column, **kwargs) -> float:
        """Share of the inset's rows where the track's colour is at the given BEV column."""
        left, top, side = self.WIDTH - self.INSET_SIDE - 10, 10, self.INSET_SIDE
        x = left + (column + 0.5) * side / self.calibration.bev_size[0] - 0.5
        rows = np.linspace(top + 20, top + side - 20, 24)
        return sum(self.near(picture, (x, y), name, radius=1, **kwargs) for y in rows) / len(rows)

    def marker_x(self, picture, name, tolerance=60) -> float | None:
        """The column of the track's mark above the gauge's bar (None: no mark)."""
        row = picture[self.view_height + 50 - 8].astype(int)
        hits = np.flatnonzero(np.abs(row - self.COLOURS[name]).max(axis=1) < tolerance)
        return None if len(hits) == 0 else float(hits.mean())

    def gauge_x(self, friction: float) -> float:
        return 40 + friction * (self.WIDTH - 80)


@pytest.fixture(scope="session")
def strip_pixels():
    """strip_pixels(calibration) -> a StripPixels: where a rendered picture must show the wheel tracks."""
    return StripPixels
