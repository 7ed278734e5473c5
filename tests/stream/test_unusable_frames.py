"""siwnet-stream: a frame without a view of the road is an error record with the reason, and the stream goes on."""

import cv2
import numpy as np

from siwnet.stream.sources import open_source


def test_siwnet_stream_gives_error_records_for_a_black_camera(mjpeg_server, small_jpegs, small_estimator, stream_run):
    black = cv2.imencode(".jpg", np.zeros((288, 480, 3), np.uint8))[1].tobytes()
    with mjpeg_server.MjpegServer([small_jpegs[0], black, small_jpegs[1], black], fps=4) as server:
        run = stream_run(small_estimator, open_source(server.url), frozen_after_s=30.0)
        run.wait_for(lambda records: sum(r["status"] == "error" for r in records) >= 2 and len(records) >= 5)
        run.stop()
    errors = [r for r in run.records if r["status"] == "error"]
    assert all(
        r["error"].startswith("no view of the road: the whole frame is black") and r["friction"] is None for r in errors
    )
    assert any(r["status"] == "ok" for r in run.records)
