"""A cut MJPEG video file: the frame cut short and the missing last frames are errors, never ok
(FFmpeg would conceal them)."""

import glob

import cv2

from siwnet.stream.sources import VideoSource, open_source


def write_drive(path, repo_root) -> bytes:
    video = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (1920, 1024))
    for frame in sorted(glob.glob(str(repo_root / "examples" / "frames" / "*.jpg"))):
        video.write(cv2.imread(frame))
    video.release()
    return path.read_bytes()


def test_a_cut_video_file_never_gives_ok_for_the_damaged_or_missing_frames(tmp_path, repo_root, stream_run):
    from siwnet.models import DEFAULT_INT8_MODEL
    from siwnet.runtime.estimator import FrictionEstimator

    data = write_drive(tmp_path / "drive.avi", repo_root)
    (tmp_path / "cut.avi").write_bytes(data[:390000])  # inside the fifth frame's JPEG
    estimator = FrictionEstimator(DEFAULT_INT8_MODEL, repo_root / "examples" / "camera.yaml", threads=1)
    runs = {}
    for name in ("drive.avi", "cut.avi"):
        source = open_source(str(tmp_path / name))
        assert isinstance(source, VideoSource)
        run = stream_run(estimator, source, every_frame=True)
        summary = run.join(60.0)
        runs[name] = (run.records, summary)
    intact, _ = runs["drive.avi"]
    cut, summary = runs["cut.avi"]
    assert [r["status"] for r in intact] == ["ok"] * 8
    assert [r["status"] for r in cut] == ["ok"] * 4 + ["error", "error"]
    assert "truncated JPEG" in cut[4]["error"] and cut[4]["frame"] == 4 and cut[4]["friction"] is None
    assert "cut short" in cut[5]["error"]
    assert [r["friction"] for r in cut[:4]] == [r["friction"] for r in intact[:4]]
    assert summary.errors == 2
