"""An MJPEG camera on 127.0.0.1: latest frame wins, corrupt parts are error records, a camera that goes away."""

import itertools

import pytest

from siwnet.stream.sources import MjpegSource, SourceError, open_source

RECORD_FIELDS = {
    "schema",
    "seq",
    "status",
    "frame",
    "capture_utc",
    "capture_mono",
    "time_source",
    "position_s",
    "friction",
    "sigma",
    "lower",
    "upper",
    "grip",
    "age_ms",
    "latency_ms",
    "dropped",
    "error",
}


def test_latest_frame_wins_and_every_skipped_frame_is_counted(mjpeg_server, small_jpegs, small_estimator, stream_run):
    with mjpeg_server.MjpegServer(small_jpegs, fps=30) as server:
        source = open_source(server.url, read_timeout_s=2.0)
        assert isinstance(source, MjpegSource)
        run = stream_run(small_estimator, source, rate_hz=5)
        run.wait_for(lambda records: len(records) >= 5)
        summary = run.stop()
    records = run.records
    assert all(set(r) == RECORD_FIELDS and r["schema"] == 1 for r in records)
    assert all(r["status"] == "ok" and 0 <= r["lower"] <= r["friction"] <= r["upper"] <= 1 for r in records)
    # The frames skipped between two records are exactly the ones reported as dropped.
    for previous, record in itertools.pairwise(records):
        assert record["frame"] - previous["frame"] - 1 == record["dropped"]
        assert record["capture_mono"] > previous["capture_mono"] and record["seq"] == previous["seq"] + 1
    # At 30 fps into 5 estimates/s most frames are skipped, never queued.
    assert sum(r["dropped"] for r in records[1:]) >= 2 * (len(records) - 1)
    assert all(r["age_ms"] >= r["latency_ms"] > 0 for r in records)
    assert summary.estimates == len(records) and summary.dropped >= sum(r["dropped"] for r in records)


def test_corrupt_frames_in_the_stream_are_error_records_and_the_stream_goes_on(
    mjpeg_server, small_jpegs, small_estimator, stream_run
):
    # At 4 fps the model takes every frame; every second one is cut short. No Content-Length
    # headers: each part ends where the next boundary starts.
    with mjpeg_server.MjpegServer(small_jpegs, fps=4, content_length=False) as server:
        server.corrupt = set(range(1, 100, 2))
        run = stream_run(small_estimator, open_source(server.url, read_timeout_s=2.0))
        run.wait_for(
            lambda records: (
                sum(r["status"] == "error" for r in records) >= 2
                and records[-1]["status"] == "ok"
                and len(records) >= 5
            )
        )
        run.stop()
    errors = [r for r in run.records if r["status"] == "error"]
    assert all(r["friction"] is None and r["lower"] is None and "JPEG" in r["error"] for r in errors)
    assert all(r["frame"] % 2 == 1 for r in errors)
    assert all(r["frame"] % 2 == 0 for r in run.records if r["status"] == "ok")


@pytest.mark.parametrize("rate_hz", [None, 4.0])
@pytest.mark.slow
def test_a_camera_that_goes_away_gives_stale_records_until_it_is_back(
    mjpeg_server, small_jpegs, small_estimator, stream_run, rate_hz
):
    server = mjpeg_server.MjpegServer(small_jpegs, fps=20).start()
    try:
        run = stream_run(small_estimator, open_source(server.url, read_timeout_s=0.5), rate_hz=rate_hz)
        run.wait_for(lambda records: len(records) >= 3)
        server.stop()
        run.wait_for(lambda records: sum(r["status"] == "stale" for r in records) >= 2)
        server.start()
        run.wait_for(lambda records: records[-1]["status"] == "ok" and any(r["status"] == "stale" for r in records))
        summary = run.stop()
    finally:
        server.stop()
    statuses = [r["status"] for r in run.records]
    first_stale = statuses.index("stale")
    assert set(statuses[:first_stale]) == {"ok"} and statuses[-1] == "ok"
    stale = [r for r in run.records if r["status"] == "stale"]
    assert all(r["friction"] is None and r["error"].startswith("no frame for") for r in stale)
    assert all(r["age_ms"] >= 500 for r in stale)  # --stale-after 0.5 s in these tests
    assert any("reconnecting" in r["error"] for r in stale)
    assert summary.reconnects >= 1 and summary.stale == len(stale)
    resumed = [r for r in run.records[first_stale:] if r["status"] == "ok"]
    assert resumed[0]["frame"] > run.records[first_stale - 1]["frame"]  # frame numbers go on


def test_a_url_that_cannot_be_opened_says_why():
    with pytest.raises(SourceError, match="cannot open http://127.0.0.1:9/stream"):
        open_source("http://127.0.0.1:9/stream", read_timeout_s=1.0)
