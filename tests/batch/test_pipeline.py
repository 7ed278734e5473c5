"""The folder pipeline (worker threads, batching, reduced decode) gives single-frame results."""

from __future__ import annotations

import concurrent.futures
import threading

import cv2
import numpy as np
import pytest

from siwnet.batch.pipeline import run_pipeline
from siwnet.calibration.create import calibration_from_points
from siwnet.calibration.warp import BevWarp
from siwnet.runtime import frames
from siwnet.runtime.estimator import FrictionEstimator, choose_reduction

# A camera whose ROI far edge spans 880 px for 324 BEV pixels (2.7 px per BEV pixel):
# JPEGs of it may be decoded at half size.
WIDE = calibration_from_points((1280, 640), [[200, 100], [1080, 100], [1270, 630], [10, 630]], camera_name="wide")
# Reduced decode bounds, see test_reduced_decode_stays_within_a_resampling_difference.
REDUCED_OUTPUT_TOLERANCE = 0.01
REDUCED_BEV_RATIO = 1.5


@pytest.fixture(scope="module")
def wide_frames(tmp_path_factory, write_frames):
    """Eight 1280x640 JPEGs of textures from fine to coarse."""
    return write_frames(
        tmp_path_factory.mktemp("wide"), 8, size=(1280, 640), name="w{}", grain=(8, 16, 32, 64), noise=8, quality=90
    )


@pytest.fixture(scope="module")
def small_frames(tmp_path_factory, write_frames):
    paths = write_frames(tmp_path_factory.mktemp("small"), 10, seed=100, name="s{:02d}", noise=8, quality=90)
    for index in (3, 7):
        paths[index].write_bytes(b"")  # errors between frames of one batch
    return paths


@pytest.mark.parametrize("batch_size,workers", [(1, 1), (1, 2), (3, 2), (4, 3)])
@pytest.mark.slow
def test_pipeline_equals_single_frames_with_full_decode(
    batch_size, workers, small_frames, onnx_model_path, small_camera_path
):
    estimator = FrictionEstimator(onnx_model_path, small_camera_path, decode="full")
    inputs = [(path.name, path) for path in small_frames]
    results = list(run_pipeline(estimator, inputs, batch_size=batch_size, workers=workers))
    assert [r.name for r in results] == [name for name, _ in inputs]  # input order kept
    for result, path in zip(results, small_frames):
        if path.stat().st_size == 0:
            assert not result.ok and "empty file" in result.error
            continue
        single = estimator.estimate(cv2.imread(str(path)))
        for key in ("friction", "sigma", "lower", "upper", "grip"):
            assert getattr(result.estimate, key) == pytest.approx(getattr(single, key), abs=1e-6), (path.name, key)


def test_reduced_decode_is_chosen_from_the_far_edge_sampling(small_camera_path):
    from siwnet.calibration.reading import load_calibration
    from siwnet.calibration.sampling import sampling_at_edges

    assert choose_reduction(WIDE) == 2
    small = load_calibration(small_camera_path)
    assert min(sampling_at_edges(small)) < 2 and choose_reduction(small) == 1
    # The paper's camera: 538 px across the far edge for 324 BEV pixels, so full decode.
    paper = calibration_from_points((1920, 1024), [[719, 675], [1257, 675], [1713, 958], [263, 958]])
    assert choose_reduction(paper) == 1


@pytest.mark.slow
def test_pipeline_with_reduced_decode_equals_its_single_frame_path(wide_frames, onnx_model_path):
    estimator = FrictionEstimator(onnx_model_path, WIDE)
    assert estimator.reduction == 2
    assert estimator.decode(frames.read_frame_bytes(wide_frames[0])).shape == (320, 640, 3)
    results = list(run_pipeline(estimator, [(p.name, p) for p in wide_frames], batch_size=4, workers=2))
    for result, path in zip(results, wide_frames):
        single = estimator.estimate_file(path)
        assert result.estimate.friction == pytest.approx(single.friction, abs=1e-6)
        assert result.estimate.upper == pytest.approx(single.upper, abs=1e-6)


