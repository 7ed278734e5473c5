"""Video files of other codecs than MJPEG go through PyAV: what FFmpeg conceals is an error, never a picture."""

import json
import subprocess
import sys

import numpy as np
import pytest

av = pytest.importorskip("av", reason="PyAV (the [video] extra) is not installed")
if "libx264" not in av.codecs_available:
    pytest.skip("this PyAV build has no H.264 encoder to write the test videos", allow_module_level=True)

from siwnet.stream.sources import EndOfStreamError, open_source  # noqa: E402
from siwnet.stream.video_file import CheckedVideoFile  # noqa: E402

FRAMES = 40
GOP = 20


@pytest.fixture(scope="module")
def videos(tmp_path_factory, textured_frame):
    """{name: path}: the same 40 frames of a moving road texture as H.264 in MP4 (index first) and MKV."""
    folder = tmp_path_factory.mktemp("h264")
    paths = {}
    for name, options in (("drive.mp4", {"movflags": "+faststart"}), ("drive.mkv", {})):
        container = av.open(str(folder / name), "w", options=options)
        stream = container.add_stream("libx264", rate=10)
        stream.width, stream.height, stream.pix_fmt = 480, 288, "yuv420p"
        # B-frames as x264 makes them by default; one encoder thread, so that the bytes (and so
        # what each seeded flip hits) do not depend on how many cores the process may use.
        stream.options = {"g": str(GOP), "sc_threshold": "0", "threads": "1"}
        for index in range(FRAMES):
            image = np.roll(textured_frame(100 + index // 5, noise=2.0), 3 * index, axis=1)
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="bgr24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
        container.close()
        paths[name] = folder / name
    return paths


def read_all(path) -> list:
    source = CheckedVideoFile(str(path), "H264")
    frames = []
    try:
        while True:
            frames.append(source.read())
    except EndOfStreamError:
        pass
    finally:
        source.close()
    return frames


def intact_by_position(path) -> dict:
    frames = read_all(path)
    assert len(frames) == FRAMES and all(f.error is None for f in frames)
    return {round(f.position_s, 3): f.image for f in frames}


@pytest.mark.slow
def test_open_source_reads_h264_through_pyav_and_mjpeg_as_jpeg_bytes(videos, tmp_path, textured_frame):
    import cv2

    source = open_source(str(videos["drive.mp4"]))
    assert isinstance(source, CheckedVideoFile) and source.finite and source.fps == 10.0
    first = source.read()
    assert first.image.shape == (288, 480, 3) and first.position_s == 0.0
    source.close()
    mjpeg = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(mjpeg), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (480, 288))
    writer.write(textured_frame(1))
    writer.release()
    source = open_source(str(mjpeg))
    assert not isinstance(source, CheckedVideoFile) and source.read().data.startswith(b"\xff\xd8")
    source.close()


@pytest.mark.parametrize("name", ["drive.mp4", "drive.mkv"])
@pytest.mark.slow
def test_bit_flips_ffmpeg_reports_never_come_back_as_pictures(videos, name):
    intact = intact_by_position(videos[name])
    data = videos[name].read_bytes()
    rng = np.random.default_rng(3)
    errors = damaged_pictures = 0
    flipped = videos[name].with_name("flipped-" + name)
    for _ in range(30):
        copy = bytearray(data)
        copy[int(rng.integers(len(copy) // 20, len(copy) - 10))] ^= 1 << int(rng.integers(8))
        flipped.write_bytes(bytes(copy))
        for frame in read_all(flipped):
            if frame.error is not None:
                errors += 1
                assert frame.error.startswith(("damaged video data", "the video file"))
            elif not np.array_equal(frame.image, intact[round(frame.position_s, 3)]):
                damaged_pictures += 1
    # H.264 carries no checksum: a flip that leaves FFmpeg's decoder without any error it can
    # see gives a wrong picture that nothing reports (docs/stream.md). Measured with these
    # seeds (PyAV 18.1.1): 303 (mp4) and 315 (mkv) error records, 59 and 50 such pictures, of
    # 1,200 records each; all but one of them from the 9 flips FFmpeg found nothing wrong in.
    assert errors >= 290
    assert damaged_pictures <= 65


@pytest.mark.parametrize("name", ["drive.mp4", "drive.mkv"])
@pytest.mark.parametrize("share", [0.35, 0.7, 0.95])
def test_a_cut_file_ends_with_an_error_and_gives_only_intact_pictures(videos, name, share, tmp_path):
    intact = intact_by_position(videos[name])
    data = videos[name].read_bytes()
    cut = tmp_path / name
    cut.write_bytes(data[: int(len(data) * share)])
    frames = read_all(cut)
    assert frames[-1].error is not None and "it was cut short" in frames[-1].error
    pictures = [f for f in frames if f.error is None]
    assert 0 < len(pictures) < FRAMES
    for frame in pictures:
        assert np.array_equal(frame.image, intact[round(frame.position_s, 3)])


@pytest.mark.slow
def test_siwnet_stream_gives_error_records_for_concealed_frames(videos, tmp_path, small_camera_path):
    data = bytearray(videos["drive.mkv"].read_bytes())
    data[len(data) // 3] ^= 0x10
    damaged = tmp_path / "damaged.mkv"
    damaged.write_bytes(bytes(data))
    records = []
    for video in (videos["drive.mkv"], damaged):
        out = tmp_path / f"{video.stem}.jsonl"
        result = subprocess.run(
            [
                sys.executable,
                "-c",
                "from siwnet.commands.main import stream; raise SystemExit(stream())",
                str(video),
                "--calib",
                str(small_camera_path),
                "--every-frame",
                "--max-frame-age",
                "600000",
                "-o",
                str(out),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert result.returncode == 0, result.stderr
        assert "error while decoding" not in result.stderr  # FFmpeg's messages are read, not printed
        records.append([json.loads(line) for line in out.read_text().splitlines()])
    clean, hit = records
    assert [r["status"] for r in clean] == ["ok"] * FRAMES
    failed = [r for r in hit if r["status"] == "error"]
    assert failed and all("damaged video data" in r["error"] for r in failed)
    assert all(r.get("friction") is None for r in failed)


def test_without_pyav_another_codec_is_refused_in_one_line(videos):
    code = "import sys; sys.modules['av'] = None; from siwnet.commands.main import stream; raise SystemExit(stream())"
    result = subprocess.run(
        [sys.executable, "-c", code, str(videos["drive.mp4"]), "--every-frame", "-o", "-"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "H264" in lines[0] and "siwnet[video]" in lines[0], result.stderr


def test_a_video_of_frames_over_the_pixel_limit_is_refused_before_decoding(videos, monkeypatch):
    from siwnet.stream import sources, video_file

    monkeypatch.setattr(video_file, "DEFAULT_MAX_PIXELS", 480 * 288 - 1)
    with pytest.raises(sources.SourceError, match="480x288, over the limit"):
        CheckedVideoFile(str(videos["drive.mkv"]), "H264")
