"""siwnet bake: the warp as data reproduces BevWarp, the baked model equals the two-step pipeline, refusals."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

onnx = pytest.importorskip("onnx")

from siwnet.calibration.reading import load_calibration  # noqa: E402
from siwnet.calibration.warp import BevWarp  # noqa: E402
from siwnet.commands.bake import main as bake_main  # noqa: E402
from siwnet.export.bake import bake, load_model, warp_model  # noqa: E402
from siwnet.export.bev_gather import bev_gather  # noqa: E402
from siwnet.runtime import frames  # noqa: E402
from siwnet.runtime.estimator import FrictionEstimator  # noqa: E402
from siwnet.runtime.session import open_session  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CAMERA = REPO / "examples" / "camera.yaml"
MODEL = REPO / "models" / "siwnet-demo.onnx"
INT8_MODEL = REPO / "models" / "siwnet-demo-int8.onnx"
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))
# The SeeingThroughFog camera before rectification (design card: raw intrinsics, plumb_bob k1).
RAW_CAMERA_INFO = """image_width: 1920
image_height: 1024
camera_name: stereo_left_raw
camera_matrix: {rows: 3, cols: 3, data: [2612.86, 0.0, 966.525, 0.0, 2612.86, 508.297, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [-0.567575, 0.0, 0.0, 0.0, 0.0]}
"""


@pytest.fixture(scope="module")
def half_scale_model(tmp_path_factory) -> Path:
    """The bundled model without the bands that read sharpness (it is measured on full-resolution
    frames only), so that it may be baked for frames at a reduced scale."""
    from siwnet.export.picture_bands import write_bands
    from siwnet.picture_quality import needs_full_resolution, read_bands

    metadata = {p.key: p.value for p in onnx.load(str(MODEL)).metadata_props}
    bands = tuple(band for band in read_bands(metadata, 0.9) if not needs_full_resolution((band,)))
    path = tmp_path_factory.mktemp("half") / "siwnet-demo.onnx"
    write_bands(MODEL, bands, 0.9, path)
    return path


@pytest.fixture(scope="module")
def lens_camera(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("lens")
    (folder / "raw.yaml").write_text(RAW_CAMERA_INFO)
    out = folder / "lens.yaml"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "siwnet",
            "calibrate",
            "ground",
            "--intrinsics",
            str(folder / "raw.yaml"),
            "--height",
            "1.24",
            "--near",
            "6.5",
            "--far",
            "17.5",
            "--left",
            "2",
            "--right",
            "2",
            "-o",
            str(out),
        ],
        check=True,
        capture_output=True,
    )
    assert load_calibration(out).has_distortion
    return out


def example_frames() -> list[np.ndarray]:
    return [cv2.imread(str(path)) for path in FRAMES]


def random_frames(count: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (1024, 1920, 3), dtype=np.uint8) for _ in range(count)]


def graph_bevs(calibration, antialias: bool, frames: list[np.ndarray]) -> np.ndarray:
    session = open_session(warp_model(bev_gather(calibration, antialias), "bgr").SerializeToString())
    return session.run(None, {"frame": np.stack(frames)})[0]


@pytest.mark.parametrize("antialias", [False, True], ids=["plain", "antialiased"])
@pytest.mark.parametrize("camera", ["pinhole", "lens"])
@pytest.mark.slow
def test_the_baked_warp_is_bit_identical(lens_camera, camera, antialias):
    calibration = load_calibration(lens_camera if camera == "lens" else CAMERA)
    assert calibration.has_distortion == (camera == "lens")
    warp = BevWarp(calibration, antialias=antialias)
    frames = example_frames() + random_frames(12, seed=int(antialias))
    bevs = graph_bevs(calibration, antialias, frames)
    for frame, bev in zip(frames, bevs):
        assert np.array_equal(bev, warp.warp(frame))


@pytest.mark.slow
def test_tables_in_numpy_equal_the_graph(lens_camera):
    calibration = load_calibration(lens_camera)
    tables = bev_gather(calibration, True)
    frames = random_frames(2, seed=9)
    for frame, bev in zip(frames, graph_bevs(calibration, True, frames)):
        assert np.array_equal(tables.warp(frame), bev)


def bake_file(tmp_path, model, camera, *extra) -> Path:
    out = tmp_path / f"baked-{Path(model).stem}-{Path(camera).stem}-{'-'.join(extra) or 'bgr'}.onnx"
    assert bake_main([str(model), "--calib", str(camera), "-o", str(out), *extra]) == 0
    return out


@pytest.mark.parametrize("model", [MODEL, INT8_MODEL], ids=["fp32", "int8"])
@pytest.mark.slow
def test_baked_model_equals_the_two_step_pipeline(tmp_path, lens_camera, model):
    baked = FrictionEstimator(bake_file(tmp_path, model, lens_camera), None)
    plain = FrictionEstimator(model, lens_camera, decode="full")
    assert baked.baked is not None and baked.calibration.has_distortion
    for path in FRAMES:
        a, b = plain.estimate_file(path), baked.estimate_file(path)
        for name in ("friction", "sigma", "lower", "upper"):
            assert abs(getattr(a, name) - getattr(b, name)) <= 1e-6, (path.name, name)


@pytest.mark.slow
def test_pinhole_and_reduced_scale_bake(tmp_path, half_scale_model):
    baked = FrictionEstimator(bake_file(tmp_path, half_scale_model, CAMERA, "--scale", "2"), None)
    plain = FrictionEstimator(half_scale_model, load_calibration(CAMERA).scaled(2))
    assert baked.reduction == 2 and baked.baked.frame_size == (960, 512)
    for path in FRAMES:
        small = frames.decode_frame(frames.read_frame_bytes(path), 2)  # JPEGs decode at the model's scale
        assert baked.estimate_file(path).friction == baked.estimate(small).friction
        assert abs(plain.estimate(small).friction - baked.estimate(small).friction) <= 1e-6


@pytest.mark.slow
def test_nv12_is_close_to_bgr(tmp_path, lens_camera):
    bgr = FrictionEstimator(bake_file(tmp_path, MODEL, lens_camera), None)
    nv12 = FrictionEstimator(bake_file(tmp_path, MODEL, lens_camera, "--input", "nv12"), None)
    assert nv12.session.get_inputs()[0].shape[1:] == [1536, 1920]
    for frame in example_frames():
        assert abs(bgr.estimate(frame).friction - nv12.estimate(frame).friction) <= 0.02


@pytest.mark.slow
def test_rgb_input_equals_bgr(tmp_path, lens_camera):
    bgr = FrictionEstimator(bake_file(tmp_path, MODEL, lens_camera), None)
    rgb = FrictionEstimator(bake_file(tmp_path, MODEL, lens_camera, "--input", "rgb"), None)
    frame = example_frames()[2]
    assert bgr.estimate(frame).friction == rgb.estimate_bevs(np.ascontiguousarray(frame[..., ::-1]))[0].friction


@pytest.mark.slow
def test_metadata_describes_the_camera(tmp_path):
    path = bake_file(tmp_path, MODEL, CAMERA)
    metadata = open_session(path).get_modelmeta().custom_metadata_map
    assert metadata["siwnet.input"] == "frame" and metadata["siwnet.pixel_format"] == "bgr"
    assert metadata["siwnet.frame_size"] == "1920,1024" and metadata["siwnet.frame_scale"] == "1"
    assert metadata["siwnet.calibration"] == CAMERA.read_text()
    assert (
        metadata["siwnet.weights_sha256"]
        == open_session(MODEL).get_modelmeta().custom_metadata_map["siwnet.weights_sha256"]
    )
    onnx.checker.check_model(str(path))


def run_cli(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "siwnet", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_refusals(tmp_path):
    baked = bake_file(tmp_path, MODEL, CAMERA)
    out = tmp_path / "out.onnx"
    text = CAMERA.read_text()
    odd = tmp_path / "odd.yaml"
    odd.write_text(text.replace("image_height: 1024", "image_height: 1023"))
    wide = tmp_path / "wide.yaml"
    wide.write_text(text.replace("bev_size: [324, 324]", "bev_size: [400, 324]"))
    cases = [
        ((baked, "--calib", CAMERA), "already baked"),
        ((MODEL, "--calib", odd, "--input", "nv12"), "NV12 needs an even frame size"),
        ((MODEL, "--calib", wide), "wide.yaml"),
        ((MODEL, "--calib", CAMERA, "--input", "yuv"), "invalid choice: 'yuv'"),
        ((tmp_path / "missing.onnx", "--calib", CAMERA), "model file not found"),
    ]
    for args, message in cases:
        result = run_cli("bake", *args, "-o", out)
        assert result.returncode == 2, result.stderr
        assert message in result.stderr and "Traceback" not in result.stderr
        assert not out.exists()
    with pytest.raises(Exception, match="pixel format 'yuv'"):
        bake(load_model(MODEL), text, "yuv")


@pytest.mark.slow  # three bake runs
def test_output_that_is_an_input_is_refused_and_left_as_it_was(tmp_path):
    """Before: `bake M -o M` exited 0 and the plain model was gone (replaced by the baked one)."""
    model, camera = tmp_path / "plain.onnx", tmp_path / "camera.yaml"
    model.write_bytes(MODEL.read_bytes())
    camera.write_bytes(CAMERA.read_bytes())
    (tmp_path / "link.onnx").symlink_to(model)
    for output, role in ((model, "the model"), (tmp_path / "link.onnx", "the model"), (camera, "the calibration file")):
        result = run_cli("bake", "./plain.onnx", "--calib", camera, "-o", output, cwd=tmp_path)
        assert result.returncode == 2, result.stderr
        assert f"it is {role}" in result.stderr and "another output file" in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
    assert model.read_bytes() == MODEL.read_bytes() and camera.read_bytes() == CAMERA.read_bytes()


@pytest.mark.slow
def test_runtime_takes_the_baked_model_without_calib(tmp_path, lens_camera):
    baked = bake_file(tmp_path, MODEL, CAMERA)
    infer = [sys.executable, "-c", "from siwnet.commands.main import infer; raise SystemExit(infer())"]
    ours = subprocess.run(
        [*infer, str(REPO / "examples/frames"), "--model", str(baked), "-o", str(tmp_path / "baked.csv")],
        capture_output=True,
        text=True,
    )
    assert ours.returncode == 0, ours.stderr
    plain = subprocess.run(
        [
            *infer,
            str(REPO / "examples/frames"),
            "--calib",
            str(CAMERA),
            "--decode",
            "full",
            "-o",
            str(tmp_path / "plain.csv"),
        ],
        capture_output=True,
        text=True,
    )
    assert plain.returncode == 0
    rows = [line.split(",") for line in (tmp_path / "baked.csv").read_text().splitlines()[1:]]
    reference = [line.split(",") for line in (tmp_path / "plain.csv").read_text().splitlines()[1:]]
    assert len(rows) == len(FRAMES)
    for row, expected in zip(rows, reference):
        assert row[1] == "ok" and abs(float(row[2]) - float(expected[2])) <= 1e-5
    # Batches of frames (each decoded into the worker's one buffer) give the same rows.
    batched = subprocess.run(
        [
            *infer,
            str(REPO / "examples/frames"),
            "--model",
            str(baked),
            "--batch",
            "4",
            "-o",
            str(tmp_path / "batched.csv"),
        ],
        capture_output=True,
        text=True,
    )
    assert batched.returncode == 0, batched.stderr
    assert (tmp_path / "batched.csv").read_text() == (tmp_path / "baked.csv").read_text()
    # The same file as --calib is accepted; another camera's is refused in one line.
    same = subprocess.run(
        [*infer, str(FRAMES[0]), "--model", str(baked), "--calib", str(CAMERA), "-o", str(tmp_path / "same.csv")],
        capture_output=True,
        text=True,
    )
    assert same.returncode == 0
    other = subprocess.run(
        [*infer, str(FRAMES[0]), "--model", str(baked), "--calib", str(lens_camera), "-o", str(tmp_path / "other.csv")],
        capture_output=True,
        text=True,
    )
    assert other.returncode == 2 and "SHA-256 differs" in other.stderr and len(other.stderr.splitlines()) == 1


@pytest.mark.slow
def test_wrong_frame_size_is_one_line(tmp_path):
    estimator = FrictionEstimator(bake_file(tmp_path, MODEL, CAMERA), None)
    with pytest.raises(ValueError, match=r"baked for 1920x1024 frames, BGR \[1024, 1920, 3\]"):
        estimator.estimate_bevs(np.zeros((1, 512, 960, 3), np.uint8))
    folder = tmp_path / "small"
    folder.mkdir()
    cv2.imwrite(str(folder / "small.jpg"), cv2.resize(example_frames()[0], (960, 512)))
    cv2.imwrite(str(folder / "right.jpg"), example_frames()[0])
    result = subprocess.run(
        [
            sys.executable,
            "-c",
            "from siwnet.commands.main import infer; raise SystemExit(infer())",
            str(folder),
            "--model",
            str(tmp_path / "baked-siwnet-demo-camera-bgr.onnx"),
            "-o",
            str(tmp_path / "r.csv"),
        ],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 1
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert ",ok," in lines[1] and ",error," in lines[2]
    assert "960x512 but baked-siwnet-demo-camera-bgr.onnx is baked for 1920x1024" in lines[2]


@pytest.mark.slow
def test_eval_runs_a_baked_model_without_calib(tmp_path, half_scale_model):
    baked = bake_file(tmp_path, half_scale_model, CAMERA, "--scale", "2")
    result = run_cli("eval", "--model", baked, "--data", REPO / "examples/labels.csv", "--json")
    assert result.returncode == 0, result.stderr
    assert '"mae"' in result.stdout.lower()


@pytest.mark.slow
def test_calibrate_check_reads_the_calibration_back_from_the_model(tmp_path):
    baked = bake_file(tmp_path, MODEL, CAMERA)
    result = run_cli("calibrate", "check", baked)
    assert result.returncode == 0, result.stderr
    assert "baked model" in result.stdout and "1920x1024" in result.stdout
    plain = run_cli("calibrate", "check", MODEL)
    assert plain.returncode == 2 and "not a baked model" in plain.stderr


@pytest.mark.slow
def test_fleet_scorer_runs_a_baked_model(tmp_path):
    # siwnet fleet hands each Ray actor the model's bytes and the calibration read from it.
    from siwnet.commands.fleet import _checked_model_and_calibration
    from siwnet.fleet.scoring import FrameScorer

    baked = bake_file(tmp_path, MODEL, CAMERA)
    model_bytes, calibration = _checked_model_and_calibration(baked, None, "auto", 10**8)
    assert calibration.image_size == (1920, 1024)
    scorer = FrameScorer(model_bytes, calibration)
    names = np.array([str(path) for path in FRAMES[:2]], dtype=object)
    columns = scorer({"image": names, "location": names})
    reference = FrictionEstimator(MODEL, CAMERA, decode="full")
    assert list(columns["status"]) == ["ok", "ok"]
    for path, friction in zip(FRAMES[:2], columns["friction"]):
        assert abs(friction - reference.estimate_file(path).friction) <= 1e-5


@pytest.mark.slow
def test_stream_runs_a_baked_model_without_calib(tmp_path, small_camera_path, textured_frame):
    baked = bake_file(tmp_path, MODEL, small_camera_path)
    video = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (480, 288))
    for index in range(4):
        writer.write(textured_frame(60 + index))
    writer.release()

    def stream_rows(*model_args):
        records = tmp_path / f"records{len(model_args)}.jsonl"
        result = subprocess.run(
            [
                sys.executable,
                "-c",
                "from siwnet.commands.main import stream; raise SystemExit(stream())",
                str(video),
                *model_args,
                "--every-frame",
                "--max-frame-age",
                "600000",
                "-o",
                str(records),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert result.returncode == 0, result.stderr
        return [json.loads(line) for line in records.read_text().splitlines()]

    rows = stream_rows("--model", str(baked))
    assert [row["status"] for row in rows] == ["ok"] * 4
    # The same video through the plain model and the camera given as --calib.
    plain = stream_rows("--model", str(MODEL), "--calib", str(small_camera_path))
    for row, expected in zip(rows, plain):
        assert abs(row["friction"] - expected["friction"]) <= 1e-6


BLOCK = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {blocked!r}:
            raise ImportError(f'{{name}} is blocked in this test', name=name)
sys.meta_path.insert(0, Block())
from siwnet.commands.main import main
raise SystemExit(main(['bake', {model!r}, '--calib', {camera!r}, '-o', {out!r}, '--scale', '8']))
"""


@pytest.mark.slow
def test_bake_needs_onnx_but_not_torch(tmp_path, half_scale_model):
    out = tmp_path / "baked.onnx"
    code = BLOCK.format(blocked=("torch",), model=str(half_scale_model), camera=str(CAMERA), out=str(out))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert out.is_file()
    code = BLOCK.format(blocked=("torch", "onnx"), model=str(MODEL), camera=str(CAMERA), out=str(tmp_path / "no.onnx"))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 2 and "needs the [bake] extra" in result.stderr
    assert len(result.stderr.splitlines()) == 1


@pytest.mark.slow
def test_a_baked_model_carries_its_own_self_test_on_frames(tmp_path):
    from siwnet.runtime.known_answers import KNOWN_ANSWERS_KEY, SelfTestError, read_answers

    path = bake_file(tmp_path, INT8_MODEL, CAMERA)
    plain_specs, plain_answers = read_answers(
        open_session(INT8_MODEL).get_modelmeta().custom_metadata_map[KNOWN_ANSWERS_KEY], "plain"
    )
    specs, answers = read_answers(open_session(path).get_modelmeta().custom_metadata_map[KNOWN_ANSWERS_KEY], "baked")
    assert specs == plain_specs  # the plain model's textures, drawn at the frame's size
    assert not np.allclose(answers["friction"], plain_answers["friction"], atol=1e-3)
    assert FrictionEstimator(path, None).baked is not None  # passes them here
    # A warp table changed after baking: the graph's hash no longer matches.
    model = onnx.load(str(path))
    weight = next(i for i in model.graph.initializer if i.name == "warp/weight0")
    values = onnx.numpy_helper.to_array(weight).copy()
    values[:3] = values[3:6]
    weight.CopyFrom(onnx.numpy_helper.from_array(values, weight.name))
    onnx.save(model, str(tmp_path / "changed.onnx"))
    with pytest.raises(SelfTestError, match="SHA-256 differs"):
        FrictionEstimator(tmp_path / "changed.onnx", None)


def test_a_model_without_a_self_test_is_not_baked(tmp_path, capsys):
    from siwnet.runtime.known_answers import GRAPH_SHA256_KEY, KNOWN_ANSWERS_KEY

    model = onnx.load(str(MODEL))
    kept = [p for p in model.metadata_props if p.key not in (KNOWN_ANSWERS_KEY, GRAPH_SHA256_KEY)]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    onnx.save(model, str(tmp_path / "old.onnx"))
    out = tmp_path / "baked.onnx"
    assert bake_main([str(tmp_path / "old.onnx"), "--calib", str(CAMERA), "-o", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "not baked" in error and "no self-test" in error
    assert not out.exists()
