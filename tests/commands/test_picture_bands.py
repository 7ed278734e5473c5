"""Picture-quality bands through the commands as a user runs them: `siwnet picture-bands` fits and
writes them, and siwnet-infer, siwnet eval, siwnet-stream and siwnet robustness widen the interval of
a hazy frame by its band's scale and refuse a frame in a refused band, while every clear frame keeps
the model's own numbers to the bit (siwnet.picture_quality)."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from siwnet.labelled import corruptions
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.metrics import conformal_rank
from siwnet.models import DEFAULT_MODEL
from siwnet.picture_quality import PICTURE_BANDS_KEY, PictureBand, read_bands
from siwnet.runtime import truncnorm
from siwnet.runtime.frame_checks import SCENE_GRID, _flat, _grid, scene_measures

BIN = Path(sys.executable).parent
HAZY = PictureBand("range", 64.0, 90.0, 3.0, 50, 46)
DIM = PictureBand("brightest", 112.0, 160.0, None, 40, 0)


def run(*command, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([*map(str, command)], capture_output=True, text=True, timeout=timeout, check=False)


def measures(frame: np.ndarray) -> dict[str, float]:
    height, width = frame.shape[:2]
    return scene_measures(frame, _flat(*_grid(width, height, SCENE_GRID), width))


@pytest.fixture(scope="module")
def banded(tmp_path_factory) -> Path:
    """The bundled model with a hazy band (sigma x3) and a refused dim band."""
    pytest.importorskip("onnx")
    from siwnet.export.picture_bands import write_bands

    path = tmp_path_factory.mktemp("banded") / "banded.onnx"
    write_bands(DEFAULT_MODEL, (HAZY, DIM), 0.9, path)
    return path


@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> Path:
    """The bundled model without bands."""
    pytest.importorskip("onnx")
    from siwnet.export.picture_bands import write_bands

    path = tmp_path_factory.mktemp("plain") / "plain.onnx"
    write_bands(DEFAULT_MODEL, (), 0.9, path)
    return path


@pytest.fixture(scope="module")
def frames(repo_root, tmp_path_factory) -> Path:
    """The example frames, one of them fogged into the hazy band and one dimmed into the dim band (PNG)."""
    folder = tmp_path_factory.mktemp("frames")
    for path in sorted((repo_root / "examples" / "frames").glob("*.jpg")):
        shutil.copy(path, folder / path.name)
    fogged = corruptions.corrupt(
        cv2.imread(str(folder / "000002.jpg")), Corruption("fog", 0.35), np.random.default_rng(1)
    )
    dimmed = corruptions.corrupt(
        cv2.imread(str(folder / "000000.jpg")), Corruption("low-light", 0.4), np.random.default_rng(2)
    )
    assert 64 <= measures(fogged)["range"] < 90 and measures(fogged)["brightest"] >= 160  # hazy only
    assert 112 <= measures(dimmed)["brightest"] < 160  # dim
    for path in folder.glob("*.jpg"):  # clear
        assert measures(cv2.imread(str(path)))["range"] >= 90 and measures(cv2.imread(str(path)))["brightest"] >= 160
    cv2.imwrite(str(folder / "fogged.png"), fogged)
    cv2.imwrite(str(folder / "dimmed.png"), dimmed)
    return folder


def rows(path: Path) -> dict[str, dict[str, str]]:
    return {Path(row["image"]).name: row for row in csv.DictReader(path.open())}


@pytest.mark.slow
def test_siwnet_infer_widens_the_hazy_frame_refuses_the_dim_one_and_keeps_the_rest(banded, plain, frames, tmp_path):
    model = plain
    plain, widened = tmp_path / "plain.csv", tmp_path / "banded.csv"
    assert run(BIN / "siwnet-infer", frames, "--model", model, "-o", plain, "--no-progress").returncode == 0
    done = run(BIN / "siwnet-infer", frames, "--model", banded, "-o", widened, "--no-progress")
    assert done.returncode == 1, done.stderr  # one input failed: the dimmed frame
    before, after = rows(plain), rows(widened)
    assert after["dimmed.png"]["status"] == "error" and "too dim" in after["dimmed.png"]["error"]
    assert before["dimmed.png"]["status"] == "ok"  # the model alone answers it with a friction
    fogged_before, fogged_after = before["fogged.png"], after["fogged.png"]
    assert fogged_after["friction"] == fogged_before["friction"]
    sigma = 3.0 * float(fogged_before["sigma"])
    assert float(fogged_after["sigma"]) == pytest.approx(sigma, rel=1e-6)
    lower, upper = truncnorm.hdi(np.float64(fogged_before["friction"]), np.float64(sigma), 0.9)
    assert float(fogged_after["lower"]) == pytest.approx(float(lower), abs=1e-6)
    assert float(fogged_after["upper"]) == pytest.approx(float(upper), abs=1e-6)
    width = float(fogged_before["upper"]) - float(fogged_before["lower"])
    assert float(fogged_after["upper"]) - float(fogged_after["lower"]) > 1.5 * width
    for name in (p.name for p in frames.glob("*.jpg")):
        assert after[name] == before[name]  # clear frames: every column to the bit


@pytest.mark.slow
def test_siwnet_stream_eval_and_robustness_use_the_bands(banded, plain, frames, tmp_path, repo_root):
    video = tmp_path / "drive.avi"  # clear, fogged, dimmed
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (1920, 1024))
    for name in ("000002.jpg", "fogged.png", "dimmed.png"):
        writer.write(cv2.imread(str(frames / name)))
    writer.release()
    records = {}
    for model in (plain, banded):
        out = tmp_path / f"{Path(model).stem}.jsonl"
        done = run(BIN / "siwnet-stream", video, "--model", model, "--every-frame", "-o", out, "-q")
        records[model] = [json.loads(line) for line in out.read_text().splitlines()]
        assert len(records[model]) == 3, done.stderr
    before, widened = records[plain], records[banded]
    assert [r["status"] for r in before] == ["ok", "ok", "ok"]
    assert widened[0]["sigma"] == before[0]["sigma"] and widened[0]["upper"] == before[0]["upper"]
    assert widened[1]["friction"] == before[1]["friction"]
    assert widened[1]["sigma"] == pytest.approx(3.0 * before[1]["sigma"], rel=1e-5)
    assert widened[2]["status"] != "ok" and widened[2].get("friction") is None

    camera = repo_root / "examples" / "camera.yaml"
    labels = tmp_path / "labels.csv"
    with labels.open("w") as file:
        file.write("image,grip\n")
        for name, grip in (("000002.jpg", 0.5), ("fogged.png", 0.5), ("dimmed.png", 0.5)):
            file.write(f"{frames / name},{grip}\n")
    scores = {}
    for model in (plain, banded):
        done = run(BIN / "siwnet", "eval", "--model", model, "--data", labels, "--calib", camera, "--json")
        assert done.returncode == 0, done.stderr
        scores[model] = json.loads(done.stdout)
    assert len(scores[banded]["refused"]) == 1 and "too dim" in scores[banded]["refused"][0]
    assert not scores[plain]["refused"]

    clean = tmp_path / "clean.csv"
    clean.write_text(f"image,grip\n{frames / '000002.jpg'},0.5\n")
    results = {}
    for model in (plain, banded):
        done = run(
            BIN / "siwnet", "robustness", "--model", model, "--data", clean, "--calib", camera,
            "--kinds", "fog:0.35,low-light:0.25", "--json",
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        results[model] = {row["kind"]: row for row in json.loads(done.stdout)["rows"]}
    before, widened = results[plain], results[banded]
    assert before["low-light"]["refused"] == 0 and widened["low-light"]["refused"] == 1
    assert widened["fog"]["frames"] == 1 and widened["fog"]["change_p50"] == before["fog"]["change_p50"]
    assert math.isclose(widened["fog"]["sigma_ratio"], 3.0 * before["fog"]["sigma_ratio"], rel_tol=1e-5)


@pytest.mark.slow
def test_siwnet_picture_bands_fits_writes_and_refuses_bad_input(tmp_path, repo_root):
    pytest.importorskip("onnx")
    data = tmp_path / "fit"
    assert run(BIN / "siwnet", "synth", "--out", data, "--count", "12", "--seed", "5", "--drive-frames", "1",
               "--quiet").returncode == 0  # fmt: skip
    camera = repo_root / "cameras" / "seeingthroughfog_stereo_left.yaml"
    fit = [BIN / "siwnet", "picture-bands", "--model", DEFAULT_MODEL, "--data", data / "labels.csv", "--calib", camera]
    out = tmp_path / "fitted.onnx"
    # One band per measure over all of its range: each holds every version the checks kept.
    done = run(*fit, "-o", out, "--range-edges", "255", "--brightest-edges", "255", "--sharpness-edges", "10",
               "--grainy-edges", "none")  # fmt: skip
    assert done.returncode == 0, done.stderr
    import onnx

    metadata = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    bands = read_bands(metadata, 0.9)
    assert [(b.measure, b.above, b.below) for b in bands] == [
        ("range", 64.0, 255.0),
        ("brightest", 112.0, 255.0),
        ("sharpness", 0.0, 10.0),
    ]
    assert bands[0].frames == bands[1].frames == bands[2].frames  # every version the checks kept
    # Each band is fitted to the coverage the clean frames get (never under the level 0.9); here
    # all 12 are covered, and 12 / 13 is the most a conformal rank of them can give.
    found = re.search(r"clean coverage ([\d.]+), each band fitted to ([\d.]+)", done.stdout)
    assert found and float(found[1]) == 1.0 and float(found[2]) == round(12 / 13, 3), done.stdout
    fitted_to = 12 / 13
    assert all(b.scale is None or b.rank == conformal_rank(b.frames, fitted_to) for b in bands), done.stdout
    assert all(b.frames >= 12 and (b.scale is None or b.scale >= 1.0) for b in bands)
    assert f"{bands[0].frames} frames" in done.stdout
    done = run(
        *fit,
        "-o",
        tmp_path / "bright.onnx",
        "--range-edges",
        "none",
        "--brightest-edges",
        "255",
        "--sharpness-edges",
        "none",
        "--grainy-edges",
        "none",
    )
    bright = read_bands({p.key: p.value for p in onnx.load(str(tmp_path / "bright.onnx")).metadata_props}, 0.9)
    assert done.returncode == 0 and [(b.measure, b.above) for b in bright] == [("brightest", 112.0)], done.stderr
    # The rest of the model is the bundled one: same graph, the same metadata but the bands (replaced).
    original = onnx.load(str(DEFAULT_MODEL))
    assert onnx.load(str(out)).graph == original.graph
    assert {p.key: p.value for p in original.metadata_props if p.key != PICTURE_BANDS_KEY} == {
        k: v for k, v in metadata.items() if k != PICTURE_BANDS_KEY
    }

    for extra, words in (
        (["-o", DEFAULT_MODEL], "it is the model"),
        (["-o", tmp_path / "x.onnx", "--range-edges", "50"], "above the frame checks' limit 64"),
        (["-o", tmp_path / "x.onnx", "--range-edges", "90,80"], "expected rising levels"),
        (["-o", tmp_path / "x.onnx", "--brightest-edges", "lots"], "expected comma-separated"),
        (["-o", tmp_path / "x.onnx", "--range-edges", "66"], "too few"),  # a band almost no frame falls in
        (
            ["-o", tmp_path / "x.onnx", "--grainy-edges", "140"],
            "grainy 140: expected rising levels above the last brightest edge 148",
        ),
        (
            [
                "-o",
                tmp_path / "x.onnx",
                "--range-edges",
                "none",
                "--brightest-edges",
                "none",
                "--sharpness-edges",
                "none",
                "--grainy-edges",
                "113",
            ],
            "band of brightest 112-113 where sharpness 0.55-10, too few",
        ),
    ):
        done = run(*fit, *extra)
        assert done.returncode == 2 and words in done.stderr and done.stderr.count("\n") == 1, (extra, done.stderr)
    assert not (tmp_path / "x.onnx").exists()
    broken = tmp_path / "broken.csv"  # a fitting set naming a frame that is not there
    broken.write_text((data / "labels.csv").read_text().replace("frames/000003.jpg", "frames/gone.jpg"))
    done = run(*fit[:5], broken, *fit[6:], "-o", tmp_path / "x.onnx")
    assert done.returncode == 2 and "line 5" in done.stderr and "gone.jpg" in done.stderr, done.stderr
    assert done.stderr.count("\n") == 1 and not (tmp_path / "x.onnx").exists()


def test_the_bundled_model_carries_bands_that_leave_the_example_frames_alone(repo_root):
    from siwnet.runtime.estimator import FrictionEstimator

    estimator = FrictionEstimator(DEFAULT_MODEL, repo_root / "examples" / "camera.yaml", decode="full")
    bands = estimator.picture_bands
    assert {band.measure for band in bands} == {"range", "brightest", "sharpness"}  # fitted by `make demo-bands`
    assert all(band.scale is None or band.scale > 1.0 for band in bands)
    assert any(band.scale is None for band in bands)  # the haziest band is refused
    for path in sorted((repo_root / "examples" / "frames").glob("*.jpg")):
        data = path.read_bytes()
        assert estimator.check_frame(estimator.decode(data), data)[1] == 1.0, path.name
    frame = cv2.imread(str(repo_root / "examples" / "frames" / "000002.jpg"))
    fogged = corruptions.corrupt(frame, Corruption("fog", 0.35), np.random.default_rng(1))  # range 85
    _, scale = estimator.check_frame(fogged)
    assert scale == next(b.scale for b in bands if b.holds(measures(fogged)))
    assert scale > 2.0
    # Dimmed to half with the gain's noise (brightest 168, sharpness 0.67): above every plain band
    # of brightest, in the grainy one, which no clear example frame reaches.
    frame = cv2.imread(str(repo_root / "examples" / "frames" / "000000.jpg"))
    dimmed = corruptions.corrupt(frame, Corruption("low-light", 0.5), np.random.default_rng(1))
    grainy = next(b for b in bands if b.when is not None)
    assert grainy.holds(estimator.checks.check(dimmed) or {}) and grainy.when == ("sharpness", 0.55, 10.0)
    assert estimator.check_frame(dimmed)[1] == grainy.scale > 2.0


@pytest.fixture(scope="module")
def sharpness_banded(tmp_path_factory) -> Path:
    """The bundled model with one band of blurred pictures, sigma x3."""
    pytest.importorskip("onnx")
    from siwnet.export.picture_bands import write_bands

    path = tmp_path_factory.mktemp("sharpness") / "sharpness.onnx"
    write_bands(DEFAULT_MODEL, (PictureBand("sharpness", 0.0, 0.3, 3.0, 90, 82),), 0.9, path)
    return path


def test_a_sharpness_band_widens_a_blurred_frame_and_reads_full_resolution_frames(sharpness_banded, plain, repo_root):
    from siwnet.calibration.create import calibration_from_points
    from siwnet.runtime.estimator import FrictionEstimator, choose_reduction
    from siwnet.runtime.frames import FrameError

    estimator = FrictionEstimator(sharpness_banded, repo_root / "examples" / "camera.yaml")
    frame = cv2.imread(str(repo_root / "examples" / "frames" / "000003.jpg"))
    blurred = corruptions.corrupt(frame, Corruption("blur", 3.0), np.random.default_rng(4))
    assert estimator.check_frame(frame)[1] == 1.0 and estimator.check_frame(blurred)[1] == 3.0
    with pytest.raises(
        FrameError, match=r"960x512 frame \(a reduced decode\?\), but the sharpness bands of sharpness.onnx need it"
    ):
        estimator.check_frame(cv2.resize(frame, (960, 512), interpolation=cv2.INTER_AREA))
    # A camera whose ROI allows a 1/2 decode: the banded model decodes its JPEGs at full scale.
    wide = calibration_from_points((1280, 640), [[200, 100], [1080, 100], [1270, 630], [10, 630]], camera_name="wide")
    assert choose_reduction(wide) == 2 and FrictionEstimator(plain, wide).reduction == 2
    assert FrictionEstimator(sharpness_banded, wide).reduction == 1
    assert estimator.checks.measure_sharpness and not FrictionEstimator(plain, wide).checks.measure_sharpness


@pytest.mark.slow
def test_a_model_with_sharpness_bands_is_never_baked_for_reduced_frames(sharpness_banded, plain, repo_root, tmp_path):
    from siwnet.export.picture_bands import write_bands
    from siwnet.model_contract import ModelContractError
    from siwnet.runtime.estimator import FrictionEstimator

    camera = repo_root / "examples" / "camera.yaml"
    refused = run(
        BIN / "siwnet", "bake", sharpness_banded, "--calib", camera, "-o", tmp_path / "b.onnx", "--scale", "2"
    )
    assert refused.returncode != 0 and "sharpness bands read full-resolution frames" in refused.stderr
    assert refused.stderr.count("\n") == 1 and not (tmp_path / "b.onnx").exists()
    done = run(BIN / "siwnet", "bake", sharpness_banded, "--calib", camera, "-o", tmp_path / "full.onnx")
    assert done.returncode == 0, done.stderr
    assert FrictionEstimator(tmp_path / "full.onnx", None).reduction == 1
    # Bands written into a model baked for 1/2 frames afterwards: refused when it loads.
    half = tmp_path / "half.onnx"
    assert run(BIN / "siwnet", "bake", plain, "--calib", camera, "-o", half, "--scale", "2").returncode == 0
    write_bands(half, (PictureBand("sharpness", 0.0, 0.3, 3.0, 90, 82),), 0.9, tmp_path / "half-banded.onnx")
    with pytest.raises(ModelContractError, match="baked for frames at 1/2 scale, but its sharpness bands"):
        FrictionEstimator(tmp_path / "half-banded.onnx", None)
