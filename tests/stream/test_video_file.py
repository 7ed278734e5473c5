"""A video file written with cv2.VideoWriter (MJPG .avi): every frame, newest frame wins, real-time pacing."""

import cv2
import pytest

from siwnet.runtime.estimate import Estimate
from siwnet.runtime.fusion import DriveFilter
from siwnet.stream.sources import SourceError, VideoSource, open_source

FRAMES = 12
FPS = 10.0


@pytest.fixture(scope="module")
def video_file(tmp_path_factory, textured_frame):
    """12 frames of the small camera at 10 fps; frame i is textured_frame(60 + i)."""
    path = tmp_path_factory.mktemp("video") / "drive.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (480, 288))
    assert writer.isOpened()
    for index in range(FRAMES):
        writer.write(textured_frame(60 + index))
    writer.release()
    return path


def test_every_frame_and_latest_wins_on_the_same_file(video_file, small_estimator, stream_run):
    source = open_source(str(video_file))
    assert isinstance(source, VideoSource) and source.finite
    every = stream_run(small_estimator, source, every_frame=True)
    every_summary = every.join()
    assert [r["frame"] for r in every.records] == list(range(FRAMES))
    assert all(r["status"] == "ok" and r["dropped"] == 0 for r in every.records)
    assert every_summary.dropped == 0 and every_summary.estimates == FRAMES
    # The file's own timestamps: frame i sits at i / fps.
    assert [round(r["position_s"], 3) for r in every.records] == [round(i / FPS, 3) for i in range(FRAMES)]
    # Same numbers as the estimator gives the file's frames directly: an MJPEG file's frames come
    # out as their JPEG bytes, decoded by the runtime's strict decoder, as siwnet-infer decodes them.
    capture = cv2.VideoCapture(str(video_file))
    assert capture.set(cv2.CAP_PROP_FORMAT, -1)
    direct = [
        small_estimator.estimate(small_estimator.decode(capture.read()[1].tobytes())).friction for _ in range(FRAMES)
    ]
    assert [r["friction"] for r in every.records] == pytest.approx(direct, abs=1e-6)

    # Read as fast as it decodes, the model takes the newest frame: frames are skipped, none is lost
    # from the count, and the last frame is always estimated.
    latest = stream_run(small_estimator, open_source(str(video_file)))
    latest_summary = latest.join()
    frames = [r["frame"] for r in latest.records]
    assert frames == sorted(frames) and frames[-1] == FRAMES - 1
    assert len(frames) + sum(r["dropped"] for r in latest.records) == FRAMES
    assert latest_summary.dropped == FRAMES - len(frames) > 0


def test_realtime_paces_the_file_at_its_fps(video_file, small_estimator, stream_run):
    summary = stream_run(small_estimator, open_source(str(video_file)), realtime=True).join()
    assert summary.received == FRAMES
    assert summary.seconds >= (FRAMES - 1) / FPS * 0.9  # a camera at 10 fps cannot deliver 12 frames sooner


def test_frames_of_another_size_are_error_records_not_numbers(tmp_path, textured_frame, small_estimator, stream_run):
    path = tmp_path / "other-camera.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (320, 240))
    for index in range(3):
        writer.write(textured_frame(index, size=(320, 240)))
    writer.release()
    run = stream_run(small_estimator, open_source(str(path)), every_frame=True)
    run.join()
    assert [r["status"] for r in run.records] == ["error"] * 3
    assert all(r["friction"] is None and "320x240" in r["error"] and "480x288" in r["error"] for r in run.records)


def test_a_missing_file_is_refused_with_its_name(tmp_path):
    with pytest.raises(SourceError, match="no such file"):
        open_source(str(tmp_path / "missing.avi"))
    (tmp_path / "not-a-video.avi").write_bytes(b"\x00" * 100)
    with pytest.raises(SourceError, match="cannot open the video file"):
        open_source(str(tmp_path / "not-a-video.avi"))


def test_smooth_fuses_the_records_along_the_file_clock(video_file, small_estimator, stream_run):
    """--smooth: each record is the drive filter's fusion of the per-frame estimates, on the file's clock."""
    plain = stream_run(small_estimator, open_source(str(video_file)), every_frame=True)
    plain.join()
    fused = stream_run(small_estimator, open_source(str(video_file)), every_frame=True, smooth_s=5.0)
    fused.join()
    contract = small_estimator.contract
    fuse = DriveFilter(5.0, level=contract.interval_level, grip_from_friction=contract.grip_from_friction)
    expected = [
        fuse.update(Estimate(r["friction"], r["sigma"], r["lower"], r["upper"], r["grip"]), r["position_s"])
        for r in plain.records
    ]
    assert [r["status"] for r in fused.records] == ["ok"] * FRAMES
    for record, estimate in zip(fused.records, expected):
        assert (record["friction"], record["sigma"], record["lower"], record["upper"]) == pytest.approx(
            (estimate.friction, estimate.sigma, estimate.lower, estimate.upper), abs=1e-6
        )
    # Every frame after the first is fused with earlier ones: its sigma is below the frame's own.
    assert all(f["sigma"] < p["sigma"] for f, p in zip(fused.records[1:], plain.records[1:]))
    assert fused.records[0]["sigma"] == pytest.approx(plain.records[0]["sigma"], abs=1e-7)