@pytest.mark.slow
def test_reduced_decode_stays_within_a_resampling_difference(wide_frames, onnx_model_path):
    """Bound for reduced decode, and why.

    Decoding at half size (DCT scaling) box-filters the frame before the warp samples
    it, which is what an anti-aliasing warp does too. So the reduced-decode BEV should
    differ from the plain full-decode BEV about as much as the warp's own anti-aliased
    mode does: REDUCED_BEV_RATIO allows 1.5 times that. On the outputs, 0.01 of the
    friction factor is 0.0073 of grip, below the 0.01 resolution of the grip values
    the model learns from (measured here: at most 0.003, about twice the change that
    the anti-aliased warp makes).
    """
    full = FrictionEstimator(onnx_model_path, WIDE, decode="full")
    reduced = FrictionEstimator(onnx_model_path, WIDE)
    antialiased = BevWarp(WIDE, antialias=True)
    for path in wide_frames:
        data = frames.read_frame_bytes(path)
        frame = full.decode(data)
        plain_bev, reduced_bev = full.warp(frame), reduced.warp(reduced.decode(data))
        smooth_bev = antialiased.warp(frame)
        reduced_change = np.abs(reduced_bev.astype(np.int16) - plain_bev).mean()
        filter_change = np.abs(smooth_bev.astype(np.int16) - plain_bev).mean()
        assert 0 < reduced_change <= REDUCED_BEV_RATIO * filter_change, path.name
        outputs = full.estimate_bevs(np.stack([plain_bev, reduced_bev]))
        for key in ("friction", "lower", "upper"):
            values = getattr(outputs, key)
            assert abs(values[1] - values[0]) <= REDUCED_OUTPUT_TOLERANCE, (path.name, key)


def test_in_flight_frames_are_bounded(small_frames, onnx_model_path, small_camera_path, monkeypatch):
    """Only a window of frames is read ahead of the consumer, however many inputs there are.

    Tasks are handed to the workers on the consumer's thread, so while it waits for its next
    result no task is added: once every task handed out so far has finished, the workers are
    as far ahead as they can get, however fast or loaded the machine is.
    """
    import siwnet.batch.pipeline as pipeline

    estimator = FrictionEstimator(onnx_model_path, small_camera_path, threads=1)
    started, submitted = [], []
    original = pipeline._prepare

    def counting(estimator, result, *rest):
        started.append(result.path)
        return original(estimator, result, *rest)

    class RecordingExecutor(concurrent.futures.ThreadPoolExecutor):
        def submit(self, *args, **kwargs):
            future = super().submit(*args, **kwargs)
            submitted.append(future)
            return future

    monkeypatch.setattr(pipeline, "_prepare", counting)
    monkeypatch.setattr(pipeline, "ThreadPoolExecutor", RecordingExecutor)
    inputs = [(f"{i}", small_frames[0]) for i in range(1000)]
    batch, workers, consumed = 2, 2, 5
    stream = run_pipeline(estimator, iter(inputs), batch_size=batch, workers=workers)
    for _ in range(consumed):
        next(stream)
    handed_out = list(submitted)
    concurrent.futures.wait(handed_out)  # every task handed out so far has run to its end
    assert len(submitted) == len(handed_out)  # and none was added meanwhile
    assert len(started) == len(handed_out) * batch  # all their frames were read
    # The tasks handed out so far, plus a window of two tasks per worker.
    assert len(started) <= (-(-consumed // batch) + 2 * workers) * batch
    stream.close()


def test_frames_run_in_parallel_on_the_workers(small_frames, onnx_model_path, small_camera_path, monkeypatch):
    """Whole frames run on the worker threads, several at once: no frame waits for another's model run.

    Each model run is held until three are inside at once: frames run one after another
    would never get there, and the first run gives up waiting and fails the test.
    """
    import siwnet.batch.pipeline as pipeline

    estimator = FrictionEstimator(onnx_model_path, small_camera_path, threads=1)
    running, most, lock = 0, 0, threading.Lock()
    threads = set()
    all_inside = threading.Event()
    original = pipeline._estimate

    def held(estimator, batch, bevs, *rest):
        nonlocal running, most
        with lock:
            running += 1
            most = max(most, running)
            threads.add(threading.current_thread().name)
            if running == 3:
                all_inside.set()
        # Only a guard against a hang: three model runs at once release each other at once.
        if not all_inside.wait(timeout=120):
            raise AssertionError(f"only {most} model run(s) at once: the frames did not run in parallel")
        original(estimator, batch, bevs, *rest)
        with lock:
            running -= 1

    monkeypatch.setattr(pipeline, "_estimate", held)
    results = list(run_pipeline(estimator, [(p.name, p) for p in small_frames], workers=3))
    assert sum(r.ok for r in results) == 8
    assert most == 3 and all(name.startswith("siwnet-frame") for name in threads)
