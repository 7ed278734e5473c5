"""A frozen MJPEG camera (the same frame again and again) gives stale records on every output;
a still one never does."""

import json
import socket

import cv2
import numpy as np
import pytest

from siwnet.stream.can_output import DBC_PATH, MESSAGE_ID, CanOutput
from siwnet.stream.frozen_camera import FrozenCamera
from siwnet.stream.records import UdpOutput
from siwnet.stream.sources import CapturedFrame, open_source


def test_a_frozen_camera_gives_stale_records_until_its_frames_change(
    mjpeg_server, small_jpegs, small_estimator, stream_run
):
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(2.0)
    udp = UdpOutput(f"127.0.0.1:{receiver.getsockname()[1]}")
    try:
        with mjpeg_server.MjpegServer([small_jpegs[0]], fps=20) as server:  # one frame, sent again and again
            run = stream_run(small_estimator, open_source(server.url), outputs=[udp], rate_hz=10, frozen_after_s=0.5)
            run.wait_for(lambda records: sum(r["status"] == "stale" for r in records) >= 4)
            server.frames = small_jpegs  # the camera comes back to life
            run.wait_for(lambda records: records[-1]["status"] == "ok" and len(records) > 8)
            summary = run.stop()
        datagrams = []
        while True:
            try:
                datagrams.append(json.loads(receiver.recv(65536)))
            except (TimeoutError, BlockingIOError):
                break
            receiver.settimeout(0.2)
    finally:
        udp.close()
        receiver.close()
    records = run.records
    first_stale = next(i for i, r in enumerate(records) if r["status"] == "stale")
    assert first_stale >= 1 and all(r["status"] == "ok" for r in records[:first_stale])  # live for the first 0.5 s
    frozen = [r for r in records if r["status"] == "stale"]
    assert all(
        r["error"].startswith("camera frozen: the same frame for ")
        and r["error"].endswith(" s")
        and r["friction"] is None
        and r["frame"] is not None
        for r in frozen
    )
    lasted = [float(r["error"].split("for ")[1][:-2]) for r in frozen]
    assert lasted[0] >= 0.5 and lasted == sorted(lasted)
    assert summary.stale == len(frozen)
    # Every output carries the status: the UDP datagrams are the same records.
    assert [d["status"] for d in datagrams] == [r["status"] for r in records][: len(datagrams)]
    assert len(datagrams) >= first_stale + 4


def test_a_still_camera_with_sensor_noise_is_never_frozen(mjpeg_server, textured_frame, small_estimator, stream_run):
    scene = textured_frame(7).astype(np.float32)
    rng = np.random.default_rng(1)
    frames = [
        cv2.imencode(
            ".jpg",
            np.clip(scene + rng.normal(0, 1.0, scene.shape), 0, 255).astype(np.uint8),
            [cv2.IMWRITE_JPEG_QUALITY, 90],
        )[1].tobytes()
        for _ in range(60)
    ]
    # 60 frames of fresh noise served in a loop: 3 s at 20 fps before a frame repeats.
    with mjpeg_server.MjpegServer(frames, fps=20) as server:
        run = stream_run(small_estimator, open_source(server.url), rate_hz=10, frozen_after_s=0.3)
        run.wait_for(lambda records: len(records) >= 12)
        run.stop()
    assert all(r["status"] == "ok" for r in run.records), run.records


def test_can_frames_of_a_frozen_camera_say_stale(mjpeg_server, small_jpegs, small_estimator, stream_run):
    can = pytest.importorskip("can")
    cantools = pytest.importorskip("cantools")
    message = cantools.database.load_file(str(DBC_PATH)).get_message_by_frame_id(MESSAGE_ID)
    receiver = can.Bus(channel="siwnet-test-frozen", interface="virtual")
    output = CanOutput("siwnet-test-frozen", "virtual")
    try:
        with mjpeg_server.MjpegServer([small_jpegs[1]], fps=20) as server:
            run = stream_run(small_estimator, open_source(server.url), outputs=[output], rate_hz=10, frozen_after_s=0.3)
            run.wait_for(lambda records: sum(r["status"] == "stale" for r in records) >= 2)
            run.stop()
        decoded = []
        while (frame := receiver.recv(timeout=0.5)) is not None:
            decoded.append(message.decode(frame.data))
    finally:
        output.close()
        receiver.shutdown()
    assert [s["STATUS"] for s in decoded] == [r["status"].upper() for r in run.records]
    assert any(s["STATUS"] == "STALE" and s["FRICTION"] == "NOT_AVAILABLE" for s in decoded)


def test_same_pixels_count_as_the_same_frame_and_time_is_the_video_position():
    frozen = FrozenCamera(1.0)
    image = np.random.default_rng(2).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    lasted = [frozen.frozen_for(CapturedFrame(image=image.copy(), position_s=t)) for t in (0.0, 0.5, 1.0, 1.5, 2.0)]
    assert lasted == [None, None, None, 1.5, 2.0]
    changed = image.copy()
    changed[4, 8, 1] ^= 1  # one pixel's noise bit (on the sampled grid): a different frame
    assert frozen.frozen_for(CapturedFrame(image=changed, position_s=2.5)) is None
    assert frozen.frozen_for(CapturedFrame(error="cut short", position_s=3.0)) is None
