"""A folder a recorder writes into: new files in arrival order, a file being written is never read."""

import os
import time

import pytest

from siwnet.stream.health import HealthPolicy
from siwnet.stream.sources import FolderSource, open_source


def write_slowly(path, data: bytes, pieces: int = 6, pause_s: float = 0.04) -> None:
    """A recorder that writes a frame in pieces, flushing each: the file grows for pieces * pause_s."""
    step = len(data) // pieces + 1
    with open(path, "wb") as file:
        for start in range(0, len(data), step):
            file.write(data[start : start + step])
            file.flush()
            time.sleep(pause_s)


@pytest.mark.slow
def test_new_files_are_taken_in_arrival_order_and_only_when_complete(
    tmp_path, small_jpegs, small_estimator, stream_run
):
    (tmp_path / "old.jpg").write_bytes(small_jpegs[0])  # there before the stream starts: not new
    source = open_source(str(tmp_path), settle_s=0.3)
    assert isinstance(source, FolderSource)
    run = stream_run(small_estimator, source, policy=HealthPolicy(max_frame_age_s=30.0, stale_after_s=30.0))
    # Names out of alphabetical order: arrival order is what counts.
    names = ["c.jpg", "a.jpg", "d.jpg", "b.jpg"]
    for count, name in enumerate(names, start=1):
        write_slowly(tmp_path / name, small_jpegs[count])
        run.wait_for(lambda records, count=count: len(records) >= count)
    # A recorder that renames a finished file into place; hidden and temporary names are never read.
    (tmp_path / ".hidden.jpg").write_bytes(b"not yet")
    write_slowly(tmp_path / "e.jpg.part", small_jpegs[5])
    os.rename(tmp_path / "e.jpg.part", tmp_path / "e.jpg")
    run.wait_for(lambda records: len(records) >= 5)
    time.sleep(0.3)
    run.stop()
    records = run.records
    assert len(records) == 5
    assert all(r["status"] == "ok" for r in records), [r["error"] for r in records]
    assert all(r["time_source"] == "source" for r in records)
    expected = [
        small_estimator.estimate_bevs(small_estimator.warp(small_estimator.decode(small_jpegs[i]))[None])[0].friction
        for i in range(1, 6)
    ]
    assert [r["friction"] for r in records] == pytest.approx(expected, abs=1e-6)


def test_a_file_cut_short_by_its_recorder_is_an_error_record(tmp_path, small_jpegs, small_estimator, stream_run):
    run = stream_run(small_estimator, open_source(str(tmp_path), settle_s=0.1))
    (tmp_path / "cut.jpg").write_bytes(small_jpegs[1][: len(small_jpegs[1]) // 2])
    run.wait_for(lambda records: len(records) >= 1)
    run.stop()
    assert run.records[0]["status"] == "error" and "truncated JPEG" in run.records[0]["error"]
    assert run.records[0]["friction"] is None


def test_a_name_that_is_not_utf8_is_an_error_record_with_the_name_escaped(
    tmp_path, small_jpegs, small_estimator, stream_run
):
    run = stream_run(
        small_estimator,
        open_source(str(tmp_path), settle_s=0.05),
        policy=HealthPolicy(max_frame_age_s=30.0, stale_after_s=30.0),
    )
    open(os.path.join(os.fsencode(tmp_path), b"bad\xff.jpg"), "wb").close()  # empty, and its name is not UTF-8
    time.sleep(0.3)
    (tmp_path / "good.jpg").write_bytes(small_jpegs[0])
    run.wait_for(lambda records: {r["status"] for r in records} >= {"error", "ok"})
    run.stop()
    bad = next(r for r in run.records if r["status"] == "error")
    assert bad["error"].startswith("bad\\xff.jpg: ") and "empty" in bad["error"], bad


@pytest.mark.parametrize("inotify", [True, False])
def test_new_files_are_found_with_and_without_inotify(tmp_path, small_jpegs, monkeypatch, inotify):
    if not inotify:
        monkeypatch.setattr("siwnet.stream.folder_source.FolderEvents.open", lambda folder: None)
    source = FolderSource(tmp_path, settle_s=0.05)
    assert (source._events is not None) == inotify
    taken = []
    for count, name in enumerate(["b.jpg", "a.jpg", "c.jpg"], start=1):
        (tmp_path / name).write_bytes(small_jpegs[count])
        deadline = time.monotonic() + 5
        while len(taken) < count:
            assert time.monotonic() < deadline, taken
            frame = source.read()
            if frame is not None:
                taken.append(frame.data)
    os.remove(tmp_path / "b.jpg")  # removed and written again: new again
    time.sleep(0.05)
    for _ in range(5):
        source.read()
    (tmp_path / "b.jpg").write_bytes(small_jpegs[4])
    deadline = time.monotonic() + 5
    while len(taken) < 4:
        assert time.monotonic() < deadline, len(taken)
        frame = source.read()
        if frame is not None:
            taken.append(frame.data)
    source.close()
    assert taken == [small_jpegs[1], small_jpegs[2], small_jpegs[3], small_jpegs[4]]


@pytest.mark.slow
def test_waiting_on_a_folder_of_many_old_files_costs_no_more_than_on_an_empty_one(tmp_path):
    """20,000 old files and nothing new: the folder is not listed again while the stream waits."""
    crowded, empty = tmp_path / "crowded", tmp_path / "empty"
    crowded.mkdir()
    empty.mkdir()
    for i in range(20_000):
        open(crowded / f"{i:06d}.jpg", "wb").close()

    def cpu_seconds(folder) -> float:
        source = FolderSource(folder, settle_s=0.05)
        start, wall = time.process_time(), time.monotonic()
        while time.monotonic() - wall < 1.0:
            assert source.read() is None
        source.close()
        return time.process_time() - start

    cpu_seconds(empty)  # warm up
    crowded_s, empty_s = cpu_seconds(crowded), cpu_seconds(empty)
    # Listing 20,000 names 20 times a second takes about a quarter of a core here.
    assert crowded_s < empty_s + 0.05, (crowded_s, empty_s)
